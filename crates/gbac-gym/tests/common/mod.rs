//! Shared test helpers: find a Python with the packages, or skip.

use gbac_gym::{Backend, Python};

/// The Python to run bridge tests on, or `None` (after printing why) to skip them.
///
/// With `GBAC_REQUIRE_PYTHON=1` (as CI sets it) a missing Python fails the test instead.
pub fn python(backend: Backend) -> Option<Python> {
    let found = Python::find(backend).filter(|p| p.check(backend).is_ok());
    if found.is_none() {
        let why = format!(
            "no Python with the {backend} packages: set GBAC_PYTHON, or run \
             `cargo run -p gbac-gym --example gym_setup` once"
        );
        if std::env::var_os("GBAC_REQUIRE_PYTHON").is_some_and(|v| v != "0") {
            panic!("{why} (GBAC_REQUIRE_PYTHON is set)");
        }
        eprintln!("skipped: {why}");
    }
    found
}

/// Steps a batch of 4 envs on 2 workers whole and a second one in two parts the way an
/// overlapping rollout does (each half begun, the other half acted on meanwhile, ended in
/// turn), for `steps` steps with the same actions, and checks every frame, reward and flag
/// agrees; then the part errors and a reset with a part still in flight.
#[allow(dead_code)]
pub fn parts_step_like_the_whole(config: gbac_gym::GymConfig, steps: usize) {
    use gbac_envs::{Actions, VecEnv};

    let build = || {
        config
            .clone()
            .with_num_envs(4)
            .with_workers(2)
            .build()
            .unwrap()
    };
    let (mut whole, mut parts) = (build(), build());
    let halves = [0..2, 2..4];
    assert!(parts.steps_apart(&halves));
    assert!(
        !parts.steps_apart(&[0..1, 1..4]),
        "worker 0 hosts envs of both"
    );
    let n = whole.action_space().dim();
    let action = |t: usize, i: usize| (t * 5 + i * 3 + t / 7) % n;
    let first = whole.reset(11).unwrap().to_vec();
    assert_eq!(parts.reset(11).unwrap(), &first[..]);
    let len = whole.observation_spec().len();
    for half in &halves {
        let acts = Actions::Discrete(half.clone().map(|i| action(0, i)).collect());
        parts.step_begin(half.clone(), &acts).unwrap();
    }
    for t in 0..steps {
        let step = whole
            .step(&Actions::Discrete((0..4).map(|i| action(t, i)).collect()))
            .unwrap();
        let (obs, rewards, dones) = (
            step.observations.to_vec(),
            step.rewards.to_vec(),
            (0..4).map(|i| step.done(i)).collect::<Vec<_>>(),
        );
        for half in &halves {
            let got = parts.step_end(half.clone()).unwrap();
            assert!(
                *got.observations == obs[half.start * len..half.end * len],
                "step {t}"
            );
            assert_eq!(got.rewards, &rewards[half.clone()], "step {t}");
            let got_dones: Vec<_> = (0..half.len()).map(|k| got.done(k)).collect();
            assert_eq!(got_dones, dones[half.clone()], "step {t}");
            let acts = Actions::Discrete(half.clone().map(|i| action(t + 1, i)).collect());
            parts.step_begin(half.clone(), &acts).unwrap();
        }
    }
    let two = Actions::Discrete(vec![0, 0]);
    let err = parts.step_begin(0..2, &two).unwrap_err().to_string();
    assert!(
        err.contains("share envs or a worker with envs 0..2"),
        "{err}"
    );
    let err = parts
        .step(&Actions::Discrete(vec![0; 4]))
        .unwrap_err()
        .to_string();
    assert!(err.contains("end them with step_end"), "{err}");
    // A reset reads the replies still in flight, so the pipes stay in step.
    assert_eq!(parts.reset(11).unwrap(), &first[..]);
    assert_eq!(whole.reset(11).unwrap(), &first[..]);
    let acts = Actions::Discrete((0..4).map(|i| action(0, i)).collect());
    let a = whole.step(&acts).unwrap().observations.to_vec();
    assert_eq!(parts.step(&acts).unwrap().observations, &a[..]);
    let err = parts.step_end(0..2).unwrap_err().to_string();
    assert!(err.contains("were not begun"), "{err}");
}

/// Steps a batch of `config` `before` steps with `actions(t)`, saves it, and checks that a
/// second batch (reset otherwise, then loaded with the state) steps the next `after` steps
/// as the first does, frame for frame, reward for reward, episode end for episode end.
#[allow(dead_code)]
pub fn saved_batch_steps_on_like_the_original(
    config: &gbac_gym::GymConfig,
    actions: &dyn Fn(usize) -> gbac_envs::Actions,
    before: usize,
    after: usize,
) {
    use gbac_envs::VecEnv;

    let mut a = config.build().unwrap();
    let n = a.num_envs();
    a.reset(21).unwrap();
    for t in 0..before {
        a.step(&actions(t)).unwrap();
    }
    let state = a.save_state().expect("the batch saves its games");
    let mut b = config.build().unwrap();
    b.reset(999).unwrap();
    b.load_state(&state).unwrap();
    assert_eq!(a.observations(), b.observations());
    let mut ends = 0;
    for t in before..before + after {
        let (frames, rewards, dones) = {
            let s = a.step(&actions(t)).unwrap();
            (
                s.observations.to_vec(),
                s.rewards.to_vec(),
                (0..n).map(|i| s.done(i)).collect::<Vec<_>>(),
            )
        };
        ends += dones.iter().filter(|d| **d).count();
        let s = b.step(&actions(t)).unwrap();
        assert_eq!(s.rewards, &rewards[..], "step {t}");
        assert_eq!(
            (0..n).map(|i| s.done(i)).collect::<Vec<_>>(),
            dones,
            "step {t}"
        );
        assert!(s.observations == &frames[..], "frames at step {t}");
    }
    eprintln!("{after} steps after the restore, {ends} episode ends, equal");
}

/// CarRacing's actions for the save-and-restore checks: steering that sweeps, some gas.
#[allow(dead_code)]
pub fn car_actions(n: usize) -> impl Fn(usize) -> gbac_envs::Actions {
    move |t| gbac_envs::Actions::Continuous {
        dim: 3,
        values: (0..n)
            .flat_map(|i| {
                let steer = (((t * 7 + i * 13) % 21) as f32 - 10.0) / 10.0;
                [steer, 0.4, if t % 9 == 0 { 0.3 } else { 0.0 }]
            })
            .collect(),
    }
}
