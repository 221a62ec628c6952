//! The GBAC retina: an agent's multi-resolution glimpse of a frame.
//!
//! A glimpse is `P` square patches centred on one location, patch `i` of side `g * 2^i`
//! (more generally `g * scale^i`), each average-pooled back to `g x g` and stacked
//! patch-major into `[P * C, g, g]` values. Only the glimpse reaches the agent's networks:
//! 3 patches of 40 on a gray Atari frame are 4,800 values against the frame's 33,600.
//!
//! This crate is plain Rust with no tensor library: `u8` (or normalised `f32`) frames in,
//! `f32` glimpses out, batched, allocation-free on request, multi-threaded with the
//! `rayon` feature (on by default). Semantics are the paper's, pinned down in the
//! documentation of [`Retina`].
//!
//! ```
//! use gbac_glimpse::{FrameShape, LocationSampler, Retina, RetinaConfig};
//!
//! # fn main() -> Result<(), gbac_glimpse::GlimpseError> {
//! let retina = Retina::new(&RetinaConfig::new(40, 3), FrameShape::new(1, 210, 160))?;
//! let frames = vec![0u8; 8 * 210 * 160]; // 8 gray Atari frames, [B, C, H, W]
//! let mut locations = [[0.0; 2]; 8];
//! LocationSampler::new(0).fill(&mut locations);
//!
//! let mut glimpses = vec![0.0; retina.output_len(8)]; // [8, 3, 40, 40]
//! retina.extract_into(&frames, &locations, &mut glimpses)?;
//! # Ok(())
//! # }
//! ```
#![warn(missing_docs)]

mod config;
mod error;
mod pixel;
pub mod reference;
mod retina;
mod sampler;

pub use config::{FrameShape, RetinaConfig};
pub use error::GlimpseError;
pub use pixel::Pixel;
pub use retina::{PatchBox, Retina};
pub use sampler::LocationSampler;

/// The README's examples, compiled and run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctests;
