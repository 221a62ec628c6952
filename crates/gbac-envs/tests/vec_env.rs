//! Vectorised stepping: seeding, autoreset, final observations, determinism, errors.

use gbac_envs::native::{Catch, CatchConfig};
use gbac_envs::testing::{RecordedAction, ScriptedEnv};
use gbac_envs::wrappers::EpisodeStatistics;
use gbac_envs::{Actions, Env, EnvError, FrameShape, Parallelism, ThreadedVecEnv, VecEnv};

fn spec() -> FrameShape {
    FrameShape::new(1, 3, 4)
}

fn frame(episode: u64, t: u64) -> Vec<u8> {
    (0..spec().len())
        .map(|i| ScriptedEnv::frame_at(episode, t, i))
        .collect()
}

fn scripted(n: usize, episode_len: u64) -> ThreadedVecEnv<ScriptedEnv> {
    ThreadedVecEnv::new(
        (0..n)
            .map(|_| ScriptedEnv::new(spec(), episode_len))
            .collect(),
    )
    .unwrap()
}

#[test]
fn reset_seeds_env_i_with_seed_plus_i_into_one_buffer() {
    let mut envs = scripted(3, 10);
    let obs = envs.reset(100).unwrap().to_vec();
    assert_eq!(obs, [frame(1, 0), frame(1, 0), frame(1, 0)].concat());
    let seeds: Vec<_> = envs.envs().iter().map(|e| e.seeds.clone()).collect();
    assert_eq!(
        seeds,
        vec![vec![Some(100)], vec![Some(101)], vec![Some(102)]]
    );
}

#[test]
fn same_step_autoreset_keeps_the_final_observation() {
    // Episodes of 2 and 3 steps side by side.
    let envs = vec![ScriptedEnv::new(spec(), 2), ScriptedEnv::new(spec(), 3)];
    let mut envs = ThreadedVecEnv::new(envs).unwrap();
    envs.reset(0).unwrap();
    let actions = Actions::Discrete(vec![1, 2]);

    let step = envs.step(&actions).unwrap();
    assert_eq!(step.terminated, &[false, false]);
    assert_eq!(step.final_observation(0), None);
    assert_eq!(step.observations, &[frame(1, 1), frame(1, 1)].concat()[..]);

    let step = envs.step(&actions).unwrap();
    assert_eq!(step.terminated, &[true, false]);
    assert!(step.done(0) && !step.done(1));
    // Env 0 ended: its final frame is kept, its slot already shows the next episode.
    assert_eq!(step.final_observation(0), Some(&frame(1, 2)[..]));
    assert_eq!(step.final_observation(1), None);
    assert_eq!(step.observations, &[frame(2, 0), frame(1, 2)].concat()[..]);

    let step = envs.step(&actions).unwrap();
    assert_eq!(step.terminated, &[false, true]);
    assert_eq!(step.final_observation(0), None, "cleared on the next step");
    assert_eq!(step.final_observation(1), Some(&frame(1, 3)[..]));
    assert_eq!(
        envs.observations(),
        &[frame(2, 1), frame(2, 0)].concat()[..]
    );
    // Autoresets continue each env's stream: no seed.
    assert_eq!(envs.envs()[0].seeds, vec![Some(0), None]);
    assert_eq!(envs.envs()[1].actions, vec![RecordedAction::Discrete(2); 3]);
}

#[test]
fn truncation_is_reported_apart_from_termination() {
    use gbac_envs::wrappers::TimeLimit;
    let envs = vec![TimeLimit::new(ScriptedEnv::new(spec(), 100), 2).unwrap()];
    let mut envs = ThreadedVecEnv::new(envs).unwrap();
    envs.reset(0).unwrap();
    envs.step(&Actions::Discrete(vec![0])).unwrap();
    let step = envs.step(&Actions::Discrete(vec![0])).unwrap();
    assert_eq!((step.terminated[0], step.truncated[0]), (false, true));
    assert_eq!(step.final_observation(0), Some(&frame(1, 2)[..]));
    assert_eq!(step.observations, &frame(2, 0)[..]);
}

#[test]
fn episode_statistics_arrive_in_the_infos() {
    let envs = (0..2)
        .map(|i| EpisodeStatistics::new(ScriptedEnv::new(spec(), 2 + i)))
        .collect();
    let mut envs = ThreadedVecEnv::new(envs).unwrap();
    envs.reset(0).unwrap();
    let mut seen = Vec::new();
    for t in 1..=6 {
        let step = envs.step(&Actions::Discrete(vec![0, 0])).unwrap();
        for (i, info) in step.infos.iter().enumerate() {
            if let Some(e) = info.episode {
                seen.push((t, i, e.length));
            }
        }
    }
    assert_eq!(
        seen,
        vec![(2, 0, 2), (3, 1, 3), (4, 0, 2), (6, 0, 2), (6, 1, 3)]
    );
}

/// Frames, rewards and flags of a whole run of `n` Catch games with scripted actions.
fn catch_run(n: usize, seed: u64, parallelism: Parallelism) -> Vec<u8> {
    let config = CatchConfig {
        distractors: 2,
        num_balls: 2,
        ..CatchConfig::default()
    };
    let envs = (0..n).map(|_| Catch::new(config).unwrap()).collect();
    let mut envs = ThreadedVecEnv::new(envs)
        .unwrap()
        .with_parallelism(parallelism);
    let mut trace = envs.reset(seed).unwrap().to_vec();
    for t in 0..300usize {
        let actions = Actions::Discrete((0..n).map(|i| (t * 7 + i) % 3).collect());
        let step = envs.step(&actions).unwrap();
        trace.extend_from_slice(step.observations);
        for i in 0..n {
            trace.extend_from_slice(&step.rewards[i].to_le_bytes());
            trace.push(u8::from(step.terminated[i]));
        }
    }
    trace
}

#[test]
fn a_run_is_deterministic_given_the_seed_with_more_envs_than_cores() {
    let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
    let n = 2 * cores + 1;
    let a = catch_run(n, 42, Parallelism::Always);
    assert_eq!(a, catch_run(n, 42, Parallelism::Always));
    assert_eq!(a, catch_run(n, 42, Parallelism::Never));
    assert_eq!(a, catch_run(n, 42, Parallelism::Auto));
    assert_ne!(a, catch_run(n, 43, Parallelism::Always));
}

#[test]
fn one_env_behaves_like_the_env_itself() {
    let mut batch = ThreadedVecEnv::new(vec![Catch::new(CatchConfig::default()).unwrap()]).unwrap();
    let mut alone = Catch::new(CatchConfig::default()).unwrap();
    assert_eq!(
        batch.reset(9).unwrap(),
        alone.reset(Some(9)).unwrap().observation
    );
    for t in 0..700usize {
        let a = t % 3;
        let step = batch.step(&Actions::Discrete(vec![a])).unwrap();
        let (obs, reward, done) = (step.observations.to_vec(), step.rewards[0], step.done(0));
        let single = alone.step(gbac_envs::Action::Discrete(a)).unwrap();
        assert_eq!(reward, single.reward);
        if done {
            assert_eq!(step.final_observation(0).unwrap(), single.observation);
            assert_eq!(obs, alone.reset(None).unwrap().observation);
        } else {
            assert_eq!(obs, single.observation);
        }
    }
}

#[test]
fn errors_name_what_is_wrong() {
    let mut envs = scripted(2, 5);
    assert_eq!(
        envs.step(&Actions::Discrete(vec![0, 0])).unwrap_err(),
        EnvError::NotReset
    );
    envs.reset(0).unwrap();
    let err = envs.step(&Actions::Discrete(vec![0])).unwrap_err();
    assert_eq!(
        err.to_string(),
        "got 1 actions for 2 environments: give one action per environment"
    );
    let err = envs.step(&Actions::Discrete(vec![0, 9])).unwrap_err();
    assert!(matches!(err, EnvError::InvalidAction { .. }), "{err}");
    // After an error the batch must be reset.
    assert_eq!(
        envs.step(&Actions::Discrete(vec![0, 0])).unwrap_err(),
        EnvError::NotReset
    );

    let empty: Vec<ScriptedEnv> = Vec::new();
    assert!(ThreadedVecEnv::new(empty).is_err());
    let mixed = vec![
        ScriptedEnv::new(spec(), 5),
        ScriptedEnv::new(FrameShape::new(1, 4, 4), 5),
    ];
    let err = ThreadedVecEnv::new(mixed).unwrap_err();
    assert!(
        err.to_string().contains("batch only identical envs"),
        "{err}"
    );
    let _ = ScriptedEnv::new(spec(), 1).observation_spec();
}

#[test]
fn auto_parallelism_keeps_cheap_batches_on_the_calling_thread() {
    let envs = (0..4)
        .map(|_| Catch::new(CatchConfig::default()).unwrap())
        .collect();
    let mut envs = ThreadedVecEnv::new(envs).unwrap();
    envs.reset(0).unwrap();
    for t in 0..10 {
        envs.step(&Actions::Discrete(vec![t % 3; 4])).unwrap();
    }
    // Four Catch steps take about a microsecond, far below what waking a thread costs.
    assert!(!envs.steps_in_parallel());
    let envs = envs.with_parallelism(Parallelism::Always);
    assert!(envs.steps_in_parallel());
    let single = ThreadedVecEnv::new(vec![Catch::new(CatchConfig::default()).unwrap()]).unwrap();
    assert!(
        !single
            .with_parallelism(Parallelism::Always)
            .steps_in_parallel()
    );
}

/// What one env of a batch saw over a run, stepped whole or in parts: frames, rewards,
/// terminal flags and final frames, env by env.
type Trace = Vec<Vec<u8>>;

fn record(trace: &mut Trace, first: usize, step: &gbac_envs::VecStep<'_>) {
    let len = step.observations.len() / step.num_envs();
    for k in 0..step.num_envs() {
        let t = &mut trace[first + k];
        t.extend_from_slice(&step.observations[k * len..(k + 1) * len]);
        t.extend_from_slice(&step.rewards[k].to_le_bytes());
        t.push(u8::from(step.terminated[k]));
        t.extend_from_slice(step.final_observation(k).unwrap_or(&[]));
    }
}

/// Stepping a batch in parts, begun and ended in the order an overlapping rollout uses
/// (a part is begun again only once ended, the other part in flight meanwhile), leaves
/// every env on the trajectory stepping it whole gives.
#[test]
fn stepping_in_parts_leaves_each_env_on_its_trajectory() {
    let n = 5;
    let config = CatchConfig {
        num_balls: 2,
        ..CatchConfig::default()
    };
    let make = || {
        let envs = (0..n).map(|_| Catch::new(config).unwrap()).collect();
        ThreadedVecEnv::new(envs).unwrap()
    };
    let action = |t: usize, i: usize| (t * 7 + i * 5) % 3;
    let (mut whole, mut parts) = (make(), make());
    whole.reset(9).unwrap();
    parts.reset(9).unwrap();
    let (mut a, mut b) = (vec![Vec::new(); n], vec![Vec::new(); n]);
    let halves = [0..2, 2..n];
    for t in 0..200 {
        let step = whole
            .step(&Actions::Discrete((0..n).map(|i| action(t, i)).collect()))
            .unwrap();
        record(&mut a, 0, &step);
        for half in &halves {
            let acts = Actions::Discrete(half.clone().map(|i| action(t, i)).collect());
            if t % 2 == 0 {
                parts.step_begin(half.clone(), &acts).unwrap();
            } else {
                let step = parts.step_part(half.clone(), &acts).unwrap();
                record(&mut b, half.start, &step);
            }
        }
        if t % 2 == 0 {
            for half in halves.iter().rev() {
                let step = parts.step_end(half.clone()).unwrap();
                record(&mut b, half.start, &step);
            }
        }
        assert_eq!(whole.observations(), parts.observations(), "step {t}");
    }
    assert_eq!(a, b);
    assert!(
        !parts.steps_apart(&halves),
        "a native batch steps on the caller's thread"
    );
}

#[test]
fn parts_are_checked() {
    let mut envs = scripted(4, 10);
    let two = Actions::Discrete(vec![0, 1]);
    assert!(matches!(
        envs.step_begin(0..2, &two),
        Err(EnvError::NotReset)
    ));
    envs.reset(0).unwrap();
    envs.step_begin(0..2, &two).unwrap();
    let err = envs.step_begin(1..3, &two).unwrap_err().to_string();
    assert!(err.contains("overlap envs 0..2"), "{err}");
    let err = envs
        .step(&Actions::Discrete(vec![0; 4]))
        .unwrap_err()
        .to_string();
    assert!(err.contains("end them with step_end"), "{err}");
    let err = envs.step_end(2..4).unwrap_err().to_string();
    assert!(err.contains("were not begun"), "{err}");
    assert!(matches!(
        envs.step_begin(2..4, &Actions::Discrete(vec![0])),
        Err(EnvError::ActionCount {
            got: 1,
            expected: 2
        })
    ));
    let err = envs.step_part(3..6, &two).unwrap_err().to_string();
    assert!(err.contains("not a part of this batch of 4"), "{err}");
    assert_eq!(envs.step_end(0..2).unwrap().num_envs(), 2);
    envs.step(&Actions::Discrete(vec![0; 4])).unwrap();
}
