//! Observation and action spaces: gbac-spaces' types, which the networks share.

pub use gbac_spaces::{Action, ActionSpace, ActionSpec, Actions, FrameShape};
