//! Train an agent on native Catch (no Python) and print its learning curve.
//!
//! ```sh
//! cargo run --release --example catch -- --algo gbac
//! cargo run --release --example catch -- --algo ppo-random --run-dir runs/catch-random
//! ```
//!
//! Ctrl-C stops after the current update with a checkpoint; `--resume` continues a run
//! directory.

// Every step allocates large short-lived buffers; glibc hands them back to the kernel and
// page-faults them in again, mimalloc keeps them (a third of the CNN's time, measured).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::path::PathBuf;
use std::sync::atomic::Ordering;

use clap::{Parser, ValueEnum};
use gbac::device::default_device;
use gbac::envs::native::{Catch, CatchConfig};
use gbac::envs::wrappers::{EpisodeStatistics, FrameStack};
use gbac::envs::{Env, ThreadedVecEnv};
use gbac::networks::cnn::ConvLayer;
use gbac::networks::{ActionSpec, Agent, GbacConfig, PpoConfig, PpoLstmConfig, PpoRandomConfig};
use gbac::ppo::{EpisodeRecord, ProgressMode, TrainConfig, Trainer};

/// Any error of the example, printed by `main`.
type Result = std::result::Result<(), Box<dyn std::error::Error>>;

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Algo {
    /// GBAC: learns where to look (glimpse `--patches` x `--glimpse`).
    Gbac,
    /// PPO: CNN on 4 stacked frames.
    Ppo,
    /// PPO+LSTM: CNN on one frame, LSTM.
    PpoLstm,
    /// PPO Random: GBAC's glimpse network at uniformly random locations.
    PpoRandom,
}

/// Train on a small native Catch (48x32 frames, 5 balls an episode: +1 a catch, -1 a miss;
/// random play about -2.8). The defaults are the test suite's: GBAC reaches about +3.7 in
/// 250,000 steps where PPO Random, with the same glimpse, reaches about +0.5.
#[derive(Debug, Parser)]
struct Args {
    /// The model.
    #[arg(long, value_enum, default_value = "gbac")]
    algo: Algo,
    /// Environment steps in total.
    #[arg(long, default_value_t = 250_000)]
    total_steps: u64,
    /// Parallel environments.
    #[arg(long, default_value_t = 8)]
    num_envs: usize,
    /// Steps per env per rollout.
    #[arg(long, default_value_t = 32)]
    num_steps: usize,
    /// Learning rate (action, critic, glimpse).
    #[arg(long, default_value_t = 1e-3)]
    learning_rate: f64,
    /// Learning rate of the location network.
    #[arg(long, default_value_t = 1e-3)]
    loc_learning_rate: f64,
    /// Glimpse patches (GBAC, PPO Random).
    #[arg(long, default_value_t = 2)]
    patches: usize,
    /// Glimpse size (GBAC, PPO Random).
    #[arg(long, default_value_t = 12)]
    glimpse: usize,
    /// Sigma of GBAC's truncated-normal location policy (wider than the paper's 0.1, so that
    /// a glimpse starting at the centre finds the paddle).
    #[arg(long, default_value_t = 0.3)]
    location_sigma: f64,
    /// Seed of weights, envs and sampling.
    #[arg(long, default_value_t = 3)]
    seed: u64,
    /// Record the run here (metrics, episodes, checkpoints).
    #[arg(long)]
    run_dir: Option<PathBuf>,
    /// Continue the run in `--run-dir`.
    #[arg(long, requires = "run_dir")]
    resume: bool,
}

fn catch() -> CatchConfig {
    CatchConfig {
        height: 48,
        width: 32,
        ball_size: 2,
        ball_speed: 2,
        paddle_width: 6,
        paddle_height: 2,
        paddle_speed: 2,
        num_balls: 5,
        distractors: 0,
    }
}

fn run<A: Agent + Clone, E: Env + Send>(model: A, envs: Vec<E>, args: &Args) -> Result {
    let envs = ThreadedVecEnv::new(envs)?;
    let config = TrainConfig {
        num_envs: args.num_envs,
        num_steps: args.num_steps,
        num_minibatches: 2,
        update_epochs: 4,
        total_timesteps: args.total_steps,
        learning_rate: args.learning_rate,
        loc_learning_rate: args.loc_learning_rate,
        clip_coef: 0.2,
        seed: args.seed,
        ..TrainConfig::atari()
    };
    let mut trainer = match (&args.run_dir, args.resume) {
        (Some(dir), true) => Trainer::resume(dir, model, envs)?,
        (Some(dir), false) => Trainer::new(model, envs, config)?.with_run_dir(dir)?,
        (None, _) => Trainer::new(model, envs, config)?,
    }
    .with_progress(ProgressMode::Auto);
    let stop = trainer.stop_handle();
    ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst))?;
    println!("{}", trainer.model().summary());
    let summary = trainer.train()?;
    println!("\n{summary:?}");
    if let Some(dir) = trainer.run_dir() {
        print_curve(&std::fs::read_to_string(dir.episodes())?);
    }
    Ok(())
}

/// Mean return per tenth of the run, as a table with a bar.
fn print_curve(episodes: &str) {
    let eps: Vec<EpisodeRecord> = episodes
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    if eps.is_empty() {
        return;
    }
    println!("\nlearning curve (mean episodic return per tenth of the episodes; -5 .. +5)");
    let chunk = eps.len().div_ceil(10);
    for part in eps.chunks(chunk) {
        let mean = part.iter().map(|e| e.episodic_return).sum::<f64>() / part.len() as f64;
        let bar = "#".repeat(((mean + 5.0) * 4.0).round().max(0.0) as usize);
        println!(
            "steps {:>8} | {mean:>6.2} | {bar}",
            part.last().unwrap().global_step
        );
    }
}

fn main() -> Result {
    let args = Args::parse();
    let device = default_device().autodiff();
    let game = catch();
    let single = || {
        (0..args.num_envs)
            .map(|_| EpisodeStatistics::new(Catch::new(game).unwrap()))
            .collect::<Vec<_>>()
    };
    let actions = ActionSpec::Discrete(3);
    let layers = vec![ConvLayer::square(16, 4, 2), ConvLayer::square(32, 3, 2)];
    match args.algo {
        Algo::Gbac => {
            let model = GbacConfig::new(
                1,
                game.height,
                game.width,
                args.glimpse,
                args.patches,
                actions,
            )
            .with_h_g(64)
            .with_h_l(32)
            .with_lstm_hidden(32)
            .with_locator_hidden(16)
            .init(&device)?;
            run(model, single(), &args)
        }
        Algo::PpoRandom => {
            let model = PpoRandomConfig::new(
                1,
                game.height,
                game.width,
                args.glimpse,
                args.patches,
                actions,
            )
            .with_h_g(64)
            .with_lstm_hidden(32)
            .init(&device)?;
            run(model, single(), &args)
        }
        Algo::PpoLstm => {
            let model = PpoLstmConfig::new(1, game.height, game.width, actions)
                .with_layers(Some(layers))
                .with_hidden(64)
                .with_lstm_hidden(32)
                .init(&device)?;
            run(model, single(), &args)
        }
        Algo::Ppo => {
            let model = PpoConfig::new(4, game.height, game.width, actions)
                .with_layers(Some(layers))
                .with_hidden(64)
                .init(&device)?;
            let stacked = single()
                .into_iter()
                .map(|e| FrameStack::new(e, 4).unwrap())
                .collect();
            run(model, stacked, &args)
        }
    }
}
