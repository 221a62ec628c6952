//! The vocabulary gbac's crates share, each type defined once.
//!
//! - [`FrameShape`]: a `u8` frame `[channels, height, width]`, channel-major: what an
//!   environment observes, what the retina reads, what a network takes.
//! - [`ActionSpace`]: the actions an environment accepts (discrete, or a box with bounds),
//!   and [`ActionSpec`], the part of it a model's actor needs (how many actions or
//!   components; [`ActionSpace::spec`]).
//! - [`Action`] (one, borrowed) and [`Actions`] (one per environment of a batch): what a
//!   model returns and an environment steps on, with no conversion between them.
//!
//! ```
//! use gbac_spaces::{Action, ActionSpace, ActionSpec, Actions, FrameShape};
//!
//! let frame = FrameShape::new(1, 210, 160);
//! assert_eq!(frame.to_string(), "1x210x160");
//!
//! let space = ActionSpace::Discrete(6);
//! assert_eq!(space.spec(), ActionSpec::Discrete(6));
//! let actions = Actions::Discrete(vec![0, 5]);
//! assert!(space.check(actions.get(1)).is_ok());
//! assert!(space.check(Action::Discrete(6)).is_err());
//! ```
#![warn(missing_docs)]

mod action;
mod frame;

pub use action::{Action, ActionSpace, ActionSpec, Actions, SpaceError};
pub use frame::FrameShape;

/// The README's examples, compiled and run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctests;
