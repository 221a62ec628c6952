//! Wrappers: generic over any [`Env`](crate::Env), each one job, composable.
//!
//! The paper's Atari stack, innermost first (spec §6):
//! [`EpisodeStatistics`] (whole-game return and length), [`NoopReset`] (30),
//! [`MaxAndSkip`] (4), [`EpisodicLife`], [`FireReset`] (when the game has FIRE),
//! [`ClipReward`], optionally [`Resize`] to 84x84, [`Grayscale`]. CarRacing's:
//! [`ClipAction`], [`MaxAndSkip`], [`EpisodeStatistics`], [`Grayscale`],
//! [`NormalizeReward`], and per-pixel observation normalisation with an
//! [`ObservationNormalizer`] in front of the retina.
//!
//! Wrappers that need emulator internals read them through the [`Env`](crate::Env) trait
//! ([`Env::lives`](crate::Env::lives), [`Env::action_meanings`](crate::Env::action_meanings)
//! and [`Info::lives`](crate::Info)), so they work on native tasks and bridged games alike.

mod action;
mod atari;
mod episode;
mod image;
mod normalize;

pub use action::ClipAction;
pub use atari::{ClipReward, EpisodicLife, FireReset, MaxAndSkip, NoopReset, has_fire_action};
pub use episode::{EpisodeStatistics, TimeLimit};
pub use image::{AreaResize, FrameStack, Grayscale, GrayscaleMethod, Resize, gray_plane};
pub use normalize::{NormalizeReward, ObservationNormalizer, RunningMeanStd};

/// Forwards the internals a wrapper does not change to its `inner` env: lives, action names
/// and the wrappers' running statistics (`(without statistics)`: the first two, for a
/// wrapper that keeps statistics of its own).
macro_rules! forward_internals {
    () => {
        forward_internals!(without statistics);

        fn save_statistics(&self) -> Option<Vec<u8>> {
            self.inner.save_statistics()
        }

        fn load_statistics(&mut self, statistics: &[u8]) -> Result<(), $crate::EnvError> {
            self.inner.load_statistics(statistics)
        }
    };
    (without statistics) => {
        fn lives(&self) -> Option<u32> {
            self.inner.lives()
        }

        fn action_meanings(&self) -> Vec<String> {
            self.inner.action_meanings()
        }
    };
}

/// Forwards the spaces of a wrapper that changes neither.
macro_rules! forward_spaces {
    () => {
        fn observation_spec(&self) -> $crate::FrameShape {
            self.inner.observation_spec()
        }

        fn action_space(&self) -> &$crate::ActionSpace {
            self.inner.action_space()
        }
    };
}

/// `inner`, `inner_mut` and `into_inner` for a wrapper with an `inner` field.
macro_rules! inner_access {
    () => {
        /// The wrapped environment.
        pub fn inner(&self) -> &E {
            &self.inner
        }

        /// The wrapped environment, mutably.
        pub fn inner_mut(&mut self) -> &mut E {
            &mut self.inner
        }

        /// Unwraps the environment.
        pub fn into_inner(self) -> E {
            self.inner
        }
    };
}

pub(crate) use {forward_internals, forward_spaces, inner_access};
