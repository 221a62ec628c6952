//! Continuous action clipping.

use crate::env::{Env, Reset, Step};
use crate::error::EnvError;
use crate::space::{Action, ActionSpace};
use crate::wrappers::{forward_internals, forward_spaces, inner_access};

/// Clips each component of a continuous action into the env's bounds, mapping NaN to 0
/// first (as the paper's CarRacing code does), so that a Gaussian policy's raw samples
/// can be stepped. Discrete actions pass through.
///
/// ```
/// use gbac_envs::native::{Pursuit, PursuitConfig};
/// use gbac_envs::wrappers::ClipAction;
/// use gbac_envs::{Action, Env};
///
/// let mut env = ClipAction::new(Pursuit::new(PursuitConfig::default()).unwrap());
/// env.reset(Some(0)).unwrap();
/// assert!(env.step(Action::Continuous(&[7.5, f32::NAN])).is_ok());
/// assert_eq!(env.last_action(), &[1.0, 0.0]);
/// ```
#[derive(Debug)]
pub struct ClipAction<E> {
    inner: E,
    clipped: Vec<f32>,
}

impl<E: Env> ClipAction<E> {
    /// Wraps `inner`.
    pub fn new(inner: E) -> Self {
        let clipped = vec![0.0; inner.action_space().dim()];
        Self { inner, clipped }
    }

    /// The last continuous action as it was passed on, after clipping.
    pub fn last_action(&self) -> &[f32] {
        &self.clipped
    }

    inner_access!();
}

impl<E: Env> Env for ClipAction<E> {
    fn save_state(&self) -> Option<Vec<u8>> {
        self.inner.save_state()
    }

    fn load_state(&mut self, state: &[u8]) -> Result<(), EnvError> {
        self.inner.load_state(state)
    }

    forward_spaces!();
    forward_internals!();

    fn reset(&mut self, seed: Option<u64>) -> Result<Reset<'_>, EnvError> {
        self.inner.reset(seed)
    }

    fn step(&mut self, action: Action<'_>) -> Result<Step<'_>, EnvError> {
        match (action, self.inner.action_space()) {
            (Action::Continuous(a), ActionSpace::Box { low, high }) if a.len() == low.len() => {
                for (i, c) in self.clipped.iter_mut().enumerate() {
                    let v = if a[i].is_nan() { 0.0 } else { a[i] };
                    *c = v.clamp(low[i], high[i]);
                }
                self.inner.step(Action::Continuous(&self.clipped))
            }
            // Discrete actions, or a wrong length the env reports itself.
            _ => self.inner.step(action),
        }
    }
}
