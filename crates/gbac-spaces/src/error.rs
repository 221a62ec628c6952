//! The crate's error type.

use crate::action::ActionSpace;

/// A space that cannot be built, or an action outside its space.
///
/// ```
/// use gbac_spaces::{Action, ActionSpace};
///
/// let err = ActionSpace::Discrete(3).check(Action::Discrete(7)).unwrap_err();
/// assert_eq!(err.to_string(), "action 7 is outside the action space Discrete(3): use 0..=2");
/// ```
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SpaceError {
    /// A box space's bounds cannot describe a space.
    #[error("{0}")]
    Bounds(String),

    /// An action does not belong to the space.
    #[error("action {value} is outside the action space {space}: {hint}")]
    InvalidAction {
        /// The action as given.
        value: String,
        /// The space.
        space: ActionSpace,
        /// What a valid action looks like.
        hint: String,
    },
}
