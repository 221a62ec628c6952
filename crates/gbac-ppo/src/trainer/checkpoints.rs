//! Checkpoints: `latest.ckpt` and `best.ckpt` written, and a run resumed from them.

use std::path::{Path, PathBuf};
use std::time::Instant;

use gbac_envs::VecEnv;
use gbac_envs::wrappers::ObservationNormalizer;
use gbac_networks::Agent;
use gbac_networks::lstm::LstmState;

use crate::PpoError;
use crate::checkpoint::{Checkpoint, CheckpointMeta, RolloutState, load_model_bytes, model_bytes};
use crate::lock::RunLock;

use super::Trainer;
use super::run_dir::{RunDir, cut_logs_back};

impl<A: Agent + Clone, V: VecEnv> Trainer<A, V> {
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
                 failed): the envs restart from a reseeded reset (their wrappers' statistics, where \
                 the checkpoint holds them, go on), so the run is not exact",
                run.latest().display()
            );
            let seed = trainer
                .config
                .seed
                .wrapping_add(m.update.wrapping_mul(trainer.config.num_envs as u64));
            trainer.envs.reset(seed)?;
            // The games restart; what their wrappers learned (the return normaliser's
            // statistics) goes on.
            match &m.env_statistics {
                Some(statistics) => {
                    trainer
                        .envs
                        .load_statistics(statistics)
                        .map_err(|e| PpoError::Checkpoint {
                            path: run.latest(),
                            reason: format!(
                                "its environment statistics do not fit these envs: {e}"
                            ),
                        })?
                }
                None if trainer.envs.save_statistics().is_some() => eprintln!(
                    "resume: {} holds no statistics of the env wrappers (written by an older \
                     gbac): they start again, so the reward scale of return normalisation \
                     restarts",
                    run.latest().display()
                ),
                None => {}
            }
        }
        // Restored frames were counted in the saved statistics; a restart's are new.
        let n = trainer.config.num_envs;
        trainer
            .observer
            .observe(trainer.envs.observations(), n, !exact);
        cut_logs_back(&run, m.update, m.global_step)?;
        trainer.with_run_dir(run.root)
    }

    pub(super) fn meta(&self, started: Instant) -> CheckpointMeta {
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
            // Only `latest.ckpt` (what a resume reads) carries them: see `checkpoint`.
            env_statistics: None,
        }
    }

    pub(super) fn checkpoint(&self, started: Instant) -> Result<Checkpoint, PpoError> {
        let path = self.run_dir().map_or(PathBuf::from("."), |r| r.latest());
        let bad = |reason: String| PpoError::Checkpoint {
            path: path.clone(),
            reason,
        };
        let env_state = self.envs.save_state().unwrap_or_default();
        Ok(Checkpoint {
            meta: CheckpointMeta {
                // Once: a saved state holds its wrappers' statistics.
                env_statistics: env_state
                    .is_empty()
                    .then(|| self.envs.save_statistics())
                    .flatten(),
                ..self.meta(started)
            },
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
            env_state,
            rollout_state: self.rollout_state_bytes(),
        })
    }

    /// The start flags and recurrent state as host values (JSON).
    pub(super) fn rollout_state_bytes(&self) -> Vec<u8> {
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
    pub(super) fn restore_rollout(&mut self, env_state: &[u8], rollout_state: &[u8]) -> bool {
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
            eprintln!(
                "resume: the environments refused their saved state ({e}); they restart, and \
                 so do their wrappers' statistics (the state held them)"
            );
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
    pub(super) fn flush_best(&mut self) -> Result<(), PpoError> {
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

    pub(super) fn save_latest(&self, started: Instant) -> Result<(), PpoError> {
        if let Some((run, ..)) = &self.run {
            self.checkpoint(started)?.save(&run.latest())?;
        }
        Ok(())
    }
}
