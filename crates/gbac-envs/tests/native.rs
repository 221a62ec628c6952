//! The native tasks: determinism, rules, reference returns, errors.

use gbac_envs::native::{Catch, CatchConfig, Cue, CueConfig, Pursuit, PursuitConfig};
use gbac_envs::{Action, ActionSpace, Env, EnvError, FrameShape};
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};

/// Plays one episode with `policy` and returns its return and length.
fn play<E: Env>(env: &mut E, seed: u64, mut policy: impl FnMut(&E) -> Vec<f32>) -> (f64, u64) {
    env.reset(Some(seed)).unwrap();
    let (mut ret, mut len) = (0.0, 0);
    loop {
        let a = policy(env);
        let action = if env.action_space().is_discrete() {
            Action::Discrete(a[0] as usize)
        } else {
            Action::Continuous(&a)
        };
        let step = env.step(action).unwrap();
        ret += f64::from(step.reward);
        len += 1;
        if step.done() {
            return (ret, len);
        }
    }
}

fn mean_return<E: Env>(env: &mut E, episodes: u64, mut policy: impl FnMut(&E) -> Vec<f32>) -> f64 {
    (0..episodes)
        .map(|s| play(env, s, &mut policy).0)
        .sum::<f64>()
        / episodes as f64
}

#[test]
fn catch_reference_returns_random_and_oracle() {
    let mut env = Catch::new(CatchConfig::default()).unwrap();
    let oracle = mean_return(&mut env, 50, |e| vec![e.oracle_action() as f32]);
    assert_eq!(oracle, 10.0);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
    let random = mean_return(&mut env, 500, |_| vec![rng.random_range(0..3) as f32]);
    println!("Catch (default) over 10 balls: oracle {oracle}, random {random:.2}");
    assert!((-8.2..=-7.0).contains(&random), "random policy {random}");
    // Staying still is no better than random.
    let still = mean_return(&mut env, 500, |_| vec![0.0]);
    println!("Catch (default), paddle never moves: {still:.2}");
    assert!(still < -6.0, "{still}");
}

#[test]
fn catch_episode_is_num_balls_landings() {
    let config = CatchConfig::default();
    let mut env = Catch::new(config).unwrap();
    let (_, len) = play(&mut env, 0, |_| vec![0.0]);
    assert_eq!(len, 10 * config.steps_per_ball() as u64);
    assert_eq!(config.steps_per_ball(), 68);
}

#[test]
fn catch_renders_ball_paddle_and_distractors() {
    let config = CatchConfig {
        distractors: 3,
        ..CatchConfig::default()
    };
    let mut env = Catch::new(config).unwrap();
    let frame = env.reset(Some(4)).unwrap().observation.to_vec();
    assert_eq!(env.observation_spec(), FrameShape::new(1, 210, 160));
    let count = |v: u8| frame.iter().filter(|&&p| p == v).count();
    // Ball 4x4 + paddle 16x4 bright; three 4x4 dim distractors (they may overlap).
    assert_eq!(count(255), 16 + 64);
    assert!((1..=48).contains(&count(96)));
    let [r, c] = env.ball();
    assert_eq!(frame[r * 160 + c], 255);
    let paddle = env.paddle_col();
    assert_eq!(frame[209 * 160 + paddle], 255);
    // LEFT moves the paddle by paddle_speed.
    env.step(Action::Discrete(1)).unwrap();
    assert_eq!(env.paddle_col(), paddle - 4);
    assert_eq!(env.action_meanings(), vec!["NOOP", "LEFT", "RIGHT"]);
}

#[test]
fn native_tasks_are_deterministic_under_a_seed() {
    let trace = |seed: u64| {
        let mut env = Catch::new(CatchConfig {
            distractors: 2,
            ..CatchConfig::default()
        })
        .unwrap();
        let mut frames = vec![env.reset(Some(seed)).unwrap().observation.to_vec()];
        for t in 0..150 {
            let s = env.step(Action::Discrete(t % 3)).unwrap();
            frames.push(s.observation.to_vec());
        }
        frames
    };
    assert_eq!(trace(11), trace(11));
    assert_ne!(trace(11), trace(12));

    let trace = |seed: u64| {
        let mut env = Pursuit::new(PursuitConfig::default()).unwrap();
        let mut out = vec![env.reset(Some(seed)).unwrap().observation.to_vec()];
        for t in 0..50 {
            let a = [(t as f32 * 0.1).sin(), 0.5];
            let s = env.step(Action::Continuous(&a)).unwrap();
            out.push(s.observation.to_vec());
            out.push(s.reward.to_le_bytes().to_vec());
        }
        out
    };
    assert_eq!(trace(3), trace(3));
    assert_ne!(trace(3), trace(4));
}

#[test]
fn reset_without_a_seed_continues_the_stream() {
    let mut a = Catch::new(CatchConfig::default()).unwrap();
    let mut b = Catch::new(CatchConfig::default()).unwrap();
    a.reset(Some(5)).unwrap();
    b.reset(Some(5)).unwrap();
    let next_a = a.reset(None).unwrap().observation.to_vec();
    let next_b = b.reset(None).unwrap().observation.to_vec();
    assert_eq!(next_a, next_b);
    let first = b.reset(Some(5)).unwrap().observation.to_vec();
    assert_ne!(next_a, first, "a seedless reset draws a new ball");
}

#[test]
fn pursuit_reference_returns_random_and_oracle() {
    let mut env = Pursuit::new(PursuitConfig::default()).unwrap();
    let oracle = mean_return(&mut env, 100, |e| e.oracle_action().to_vec());
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(2);
    let random = mean_return(&mut env, 100, |_| {
        vec![rng.random_range(-1.0..=1.0), rng.random_range(-1.0..=1.0)]
    });
    println!("Pursuit (default) over 200 steps: oracle {oracle:.2}, random {random:.2}");
    assert!((-7.0..=-4.0).contains(&oracle), "oracle {oracle}");
    assert!((-80.0..=-64.0).contains(&random), "random {random}");
    let (_, len) = play(&mut env, 0, |_| vec![0.0, 0.0]);
    assert_eq!(len, 200);
}

#[test]
fn pursuit_episode_is_truncated_not_terminated() {
    let mut env = Pursuit::new(PursuitConfig {
        max_steps: 3,
        ..PursuitConfig::default()
    })
    .unwrap();
    env.reset(Some(0)).unwrap();
    for t in 1..=3 {
        let s = env.step(Action::Continuous(&[0.0, 0.0])).unwrap();
        assert!(!s.terminated);
        assert_eq!(s.truncated, t == 3);
        assert!((-1.0..=0.0).contains(&s.reward));
    }
    // Stepping a finished episode is an error until the next reset.
    assert_eq!(
        env.step(Action::Continuous(&[0.0, 0.0])).unwrap_err(),
        EnvError::NotReset
    );
}

#[test]
fn actions_outside_the_space_are_errors_naming_value_and_space() {
    let mut catch = Catch::new(CatchConfig::default()).unwrap();
    assert_eq!(
        catch.step(Action::Discrete(0)).unwrap_err(),
        EnvError::NotReset
    );
    catch.reset(Some(0)).unwrap();
    let err = catch.step(Action::Discrete(3)).unwrap_err();
    assert_eq!(
        err.to_string(),
        "action 3 is outside the action space Discrete(3): use 0..=2"
    );
    let err = catch.step(Action::Continuous(&[0.5])).unwrap_err();
    assert_eq!(
        err.to_string(),
        "action [0.5] is outside the action space Discrete(3): this environment takes a discrete action in 0..3"
    );

    let mut pursuit = Pursuit::new(PursuitConfig::default()).unwrap();
    pursuit.reset(Some(0)).unwrap();
    let err = pursuit.step(Action::Continuous(&[0.5, 1.5])).unwrap_err();
    assert_eq!(
        err.to_string(),
        "action [0.5, 1.5] is outside the action space Box(low=[-1, -1], high=[1, 1]): \
         component 1 is 1.5, outside [-1, 1] (wrap the env in ClipAction to clip)"
    );
    let err = pursuit
        .step(Action::Continuous(&[f32::NAN, 0.0]))
        .unwrap_err();
    assert!(err.to_string().starts_with("action [NaN, 0]"), "{err}");
    let err = pursuit.step(Action::Continuous(&[0.0])).unwrap_err();
    assert!(
        err.to_string().contains("it has 1 components, the space 2"),
        "{err}"
    );
    let err = pursuit.step(Action::Discrete(1)).unwrap_err();
    assert!(err.to_string().contains("2 real components"), "{err}");
}

#[test]
fn bad_configurations_are_refused_with_the_reason() {
    let err = Catch::new(CatchConfig {
        ball_speed: 0,
        ..CatchConfig::default()
    })
    .unwrap_err();
    assert_eq!(
        err.to_string(),
        "Catch's ball_speed is 0; it must be at least 1"
    );
    let err = Catch::new(CatchConfig {
        paddle_width: 200,
        ..CatchConfig::default()
    })
    .unwrap_err();
    assert!(err.to_string().contains("must fit the width 160"), "{err}");
    let err = Catch::new(CatchConfig {
        height: 8,
        ..CatchConfig::default()
    })
    .unwrap_err();
    assert!(err.to_string().contains("leaves no room"), "{err}");
    assert!(
        Catch::new(CatchConfig {
            num_balls: 0,
            ..CatchConfig::default()
        })
        .is_err()
    );
    let err = Pursuit::new(PursuitConfig {
        target_speed: f32::NAN,
        ..PursuitConfig::default()
    })
    .unwrap_err();
    assert!(err.to_string().contains("finite and non-negative"), "{err}");
    assert!(
        Pursuit::new(PursuitConfig {
            cursor_size: 160,
            ..PursuitConfig::default()
        })
        .is_err()
    );
    assert!(ActionSpace::continuous(vec![1.0], vec![0.0]).is_err());
    assert!(ActionSpace::continuous(vec![], vec![]).is_err());
}

#[test]
fn a_small_catch_for_quick_tests() {
    // Any frame size works; this one is what fast learning tests can use.
    let config = CatchConfig {
        height: 24,
        width: 24,
        ball_size: 2,
        ball_speed: 1,
        paddle_width: 6,
        paddle_height: 2,
        paddle_speed: 2,
        num_balls: 5,
        distractors: 0,
    };
    let mut env = Catch::new(config).unwrap();
    assert_eq!(
        mean_return(&mut env, 20, |e| vec![e.oracle_action() as f32]),
        5.0
    );
}

#[test]
fn cue_reference_returns_chance_and_oracle() {
    let config = CueConfig::default();
    let mut env = Cue::new(config).unwrap();
    let oracle = mean_return(&mut env, 50, |e| vec![e.oracle_action() as f32]);
    assert_eq!(oracle, config.steps as f64);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(2);
    let random = mean_return(&mut env, 2000, |_| vec![rng.random_range(0..3) as f32]);
    println!(
        "Cue (default): oracle {oracle}, random {random:.2}, chance {:.2}",
        config.chance_return()
    );
    assert!((random - config.chance_return()).abs() < 0.1, "{random}");
    // The first action is the only blind one for a glimpse agent at the centre.
    assert!((config.optimal_return() - 7.0 - 1.0 / 3.0).abs() < 1e-12);
}

#[test]
fn cue_symbol_sits_in_the_corner_and_decoys_stay_away() {
    let config = CueConfig::default();
    let mut env = Cue::new(config).unwrap();
    let [r0, c0, h, w] = config.cue_box();
    assert_eq!([r0, c0, h, w], [24, 24, 8, 8]);
    let half = h / 2;
    let mut seen = [false; 3];
    for seed in 0..50 {
        let frame = env.reset(Some(seed)).unwrap().observation.to_vec();
        let symbol = env.oracle_action();
        seen[symbol] = true;
        // Two of the four blocks are lit in the corner, in the symbol's pattern.
        let lit = |r: usize, c: usize| frame[(r0 + r) * config.width + c0 + c] == 255;
        let blocks = [lit(0, 0), lit(0, half), lit(half, 0), lit(half, half)];
        // Top bar, bottom bar, left bar: each block tells some of them apart.
        let patterns = [
            [true, true, false, false],
            [false, false, true, true],
            [true, false, true, false],
        ];
        assert_eq!(blocks, patterns[symbol], "seed {seed}");
        // Only the cue is bright; the decoys are dim, drawn, and away from the corner.
        assert_eq!(frame.iter().filter(|&&p| p == 255).count(), 2 * half * half);
        assert!(frame.contains(&96), "seed {seed}: no decoy drawn");
        for r in config.height - 2 * h..config.height {
            for c in config.width - 2 * w..config.width {
                if r < r0 || c < c0 {
                    assert_eq!(frame[r * config.width + c], 0, "seed {seed} at {r},{c}");
                }
            }
        }
    }
    assert_eq!(seen, [true; 3], "every action's symbol shows up");
}

#[test]
fn cue_resumes_exactly_from_a_saved_state() {
    let config = CueConfig::default();
    let mut env = Cue::new(config).unwrap();
    env.reset(Some(9)).unwrap();
    env.step(Action::Discrete(1)).unwrap();
    let saved = env.save_state().unwrap();
    let mut copy = Cue::new(config).unwrap();
    copy.load_state(&saved).unwrap();
    for t in 0..20 {
        let a = Action::Discrete(t % 3);
        let (x, y) = (env.step(a).unwrap(), copy.step(a).unwrap());
        assert_eq!(
            (x.observation, x.reward, x.done()),
            (y.observation, y.reward, y.done())
        );
        if x.done() {
            env.reset(None).unwrap();
            copy.reset(None).unwrap();
        }
    }
    let other = Cue::new(CueConfig {
        decoys: 1,
        ..config
    })
    .unwrap();
    let mut other = other;
    assert!(other.load_state(&saved).is_err());
}

#[test]
fn cue_episode_is_steps_long_and_pays_only_the_symbol() {
    let config = CueConfig::default();
    let mut env = Cue::new(config).unwrap();
    env.reset(Some(7)).unwrap();
    for t in 0..config.steps {
        let right = env.oracle_action();
        let wrong = (right + 1) % config.num_actions;
        let action = if t % 2 == 0 { right } else { wrong };
        let step = env.step(Action::Discrete(action)).unwrap();
        assert_eq!(step.reward, if t % 2 == 0 { 1.0 } else { 0.0 });
        assert_eq!(step.terminated, t + 1 == config.steps);
    }
    assert_eq!(
        env.step(Action::Discrete(0)).unwrap_err(),
        EnvError::NotReset
    );
    let bad = |c: CueConfig| Cue::new(c).unwrap_err().to_string();
    assert!(
        bad(CueConfig {
            cue_size: 3,
            ..config
        })
        .contains("even")
    );
    assert!(
        bad(CueConfig {
            num_actions: 7,
            ..config
        })
        .contains("2 to 6")
    );
    assert!(
        bad(CueConfig {
            height: 12,
            ..config
        })
        .contains("too small")
    );
    assert!(bad(CueConfig { steps: 0, ..config }).contains("steps"));
}
