//! Training an experiment into its run directory: new runs, resumes, reruns of the same
//! command, and the run directory's lock.

use std::path::Path;

use gbac_networks::Agent;
use gbac_ppo::{ProgressMode, RunDir, TrainSummary, Trainer};

use super::settings::EXPERIMENT_FILE;
use super::{Experiment, ModelTask, Result, RunOptions};

impl Experiment {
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

    /// A resume keeps the saved settings but for those [`RESUMABLE`](super::RESUMABLE) lists, and a length no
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
                .with_tensorboard(self.options.tensorboard)
                .with_overlap(self.options.overlap);
                // The runner: SIGINT / SIGTERM stop after this update, with a checkpoint.
                #[cfg(feature = "runner")]
                let _stop = super::signals::StopGuard::install(trainer.stop_handle())?;
                println!("{}: {}", exp.run_name(), exp.summary_line());
                // Which machine trains from here: a run resumed on another CPU kind is
                // another draw from there on (`report` says which kind trained what). A
                // run with nothing left to train starts nothing.
                let from = trainer.updates_done() * exp.train.batch_size() as u64;
                if from < exp.train.steps_to_train() {
                    super::starts::append(self.dir, &super::starts::Start::here(from))?;
                }
                Ok(trainer.train()?)
            }
        }
        self.with_model(Train {
            dir,
            resume,
            options,
        })
    }
}
