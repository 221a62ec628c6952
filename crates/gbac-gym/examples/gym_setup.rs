//! Sets up Python for the bridge (if needed) and steps Pong and CarRacing.
//!
//! `cargo run --release -p gbac-gym --example gym_setup [-- --envpool]`
//!
//! On a machine with Python 3.10+ and nothing else, this creates gbac's managed virtual
//! environment (printing what it does), then plays a few hundred steps of each game.

use std::time::Instant;

use gbac_envs::{Actions, EnvError, VecEnv};
use gbac_gym::{Backend, GymConfig, Python};

fn play(config: GymConfig, steps: usize) -> Result<(), EnvError> {
    let start = Instant::now();
    let mut envs = config.build()?;
    let n = envs.num_envs();
    println!(
        "{} on {}: {n} envs on {} workers, frames {}, actions {} (started in {:.1} s)",
        config.id,
        config.backend,
        envs.num_workers(),
        envs.observation_spec(),
        envs.action_space(),
        start.elapsed().as_secs_f64()
    );
    envs.reset(1)?;
    let dim = envs.action_space().dim();
    let start = Instant::now();
    let mut total = vec![0.0f32; n];
    for t in 0..steps {
        let actions = if envs.action_space().is_discrete() {
            Actions::Discrete((0..n).map(|i| (t + i) % dim).collect())
        } else {
            Actions::Continuous {
                dim,
                values: (0..n * dim)
                    .map(|j| if j % dim == 1 { 0.3 } else { 0.0 })
                    .collect(),
            }
        };
        let step = envs.step(&actions)?;
        for (sum, r) in total.iter_mut().zip(step.rewards) {
            *sum += r;
        }
    }
    let rate = (steps * n) as f64 / start.elapsed().as_secs_f64();
    println!("  {steps} steps x {n} envs: {rate:.0} agent-steps/s, rewards per env {total:?}");
    Ok(())
}

fn main() -> Result<(), EnvError> {
    let backend = if std::env::args().any(|a| a == "--envpool") {
        Backend::Envpool
    } else {
        Backend::Gymnasium
    };
    let python = Python::resolve(backend)?;
    println!(
        "Python: {} ({:?})",
        python.executable().display(),
        python.source()
    );
    play(
        GymConfig::atari("PongNoFrameskip-v4")
            .with_backend(backend)
            .with_num_envs(4),
        500,
    )?;
    play(
        GymConfig::car_racing()
            .with_backend(backend)
            .with_num_envs(2),
        30,
    )?;
    Ok(())
}
