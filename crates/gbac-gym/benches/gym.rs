//! Agent steps per second over the bridge, against the same stack run in one Python
//! process (gbac_worker.py's `bench`), measured in the same run.
//!
//! `cargo bench -p gbac-gym --bench gym`; needs a Python with the packages
//! (`GBAC_PYTHON`, or gbac's managed environment); the envpool rows need envpool.

use std::process::Command;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use gbac_envs::{Actions, VecEnv};
use gbac_gym::{Backend, GymConfig, Python};

/// The in-process Python reference: agent steps/s of `envs` envs in one process.
fn reference(
    python: &Python,
    backend: Backend,
    id: &str,
    kind: &str,
    envs: usize,
    steps: usize,
) -> Option<f64> {
    let out = Command::new(python.executable())
        .arg(Python::worker_script().ok()?)
        .args([
            "bench",
            "--backend",
            &backend.to_string(),
            "--id",
            id,
            "--kind",
            kind,
        ])
        .args(["--envs", &envs.to_string(), "--steps", &steps.to_string()])
        .env("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        .output()
        .ok()?;
    if !out.status.success() {
        eprintln!("reference failed: {}", String::from_utf8_lossy(&out.stderr));
        return None;
    }
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).ok()?;
    json["steps_per_s"].as_f64()
}

fn actions(space: &gbac_envs::ActionSpace, n: usize, t: usize) -> Actions {
    match space {
        gbac_envs::ActionSpace::Discrete(k) => {
            Actions::Discrete((0..n).map(|i| (t * 7 + i * 3) % k).collect())
        }
        gbac_envs::ActionSpace::Box { low, .. } => {
            let dim = low.len();
            Actions::Continuous {
                values: (0..n * dim)
                    .map(|j| if j % dim == 1 { 0.5 } else { 0.0 })
                    .collect(),
                dim,
            }
        }
    }
}

fn bench_game(
    c: &mut Criterion,
    name: &str,
    config: GymConfig,
    counts: &[usize],
    ref_steps: usize,
) {
    let Some(python) = Python::find(config.backend).filter(|p| p.check(config.backend).is_ok())
    else {
        eprintln!(
            "{name}: skipped, no Python with the {} packages",
            config.backend
        );
        return;
    };
    let kind = if config.id.starts_with("CarRacing") {
        "car_racing"
    } else {
        "atari"
    };
    let mut group = c.benchmark_group(name);
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(6))
        .warm_up_time(Duration::from_secs(2));
    for &n in counts {
        let config = config
            .clone()
            .with_num_envs(n)
            .with_python(python.executable());
        let workers = config.worker_count();
        let mut envs = config.build().expect("bridge");
        envs.reset(1).expect("reset");
        let space = envs.action_space().clone();
        group.throughput(Throughput::Elements(n as u64));
        let mut t = 0;
        group.bench_with_input(
            BenchmarkId::new(format!("bridge_{workers}_workers"), n),
            &n,
            |b, &n| {
                b.iter(|| {
                    t += 1;
                    envs.step(&actions(&space, n, t)).expect("step");
                });
            },
        );
        drop(envs);
        if let Some(r) = reference(&python, config.backend, &config.id, kind, n, ref_steps / n) {
            println!("{name}/{n} envs: Python in one process, whole stack: {r:.0} agent-steps/s");
        }
    }
    group.finish();
}

fn gym(c: &mut Criterion) {
    bench_game(
        c,
        "pong_gymnasium",
        GymConfig::atari("PongNoFrameskip-v4"),
        &[1, 2, 8],
        3000,
    );
    bench_game(
        c,
        "pong_envpool",
        GymConfig::atari("PongNoFrameskip-v4").with_backend(Backend::Envpool),
        &[1, 2, 8],
        3000,
    );
    bench_game(c, "car_racing_gymnasium", GymConfig::car_racing(), &[2], 80);
    bench_game(
        c,
        "car_racing_envpool",
        GymConfig::car_racing().with_backend(Backend::Envpool),
        &[2, 8],
        800,
    );
}

criterion_group!(benches, gym);
criterion_main!(benches);
