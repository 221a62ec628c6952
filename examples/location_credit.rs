//! Does GBAC learn where to look, on every seed? Trains GBAC, PPO Random and the
//! fixed-glimpse control on the diagnostic Cue task or the glimpse-matters Catch over several
//! seeds and prints the per-seed table of docs/ppo.md (no Python needed).
//!
//! ```sh
//! cargo run --release --example location_credit -- --task cue --seeds 1,2,3,4,5
//! cargo run --release --example location_credit -- --task catch --models gbac,random
//! cargo run --release --example location_credit -- --task cue --models gbac --seeds 1 --trace-every 25
//! ```
//!
//! `--sigma`, `--fixed-sigma`, `--loc-lr`, `--loc-ent-coef` and `--locator-gain` change the
//! location policy's settings; `--json FILE` writes every run with its per-update trace.

use std::process::ExitCode;

use clap::Parser;
use gbac::experiment::credit::{CreditRun, Model, Settings, Task};

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// Multi-seed runs of the location policy's credit.
#[derive(Parser, Debug)]
struct Args {
    /// The task.
    #[arg(long, value_enum, default_value = "cue")]
    task: Task,
    /// The models, comma-separated.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "gbac,random,fixed"
    )]
    models: Vec<Model>,
    /// The seeds, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1,2,3,4,5")]
    seeds: Vec<u64>,
    /// Env steps per run (default: the task's).
    #[arg(long)]
    total_steps: Option<u64>,
    /// GBAC's location sigma (the starting value unless --fixed-sigma; default 1.0).
    #[arg(long)]
    sigma: Option<f64>,
    /// Keep GBAC's sigma fixed instead of learning it.
    #[arg(long)]
    fixed_sigma: bool,
    /// Learn GBAC's sigma.
    #[arg(long, conflicts_with = "fixed_sigma")]
    learn_sigma: bool,
    /// Learning rate of the location parameters.
    #[arg(long)]
    loc_lr: Option<f64>,
    /// Learning rate of the rest.
    #[arg(long)]
    lr: Option<f64>,
    /// Entropy bonus of the location policy.
    #[arg(long)]
    loc_ent_coef: Option<f64>,
    /// Gain of the locator's output layer.
    #[arg(long)]
    locator_gain: Option<f64>,
    /// Test episodes after training (greedy and sampled each).
    #[arg(long)]
    test_episodes: Option<usize>,
    /// Where the fixed control looks, `row,col` (default: on the target).
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    fixed_at: Option<Vec<f32>>,
    /// Print diagnostics every this many updates.
    #[arg(long, default_value_t = 0)]
    trace_every: u64,
    /// Write every run (with its trace) to this JSON file.
    #[arg(long)]
    json: Option<std::path::PathBuf>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let mut s = Settings::new(args.task);
    if let Some(v) = args.total_steps {
        s.total_steps = v;
    }
    if let Some(v) = args.sigma {
        s.sigma = v;
    }
    if args.fixed_sigma {
        s.learn_sigma = false;
    }
    if args.learn_sigma {
        s.learn_sigma = true;
    }
    if let Some(v) = args.loc_lr {
        s.loc_lr = v;
    }
    if let Some(v) = args.lr {
        s.lr = v;
    }
    if let Some(v) = args.loc_ent_coef {
        s.loc_ent_coef = v;
    }
    if let Some(v) = args.locator_gain {
        s.locator_gain = v;
    }
    if let Some(v) = args.test_episodes {
        s.test_episodes = v;
    }
    s.trace_every = args.trace_every;
    match args.fixed_at.as_deref() {
        None => {}
        Some(&[row, col]) => s.fixed_at = Some([row, col]),
        Some(other) => {
            eprintln!("error: --fixed-at takes row,col (two numbers), got {other:?}");
            return ExitCode::FAILURE;
        }
    }
    println!("{s:?}");
    let mut runs: Vec<CreditRun> = Vec::new();
    for &model in &args.models {
        for &seed in &args.seeds {
            let started = std::time::Instant::now();
            match s.run(model, seed) {
                Ok(run) => {
                    println!(
                        "{model:?} seed {seed}: train {:.2} | test greedy {:.2} sampled {:.2} | sees fine {:.2} any {:.2} | {:.0} s",
                        run.train_return,
                        run.test_greedy,
                        run.test_sampled,
                        run.sees_fine,
                        run.sees_any,
                        started.elapsed().as_secs_f64()
                    );
                    runs.push(run);
                }
                Err(e) => {
                    eprintln!("error: {model:?} seed {seed}: {e}");
                    return ExitCode::FAILURE;
                }
            }
        }
    }
    println!(
        "\n| model | seed | train (last 100) | test greedy | test sampled | sees target (fine / any) |"
    );
    println!("|---|---:|---:|---:|---:|---:|");
    for r in &runs {
        println!(
            "| {:?} | {} | {:.2} | {:.2} | {:.2} | {:.2} / {:.2} |",
            r.model, r.seed, r.train_return, r.test_greedy, r.test_sampled, r.sees_fine, r.sees_any
        );
    }
    for &model in &args.models {
        let v: Vec<f64> = runs
            .iter()
            .filter(|r| r.model == model)
            .map(|r| r.train_return)
            .collect();
        let mean = v.iter().sum::<f64>() / v.len().max(1) as f64;
        let min = v.iter().copied().fold(f64::INFINITY, f64::min);
        println!(
            "{model:?}: mean {mean:.2}, worst {min:.2} over {} seeds",
            v.len()
        );
    }
    for (name, r) in args.task.references() {
        println!("reference: {name} {r:.2}");
    }
    if let Some(path) = args.json {
        let text = serde_json::to_string_pretty(&runs).expect("runs serialise");
        if let Err(e) = std::fs::write(&path, text) {
            eprintln!("error: writing {}: {e}", path.display());
            return ExitCode::FAILURE;
        }
    }
    ExitCode::SUCCESS
}
