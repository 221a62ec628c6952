//! The trainer: rollouts on a [`VecEnv`], GAE, the PPO update, metrics, progress and
//! checkpoints, for any [`Agent`].

use std::collections::VecDeque;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use gbac_envs::VecEnv;
use gbac_envs::wrappers::ObservationNormalizer;
use gbac_networks::lstm::LstmState;
use gbac_networks::summary::thousands;
use gbac_networks::{ActMode, Agent, RecurrentState};
use indicatif::{ProgressBar, ProgressStyle};
use rand::SeedableRng;
use rand::rngs::Xoshiro256PlusPlus;

use crate::checkpoint::{Checkpoint, CheckpointMeta, RolloutState, load_model_bytes, model_bytes};
use crate::lock::RunLock;
use crate::metrics::{
    EpisodeRecord, JsonLines, Metrics, cut_back, explained_variance, location_moments,
};
use crate::rollout::Rollout;
use crate::stepping::{EnvStep, Observer, act_and_step};
use crate::tensorboard::{EventWriter, write_run_events};
use crate::update::{Optimizers, ppo_update};
use crate::{PpoError, TrainConfig, gae};

/// How the trainer reports progress.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ProgressMode {
    /// A progress bar when stdout is a terminal, plain lines on stdout otherwise.
    #[default]
    Auto,
    /// Plain lines on stdout (one per update at most every 5 s, and the last).
    Lines,
    /// Nothing.
    Silent,
}

/// How often the trainer writes `latest.ckpt` during a call to [`Trainer::train_until`]. It
/// is always written at the end of the call and when a stop request ends it; `best.ckpt` on a
/// new best 100-episode average, at most once per this interval too (a newer best inside
/// the interval is written with the next checkpoint, at the end or on a stop).
///
/// The default, every 5 minutes, bounds what a run writes: GBAC's Pong checkpoint is 22 MB,
/// so at most ~0.15 MB/s (about 0.5 GB an hour, ~90 checkpoints), where writing every update
/// (every ~1 s) wrote ~20 MB/s, 320 GB over a 15M-step run; a crash loses at most 5 minutes.
///
/// ```
/// use gbac_ppo::CheckpointEvery;
///
/// assert_eq!("10".parse::<CheckpointEvery>().unwrap(), CheckpointEvery::Updates(10));
/// assert_eq!("90s".parse::<CheckpointEvery>().unwrap(), CheckpointEvery::Seconds(90.0));
/// assert_eq!("5m".parse::<CheckpointEvery>().unwrap(), CheckpointEvery::default());
/// assert!("0".parse::<CheckpointEvery>().is_err());
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CheckpointEvery {
    /// Every this many updates (1: every update).
    Updates(u64),
    /// When at least this many seconds have passed since the last one.
    Seconds(f64),
}

impl Default for CheckpointEvery {
    fn default() -> Self {
        Self::Seconds(300.0)
    }
}

impl std::fmt::Display for CheckpointEvery {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Updates(n) => write!(f, "{n}"),
            Self::Seconds(s) => write!(f, "{s}s"),
        }
    }
}

impl std::str::FromStr for CheckpointEvery {
    type Err = String;

    /// `N` updates, or a duration: `Ns`, `Nm`, `Nh`.
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || {
            format!(
                "checkpoint interval `{s}`: give updates (`10`) or a positive duration (`90s`, \
                 `5m`, `1h`)"
            )
        };
        let t = s.trim();
        if let Ok(n) = t.parse::<u64>() {
            return if n > 0 {
                Ok(Self::Updates(n))
            } else {
                Err(bad())
            };
        }
        let (num, unit) = t.split_at(t.len().saturating_sub(1));
        let scale = match unit {
            "s" => 1.0,
            "m" => 60.0,
            "h" => 3600.0,
            _ => return Err(bad()),
        };
        match num.parse::<f64>() {
            Ok(v) if v > 0.0 && v.is_finite() => Ok(Self::Seconds(v * scale)),
            _ => Err(bad()),
        }
    }
}

/// How a call to [`Trainer::train`] ended.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainSummary {
    /// Updates done in total.
    pub updates: u64,
    /// Environment steps done in total.
    pub global_step: u64,
    /// Episodes finished in total.
    pub episodes: u64,
    /// Mean return of the last 100 episodes.
    pub avg_return_last_100: Option<f64>,
    /// Best such mean during the run.
    pub best_avg_return: Option<f64>,
    /// Whether a stop request ended it early.
    pub interrupted: bool,
    /// Seconds of training in total (earlier runs of a resumed run included).
    pub elapsed_s: f64,
}

impl std::fmt::Display for TrainSummary {
    /// One human line: what was trained, in how long, and how it ended.
    ///
    /// ```
    /// let summary = gbac_ppo::TrainSummary {
    ///     updates: 977,
    ///     global_step: 1_000_448,
    ///     episodes: 1_075,
    ///     avg_return_last_100: Some(-20.2),
    ///     best_avg_return: Some(-19.99),
    ///     interrupted: false,
    ///     elapsed_s: 2_596.4,
    /// };
    /// assert_eq!(
    ///     summary.to_string(),
    ///     "trained 1,000,448 steps (977 updates, 1,075 episodes) in 43m 16s, 385 steps/s; \
    ///      last 100 episodes -20.20, best -19.99"
    /// );
    /// ```
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let avg = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.2}"));
        write!(
            f,
            "{} {} steps ({} updates, {} episodes) in {}, {:.0} steps/s; last 100 episodes {}, \
             best {}",
            if self.interrupted {
                "stopped after"
            } else {
                "trained"
            },
            thousands(self.global_step as usize),
            thousands(self.updates as usize),
            thousands(self.episodes as usize),
            duration(self.elapsed_s),
            self.global_step as f64 / self.elapsed_s.max(1e-9),
            avg(self.avg_return_last_100),
            avg(self.best_avg_return),
        )
    }
}

/// Seconds as `2h 05m`, `43m 16s` or `9s`.
fn duration(secs: f64) -> String {
    let s = secs.max(0.0).round() as u64;
    match (s / 3600, s % 3600 / 60, s % 60) {
        (0, 0, s) => format!("{s}s"),
        (0, m, s) => format!("{m}m {s:02}s"),
        (h, m, _) => format!("{h}h {m:02}m"),
    }
}

/// The files of a run directory.
#[derive(Debug, Clone)]
pub struct RunDir {
    root: PathBuf,
}

impl RunDir {
    /// The files of the run directory `root` (nothing is created).
    pub fn new(root: impl Into<PathBuf>) -> Self {
        Self { root: root.into() }
    }

    /// The directory.
    pub fn root(&self) -> &Path {
        &self.root
    }
    /// `config.json`: the training configuration.
    pub fn config(&self) -> PathBuf {
        self.root.join("config.json")
    }
    /// `metrics.jsonl`: one line per update.
    pub fn metrics(&self) -> PathBuf {
        self.root.join("metrics.jsonl")
    }
    /// `episodes.jsonl`: one line per finished episode.
    pub fn episodes(&self) -> PathBuf {
        self.root.join("episodes.jsonl")
    }
    /// `latest.ckpt`: the last update's checkpoint.
    pub fn latest(&self) -> PathBuf {
        self.root.join("latest.ckpt")
    }
    /// `best.ckpt`: the model and counters at the best 100-episode average return (what a
    /// test reads; no optimiser or env state: a run resumes from `latest.ckpt`).
    pub fn best(&self) -> PathBuf {
        self.root.join("best.ckpt")
    }
}

/// Trains an [`Agent`] with PPO on a [`VecEnv`] (see the [crate docs](crate)).
pub struct Trainer<A: Agent + Clone, V: VecEnv> {
    config: TrainConfig,
    model: A,
    optimizers: Optimizers,
    envs: V,
    frame_len: usize,
    starts: Vec<bool>,
    state: RecurrentState,
    update: u64,
    global_step: u64,
    episodes: u64,
    recent: VecDeque<(f64, u64)>,
    best_avg: Option<f64>,
    elapsed_before: f64,
    run: Option<(RunDir, JsonLines, JsonLines)>,
    stop: Arc<AtomicBool>,
    progress: ProgressMode,
    checkpoint_every: CheckpointEvery,
    /// A new best not yet written to `best.ckpt` (inside the checkpoint interval): the model
    /// (a cheap clone: its parameters are shared) and the counters, serialised only when
    /// written.
    pending_best: Option<(A, CheckpointMeta)>,
    /// When `best.ckpt` was last written.
    best_written: Option<Instant>,
    last_metrics: Option<Metrics>,
    /// Per-pixel observation normalisation (CarRacing), with the current frames normalised.
    observer: Observer,
    probe: Option<Probe<A>>,
    /// Whether to keep a TensorBoard event file in the run directory.
    tensorboard: bool,
    /// That file, opened (written anew from `metrics.jsonl`) at the first update.
    events: Option<EventWriter>,
    /// For a resumed trainer: whether the envs and the rollout position were restored.
    resumed_exactly: Option<bool>,
    /// The run directory's lock, held while this trainer may write it.
    lock: Option<RunLock>,
}

/// A measurement of each rollout, written under `probe` in `metrics.jsonl` (see
/// [`Trainer::with_probe`]).
pub type Probe<A> = Box<dyn FnMut(&A, &Rollout) -> Vec<(String, f64)>>;

/// Writes `config.json`.
fn write_config(run: &RunDir, config: &TrainConfig) -> Result<(), PpoError> {
    let json = serde_json::to_string_pretty(config).expect("config serialises");
    std::fs::write(run.config(), json).map_err(PpoError::io(run.config()))
}

/// Cuts `metrics.jsonl` and `episodes.jsonl` back to what the checkpoint at `update`
/// (`global_step`) holds: the updates after it are redone on resume and would write their
/// lines twice. Unreadable lines (cut short by a crash) go too. Says what it removed.
fn cut_logs_back(run: &RunDir, update: u64, global_step: u64) -> Result<(), PpoError> {
    let metrics = cut_back(&run.metrics(), |m: &Metrics| m.update <= update)?;
    let episodes = cut_back(&run.episodes(), |e: &EpisodeRecord| {
        e.global_step <= global_step
    })?;
    for (cut, path, what) in [
        (metrics, run.metrics(), "update lines"),
        (episodes, run.episodes(), "episode lines"),
    ] {
        if cut.after > 0 || cut.unreadable > 0 {
            eprintln!(
                "resume: {} cut back to the checkpoint's update {update}: {} {what} after it \
                 removed (they are redone), {} unreadable lines removed",
                path.display(),
                cut.after,
                cut.unreadable
            );
        }
    }
    Ok(())
}

/// Truncation: adds `gamma` times the value of each truncated env's final frame to its
/// reward `rewards[i]` (the return is cut only on termination; the recursion is cut on both
/// by the next start flag).
fn bootstrap_truncated<A: Agent>(
    valid: &A,
    observer: &mut Observer,
    state: &RecurrentState,
    step: &EnvStep,
    gamma: f64,
    rewards: &mut [f32],
) -> Result<(), PpoError> {
    if step.truncated.is_empty() {
        return Ok(());
    }
    let sub = state.select(&step.truncated);
    let mut finals_f32 = Vec::new();
    let frames = observer.frozen(&step.finals, step.truncated.len(), &mut finals_f32);
    let v = valid.value(frames, &vec![false; step.truncated.len()], &sub)?;
    for (k, &i) in step.truncated.iter().enumerate() {
        rewards[i] += (gamma * f64::from(v[k])) as f32;
    }
    Ok(())
}

fn update_rng(seed: u64, update: u64) -> Xoshiro256PlusPlus {
    Xoshiro256PlusPlus::seed_from_u64(
        seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ update.wrapping_add(1),
    )
}

impl<A: Agent + Clone, V: VecEnv> Trainer<A, V> {
    /// A trainer for `model` (on an autodiff device) and `envs`, which it resets with
    /// `config.seed`.
    ///
    /// # Errors
    /// An invalid config, envs whose count or frames do not match the config and the model,
    /// or a failing reset.
    pub fn new(model: A, mut envs: V, config: TrainConfig) -> Result<Self, PpoError> {
        config.validate()?;
        if envs.num_envs() != config.num_envs {
            return Err(PpoError::Config(format!(
                "the config asks for {} envs, the VecEnv has {}",
                config.num_envs,
                envs.num_envs()
            )));
        }
        let spec = envs.observation_spec();
        let frame = model.frame_shape();
        if spec != frame {
            return Err(PpoError::Config(format!(
                "the envs' frames are {spec}, the model reads {frame}: build the model for \
                 the envs' frames (or wrap the envs to match it)"
            )));
        }
        let frame_len = frame.len();
        envs.reset(config.seed)?;
        let n = config.num_envs;
        let mut observer = Observer::new(
            config
                .normalize_observations
                .then(|| ObservationNormalizer::new(frame_len)),
        );
        observer.observe(envs.observations(), n, true);
        Ok(Self {
            observer,
            probe: None,
            tensorboard: true,
            events: None,
            optimizers: Optimizers::new(&model, &config),
            state: model.valid().initial_state(n),
            model,
            envs,
            frame_len,
            starts: vec![true; n],
            update: 0,
            global_step: 0,
            episodes: 0,
            recent: VecDeque::with_capacity(100),
            best_avg: None,
            elapsed_before: 0.0,
            run: None,
            stop: Arc::new(AtomicBool::new(false)),
            progress: ProgressMode::Auto,
            checkpoint_every: CheckpointEvery::default(),
            resumed_exactly: None,
            lock: None,
            pending_best: None,
            best_written: None,
            last_metrics: None,
            config,
        })
    }

    /// Record the run in `dir` (created if missing): `config.json`, `metrics.jsonl`,
    /// `episodes.jsonl`, `latest.ckpt`, `best.ckpt` and a TensorBoard event file
    /// (`events.out.tfevents.*.gbac`, unless [`with_tensorboard`](Self::with_tensorboard)
    /// turns it off).
    ///
    /// The directory is locked for this process ([`RunLock`]) while the trainer lives: a
    /// trainer of another process on it is refused ([`PpoError::RunDirInUse`]).
    pub fn with_run_dir(mut self, dir: impl AsRef<Path>) -> Result<Self, PpoError> {
        let run = RunDir {
            root: dir.as_ref().to_path_buf(),
        };
        let lock = RunLock::acquire(run.root())?;
        self.lock = Some(lock);
        write_config(&run, &self.config)?;
        let metrics = JsonLines::append(&run.metrics())?;
        let episodes = JsonLines::append(&run.episodes())?;
        self.run = Some((run, metrics, episodes));
        Ok(self)
    }

    /// Continue the run saved in `dir` (its `latest.ckpt`): model, optimiser states,
    /// counters, episode history and config. `model` must have the run's architecture.
    ///
    /// When the envs could save their state (`VecEnv::save_state`: the native tasks and
    /// gbac's wrappers can), the run continues exactly where it stopped: same frames, same
    /// recurrent state, same parameters as an uninterrupted run. Otherwise the envs restart
    /// with seeds derived from the run's seed and the update count.
    pub fn resume(dir: impl AsRef<Path>, model: A, envs: V) -> Result<Self, PpoError> {
        let run = RunDir {
            root: dir.as_ref().to_path_buf(),
        };
        // Before anything is read or cut back: another process may be writing it.
        let _lock = RunLock::acquire(run.root())?;
        let ckpt = Checkpoint::load(&run.latest())?;
        let bad = |reason: String| PpoError::Checkpoint {
            path: run.latest(),
            reason,
        };
        let model = load_model_bytes(model, ckpt.model).map_err(|e| bad(format!("model: {e}")))?;
        let mut trainer = Self::new(model, envs, ckpt.meta.config.clone())?;
        let main = trainer.optimizers.main.clone();
        trainer.optimizers.main = main
            .from_bytes(burn::tensor::Bytes::from_bytes_vec(ckpt.optim_main))
            .map_err(|e| bad(format!("optimiser: {e:?}")))?;
        let loc = trainer.optimizers.location.clone();
        trainer.optimizers.location = loc
            .from_bytes(burn::tensor::Bytes::from_bytes_vec(ckpt.optim_location))
            .map_err(|e| bad(format!("location optimiser: {e:?}")))?;
        let m = ckpt.meta;
        trainer.update = m.update;
        trainer.global_step = m.global_step;
        trainer.episodes = m.episodes;
        trainer.recent = m.recent_returns.into_iter().zip(m.recent_lengths).collect();
        trainer.best_avg = m.best_avg_return;
        trainer.elapsed_before = m.elapsed_s;
        let restored_norm = m.obs_norm.clone();
        let exact = trainer.restore_rollout(&ckpt.env_state, &ckpt.rollout_state);
        trainer.resumed_exactly = Some(exact);
        if let (Some(stats), true) = (restored_norm, trainer.observer.normalizer().is_some()) {
            trainer
                .observer
                .set_normalizer(ObservationNormalizer::from_stats(stats));
        }
        if !exact {
            // The envs cannot be restored: restart them with seeds no earlier run used.
            eprintln!(
                "resume: {} holds no environment state (these envs cannot save it, or saving \
                 failed): the envs restart from a reseeded reset, so the run is not exact",
                run.latest().display()
            );
            let seed = trainer
                .config
                .seed
                .wrapping_add(m.update.wrapping_mul(trainer.config.num_envs as u64));
            trainer.envs.reset(seed)?;
        }
        // Restored frames were counted in the saved statistics; a restart's are new.
        let n = trainer.config.num_envs;
        trainer
            .observer
            .observe(trainer.envs.observations(), n, !exact);
        cut_logs_back(&run, m.update, m.global_step)?;
        trainer.with_run_dir(run.root)
    }

    /// Keep a TensorBoard event file in the run directory (default on): the scalars of each
    /// `metrics.jsonl` line under the same names ([`Metrics::scalars`]) at its
    /// `global_step`. At the first update of this trainer it is written anew from
    /// `metrics.jsonl` (for a resumed run, already cut back to the checkpoint: no step is
    /// written twice) and then appended to; see [`crate::tensorboard`].
    pub fn with_tensorboard(mut self, on: bool) -> Self {
        self.tensorboard = on;
        self
    }

    /// Report progress this way (default [`ProgressMode::Auto`]).
    pub fn with_progress(mut self, mode: ProgressMode) -> Self {
        self.progress = mode;
        self
    }

    /// Write checkpoints this often (default every 5 minutes; see [`CheckpointEvery`]),
    /// always at the end of a call to [`train_until`](Self::train_until) and on a stop.
    pub fn with_checkpoint_every(mut self, every: CheckpointEvery) -> Self {
        self.checkpoint_every = match every {
            CheckpointEvery::Updates(n) => CheckpointEvery::Updates(n.max(1)),
            CheckpointEvery::Seconds(s) => CheckpointEvery::Seconds(s.max(0.0)),
        };
        self
    }

    /// Changes the run's length to `total` env steps (rounded up to whole rollouts), e.g. to
    /// extend a resumed run; the run directory's `config.json` follows. With `anneal_lr`
    /// the learning rates follow the new schedule from the current update on.
    ///
    /// # Errors
    /// `total` below the steps already done, or an invalid config.
    pub fn set_total_timesteps(&mut self, total: u64) -> Result<(), PpoError> {
        let mut config = self.config.clone();
        config.total_timesteps = total;
        config.validate()?;
        if config.num_updates() < self.update {
            return Err(PpoError::Config(format!(
                "total_timesteps {total} is below the {} steps this run has done",
                self.global_step
            )));
        }
        if config != self.config {
            self.config = config;
            if let Some((run, ..)) = &self.run {
                write_config(run, &self.config)?;
            }
        }
        Ok(())
    }

    /// For a trainer from [`resume`](Self::resume): `Some(true)` when the checkpoint held the
    /// envs' state and they continue exactly, `Some(false)` when they restarted (the envs
    /// cannot save their state, or saving failed when the checkpoint was written); `None`
    /// for a new run.
    pub fn resumed_exactly(&self) -> Option<bool> {
        self.resumed_exactly
    }

    /// The checkpoint interval.
    pub fn checkpoint_every(&self) -> CheckpointEvery {
        self.checkpoint_every
    }

    /// Measure each rollout before its update with `probe` (given the model that collected
    /// it): the named values land under `probe` in that update's `metrics.jsonl` line and
    /// [`last_metrics`](Self::last_metrics). For task-specific diagnostics, e.g. the
    /// fraction of glimpses that see a target.
    ///
    /// ```no_run
    /// # fn demo<A: gbac_networks::Agent + Clone, V: gbac_envs::VecEnv>(trainer: gbac_ppo::Trainer<A, V>) {
    /// let trainer = trainer.with_probe(|_model, rollout| {
    ///     let low = rollout.glimpse_locations.iter().filter(|l| l[0] > 0.5).count();
    ///     vec![("glimpses_low".into(), low as f64 / rollout.glimpse_locations.len().max(1) as f64)]
    /// });
    /// # }
    /// ```
    pub fn with_probe(
        mut self,
        probe: impl FnMut(&A, &Rollout) -> Vec<(String, f64)> + 'static,
    ) -> Self {
        self.probe = Some(Box::new(probe));
        self
    }

    /// A flag that, once set (e.g. from a Ctrl-C handler), ends [`train`](Self::train) after
    /// the current update with a checkpoint.
    pub fn stop_handle(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.stop)
    }

    /// The model being trained.
    pub fn model(&self) -> &A {
        &self.model
    }

    /// The configuration.
    pub fn config(&self) -> &TrainConfig {
        &self.config
    }

    /// Updates done.
    pub fn updates_done(&self) -> u64 {
        self.update
    }

    /// The metrics of the last update, if any.
    pub fn last_metrics(&self) -> Option<&Metrics> {
        self.last_metrics.as_ref()
    }

    /// The run directory, if any.
    pub fn run_dir(&self) -> Option<&RunDir> {
        self.run.as_ref().map(|(r, ..)| r)
    }

    /// Mean return of the last 100 episodes.
    pub fn avg_return_last_100(&self) -> Option<f64> {
        (!self.recent.is_empty())
            .then(|| self.recent.iter().map(|r| r.0).sum::<f64>() / self.recent.len() as f64)
    }

    /// Train to `config.total_timesteps`.
    pub fn train(&mut self) -> Result<TrainSummary, PpoError> {
        let total = self.config.num_updates();
        self.train_until(total)
    }

    /// Train until `updates` updates are done in total (or a stop request).
    pub fn train_until(&mut self, updates: u64) -> Result<TrainSummary, PpoError> {
        let start = Instant::now();
        let steps_at_start = self.global_step;
        let bar = self.progress_bar();
        let mut last_line = Instant::now();
        let mut interrupted = false;
        let target = updates.min(self.config.num_updates());
        let mut saved = None;
        let mut last_save = Instant::now();
        while self.update < target {
            if self.stop.load(Ordering::SeqCst) {
                interrupted = true;
                break;
            }
            let metrics = self.step_update(start, steps_at_start)?;
            self.last_metrics = Some(metrics.clone());
            if let Some(bar) = &bar {
                bar.set_position(self.global_step);
                bar.set_message(format!(
                    "{:.0} steps/s | update {} | avg100 {}",
                    metrics.sps,
                    self.update,
                    metrics
                        .avg_return_last_100
                        .map_or("-".into(), |v| format!("{v:.2}"))
                ));
            } else if (self.progress == ProgressMode::Lines
                || (self.progress == ProgressMode::Auto && !std::io::stdout().is_terminal()))
                && (last_line.elapsed().as_secs_f64() >= 5.0 || self.update == target)
            {
                last_line = Instant::now();
                let total = self.config.steps_to_train();
                let rate = (self.global_step - steps_at_start) as f64
                    / start.elapsed().as_secs_f64().max(1e-9);
                println!(
                    "update {}/{} | steps {} ({:.0}%) | {:.0} steps/s | ETA {} | avg100 {}",
                    self.update,
                    self.config.num_updates(),
                    self.global_step,
                    100.0 * self.global_step as f64 / total.max(1) as f64,
                    metrics.sps,
                    duration(total.saturating_sub(self.global_step) as f64 / rate.max(1e-9)),
                    metrics
                        .avg_return_last_100
                        .map_or("-".into(), |v| format!("{v:.2}"))
                );
            }
            let due = match self.checkpoint_every {
                CheckpointEvery::Updates(n) => self.update.is_multiple_of(n),
                CheckpointEvery::Seconds(s) => last_save.elapsed().as_secs_f64() >= s,
            };
            if due || self.update == target {
                self.save_latest(start)?;
                self.flush_best()?;
                saved = Some(self.update);
                last_save = Instant::now();
            }
        }
        // A stop request that came during the last update still stops the run: what follows
        // training (its test episodes, pictures) does not start.
        interrupted |= self.stop.load(Ordering::SeqCst);
        // A stop request ends the loop before the next update: save where it stopped, unless
        // that update's checkpoint is already written.
        if interrupted && saved != Some(self.update) {
            self.save_latest(start)?;
        }
        self.flush_best()?;
        if let Some(bar) = bar {
            bar.finish();
        }
        self.elapsed_before += start.elapsed().as_secs_f64();
        Ok(TrainSummary {
            updates: self.update,
            global_step: self.global_step,
            episodes: self.episodes,
            avg_return_last_100: self.avg_return_last_100(),
            best_avg_return: self.best_avg,
            interrupted,
            elapsed_s: self.elapsed_before,
        })
    }

    fn progress_bar(&self) -> Option<ProgressBar> {
        let want = match self.progress {
            ProgressMode::Auto => std::io::stdout().is_terminal(),
            _ => false,
        };
        want.then(|| {
            let bar = ProgressBar::with_draw_target(
                Some(self.config.num_updates() * self.config.batch_size() as u64),
                indicatif::ProgressDrawTarget::stdout(),
            );
            bar.set_style(
                ProgressStyle::with_template(
                    "{bar:30} {percent}% {human_pos}/{human_len} steps | ETA {eta} | {msg}",
                )
                .expect("valid template"),
            );
            bar.set_position(self.global_step);
            bar
        })
    }

    fn meta(&self, started: Instant) -> CheckpointMeta {
        CheckpointMeta {
            update: self.update,
            global_step: self.global_step,
            episodes: self.episodes,
            recent_returns: self.recent.iter().map(|r| r.0).collect(),
            recent_lengths: self.recent.iter().map(|r| r.1).collect(),
            best_avg_return: self.best_avg,
            elapsed_s: self.elapsed_before + started.elapsed().as_secs_f64(),
            config: self.config.clone(),
            obs_norm: self.observer.normalizer().map(|n| n.stats().clone()),
        }
    }

    fn checkpoint(&self, started: Instant) -> Result<Checkpoint, PpoError> {
        let path = self.run_dir().map_or(PathBuf::from("."), |r| r.latest());
        let bad = |reason: String| PpoError::Checkpoint {
            path: path.clone(),
            reason,
        };
        Ok(Checkpoint {
            meta: self.meta(started),
            model: model_bytes(&self.model).map_err(bad)?,
            optim_main: self
                .optimizers
                .main
                .into_bytes()
                .map_err(|e| bad(format!("{e:?}")))?
                .to_vec(),
            optim_location: self
                .optimizers
                .location
                .into_bytes()
                .map_err(|e| bad(format!("{e:?}")))?
                .to_vec(),
            env_state: self.envs.save_state().unwrap_or_default(),
            rollout_state: self.rollout_state_bytes(),
        })
    }

    /// The start flags and recurrent state as host values (JSON).
    fn rollout_state_bytes(&self) -> Vec<u8> {
        let host = |t: &burn::tensor::Tensor<2>| -> Vec<f32> {
            t.to_data().try_into_vec().expect("f32 state")
        };
        let state = RolloutState {
            starts: self.starts.clone(),
            lstm: self
                .state
                .lstm
                .iter()
                .map(|s| (host(&s.h), host(&s.c), s.h.dims()))
                .collect(),
            location: self.state.location.clone(),
        };
        serde_json::to_vec(&state).expect("rollout state serialises")
    }

    /// Restore the envs and the rollout position from a checkpoint; `false` when the
    /// checkpoint has no env state or the envs refuse it.
    fn restore_rollout(&mut self, env_state: &[u8], rollout_state: &[u8]) -> bool {
        if env_state.is_empty() || rollout_state.is_empty() {
            return false;
        }
        let Ok(saved) = serde_json::from_slice::<RolloutState>(rollout_state) else {
            return false;
        };
        if saved.starts.len() != self.config.num_envs || saved.lstm.len() != self.state.lstm.len() {
            return false;
        }
        if let Err(e) = self.envs.load_state(env_state) {
            eprintln!("resume: the environments refused their saved state ({e}); they restart");
            return false;
        }
        let device = self.state.lstm.first().map(|s| s.h.device());
        let tensor = |v: Vec<f32>, dims: [usize; 2], device: &burn::tensor::Device| {
            burn::tensor::Tensor::<2>::from_data(burn::tensor::TensorData::new(v, dims), device)
        };
        if let Some(device) = device {
            self.state.lstm = saved
                .lstm
                .into_iter()
                .map(|(h, c, dims)| LstmState {
                    h: tensor(h, dims, &device),
                    c: tensor(c, dims, &device),
                })
                .collect();
        }
        self.state.location = saved.location;
        self.starts = saved.starts;
        true
    }

    /// Writes a new best held back inside the checkpoint interval: the model and the
    /// counters (what a test of the run reads); the optimiser, env and rollout parts stay
    /// empty, as resuming reads `latest.ckpt`.
    fn flush_best(&mut self) -> Result<(), PpoError> {
        if let (Some((model, meta)), Some((run, ..))) = (self.pending_best.take(), &self.run) {
            let path = run.best();
            let model = model_bytes(&model).map_err(|reason| PpoError::Checkpoint {
                path: path.clone(),
                reason,
            })?;
            Checkpoint {
                meta,
                model,
                optim_main: Vec::new(),
                optim_location: Vec::new(),
                env_state: Vec::new(),
                rollout_state: Vec::new(),
            }
            .save(&path)?;
            self.best_written = Some(Instant::now());
        }
        Ok(())
    }

    fn save_latest(&self, started: Instant) -> Result<(), PpoError> {
        if let Some((run, ..)) = &self.run {
            self.checkpoint(started)?.save(&run.latest())?;
        }
        Ok(())
    }

    /// One rollout and one update.
    fn step_update(&mut self, started: Instant, steps_at_start: u64) -> Result<Metrics, PpoError> {
        let config = self.config.clone();
        let update = self.update + 1;
        let num_updates = config.num_updates();
        let lr_frac = if config.anneal_lr {
            1.0 - (update - 1) as f64 / num_updates as f64
        } else {
            1.0
        };
        let mut rng = update_rng(config.seed, update);
        let (rollout, finished, [env_s, inference_s]) = self.rollout(&mut rng)?;
        let probed = self
            .probe
            .as_mut()
            .map(|probe| probe(&self.model, &rollout))
            .unwrap_or_default();
        let update_start = Instant::now();
        let (model, stats) = ppo_update(
            self.model.clone(),
            &mut self.optimizers,
            &rollout,
            &config,
            lr_frac,
            update,
            &mut rng,
        )?;
        self.model = model;
        self.update = update;
        let mut metrics = Metrics::from_stats(update, self.global_step, &stats);
        metrics.env_s = env_s;
        metrics.inference_s = inference_s;
        metrics.update_s = update_start.elapsed().as_secs_f64();
        if !finished.is_empty() {
            let n = finished.len() as f64;
            metrics.episodic_return =
                Some(finished.iter().map(|e| e.episodic_return).sum::<f64>() / n);
            metrics.episodic_length = Some(
                finished
                    .iter()
                    .map(|e| e.episodic_length as f64)
                    .sum::<f64>()
                    / n,
            );
        }
        metrics.avg_return_last_100 = self.avg_return_last_100();
        metrics.sps =
            (self.global_step - steps_at_start) as f64 / started.elapsed().as_secs_f64().max(1e-9);
        metrics.learning_rate = config.learning_rate * lr_frac;
        metrics.explained_variance = explained_variance(&rollout.values, &rollout.returns);
        metrics.glimpse_location = location_moments(&rollout.glimpse_locations);
        metrics.probe = probed.into_iter().collect();
        let improved = match (metrics.avg_return_last_100, self.best_avg) {
            (Some(avg), Some(best)) => avg > best,
            (Some(_), None) => true,
            _ => false,
        };
        if improved {
            self.best_avg = metrics.avg_return_last_100;
        }
        metrics.wall_time = Some(crate::tensorboard::unix_now());
        if let Some((run, lines, episodes)) = &mut self.run {
            for e in &finished {
                episodes.write(e)?;
            }
            lines.write(&metrics)?;
            if self.tensorboard {
                match &mut self.events {
                    Some(events) => events.write_metrics(&metrics)?,
                    // Written anew from metrics.jsonl, this update's line included.
                    None => self.events = Some(write_run_events(run.root())?),
                }
            }
        }
        if improved && self.run.is_some() {
            let interval_s = match self.checkpoint_every {
                CheckpointEvery::Updates(_) => 0.0,
                CheckpointEvery::Seconds(s) => s,
            };
            let recent = self
                .best_written
                .is_some_and(|t| t.elapsed().as_secs_f64() < interval_s);
            self.pending_best = Some((self.model.clone(), self.meta(started)));
            if !recent {
                self.flush_best()?;
            }
        }
        Ok(metrics)
    }

    /// Collect one rollout, compute GAE, and return it with the episodes that finished and
    /// the seconds spent in the envs and in inference.
    fn rollout(
        &mut self,
        rng: &mut Xoshiro256PlusPlus,
    ) -> Result<(Rollout, Vec<EpisodeRecord>, [f64; 2]), PpoError> {
        let (mut env_s, mut inference_s) = (0.0, 0.0);
        let (n, t_max) = (self.config.num_envs, self.config.num_steps);
        let valid = self.model.valid();
        if self.config.quirks.location_reset_each_rollout {
            self.state.location.iter_mut().for_each(|l| *l = [0.0, 0.0]);
        }
        let mut r = Rollout::new(
            t_max,
            n,
            self.frame_len,
            valid.action_spec(),
            self.state.clone(),
            self.config.chunks_per_env(),
        );
        let mut finished = Vec::new();
        let seq_len = self.config.sequence_length();
        let mut step = EnvStep::default();
        for t in 0..t_max {
            if r.chunks > 1 && t > 0 && t % seq_len == 0 {
                r.chunk_states.push(self.state.clone());
            }
            let act = act_and_step(
                &valid,
                &mut self.envs,
                &mut self.observer,
                true,
                &mut self.starts,
                &self.state,
                ActMode::Sample,
                rng,
                |o| r.push(o.frames, o.starts, o.act),
                &mut step,
            )?;
            (inference_s, env_s) = (inference_s + step.inference_s, env_s + step.env_s);
            self.global_step += n as u64;
            let first_reward = r.rewards.len();
            r.rewards.extend_from_slice(&step.rewards);
            finished.extend(step.episodes.iter().map(|(_, e)| EpisodeRecord {
                global_step: self.global_step,
                episodic_return: e.episode_return,
                episodic_length: e.length,
            }));
            let t2 = Instant::now();
            bootstrap_truncated(
                &valid,
                &mut self.observer,
                &act.state,
                &step,
                self.config.gamma,
                &mut r.rewards[first_reward..],
            )?;
            inference_s += t2.elapsed().as_secs_f64();
            self.state = act.state;
        }
        self.remember(&finished);
        self.finish_rollout(&valid, &mut r)?;
        Ok((r, finished, [env_s, inference_s]))
    }

    /// Counts `finished` episodes and keeps the last 100 for the running average.
    fn remember(&mut self, finished: &[EpisodeRecord]) {
        for e in finished {
            self.episodes += 1;
            if self.recent.len() == 100 {
                self.recent.pop_front();
            }
            self.recent
                .push_back((e.episodic_return, e.episodic_length));
        }
    }

    /// Advantages and returns of a collected rollout (GAE, bootstrapped from the value of
    /// the envs' current frames), and its closing start flags.
    fn finish_rollout<M: Agent>(&self, valid: &M, r: &mut Rollout) -> Result<(), PpoError> {
        let next_value = valid.value(
            self.observer.frames(self.envs.observations()),
            &self.starts,
            &self.state,
        )?;
        let (adv, ret) = gae(
            &r.rewards,
            &r.values,
            &r.starts,
            &next_value,
            &self.starts,
            self.config.gamma,
            self.config.gae_lambda,
        );
        r.advantages = adv;
        r.returns = ret;
        r.finish(&self.starts);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn durations_read_as_hours_minutes_seconds() {
        assert_eq!(super::duration(9.4), "9s");
        assert_eq!(super::duration(2_596.4), "43m 16s");
        assert_eq!(super::duration(12_304.0), "3h 25m");
    }
}
