//! The paper's experiments as commands: train, evaluate with the paper's protocol, run
//! seeds and glimpse sweeps, and report (spec §5-§7).
//!
//! An [`Experiment`] is everything a run needs: the game, the model, its glimpse, the PPO
//! settings. [`Experiment::train`] trains it into a run directory, keeping the best
//! 100-episode-average checkpoint; [`Experiment::evaluate`] tests that checkpoint for
//! `eval_episodes` episodes and writes `results.json` with a learning curve, a heatmap of
//! glimpse centres and a GIF of a test episode. The `pong`, `space_invaders`, `car_racing`
//! and `catch` examples are [`cli::main`] with their game.
//!
//! ```no_run
//! use gbac::experiment::{Algo, Experiment, Game};
//!
//! # fn main() -> gbac::experiment::Result<()> {
//! let mut exp = Experiment::new(Game::Catch, Algo::Gbac);
//! exp.train.total_timesteps = 20_000;
//! exp.train(std::path::Path::new("runs/catch-gbac"), false)?;
//! let results = exp.evaluate(std::path::Path::new("runs/catch-gbac"))?;
//! println!("test {:.2} +- {:.2}", results.test_mean, results.test_std);
//! # Ok(())
//! # }
//! ```

pub mod agent;
pub mod cli;
pub mod credit;
mod eval;
pub mod report;
mod results;
pub mod sweep;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};
use std::sync::{Arc, Mutex};

use clap::ValueEnum;
use gbac_envs::native::{Catch, CatchConfig};
use gbac_envs::wrappers::{EpisodeStatistics, FrameStack};
use gbac_envs::{Env, ThreadedVecEnv, VecEnv};
use gbac_glimpse::{FrameShape, Retina, RetinaConfig};
use gbac_gym::{Backend, GymConfig};
use gbac_networks::{ActionSpec, Agent, GbacConfig, PpoConfig, PpoLstmConfig, PpoRandomConfig};
use gbac_ppo::{CheckpointEvery, ProgressMode, RunDir, TrainConfig, TrainSummary, Trainer};
use rand::SeedableRng;
use rand::rngs::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

pub use agent::{AgentStep, CheckpointKind, TrainedAgent};
pub use results::Results;

/// Errors of the experiment commands: each says what failed and what to do.
pub type Error = Box<dyn std::error::Error + Send + Sync>;

/// The commands' result.
pub type Result<T> = std::result::Result<T, Error>;

/// The game of an experiment, with the paper's settings for it (spec §5 table).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Game {
    /// Atari Pong (`PongNoFrameskip-v4`), 15M steps.
    Pong,
    /// Atari SpaceInvaders (`SpaceInvadersNoFrameskip-v4`), 20M steps.
    SpaceInvaders,
    /// Box2D `CarRacing-v3`, continuous actions, 5M steps.
    CarRacing,
    /// gbac's native Catch on a 48x32 frame (no Python), 1M steps.
    Catch,
}

impl Game {
    /// Its name in file and directory names.
    pub fn name(self) -> &'static str {
        match self {
            Self::Pong => "pong",
            Self::SpaceInvaders => "space_invaders",
            Self::CarRacing => "car_racing",
            Self::Catch => "catch",
        }
    }

    /// The environment id.
    pub fn env_id(self) -> &'static str {
        match self {
            Self::Pong => "PongNoFrameskip-v4",
            Self::SpaceInvaders => "SpaceInvadersNoFrameskip-v4",
            Self::CarRacing => "CarRacing-v3",
            Self::Catch => "gbac native Catch 48x32",
        }
    }

    /// The paper's PPO settings for the game (Catch: the test suite's).
    pub fn train_config(self) -> TrainConfig {
        match self {
            // The update on both cores (`update_shards`); the native tasks' small runs keep
            // the one-thread update, so their results equal earlier versions'.
            Self::Pong => TrainConfig {
                total_timesteps: 15_000_000,
                update_shards: 2,
                ..TrainConfig::atari()
            },
            Self::SpaceInvaders => TrainConfig {
                total_timesteps: 20_000_000,
                update_shards: 2,
                ..TrainConfig::atari()
            },
            Self::CarRacing => TrainConfig {
                update_shards: 2,
                ..TrainConfig::car_racing()
            },
            Self::Catch => TrainConfig {
                num_envs: 8,
                num_steps: 32,
                num_minibatches: 2,
                update_epochs: 4,
                // 3,907 rollouts of 8 x 32: where the action learner has converged on every
                // seed measured (docs/ppo.md, "Catch: the budget decided the comparison").
                total_timesteps: 1_000_000,
                learning_rate: 1e-3,
                loc_learning_rate: 1e-3,
                loc_ent_coef: 0.01,
                clip_coef: 0.2,
                seed: 3,
                ..TrainConfig::atari()
            },
        }
    }

    /// The paper's best glimpse for the game: `(patches, size)`.
    pub fn default_glimpse(self) -> (usize, usize) {
        match self {
            Self::Pong | Self::SpaceInvaders => (3, 40),
            Self::CarRacing => (2, 40),
            Self::Catch => (2, 12),
        }
    }

    /// The location policy's sigma: the paper's fixed 0.1 on the paper's games; on Catch the
    /// starting value 1.0 of a learned sigma (close to uniform glimpses), the setting that
    /// beat random glimpses on every seed measured, where 0.1 does not find the paddle
    /// (docs/ppo.md, "Learning where to look").
    pub fn default_location_sigma(self) -> f64 {
        if self == Self::Catch { 1.0 } else { 0.1 }
    }

    /// Whether GBAC learns its location sigma by default: on Catch (with a location entropy
    /// bonus of 0.01); never on the paper's games, where the paper fixes it
    /// (`--learn-location-sigma` makes it an option there).
    pub fn default_learn_location_sigma(self) -> bool {
        self == Self::Catch
    }

    /// PPO Random's glimpse features on this game: 512 on the paper's games (its code's
    /// glimpse network ends in an FC of 512 on every game, not in GBAC's `h_g`), GBAC's
    /// `h_g` (`None`) on the native tasks.
    pub fn default_random_h_g(self) -> Option<usize> {
        match self {
            Self::Pong | Self::SpaceInvaders | Self::CarRacing => {
                Some(gbac_networks::PAPER_RANDOM_H_G)
            }
            Self::Catch => None,
        }
    }

    /// The model's frame `[C, H, W]` (before frame stacking).
    pub fn frame(self, resize: bool) -> FrameShape {
        match self {
            Self::Pong | Self::SpaceInvaders if resize => FrameShape::new(1, 84, 84),
            Self::Pong | Self::SpaceInvaders => FrameShape::new(1, 210, 160),
            Self::CarRacing => FrameShape::new(1, 96, 96),
            Self::Catch => FrameShape::new(1, 48, 32),
        }
    }

    /// The action space.
    pub fn actions(self) -> ActionSpec {
        match self {
            Self::Pong | Self::SpaceInvaders => ActionSpec::Discrete(6),
            Self::CarRacing => ActionSpec::Continuous(3),
            Self::Catch => ActionSpec::Discrete(3),
        }
    }
}

/// The model of an experiment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Algo {
    /// GBAC: learns where to look and what to do.
    Gbac,
    /// PPO on 4 stacked full frames.
    Ppo,
    /// PPO+LSTM on one full frame.
    PpoLstm,
    /// PPO with GBAC's glimpse network at uniformly random locations.
    PpoRandom,
}

impl Algo {
    /// Its name in files and tables.
    pub fn name(self) -> &'static str {
        match self {
            Self::Gbac => "gbac",
            Self::Ppo => "ppo",
            Self::PpoLstm => "ppo-lstm",
            Self::PpoRandom => "ppo-random",
        }
    }

    /// Whether it reads glimpses.
    pub fn has_glimpse(self) -> bool {
        matches!(self, Self::Gbac | Self::PpoRandom)
    }
}

/// Everything one run needs; saved as `experiment.json` in its run directory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Experiment {
    /// The game.
    pub game: Game,
    /// The model.
    pub algo: Algo,
    /// Glimpse patches (GBAC, PPO Random).
    pub patches: usize,
    /// Glimpse size (GBAC, PPO Random).
    pub glimpse: usize,
    /// Atari: resize frames to 84x84 instead of the full 210x160.
    pub resize: bool,
    /// GBAC's location sigma (the starting value when learned).
    pub location_sigma: f64,
    /// Learn GBAC's location sigma (a log-sigma per coordinate) instead of fixing it.
    #[serde(default)]
    pub learn_location_sigma: bool,
    /// The paper code's quirk: GBAC's locator reads a detached location-LSTM output.
    #[serde(default)]
    pub detach_locator_input: bool,
    /// PPO Random's glimpse features (the FC after its glimpse CNN); `None`: GBAC's `h_g`,
    /// as runs saved before this setting have it.
    #[serde(default)]
    pub random_h_g: Option<usize>,
    /// Where the Python games run.
    pub backend: Backend,
    /// Where the networks compute (`--device`; may change on resume: checkpoints hold host
    /// values).
    #[serde(default)]
    pub device: crate::device::DeviceChoice,
    /// Test episodes of the best checkpoint.
    pub eval_episodes: usize,
    /// The PPO settings (seed included).
    pub train: TrainConfig,
}

/// The fields of an [`Experiment`] a resumed run may change (`--total-steps`,
/// `--eval-episodes`, `--device`); any other must match the run.
pub const RESUMABLE: [&str; 3] = ["total_timesteps", "eval_episodes", "device"];

/// The file an experiment is saved in, inside its run directory.
pub const EXPERIMENT_FILE: &str = "experiment.json";

impl Experiment {
    /// The paper's setting of `algo` on `game`.
    pub fn new(game: Game, algo: Algo) -> Self {
        let (patches, glimpse) = game.default_glimpse();
        Self {
            game,
            algo,
            patches,
            glimpse,
            resize: false,
            location_sigma: game.default_location_sigma(),
            learn_location_sigma: game.default_learn_location_sigma(),
            detach_locator_input: false,
            random_h_g: game.default_random_h_g(),
            backend: Backend::Gymnasium,
            device: crate::device::DeviceChoice::Cpu,
            eval_episodes: 100,
            train: game.train_config(),
        }
    }

    /// A directory name that tells the run apart: `pong-gbac-3p40-s1`.
    pub fn run_name(&self) -> String {
        let glimpse = if self.algo.has_glimpse() {
            format!("-{}p{}", self.patches, self.glimpse)
        } else {
            String::new()
        };
        let size = if self.resize { "-84" } else { "" };
        format!(
            "{}-{}{glimpse}{size}-s{}",
            self.game.name(),
            self.algo.name(),
            self.train.seed
        )
    }

    /// The frame the model reads, frame stacking included.
    pub fn model_frame(&self) -> FrameShape {
        let f = self.game.frame(self.resize);
        if self.algo == Algo::Ppo {
            FrameShape::new(4 * f.channels, f.height, f.width)
        } else {
            f
        }
    }

    /// Pixels the model reads per step (the paper's measure of perception cost).
    pub fn pixels_per_step(&self) -> usize {
        let f = self.game.frame(self.resize);
        if self.algo.has_glimpse() {
            RetinaConfig::new(self.glimpse, self.patches).pixels_per_glimpse(f.channels)
        } else {
            f.len()
        }
    }

    /// Checks the settings, the glimpse against the frame included.
    ///
    /// # Errors
    /// A message naming the bad setting.
    pub fn validate(&self) -> Result<()> {
        self.train
            .validate()
            .map_err(|e| name_flags(&e.to_string()))?;
        if self.resize && !matches!(self.game, Game::Pong | Game::SpaceInvaders) {
            return Err(format!("--resize is for Atari games, not {}", self.game.name()).into());
        }
        self.device.device()?;
        if self.random_h_g == Some(0) {
            return Err("--random-h-g is 0: PPO Random needs at least one glimpse feature".into());
        }
        if self.eval_episodes == 0 {
            return Err("--eval-episodes is 0: test at least one episode".into());
        }
        if self.algo.has_glimpse() {
            Retina::new(
                &RetinaConfig::new(self.glimpse, self.patches),
                self.game.frame(self.resize),
            )
            .map_err(|e| format!("glimpse {}p x {}: {e}", self.patches, self.glimpse))?;
        }
        Ok(())
    }

    /// Builds the model (weights from the seed) and hands it to `task`.
    ///
    /// # Errors
    /// Invalid model settings, and whatever `task` returns.
    pub fn with_model<T: ModelTask>(&self, task: T) -> Result<T::Output> {
        let device = self.device.device()?.autodiff();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(self.train.seed ^ 0x6762_6163_696e_6974);
        let (gbac, ppo_lstm, ppo) = self.model_presets();
        match self.algo {
            Algo::Gbac => task.run(gbac.init_with_rng(&mut rng, &device)?, self),
            Algo::PpoRandom => task.run(
                self.random_config(&gbac).init_with_rng(&mut rng, &device)?,
                self,
            ),
            Algo::PpoLstm => task.run(ppo_lstm.init_with_rng(&mut rng, &device)?, self),
            Algo::Ppo => task.run(ppo.init_with_rng(&mut rng, &device)?, self),
        }
    }

    /// PPO Random's configuration: [`PpoRandomConfig::matching`] `gbac`, with this
    /// experiment's [`random_h_g`](Self::random_h_g) glimpse features when it has one.
    ///
    /// ```
    /// use gbac::experiment::{Algo, Experiment, Game};
    ///
    /// let pong = Experiment::new(Game::Pong, Algo::PpoRandom);
    /// let (gbac, _, _) = pong.model_presets();
    /// assert_eq!((gbac.h_g, pong.random_config(&gbac).h_g), (384, 512));
    /// ```
    pub fn random_config(&self, gbac: &GbacConfig) -> PpoRandomConfig {
        let config = PpoRandomConfig::matching(gbac);
        match self.random_h_g {
            Some(h_g) => config.with_h_g(h_g),
            None => config,
        }
    }

    /// The models' configurations for this game, frame and retina: the networks' presets
    /// (Catch the small ones, CarRacing GBAC's `h_g` 512), GBAC's with this experiment's
    /// sigma settings. PPO Random's is [`random_config`](Self::random_config) of GBAC's.
    pub fn model_presets(&self) -> (GbacConfig, PpoLstmConfig, PpoConfig) {
        let frame = self.game.frame(self.resize);
        let retina = RetinaConfig::new(self.glimpse, self.patches);
        let actions = self.game.actions();
        let stacked = frame.with_channels(4 * frame.channels);
        let (gbac, ppo_lstm, ppo) = match self.game {
            Game::Catch => (
                GbacConfig::small(frame, retina, actions),
                PpoLstmConfig::small(frame, actions),
                PpoConfig::small(stacked, actions),
            ),
            Game::CarRacing => (
                GbacConfig {
                    retina,
                    ..GbacConfig::car_racing()
                },
                PpoLstmConfig::new(frame, actions),
                PpoConfig::new(stacked, actions),
            ),
            Game::Pong | Game::SpaceInvaders => (
                GbacConfig::new(frame, retina, actions),
                PpoLstmConfig::new(frame, actions),
                PpoConfig::new(stacked, actions),
            ),
        };
        let gbac = gbac
            .with_location_sigma(self.location_sigma)
            .with_learn_location_sigma(self.learn_location_sigma)
            .with_detach_locator_input(self.detach_locator_input);
        (gbac, ppo_lstm, ppo)
    }

    /// `num_envs` environments of the game, with the model's frame stacking.
    ///
    /// # Errors
    /// Environment errors (for the Python games: provisioning, worker start-up).
    pub fn make_envs(&self, num_envs: usize) -> Result<Box<dyn VecEnv>> {
        self.make_envs_with(num_envs, &RunOptions::default())
    }

    /// [`make_envs`](Self::make_envs) with the Python workers' reply timeout of `options`.
    ///
    /// # Errors
    /// As [`make_envs`](Self::make_envs).
    pub fn make_envs_with(&self, num_envs: usize, options: &RunOptions) -> Result<Box<dyn VecEnv>> {
        let stack = (self.algo == Algo::Ppo).then_some(4);
        match self.game {
            Game::Catch => {
                let envs = (0..num_envs)
                    .map(|_| -> Result<Box<dyn Env>> {
                        let env = EpisodeStatistics::new(Catch::new(CatchConfig::small())?);
                        Ok(match stack {
                            Some(k) => Box::new(FrameStack::new(env, k)?),
                            None => Box::new(env),
                        })
                    })
                    .collect::<Result<Vec<_>>>()?;
                Ok(Box::new(ThreadedVecEnv::new(envs)?))
            }
            _ => {
                let mut config = GymConfig::for_id(self.game.env_id())
                    .with_backend(self.backend)
                    .with_num_envs(num_envs);
                if self.resize {
                    config = config.with_resize([84, 84]);
                }
                if let Some(k) = stack {
                    config = config.with_frame_stack(k);
                }
                if let Some(t) = options.env_timeout {
                    config = config.with_timeout(t);
                }
                Ok(Box::new(config.build()?))
            }
        }
    }

    /// Writes `experiment.json` into `dir` (atomically).
    ///
    /// # Errors
    /// I/O errors, with the path.
    pub fn save(&self, dir: &Path) -> Result<()> {
        self.save_file(&dir.join(EXPERIMENT_FILE))
    }

    /// Writes the experiment to the file `path` (atomically; its directory is created).
    ///
    /// # Errors
    /// I/O errors, with the path.
    pub fn save_file(&self, path: &Path) -> Result<()> {
        let dir = path.parent().unwrap_or(Path::new("."));
        std::fs::create_dir_all(dir)
            .map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
        let name = path
            .file_name()
            .map_or("experiment".into(), |n| n.to_string_lossy());
        let tmp = dir.join(format!(".{name}.tmp"));
        std::fs::write(&tmp, serde_json::to_vec_pretty(self)?)
            .and_then(|()| std::fs::rename(&tmp, path))
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
        Ok(())
    }

    /// How `other` differs from this saved run in what a resume cannot change (anything but
    /// [`RESUMABLE`]): one `--flag (the run has A, given B)` per field, in field order.
    ///
    /// ```
    /// use gbac::experiment::{Algo, Experiment, Game};
    ///
    /// let saved = Experiment::new(Game::Pong, Algo::Gbac);
    /// let mut other = saved.clone();
    /// other.train.total_timesteps = 30_000_000; // may change on resume
    /// assert!(saved.resume_conflicts(&other).is_empty());
    /// other.train.learning_rate = 1e-3;
    /// assert_eq!(
    ///     saved.resume_conflicts(&other),
    ///     ["--learning-rate (the run has 0.00025, given 0.001)"]
    /// );
    /// ```
    pub fn resume_conflicts(&self, other: &Experiment) -> Vec<String> {
        fn leaves(path: &str, v: serde_json::Value, out: &mut Vec<(String, serde_json::Value)>) {
            match v {
                serde_json::Value::Object(map) => {
                    for (k, v) in map {
                        let path = if path.is_empty() {
                            k
                        } else {
                            format!("{path}.{k}")
                        };
                        leaves(&path, v, out);
                    }
                }
                v => out.push((path.to_owned(), v)),
            }
        }
        let fields = |e: &Experiment| {
            let mut out = Vec::new();
            leaves(
                "",
                serde_json::to_value(e).expect("experiments serialise"),
                &mut out,
            );
            out
        };
        fields(self)
            .into_iter()
            .zip(fields(other))
            .filter_map(|((path, before), (_, after))| {
                let name = path.rsplit('.').next().unwrap_or(&path);
                (before != after && !RESUMABLE.contains(&name)).then(|| {
                    let flag = flag_of(name).map_or(path.clone(), str::to_owned);
                    format!("{flag} (the run has {before}, given {after})")
                })
            })
            .collect()
    }

    /// Reads an experiment file (an `experiment.json`, or one written by
    /// [`save_file`](Self::save_file)).
    ///
    /// # Errors
    /// A missing or unreadable file, named.
    pub fn load_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("cannot read the experiment file {}: {e}", path.display()))?;
        Ok(serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?)
    }

    /// Reads the experiment of a run directory.
    ///
    /// # Errors
    /// When `dir` has no readable `experiment.json`.
    pub fn load(dir: &Path) -> Result<Self> {
        let path = dir.join(EXPERIMENT_FILE);
        if !path.is_file() {
            return Err(format!(
                "{} is not a gbac run directory (it has no {EXPERIMENT_FILE})",
                dir.display()
            )
            .into());
        }
        Self::load_file(&path)
    }

    /// The model's layer table and parameter total.
    ///
    /// # Errors
    /// Invalid model settings.
    pub fn summary(&self) -> Result<gbac_networks::ModelSummary> {
        struct Summary;
        impl ModelTask for Summary {
            type Output = gbac_networks::ModelSummary;
            fn run<A: Agent + Clone + Send + 'static>(
                self,
                model: A,
                _: &Experiment,
            ) -> Result<Self::Output> {
                Ok(model.summary())
            }
        }
        self.with_model(Summary)
    }

    /// Trains into `dir` (resuming the run there if `resume`), with progress on stdout and
    /// Ctrl-C stopping at the next update with a checkpoint.
    ///
    /// A new run refuses a directory that already holds one (nothing is overwritten); a
    /// resumed run must be the one its `experiment.json` describes (load it with
    /// [`Experiment::load`]).
    ///
    /// # Errors
    /// Bad settings, an occupied or mismatched run directory, environment failures, a
    /// diverging loss (the run stops with its last good checkpoint kept).
    pub fn train(&self, dir: &Path, resume: bool) -> Result<TrainSummary> {
        self.train_with(dir, resume, RunOptions::default())
    }

    /// Readies `dir` for this run: starts again a run that stopped before its first
    /// checkpoint, checks a resume against the saved settings, continues the same run
    /// when its command is given again, or writes `experiment.json` for a new one.
    /// Returns whether to resume from `latest.ckpt`.
    fn prepare_run_dir(&self, dir: &Path, resume: bool) -> Result<bool> {
        let run = RunDir::new(dir);
        let has_experiment = dir.join(EXPERIMENT_FILE).is_file();
        if has_experiment && !run.latest().is_file() {
            self.restart_dead_end(dir, &run)?;
            Ok(false)
        } else if resume {
            self.check_resume(dir, &run)?;
            Ok(true)
        } else if has_experiment || run.latest().is_file() {
            self.continue_same_run(dir)?;
            Ok(true)
        } else {
            self.save(dir)?;
            Ok(false)
        }
    }

    /// A run that stopped before its first checkpoint (killed in its first update, a
    /// missing Python, a bad coefficient) left its settings and nothing to continue: the
    /// same command, or --resume, starts it again instead of a dead end.
    fn restart_dead_end(&self, dir: &Path, run: &RunDir) -> Result<()> {
        let saved = Experiment::load(dir)?;
        if saved != *self {
            return Err(format!(
                "{} holds a run with other settings ({}) that stopped before its first \
                 checkpoint: start it again with its own settings (`--run-dir {} --resume`), \
                 or choose another --run-dir",
                dir.display(),
                saved.summary_line(),
                dir.display()
            )
            .into());
        }
        println!(
            "{} holds a run that stopped before its first checkpoint: starting it again \
             from scratch",
            dir.display()
        );
        for stale in [run.metrics(), run.episodes()] {
            match std::fs::remove_file(&stale) {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => return Err(format!("{}: {e}", stale.display()).into()),
            }
        }
        Ok(())
    }

    /// A resume keeps the saved settings but for those [`RESUMABLE`] lists, and a length no
    /// shorter than the steps done.
    fn check_resume(&self, dir: &Path, run: &RunDir) -> Result<()> {
        let saved = Experiment::load(dir)?;
        let conflicts = saved.resume_conflicts(self);
        if !conflicts.is_empty() {
            return Err(format!(
                "{} holds a run with other settings ({}; here {}); resume it as saved: \
                 `--run-dir {} --resume` uses its experiment.json",
                dir.display(),
                saved.summary_line(),
                conflicts.join("; "),
                dir.display()
            )
            .into());
        }
        if saved.train.total_timesteps != self.train.total_timesteps {
            let done = gbac_ppo::Checkpoint::load_meta(&run.latest())?.global_step;
            if self.train.steps_to_train() < done {
                return Err(format!(
                    "--total-steps {}: the run in {} has already trained {done} steps; \
                     give at least that many",
                    self.train.total_timesteps,
                    dir.display()
                )
                .into());
            }
            println!(
                "{} the run from {} to {} steps ({} done)",
                if self.train.total_timesteps > saved.train.total_timesteps {
                    "extending"
                } else {
                    "shortening"
                },
                saved.train.steps_to_train(),
                self.train.steps_to_train(),
                done
            );
        }
        if saved != *self {
            self.save(dir)?;
        }
        Ok(())
    }

    /// The same command again (a rerun, a requeued Slurm task) continues its own run;
    /// anything else is refused, so that nothing is overwritten.
    fn continue_same_run(&self, dir: &Path) -> Result<()> {
        let saved = Experiment::load(dir).ok();
        if saved.as_ref() != Some(self) {
            return Err(format!(
                "{} already holds a run{}: continue it with --run-dir {} --resume, or \
                 choose another --run-dir",
                dir.display(),
                saved.map_or(String::new(), |s| format!(
                    " with other settings ({})",
                    s.summary_line()
                )),
                dir.display()
            )
            .into());
        }
        println!(
            "{} holds this run (the same settings) with a checkpoint: continuing it",
            dir.display()
        );
        Ok(())
    }

    /// Says so when the budget is not a whole number of rollouts.
    fn announce_rounding(&self) {
        if !self
            .train
            .total_timesteps
            .is_multiple_of(self.train.batch_size() as u64)
        {
            println!(
                "{} steps is not a whole number of rollouts ({} envs x {} steps): training {} \
             updates, {} steps",
                self.train.total_timesteps,
                self.train.num_envs,
                self.train.num_steps,
                self.train.num_updates(),
                self.train.steps_to_train()
            );
        }
    }

    /// [`train`](Self::train) with `options`. A resumed run may differ from its saved
    /// `experiment.json` in its length (`train.total_timesteps`: it is extended or shortened,
    /// never below the steps done) and its `eval_episodes`; the saved file is updated.
    ///
    /// # Errors
    /// As [`train`](Self::train); a length below the steps the resumed run has done.
    pub fn train_with(
        &self,
        dir: &Path,
        resume: bool,
        options: RunOptions,
    ) -> Result<TrainSummary> {
        self.validate()?;
        // Held from before the directory is looked at (a dead-end restart removes logs)
        // until training ends: a second process on it is refused, naming this one.
        let _lock = gbac_ppo::RunLock::acquire(dir)?;
        let resume = self.prepare_run_dir(dir, resume)?;
        self.announce_rounding();
        struct Train<'a> {
            dir: &'a Path,
            resume: bool,
            options: RunOptions,
        }
        impl ModelTask for Train<'_> {
            type Output = TrainSummary;
            fn run<A: Agent + Clone + Send + 'static>(
                self,
                model: A,
                exp: &Experiment,
            ) -> Result<TrainSummary> {
                let envs = exp.make_envs_with(exp.train.num_envs, &self.options)?;
                let mut trainer = if self.resume {
                    let mut t = Trainer::resume(self.dir, model, envs)?;
                    t.set_total_timesteps(exp.train.total_timesteps)?;
                    t
                } else {
                    Trainer::new(model, envs, exp.train.clone())?.with_run_dir(self.dir)?
                }
                .with_progress(ProgressMode::Auto)
                .with_checkpoint_every(self.options.checkpoint_every)
                .with_tensorboard(self.options.tensorboard);
                let _stop = StopGuard::install(trainer.stop_handle())?;
                println!("{}: {}", exp.run_name(), exp.summary_line());
                Ok(trainer.train()?)
            }
        }
        self.with_model(Train {
            dir,
            resume,
            options,
        })
    }

    /// One line describing the run, for logs.
    pub fn summary_line(&self) -> String {
        let glimpse = if self.algo.has_glimpse() {
            format!(", glimpse {}p x {}", self.patches, self.glimpse)
        } else {
            String::new()
        };
        format!(
            "{} on {}{glimpse}, {} steps ({} updates of {} envs x {}), seed {}",
            self.algo.name(),
            self.game.env_id(),
            self.train.steps_to_train(),
            self.train.num_updates(),
            self.train.num_envs,
            self.train.num_steps,
            self.train.seed
        )
    }

    /// Tests the run's best checkpoint for `eval_episodes` episodes and writes
    /// `results.json`, `learning_curve.png`, `heatmap.png` and `episode.gif` into `dir`.
    ///
    /// # Errors
    /// A run directory without a checkpoint, environment failures.
    pub fn evaluate(&self, dir: &Path) -> Result<Results> {
        eval::evaluate(self, dir)
    }
}

/// How a run is carried out, besides its settings: what may differ between a run and its
/// resumption without changing what it learns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunOptions {
    /// How often `latest.ckpt` is written (default every 5 minutes).
    pub checkpoint_every: CheckpointEvery,
    /// How long a Python worker may take to answer (default: [`GymConfig`]'s 60 s).
    pub env_timeout: Option<std::time::Duration>,
    /// Keep a TensorBoard event file in the run directory (default on; `--no-tensorboard`
    /// turns it off; see [`gbac_ppo::tensorboard`]).
    pub tensorboard: bool,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            checkpoint_every: CheckpointEvery::default(),
            env_timeout: None,
            tensorboard: true,
        }
    }
}

/// The command-line flag of each [`TrainConfig`] field.
pub fn flag_of(field: &str) -> Option<&'static str> {
    Some(match field {
        "total_timesteps" => "--total-steps",
        "num_envs" => "--num-envs",
        "num_steps" => "--num-steps",
        "num_minibatches" => "--num-minibatches",
        "update_epochs" => "--update-epochs",
        "update_shards" => "--update-shards",
        "learning_rate" => "--learning-rate",
        "loc_learning_rate" => "--loc-learning-rate",
        "clip_coef" => "--clip-coef",
        "loc_clip_coef" => "--loc-clip-coef",
        "ent_coef" => "--ent-coef",
        "loc_ent_coef" => "--loc-ent-coef",
        "vf_coef" => "--vf-coef",
        "max_grad_norm" => "--max-grad-norm",
        "gamma" => "--gamma",
        "gae_lambda" => "--gae-lambda",
        "target_kl" => "--target-kl",
        "adam_eps" => "--adam-eps",
        "seed" => "--seed",
        "eval_episodes" => "--eval-episodes",
        "location_sigma" => "--location-sigma",
        "patches" => "--patches",
        "glimpse" => "--glimpse",
        "random_h_g" => "--random-h-g",
        _ => return None,
    })
}

/// `message` with each config field name replaced by its flag (`num_envs` -> `--num-envs`).
fn name_flags(message: &str) -> String {
    let mut out = String::with_capacity(message.len() + 16);
    let mut word = String::new();
    let flush = |word: &mut String, out: &mut String| {
        out.push_str(flag_of(word).unwrap_or(word));
        word.clear();
    };
    for ch in message.chars() {
        if ch.is_ascii_lowercase() || ch == '_' {
            word.push(ch);
        } else {
            flush(&mut word, &mut out);
            out.push(ch);
        }
    }
    flush(&mut word, &mut out);
    out
}

/// Something to do with a freshly built model of whichever type the experiment names.
pub trait ModelTask {
    /// What it gives back.
    type Output;
    /// Runs with the model.
    ///
    /// # Errors
    /// Whatever the task can fail with.
    fn run<A: Agent + Clone + Send + 'static>(
        self,
        model: A,
        exp: &Experiment,
    ) -> Result<Self::Output>;
}

/// The trainer a signal stops: set once per process, pointed at each run in turn.
static CURRENT_STOP: Mutex<Option<Arc<AtomicBool>>> = Mutex::new(None);
static HANDLER: std::sync::OnceLock<std::result::Result<(), String>> = std::sync::OnceLock::new();
/// The signal that stopped the last run (0: none).
static STOPPED_BY: AtomicI32 = AtomicI32::new(0);

/// The signal (`SIGINT` 2, `SIGTERM` 15) that stopped the last run of this process, if one
/// did. A program that trains exits with `128 + signal` then (130, 143), as shells expect
/// of a process a signal ended; the examples' [`cli::main`] does.
pub fn stopped_by_signal() -> Option<i32> {
    match STOPPED_BY.load(Ordering::SeqCst) {
        0 => None,
        sig => Some(sig),
    }
}

pub(crate) fn signal_name(sig: i32) -> &'static str {
    match sig {
        signal_hook::consts::SIGINT => "SIGINT (Ctrl-C)",
        signal_hook::consts::SIGTERM => "SIGTERM",
        _ => "a signal",
    }
}

/// While alive, SIGINT (Ctrl-C) and SIGTERM (what schedulers such as Slurm send before they
/// kill a job) ask this trainer to stop after its current update, with a checkpoint; a second
/// signal stops the process at once. Outside training a signal ends the process as usual.
struct StopGuard;

impl StopGuard {
    fn install(stop: Arc<AtomicBool>) -> Result<Self> {
        HANDLER
            .get_or_init(|| {
                use signal_hook::consts::{SIGINT, SIGTERM};
                let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM])
                    .map_err(|e| format!("cannot handle SIGINT/SIGTERM: {e}"))?;
                std::thread::Builder::new()
                    .name("gbac-signals".into())
                    .spawn(move || {
                        for sig in signals.forever() {
                            let current = CURRENT_STOP
                                .lock()
                                .unwrap_or_else(|p| p.into_inner())
                                .clone();
                            match current {
                                Some(stop) if !stop.load(Ordering::SeqCst) => {
                                    STOPPED_BY.store(sig, Ordering::SeqCst);
                                    eprintln!(
                                        "\n{} received: stopping after this update with a \
                                         checkpoint (send it again to stop at once)...",
                                        signal_name(sig)
                                    );
                                    stop.store(true, Ordering::SeqCst);
                                }
                                Some(_) => {
                                    eprintln!(
                                        "\n{} again: stopping now, without waiting for the \
                                         update (the last checkpoint stays)",
                                        signal_name(sig)
                                    );
                                    std::process::exit(128 + sig);
                                }
                                None => std::process::exit(128 + sig),
                            }
                        }
                    })
                    .map(|_| ())
                    .map_err(|e| format!("cannot start the signal thread: {e}"))
            })
            .clone()?;
        STOPPED_BY.store(0, Ordering::SeqCst);
        *CURRENT_STOP.lock().unwrap_or_else(|p| p.into_inner()) = Some(stop);
        Ok(Self)
    }
}

impl Drop for StopGuard {
    fn drop(&mut self) {
        *CURRENT_STOP.lock().unwrap_or_else(|p| p.into_inner()) = None;
    }
}

/// The default run directory of an experiment: `runs/<run name>`.
pub fn default_run_dir(exp: &Experiment) -> PathBuf {
    PathBuf::from("runs").join(exp.run_name())
}
