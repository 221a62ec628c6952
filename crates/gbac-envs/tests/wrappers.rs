//! Each wrapper against a hand computation on a scripted env.

use approx::assert_relative_eq;
use gbac_envs::testing::{RecordedAction, ScriptedEnv};
use gbac_envs::wrappers::{
    ClipAction, ClipReward, EpisodeStatistics, EpisodicLife, FireReset, FrameStack, Grayscale,
    GrayscaleMethod, MaxAndSkip, NoopReset, NormalizeReward, ObservationNormalizer, RunningMeanStd,
    TimeLimit, gray_plane, has_fire_action,
};
use gbac_envs::{Action, ActionSpace, Env, EnvError, FrameShape};

fn spec() -> FrameShape {
    FrameShape::new(1, 2, 3)
}

fn frame(episode: u64, t: u64) -> Vec<u8> {
    (0..spec().len())
        .map(|i| ScriptedEnv::frame_at(episode, t, i))
        .collect()
}

const NOOP: Action<'static> = Action::Discrete(0);

#[test]
fn episode_statistics_report_the_whole_episode_once() {
    let env = ScriptedEnv::new(spec(), 4).with_rewards(vec![1.0, -0.5, 2.0]);
    let mut env = EpisodeStatistics::new(env);
    env.reset(Some(0)).unwrap();
    for _ in 0..3 {
        assert_eq!(env.step(NOOP).unwrap().info.episode, None);
    }
    let last = env.step(NOOP).unwrap();
    assert!(last.terminated);
    let stats = last.info.episode.unwrap();
    // 1 - 0.5 + 2 + 1
    assert_relative_eq!(stats.episode_return, 3.5);
    assert_eq!(stats.length, 4);
    // A fresh count after the reset.
    env.reset(None).unwrap();
    for _ in 0..3 {
        env.step(NOOP).unwrap();
    }
    assert_eq!(env.step(NOOP).unwrap().info.episode.unwrap().length, 4);
}

#[test]
fn episode_statistics_see_the_whole_game_through_episodic_life() {
    // 3 lives, one lost every 2 game steps: the game lasts 6 steps of the scripted env,
    // counting the no-op that each reset after a lost life plays.
    let env = ScriptedEnv::new(spec(), 100).with_lives(3, 2);
    let mut env = EpisodicLife::new(EpisodeStatistics::new(env));
    env.reset(Some(1)).unwrap();
    let mut life_ends = 0;
    let stats = loop {
        let step = env.step(NOOP).unwrap();
        if step.terminated {
            life_ends += 1;
            if let Some(stats) = step.info.episode {
                break stats;
            }
            env.reset(None).unwrap();
        }
    };
    // Lives lost at game steps 2 and 4 end the agent's episodes; the game's statistics come
    // once, when it is over at step 6.
    assert_eq!(life_ends, 3);
    assert!(env.was_real_done());
    assert_eq!(stats.length, 6);
    assert_relative_eq!(stats.episode_return, 6.0);
    assert_eq!(env.inner().inner().episodes(), 1);
}

#[test]
fn episodic_life_resets_the_game_only_when_it_is_over() {
    let env = ScriptedEnv::new(spec(), 100).with_lives(2, 3);
    let mut env = EpisodicLife::new(env);
    env.reset(Some(9)).unwrap();
    assert_eq!(env.inner().episodes(), 1);
    env.step(NOOP).unwrap();
    env.step(NOOP).unwrap();
    let lost = env.step(NOOP).unwrap(); // t = 3: 2 -> 1 lives
    assert!(lost.terminated && !env.was_real_done());
    // The reset after a lost life plays one no-op instead of restarting the game.
    let reset = env.reset(None).unwrap();
    assert_eq!(reset.observation, &frame(1, 4)[..]);
    assert_eq!(env.inner().episodes(), 1);
    assert_eq!(env.inner().actions.len(), 4);
    env.step(NOOP).unwrap();
    let over = env.step(NOOP).unwrap(); // t = 6: 0 lives, the game is over
    assert!(over.terminated && env.was_real_done());
    env.reset(None).unwrap();
    assert_eq!(env.inner().episodes(), 2);
    // A seed always restarts the game.
    env.step(NOOP).unwrap();
    env.reset(Some(3)).unwrap();
    assert_eq!(env.inner().episodes(), 3);
    assert_eq!(env.inner().seeds, vec![Some(9), None, Some(3)]);
}

#[test]
fn noop_reset_plays_between_one_and_noop_max_noops_reproducibly() {
    let make = || {
        let env =
            ScriptedEnv::new(spec(), 1000).with_action_meanings(&["NOOP", "FIRE", "LEFT", "RIGHT"]);
        NoopReset::new(env, 30).unwrap()
    };
    let mut counts = Vec::new();
    let mut env = make();
    for episode in 0..200u64 {
        let before = env.inner().actions.len();
        let seed = (episode == 0).then_some(5);
        let reset = env.reset(seed).unwrap();
        let reset_frame = reset.observation.to_vec();
        let noops = env.inner().actions.len() - before;
        assert!((1..=30).contains(&noops), "{noops}");
        // The observation is the frame after the last no-op.
        assert_eq!(reset_frame, frame(episode + 1, noops as u64));
        counts.push(noops);
    }
    assert!(
        env.inner()
            .actions
            .iter()
            .all(|a| *a == RecordedAction::Discrete(0))
    );
    // Every count from 1 to 30 shows up over 200 resets, and the draw is reproducible.
    for n in 1..=30 {
        assert!(counts.contains(&n), "{n} no-ops never drawn");
    }
    let mut again = make();
    let replay: Vec<_> = (0..200u64)
        .map(|e| {
            let before = again.inner().actions.len();
            again.reset((e == 0).then_some(5)).unwrap();
            again.inner().actions.len() - before
        })
        .collect();
    assert_eq!(counts, replay);
}

#[test]
fn noop_reset_restarts_an_episode_that_ends_during_the_noops() {
    let env = ScriptedEnv::new(spec(), 2);
    let mut env = NoopReset::new(env, 30).unwrap();
    for seed in 0..20 {
        let reset = env.reset(Some(seed)).unwrap().observation.to_vec();
        let t = env.inner().t();
        assert!(t < 2);
        assert_eq!(reset, frame(env.inner().episodes(), t));
    }
}

#[test]
fn noop_reset_refuses_envs_whose_action_zero_is_not_noop() {
    let env = ScriptedEnv::new(spec(), 5).with_action_meanings(&["FIRE", "NOOP"]);
    let err = NoopReset::new(env, 30).unwrap_err();
    assert!(err.to_string().contains("action 0 to be NOOP"), "{err}");
    let env = ScriptedEnv::new(spec(), 5)
        .with_action_space(ActionSpace::continuous(vec![0.0], vec![1.0]).unwrap());
    assert!(NoopReset::new(env, 30).is_err());
    assert!(NoopReset::new(ScriptedEnv::new(spec(), 5), 0).is_err());
}

#[test]
fn max_and_skip_repeats_the_action_sums_rewards_and_pools_the_last_two_frames() {
    let env = ScriptedEnv::new(spec(), 100).with_rewards(vec![1.0, 2.0, 3.0, 4.0, 5.0]);
    let mut env = MaxAndSkip::new(env, 4).unwrap();
    env.reset(Some(0)).unwrap();
    let step = env.step(Action::Discrete(3)).unwrap();
    assert_relative_eq!(step.reward, 10.0);
    let want: Vec<u8> = frame(1, 3)
        .iter()
        .zip(&frame(1, 4))
        .map(|(a, b)| *a.max(b))
        .collect();
    assert_eq!(step.observation, &want[..]);
    assert_eq!(env.inner().actions, vec![RecordedAction::Discrete(3); 4]);
    let step = env.step(Action::Discrete(1)).unwrap();
    assert_relative_eq!(step.reward, 5.0 + 1.0 + 2.0 + 3.0);
}

#[test]
fn max_and_skip_stops_at_the_end_of_an_episode_and_returns_its_final_frame() {
    // Episode of 5 steps: the second call ends after one repeat.
    let env = ScriptedEnv::new(spec(), 5).with_rewards(vec![1.0]);
    let mut env = MaxAndSkip::new(env, 4).unwrap();
    env.reset(Some(0)).unwrap();
    env.step(NOOP).unwrap();
    let step = env.step(NOOP).unwrap();
    assert!(step.terminated);
    assert_relative_eq!(step.reward, 1.0);
    assert_eq!(step.observation, &frame(1, 5)[..]);
    assert_eq!(env.inner().actions.len(), 5);
}

#[test]
fn fire_reset_presses_fire_then_action_two() {
    let env =
        ScriptedEnv::new(spec(), 100).with_action_meanings(&["NOOP", "FIRE", "RIGHT", "LEFT"]);
    assert!(has_fire_action(&env));
    let mut env = FireReset::new(env).unwrap();
    let reset = env.reset(Some(2)).unwrap().observation.to_vec();
    assert_eq!(reset, frame(1, 2));
    assert_eq!(
        env.inner().actions,
        vec![RecordedAction::Discrete(1), RecordedAction::Discrete(2)]
    );
    let without = ScriptedEnv::new(spec(), 100).with_action_meanings(&["NOOP", "RIGHT", "LEFT"]);
    assert!(!has_fire_action(&without));
    let err = FireReset::new(without).unwrap_err();
    assert!(err.to_string().contains("FIRE as action 1"), "{err}");
}

#[test]
fn clip_reward_keeps_only_the_sign() {
    let env = ScriptedEnv::new(spec(), 100).with_rewards(vec![3.5, -0.2, 0.0, 1e-9, f32::NAN]);
    let mut env = ClipReward::new(env);
    env.reset(None).unwrap();
    let rewards: Vec<f32> = (0..5).map(|_| env.step(NOOP).unwrap().reward).collect();
    assert_eq!(&rewards[..4], &[1.0, -1.0, 0.0, 1.0]);
    assert!(rewards[4].is_nan());
}

#[test]
fn time_limit_truncates_and_resets_its_count() {
    let mut env = TimeLimit::new(ScriptedEnv::new(spec(), 100), 3).unwrap();
    for _ in 0..2 {
        env.reset(None).unwrap();
        let flags: Vec<(bool, bool)> = (0..3)
            .map(|_| {
                let s = env.step(NOOP).unwrap();
                (s.terminated, s.truncated)
            })
            .collect();
        assert_eq!(flags, vec![(false, false), (false, false), (false, true)]);
    }
    assert!(TimeLimit::new(ScriptedEnv::new(spec(), 1), 0).is_err());
}

#[test]
fn frame_stack_keeps_the_last_k_frames_oldest_first() {
    let mut env = FrameStack::new(ScriptedEnv::new(spec(), 100), 3).unwrap();
    assert_eq!(env.observation_spec(), FrameShape::new(3, 2, 3));
    let reset = env.reset(None).unwrap().observation.to_vec();
    assert_eq!(reset, [frame(1, 0), frame(1, 0), frame(1, 0)].concat());
    env.step(NOOP).unwrap();
    let obs = env.step(NOOP).unwrap().observation.to_vec();
    assert_eq!(obs, [frame(1, 0), frame(1, 1), frame(1, 2)].concat());
    let obs = env.step(NOOP).unwrap().observation.to_vec();
    assert_eq!(obs, [frame(1, 1), frame(1, 2), frame(1, 3)].concat());
}

#[test]
fn grayscale_converts_rgb_planes_and_refuses_other_shapes() {
    let rgb = FrameShape::new(3, 2, 3);
    let mut env = Grayscale::new(ScriptedEnv::new(rgb, 10), GrayscaleMethod::OpenCv).unwrap();
    assert_eq!(env.observation_spec(), FrameShape::new(1, 2, 3));
    let gray = env.reset(None).unwrap().observation.to_vec();
    let planes: Vec<u8> = (0..18).map(|i| ScriptedEnv::frame_at(1, 0, i)).collect();
    // By hand, pixel 0: R = 31, G = 37, B = 43.
    assert_eq!(&planes[..1], &[31]);
    assert_eq!((planes[6], planes[12]), (37, 43));
    // (31 * 9798 + 37 * 19235 + 43 * 3735 + 16384) >> 15 = 36
    assert_eq!(gray[0], 36);
    let mut want = [0u8; 6];
    gray_plane(
        GrayscaleMethod::OpenCv,
        &planes[..6],
        &planes[6..12],
        &planes[12..],
        &mut want,
    );
    assert_eq!(gray, want);
    let err = Grayscale::new(ScriptedEnv::new(spec(), 10), GrayscaleMethod::OpenCv).unwrap_err();
    assert!(err.to_string().contains("3 channels"), "{err}");
}

#[test]
fn gymnasium_grayscale_uses_its_weights_and_truncates() {
    let mut out = [0u8; 3];
    gray_plane(
        GrayscaleMethod::Gymnasium,
        &[255, 100, 1],
        &[255, 50, 2],
        &[255, 0, 3],
        &mut out,
    );
    // 255 * 0.2125 + 255 * 0.7154 + 255 * 0.0721 = 255.00000000000003 in f64 -> 255;
    // 100 * 0.2125 + 50 * 0.7154 = 57.02 -> 57; 0.2125 + 1.4308 + 0.2163 = 1.8596 -> 1.
    assert_eq!(out, [255, 57, 1]);
}

#[test]
fn clip_action_clips_and_maps_nan_to_zero() {
    let space = ActionSpace::continuous(vec![-1.0, 0.0, 0.0], vec![1.0, 1.0, 1.0]).unwrap();
    let env = ScriptedEnv::new(spec(), 10).with_action_space(space);
    let mut env = ClipAction::new(env);
    env.reset(None).unwrap();
    env.step(Action::Continuous(&[-3.0, f32::NAN, 0.25]))
        .unwrap();
    env.step(Action::Continuous(&[f32::INFINITY, -0.5, 7.0]))
        .unwrap();
    assert_eq!(
        env.inner().actions,
        vec![
            RecordedAction::Continuous(vec![-1.0, 0.0, 0.25]),
            RecordedAction::Continuous(vec![1.0, 0.0, 1.0]),
        ]
    );
    // Without the wrapper the same action is an error naming it.
    let space = ActionSpace::continuous(vec![-1.0], vec![1.0]).unwrap();
    let mut raw = ScriptedEnv::new(spec(), 10).with_action_space(space);
    raw.reset(None).unwrap();
    assert!(matches!(
        raw.step(Action::Continuous(&[f32::NAN])),
        Err(EnvError::InvalidAction { .. })
    ));
}

#[test]
fn running_mean_std_merges_batches_like_one_pass() {
    // Two batches merged equal the statistics of all samples at once (up to the pseudo-count).
    let samples = [1.0, 4.0, -2.0, 8.0, 0.5, 3.0, 3.0];
    let mut merged = RunningMeanStd::new(1);
    merged.update(&samples[..3], 3);
    merged.update(&samples[3..], 4);
    let n = samples.len() as f64;
    let mean = samples.iter().sum::<f64>() / n;
    let var = samples.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    assert_relative_eq!(merged.mean()[0], mean, max_relative = 1e-4);
    assert_relative_eq!(merged.var()[0], var, max_relative = 1e-4);
    assert_relative_eq!(merged.count(), n + 1e-4);
}

#[test]
fn observation_normalizer_standardises_per_pixel_and_clips_at_ten() {
    let mut norm = ObservationNormalizer::new(2);
    let mut out = [0.0f32; 2];
    // The first frame: mean ~ frame, var ~ 0 + prior; pixel values are then ~0.
    norm.normalize(&[200, 0], 1, true, &mut out);
    // Hand computation for pixel 0: count 1e-4 + 1, mean = 200 / 1.0001,
    // var = (1e-4 * 1 + 200^2 * 1e-4 / 1.0001) / 1.0001.
    let mean = 200.0 / 1.0001;
    let var = (1e-4 + 200.0f64 * 200.0 * 1e-4 / 1.0001) / 1.0001;
    assert_relative_eq!(norm.stats().mean()[0], mean, max_relative = 1e-12);
    assert_relative_eq!(norm.stats().var()[0], var, max_relative = 1e-12);
    assert_relative_eq!(
        out[0],
        ((200.0 - mean) / (var + 1e-8).sqrt()) as f32,
        max_relative = 1e-5
    );
    // Far from the statistics, values are clipped; without update they stay frozen.
    let frozen = norm.stats().clone();
    norm.normalize(&[0, 255], 1, false, &mut out);
    assert_eq!(out, [-10.0, 10.0]);
    assert_eq!(norm.stats(), &frozen);
}

#[test]
fn normalize_reward_scales_by_the_discounted_return_std_and_clips() {
    let env = ScriptedEnv::new(spec(), 3).with_rewards(vec![1.0, 2.0, 3.0]);
    let mut env = NormalizeReward::new(env, 0.5).unwrap();
    env.reset(None).unwrap();
    let mut by_hand = RunningMeanStd::new(1);
    let mut g = 0.0f64;
    for (t, r) in [1.0, 2.0, 3.0].into_iter().enumerate() {
        let step = env.step(NOOP).unwrap();
        assert_eq!(step.terminated, t == 2);
        // gymnasium: G <- G * gamma * (1 - terminated) + r, with this step's flag.
        let keep = if step.terminated { 0.0 } else { 1.0 };
        g = g * 0.5 * keep + r;
        by_hand.update(&[g], 1);
        let want = r / (by_hand.var()[0] + 1e-8).sqrt();
        assert_relative_eq!(
            step.reward,
            (want as f32).clamp(-10.0, 10.0),
            max_relative = 1e-6
        );
    }
    // So the terminal step's G is its reward alone (3), and the next episode continues from it.
    assert_relative_eq!(g, 3.0);
    env.reset(None).unwrap();
    env.step(NOOP).unwrap();
    by_hand.update(&[3.0 * 0.5 + 1.0], 1);
    assert_relative_eq!(env.stats().var()[0], by_hand.var()[0], max_relative = 1e-12);
    assert!(NormalizeReward::new(ScriptedEnv::new(spec(), 3), 1.5).is_err());
}

#[test]
fn normalize_reward_clips_at_ten() {
    // 300 zero rewards, then a reward of 1: with gamma 0 the return variance is ~1/301, so
    // the scaled reward, ~17, is clipped to 10.
    let mut rewards = vec![0.0; 300];
    rewards.push(1.0);
    let env = ScriptedEnv::new(spec(), 1000).with_rewards(rewards);
    let mut env = NormalizeReward::new(env, 0.0).unwrap();
    env.reset(None).unwrap();
    for _ in 0..300 {
        assert_eq!(env.step(NOOP).unwrap().reward, 0.0);
    }
    assert_eq!(env.step(NOOP).unwrap().reward, 10.0);
}

/// A game that cannot be saved (as envpool's and Box2D's): the return normaliser's
/// statistics still can, through the wrappers around it, and a fresh stack takes them over.
#[test]
fn the_return_normalisers_statistics_outlive_an_unsavable_game() {
    let stack = || {
        let env = ScriptedEnv::new(spec(), 5).with_rewards(vec![1.0, -2.0, 0.5]);
        FrameStack::new(
            NormalizeReward::new(EpisodeStatistics::new(env), 0.99).unwrap(),
            2,
        )
        .unwrap()
    };
    let mut env = stack();
    env.reset(Some(1)).unwrap();
    for _ in 0..12 {
        env.step(NOOP).unwrap();
    }
    assert!(
        env.save_state().is_none(),
        "the scripted game cannot be saved"
    );
    let saved = env
        .save_statistics()
        .expect("NormalizeReward keeps statistics");
    let mut next = stack();
    assert_ne!(next.inner().stats(), env.inner().stats());
    next.load_statistics(&saved).unwrap();
    assert_eq!(next.inner().stats(), env.inner().stats());
    // The next rewards are scaled the same from there on.
    next.reset(Some(2)).unwrap();
    let mut twin = stack();
    twin.load_statistics(&saved).unwrap();
    twin.reset(Some(2)).unwrap();
    for _ in 0..4 {
        assert_eq!(
            next.step(NOOP).unwrap().reward,
            twin.step(NOOP).unwrap().reward
        );
    }

    // A stack without statistics has none, refuses some, and the wrong bytes are an error.
    let mut plain = EpisodeStatistics::new(ScriptedEnv::new(spec(), 5));
    assert!(plain.save_statistics().is_none());
    assert!(matches!(
        plain.load_statistics(&saved),
        Err(EnvError::State(_))
    ));
    assert!(matches!(
        next.load_statistics(b"xx"),
        Err(EnvError::State(_))
    ));
}
