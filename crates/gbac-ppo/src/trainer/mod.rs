//! The trainer: rollouts on a [`VecEnv`], GAE, the PPO update, metrics, progress and
//! checkpoints, for any [`Agent`].
//!
//! - `options`: how it reports and checkpoints, what a run's end says.
//! - `run_dir`: the files of a run directory, and cutting its logs back on resume.
//! - `collect`: one rollout (acting, stepping, truncation bootstrap, GAE).
//! - `checkpoints`: writing `latest.ckpt` / `best.ckpt`, and resuming from them.

mod checkpoints;
mod collect;
mod options;
mod run_dir;

use std::collections::VecDeque;
use std::io::IsTerminal;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use gbac_envs::VecEnv;
use gbac_envs::wrappers::ObservationNormalizer;
use gbac_networks::{Agent, RecurrentState};
use indicatif::{ProgressBar, ProgressStyle};
use rand::SeedableRng;
use rand::rngs::Xoshiro256PlusPlus;

use crate::checkpoint::CheckpointMeta;
use crate::lock::RunLock;
use crate::metrics::{JsonLines, Metrics, explained_variance, location_moments};
use crate::rollout::Rollout;
use crate::stepping::Observer;
use crate::tensorboard::{EventWriter, write_run_events};
use crate::update::{Optimizers, ppo_update};
use crate::{PpoError, TrainConfig};

pub use options::{CheckpointEvery, ProgressMode, TrainSummary};
pub use run_dir::RunDir;

use options::duration;
use run_dir::write_config;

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
    /// Whether a rollout steps one part of the envs while the model acts on the next
    /// (see [`Trainer::with_overlap`]).
    overlap: bool,
}

/// A measurement of each rollout, written under `probe` in `metrics.jsonl` (see
/// [`Trainer::with_probe`]).
pub type Probe<A> = Box<dyn FnMut(&A, &Rollout) -> Vec<(String, f64)>>;

/// Ends the progress bar where the run stopped: full at the end of the plan, at the steps
/// reached when a stop request or [`Trainer::train_until`] ended training earlier
/// (`ProgressBar::finish` would draw it full either way).
fn end_progress_bar(bar: &ProgressBar) {
    if bar.length().is_some_and(|len| bar.position() >= len) {
        bar.finish();
    } else {
        bar.abandon();
    }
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
            overlap: true,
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

    /// Keep a TensorBoard event file in the run directory (default on): the scalars of each
    /// `metrics.jsonl` line under the same names ([`Metrics::scalars`]) at its
    /// `global_step`. At the first update of this trainer it is written anew from
    /// `metrics.jsonl` (for a resumed run, already cut back to the checkpoint: no step is
    /// written twice) and then appended to; see [`crate::tensorboard`].
    pub fn with_tensorboard(mut self, on: bool) -> Self {
        self.tensorboard = on;
        self
    }

    /// Overlap the envs and the model in rollouts (default on): with
    /// [`TrainConfig::act_parts`] above 1 and envs that [step parts
    /// apart](VecEnv::steps_apart), each part is sent its actions and steps while the model
    /// acts on the next part; off, or with envs that step on the calling thread, the parts
    /// are acted on in the same order and then stepped together. Either way every env sees
    /// the same actions and the run the same numbers (tested); only the wall time differs.
    pub fn with_overlap(mut self, on: bool) -> Self {
        self.overlap = on;
        self
    }

    /// Whether the next rollout overlaps the envs and the model: overlap on, more than one
    /// part, and envs that step the parts apart.
    pub fn overlaps(&self) -> bool {
        let parts = self.config.act_part_ranges();
        self.overlap && parts.len() > 1 && self.envs.steps_apart(&parts)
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
            end_progress_bar(&bar);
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
        let cpu_start = crate::cpu_clock::process_seconds();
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
        metrics.update_cores = crate::cpu_clock::cores_since(cpu_start, metrics.update_s);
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
        metrics.location_sigma = self.model.location_policy_sigma();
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
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_progress_bar_ends_where_the_run_stopped() {
        let stopped = ProgressBar::hidden();
        stopped.set_length(15_000_576);
        stopped.set_position(17_408);
        end_progress_bar(&stopped);
        assert!(stopped.is_finished());
        assert_eq!(stopped.position(), 17_408);

        let done = ProgressBar::hidden();
        done.set_length(1_024);
        done.set_position(1_024);
        end_progress_bar(&done);
        assert!(done.is_finished());
        assert_eq!(done.position(), 1_024);
    }
}
