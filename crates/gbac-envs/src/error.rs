//! The crate's error type.

use gbac_spaces::{ActionSpace, SpaceError};

/// What can go wrong when building, resetting or stepping an environment.
///
/// ```
/// use gbac_envs::{Action, ActionSpace};
///
/// let err = ActionSpace::Discrete(3).check(Action::Discrete(7)).unwrap_err();
/// assert_eq!(err.to_string(), "action 7 is outside the action space Discrete(3): use 0..=2");
/// ```
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum EnvError {
    /// An action does not belong to the environment's action space.
    #[error("action {value} is outside the action space {space}: {hint}")]
    InvalidAction {
        /// The action as given.
        value: String,
        /// The environment's action space.
        space: ActionSpace,
        /// What a valid action looks like.
        hint: String,
    },

    /// A batch of actions does not match the vectorised environment.
    #[error("got {got} actions for {expected} environments: give one action per environment")]
    ActionCount {
        /// Actions given.
        got: usize,
        /// Environments stepped.
        expected: usize,
    },

    /// An environment or wrapper was configured in a way that cannot work.
    #[error("{0}")]
    Config(String),

    /// `step` was called before the first `reset`.
    #[error("step called before reset: reset the environment first")]
    NotReset,

    /// The environment's backend failed (for example a bridge to another process).
    #[error("{0}")]
    Backend(String),

    /// A saved state could not be taken or restored.
    #[error("environment state: {0}")]
    State(String),
}

impl From<SpaceError> for EnvError {
    fn from(err: SpaceError) -> Self {
        match err {
            SpaceError::InvalidAction { value, space, hint } => {
                Self::InvalidAction { value, space, hint }
            }
            other => Self::Config(other.to_string()),
        }
    }
}
