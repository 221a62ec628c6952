//! GBAC and its baselines as burn modules, with their distributions (spec §3, §4, §8).
//!
//! - [`Gbac`]: the Glimpse-Based Actor-Critic, glimpse network, action network and location
//!   network with a truncated-normal location policy.
//! - [`Ppo`], [`PpoLstm`], [`PpoRandom`]: the paper's baselines.
//! - [`Agent`]: the one interface the PPO trainer drives all four through.
//! - [`distributions`]: categorical, diagonal Gaussian, truncated normal.
//! - [`lstm::FusedLstm`]: an LSTM stepped with one matmul per timestep.
//! - [`fused`]: the LSTM recurrence and the convolutions as single operations with their own
//!   backward on burn-flex, chosen at run time (burn's plain ops elsewhere).
//!
//! Modules run on any burn device; build them on `device.autodiff()` to train and call
//! `model.valid()` for rollouts. Parameter counts equal the paper's PyTorch code: its LSTMs
//! carry two bias vectors, and so do these.
//!
//! ```
//! use gbac_networks::{ActMode, Agent, Frames, GbacConfig};
//! use rand::SeedableRng;
//!
//! let device = burn::tensor::Device::flex();
//! let model = GbacConfig::atari(6).init(&device).unwrap();
//! let mut rng = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(0);
//! let frames = vec![0u8; 2 * 210 * 160];
//! let state = model.initial_state(2);
//! let act = model.act(Frames::U8(&frames), &[true, true], &state, ActMode::Sample, &mut rng).unwrap();
//! assert_eq!(act.values.len(), 2);
//! assert_eq!(act.glimpse_locations.unwrap(), vec![[0.0, 0.0]; 2]);
//! ```
#![warn(missing_docs)]

pub mod agent;
mod baselines;
mod choice;
pub mod cnn;
pub mod distributions;
mod error;
mod frames;
pub mod fused;
mod gbac;
mod heads;
mod im2col;
pub mod init;
pub mod lstm;
pub mod summary;

pub use agent::{
    Act, ActMode, ActionSpec, Actions, ActionsRef, Agent, Evaluation, Frames, RecurrentState,
    SequenceBatch,
};
pub use baselines::{
    PAPER_RANDOM_H_G, Ppo, PpoConfig, PpoLstm, PpoLstmConfig, PpoRandom, PpoRandomConfig,
    RecurrentCore,
};
pub use error::NetworkError;
pub use gbac::{Gbac, GbacConfig, LocationNetwork};
/// The frame and retina types the model configurations nest.
pub use gbac_glimpse::{FrameShape, RetinaConfig};
pub use heads::ActorCritic;
pub use summary::{ModelSummary, SummaryRow};

/// The seed `init(device)` draws weights from; `init_with_rng` takes any RNG.
pub const DEFAULT_INIT_SEED: u64 = 0x6bac;

pub(crate) fn default_init_rng() -> rand::rngs::Xoshiro256PlusPlus {
    rand::SeedableRng::seed_from_u64(DEFAULT_INIT_SEED)
}

/// The README's examples, compiled and run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctests;
