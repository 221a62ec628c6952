//! Episode statistics and time limits.

use crate::env::{Env, EpisodeStats, Reset, Step};
use crate::error::EnvError;
use crate::space::Action;
use crate::wrappers::{forward_internals, forward_spaces, inner_access};

/// Records each episode's return and length in [`Info::episode`](crate::Info) on the step
/// that ends it (gymnasium's `RecordEpisodeStatistics`).
///
/// Put it innermost, before [`EpisodicLife`](crate::wrappers::EpisodicLife) and reward
/// clipping, so that it reports the whole game's raw score.
///
/// ```
/// use gbac_envs::native::{Catch, CatchConfig};
/// use gbac_envs::wrappers::EpisodeStatistics;
/// use gbac_envs::{Action, Env};
///
/// let mut env = EpisodeStatistics::new(Catch::new(CatchConfig::default()).unwrap());
/// env.reset(Some(0)).unwrap();
/// let stats = loop {
///     let step = env.step(Action::Discrete(0)).unwrap();
///     if step.done() {
///         break step.info.episode.unwrap();
///     }
/// };
/// assert!(stats.length > 0);
/// ```
#[derive(Debug)]
pub struct EpisodeStatistics<E> {
    inner: E,
    episode_return: f64,
    length: u64,
}

impl<E: Env> EpisodeStatistics<E> {
    /// Wraps `inner`.
    pub fn new(inner: E) -> Self {
        Self {
            inner,
            episode_return: 0.0,
            length: 0,
        }
    }

    inner_access!();
}

impl<E: Env> Env for EpisodeStatistics<E> {
    fn save_state(&self) -> Option<Vec<u8>> {
        crate::state::nest(&(self.episode_return, self.length), self.inner.save_state())
    }

    fn load_state(&mut self, state: &[u8]) -> Result<(), EnvError> {
        let ((episode_return, length), inner) = crate::state::unnest(state, "EpisodeStatistics")?;
        self.inner.load_state(inner)?;
        self.episode_return = episode_return;
        self.length = length;
        Ok(())
    }

    forward_spaces!();
    forward_internals!();

    fn reset(&mut self, seed: Option<u64>) -> Result<Reset<'_>, EnvError> {
        self.episode_return = 0.0;
        self.length = 0;
        self.inner.reset(seed)
    }

    fn step(&mut self, action: Action<'_>) -> Result<Step<'_>, EnvError> {
        let mut step = self.inner.step(action)?;
        self.episode_return += f64::from(step.reward);
        self.length += 1;
        if step.done() {
            step.info.episode = Some(EpisodeStats {
                episode_return: self.episode_return,
                length: self.length,
            });
            self.episode_return = 0.0;
            self.length = 0;
        }
        Ok(step)
    }
}

/// Truncates episodes after `max_steps` steps (gymnasium's `TimeLimit`).
///
/// ```
/// use gbac_envs::native::{Catch, CatchConfig};
/// use gbac_envs::wrappers::TimeLimit;
/// use gbac_envs::{Action, Env};
///
/// let mut env = TimeLimit::new(Catch::new(CatchConfig::default()).unwrap(), 3).unwrap();
/// env.reset(Some(0)).unwrap();
/// assert!(!env.step(Action::Discrete(0)).unwrap().truncated);
/// assert!(!env.step(Action::Discrete(0)).unwrap().truncated);
/// assert!(env.step(Action::Discrete(0)).unwrap().truncated);
/// ```
#[derive(Debug)]
pub struct TimeLimit<E> {
    inner: E,
    max_steps: u64,
    steps: u64,
}

impl<E: Env> TimeLimit<E> {
    /// Wraps `inner`, truncating after `max_steps` steps.
    ///
    /// # Errors
    /// [`EnvError::Config`] if `max_steps` is 0.
    pub fn new(inner: E, max_steps: u64) -> Result<Self, EnvError> {
        if max_steps == 0 {
            return Err(EnvError::Config(
                "TimeLimit needs max_steps of at least 1".into(),
            ));
        }
        Ok(Self {
            inner,
            max_steps,
            steps: 0,
        })
    }

    inner_access!();
}

impl<E: Env> Env for TimeLimit<E> {
    fn save_state(&self) -> Option<Vec<u8>> {
        crate::state::nest(&(self.steps,), self.inner.save_state())
    }

    fn load_state(&mut self, state: &[u8]) -> Result<(), EnvError> {
        let ((steps,), inner) = crate::state::unnest(state, "TimeLimit")?;
        self.inner.load_state(inner)?;
        self.steps = steps;
        Ok(())
    }

    forward_spaces!();
    forward_internals!();

    fn reset(&mut self, seed: Option<u64>) -> Result<Reset<'_>, EnvError> {
        self.steps = 0;
        self.inner.reset(seed)
    }

    fn step(&mut self, action: Action<'_>) -> Result<Step<'_>, EnvError> {
        let mut step = self.inner.step(action)?;
        self.steps += 1;
        if self.steps >= self.max_steps {
            step.truncated = true;
        }
        Ok(step)
    }
}
