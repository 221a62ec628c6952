//! Recurrent PPO with two policies (spec §5): the action policy and, for GBAC, the location
//! policy, trained by one update.
//!
//! - [`gae`]: advantages and returns (CleanRL's semantics; truncation bootstrapped).
//! - [`Rollout`]: what a rollout stores (frames as `u8`).
//! - [`ppo_update`]: one update over a rollout, with [`Optimizers`] for the two learning rates.
//! - [`Trainer`]: rollouts on a `VecEnv`, updates, metrics (`metrics.jsonl`, CleanRL's names),
//!   progress, checkpoints (`latest.ckpt`, `best.ckpt`, written atomically) and resume.
//! - [`play_episodes`]: test episodes of a model (the test protocol's loop).
//! - [`tensorboard`]: the metrics as TensorBoard event files, beside `metrics.jsonl`.
//!
//! ```no_run
//! use gbac_envs::ThreadedVecEnv;
//! use gbac_envs::native::{Catch, CatchConfig};
//! use gbac_envs::wrappers::EpisodeStatistics;
//! use gbac_networks::{ActionSpec, PpoLstmConfig};
//! use gbac_ppo::{TrainConfig, Trainer};
//!
//! let envs: Vec<_> = (0..8).map(|_| EpisodeStatistics::new(Catch::new(CatchConfig::default()).unwrap())).collect();
//! let envs = ThreadedVecEnv::new(envs).unwrap();
//! let device = burn::tensor::Device::flex().autodiff();
//! let model = PpoLstmConfig::new(gbac_networks::FrameShape::new(1, 210, 160), ActionSpec::Discrete(3)).init(&device).unwrap();
//! let mut trainer = Trainer::new(model, envs, TrainConfig::atari()).unwrap().with_run_dir("runs/catch").unwrap();
//! let summary = trainer.train().unwrap();
//! println!("{summary}");
//! ```
#![warn(missing_docs)]

mod checkpoint;
mod config;
mod cpu_clock;
mod error;
mod gae;
pub mod grads;
mod lock;
mod metrics;
mod play;
mod rollout;
mod stepping;
pub mod tensorboard;
mod trainer;
mod update;

pub use checkpoint::{Checkpoint, CheckpointMeta, RolloutState, load_model_bytes, model_bytes};
pub use config::{Quirks, TrainConfig};
pub use error::PpoError;
pub use gae::gae;
pub use lock::{LOCK_FILE, RunLock};
pub use metrics::{EpisodeRecord, Metrics, explained_variance, read_json_lines};
pub use play::{PlayEvent, play_episodes};
pub use rollout::{Minibatch, Rollout};
pub use stepping::{Acted, EnvStep, Observer, act_and_step};
pub use trainer::{CheckpointEvery, Probe, ProgressMode, RunDir, TrainSummary, Trainer};
pub use update::{Optimizers, UpdateStats, ppo_update};

/// The README's examples, compiled and run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctests;
