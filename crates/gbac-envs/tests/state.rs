//! Saved states resume an environment exactly: the same frames and rewards follow.

use gbac_envs::native::{Catch, CatchConfig, Pursuit, PursuitConfig};
use gbac_envs::wrappers::{
    ClipReward, EpisodeStatistics, EpisodicLife, FrameStack, MaxAndSkip, NoopReset, TimeLimit,
};
use gbac_envs::{Action, Actions, Env, EnvError, ThreadedVecEnv, VecEnv};

fn catch() -> Catch {
    Catch::new(CatchConfig {
        distractors: 2,
        ..CatchConfig::default()
    })
    .unwrap()
}

/// A stack with every stateful wrapper over Catch.
fn stack() -> impl Env {
    let env = EpisodeStatistics::new(catch());
    let env = NoopReset::new(env, 30).unwrap();
    let env = MaxAndSkip::new(env, 2).unwrap();
    let env = EpisodicLife::new(env);
    let env = TimeLimit::new(ClipReward::new(env), 150).unwrap();
    FrameStack::new(env, 3).unwrap()
}

fn run(env: &mut impl Env, steps: usize, t0: usize) -> Vec<(Vec<u8>, f32, bool, bool)> {
    (t0..t0 + steps)
        .map(|t| {
            let s = env.step(Action::Discrete(t * 7 % 3)).unwrap();
            let out = (s.observation.to_vec(), s.reward, s.terminated, s.truncated);
            if s.terminated || s.truncated {
                env.reset(None).unwrap();
            }
            out
        })
        .collect()
}

#[test]
fn a_wrapped_catch_resumes_exactly() {
    let mut a = stack();
    a.reset(Some(4)).unwrap();
    run(&mut a, 97, 0);
    let saved = a
        .save_state()
        .expect("every wrapper and Catch save their state");
    let want = run(&mut a, 300, 97);
    let mut b = stack();
    b.load_state(&saved).unwrap();
    assert_eq!(run(&mut b, 300, 97), want);
}

#[test]
fn pursuit_resumes_exactly() {
    let mut a = Pursuit::new(PursuitConfig::default()).unwrap();
    a.reset(Some(1)).unwrap();
    for _ in 0..20 {
        a.step(Action::Continuous(&[0.2, -0.4])).unwrap();
    }
    let saved = a.save_state().unwrap();
    let mut b = Pursuit::new(PursuitConfig::default()).unwrap();
    b.load_state(&saved).unwrap();
    for _ in 0..30 {
        let x = a
            .step(Action::Continuous(&[0.5, 0.1]))
            .unwrap()
            .observation
            .to_vec();
        let y = b
            .step(Action::Continuous(&[0.5, 0.1]))
            .unwrap()
            .observation
            .to_vec();
        assert_eq!(x, y);
    }
}

#[test]
fn a_vec_env_resumes_exactly() {
    let make =
        || ThreadedVecEnv::new((0..3).map(|_| EpisodeStatistics::new(catch())).collect()).unwrap();
    let mut a = make();
    assert!(
        a.save_state().is_none(),
        "nothing to save before the first reset"
    );
    a.reset(9).unwrap();
    let actions = |t: usize| Actions::Discrete((0..3).map(|i| (t + i) % 3).collect());
    for t in 0..150 {
        a.step(&actions(t)).unwrap();
    }
    let saved = a.save_state().unwrap();
    let mut b = make();
    b.load_state(&saved).unwrap();
    assert_eq!(a.observations(), b.observations());
    for t in 150..400 {
        let x = a.step(&actions(t)).unwrap();
        let (xo, xr) = (x.observations.to_vec(), x.rewards.to_vec());
        let y = b.step(&actions(t)).unwrap();
        assert_eq!((xo, xr), (y.observations.to_vec(), y.rewards.to_vec()));
    }
}

#[test]
fn a_state_of_another_configuration_is_refused() {
    let mut a = catch();
    a.reset(Some(0)).unwrap();
    let saved = a.save_state().unwrap();
    let mut small = Catch::new(CatchConfig {
        height: 40,
        width: 32,
        ..CatchConfig::default()
    })
    .unwrap();
    let err = small.load_state(&saved).unwrap_err();
    assert!(matches!(err, EnvError::State(_)), "{err}");
    let err = small.load_state(b"garbage").unwrap_err().to_string();
    assert!(err.contains("not a saved Catch state"), "{err}");
}

/// A batch's statistics go over to another batch built the same way, env by env, apart
/// from the games' state; a batch of another size or without statistics refuses them.
#[test]
fn a_batch_hands_its_wrappers_statistics_to_a_new_batch() {
    use gbac_envs::wrappers::NormalizeReward;
    let batch = |n: usize| {
        ThreadedVecEnv::new(
            (0..n)
                .map(|_| NormalizeReward::new(EpisodeStatistics::new(catch()), 0.99).unwrap())
                .collect(),
        )
        .unwrap()
    };
    let mut a = batch(3);
    a.reset(1).unwrap();
    for t in 0..40 {
        a.step(&Actions::Discrete(vec![t % 3, (t + 1) % 3, 2]))
            .unwrap();
    }
    let saved = a.save_statistics().expect("the batch keeps statistics");
    let mut b = batch(3);
    assert_ne!(b.save_statistics().as_ref(), Some(&saved));
    b.load_statistics(&saved).unwrap();
    assert_eq!(b.save_statistics(), Some(saved.clone()));
    // Statistics only: b's games were never reset and still refuse to step.
    assert!(b.step(&Actions::Discrete(vec![0, 0, 0])).is_err());

    let err = batch(2).load_statistics(&saved).unwrap_err();
    assert!(err.to_string().contains("3 envs"), "{err}");
    let mut plain = ThreadedVecEnv::new(vec![EpisodeStatistics::new(catch())]).unwrap();
    assert!(plain.save_statistics().is_none());
    assert!(plain.load_statistics(&saved).is_err());
}
