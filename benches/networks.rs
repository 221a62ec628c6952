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

use burn::optim::GradientsParams;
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
    let mut optimizer = fused::adam(1e-5);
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

/// FLOPs of a minibatch's forward and backward (see [`support::fwd_bwd_flops`]).
fn fwd_bwd_flops<A: Agent>(model: &A) -> f64 {
    support::fwd_bwd_flops(model, MB_ENVS * MB_STEPS)
}

/// The roof: burn-flex's own fp32 matmul (the `gemm` crate, on rayon's threads) on large
/// square matrices, best GFLOP/s over `n` = 1024 and 2048, medians of a few products.
fn gemm_roof() -> f64 {
    let device = default_device();
    [1024usize, 2048]
        .into_iter()
        .map(|n| {
            let a = Tensor::<2>::random([n, n], burn::tensor::Distribution::Default, &device);
            let b = Tensor::<2>::random([n, n], burn::tensor::Distribution::Default, &device);
            let run = || {
                let t = std::time::Instant::now();
                black_box(a.clone().matmul(b.clone()).into_data());
                t.elapsed().as_secs_f64()
            };
            run();
            let mut times: Vec<f64> = (0..if n > 1024 { 5 } else { 15 }).map(|_| run()).collect();
            times.sort_by(f64::total_cmp);
            2.0 * (n as f64).powi(3) / times[times.len() / 2] / 1e9
        })
        .fold(0.0, f64::max)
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
    let threads = gbac_gemm::pool::threads();
    let peak_before = gbac_gemm::peak::fma_peak(threads).unwrap_or(f64::NAN);
    let roof_before = gemm_roof();
    let mut flops = std::collections::HashMap::new();
    for name in MODELS {
        // Fused ops on or off for this model's whole group (criterion runs each benchmark
        // as it is declared), so both paths are measured in this one run.
        let plain = name.ends_with(" plain");
        fused::set_enabled(!plain);
        if name.starts_with("gbac") {
            let model = GbacConfig::atari(6).init(&device).unwrap();
            flops.insert(name, fwd_bwd_flops(&model));
            bench_model(&mut c, name, model);
        } else if name.starts_with("ppo-lstm") {
            let model = PpoLstmConfig::atari(6).init(&device).unwrap();
            flops.insert(name, fwd_bwd_flops(&model));
            bench_model(&mut c, name, model);
        } else {
            let config = PpoConfig::new(
                gbac::networks::FrameShape::new(4, 84, 84),
                ActionSpec::Discrete(6),
            );
            let model = config.init(&device).unwrap();
            flops.insert(name, fwd_bwd_flops(&model));
            bench_model(&mut c, name, model);
        }
        if name.starts_with("gbac") {
            bench_gbac_parts(&mut c, if plain { " plain" } else { "" });
        }
    }
    fused::set_enabled(true);
    c.final_summary();
    let roof_after = gemm_roof();
    // The lower of the two: the machine's speed drifts within a run on a shared host, and the
    // fraction of the roof should not flatter the models.
    let roof = roof_before.min(roof_after);
    // The physical roof, measured the same way: the higher reading (a drift can only lower
    // what the FMA chains reach, so the higher one is nearer the CPU's peak).
    let peak_after = gbac_gemm::peak::fma_peak(threads).unwrap_or(f64::NAN);
    let peak = peak_before.max(peak_after);

    println!(
        "\nnetworks on {} (ms per call, medians)",
        gbac::device::CpuBackend::default()
    );
    println!(
        "roof: burn-flex fp32 matmul (n = 1024, 2048, both cores) {roof_before:.0} GFLOP/s before the models, {roof_after:.0} after; the fractions below use {roof:.0}"
    );
    println!(
        "FMA peak (independent FMA chains, {threads} threads, {:?} vectors): {peak_before:.0} GFLOP/s before the models, {peak_after:.0} after; the fractions below use {peak:.0}",
        gbac_gemm::Isa::detect()
    );
    println!(
        "| model | rollout step, 8 envs | minibatch 2x128 fwd+bwd+Adam | of which fwd+bwd | fwd+bwd GFLOP | GFLOP/s | of burn-flex's matmul | of FMA peak | projected env-steps/s |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for name in MODELS {
        let (r, m, fb) = (
            ms(&format!("{name} rollout")),
            ms(&format!("{name} minibatch")),
            ms(&format!("{name} fwd+bwd")),
        );
        let gflop = flops.get(name).copied().unwrap_or(0.0) / 1e9;
        let rate = fb.map(|t| gflop / (t / 1e3));
        println!(
            "| {name} | {} | {} | {} | {gflop:.2} | {} | {} | {} | {} |",
            fmt_ms(r),
            fmt_ms(m),
            fmt_ms(fb),
            rate.map_or("-".into(), |g| format!("{g:.0}")),
            rate.map_or("-".into(), |g| format!("{:.0}%", 100.0 * g / roof)),
            rate.map_or("-".into(), |g| format!("{:.0}%", 100.0 * g / peak)),
            projected(r, m)
        );
    }
    // The parts' FLOPs: the glimpse CNN's three layers forward and backward (its first layer
    // without an input gradient) and each LSTM's gates (input and recurrent weights), forward
    // and backward with its input's gradient, over 256 samples.
    let gbac = GbacConfig::atari(6).init(&device).unwrap();
    let rows = gbac.summary().rows;
    let row_macs = |layer: &str| {
        rows.iter()
            .find(|r| r.layer == layer)
            .map_or(0.0, support::layer_macs)
    };
    let samples = (MB_ENVS * MB_STEPS) as f64;
    let cnn_gflop = 2.0
        * samples
        * (3.0 * (row_macs("glimpse.conv1") + row_macs("glimpse.conv2") + row_macs("glimpse.fc"))
            - row_macs("glimpse.conv1"))
        / 1e9;
    let lstm_gflop = |layer: &str| 2.0 * samples * 3.0 * row_macs(layer) / 1e9;
    let part = |key: &str, gflop: f64| {
        ms(key).map_or("-".into(), |t| {
            let g = gflop / (t / 1e3);
            format!(
                "{g:.0} GFLOP/s, {:.0}% of burn-flex's matmul, {:.0}% of FMA peak",
                100.0 * g / roof,
                100.0 * g / peak
            )
        })
    };
    println!(
        "\nGBAC parts, fused, against the roof: glimpse CNN fwd+bwd ({cnn_gflop:.2} GFLOP) {} | action LSTM ({:.2} GFLOP) {} | location LSTM ({:.2} GFLOP) {}",
        part("part cnn", cnn_gflop),
        lstm_gflop("action.lstm"),
        part("part action lstm", lstm_gflop("action.lstm")),
        lstm_gflop("location.lstm"),
        part("part location lstm", lstm_gflop("location.lstm")),
    );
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
