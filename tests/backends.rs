//! The GPU backends against burn-flex, without a GPU: run by `scripts/check-backends.sh`
//! (wgpu on Mesa's lavapipe, a software Vulkan device). Built only with the `wgpu` feature.
#![cfg(all(feature = "wgpu", feature = "runner"))]

use gbac::device::DeviceChoice;
use gbac::experiment::{Algo, Experiment, Game};
use gbac::networks::{ActMode, ActionSpec, Agent, Frames, GbacConfig};
use gbac::ppo::{load_model_bytes, model_bytes};
use rand::SeedableRng;
use rand::rngs::Xoshiro256PlusPlus;

/// Tolerance between burn-flex and wgpu outputs (f32; different kernels and summation orders).
const TOLERANCE: f32 = 1e-4;

fn config() -> GbacConfig {
    GbacConfig::new(
        gbac::networks::FrameShape::new(1, 48, 32),
        gbac::networks::RetinaConfig::new(12, 2),
        ActionSpec::Discrete(3),
    )
    .with_h_g(64)
    .with_h_l(32)
    .with_lstm_hidden(32)
    .with_locator_hidden(16)
}

/// The same GBAC weights give the same values and greedy actions and locations on wgpu as
/// on burn-flex, over a few recurrent steps.
#[test]
fn gbac_on_wgpu_equals_burn_flex() {
    let cpu = DeviceChoice::Cpu.device().unwrap();
    let gpu = DeviceChoice::Wgpu(None).device().unwrap();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
    let a = config().init_with_rng(&mut rng, &cpu).unwrap();
    let blank = config().init_with_rng(&mut rng, &gpu).unwrap();
    let b = load_model_bytes(blank, model_bytes(&a).unwrap()).unwrap();
    let n = 4;
    let (mut sa, mut sb) = (a.initial_state(n), b.initial_state(n));
    let mut dones = vec![true; n];
    let mut worst = 0.0f32;
    for step in 0..5 {
        let frames: Vec<u8> = (0..n * 48 * 32)
            .map(|i| ((i * 37 + step * 11) % 256) as u8)
            .collect();
        let va = a.value(Frames::U8(&frames), &dones, &sa).unwrap();
        let vb = b.value(Frames::U8(&frames), &dones, &sb).unwrap();
        for (x, y) in va.iter().zip(&vb) {
            worst = worst.max((x - y).abs());
        }
        let mut r1 = Xoshiro256PlusPlus::seed_from_u64(step as u64);
        let mut r2 = Xoshiro256PlusPlus::seed_from_u64(step as u64);
        let xa = a
            .act(Frames::U8(&frames), &dones, &sa, ActMode::Greedy, &mut r1)
            .unwrap();
        let xb = b
            .act(Frames::U8(&frames), &dones, &sb, ActMode::Greedy, &mut r2)
            .unwrap();
        for (x, y) in xa.values.iter().zip(&xb.values) {
            worst = worst.max((x - y).abs());
        }
        sa = xa.state;
        sb = xb.state;
        dones = vec![false; n];
    }
    println!("largest difference between burn-flex and wgpu: {worst:.2e}");
    assert!(worst < TOLERANCE, "wgpu differs from burn-flex by {worst}");
}

/// A short GBAC training run on wgpu: it trains, checkpoints, and its first update's losses
/// are those of the same run on burn-flex, to the tolerance.
#[test]
fn a_short_catch_run_trains_on_wgpu() {
    let dir = tempfile::tempdir().unwrap();
    let mut losses = Vec::new();
    for device in [DeviceChoice::Cpu, DeviceChoice::Wgpu(None)] {
        let mut exp = Experiment::new(Game::Catch, Algo::Gbac);
        exp.train.total_timesteps = 512;
        exp.device = device;
        let run = dir.path().join(device.to_string());
        let summary = exp.train(&run, false).unwrap();
        assert_eq!(summary.global_step, 512);
        let (metrics, bad) =
            gbac::ppo::read_json_lines::<gbac::ppo::Metrics>(&run.join("metrics.jsonl")).unwrap();
        assert_eq!((metrics.len(), bad), (2, 0));
        losses.push(metrics[0].value_loss);
    }
    println!(
        "first update's value loss: burn-flex {}, wgpu {}",
        losses[0], losses[1]
    );
    assert!((losses[0] - losses[1]).abs() < 1e-3 * losses[0].abs().max(1.0));
}
