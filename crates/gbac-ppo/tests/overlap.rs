//! Env and learner overlapped: a rollout that steps one part of the envs while the model
//! acts on the next trains to the same numbers as one that acts on the parts and then steps
//! them together, whatever the envs do between a part's begin and its end.

use std::ops::Range;

use burn::module::Module;
use burn::tensor::Device;
use gbac_envs::native::{Catch, CatchConfig};
use gbac_envs::wrappers::{EpisodeStatistics, TimeLimit};
use gbac_envs::{ActionSpace, Actions, Env, EnvError, FrameShape, ThreadedVecEnv, VecEnv, VecStep};
use gbac_networks::cnn::ConvLayer;
use gbac_networks::{ActionSpec, Agent, GbacConfig, PpoLstm, PpoLstmConfig, RetinaConfig};
use gbac_ppo::{ProgressMode, TrainConfig, Trainer};

/// Catch games, every other one cut short by a time limit (so that truncated episodes
/// bootstrap in the rollouts).
fn catch(n: usize) -> ThreadedVecEnv<Box<dyn Env>> {
    let config = CatchConfig {
        height: 40,
        width: 32,
        ball_size: 2,
        ball_speed: 2,
        paddle_width: 8,
        paddle_height: 2,
        paddle_speed: 2,
        num_balls: 5,
        distractors: 1,
    };
    let envs = (0..n)
        .map(|i| -> Box<dyn Env> {
            let game = Catch::new(config).unwrap();
            if i % 2 == 0 {
                Box::new(EpisodeStatistics::new(TimeLimit::new(game, 23).unwrap()))
            } else {
                Box::new(EpisodeStatistics::new(game))
            }
        })
        .collect();
    ThreadedVecEnv::new(envs).unwrap()
}

/// A batch that says it steps parts apart, as the Python bridge does. `deferred`: a part's
/// step runs only at its end, its frames unchanged until then (the bridge's behaviour);
/// otherwise at its begin, its frames new at once. A rollout that read a part's frames
/// while it is in flight would see different frames in the two.
struct Apart {
    inner: ThreadedVecEnv<Box<dyn Env>>,
    deferred: bool,
    pending: Vec<(Range<usize>, Actions)>,
    begun: usize,
}

impl Apart {
    fn new(n: usize, deferred: bool) -> Self {
        Self {
            inner: catch(n),
            deferred,
            pending: Vec::new(),
            begun: 0,
        }
    }
}

impl VecEnv for Apart {
    fn num_envs(&self) -> usize {
        self.inner.num_envs()
    }

    fn observation_spec(&self) -> FrameShape {
        self.inner.observation_spec()
    }

    fn action_space(&self) -> &ActionSpace {
        self.inner.action_space()
    }

    fn reset(&mut self, seed: u64) -> Result<&[u8], EnvError> {
        self.pending.clear();
        self.inner.reset(seed)
    }

    fn step(&mut self, actions: &Actions) -> Result<VecStep<'_>, EnvError> {
        self.inner.step(actions)
    }

    fn observations(&self) -> &[u8] {
        self.inner.observations()
    }

    fn steps_apart(&self, _parts: &[Range<usize>]) -> bool {
        true
    }

    fn step_begin(&mut self, part: Range<usize>, actions: &Actions) -> Result<(), EnvError> {
        self.begun += 1;
        if self.deferred {
            self.pending.push((part, actions.clone()));
            Ok(())
        } else {
            self.inner.step_begin(part, actions)
        }
    }

    fn step_end(&mut self, part: Range<usize>) -> Result<VecStep<'_>, EnvError> {
        if self.deferred {
            let k = self.pending.iter().position(|(p, _)| *p == part).unwrap();
            let (part, actions) = self.pending.remove(k);
            self.inner.step_begin(part.clone(), &actions)?;
        }
        self.inner.step_end(part)
    }
}

fn params<M: Module>(model: &M) -> Vec<f32> {
    struct All(Vec<f32>);
    impl burn::module::ModuleVisitor for All {
        fn visit_float<const D: usize>(
            &mut self,
            param: &burn::module::Param<burn::tensor::Tensor<D>>,
        ) {
            self.0
                .extend(param.val().into_data().try_into_vec::<f32>().unwrap());
        }
    }
    let mut all = All(Vec::new());
    model.visit(&mut all);
    all.0
}

fn gbac(device: &Device) -> gbac_networks::Gbac {
    GbacConfig::new(
        FrameShape::new(1, 40, 32),
        RetinaConfig::new(8, 2),
        ActionSpec::Discrete(3),
    )
    .with_h_g(32)
    .with_h_l(16)
    .with_lstm_hidden(16)
    .with_locator_hidden(8)
    .init(device)
    .unwrap()
}

fn ppo_lstm(device: &Device) -> PpoLstm {
    PpoLstmConfig::new(FrameShape::new(1, 40, 32), ActionSpec::Discrete(3))
        .with_layers(Some(vec![ConvLayer::square(8, 4, 2)]))
        .with_hidden(16)
        .with_lstm_hidden(8)
        .init(device)
        .unwrap()
}

/// What a run ends with: the parameters, the steps and episodes, the last-100 average.
type Outcome = (Vec<f32>, u64, u64, Option<f64>);

fn train<A: Agent + Clone, V: VecEnv>(
    model: A,
    envs: V,
    config: &TrainConfig,
    overlap: bool,
) -> (Outcome, bool) {
    let mut t = Trainer::new(model, envs, config.clone())
        .unwrap()
        .with_progress(ProgressMode::Silent)
        .with_overlap(overlap);
    let overlapped = t.overlaps();
    let summary = t.train().unwrap();
    let outcome = (
        params(t.model()),
        summary.global_step,
        summary.episodes,
        summary.avg_return_last_100,
    );
    (outcome, overlapped)
}

/// The same run three ways: parts acted on then stepped together (the plain path), and
/// overlapped on a batch that steps a part at its begin and on one that steps it at its
/// end. All three end with the same parameters, bit for bit.
fn overlapped_equals_plain<A: Agent + Clone>(make: impl Fn() -> A, config: TrainConfig) {
    let n = config.num_envs;
    let (plain, overlapped) = train(make(), catch(n), &config, true);
    assert!(!overlapped, "a native batch steps on the trainer's thread");
    let (off, overlapped) = train(make(), Apart::new(n, true), &config, false);
    assert!(!overlapped, "overlap turned off");
    assert_eq!(plain, off);
    for deferred in [true, false] {
        let (got, overlapped) = train(make(), Apart::new(n, deferred), &config, true);
        assert!(overlapped);
        assert_eq!(got.1, plain.1, "steps");
        assert_eq!(got.2, plain.2, "episodes");
        assert!(
            got.2 >= 8,
            "episodes ended, truncated ones among them: {}",
            got.2
        );
        assert_eq!(got.3, plain.3, "last-100 average");
        assert!(
            got.0 == plain.0,
            "parameters differ (deferred steps: {deferred})"
        );
    }
}

#[test]
fn gbac_overlapped_trains_to_the_same_numbers() {
    let device = Device::flex().autodiff();
    let config = TrainConfig {
        num_envs: 4,
        num_steps: 32,
        num_minibatches: 2,
        update_epochs: 2,
        total_timesteps: 4 * 32 * 3,
        seed: 3,
        act_parts: 2,
        ..TrainConfig::atari()
    };
    overlapped_equals_plain(|| gbac(&device), config);
}

/// Uneven parts (2 and 3 envs), cut sequences (chunk states taken mid-rollout) and
/// normalised observations (statistics updated part by part).
#[test]
fn uneven_parts_cut_sequences_and_normalised_frames_overlap_too() {
    let device = Device::flex().autodiff();
    let config = TrainConfig {
        num_envs: 5,
        num_steps: 32,
        num_minibatches: 10,
        update_epochs: 2,
        total_timesteps: 5 * 32 * 3,
        normalize_observations: true,
        seed: 4,
        act_parts: 2,
        ..TrainConfig::atari()
    };
    assert_eq!(config.act_part_ranges(), vec![0..2, 2..5]);
    assert_eq!(config.chunks_per_env(), 2);
    overlapped_equals_plain(|| ppo_lstm(&device), config);
}

#[test]
fn act_parts_are_checked() {
    let config = TrainConfig {
        num_envs: 4,
        act_parts: 5,
        ..TrainConfig::atari()
    };
    let err = config.validate().unwrap_err().to_string();
    assert!(
        err.contains("act_parts (5) is more than num_envs (4)"),
        "{err}"
    );
    let config = TrainConfig {
        act_parts: 0,
        ..TrainConfig::atari()
    };
    let err = config.validate().unwrap_err().to_string();
    assert!(err.contains("act_parts must be positive"), "{err}");
}
