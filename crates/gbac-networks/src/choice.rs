//! The vocabulary of acting that the heads, the LSTMs' callers and the `Agent` trait share:
//! greedy or sampled choices, borrowed stored actions, and the length check of per-env
//! inputs. A leaf: it depends on nothing else in the crate but its error.

pub use gbac_spaces::Actions;

use crate::NetworkError;

/// Borrowed stored actions, `[T * B]` indices or `[T * B, dims]` values, time-major.
#[derive(Debug, Clone, Copy)]
pub enum ActionsRef<'a> {
    /// Indices.
    Discrete(&'a [usize]),
    /// Values, row-major.
    Continuous(&'a [f32]),
}

impl<'a> From<&'a Actions> for ActionsRef<'a> {
    fn from(actions: &'a Actions) -> Self {
        match actions {
            Actions::Discrete(a) => Self::Discrete(a),
            Actions::Continuous { values, .. } => Self::Continuous(values),
        }
    }
}

/// Sample from the policies, or take their most likely outputs (evaluation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ActMode {
    /// Sample actions and locations (training, the paper's test protocol).
    #[default]
    Sample,
    /// Argmax action / Gaussian mean, truncated-normal mode for locations.
    Greedy,
}

/// Check a per-env or per-step input's length.
pub(crate) fn check_len(
    what: &'static str,
    got: usize,
    expected: usize,
) -> Result<(), NetworkError> {
    if got != expected {
        return Err(NetworkError::Length {
            what,
            expected,
            got,
        });
    }
    Ok(())
}
