//! Environments for gbac's agents, with gymnasium 1.x semantics in Rust.
//!
//! - [`Env`]: one environment; `u8` frames `[C, H, W]` described by a
//!   [`FrameShape`], [`ActionSpace::Discrete`] or [`ActionSpace::Box`] actions.
//! - [`VecEnv`] and [`ThreadedVecEnv`]: N environments stepped in parallel into one
//!   contiguous `[N, C, H, W]` buffer that the retina reads in place, with same-step
//!   autoreset and the final observation kept for truncation bootstrapping.
//! - [`wrappers`]: the paper's Atari and CarRacing stacks, piece by piece.
//! - [`native`]: pure-Rust tasks where active perception matters, for tests and demos
//!   with no Python at all.
//!
//! ```
//! use gbac_envs::native::{Catch, CatchConfig};
//! use gbac_envs::wrappers::{EpisodeStatistics, MaxAndSkip};
//! use gbac_envs::{Actions, ThreadedVecEnv, VecEnv};
//!
//! # fn main() -> Result<(), gbac_envs::EnvError> {
//! let make = || Ok::<_, gbac_envs::EnvError>(MaxAndSkip::new(EpisodeStatistics::new(Catch::new(CatchConfig::default())?), 4)?);
//! let mut envs = ThreadedVecEnv::new((0..8).map(|_| make()).collect::<Result<_, _>>()?)?;
//! envs.reset(1)?;
//! for _ in 0..100 {
//!     let step = envs.step(&Actions::Discrete(vec![0; 8]))?;
//!     for info in step.infos {
//!         if let Some(episode) = info.episode {
//!             println!("return {} over {} steps", episode.episode_return, episode.length);
//!         }
//!     }
//! }
//! # Ok(())
//! # }
//! ```
#![warn(missing_docs)]

mod env;
mod error;
pub mod native;
mod space;
mod state;
pub mod testing;
mod vec_env;
pub mod wrappers;

pub use env::{Env, EpisodeStats, Info, Reset, Step};
pub use error::EnvError;
pub use space::{Action, ActionSpace, ActionSpec, Actions, FrameShape};
pub use vec_env::{Parallelism, ThreadedVecEnv, VecEnv, VecStep, check_part};

/// The README's examples, compiled and run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctests;
