//! A trained agent from a run directory, stepped from the caller's own loop.
//!
//! [`TrainedAgent::open`] reads a run directory's `experiment.json` and one of its
//! checkpoints, rebuilds the model the experiment describes, loads the weights and the
//! observation statistics, and is ready to act: give it a batch of frames (the model's
//! [`frame_shape`](TrainedAgent::frame_shape), as the experiment's
//! [`make_envs`](super::Experiment::make_envs) produces them) and which of them start an
//! episode, and it returns the actions, the critic's values and, for models with glimpses,
//! where each frame was glimpsed, the patch boxes there and (GBAC) where it looks next. The
//! recurrent state is kept inside ([`act`](TrainedAgent::act)) or handed back and forth
//! ([`act_with`](TrainedAgent::act_with)).
//!
//! Actions are sampled by default, as the runner's test episodes are ([`ActMode::Sample`]),
//! from a generator seeded with [`TrainedAgent::test_seed`] (or
//! [`with_seed`](TrainedAgent::with_seed)); on envs reset with that same seed, as the
//! runner's test resets them, the actions are the runner's own, step for step.
//!
//! ```no_run
//! use gbac::experiment::{CheckpointKind, TrainedAgent};
//!
//! # fn main() -> gbac::experiment::Result<()> {
//! let mut agent = TrainedAgent::load("runs/catch-gbac-2p12-s3".as_ref(), CheckpointKind::Best, Default::default())?;
//! let mut envs = agent.experiment().make_envs(1)?;
//! envs.reset(7)?;
//! let mut starts = vec![true];
//! for _ in 0..100 {
//!     let step = agent.act(envs.observations(), &starts)?;
//!     println!("action {:?}, value {:.2}, glimpse at {:?}", step.actions, step.values[0], step.glimpse_locations);
//!     let out = envs.step(&step.actions)?;
//!     starts = (0..1).map(|i| out.done(i)).collect();
//! }
//! # Ok(())
//! # }
//! ```

use std::path::{Path, PathBuf};

use gbac_envs::wrappers::ObservationNormalizer;
use gbac_glimpse::{PatchBox, Retina, RetinaConfig};
use gbac_networks::{
    Act, ActMode, ActionSpec, Actions, Agent, Frames, NetworkError, RecurrentState,
};
use gbac_ppo::{Checkpoint, CheckpointMeta, Observer, RunDir, load_model_bytes};
use gbac_spaces::FrameShape;
use rand::SeedableRng;
use rand::rngs::Xoshiro256PlusPlus;

use super::{Experiment, ModelTask, Result};
use crate::device::DeviceChoice;

/// Which checkpoint of a run directory to load.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CheckpointKind {
    /// `best.ckpt`: the weights at the best 100-episode average (what the runner tests).
    #[default]
    Best,
    /// `latest.ckpt`: the weights of the last checkpointed update.
    Latest,
}

impl CheckpointKind {
    /// Its file in `dir`.
    pub fn path(self, dir: &Path) -> PathBuf {
        let run = RunDir::new(dir);
        match self {
            Self::Best => run.best(),
            Self::Latest => run.latest(),
        }
    }
}

/// What a [`TrainedAgent`] chose for one batch of frames, one entry per env.
#[derive(Debug, Clone)]
pub struct AgentStep {
    /// The actions, ready for `VecEnv::step`.
    pub actions: Actions,
    /// The critic's values of the frames.
    pub values: Vec<f32>,
    /// Where each frame was glimpsed, `[row, col]` in `[-1, 1]` (models with glimpses).
    pub glimpse_locations: Option<Vec<[f32; 2]>>,
    /// The patch boxes of each glimpse in frame pixels, smallest patch first (models with
    /// glimpses).
    pub patch_boxes: Option<Vec<Vec<PatchBox>>>,
    /// Where GBAC glimpses each env's next frame (models with a location policy).
    pub next_locations: Option<Vec<[f32; 2]>>,
}

/// The model operations a trained agent needs, for whichever model the run holds.
trait Policy: Send {
    fn act(
        &self,
        frames: Frames<'_>,
        starts: &[bool],
        state: &RecurrentState,
        mode: ActMode,
        rng: &mut Xoshiro256PlusPlus,
    ) -> std::result::Result<Act, NetworkError>;
    fn initial_state(&self, num_envs: usize) -> RecurrentState;
    fn frame_shape(&self) -> FrameShape;
    fn action_spec(&self) -> ActionSpec;
}

impl<A: Agent + Send> Policy for A {
    fn act(
        &self,
        frames: Frames<'_>,
        starts: &[bool],
        state: &RecurrentState,
        mode: ActMode,
        rng: &mut Xoshiro256PlusPlus,
    ) -> std::result::Result<Act, NetworkError> {
        Agent::act(self, frames, starts, state, mode, rng)
    }
    fn initial_state(&self, num_envs: usize) -> RecurrentState {
        Agent::initial_state(self, num_envs)
    }
    fn frame_shape(&self) -> FrameShape {
        Agent::frame_shape(self)
    }
    fn action_spec(&self) -> ActionSpec {
        Agent::action_spec(self)
    }
}

/// A trained model restored from a run directory, with its experiment's settings, stepped
/// by the caller (see the [module docs](self)).
pub struct TrainedAgent {
    experiment: Experiment,
    checkpoint: PathBuf,
    meta: CheckpointMeta,
    model: Box<dyn Policy>,
    retina: Option<Retina>,
    observer: Observer,
    mode: ActMode,
    rng: Xoshiro256PlusPlus,
    state: Option<RecurrentState>,
}

impl std::fmt::Debug for TrainedAgent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TrainedAgent")
            .field("run", &self.experiment.run_name())
            .field("checkpoint", &self.checkpoint)
            .field("global_step", &self.meta.global_step)
            .field("mode", &self.mode)
            .finish_non_exhaustive()
    }
}

impl TrainedAgent {
    /// The run in `dir` at its best checkpoint (its latest while there is no best yet), on
    /// the CPU: what the runner's test reads.
    ///
    /// # Errors
    /// As [`load`](Self::load).
    pub fn open(dir: &Path) -> Result<Self> {
        let kind = if CheckpointKind::Best.path(dir).is_file() {
            CheckpointKind::Best
        } else {
            CheckpointKind::Latest
        };
        Self::load(dir, kind, DeviceChoice::Cpu)
    }

    /// The run in `dir` at the checkpoint `kind`, its model computing on `device`.
    ///
    /// # Errors
    /// `dir` is not a run directory or lacks that checkpoint (the message says which files
    /// it has), the checkpoint is damaged or does not fit the experiment's model, the
    /// device is not built in.
    pub fn load(dir: &Path, kind: CheckpointKind, device: DeviceChoice) -> Result<Self> {
        let mut experiment = Experiment::load(dir)?;
        experiment.device = device;
        let path = kind.path(dir);
        if !path.is_file() {
            let other = match kind {
                CheckpointKind::Best => CheckpointKind::Latest,
                CheckpointKind::Latest => CheckpointKind::Best,
            };
            let hint = if other.path(dir).is_file() {
                format!(
                    "it has {}: load CheckpointKind::{other:?}",
                    file_name(&other.path(dir))
                )
            } else {
                "it has no checkpoint yet: train it first".into()
            };
            return Err(format!("{} has no {} ({hint})", dir.display(), file_name(&path)).into());
        }
        let checkpoint = Checkpoint::load(&path)?;
        let meta = checkpoint.meta;
        struct Restore {
            bytes: Vec<u8>,
            path: PathBuf,
        }
        impl ModelTask for Restore {
            type Output = Box<dyn Policy>;
            fn run<A: Agent + Clone + Send + 'static>(
                self,
                model: A,
                _: &Experiment,
            ) -> Result<Self::Output> {
                let model = load_model_bytes(model, self.bytes).map_err(|e| {
                    format!(
                        "{}: the checkpoint does not fit the run's model: {e}",
                        self.path.display()
                    )
                })?;
                Ok(Box::new(model.valid()))
            }
        }
        let model = experiment.with_model(Restore {
            bytes: checkpoint.model,
            path: path.clone(),
        })?;
        let norm = match (&meta.obs_norm, experiment.train.normalize_observations) {
            (Some(stats), true) => Some(ObservationNormalizer::from_stats(stats.clone())),
            (None, true) => {
                return Err(format!(
                    "{}: the run normalises observations but the checkpoint has no statistics",
                    path.display()
                )
                .into());
            }
            _ => None,
        };
        let retina = if experiment.algo.has_glimpse() {
            Some(Retina::new(
                &RetinaConfig::new(experiment.glimpse, experiment.patches),
                experiment.game.frame(experiment.resize),
            )?)
        } else {
            None
        };
        let seed = Self::test_seed(&experiment);
        Ok(Self {
            experiment,
            checkpoint: path,
            meta,
            model,
            retina,
            observer: Observer::new(norm),
            mode: ActMode::Sample,
            rng: Xoshiro256PlusPlus::seed_from_u64(seed),
            state: None,
        })
    }

    /// The seed of the runner's test episodes of `experiment`: their sampling generator's
    /// and their environments' reset seed. An agent starts with its generator seeded so.
    pub fn test_seed(experiment: &Experiment) -> u64 {
        experiment.train.seed.wrapping_add(1_000_003)
    }

    /// Choose actions (and locations) this way: sampled (the default, the paper's test
    /// protocol) or greedy.
    pub fn with_mode(mut self, mode: ActMode) -> Self {
        self.mode = mode;
        self
    }

    /// Seeds the sampling generator (default: [`test_seed`](Self::test_seed)).
    pub fn with_seed(mut self, seed: u64) -> Self {
        self.rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        self
    }

    /// The run's settings (`experiment.json`; its device is the one loaded on).
    pub fn experiment(&self) -> &Experiment {
        &self.experiment
    }

    /// The checkpoint file loaded.
    pub fn checkpoint_path(&self) -> &Path {
        &self.checkpoint
    }

    /// The checkpoint's counters: its update, steps, best average, the config.
    pub fn checkpoint_meta(&self) -> &CheckpointMeta {
        &self.meta
    }

    /// The frames the model reads, `[C, H, W]` (frame stacking included).
    pub fn frame_shape(&self) -> FrameShape {
        self.model.frame_shape()
    }

    /// Its action space.
    pub fn action_spec(&self) -> ActionSpec {
        self.model.action_spec()
    }

    /// A fresh recurrent state for `num_envs` envs (for [`act_with`](Self::act_with)).
    pub fn initial_state(&self, num_envs: usize) -> RecurrentState {
        self.model.initial_state(num_envs)
    }

    /// Forgets the kept recurrent state: the next [`act`](Self::act) starts from a fresh
    /// one, for as many envs as it is given.
    pub fn reset(&mut self) {
        self.state = None;
    }

    /// Acts on one batch of frames, keeping the recurrent state inside: `frames` are the
    /// envs' `u8` frames `[N, C, H, W]` (N = `starts.len()`), `starts[i]` says frame `i`
    /// begins an episode (true for every env's first frame after a reset, and after each
    /// step that ended its episode).
    ///
    /// # Errors
    /// Frames of another size than `N` frames of [`frame_shape`](Self::frame_shape), a
    /// batch of another size than the kept state's (call [`reset`](Self::reset) first).
    pub fn act(&mut self, frames: &[u8], starts: &[bool]) -> Result<AgentStep> {
        let state = match self.state.take() {
            Some(s) if s_len(&s, starts.len()) => s,
            Some(_) => {
                return Err(format!(
                    "the agent keeps the state of another number of envs than the {} given: \
                     call reset() before acting on another batch",
                    starts.len()
                )
                .into());
            }
            None => self.model.initial_state(starts.len()),
        };
        let (step, state) = self.act_with(frames, starts, &state)?;
        self.state = Some(state);
        Ok(step)
    }

    /// [`act`](Self::act) from the recurrent state `state` (e.g. from
    /// [`initial_state`](Self::initial_state)), returning the state after this step; the
    /// kept state is not touched.
    ///
    /// # Errors
    /// As [`act`](Self::act); a state for another number of envs.
    pub fn act_with(
        &mut self,
        frames: &[u8],
        starts: &[bool],
        state: &RecurrentState,
    ) -> Result<(AgentStep, RecurrentState)> {
        let n = starts.len();
        let shape = self.frame_shape();
        if n == 0 || frames.len() != n * shape.len() {
            return Err(format!(
                "{} bytes of frames for {n} envs: give N frames of {shape} ({} bytes each) and \
                 N start flags, N >= 1",
                frames.len(),
                shape.len()
            )
            .into());
        }
        if !s_len(state, n) {
            return Err(format!("the recurrent state is not one of {n} envs").into());
        }
        self.observer.observe(frames, n, false);
        let act = self.model.act(
            self.observer.frames(frames),
            starts,
            state,
            self.mode,
            &mut self.rng,
        )?;
        let patch_boxes = match (&self.retina, &act.glimpse_locations) {
            (Some(retina), Some(locations)) => {
                Some(locations.iter().map(|&l| retina.boxes(l)).collect())
            }
            _ => None,
        };
        Ok((
            AgentStep {
                actions: act.actions,
                values: act.values,
                glimpse_locations: act.glimpse_locations,
                patch_boxes,
                next_locations: act.locations,
            },
            act.state,
        ))
    }
}

/// Whether `state` holds `n` envs (a model without recurrence holds none: any `n`).
fn s_len(state: &RecurrentState, n: usize) -> bool {
    state.lstm.iter().all(|s| s.h.dims()[0] == n)
        && (state.location.is_empty() || state.location.len() == n)
}

fn file_name(path: &Path) -> String {
    path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into(),
    )
}

// The tests compare with the runner's test protocol.
#[cfg(all(test, feature = "runner"))]
mod tests {
    use super::*;
    use crate::experiment::{Algo, Game, RunOptions, eval};

    /// A Catch run of four updates in a fresh directory.
    fn trained(algo: Algo) -> (tempfile::TempDir, Experiment) {
        let dir = tempfile::tempdir().unwrap();
        let mut exp = Experiment::new(Game::Catch, algo);
        exp.train.total_timesteps = 1024;
        exp.eval_episodes = 6;
        let options = RunOptions {
            tensorboard: false,
            ..RunOptions::default()
        };
        exp.train_with(dir.path(), false, options).unwrap();
        (dir, exp)
    }

    /// Opened from the run directory and stepped from a loop of its own, the agent chooses
    /// what the runner's test episodes chose, step for step, for every model.
    #[test]
    fn the_agents_actions_are_the_runners_test_episodes() {
        for algo in [Algo::Gbac, Algo::Ppo, Algo::PpoLstm, Algo::PpoRandom] {
            let (dir, exp) = trained(algo);
            let mut runner: Vec<Act> = Vec::new();
            eval::evaluate_watched(&exp, dir.path(), &Default::default(), &mut |act| {
                runner.push(act.clone())
            })
            .unwrap();
            assert!(runner.len() > 10, "{algo:?}: {} steps", runner.len());

            let mut agent = TrainedAgent::open(dir.path()).unwrap();
            assert_eq!(agent.experiment().algo, algo);
            assert_eq!(agent.frame_shape(), exp.model_frame());
            let n = eval::test_envs(&exp);
            let mut envs = agent.experiment().make_envs(n).unwrap();
            envs.reset(TrainedAgent::test_seed(&exp)).unwrap();
            let mut starts = vec![true; n];
            let frame = exp.game.frame(exp.resize);
            for (t, want) in runner.iter().enumerate() {
                let got = agent.act(envs.observations(), &starts).unwrap();
                assert_eq!(got.actions, want.actions, "{algo:?} step {t}: actions");
                assert_eq!(got.values, want.values, "{algo:?} step {t}: values");
                assert_eq!(
                    got.glimpse_locations, want.glimpse_locations,
                    "{algo:?} step {t}"
                );
                assert_eq!(got.next_locations, want.locations, "{algo:?} step {t}");
                match &got.patch_boxes {
                    Some(boxes) => {
                        assert_eq!(boxes.len(), n);
                        for b in boxes.iter().flatten() {
                            assert!(b[0] < b[2] && b[2] <= frame.height, "{b:?}");
                            assert!(b[1] < b[3] && b[3] <= frame.width, "{b:?}");
                        }
                    }
                    None => assert!(!algo.has_glimpse()),
                }
                let out = envs.step(&got.actions).unwrap();
                starts = (0..n).map(|i| out.done(i)).collect();
            }
        }
    }

    /// The recurrent state handed back and forth gives what the kept one gives; a wrong
    /// batch says what to give; a missing checkpoint says which one there is.
    #[test]
    fn handed_state_matches_kept_state_and_bad_input_is_explained() {
        let (dir, exp) = trained(Algo::Gbac);
        let frame_len = exp.model_frame().len();
        let frames = vec![0u8; 2 * frame_len];
        let mut kept = TrainedAgent::open(dir.path()).unwrap().with_seed(5);
        let mut handed = TrainedAgent::open(dir.path()).unwrap().with_seed(5);
        let mut state = handed.initial_state(2);
        for t in 0..5 {
            let starts = [t == 0, false];
            let a = kept.act(&frames, &starts).unwrap();
            let (b, next) = handed.act_with(&frames, &starts, &state).unwrap();
            state = next;
            assert_eq!(a.actions, b.actions);
            assert_eq!(a.next_locations, b.next_locations);
        }
        let err = kept
            .act(&frames[..frame_len], &[false])
            .unwrap_err()
            .to_string();
        assert!(err.contains("call reset()"), "{err}");
        kept.reset();
        kept.act(&frames[..frame_len], &[true]).unwrap();
        let err = kept.act(&frames[..10], &[false]).unwrap_err().to_string();
        assert!(err.contains("give N frames of"), "{err}");

        std::fs::remove_file(dir.path().join("best.ckpt")).unwrap();
        let err = TrainedAgent::load(dir.path(), CheckpointKind::Best, DeviceChoice::Cpu)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("no best.ckpt") && err.contains("Latest"),
            "{err}"
        );
        // open() falls back to the latest checkpoint.
        let agent = TrainedAgent::open(dir.path()).unwrap();
        assert!(agent.checkpoint_path().ends_with("latest.ckpt"));
        let err = TrainedAgent::open(&dir.path().join("nope"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("not a gbac run directory"), "{err}");
    }
}
