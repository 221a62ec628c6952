//! What to build: the game, the backend, the wrapper stack, the workers.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use gbac_envs::wrappers::{
    ClipReward, EpisodeStatistics, EpisodicLife, FireReset, FrameStack, Grayscale, GrayscaleMethod,
    NormalizeReward, Resize, has_fire_action,
};
use gbac_envs::{Env, EnvError};
use serde::{Deserialize, Serialize};

use crate::backend::Backend;
use crate::python::{Python, PythonSource};
use crate::remote::RemoteEnv;
use crate::vec_env::GymVecEnv;
use crate::worker::Worker;

/// A worker shared by the games it hosts.
type SharedWorker = Arc<Mutex<Worker>>;

/// Which kind of game, and so which wrapper stack.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GameKind {
    /// An ALE game (`PongNoFrameskip-v4`, `SpaceInvadersNoFrameskip-v4`, ...).
    Atari,
    /// Box2D `CarRacing-v3`, continuous actions.
    CarRacing,
}

impl GameKind {
    fn as_str(self) -> &'static str {
        match self {
            Self::Atari => "atari",
            Self::CarRacing => "car_racing",
        }
    }
}

/// A bridged game with the paper's wrapper stack (spec §6), built into a [`GymVecEnv`]
/// (or one [`Env`]).
///
/// Atari, innermost first: in the worker, episode statistics on the raw game, no-op reset
/// (30) and max-and-skip (4, the pixel-wise max of the last two RGB frames); in Rust,
/// episodic life, fire reset (when the game has FIRE), reward clipping, optional resize
/// to 84x84 (OpenCV's INTER_AREA) and grayscale (OpenCV's fixed-point `RGB2GRAY` on the
/// max-pooled RGB frame). CarRacing: in the worker, action clipping and max-and-skip; in
/// Rust, episode statistics, grayscale and return normalisation. (Per-pixel observation
/// normalisation sits in front of the retina, in the trainer.)
///
/// The emulator-rate parts run in Python because each agent step is `frame_skip` emulator
/// steps: done in Rust, they would cost a round trip and a full RGB frame per emulator
/// frame. Everything that runs once per agent step is gbac's own tested Rust wrapper, so
/// the grayscale and resize are pixel-exact to OpenCV without OpenCV in Python.
///
/// ```no_run
/// use gbac_envs::{Actions, VecEnv};
/// use gbac_gym::GymConfig;
///
/// # fn main() -> Result<(), gbac_envs::EnvError> {
/// let mut envs = GymConfig::atari("PongNoFrameskip-v4").with_num_envs(8).build()?;
/// assert_eq!(envs.observation_spec().to_string(), "1x210x160");
/// envs.reset(1)?;
/// let step = envs.step(&Actions::Discrete(vec![0; 8]))?;
/// assert_eq!(step.rewards.len(), 8);
/// # Ok(())
/// # }
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct GymConfig {
    /// The environment id, as gymnasium registers it.
    pub id: String,
    /// Which kind of game, and so which wrapper stack.
    pub kind: GameKind,
    /// Which library runs the game.
    pub backend: Backend,
    /// Environments in a [`GymVecEnv`].
    pub num_envs: usize,
    /// Worker processes; `None` is one per core, at most one per env.
    pub workers: Option<usize>,
    /// Atari: the most no-ops at reset (0 turns no-op resets off).
    pub noop_max: u32,
    /// Emulator frames per agent step.
    pub frame_skip: u32,
    /// Atari: end an episode at each lost life (resetting the game only when it is over).
    pub episodic_life: bool,
    /// Atari: press FIRE after each reset, in games that have it.
    pub fire_reset: bool,
    /// Atari: rewards become their sign.
    pub clip_rewards: bool,
    /// Resize to `[height, width]` (the paper's 84x84 option); `None` keeps the full frame.
    pub resize: Option<[usize; 2]>,
    /// Gray frames by this method; `None` keeps RGB.
    pub grayscale: Option<GrayscaleMethod>,
    /// CarRacing: normalise returns with this discount (gymnasium's `NormalizeReward`).
    pub normalize_reward: Option<f64>,
    /// Stack this many frames as channels (the PPO baseline's 4), on top of the stack.
    pub frame_stack: Option<usize>,
    /// Extra keyword arguments for `gymnasium.make` (or `envpool.make`), as JSON.
    pub make_kwargs: serde_json::Map<String, serde_json::Value>,
    /// How long a worker may take to answer a request before it is reported stuck.
    pub timeout: Duration,
    /// The Python to run the workers; `None` resolves one ([`Python::resolve`]).
    pub python: Option<PathBuf>,
}

impl GymConfig {
    /// An Atari game with the paper's stack: full 210x160 gray frames.
    pub fn atari(id: impl Into<String>) -> Self {
        Self {
            id: id.into(),
            kind: GameKind::Atari,
            backend: Backend::Gymnasium,
            num_envs: 8,
            workers: None,
            noop_max: 30,
            frame_skip: 4,
            episodic_life: true,
            fire_reset: true,
            clip_rewards: true,
            resize: None,
            grayscale: Some(GrayscaleMethod::OpenCv),
            normalize_reward: None,
            frame_stack: None,
            make_kwargs: serde_json::Map::new(),
            timeout: Duration::from_secs(60),
            python: None,
        }
    }

    /// `CarRacing-v3` with the paper's stack: 96x96 gray frames, returns normalised with
    /// discount 0.99.
    pub fn car_racing() -> Self {
        Self {
            id: "CarRacing-v3".into(),
            kind: GameKind::CarRacing,
            noop_max: 0,
            episodic_life: false,
            fire_reset: false,
            clip_rewards: false,
            normalize_reward: Some(0.99),
            ..Self::atari("")
        }
    }

    /// The paper's stack for `id`: CarRacing for ids starting with `CarRacing`, Atari
    /// otherwise.
    pub fn for_id(id: &str) -> Self {
        if id.starts_with("CarRacing") {
            Self {
                id: id.into(),
                ..Self::car_racing()
            }
        } else {
            Self::atari(id)
        }
    }

    /// The same with `num_envs` environments.
    pub fn with_num_envs(mut self, num_envs: usize) -> Self {
        self.num_envs = num_envs;
        self
    }

    /// The same on another backend.
    pub fn with_backend(mut self, backend: Backend) -> Self {
        self.backend = backend;
        self
    }

    /// The same with `workers` worker processes.
    pub fn with_workers(mut self, workers: usize) -> Self {
        self.workers = Some(workers);
        self
    }

    /// The same resized to `[height, width]`.
    pub fn with_resize(mut self, size: [usize; 2]) -> Self {
        self.resize = Some(size);
        self
    }

    /// The same with `k` frames stacked as channels.
    pub fn with_frame_stack(mut self, k: usize) -> Self {
        self.frame_stack = Some(k);
        self
    }

    /// The same with another reply timeout.
    pub fn with_timeout(mut self, timeout: Duration) -> Self {
        self.timeout = timeout;
        self
    }

    /// The same on a given Python.
    pub fn with_python(mut self, python: impl Into<PathBuf>) -> Self {
        self.python = Some(python.into());
        self
    }

    /// Worker processes [`GymConfig::build`] starts.
    pub fn worker_count(&self) -> usize {
        let cores = std::thread::available_parallelism().map_or(1, usize::from);
        self.workers.unwrap_or(cores).clamp(1, self.num_envs.max(1))
    }

    /// Checks the settings.
    ///
    /// # Errors
    /// [`EnvError::Config`] naming the bad setting.
    pub fn validate(&self) -> Result<(), EnvError> {
        let bad = |msg: String| Err(EnvError::Config(msg));
        if self.id.is_empty() {
            return bad("the env id is empty: name a game, e.g. PongNoFrameskip-v4".into());
        }
        if self.num_envs == 0 {
            return bad("num_envs is 0: use at least 1".into());
        }
        if self.workers == Some(0) {
            return bad("workers is 0: use at least 1, or None for one per core".into());
        }
        if self.frame_skip == 0 {
            return bad("frame_skip is 0: use 1 for no skipping".into());
        }
        if self.resize.is_some_and(|[h, w]| h == 0 || w == 0) {
            return bad(format!("resize {:?} has a zero side", self.resize));
        }
        if self.timeout.is_zero() {
            return bad("timeout is 0: workers need time to answer".into());
        }
        if let Some(gamma) = self.normalize_reward
            && !(gamma > 0.0 && gamma <= 1.0)
        {
            return bad(format!(
                "normalize_reward's discount {gamma} is outside (0, 1]"
            ));
        }
        Ok(())
    }

    /// Starts the workers and builds [`GymConfig::num_envs`] environments with the stack.
    ///
    /// # Errors
    /// Bad settings, Python that cannot be found or provisioned, an unknown env id (with
    /// close matches), and any worker failure.
    pub fn build(&self) -> Result<GymVecEnv, EnvError> {
        self.validate()?;
        let (workers, games) = self.start(self.num_envs, self.worker_count())?;
        let envs = games
            .into_iter()
            .map(|game| self.stack(game))
            .collect::<Result<Vec<_>, _>>()?;
        GymVecEnv::new(envs, workers)
    }

    /// One environment with the stack, on a worker of its own.
    ///
    /// # Errors
    /// As [`GymConfig::build`].
    pub fn build_env(&self) -> Result<Box<dyn Env>, EnvError> {
        self.validate()?;
        let game = self.build_game()?;
        self.stack(game)
    }

    /// The Python part of one game alone (RGB frames), on a worker of its own.
    ///
    /// # Errors
    /// As [`GymConfig::build`].
    pub fn build_game(&self) -> Result<RemoteEnv, EnvError> {
        self.validate()?;
        let (_, mut games) = self.start(1, 1)?;
        Ok(games.remove(0))
    }

    /// Spawns `workers` workers (in parallel) and makes `n` games on them, contiguous
    /// blocks of envs per worker.
    fn start(
        &self,
        n: usize,
        workers: usize,
    ) -> Result<(Vec<SharedWorker>, Vec<RemoteEnv>), EnvError> {
        let python = self.python()?;
        let mut spawned = Vec::with_capacity(workers);
        for w in 0..workers {
            let (lo, hi) = block(n, workers, w);
            let label = format!("{} worker {w} (envs {lo}..{hi})", self.backend);
            let mut worker = Worker::spawn(&python, label, lo, self.timeout)?;
            worker.hello()?;
            spawned.push(worker);
        }
        let mut config = serde_json::json!({
            "backend": self.backend,
            "kind": self.kind.as_str(),
            "id": self.id,
            "noop_max": self.noop_max,
            "skip": self.frame_skip,
        });
        if !self.make_kwargs.is_empty() {
            config["kwargs"] = serde_json::Value::Object(self.make_kwargs.clone());
        }
        for (w, worker) in spawned.iter_mut().enumerate() {
            worker.hello_reply()?;
            let (lo, hi) = block(n, workers, w);
            for _ in lo..hi {
                worker.make(&config)?;
            }
        }
        let mut specs = Vec::with_capacity(n);
        for (w, worker) in spawned.iter_mut().enumerate() {
            let (lo, hi) = block(n, workers, w);
            for _ in lo..hi {
                specs.push((w, worker.make_reply()?));
            }
        }
        let workers: Vec<_> = spawned
            .into_iter()
            .map(|w| Arc::new(Mutex::new(w)))
            .collect();
        let games = specs
            .iter()
            .map(|(w, spec)| RemoteEnv::new(Arc::clone(&workers[*w]), spec))
            .collect::<Result<Vec<_>, _>>()?;
        Ok((workers, games))
    }

    /// The Python to use, checked for its packages ([`Python::check`] remembers a pass).
    fn python(&self) -> Result<Python, EnvError> {
        let python = match &self.python {
            Some(path) => Python::new(path),
            None => Python::resolve(self.backend)?,
        };
        if python.source() == PythonSource::Explicit {
            python.check(self.backend)?;
        }
        Ok(python)
    }

    /// gbac's Rust wrappers over a game's Python part.
    fn stack(&self, game: RemoteEnv) -> Result<Box<dyn Env>, EnvError> {
        let mut env: Box<dyn Env> = Box::new(game);
        match self.kind {
            GameKind::Atari => {
                if self.episodic_life {
                    env = Box::new(EpisodicLife::new(env));
                }
                if self.fire_reset && has_fire_action(&env) {
                    env = Box::new(FireReset::new(env)?);
                }
                if self.clip_rewards {
                    env = Box::new(ClipReward::new(env));
                }
            }
            GameKind::CarRacing => env = Box::new(EpisodeStatistics::new(env)),
        }
        if let Some(size) = self.resize {
            env = Box::new(Resize::new(env, size)?);
        }
        if let Some(method) = self.grayscale {
            env = Box::new(Grayscale::new(env, method)?);
        }
        if let Some(gamma) = self.normalize_reward {
            env = Box::new(NormalizeReward::new(env, gamma)?);
        }
        if let Some(k) = self.frame_stack {
            env = Box::new(FrameStack::new(env, k)?);
        }
        Ok(env)
    }
}

/// Envs `lo..hi` of `n` that worker `w` of `workers` hosts.
fn block(n: usize, workers: usize, w: usize) -> (usize, usize) {
    (w * n / workers, (w + 1) * n / workers)
}
