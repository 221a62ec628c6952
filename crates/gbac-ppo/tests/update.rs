//! The update moves both policies the way the advantages say, and the paper code's
//! minibatch-mean location ratio exists as an option.

use burn::module::Module;
use burn::tensor::Device;
use gbac_networks::{ActMode, ActionSpec, Actions, Agent, Frames, Gbac, GbacConfig};
use gbac_ppo::{Optimizers, Rollout, TrainConfig, ppo_update};
use rand::SeedableRng;
use rand::rngs::Xoshiro256PlusPlus;

fn model(device: &Device) -> Gbac {
    GbacConfig::new(
        gbac_networks::FrameShape::new(1, 24, 24),
        gbac_networks::RetinaConfig::new(6, 2),
        ActionSpec::Discrete(3),
    )
    .with_h_g(16)
    .with_h_l(8)
    .with_lstm_hidden(8)
    .with_locator_hidden(8)
    .init(device)
    .unwrap()
}

/// A rollout on blank frames whose advantage is `+1` where the sampled location's row is
/// above the mean and where action 2 was taken, `-1` elsewhere.
fn rollout(model: &Gbac, envs: usize, steps: usize) -> Rollout {
    rollout_in_chunks(model, envs, steps, 1)
}

/// The same rollout with each env's steps cut into `chunks` sequences; with more than one
/// chunk the frames are textured, so that the recurrent state is not all zeros.
fn rollout_in_chunks(model: &Gbac, envs: usize, steps: usize, chunks: usize) -> Rollout {
    let valid = model.valid();
    let frame_len = 24 * 24;
    let frames: Vec<u8> = (0..envs * frame_len)
        .map(|i| if chunks > 1 { (i * 37 % 251) as u8 } else { 0 })
        .collect();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
    let initial = valid.initial_state(envs);
    let mut state = initial.clone();
    let mut r = Rollout::new(steps, envs, frame_len, valid.action_spec(), initial, chunks);
    let mut loc_adv = Vec::new();
    let mut act_adv = Vec::new();
    for t in 0..steps {
        if chunks > 1 && t > 0 && t % (steps / chunks) == 0 {
            r.chunk_states.push(state.clone());
        }
        let starts = vec![t == 0; envs];
        let greedy = valid
            .act(
                Frames::U8(&frames),
                &starts,
                &state,
                ActMode::Greedy,
                &mut rng,
            )
            .unwrap();
        let act = valid
            .act(
                Frames::U8(&frames),
                &starts,
                &state,
                ActMode::Sample,
                &mut rng,
            )
            .unwrap();
        let mu = greedy.locations.unwrap();
        let chosen = act.locations.as_ref().unwrap();
        loc_adv.extend(
            chosen
                .iter()
                .zip(&mu)
                .map(|(l, m)| if l[0] > m[0] { 1.0f32 } else { -1.0 }),
        );
        if let Actions::Discrete(a) = &act.actions {
            act_adv.extend(a.iter().map(|&x| if x == 2 { 1.0f32 } else { -1.0 }));
        }
        r.push(Frames::U8(&frames), &starts, &act);
        state = act.state;
    }
    r.rewards = vec![0.0; envs * steps];
    r.advantages = loc_adv.iter().zip(&act_adv).map(|(a, b)| a + b).collect();
    r.returns = r.values.clone();
    r
}

fn mean_row_and_p2(model: &Gbac) -> (f32, f32) {
    let valid = model.valid();
    let frames = vec![0u8; 24 * 24];
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(0);
    let act = valid
        .act(
            Frames::U8(&frames),
            &[true],
            &valid.initial_state(1),
            ActMode::Greedy,
            &mut rng,
        )
        .unwrap();
    // The probability of action 2, estimated from samples.
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(0);
    let mut count = 0;
    for _ in 0..400 {
        let a = valid
            .act(
                Frames::U8(&frames),
                &[true],
                &valid.initial_state(1),
                ActMode::Sample,
                &mut rng,
            )
            .unwrap();
        if a.actions == Actions::Discrete(vec![2]) {
            count += 1;
        }
    }
    (act.locations.unwrap()[0][0], count as f32 / 400.0)
}

fn config() -> TrainConfig {
    TrainConfig {
        num_envs: 4,
        num_steps: 16,
        num_minibatches: 2,
        update_epochs: 4,
        total_timesteps: 64,
        learning_rate: 3e-3,
        loc_learning_rate: 3e-3,
        clip_vloss: false,
        ..TrainConfig::atari()
    }
}

#[test]
fn both_policies_follow_the_advantages() {
    let device = Device::flex().autodiff();
    let mut m = model(&device);
    let (row0, p0) = mean_row_and_p2(&m);
    let cfg = config();
    let mut opt = Optimizers::new(&m, &cfg);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(2);
    for update in 1..=10 {
        let r = rollout(&m, 4, 16);
        let (next, stats) = ppo_update(m, &mut opt, &r, &cfg, 1.0, update, &mut rng).unwrap();
        assert!(stats.loc_approx_kl.is_finite() && stats.epochs == 4);
        m = next;
    }
    let (row1, p1) = mean_row_and_p2(&m);
    assert!(
        row1 > row0 + 0.05,
        "the location mean did not move down the frame: {row0} -> {row1}"
    );
    assert!(
        p1 > p0 + 0.1,
        "action 2 did not become likelier: {p0} -> {p1}"
    );
}

#[test]
fn the_minibatch_mean_location_ratio_is_an_option() {
    let device = Device::flex().autodiff();
    let m = model(&device);
    let r = rollout(&m, 4, 16);
    let run = |quirk: bool| {
        let mut cfg = config();
        cfg.quirks.minibatch_mean_location_ratio = quirk;
        let mut opt = Optimizers::new(&m, &cfg);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(2);
        ppo_update(m.clone(), &mut opt, &r, &cfg, 1.0, 1, &mut rng)
            .unwrap()
            .1
    };
    let (per_sample, per_minibatch) = (run(false), run(true));
    // Same first step (all ratios are 1), different afterwards.
    assert_ne!(per_sample.loc_loss, per_minibatch.loc_loss);
    assert!(per_minibatch.loc_clipfrac <= 1.0 && per_sample.loc_clipfrac <= 1.0);
}

/// Worst gaps between a minibatch's replayed log-probs and values and its stored ones.
fn replay_gaps(model: &Gbac, r: &Rollout, seqs: &[usize]) -> (f32, f32) {
    let mb = r.minibatch(seqs);
    let eval = model.valid().evaluate(&mb.batch()).unwrap();
    let host = |t: burn::tensor::Tensor<1>| t.to_data().try_to_vec::<f32>().unwrap();
    let worst = |a: Vec<f32>, b: &[f32]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    };
    (
        worst(host(eval.action_log_probs), &mb.log_probs),
        worst(host(eval.values), &mb.values),
    )
}

/// A rollout cut into sequences (CarRacing's one env): each sequence replays from the state
/// stored at its start, giving back the rollout's log-probs and values; replayed from the
/// wrong state it gives other values (the actor's small initial weights hide it in the
/// log-probs).
#[test]
fn chunked_sequences_replay_from_their_own_start_state() {
    let device = Device::flex();
    let model = model(&device);
    let r = rollout_in_chunks(&model, 2, 16, 4);
    assert_eq!(
        (r.num_sequences(), r.sequence_length(), r.chunk_states.len()),
        (8, 4, 3)
    );
    // Single sequences, and two from different chunks in one minibatch.
    for seqs in [&[0][..], &[3], &[4], &[5], &[7], &[6, 1]] {
        let (lp, v) = replay_gaps(&model, &r, seqs);
        assert!(lp < 2e-5 && v < 2e-5, "sequences {seqs:?}: gaps {lp}, {v}");
    }
    let mut wrong = r.clone();
    wrong.chunk_states[1] = r.initial_state.clone();
    let (_, v) = replay_gaps(&model, &wrong, &[4]);
    assert!(v > 1e-4, "the stored state matters: gap {v}");
}

/// The paper's CarRacing minibatches (`quirks.steps_as_sequence`): shuffled steps of the one
/// env as one sequence from the rollout's initial state. In their own order from the first
/// step they are the rollout again and replay its log-probs and values; shuffled, they carry
/// the steps' stored figures but replay other values (the state each step meets is not the
/// one it acted with); an update on them runs, one env only.
#[test]
fn the_papers_shuffled_step_minibatches_are_an_option() {
    let device = Device::flex();
    let model = model(&device);
    let r = rollout_in_chunks(&model, 1, 16, 2);
    let host = |t: burn::tensor::Tensor<1>| t.to_data().try_to_vec::<f32>().unwrap();
    let gaps = |steps: &[usize]| {
        let mb = r.steps_as_sequence(steps);
        let want: Vec<f32> = steps.iter().map(|&s| r.values[s]).collect();
        assert_eq!(mb.values, want, "the steps' stored values, in order");
        let lps: Vec<f32> = steps.iter().map(|&s| r.log_probs[s]).collect();
        assert_eq!(mb.log_probs, lps);
        let eval = model.valid().evaluate(&mb.batch()).unwrap();
        host(eval.values)
            .iter()
            .zip(&mb.values)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    };
    let in_order: Vec<usize> = (0..16).collect();
    assert!(gaps(&in_order) < 2e-5, "the rollout itself replays");
    assert!(
        gaps(&[9, 2, 14, 5, 11, 0]) > 1e-4,
        "shuffled steps meet other states"
    );

    let device = Device::flex().autodiff();
    let m = self::model(&device);
    let r = rollout_in_chunks(&m, 1, 16, 2);
    let mut cfg = TrainConfig {
        num_envs: 1,
        ..config()
    };
    cfg.quirks.steps_as_sequence = true;
    cfg.validate().unwrap();
    let mut opt = Optimizers::new(&m, &cfg);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(2);
    let (next, stats) = ppo_update(m.clone(), &mut opt, &r, &cfg, 1.0, 1, &mut rng).unwrap();
    assert_eq!(stats.epochs, 4);
    assert_ne!(parameters(&next), parameters(&m));
    cfg.num_envs = 4;
    let err = cfg.validate().unwrap_err().to_string();
    assert!(
        err.contains("needs one env") && err.contains("num_envs is 4"),
        "{err}"
    );
}

/// The location chosen on an episode's last step is never glimpsed (the next frame starts an
/// episode and is glimpsed at the centre): it leaves the location loss, and a rollout of only
/// such steps leaves the location network as it was while the action policy still learns.
#[test]
fn locations_chosen_before_an_episode_start_leave_the_location_loss() {
    let device = Device::flex().autodiff();
    let m = model(&device);
    let cfg = config();
    let mut r = rollout(&m, 4, 16);
    // The flags of the frames after each step: the next step's start flags, then the last.
    r.finish(&[false, true, false, false]);
    assert!(
        (0..15).all(|t| (0..4).all(|e| !r.next_start(t, e))),
        "only t = 0 starts"
    );
    let last: Vec<bool> = (0..4).map(|e| r.next_start(15, e)).collect();
    assert_eq!(last, [false, true, false, false]);
    let run = |r: &Rollout| {
        let mut opt = Optimizers::new(&m, &cfg);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(2);
        ppo_update(m.clone(), &mut opt, r, &cfg, 1.0, 1, &mut rng).unwrap()
    };
    let (_, stats) = run(&r);
    assert!(
        (stats.loc_used_frac - 63.0 / 64.0).abs() < 1e-9,
        "{}",
        stats.loc_used_frac
    );

    // Every frame starts an episode, the ones after the rollout too.
    r.starts = vec![true; 64];
    r.finish(&[true; 4]);
    let (after, stats) = run(&r);
    assert_eq!((stats.loc_used_frac, stats.loc_loss), (0.0, 0.0));
    assert_eq!(stats.grad_norm_location, 0.0);
    let weights = |p: &burn::module::Param<burn::tensor::Tensor<2>>| {
        p.val().into_data().try_into_vec::<f32>().unwrap()
    };
    assert_eq!(
        weights(&after.location.locator_out.weight),
        weights(&m.location.locator_out.weight),
        "no location gradient"
    );
    assert_ne!(
        weights(&after.heads.actor.weight),
        weights(&m.heads.actor.weight),
        "the action policy still learns"
    );
}

/// The update reports both parameter groups' gradient norms, which make up the global one.
#[test]
fn the_update_reports_each_groups_gradient_norm() {
    let device = Device::flex().autodiff();
    let m = model(&device);
    let cfg = TrainConfig {
        update_epochs: 1,
        num_minibatches: 1,
        ..config()
    };
    let r = rollout(&m, 4, 16);
    let mut opt = Optimizers::new(&m, &cfg);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(2);
    let (_, s) = ppo_update(m, &mut opt, &r, &cfg, 1.0, 1, &mut rng).unwrap();
    assert!(
        s.grad_norm_main > 0.0 && s.grad_norm_location > 0.0,
        "{s:?}"
    );
    let total = (s.grad_norm_main.powi(2) + s.grad_norm_location.powi(2)).sqrt();
    assert!(
        (total - s.grad_norm).abs() < 1e-4 * s.grad_norm,
        "{total} vs {}",
        s.grad_norm
    );
}

/// Every float parameter of `model`, in visiting order.
fn parameters<M: Module>(model: &M) -> Vec<f32> {
    struct Collect(Vec<f32>);
    impl burn::module::ModuleVisitor for Collect {
        fn visit_float<const D: usize>(
            &mut self,
            param: &burn::module::Param<burn::tensor::Tensor<D>>,
        ) {
            let values: Vec<f32> = param.val().into_data().try_into_vec().unwrap();
            self.0.extend(values);
        }
    }
    let mut c = Collect(Vec::new());
    model.visit(&mut c);
    c.0
}

/// One update of `m` on `r` with the minibatch split into `shards`.
fn update_with_shards(m: &Gbac, r: &Rollout, shards: usize) -> (Vec<f32>, gbac_ppo::UpdateStats) {
    let mut cfg = config();
    cfg.num_minibatches = 1; // 4 sequences per minibatch
    cfg.update_shards = shards;
    let mut opt = Optimizers::new(m, &cfg);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(2);
    let (next, stats) = ppo_update(m.clone(), &mut opt, r, &cfg, 1.0, 1, &mut rng).unwrap();
    (parameters(&next), stats)
}

#[test]
fn a_minibatch_split_across_threads_updates_as_one_thread_does() {
    let device = Device::flex().autodiff();
    let m = model(&device);
    let r = rollout_in_chunks(&m, 4, 16, 2);
    let (one, s1) = update_with_shards(&m, &r, 1);
    for shards in [2, 3] {
        let (split, s) = update_with_shards(&m, &r, shards);
        let worst = one
            .iter()
            .zip(&split)
            .map(|(a, b)| (a - b).abs() / a.abs().max(1e-2))
            .fold(0.0f32, f32::max);
        assert!(
            worst < 1e-4,
            "{shards} shards: parameters differ by {worst} (relative)"
        );
        for (name, a, b) in [
            ("policy_loss", s1.policy_loss, s.policy_loss),
            ("loc_loss", s1.loc_loss, s.loc_loss),
            ("value_loss", s1.value_loss, s.value_loss),
            ("action_entropy", s1.action_entropy, s.action_entropy),
            ("loc_entropy", s1.loc_entropy, s.loc_entropy),
            ("action_approx_kl", s1.action_approx_kl, s.action_approx_kl),
            ("grad_norm", s1.grad_norm, s.grad_norm),
            ("loc_used_frac", s1.loc_used_frac, s.loc_used_frac),
        ] {
            assert!(
                (a - b).abs() <= 1e-4 * a.abs().max(1e-3),
                "{shards} shards: {name} {a} vs {b}"
            );
        }
        assert_eq!(
            (s1.action_clipfrac, s1.epochs),
            (s.action_clipfrac, s.epochs)
        );
    }
    // The split is fixed by the minibatch: the same shards give the same bits every time.
    assert_eq!(
        update_with_shards(&m, &r, 2).0,
        update_with_shards(&m, &r, 2).0
    );
}
