//! The environment trait, gymnasium 1.x semantics in Rust.

use crate::error::EnvError;
use crate::space::{Action, ActionSpace, FrameShape};

/// Statistics of one finished episode (gymnasium's `info["episode"]`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EpisodeStats {
    /// Sum of the episode's rewards (before any reward clipping or normalisation, when
    /// recorded innermost by [`EpisodeStatistics`](crate::wrappers::EpisodeStatistics)).
    pub episode_return: f64,
    /// Number of steps of the episode.
    pub length: u64,
}

/// What a step or reset says besides the observation.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[non_exhaustive]
pub struct Info {
    /// Lives left, for games that have them.
    pub lives: Option<u32>,
    /// Set on the step that finishes an episode, by
    /// [`EpisodeStatistics`](crate::wrappers::EpisodeStatistics).
    pub episode: Option<EpisodeStats>,
}

impl Info {
    /// An info with `lives` set.
    pub fn with_lives(lives: Option<u32>) -> Self {
        Self {
            lives,
            episode: None,
        }
    }
}

/// What [`Env::reset`] returns: the first observation of an episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reset<'a> {
    /// The frame, `[C, H, W]` as the environment's [`FrameShape`].
    pub observation: &'a [u8],
    /// Lives and the like.
    pub info: Info,
}

/// What [`Env::step`] returns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step<'a> {
    /// The frame after the action, `[C, H, W]`.
    pub observation: &'a [u8],
    /// Reward for the action.
    pub reward: f32,
    /// The episode reached a terminal state: its return is cut here.
    pub terminated: bool,
    /// The episode was cut short (time limit): its value should be bootstrapped from
    /// `observation`.
    pub truncated: bool,
    /// Lives, finished-episode statistics.
    pub info: Info,
}

impl Step<'_> {
    /// Whether the episode is over, `terminated || truncated`.
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// An environment: `reset` starts an episode, `step` advances it by one action.
///
/// Observations are `u8` frames described by [`Env::observation_spec`], borrowed from the
/// environment until the next call. The semantics are gymnasium 1.x's: after a step that
/// returns `terminated` or `truncated`, call `reset` before stepping again.
///
/// ```
/// use gbac_envs::native::{Catch, CatchConfig};
/// use gbac_envs::{Action, Env};
///
/// # fn main() -> Result<(), gbac_envs::EnvError> {
/// let mut env = Catch::new(CatchConfig::default())?;
/// let first = env.reset(Some(42))?;
/// assert_eq!(first.observation.len(), env.observation_spec().len());
/// let mut total = 0.0;
/// loop {
///     let step = env.step(Action::Discrete(0))?;
///     total += step.reward;
///     if step.done() {
///         break;
///     }
/// }
/// assert!(total <= 10.0);
/// # Ok(())
/// # }
/// ```
pub trait Env: Send {
    /// Shape of the observations.
    fn observation_spec(&self) -> FrameShape;

    /// The actions [`Env::step`] accepts.
    fn action_space(&self) -> &ActionSpace;

    /// Starts a new episode. `Some(seed)` reseeds the environment (and every wrapper's
    /// randomness); `None` continues its random stream.
    ///
    /// # Errors
    /// Backend failures, for environments that have a backend.
    fn reset(&mut self, seed: Option<u64>) -> Result<Reset<'_>, EnvError>;

    /// Applies one action.
    ///
    /// # Errors
    /// [`EnvError::InvalidAction`] if the action is outside [`Env::action_space`],
    /// [`EnvError::NotReset`] before the first reset.
    fn step(&mut self, action: Action<'_>) -> Result<Step<'_>, EnvError>;

    /// Lives left, for games that have them (read by
    /// [`EpisodicLife`](crate::wrappers::EpisodicLife)). Wrappers forward it.
    fn lives(&self) -> Option<u32> {
        None
    }

    /// Names of the discrete actions, as ALE's `get_action_meanings()` (read by
    /// [`FireReset`](crate::wrappers::FireReset)). Wrappers forward it.
    fn action_meanings(&self) -> Vec<String> {
        Vec::new()
    }

    /// The environment's whole state as bytes, so a checkpoint can resume it exactly;
    /// `None` (the default) when it cannot be saved. Wrappers add their own state to their
    /// inner environment's.
    fn save_state(&self) -> Option<Vec<u8>> {
        None
    }

    /// Restore a state taken by [`Env::save_state`] from an environment built the same way.
    ///
    /// # Errors
    /// [`EnvError::State`] when the environment cannot restore states (the default) or the
    /// bytes are not one of its states.
    fn load_state(&mut self, state: &[u8]) -> Result<(), EnvError> {
        let _ = state;
        Err(EnvError::State(format!(
            "{} cannot restore a saved state",
            std::any::type_name::<Self>()
        )))
    }

    /// What the environment's wrappers have learned over the run so far, as bytes: running
    /// statistics such as [`NormalizeReward`](crate::wrappers::NormalizeReward)'s return
    /// variance, without the game. Where the game cannot be saved ([`Env::save_state`] is
    /// `None`: Box2D, envpool) a checkpoint keeps these, and a resumed run restores them
    /// into its reseeded games, so their reward scale goes on where it was instead of
    /// starting again. `None` (the default) when nothing in the stack keeps statistics.
    /// Wrappers forward their inner environment's and add their own.
    ///
    /// ```
    /// use gbac_envs::native::{Catch, CatchConfig};
    /// use gbac_envs::wrappers::NormalizeReward;
    /// use gbac_envs::{Action, Env};
    ///
    /// let mut env = NormalizeReward::new(Catch::new(CatchConfig::default()).unwrap(), 0.99)?;
    /// env.reset(Some(1))?;
    /// for _ in 0..50 {
    ///     env.step(Action::Discrete(0))?;
    /// }
    /// let saved = env.save_statistics().expect("NormalizeReward keeps statistics");
    ///
    /// // Another run's stack, its game started afresh, takes the statistics over.
    /// let mut next = NormalizeReward::new(Catch::new(CatchConfig::default()).unwrap(), 0.99)?;
    /// next.load_statistics(&saved)?;
    /// assert_eq!(next.stats(), env.stats());
    /// assert!(Catch::new(CatchConfig::default()).unwrap().save_statistics().is_none());
    /// # Ok::<(), gbac_envs::EnvError>(())
    /// ```
    fn save_statistics(&self) -> Option<Vec<u8>> {
        None
    }

    /// Restore statistics taken by [`Env::save_statistics`] from a stack built the same way;
    /// the game itself is left as it is.
    ///
    /// # Errors
    /// [`EnvError::State`] when the bytes are not statistics of this stack (the default
    /// refuses any, as it keeps none).
    fn load_statistics(&mut self, statistics: &[u8]) -> Result<(), EnvError> {
        let _ = statistics;
        Err(EnvError::State(format!(
            "{} keeps no statistics to restore",
            std::any::type_name::<Self>()
        )))
    }
}

impl<E: Env + ?Sized> Env for Box<E> {
    fn observation_spec(&self) -> FrameShape {
        (**self).observation_spec()
    }

    fn action_space(&self) -> &ActionSpace {
        (**self).action_space()
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<Reset<'_>, EnvError> {
        (**self).reset(seed)
    }

    fn step(&mut self, action: Action<'_>) -> Result<Step<'_>, EnvError> {
        (**self).step(action)
    }

    fn lives(&self) -> Option<u32> {
        (**self).lives()
    }

    fn action_meanings(&self) -> Vec<String> {
        (**self).action_meanings()
    }

    fn save_state(&self) -> Option<Vec<u8>> {
        (**self).save_state()
    }

    fn load_state(&mut self, state: &[u8]) -> Result<(), EnvError> {
        (**self).load_state(state)
    }

    fn save_statistics(&self) -> Option<Vec<u8>> {
        (**self).save_statistics()
    }

    fn load_statistics(&mut self, statistics: &[u8]) -> Result<(), EnvError> {
        (**self).load_statistics(statistics)
    }
}
