//! Atari and CarRacing for gbac, through Python's gymnasium (ale-py, Box2D) or envpool,
//! behind gbac-envs' [`Env`](gbac_envs::Env) and [`VecEnv`](gbac_envs::VecEnv) traits.
//!
//! Rust starts Python worker processes (the script ships inside this crate) and talks to
//! them over pipes in a small length-prefixed binary protocol. Each worker hosts several
//! games (one worker per core by default) and steps all of its games per message; gbac
//! sends every worker its message before reading any reply, so the workers run in
//! parallel. The emulator-rate part of the paper's wrapper stack runs in the worker; the
//! rest is gbac's own Rust wrappers ([`GymConfig`] lists which part runs where, and why).
//!
//! Python comes from `GBAC_PYTHON`, or from a virtual environment gbac makes in its cache
//! directory on first use, with pinned packages ([`Python::resolve`], [`Provisioner`]).
//!
//! ```no_run
//! use gbac_envs::{Actions, VecEnv};
//! use gbac_gym::{Backend, GymConfig};
//!
//! # fn main() -> Result<(), gbac_envs::EnvError> {
//! let mut pong = GymConfig::atari("PongNoFrameskip-v4")
//!     .with_num_envs(8)
//!     .with_backend(Backend::Gymnasium)
//!     .build()?;
//! pong.reset(1)?;
//! for _ in 0..100 {
//!     let step = pong.step(&Actions::Discrete(vec![2; 8]))?;
//!     for info in step.infos {
//!         if let Some(episode) = info.episode {
//!             println!("game over: {} points", episode.episode_return);
//!         }
//!     }
//! }
//! # Ok(())
//! # }
//! ```
//!
//! # Failures
//! An unknown env id is an error naming close matches; a Python exception comes back with
//! its traceback (the worker survives it); a worker that dies or stops answering (within
//! [`GymConfig::timeout`]) is reported with the envs it hosted and its last stderr lines.
//! Set `GBAC_GYM_VERBOSE=1` to see the workers' stderr as it is written.
//!
//! # The envpool backend
//! [`Backend::Envpool`] runs envpool's C++ games, one envpool instance per game so that
//! gbac decides when games reset (envpool's own autoreset would run one step late).
//! Differences from the gymnasium backend are documented in `docs/gym.md`.
#![warn(missing_docs)]

mod backend;
mod config;
mod discover;
mod provision;
mod python;
mod remote;
mod vec_env;
mod wire;
mod worker;

pub use backend::Backend;
pub use config::{GameKind, GymConfig};
pub use provision::Provisioner;
pub use python::{ENVPOOL, GYMNASIUM, PYTHON_VAR, Python, PythonSource, Requirements, cache_root};
pub use remote::RemoteEnv;
pub use vec_env::GymVecEnv;

/// The README's examples, compiled and run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctests;
