//! Whole models with the fused ops against the same models on burn's plain ops: the rollout
//! step and the sequence evaluation agree. One test in its own binary, because it switches
//! the fused ops off and on for the whole process.
#![cfg(feature = "flex")]

use burn::module::Module;
use burn::tensor::Device;
use gbac_networks::{
    ActMode, ActionSpec, Agent, Frames, GbacConfig, PpoConfig, PpoLstmConfig, RecurrentState,
    SequenceBatch, fused,
};
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};

const ENVS: usize = 3;
const STEPS: usize = 12;

/// Every output of `steps` rollout steps and of their evaluation as one sequence, flattened.
fn outputs<A: Agent>(model: &A) -> Vec<(String, Vec<f32>)> {
    let shape = model.frame_shape();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(5);
    let initial: RecurrentState = model.initial_state(ENVS);
    let mut state = initial.clone();
    let (mut frames, mut dones, mut glimpses, mut chosen) = (vec![], vec![], vec![], vec![]);
    let mut actions = model.action_spec().no_actions();
    let mut out: Vec<(String, Vec<f32>)> = Vec::new();
    for t in 0..STEPS {
        let f: Vec<u8> = (0..ENVS * shape.len())
            .map(|_| rng.random::<u8>())
            .collect();
        let d: Vec<bool> = (0..ENVS).map(|e| (t + 2 * e) % 5 == 3).collect();
        // The same draws on both paths: the sampler's RNG is reseeded per step.
        let mut step_rng = Xoshiro256PlusPlus::seed_from_u64(100 + t as u64);
        let act = model
            .act(Frames::U8(&f), &d, &state, ActMode::Greedy, &mut step_rng)
            .unwrap();
        out.push((format!("act {t} values"), act.values.clone()));
        out.push((format!("act {t} log-probs"), act.action_log_probs.clone()));
        if let Some(l) = &act.locations {
            out.push((
                format!("act {t} locations"),
                l.iter().flatten().copied().collect(),
            ));
        }
        frames.extend_from_slice(&f);
        dones.extend_from_slice(&d);
        actions.append(&act.actions);
        glimpses.extend(act.glimpse_locations.clone().unwrap_or_default());
        chosen.extend(act.locations.clone().unwrap_or_default());
        state = act.state;
    }
    let some = |v: &[[f32; 2]]| (!v.is_empty()).then(|| v.to_vec());
    let (g, c) = (some(&glimpses), some(&chosen));
    let batch = SequenceBatch {
        frames: Frames::U8(&frames),
        num_steps: STEPS,
        num_envs: ENVS,
        dones: &dones,
        actions: (&actions).into(),
        glimpse_locations: g.as_deref(),
        locations: c.as_deref(),
        initial_state: &initial,
    };
    let eval = model.evaluate(&batch).unwrap();
    let host = |t: burn::tensor::Tensor<1>| t.into_data().try_into_vec::<f32>().unwrap();
    out.push(("eval values".into(), host(eval.values)));
    out.push(("eval log-probs".into(), host(eval.action_log_probs)));
    out.push(("eval entropy".into(), host(eval.action_entropy)));
    if let Some(l) = eval.location_log_probs {
        out.push(("eval location log-probs".into(), host(l)));
    }
    out
}

fn assert_close(model: &str, fused: &[(String, Vec<f32>)], plain: &[(String, Vec<f32>)]) {
    assert_eq!(fused.len(), plain.len());
    for ((what, a), (_, b)) in fused.iter().zip(plain) {
        assert_eq!(a.len(), b.len(), "{model} {what}");
        for (x, y) in a.iter().zip(b) {
            // Log-densities reach |100|: relative, with a floor.
            let bound = 1e-4 * y.abs().max(1.0);
            assert!(
                (x - y).abs() <= bound,
                "{model} {what}: fused {x} vs plain {y}"
            );
        }
    }
}

#[test]
fn fused_and_plain_models_give_the_same_rollouts_and_evaluations() {
    // On autodiff (the training path, tracked) and on plain burn-flex (the rollout path).
    let device = Device::flex().autodiff();
    let gbac = GbacConfig::new(
        gbac_networks::FrameShape::new(1, 48, 40),
        gbac_networks::RetinaConfig::new(12, 2),
        ActionSpec::Discrete(3),
    )
    .with_h_g(32)
    .with_h_l(16)
    .with_lstm_hidden(16)
    .with_locator_hidden(8)
    .init(&device)
    .unwrap();
    let lstm = PpoLstmConfig::new(
        gbac_networks::FrameShape::new(1, 84, 84),
        ActionSpec::Discrete(4),
    )
    .with_hidden(32)
    .with_lstm_hidden(16)
    .init(&device)
    .unwrap();
    let ppo = PpoConfig::new(
        gbac_networks::FrameShape::new(4, 84, 84),
        ActionSpec::Discrete(4),
    )
    .with_hidden(32)
    .init(&device)
    .unwrap();
    let all = || {
        [
            outputs(&gbac),
            outputs(&gbac.valid()),
            outputs(&lstm),
            outputs(&lstm.valid()),
            outputs(&ppo),
            outputs(&ppo.valid()),
        ]
    };
    let before = fused::calls();
    let on = all();
    // Every model ran its convolutions and (GBAC, PPO+LSTM) recurrences fused: at least one
    // fused op per rollout step and per evaluation of each of the six.
    assert!(
        fused::calls() - before >= 6 * (STEPS as u64 + 1),
        "the fused path was not taken: {} fused ops",
        fused::calls() - before
    );
    fused::set_enabled(false);
    let off = all();
    fused::set_enabled(true);
    let names = [
        "GBAC",
        "GBAC valid",
        "PPO+LSTM",
        "PPO+LSTM valid",
        "PPO",
        "PPO valid",
    ];
    for ((name, a), b) in names.iter().zip(&on).zip(&off) {
        assert_close(name, a, b);
    }
}
