//! Action spaces, model action specs and actions, and the error of a space or action
//! that is not valid.

use std::fmt;

use serde::{Deserialize, Serialize};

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

/// The actions an environment accepts.
///
/// ```
/// use gbac_spaces::{Action, ActionSpace};
///
/// let steer = ActionSpace::continuous(vec![-1.0, 0.0], vec![1.0, 1.0]).unwrap();
/// assert!(steer.check(Action::Continuous(&[0.5, 0.5])).is_ok());
/// assert!(steer.check(Action::Continuous(&[0.5, 1.5])).is_err());
/// assert_eq!(steer.to_string(), "Box(low=[-1, 0], high=[1, 1])");
/// ```
#[derive(Debug, Clone, PartialEq)]
pub enum ActionSpace {
    /// `n` actions, `0..n`.
    Discrete(usize),
    /// Real vectors with each component in `[low[i], high[i]]`.
    Box {
        /// Lower bounds, one per component.
        low: Vec<f32>,
        /// Upper bounds, one per component.
        high: Vec<f32>,
    },
}

impl ActionSpace {
    /// A box space, checked: bounds of equal, non-zero length, finite, `low <= high`.
    ///
    /// # Errors
    /// [`SpaceError::Bounds`] naming the bad bound.
    pub fn continuous(low: Vec<f32>, high: Vec<f32>) -> Result<Self, SpaceError> {
        if low.is_empty() || low.len() != high.len() {
            return Err(SpaceError::Bounds(format!(
                "a Box action space needs bounds of one non-zero length, got {} low and {} high",
                low.len(),
                high.len()
            )));
        }
        if let Some(i) = (0..low.len())
            .find(|&i| !(low[i].is_finite() && high[i].is_finite() && low[i] <= high[i]))
        {
            return Err(SpaceError::Bounds(format!(
                "Box bound {i} is [{}, {}]: bounds must be finite with low <= high",
                low[i], high[i]
            )));
        }
        Ok(Self::Box { low, high })
    }

    /// Number of discrete actions, or of components of a box action.
    pub fn dim(&self) -> usize {
        match self {
            Self::Discrete(n) => *n,
            Self::Box { low, .. } => low.len(),
        }
    }

    /// What a model's actor needs of this space.
    ///
    /// ```
    /// use gbac_spaces::{ActionSpace, ActionSpec};
    ///
    /// let steer = ActionSpace::continuous(vec![-1.0, 0.0, 0.0], vec![1.0; 3]).unwrap();
    /// assert_eq!(steer.spec(), ActionSpec::Continuous(3));
    /// ```
    pub fn spec(&self) -> ActionSpec {
        match self {
            Self::Discrete(n) => ActionSpec::Discrete(*n),
            Self::Box { low, .. } => ActionSpec::Continuous(low.len()),
        }
    }

    /// Whether this is a [`ActionSpace::Discrete`] space.
    pub fn is_discrete(&self) -> bool {
        matches!(self, Self::Discrete(_))
    }

    /// Checks that `action` belongs to this space.
    ///
    /// # Errors
    /// [`SpaceError::InvalidAction`] naming the value and the space: a discrete index out of
    /// range, a vector of the wrong length, a NaN or out-of-bounds component, or an action
    /// of the other kind.
    pub fn check(&self, action: Action<'_>) -> Result<(), SpaceError> {
        let invalid = |hint: String| SpaceError::InvalidAction {
            value: action.to_string(),
            space: self.clone(),
            hint,
        };
        match (self, action) {
            (Self::Discrete(n), Action::Discrete(a)) if a < *n => Ok(()),
            (Self::Discrete(n), Action::Discrete(_)) => {
                Err(invalid(format!("use 0..={}", n.saturating_sub(1))))
            }
            (Self::Discrete(n), Action::Continuous(_)) => Err(invalid(format!(
                "this environment takes a discrete action in 0..{n}"
            ))),
            (Self::Box { low, .. }, Action::Discrete(_)) => Err(invalid(format!(
                "this environment takes a vector of {} real components",
                low.len()
            ))),
            (Self::Box { low, high }, Action::Continuous(a)) => {
                if a.len() != low.len() {
                    return Err(invalid(format!(
                        "it has {} components, the space {}",
                        a.len(),
                        low.len()
                    )));
                }
                match (0..a.len()).find(|&i| !(low[i] <= a[i] && a[i] <= high[i])) {
                    None => Ok(()),
                    Some(i) => Err(invalid(format!(
                        "component {i} is {}, outside [{}, {}] (wrap the env in ClipAction to clip)",
                        a[i], low[i], high[i]
                    ))),
                }
            }
        }
    }
}

impl fmt::Display for ActionSpace {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Discrete(n) => write!(f, "Discrete({n})"),
            Self::Box { low, high } => {
                write!(f, "Box(low={}, high={})", Floats(low), Floats(high))
            }
        }
    }
}

/// One action, borrowed (a continuous action is a slice, so stepping allocates nothing).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Action<'a> {
    /// An index into a [`ActionSpace::Discrete`] space.
    Discrete(usize),
    /// A vector in a [`ActionSpace::Box`] space.
    Continuous(&'a [f32]),
}

impl fmt::Display for Action<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Discrete(a) => write!(f, "{a}"),
            Self::Continuous(a) => write!(f, "{}", Floats(a)),
        }
    }
}

/// Actions for a batch of environments, one per environment.
///
/// ```
/// use gbac_spaces::{Action, Actions};
///
/// let discrete = Actions::Discrete(vec![0, 2, 1]);
/// assert_eq!(discrete.len(), 3);
/// assert_eq!(discrete.get(1), Action::Discrete(2));
///
/// let continuous = Actions::Continuous { dim: 2, values: vec![0.1, 0.2, 0.3, 0.4] };
/// assert_eq!(continuous.get(1), Action::Continuous(&[0.3, 0.4]));
/// ```
#[derive(Debug, Clone, PartialEq)]
pub enum Actions {
    /// One discrete action per environment.
    Discrete(Vec<usize>),
    /// `dim` components per environment, environment-major.
    Continuous {
        /// Components per action.
        dim: usize,
        /// `num_envs * dim` values.
        values: Vec<f32>,
    },
}

impl Actions {
    /// Number of actions (environments).
    pub fn len(&self) -> usize {
        match self {
            Self::Discrete(a) => a.len(),
            Self::Continuous { dim, values } => values.len().checked_div(*dim).unwrap_or(0),
        }
    }

    /// Whether there are no actions.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Append `other`'s actions (a rollout's storage growing by one step).
    ///
    /// ```
    /// use gbac_spaces::Actions;
    ///
    /// let mut all = Actions::Discrete(vec![1]);
    /// all.append(&Actions::Discrete(vec![0, 2]));
    /// assert_eq!(all, Actions::Discrete(vec![1, 0, 2]));
    /// ```
    ///
    /// # Panics
    /// If the two are of different kinds or dimensions.
    pub fn append(&mut self, other: &Actions) {
        match (self, other) {
            (Self::Discrete(a), Self::Discrete(b)) => a.extend_from_slice(b),
            (Self::Continuous { dim, values }, Self::Continuous { dim: d, values: v })
                if dim == d =>
            {
                values.extend_from_slice(v)
            }
            (a, b) => panic!("cannot append {b:?} to actions of another kind: {a:?}"),
        }
    }

    /// The action of environment `i`.
    ///
    /// # Panics
    /// If `i >= self.len()`.
    pub fn get(&self, i: usize) -> Action<'_> {
        match self {
            Self::Discrete(a) => Action::Discrete(a[i]),
            Self::Continuous { dim, values } => Action::Continuous(&values[i * dim..(i + 1) * dim]),
        }
    }
}

/// The part of an [`ActionSpace`] a model's actor needs: how many discrete actions, or how
/// many components a continuous action has ([`ActionSpace::spec`]).
///
/// ```
/// use gbac_spaces::{ActionSpec, Actions};
///
/// assert_eq!(ActionSpec::Continuous(3).head_outputs(), 3);
/// assert_eq!(ActionSpec::Discrete(6).no_actions(), Actions::Discrete(vec![]));
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum ActionSpec {
    /// `n` discrete actions (categorical actor).
    Discrete(usize),
    /// A `dims`-dimensional continuous action (Gaussian actor).
    Continuous(usize),
}

impl ActionSpec {
    /// Outputs of an actor's linear head: `n` logits or `dims` means.
    pub fn head_outputs(self) -> usize {
        match self {
            Self::Discrete(n) | Self::Continuous(n) => n,
        }
    }

    /// An empty batch of this space's actions, to append a rollout's steps to.
    pub fn no_actions(self) -> Actions {
        match self {
            Self::Discrete(_) => Actions::Discrete(Vec::new()),
            Self::Continuous(dim) => Actions::Continuous {
                dim,
                values: Vec::new(),
            },
        }
    }
}

/// Formats floats as `[a, b]` with their shortest exact representation.
struct Floats<'a>(&'a [f32]);

impl fmt::Display for Floats<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("[")?;
        for (i, v) in self.0.iter().enumerate() {
            if i > 0 {
                f.write_str(", ")?;
            }
            write!(f, "{v}")?;
        }
        f.write_str("]")
    }
}
