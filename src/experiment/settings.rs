//! An experiment's settings: what a run is (`experiment.json`), the models and envs it
//! builds, and how a resume may differ from it.

use std::path::{Path, PathBuf};

use gbac_envs::native::{Catch, CatchConfig};
use gbac_envs::wrappers::{EpisodeStatistics, FrameStack};
use gbac_envs::{Env, ThreadedVecEnv, VecEnv};
use gbac_glimpse::{FrameShape, Retina, RetinaConfig};
use gbac_gym::{Backend, GymConfig};
use gbac_networks::{ActionSpec, Agent, GbacConfig, PpoConfig, PpoLstmConfig, PpoRandomConfig};
use gbac_ppo::{CheckpointEvery, TrainConfig};
use rand::SeedableRng;
use rand::rngs::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

use super::{Algo, Game, Result};

/// Everything one run needs; saved as `experiment.json` in its run directory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Experiment {
    /// The game.
    pub game: Game,
    /// [`Game::Atari`]'s ALE id (`BreakoutNoFrameskip-v4`, `ALE/MsPacman-v5`); `None` for
    /// the other games, whose id is [`Game::env_id`].
    #[serde(default)]
    pub env_id: Option<String>,
    /// [`Game::Atari`]'s action count, asked of the game when the experiment is made
    /// ([`Experiment::atari`]); `None` for the other games.
    #[serde(default)]
    pub num_actions: Option<usize>,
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
            env_id: None,
            num_actions: None,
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

    /// `algo` on the ALE game `env_id` ([`Game::Atari`]), with Pong's settings; asks the
    /// game for its action count (which starts a Python worker for a moment).
    ///
    /// ```no_run
    /// use gbac::experiment::{Algo, Experiment};
    ///
    /// # fn main() -> gbac::experiment::Result<()> {
    /// let breakout = Experiment::atari("BreakoutNoFrameskip-v4", Algo::Gbac)?;
    /// assert_eq!(breakout.num_actions, Some(4));
    /// assert_eq!(breakout.run_name(), "breakout-v4-gbac-3p40-s1");
    /// # Ok(())
    /// # }
    /// ```
    ///
    /// # Errors
    /// An id ALE does not know (the message says how to list the valid ones), a game with
    /// continuous actions, a missing Python.
    pub fn atari(env_id: &str, algo: Algo) -> Result<Self> {
        let mut exp = Self::new(Game::Atari, algo);
        exp.env_id = Some(env_id.to_owned());
        exp.ask_num_actions()?;
        Ok(exp)
    }

    /// Fills [`num_actions`](Self::num_actions) of a [`Game::Atari`] experiment from the
    /// game (one env on one worker); nothing for the other games or when it is known.
    ///
    /// # Errors
    /// As [`Experiment::atari`].
    pub fn ask_num_actions(&mut self) -> Result<()> {
        if self.game != Game::Atari || self.num_actions.is_some() {
            return Ok(());
        }
        let id = self.env_id.clone().ok_or(
            "an Atari experiment names its game: --env-id ID (e.g. BreakoutNoFrameskip-v4)",
        )?;
        if id.starts_with("CarRacing") {
            return Err(
                format!("{id} is not an ALE game: run it with the car_racing example").into(),
            );
        }
        let envs = gym_config(&id)
            .with_backend(self.backend)
            .with_num_envs(1)
            .with_workers(1)
            .build()
            .map_err(|e| unknown_id(&id, &e.to_string()))?;
        match envs.action_space() {
            gbac_envs::ActionSpace::Discrete(n) => self.num_actions = Some(*n),
            other => {
                return Err(format!(
                    "{id} has continuous actions ({other}); the Atari settings need discrete ones"
                )
                .into());
            }
        }
        Ok(())
    }

    /// The game's environment id: [`env_id`](Self::env_id) for [`Game::Atari`], else the
    /// game's own.
    pub fn env_id(&self) -> &str {
        self.env_id.as_deref().unwrap_or(self.game.env_id())
    }

    /// The game's name in file and directory names: [`atari_name`](super::atari_name) of
    /// the id for [`Game::Atari`] (`breakout-v4`), else [`Game::name`].
    pub fn game_name(&self) -> String {
        match (&self.env_id, self.game) {
            (Some(id), Game::Atari) => super::atari_name(id),
            _ => self.game.name().to_owned(),
        }
    }

    /// The action space of the models: the game's.
    ///
    /// # Errors
    /// A [`Game::Atari`] experiment whose action count is not known yet (see
    /// [`ask_num_actions`](Self::ask_num_actions)).
    pub fn actions(&self) -> Result<ActionSpec> {
        match (self.game.actions(), self.num_actions) {
            (Some(a), _) => Ok(a),
            (None, Some(n)) => Ok(ActionSpec::Discrete(n)),
            (None, None) => Err(format!(
                "the action count of {} is not known: make the experiment with                  Experiment::atari, or call ask_num_actions",
                self.env_id()
            )
            .into()),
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
            self.game_name(),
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
        if self.resize && !self.game.is_atari() {
            return Err(format!("--resize is for Atari games, not {}", self.game.name()).into());
        }
        match (self.game, &self.env_id) {
            (Game::Atari, None) => {
                return Err(
                    "the atari example needs --env-id ID (e.g. BreakoutNoFrameskip-v4)".into(),
                );
            }
            (Game::Atari, Some(_)) => {
                self.actions()?;
            }
            (game, Some(id)) => {
                return Err(format!(
                    "--env-id {id} is for the atari example; the {} example plays {}",
                    game.name(),
                    game.env_id()
                )
                .into());
            }
            _ => {}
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
        let (gbac, ppo_lstm, ppo) = self.model_presets()?;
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
    /// let (gbac, _, _) = pong.model_presets().unwrap();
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
    ///
    /// # Errors
    /// A [`Game::Atari`] experiment whose action count is not known (see
    /// [`actions`](Self::actions)).
    pub fn model_presets(&self) -> Result<(GbacConfig, PpoLstmConfig, PpoConfig)> {
        let frame = self.game.frame(self.resize);
        let retina = RetinaConfig::new(self.glimpse, self.patches);
        let actions = self.actions()?;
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
            Game::Pong | Game::SpaceInvaders | Game::Atari => (
                GbacConfig::new(frame, retina, actions),
                PpoLstmConfig::new(frame, actions),
                PpoConfig::new(stacked, actions),
            ),
        };
        let gbac = gbac
            .with_location_sigma(self.location_sigma)
            .with_learn_location_sigma(self.learn_location_sigma)
            .with_detach_locator_input(self.detach_locator_input);
        Ok((gbac, ppo_lstm, ppo))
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
                let mut config = gym_config(self.env_id())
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

    /// Every setting as `experiment.json` holds it, by dotted path (`train.target_kl`), in
    /// field order: what a resume and a report compare runs by.
    ///
    /// ```
    /// use gbac::experiment::{Algo, Experiment, Game};
    ///
    /// let fields = Experiment::new(Game::Pong, Algo::Gbac).fields();
    /// let seed = fields.iter().find(|(path, _)| path == "train.seed").unwrap();
    /// assert_eq!(seed.1, serde_json::json!(1));
    /// ```
    pub fn fields(&self) -> Vec<(String, serde_json::Value)> {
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
        let mut out = Vec::new();
        leaves(
            "",
            serde_json::to_value(self).expect("experiments serialise"),
            &mut out,
        );
        out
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
        self.fields()
            .into_iter()
            .zip(other.fields())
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
            self.env_id(),
            self.train.steps_to_train(),
            self.train.num_updates(),
            self.train.num_envs,
            self.train.num_steps,
            self.train.seed
        )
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
    /// Step one part of the envs while the model acts on the next
    /// ([`TrainConfig::act_parts`], [`gbac_ppo::Trainer::with_overlap`]; default on,
    /// `--no-overlap` turns it off). The numbers are the same either way.
    pub overlap: bool,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            checkpoint_every: CheckpointEvery::default(),
            env_timeout: None,
            tensorboard: true,
            overlap: true,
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
        "act_parts" => "--act-parts",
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
        "env_id" => "--env-id",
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

/// The default run directory of an experiment: `runs/<run name>`.
pub fn default_run_dir(exp: &Experiment) -> PathBuf {
    PathBuf::from("runs").join(exp.run_name())
}

/// The error of an ALE id the bridge could not make: what the game said, and where the valid
/// ids come from.
fn unknown_id(id: &str, error: &str) -> super::Error {
    format!(
        "cannot make the ALE game {id}: {error}\nALE's ids are gymnasium's registry after \
         `import ale_py`: the v4 ids are `<Game>NoFrameskip-v4` (e.g. BreakoutNoFrameskip-v4, \
         MsPacmanNoFrameskip-v4), the v5 ones `ALE/<Game>-v5`; list them with\n    \
         <python> -c \"import gymnasium as gym, ale_py; gym.register_envs(ale_py); \
         print([i for i in gym.registry if 'NoFrameskip-v4' in i or i.startswith('ALE/')])\"\n\
         (<python>: gbac's managed Python, `cargo run --release -p gbac-gym --example gym_setup` \
         prints it)"
    )
    .into()
}

/// The bridge's game for `id`: a v5 id (`ALE/Breakout-v5`) is made with `frameskip=1`, since
/// gbac skips frames itself (its sticky actions, v5's protocol, stay).
fn gym_config(id: &str) -> GymConfig {
    let mut config = GymConfig::for_id(id);
    if id.starts_with("ALE/") {
        config
            .make_kwargs
            .insert("frameskip".into(), serde_json::Value::from(1));
    }
    config
}
