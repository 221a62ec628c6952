//! The agent interface: the rollout step and the sequence evaluation agree, done masks reset
//! state, save/load is exact, gradients reach the parameters the spec says, bad input is a
//! clear error.

use approx::assert_abs_diff_eq;
use burn::module::Module;
use burn::tensor::Device;
use gbac_networks::{
    ActMode, ActionSpec, Actions, Agent, Frames, GbacConfig, NetworkError, PpoConfig,
    PpoLstmConfig, PpoRandomConfig, RecurrentState, SequenceBatch,
};
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};

/// Small models, same code paths as the paper's sizes.
fn small_gbac(actions: ActionSpec) -> GbacConfig {
    GbacConfig::new(
        gbac_networks::FrameShape::new(1, 48, 40),
        gbac_networks::RetinaConfig::new(12, 2),
        actions,
    )
    .with_h_g(32)
    .with_h_l(16)
    .with_lstm_hidden(16)
    .with_locator_hidden(8)
}

struct Rollout {
    frames: Vec<u8>,
    dones: Vec<bool>,
    actions: Actions,
    log_probs: Vec<f32>,
    values: Vec<f32>,
    glimpse_locations: Vec<[f32; 2]>,
    locations: Vec<[f32; 2]>,
    location_log_probs: Vec<f32>,
}

impl Rollout {
    /// The recorded steps of `envs` envs as one sequence batch from `initial`.
    fn batch<'a>(&'a self, envs: usize, initial: &'a RecurrentState) -> SequenceBatch<'a> {
        let some = |v: &'a [[f32; 2]]| (!v.is_empty()).then_some(v);
        SequenceBatch {
            frames: Frames::U8(&self.frames),
            num_steps: self.dones.len() / envs,
            num_envs: envs,
            dones: &self.dones,
            actions: (&self.actions).into(),
            glimpse_locations: some(&self.glimpse_locations),
            locations: some(&self.locations),
            initial_state: initial,
        }
    }
}

/// `steps` rollout steps of `envs` envs on random frames, dones at a few places.
fn rollout<A: Agent>(
    model: &A,
    envs: usize,
    steps: usize,
    initial: &RecurrentState,
    seed: u64,
) -> Rollout {
    let shape = model.frame_shape();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut state = initial.clone();
    let mut r = Rollout {
        frames: Vec::new(),
        dones: Vec::new(),
        actions: model.action_spec().no_actions(),
        log_probs: Vec::new(),
        values: Vec::new(),
        glimpse_locations: Vec::new(),
        locations: Vec::new(),
        location_log_probs: Vec::new(),
    };
    for t in 0..steps {
        let frames: Vec<u8> = (0..envs * shape.len())
            .map(|_| rng.random::<u8>())
            .collect();
        let dones: Vec<bool> = (0..envs).map(|e| (t + e) % 3 == 1).collect();
        let act = model
            .act(
                Frames::U8(&frames),
                &dones,
                &state,
                ActMode::Sample,
                &mut rng,
            )
            .unwrap();
        r.frames.extend_from_slice(&frames);
        r.dones.extend_from_slice(&dones);
        r.actions.append(&act.actions);
        r.log_probs.extend(act.action_log_probs);
        r.values.extend(act.values);
        r.glimpse_locations
            .extend(act.glimpse_locations.unwrap_or_default());
        r.locations.extend(act.locations.unwrap_or_default());
        r.location_log_probs
            .extend(act.location_log_probs.unwrap_or_default());
        state = act.state;
    }
    r
}

fn to_vec(t: burn::tensor::Tensor<1>) -> Vec<f32> {
    t.into_data().try_into_vec().unwrap()
}

/// Replaying a rollout gives back its log-probs and values (PPO's first ratio is 1).
fn replay_matches<A: Agent>(model: &A, envs: usize, steps: usize) {
    let initial = model.initial_state(envs);
    let r = rollout(model, envs, steps, &initial, 11);
    let batch = r.batch(envs, &initial);
    let eval = model.evaluate(&batch).unwrap();
    let (lp, v) = (to_vec(eval.action_log_probs), to_vec(eval.values));
    assert_eq!(lp.len(), envs * steps);
    for i in 0..lp.len() {
        assert_abs_diff_eq!(lp[i], r.log_probs[i], epsilon = 2e-5);
        assert_abs_diff_eq!(v[i], r.values[i], epsilon = 2e-5);
    }
    let h = to_vec(eval.action_entropy);
    assert!(h.iter().all(|x| x.is_finite()));
    if model.has_location_policy() {
        let llp = to_vec(eval.location_log_probs.unwrap());
        assert_eq!(llp.len(), r.location_log_probs.len());
        for (got, want) in llp.iter().zip(&r.location_log_probs) {
            // f32 tensors against the host's f64, on log-densities of up to ~|100|.
            assert_abs_diff_eq!(got, want, epsilon = 1e-5 * want.abs().max(10.0));
        }
        assert!(
            r.locations
                .iter()
                .flatten()
                .all(|x| (-1.0..=1.0).contains(x))
        );
        // Every frame that starts an episode is glimpsed at the centre, every other one
        // where the step before chose: the location chosen at t pays off through the glimpse
        // at t + 1 only.
        for (i, (d, l)) in r.dones.iter().zip(&r.glimpse_locations).enumerate() {
            if *d {
                assert_eq!(*l, [0.0, 0.0]);
            } else if i >= envs {
                assert_eq!(
                    *l,
                    r.locations[i - envs],
                    "step {}, env {}",
                    i / envs,
                    i % envs
                );
            }
        }
    }
}

#[test]
fn rollout_and_replay_agree_for_every_model() {
    let device = Device::flex();
    replay_matches(
        &small_gbac(ActionSpec::Discrete(4)).init(&device).unwrap(),
        3,
        6,
    );
    replay_matches(
        &small_gbac(ActionSpec::Continuous(3)).init(&device).unwrap(),
        2,
        5,
    );
    replay_matches(&GbacConfig::atari(6).init(&device).unwrap(), 2, 4);
    replay_matches(
        &PpoConfig::new(
            gbac_networks::FrameShape::new(4, 84, 84),
            ActionSpec::Discrete(6),
        )
        .init(&device)
        .unwrap(),
        2,
        3,
    );
    replay_matches(
        &PpoLstmConfig::new(
            gbac_networks::FrameShape::new(1, 84, 84),
            ActionSpec::Discrete(6),
        )
        .init(&device)
        .unwrap(),
        2,
        4,
    );
    replay_matches(
        &PpoRandomConfig::new(
            gbac_networks::FrameShape::new(1, 48, 40),
            gbac_networks::RetinaConfig::new(12, 2),
            ActionSpec::Discrete(3),
        )
        .with_h_g(32)
        .init(&device)
        .unwrap(),
        3,
        5,
    );
}

#[test]
fn replay_on_the_autodiff_device_matches_too() {
    let device = Device::flex().autodiff();
    let model = small_gbac(ActionSpec::Discrete(4)).init(&device).unwrap();
    replay_matches(&model.valid(), 2, 4);
    // The autodiff model's own evaluation equals its valid twin's.
    let initial = model.initial_state(2);
    let r = rollout(&model.valid(), 2, 4, &model.valid().initial_state(2), 3);
    let batch = r.batch(2, &initial);
    let lp = to_vec(model.evaluate(&batch).unwrap().action_log_probs);
    for (a, b) in lp.iter().zip(&r.log_probs) {
        assert_abs_diff_eq!(a, b, epsilon = 2e-5);
    }
}

#[test]
fn a_done_resets_the_recurrent_state_and_the_location() {
    let device = Device::flex();
    let model = small_gbac(ActionSpec::Discrete(4)).init(&device).unwrap();
    let shape = model.frame_shape();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(5);
    let frames: Vec<u8> = (0..2 * shape.len()).map(|_| rng.random::<u8>()).collect();
    // Drive the state away from zero.
    let mut state = model.initial_state(2);
    for _ in 0..4 {
        state = model
            .act(
                Frames::U8(&frames),
                &[false, false],
                &state,
                ActMode::Sample,
                &mut rng,
            )
            .unwrap()
            .state;
    }
    assert_ne!(state.location[0], [0.0, 0.0]);
    let fresh = model.initial_state(2);
    let after_done = model
        .value(Frames::U8(&frames), &[true, false], &state)
        .unwrap();
    let from_fresh = model
        .value(Frames::U8(&frames), &[false, false], &fresh)
        .unwrap();
    let carried = model
        .value(Frames::U8(&frames), &[false, false], &state)
        .unwrap();
    assert_eq!(
        after_done[0], from_fresh[0],
        "done env restarts from the zero state at the centre"
    );
    assert_eq!(after_done[1], carried[1], "other envs keep their state");
    assert_ne!(carried[0], from_fresh[0]);
}

#[test]
fn save_and_load_give_bit_identical_outputs() {
    let device = Device::flex();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("gbac.bpk");
    let model = small_gbac(ActionSpec::Continuous(3)).init(&device).unwrap();
    model.clone().save_file(&path).unwrap();
    let other = small_gbac(ActionSpec::Continuous(3))
        .init_with_rng(&mut Xoshiro256PlusPlus::seed_from_u64(99), &device)
        .unwrap();
    let loaded = other.load_file(&path);
    let shape = model.frame_shape();
    let frames: Vec<u8> = (0..3 * shape.len()).map(|i| (i * 31 % 251) as u8).collect();
    let state = model.initial_state(3);
    let run = |m: &gbac_networks::Gbac| {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
        let act = m
            .act(
                Frames::U8(&frames),
                &[false; 3],
                &state,
                ActMode::Sample,
                &mut rng,
            )
            .unwrap();
        (act.values, act.action_log_probs, act.locations, act.actions)
    };
    assert_eq!(run(&model), run(&loaded));
    assert_ne!(
        run(&model).0,
        run(&small_gbac(ActionSpec::Continuous(3))
            .init_with_rng(&mut Xoshiro256PlusPlus::seed_from_u64(99), &device)
            .unwrap())
        .0
    );
}

#[test]
fn gradients_reach_what_the_spec_says() {
    let device = Device::flex().autodiff();
    let grads_of = |config: GbacConfig, location_loss: bool| {
        let model = config.init(&device).unwrap();
        let r = rollout(&model.valid(), 2, 3, &model.valid().initial_state(2), 4);
        let initial = model.initial_state(2);
        let batch = r.batch(2, &initial);
        let eval = model.evaluate(&batch).unwrap();
        let loss = if location_loss {
            eval.location_log_probs.unwrap().sum()
        } else {
            eval.action_log_probs.sum().add(eval.values.sum())
        };
        let grads = loss.backward();
        let has = |p: &burn::module::Param<burn::tensor::Tensor<2>>| {
            p.val()
                .grad(&grads)
                .is_some_and(|g| g.abs().sum().into_scalar::<f32>() > 0.0)
        };
        [
            has(&model.glimpse.fc.weight),
            has(&model.action_lstm.hidden.weight),
            has(&model.location.lstm.input.weight),
            has(&model.location.locator_out.weight),
        ]
    };
    let base = small_gbac(ActionSpec::Discrete(4));
    // Location loss: the location network learns, the glimpse CNN and action LSTM do not.
    assert_eq!(grads_of(base.clone(), true), [false, false, true, true]);
    // Action and value losses: glimpse CNN and action LSTM, not the location network.
    assert_eq!(grads_of(base.clone(), false), [true, true, false, false]);
    // The paper code's quirk: only the locator learns from the location loss.
    assert_eq!(
        grads_of(base.with_detach_locator_input(true), true),
        [false, false, false, true]
    );
}

#[test]
fn bad_input_is_a_clear_error() {
    let device = Device::flex();
    let model = small_gbac(ActionSpec::Discrete(4)).init(&device).unwrap();
    let state = model.initial_state(2);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(0);
    let err = model
        .act(
            Frames::U8(&[0; 10]),
            &[false, false],
            &state,
            ActMode::Sample,
            &mut rng,
        )
        .unwrap_err();
    assert!(
        matches!(
            err,
            NetworkError::FrameLength {
                expected: 3840,
                got: 10,
                ..
            }
        ),
        "{err}"
    );
    assert!(err.to_string().contains("1x48x40"), "{err}");

    let err = GbacConfig::new(
        gbac_networks::FrameShape::new(1, 210, 160),
        gbac_networks::RetinaConfig::new(80, 3),
        ActionSpec::Discrete(6),
    )
    .init(&device)
    .unwrap_err();
    assert!(err.to_string().contains("at most 40"), "{err}");

    let err = GbacConfig::atari(6)
        .with_location_sigma(0.0)
        .init(&device)
        .unwrap_err();
    assert!(err.to_string().contains("location_sigma"), "{err}");

    let frames = vec![0u8; 2 * model.frame_shape().len()];
    let batch = SequenceBatch {
        frames: Frames::U8(&frames),
        num_steps: 1,
        num_envs: 2,
        dones: &[false, false],
        actions: gbac_networks::ActionsRef::Discrete(&[0, 9]),
        glimpse_locations: Some(&[[0.0, 0.0]; 2]),
        locations: Some(&[[0.0, 0.0]; 2]),
        initial_state: &state,
    };
    let err = model.evaluate(&batch).unwrap_err();
    assert!(
        err.to_string().contains("action 9 is outside Discrete(4)"),
        "{err}"
    );
}

#[test]
fn greedy_mode_is_deterministic() {
    let device = Device::flex();
    let model = small_gbac(ActionSpec::Continuous(2)).init(&device).unwrap();
    let frames = vec![7u8; 2 * model.frame_shape().len()];
    let state = model.initial_state(2);
    let a = model
        .act(
            Frames::U8(&frames),
            &[false; 2],
            &state,
            ActMode::Greedy,
            &mut Xoshiro256PlusPlus::seed_from_u64(1),
        )
        .unwrap();
    let b = model
        .act(
            Frames::U8(&frames),
            &[false; 2],
            &state,
            ActMode::Greedy,
            &mut Xoshiro256PlusPlus::seed_from_u64(2),
        )
        .unwrap();
    assert_eq!(a.actions, b.actions);
    assert_eq!(a.locations, b.locations);
}

#[test]
fn a_learned_location_sigma_replays_trains_and_reports() {
    let device = Device::flex().autodiff();
    let config = small_gbac(ActionSpec::Discrete(3))
        .with_learn_location_sigma(true)
        .with_location_sigma(0.5);
    let model = config.init(&device).unwrap();
    let sigma = model.location_sigma();
    assert!((sigma[0] - 0.5).abs() < 1e-6 && (sigma[1] - 0.5).abs() < 1e-6);
    // Sampled on the host with the learned sigma, replayed by the tensors with it.
    replay_matches(&model.valid(), 2, 5);
    // The location loss reaches the log-sigma; the action loss does not.
    let r = rollout(&model.valid(), 2, 3, &model.valid().initial_state(2), 4);
    let initial = model.initial_state(2);
    let eval = model.evaluate(&r.batch(2, &initial)).unwrap();
    let log_sigma = model.location.log_sigma.as_ref().unwrap().val();
    let grads = eval.location_log_probs.unwrap().sum().backward();
    let g = log_sigma
        .grad(&grads)
        .expect("the log-sigma gets a gradient");
    assert!(g.abs().sum().into_scalar::<f32>() > 0.0);
    let eval = model.evaluate(&r.batch(2, &initial)).unwrap();
    let grads = eval.action_log_probs.sum().backward();
    assert!(log_sigma.grad(&grads).is_none());
    // A bad gain is refused with the reason.
    let err = small_gbac(ActionSpec::Discrete(3))
        .with_locator_gain(0.0)
        .init(&device)
        .unwrap_err()
        .to_string();
    assert!(err.contains("locator_gain must be positive"), "{err}");
}
