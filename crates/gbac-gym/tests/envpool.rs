//! The envpool backend behind the same traits and the same stack.

mod common;

use gbac_envs::{Action, ActionSpace, Actions, Env, FrameShape, VecEnv};
use gbac_gym::{Backend, GymConfig};

#[test]
fn envpool_pong_has_the_same_spaces_and_plays_whole_games() {
    let Some(py) = common::python(Backend::Envpool) else {
        return;
    };
    let config = GymConfig::atari("PongNoFrameskip-v4")
        .with_backend(Backend::Envpool)
        .with_python(py.executable());
    let mut envs = config.clone().with_num_envs(2).build().unwrap();
    assert_eq!(envs.observation_spec(), FrameShape::new(1, 210, 160));
    assert_eq!(envs.action_space(), &ActionSpace::Discrete(6));
    assert_eq!(envs.envs()[0].action_meanings()[1], "FIRE");
    let first = envs.reset(3).unwrap().to_vec();
    assert_eq!(envs.reset(3).unwrap(), &first[..], "seeded resets repeat");
    let mut games = 0;
    for _ in 0..1200 {
        let step = envs.step(&Actions::Discrete(vec![0, 0])).unwrap();
        for (i, info) in step.infos.iter().enumerate() {
            if let Some(stats) = info.episode {
                assert!(step.done(i));
                assert_eq!(
                    stats.episode_return, -21.0,
                    "a still paddle loses every point"
                );
                assert!(stats.length > 2000, "{stats:?}: emulator frames");
                games += 1;
            }
        }
        assert!(step.rewards.iter().all(|r| [-1.0, 0.0, 1.0].contains(r)));
    }
    assert!(games >= 2, "both envs finished a game");
}

/// envpool's games step in the same workers: halves of the batch overlap the same way.
#[test]
fn envpool_parts_step_like_the_whole_batch() {
    let Some(py) = common::python(Backend::Envpool) else {
        return;
    };
    let config = GymConfig::atari("PongNoFrameskip-v4")
        .with_backend(Backend::Envpool)
        .with_python(py.executable());
    common::parts_step_like_the_whole(config, 100);
}

#[test]
fn envpool_car_racing_steps_to_its_time_limit() {
    let Some(py) = common::python(Backend::Envpool) else {
        return;
    };
    let config = GymConfig::car_racing()
        .with_backend(Backend::Envpool)
        .with_python(py.executable());
    let mut env = config.build_env().unwrap();
    assert_eq!(env.observation_spec(), FrameShape::new(1, 96, 96));
    env.reset(Some(1)).unwrap();
    let mut steps = 0;
    let stats = loop {
        let step = env.step(Action::Continuous(&[0.0, 0.3, f32::NAN])).unwrap();
        steps += 1;
        if step.done() {
            break step.info.episode.unwrap();
        }
    };
    assert_eq!(stats.length, steps);
    assert!(steps <= 250);
}

/// envpool's CarRacing is restored by replay too, across its episode's end.
#[test]
fn envpool_car_racing_batches_save_and_restore_exactly_by_replay() {
    let Some(py) = common::python(Backend::Envpool) else {
        return;
    };
    let config = GymConfig::car_racing()
        .with_backend(Backend::Envpool)
        .with_python(py.executable())
        .with_num_envs(2);
    common::saved_batch_steps_on_like_the_original(&config, &common::car_actions(2), 245, 10);
}

/// envpool's Atari games are restored by replay from their last seeded reset: saved after
/// each env has finished games (so the replay crosses the unseeded resets between them),
/// a batch steps on frame for frame through another game's end.
#[test]
fn envpool_pong_batches_save_and_restore_exactly_by_replay() {
    let Some(py) = common::python(Backend::Envpool) else {
        return;
    };
    let config = GymConfig::atari("PongNoFrameskip-v4")
        .with_backend(Backend::Envpool)
        .with_python(py.executable())
        .with_num_envs(2);
    let actions = |t: usize| Actions::Discrete(vec![(t / 5) % 6, (t / 3 + 2) % 6]);
    common::saved_batch_steps_on_like_the_original(&config, &actions, 1400, 800);
}

#[test]
fn envpool_unknown_ids_name_close_matches() {
    let Some(py) = common::python(Backend::Envpool) else {
        return;
    };
    let err = GymConfig::atari("Pongg-v5")
        .with_backend(Backend::Envpool)
        .with_python(py.executable())
        .build_game()
        .unwrap_err()
        .to_string();
    assert!(err.contains("unknown envpool env id 'Pongg-v5'"), "{err}");
    assert!(err.contains("Pong-v5"), "{err}");
}
