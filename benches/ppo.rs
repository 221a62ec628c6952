//! One full PPO iteration of GBAC 3p x 40 at the paper's Atari setting (8 envs x 128 steps,
//! 4 minibatches x 4 epochs) on native Catch at Atari size (210x160 gray): rollout and update,
//! as env-steps/s, with the split between environment, rollout inference and update.
//!
//! `cargo bench --bench ppo`

// See benches/networks.rs: glibc's allocator costs a third of the CNN's time here.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

mod support;

use std::sync::Mutex;

use gbac::device::default_device;
use gbac::envs::ThreadedVecEnv;
use gbac::envs::native::{Catch, CatchConfig};
use gbac::envs::wrappers::EpisodeStatistics;
use gbac::networks::GbacConfig;
use gbac::ppo::{ProgressMode, TrainConfig, Trainer};
use support::timed;

/// (env, inference, update) seconds and the update's average cores of every measured
/// iteration, per shard count.
static SPLITS: Mutex<Vec<(usize, [f64; 4])>> = Mutex::new(Vec::new());

/// The update's shard counts measured, back to back in one run: the one-thread update and
/// the paper settings' default (each minibatch's two sequences on two threads).
const SHARDS: [usize; 2] = [1, 2];

fn main() {
    let device = default_device().autodiff();
    let threads = gbac_gemm::pool::threads();
    let peak = gbac_gemm::peak::fma_peak(threads).unwrap_or(f64::NAN);
    let mut update_flops = 0.0;
    let mut c = support::criterion()
        .sample_size(10)
        .warm_up_time(std::time::Duration::from_secs(1));
    for shards in SHARDS {
        let envs = ThreadedVecEnv::new(
            (0..8)
                .map(|_| EpisodeStatistics::new(Catch::new(CatchConfig::default()).unwrap()))
                .collect(),
        )
        .unwrap();
        let config = TrainConfig {
            total_timesteps: 1024 * 10_000,
            update_shards: shards,
            ..TrainConfig::atari()
        };
        let model = GbacConfig::atari(3).init(&device).unwrap();
        // Every sample forward and backward once per epoch.
        update_flops = support::fwd_bwd_flops(&model, config.update_epochs * config.batch_size());
        let mut trainer = Trainer::new(model, envs, config)
            .unwrap()
            .with_progress(ProgressMode::Silent);
        c.bench_function(
            &format!("ppo/gbac 3p x 40 iteration (8 x 128, 4 x 4), Catch 210x160, {shards} shards"),
            |b| {
                b.iter_custom(|iters| {
                    timed(&format!("iteration {shards}"), iters, || {
                        let next = trainer.updates_done() + 1;
                        trainer.train_until(next).unwrap();
                        let m = trainer.last_metrics().unwrap();
                        SPLITS.lock().unwrap().push((
                            shards,
                            [
                                m.env_s,
                                m.inference_s,
                                m.update_s,
                                m.update_cores.unwrap_or(f64::NAN),
                            ],
                        ));
                    })
                })
            },
        );
    }
    c.final_summary();
    println!(
        "\nGBAC 3p x 40, one PPO iteration on {} (8 envs x 128 steps, 4 x 4):",
        gbac::device::CpuBackend::default()
    );
    println!(
        "| update shards | env-steps/s | env | rollout inference | update | cores in the update |"
    );
    println!("|---|---|---|---|---|---|");
    let splits = SPLITS.lock().unwrap();
    for shards in SHARDS {
        let rate = support::rate(&format!("iteration {shards}"), 1024);
        let mine: Vec<[f64; 4]> = splits
            .iter()
            .filter(|(s, _)| *s == shards)
            .map(|(_, v)| *v)
            .collect();
        let mean = |k: usize| mine.iter().map(|s| s[k]).sum::<f64>() / mine.len().max(1) as f64;
        let total = mean(0) + mean(1) + mean(2);
        println!(
            "| {shards} | {} | {:.1} ms ({:.1}%) | {:.0} ms ({:.1}%) | {:.0} ms ({:.1}%) | {:.2} |",
            support::cell(rate),
            1e3 * mean(0),
            100.0 * mean(0) / total,
            1e3 * mean(1),
            100.0 * mean(1) / total,
            1e3 * mean(2),
            100.0 * mean(2) / total,
            mean(3)
        );
    }
    println!(
        "\nThe update's forward and backward passes: {:.1} GFLOP an iteration; FMA peak \
         ({threads} threads, measured before the iterations) {peak:.0} GFLOP/s",
        update_flops / 1e9
    );
    for shards in SHARDS {
        let mine: Vec<f64> = splits
            .iter()
            .filter(|(s, _)| *s == shards)
            .map(|(_, v)| v[2])
            .collect();
        let update_s = mine.iter().sum::<f64>() / mine.len().max(1) as f64;
        let rate = update_flops / update_s / 1e9;
        println!(
            "{shards} shard(s): the update at {rate:.0} GFLOP/s, {:.0}% of the FMA peak",
            100.0 * rate / peak
        );
    }
}
