//! Speed of GBAC 3p x 40, PPO+LSTM (full frame) and PPO (4 x 84 x 84): the rollout step for 8 envs and a
//! training minibatch (2 envs x 128 steps: forward, PPO-style loss, backward, Adam), on the
//! default device (burn-flex).
//!
//! Each model runs twice in the same run: with gbac's fused ops (the default) and on burn's
//! plain ops (`plain`), so the speed-up is a ratio from one run.
//!
//! `cargo bench --bench networks` prints criterion's figures, then the timings, where a
//! GBAC minibatch's time goes, and the projected PPO compute rate of the paper's Atari setting
//! (8 envs x 128 steps, 4 minibatches x 4 epochs): `1024 / (128 * rollout + 16 * minibatch)`
//! env-steps/s.

// gbac allocates large, short-lived buffers every step (glimpses, patches, activations);
// glibc returns them to the kernel and page-faults them back in, mimalloc keeps them.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

mod support;

use std::hint::black_box;

use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Tensor, TensorData};
use criterion::Criterion;
use gbac::device::default_device;
use gbac::networks::lstm::LstmState;
use gbac::networks::{
    ActMode, ActionSpec, Agent, Evaluation, Frames, GbacConfig, PpoConfig, PpoLstmConfig, fused,
};
use gbac::ppo::{Minibatch, Rollout};
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use support::timed;

const ROLLOUT_ENVS: usize = 8;
const MB_ENVS: usize = 2;
const MB_STEPS: usize = 128;

/// A rollout's worth of stored data for one minibatch of both envs, recorded by the model
/// itself, as the trainer stores and gathers it.
fn record<A: Agent>(model: &A) -> Minibatch {
    let shape = model.frame_shape();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(0);
    let mut state = model.initial_state(MB_ENVS);
    let mut r = Rollout::new(
        MB_STEPS,
        MB_ENVS,
        shape.len(),
        model.action_spec(),
        state.clone(),
        1,
    );
    for t in 0..MB_STEPS {
        let frames: Vec<u8> = (0..MB_ENVS * shape.len())
            .map(|_| rng.random::<u8>() & 0x3f)
            .collect();
        // An episode boundary every 40 steps, staggered across envs.
        let dones: Vec<bool> = (0..MB_ENVS).map(|e| (t + 17 * e) % 40 == 39).collect();
        let act = model
            .act(
                Frames::U8(&frames),
                &dones,
                &state,
                ActMode::Sample,
                &mut rng,
            )
            .unwrap();
        r.push(Frames::U8(&frames), &dones, &act);
        state = act.state;
    }
    r.minibatch(&[0, 1])
}

fn tensor1(values: &[f32], device: &Device) -> Tensor<1> {
    Tensor::from_data(TensorData::new(values.to_vec(), [values.len()]), device)
}

/// The shape of PPO's loss (spec §5): clipped surrogates for both policies, a value loss and
/// the action entropy bonus.
fn ppo_like_loss(eval: Evaluation, r: &Minibatch, device: &Device) -> Tensor<1> {
    let n = r.log_probs.len();
    let advantages = tensor1(
        &(0..n)
            .map(|i| ((i * 7919) % 13) as f32 / 6.0 - 1.0)
            .collect::<Vec<_>>(),
        device,
    );
    let returns = tensor1(&vec![0.5; n], device);
    let clipped = |lp: Tensor<1>, old: &[f32], clip: f64| {
        let ratio = lp.sub(tensor1(old, device)).exp();
        let a = ratio.clone().mul(advantages.clone());
        let b = ratio.clamp(1.0 - clip, 1.0 + clip).mul(advantages.clone());
        a.min_pair(b).mean().neg()
    };
    let mut loss = clipped(eval.action_log_probs, &r.log_probs, 0.1);
    if let Some(llp) = eval.location_log_probs {
        loss = loss.add(clipped(llp, &r.location_log_probs, 0.2));
    }
    let value_loss = eval.values.sub(returns).square().mean().mul_scalar(0.5);
    loss.add(value_loss.mul_scalar(0.5))
        .sub(eval.action_entropy.mean().mul_scalar(0.01))
}

fn bench_model<A: Agent + Clone>(c: &mut Criterion, name: &str, model: A) {
    let device = default_device().autodiff();
    let mut group = c.benchmark_group(format!("networks/{name}"));

    let valid = model.valid();
    let shape = valid.frame_shape();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
    let frames: Vec<u8> = (0..ROLLOUT_ENVS * shape.len())
        .map(|_| rng.random::<u8>() & 0x3f)
        .collect();
    let mut state = valid.initial_state(ROLLOUT_ENVS);
    let dones = [false; ROLLOUT_ENVS];
    group.bench_function("rollout step, 8 envs", |b| {
        b.iter_custom(|iters| {
            timed(&format!("{name} rollout"), iters, || {
                let act = valid
                    .act(
                        Frames::U8(&frames),
                        &dones,
                        &state,
                        ActMode::Sample,
                        &mut rng,
                    )
                    .unwrap();
                state = black_box(act.state);
            })
        })
    });

    let recorded = record(&valid);
    let mut optimizer = AdamConfig::new().with_epsilon(1e-5).init();
    let mut trained = Some(model.clone());
    group.bench_function("train minibatch 2 x 128 (fwd + bwd + Adam)", |b| {
        b.iter_custom(|iters| {
            timed(&format!("{name} minibatch"), iters, || {
                let m = trained.take().unwrap();
                let eval = m.evaluate(&recorded.batch()).unwrap();
                let grads = ppo_like_loss(eval, &recorded, &device).backward();
                let grads = GradientsParams::from_grads(grads, &m);
                trained = Some(optimizer.step(2.5e-4, m, grads));
            })
        })
    });
    group.bench_function("train minibatch, fwd + bwd only", |b| {
        b.iter_custom(|iters| {
            timed(&format!("{name} fwd+bwd"), iters, || {
                let eval = model.evaluate(&recorded.batch()).unwrap();
                black_box(ppo_like_loss(eval, &recorded, &device).backward());
            })
        })
    });
    group.finish();
}

/// Where a GBAC minibatch's forward + backward time goes, part by part.
fn bench_gbac_parts(c: &mut Criterion, suffix: &str) {
    let device = default_device().autodiff();
    let model = GbacConfig::atari(6).init(&device).unwrap();
    let n = MB_ENVS * MB_STEPS;
    let mut group = c.benchmark_group(format!("networks/gbac parts{suffix}"));
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(2);
    let frames: Vec<u8> = (0..n * 210 * 160)
        .map(|_| rng.random::<u8>() & 0x3f)
        .collect();
    let locations: Vec<[f32; 2]> = (0..n)
        .map(|_| [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)])
        .collect();
    let retina = model.retina().clone();
    let mut glimpses = vec![0.0f32; retina.output_len(n)];
    group.bench_function("retina, 256 glimpses", |b| {
        b.iter_custom(|iters| {
            timed(&format!("part retina{suffix}"), iters, || {
                retina
                    .par_extract_into(&frames, &locations, &mut glimpses)
                    .unwrap()
            })
        })
    });
    group.bench_function("glimpse CNN fwd + bwd", |b| {
        b.iter_custom(|iters| {
            timed(&format!("part cnn{suffix}"), iters, || {
                let k = model
                    .glimpse
                    .forward_host(Frames::F32(&glimpses), [n, 3, 40, 40], &device);
                black_box(k.sum().backward());
            })
        })
    });
    let lstm_run = |lstm: &gbac::networks::lstm::FusedLstm, d_in: usize| {
        let input = Tensor::<2>::from_data(
            TensorData::new(
                (0..n * d_in)
                    .map(|i| ((i % 97) as f32 - 48.0) / 97.0)
                    .collect::<Vec<_>>(),
                [n, d_in],
            ),
            &device,
        )
        .require_grad();
        let (h, _) = lstm.sequence(
            input,
            LstmState::zeros(MB_ENVS, 128, &device),
            &[false; MB_ENVS * MB_STEPS],
        );
        h.sum().backward()
    };
    group.bench_function("action LSTM 128 steps fwd + bwd", |b| {
        b.iter_custom(|iters| {
            timed(&format!("part action lstm{suffix}"), iters, || {
                black_box(lstm_run(&model.action_lstm, 384));
            })
        })
    });
    group.bench_function("location LSTM 128 steps fwd + bwd", |b| {
        b.iter_custom(|iters| {
            timed(&format!("part location lstm{suffix}"), iters, || {
                black_box(lstm_run(&model.location.lstm, 640));
            })
        })
    });
    group.finish();
}

fn ms(key: &str) -> Option<f64> {
    support::rate(key, 1).map(|r| 1e3 / r)
}

fn projected(rollout_ms: Option<f64>, minibatch_ms: Option<f64>) -> String {
    match (rollout_ms, minibatch_ms) {
        (Some(r), Some(m)) => format!("{:.0}", 1024.0 / ((128.0 * r + 16.0 * m) / 1e3)),
        _ => "-".into(),
    }
}

fn fmt_ms(v: Option<f64>) -> String {
    v.map_or("-".into(), |v| format!("{v:.2}"))
}

/// The models, by name, and whether each runs with the fused ops (`plain`: burn ops only).
const MODELS: [&str; 6] = [
    "gbac 3p x 40",
    "gbac 3p x 40 plain",
    "ppo-lstm 210x160",
    "ppo-lstm 210x160 plain",
    "ppo 4x84x84",
    "ppo 4x84x84 plain",
];

fn main() {
    let mut c = support::criterion();
    let device = default_device().autodiff();
    for name in MODELS {
        // Fused ops on or off for this model's whole group (criterion runs each benchmark
        // as it is declared), so both paths are measured in this one run.
        let plain = name.ends_with(" plain");
        fused::set_enabled(!plain);
        if name.starts_with("gbac") {
            bench_model(&mut c, name, GbacConfig::atari(6).init(&device).unwrap());
        } else if name.starts_with("ppo-lstm") {
            bench_model(&mut c, name, PpoLstmConfig::atari(6).init(&device).unwrap());
        } else {
            let config = PpoConfig::new(
                gbac::networks::FrameShape::new(4, 84, 84),
                ActionSpec::Discrete(6),
            );
            bench_model(&mut c, name, config.init(&device).unwrap());
        }
        if name.starts_with("gbac") {
            bench_gbac_parts(&mut c, if plain { " plain" } else { "" });
        }
    }
    fused::set_enabled(true);
    c.final_summary();

    println!(
        "\nnetworks on {} (ms per call, medians)",
        gbac::device::CpuBackend::default()
    );
    println!(
        "| model | rollout step, 8 envs | minibatch 2x128 fwd+bwd+Adam | of which fwd+bwd | projected env-steps/s |"
    );
    println!("|---|---|---|---|---|");
    for name in MODELS {
        let (r, m, fb) = (
            ms(&format!("{name} rollout")),
            ms(&format!("{name} minibatch")),
            ms(&format!("{name} fwd+bwd")),
        );
        println!(
            "| {name} | {} | {} | {} | {} |",
            fmt_ms(r),
            fmt_ms(m),
            fmt_ms(fb),
            projected(r, m)
        );
    }
    for (path, suffix) in [("fused", ""), ("plain", " plain")] {
        println!(
            "\nGBAC minibatch, part by part, {path} (ms): retina {} | glimpse CNN fwd+bwd {} | action LSTM {} | location LSTM {} | Adam (minibatch - fwd+bwd) {}",
            fmt_ms(ms(&format!("part retina{suffix}"))),
            fmt_ms(ms(&format!("part cnn{suffix}"))),
            fmt_ms(ms(&format!("part action lstm{suffix}"))),
            fmt_ms(ms(&format!("part location lstm{suffix}"))),
            match (
                ms(&format!("gbac 3p x 40{suffix} minibatch")),
                ms(&format!("gbac 3p x 40{suffix} fwd+bwd"))
            ) {
                (Some(a), Some(b)) => format!("{:.2}", a - b),
                _ => "-".into(),
            }
        );
    }
    println!("\nfused over plain, same run (time ratio plain / fused):");
    for base in ["gbac 3p x 40", "ppo-lstm 210x160", "ppo 4x84x84"] {
        let ratio = |what: &str| match (
            ms(&format!("{base} plain {what}")),
            ms(&format!("{base} {what}")),
        ) {
            (Some(p), Some(f)) => format!("{:.2}x", p / f),
            _ => "-".into(),
        };
        println!(
            "| {base} | rollout {} | minibatch {} |",
            ratio("rollout"),
            ratio("minibatch")
        );
    }
}
