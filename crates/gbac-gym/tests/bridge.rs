//! The bridge against gymnasium: spaces, the paper's stack frame for frame against the same
//! stack in Python, seeding, batching, episode statistics, each wrapper's effect.

mod common;

use std::process::Command;

use gbac_envs::wrappers::GrayscaleMethod;
use gbac_envs::{Action, ActionSpace, Actions, Env, FrameShape, VecEnv};
use gbac_gym::{Backend, GymConfig, Python};

fn pong(python: &Python) -> GymConfig {
    GymConfig::atari("PongNoFrameskip-v4").with_python(python.executable())
}

#[test]
fn pong_spaces_follow_the_stack() {
    let Some(py) = common::python(Backend::Gymnasium) else {
        return;
    };
    let env = pong(&py).build_env().unwrap();
    assert_eq!(env.observation_spec(), FrameShape::new(1, 210, 160));
    assert_eq!(env.action_space(), &ActionSpace::Discrete(6));
    assert_eq!(
        env.action_meanings()[..2],
        ["NOOP".to_owned(), "FIRE".to_owned()]
    );
    let small = pong(&py).with_resize([84, 84]).build_env().unwrap();
    assert_eq!(small.observation_spec(), FrameShape::new(1, 84, 84));
    let game = pong(&py).build_game().unwrap();
    assert_eq!(game.observation_spec(), FrameShape::new(3, 210, 160));
}

/// The Rust stack over the worker gives the frames, rewards and episode ends of the
/// paper's stack run wholly in Python (gbac_worker.py's reference), OpenCV's grayscale
/// included.
#[test]
fn the_stack_equals_the_python_stack_frame_for_frame() {
    let Some(py) = common::python(Backend::Gymnasium) else {
        return;
    };
    let steps = 300;
    let dir = tempfile::tempdir().unwrap();
    let frames_path = dir.path().join("frames.bin");
    let out = Command::new(py.executable())
        .arg(Python::worker_script().unwrap())
        .args([
            "reference",
            "--seed",
            "11",
            "--steps",
            &steps.to_string(),
            "--out",
        ])
        .arg(&frames_path)
        .env("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let expected = std::fs::read(&frames_path).unwrap();
    let lines: Vec<serde_json::Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), steps);

    let mut env = pong(&py).build_env().unwrap();
    let len = env.observation_spec().len();
    assert_eq!(expected.len(), (steps + 1) * len);
    assert_eq!(
        env.reset(Some(11)).unwrap().observation,
        &expected[..len],
        "reset frame"
    );
    let mut nonzero = 0;
    for (t, line) in lines.iter().enumerate() {
        let step = env.step(Action::Discrete((7 * t + 3) % 6)).unwrap();
        assert_eq!(
            f64::from(step.reward),
            line["reward"].as_f64().unwrap(),
            "reward {t}"
        );
        assert_eq!(step.done(), line["done"].as_bool().unwrap(), "done {t}");
        nonzero += usize::from(step.reward != 0.0);
        let frame = if step.done() {
            env.reset(None).unwrap().observation.to_vec()
        } else {
            step.observation.to_vec()
        };
        assert!(
            frame == expected[(t + 1) * len..(t + 2) * len],
            "frame after step {t}"
        );
    }
    assert!(nonzero > 0, "300 steps of Pong score points");
}

/// Env `i` of a batch is seeded `seed + i`; the batched step (run ahead in the workers)
/// gives what a single env's step gives.
#[test]
fn batches_are_seeded_per_env_and_equal_single_envs() {
    let Some(py) = common::python(Backend::Gymnasium) else {
        return;
    };
    let mut batch = pong(&py).with_num_envs(3).with_workers(2).build().unwrap();
    assert_eq!(batch.num_workers(), 2);
    let mut single = pong(&py).build_env().unwrap();
    let len = batch.observation_spec().len();
    let first = batch.reset(40).unwrap().to_vec();
    assert_eq!(
        single.reset(Some(42)).unwrap().observation,
        &first[2 * len..]
    );
    assert_ne!(
        first[..len],
        first[len..2 * len],
        "different seeds, different no-ops"
    );
    for t in 0..200 {
        let actions = Actions::Discrete(vec![t % 6, (t + 1) % 6, (t * 5 + 2) % 6]);
        let step = batch.step(&actions).unwrap();
        let one = single.step(actions.get(2)).unwrap();
        assert_eq!(step.rewards[2], one.reward);
        assert_eq!(step.done(2), one.done());
        assert!(step.observations[2 * len..] == *one.observation, "step {t}");
    }
    // Reset reseeds: the same first frames again.
    assert_eq!(batch.reset(40).unwrap(), &first[..]);
}

/// Half the batch steps in its worker while the caller works on the other half; every env
/// stays on the trajectory the whole batch's step gives it.
#[test]
fn parts_begun_and_ended_step_like_the_whole_batch() {
    let Some(py) = common::python(Backend::Gymnasium) else {
        return;
    };
    common::parts_step_like_the_whole(pong(&py), 150);
}

/// The worker's episode statistics: the raw game's score and emulator frames, reported
/// on the step that ends it, through every wrapper of the stack.
#[test]
fn episode_statistics_cover_the_whole_raw_game() {
    let Some(py) = common::python(Backend::Gymnasium) else {
        return;
    };
    let mut game = pong(&py).build_game().unwrap();
    game.reset(Some(3)).unwrap();
    let (mut score, mut steps) = (0.0f64, 0u64);
    let stats = loop {
        let step = game.step(Action::Discrete(0)).unwrap();
        score += f64::from(step.reward);
        steps += 1;
        if step.done() {
            break step.info.episode.expect("statistics on the last step");
        }
        assert!(step.info.episode.is_none());
    };
    assert_eq!(stats.episode_return, score);
    assert_eq!(
        stats.episode_return, -21.0,
        "a still paddle loses every point"
    );
    // Four frames a step, plus 1..=30 no-ops at reset.
    assert!(
        stats.length > 4 * steps && stats.length <= 4 * steps + 30,
        "{stats:?} {steps}"
    );
}

/// SpaceInvaders: rewards clipped to their sign, a lost life ends an episode without
/// ending the game, FIRE pressed at reset.
#[test]
fn space_invaders_clips_rewards_and_ends_episodes_at_lost_lives() {
    let Some(py) = common::python(Backend::Gymnasium) else {
        return;
    };
    let config = GymConfig::atari("SpaceInvadersNoFrameskip-v4").with_python(py.executable());
    let mut env = config.build_env().unwrap();
    env.reset(Some(5)).unwrap();
    let lives = env.lives().unwrap();
    assert_eq!(lives, 3);
    let (mut clipped, mut life_ends) = (0, 0);
    for t in 0..3000 {
        let step = env.step(Action::Discrete(1 + t % 5)).unwrap();
        assert!(
            [-1.0, 0.0, 1.0].contains(&step.reward),
            "reward {}",
            step.reward
        );
        clipped += usize::from(step.reward == 1.0);
        if step.done() {
            if step.info.episode.is_some() {
                break;
            }
            life_ends += 1;
            assert!(env.lives().unwrap() < lives);
            env.reset(None).unwrap();
        }
    }
    assert!(
        clipped > 0,
        "SpaceInvaders scores 5 to 30 a hit: clipped to 1"
    );
    assert!(
        life_ends >= 1,
        "lost lives end episodes before the game ends"
    );
}

#[test]
fn rgb_frames_without_grayscale() {
    let Some(py) = common::python(Backend::Gymnasium) else {
        return;
    };
    let mut config = pong(&py);
    config.grayscale = None;
    let mut env = config.build_env().unwrap();
    assert_eq!(env.observation_spec(), FrameShape::new(3, 210, 160));
    let frame = env.reset(Some(1)).unwrap().observation.to_vec();
    let mut gray = GymConfig {
        grayscale: Some(GrayscaleMethod::OpenCv),
        ..config
    }
    .build_env()
    .unwrap();
    let g = gray.reset(Some(1)).unwrap().observation.to_vec();
    let plane = 210 * 160;
    let mut expect = vec![0; plane];
    gbac_envs::wrappers::gray_plane(
        GrayscaleMethod::OpenCv,
        &frame[..plane],
        &frame[plane..2 * plane],
        &frame[2 * plane..],
        &mut expect,
    );
    assert_eq!(g, expect);
}

/// CarRacing: 96x96 gray, continuous actions clipped in the worker (NaN to 0), episode
/// statistics over the agent steps, truncation after 1000 frames (250 steps of 4).
#[test]
fn car_racing_steps_to_its_time_limit() {
    let Some(py) = common::python(Backend::Gymnasium) else {
        return;
    };
    let config = GymConfig::car_racing().with_python(py.executable());
    let mut env = config.build_env().unwrap();
    assert_eq!(env.observation_spec(), FrameShape::new(1, 96, 96));
    assert_eq!(env.action_space().dim(), 3);
    env.reset(Some(2)).unwrap();
    let mut steps = 0;
    let stats = loop {
        let step = env
            .step(Action::Continuous(&[f32::NAN, 2.0, -1.0]))
            .unwrap();
        assert!(step.reward.is_finite());
        steps += 1;
        if step.done() {
            assert!(step.truncated || step.terminated);
            break step.info.episode.unwrap();
        }
    };
    assert_eq!(stats.length, steps);
    assert!(steps <= 250, "{steps}");
    assert!(
        env.step(Action::Continuous(&[0.0, 0.0])).is_err(),
        "wrong length"
    );
}

/// The worker's max-and-skip equals gbac-envs' `MaxAndSkip` run in Rust over the raw game
/// (one emulator frame per message).
#[test]
fn the_workers_max_and_skip_equals_the_rust_wrapper() {
    let Some(py) = common::python(Backend::Gymnasium) else {
        return;
    };
    let mut config = pong(&py);
    config.noop_max = 0;
    let mut pooled = config.build_game().unwrap();
    config.frame_skip = 1;
    let raw = config.build_game().unwrap();
    let mut rust = gbac_envs::wrappers::MaxAndSkip::new(raw, 4).unwrap();
    assert_eq!(
        pooled.reset(Some(9)).unwrap().observation,
        rust.reset(Some(9)).unwrap().observation
    );
    let mut differs_from_last = 0;
    for t in 0..400 {
        let action = Action::Discrete((t * 5 + 1) % 6);
        let a = pooled.step(action).unwrap();
        let (frame, reward, done) = (a.observation.to_vec(), a.reward, a.done());
        let b = rust.step(action).unwrap();
        assert_eq!((reward, done), (b.reward, b.done()), "step {t}");
        assert!(frame == b.observation, "frame {t}");
        differs_from_last += usize::from(frame != rust.inner().frame());
        if done {
            break;
        }
    }
    assert!(
        differs_from_last > 0,
        "pooling shows: the ball moves between the last two frames"
    );
}

/// gymnasium's Atari games save and restore exactly, through the whole Rust stack and the
/// batch: a restored batch steps on as the original does (what exact resume needs).
#[test]
fn atari_batches_save_and_restore_exactly() {
    let Some(py) = common::python(Backend::Gymnasium) else {
        return;
    };
    let config = pong(&py).with_num_envs(3).with_workers(2);
    let actions = |t: usize| Actions::Discrete(vec![t % 6, (t * 5 + 1) % 6, (t * 3 + 2) % 6]);
    common::saved_batch_steps_on_like_the_original(&config, &actions, 60, 200);
}

/// Box2D CarRacing cannot clone its state: the worker replays it (the seed of its last reset
/// and the actions since), and the restored batch steps on as the original does, across the
/// episode's end (at 250 steps) where the next reset's seed comes from the saved stream.
#[test]
fn car_racing_batches_save_and_restore_exactly_by_replay() {
    let Some(py) = common::python(Backend::Gymnasium) else {
        return;
    };
    let config = GymConfig::car_racing()
        .with_python(py.executable())
        .with_num_envs(1);
    common::saved_batch_steps_on_like_the_original(&config, &common::car_actions(1), 245, 10);
    // What its Rust wrappers learn (the return normaliser's statistics) can also be kept
    // apart from the games.
    let mut car = config.build().unwrap();
    car.reset(1).unwrap();
    let statistics = car
        .save_statistics()
        .expect("CarRacing normalises its returns");
    car.load_statistics(&statistics).unwrap();
    assert_eq!(car.save_statistics(), Some(statistics));
}
