//! # gbac
//!
//! Deep reinforcement learning with active perception, in pure Rust. A gbac agent never
//! sees a whole frame: each step it sees a *glimpse*, a few multi-resolution patches
//! around a location it chose, and it learns both where to look and what to do. The first
//! citizen is GBAC, the Glimpse-Based Actor-Critic: a recurrent attention model trained with
//! PPO, with PPO, PPO+LSTM and PPO with random glimpses as its baselines.
//!
//! This crate is the facade: it re-exports each stage of the data's path under one name
//! and chooses the device the networks run on.
//!
//! - [`envs`]: environments, vectorised stepping, wrappers, native tasks ([`gbac_envs`]).
//! - [`gym`]: Atari and CarRacing through Python gymnasium or envpool ([`gbac_gym`]).
//! - [`glimpse`]: the retina, from frames to glimpses ([`gbac_glimpse`]).
//! - [`networks`]: GBAC and its baselines as burn modules, with their distributions
//!   ([`gbac_networks`]).
//! - [`ppo`]: PPO with the action and location policies, the trainer ([`gbac_ppo`]).
//! - [`device`]: the default compute device (burn-flex on the CPU).
//! - [`experiment`]: the paper's experiments: what a run is (`experiment.json`), training
//!   one into its run directory, and [`TrainedAgent`](experiment::TrainedAgent) to open a
//!   run and act. With the default-on `runner` feature, also the commands: test, seeds,
//!   glimpse sweeps, reports (what the `pong`, `space_invaders`, `car_racing` and `catch`
//!   examples run). Without it (`default-features = false, features = ["flex"]`) gbac is
//!   the library alone, without clap, plotters or signal-hook.
//!
//! ```
//! use gbac::glimpse::{FrameShape, Retina, RetinaConfig};
//!
//! let retina = Retina::new(&RetinaConfig::new(40, 3), FrameShape::new(1, 210, 160)).unwrap();
//! assert_eq!(retina.glimpse_shape(), [3, 40, 40]);
//! ```
#![warn(missing_docs)]

pub mod device;
pub mod experiment;

/// The shared vocabulary: frame shapes, action spaces, actions (re-export of
/// [`gbac_spaces`]).
pub use gbac_spaces as spaces;

/// Environments: the `Env` and `VecEnv` traits, wrappers, native tasks (re-export of
/// [`gbac_envs`]).
pub use gbac_envs as envs;

/// Atari and CarRacing through Python workers, behind the `Env` traits (re-export of
/// [`gbac_gym`]).
pub use gbac_gym as gym;

/// The retina: multi-resolution glimpses of frames (re-export of [`gbac_glimpse`]).
pub use gbac_glimpse as glimpse;

/// GBAC, PPO, PPO+LSTM and PPO Random as burn modules (re-export of [`gbac_networks`]).
pub use gbac_networks as networks;

/// Recurrent PPO with two policies, the trainer, checkpoints and metrics (re-export of
/// [`gbac_ppo`]).
pub use gbac_ppo as ppo;

/// burn, at the version gbac is built with, so users name the same types.
pub use burn;

/// The README's examples, compiled and run as doctests (they need only the library).
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctests;
