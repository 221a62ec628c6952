//! The Atari wrappers of the paper's stack (spec §6), as CleanRL and Stable-Baselines3
//! define them, generic over any [`Env`].

use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};

use crate::env::{Env, Reset, Step};
use crate::error::EnvError;
use crate::space::Action;
use crate::wrappers::{forward_internals, forward_spaces, inner_access};

/// Starts each episode with a random number of no-ops, uniform in `1..=noop_max`
/// (Stable-Baselines3's `NoopResetEnv`; the paper uses 30).
///
/// Action 0 must be NOOP. The number of no-ops is drawn from the wrapper's own stream,
/// reseeded by `reset(Some(seed))`.
#[derive(Debug)]
pub struct NoopReset<E> {
    inner: E,
    noop_max: u32,
    rng: Xoshiro256PlusPlus,
    frame: Vec<u8>,
}

impl<E: Env> NoopReset<E> {
    /// Wraps `inner`.
    ///
    /// # Errors
    /// [`EnvError::Config`] if `noop_max` is 0, the action space is not discrete, or the
    /// env names its actions and action 0 is not `NOOP`.
    pub fn new(inner: E, noop_max: u32) -> Result<Self, EnvError> {
        if noop_max == 0 {
            return Err(EnvError::Config(
                "NoopReset needs noop_max of at least 1".into(),
            ));
        }
        if !inner.action_space().is_discrete() {
            return Err(EnvError::Config(format!(
                "NoopReset needs a discrete action space, got {}",
                inner.action_space()
            )));
        }
        let meanings = inner.action_meanings();
        if meanings.first().is_some_and(|m| m != "NOOP") {
            return Err(EnvError::Config(format!(
                "NoopReset needs action 0 to be NOOP; this env's actions are {meanings:?}"
            )));
        }
        let frame = vec![0; inner.observation_spec().len()];
        Ok(Self {
            inner,
            noop_max,
            rng: Xoshiro256PlusPlus::seed_from_u64(0),
            frame,
        })
    }

    inner_access!();
}

impl<E: Env> Env for NoopReset<E> {
    fn save_state(&self) -> Option<Vec<u8>> {
        crate::state::nest(&(&self.rng,), self.inner.save_state())
    }

    fn load_state(&mut self, state: &[u8]) -> Result<(), EnvError> {
        let ((rng,), inner) = crate::state::unnest(state, "NoopReset")?;
        self.inner.load_state(inner)?;
        self.rng = rng;
        Ok(())
    }

    forward_spaces!();
    forward_internals!();

    fn reset(&mut self, seed: Option<u64>) -> Result<Reset<'_>, EnvError> {
        if let Some(seed) = seed {
            // A stream of its own, distinct from the env's.
            self.rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x6e6f_6f70_7265_7365);
        }
        let noops = self.rng.random_range(1..=self.noop_max);
        let reset = self.inner.reset(seed)?;
        let mut info = reset.info;
        self.frame.copy_from_slice(reset.observation);
        for _ in 0..noops {
            let step = self.inner.step(Action::Discrete(0))?;
            if step.done() {
                let reset = self.inner.reset(None)?;
                info = reset.info;
                self.frame.copy_from_slice(reset.observation);
            } else {
                info = step.info;
                self.frame.copy_from_slice(step.observation);
            }
        }
        Ok(Reset {
            observation: &self.frame,
            info,
        })
    }

    fn step(&mut self, action: Action<'_>) -> Result<Step<'_>, EnvError> {
        self.inner.step(action)
    }
}

/// Repeats each action `skip` times, sums the rewards, and returns the pixel-wise maximum
/// of the last two frames (Stable-Baselines3's `MaxAndSkipEnv`; the paper uses 4).
///
/// An episode that ends before the last two repeats returns its final frame as it is
/// (Stable-Baselines3 pools it with frames left over from an earlier step).
///
/// ```
/// use gbac_envs::native::{Catch, CatchConfig};
/// use gbac_envs::wrappers::MaxAndSkip;
/// use gbac_envs::{Action, Env};
///
/// let mut env = MaxAndSkip::new(Catch::new(CatchConfig::default()).unwrap(), 4).unwrap();
/// env.reset(Some(1)).unwrap();
/// env.step(Action::Discrete(2)).unwrap(); // four frames of moving right
/// ```
#[derive(Debug)]
pub struct MaxAndSkip<E> {
    inner: E,
    skip: u32,
    previous: Vec<u8>,
    last: Vec<u8>,
}

impl<E: Env> MaxAndSkip<E> {
    /// Wraps `inner`, repeating each action `skip` times.
    ///
    /// # Errors
    /// [`EnvError::Config`] if `skip` is 0.
    pub fn new(inner: E, skip: u32) -> Result<Self, EnvError> {
        if skip == 0 {
            return Err(EnvError::Config(
                "MaxAndSkip needs skip of at least 1".into(),
            ));
        }
        let len = inner.observation_spec().len();
        Ok(Self {
            inner,
            skip,
            previous: vec![0; len],
            last: vec![0; len],
        })
    }

    inner_access!();
}

impl<E: Env> Env for MaxAndSkip<E> {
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
        let mut reward = 0.0f32;
        let mut has_previous = false;
        for i in 0..self.skip {
            let step = self.inner.step(action)?;
            reward += step.reward;
            if step.done() || i + 1 == self.skip {
                self.last.copy_from_slice(step.observation);
                if has_previous {
                    for (l, &p) in self.last.iter_mut().zip(&self.previous) {
                        *l = (*l).max(p);
                    }
                }
                return Ok(Step {
                    observation: &self.last,
                    reward,
                    ..step
                });
            }
            if i + 2 == self.skip {
                self.previous.copy_from_slice(step.observation);
                has_previous = true;
            }
        }
        unreachable!("the last repeat returns")
    }
}

/// Ends an episode when a life is lost, while resetting the game only when it is really
/// over (Stable-Baselines3's `EpisodicLifeEnv`).
///
/// Reads lives from [`Info::lives`](crate::Info); an env without lives passes through.
/// A reset after a lost life plays one no-op (action 0) instead of restarting the game;
/// `reset(Some(seed))` always restarts it, so that seeding is never ignored.
#[derive(Debug)]
pub struct EpisodicLife<E> {
    inner: E,
    lives: u32,
    real_done: bool,
    frame: Vec<u8>,
}

impl<E: Env> EpisodicLife<E> {
    /// Wraps `inner`.
    pub fn new(inner: E) -> Self {
        let frame = vec![0; inner.observation_spec().len()];
        Self {
            inner,
            lives: 0,
            real_done: true,
            frame,
        }
    }

    /// Whether the last episode end was the end of the game.
    pub fn was_real_done(&self) -> bool {
        self.real_done
    }

    inner_access!();
}

impl<E: Env> Env for EpisodicLife<E> {
    fn save_state(&self) -> Option<Vec<u8>> {
        crate::state::nest(&(self.lives, self.real_done), self.inner.save_state())
    }

    fn load_state(&mut self, state: &[u8]) -> Result<(), EnvError> {
        let ((lives, real_done), inner) = crate::state::unnest(state, "EpisodicLife")?;
        self.inner.load_state(inner)?;
        self.lives = lives;
        self.real_done = real_done;
        Ok(())
    }

    forward_spaces!();
    forward_internals!();

    fn reset(&mut self, seed: Option<u64>) -> Result<Reset<'_>, EnvError> {
        let real_reset = self.real_done || seed.is_some();
        self.real_done = false;
        if real_reset {
            let reset = self.inner.reset(seed)?;
            self.lives = reset.info.lives.unwrap_or(0);
            return Ok(reset);
        }
        let step = self.inner.step(Action::Discrete(0))?;
        let info = if step.done() {
            let reset = self.inner.reset(None)?;
            self.frame.copy_from_slice(reset.observation);
            reset.info
        } else {
            self.frame.copy_from_slice(step.observation);
            step.info
        };
        self.lives = info.lives.unwrap_or(0);
        Ok(Reset {
            observation: &self.frame,
            info,
        })
    }

    fn step(&mut self, action: Action<'_>) -> Result<Step<'_>, EnvError> {
        let mut step = self.inner.step(action)?;
        self.real_done = step.done();
        let lives = step.info.lives.unwrap_or(0);
        if 0 < lives && lives < self.lives {
            step.terminated = true;
        }
        self.lives = lives;
        Ok(step)
    }
}

/// Whether `env` names FIRE as action 1 of at least 3, the games [`FireReset`] is for.
pub fn has_fire_action(env: &impl Env) -> bool {
    let meanings = env.action_meanings();
    meanings.len() >= 3 && meanings[1] == "FIRE"
}

/// Presses FIRE (then action 2) after each reset, for games that wait for it
/// (Stable-Baselines3's `FireResetEnv`).
#[derive(Debug)]
pub struct FireReset<E> {
    inner: E,
    frame: Vec<u8>,
}

impl<E: Env> FireReset<E> {
    /// Wraps `inner`.
    ///
    /// # Errors
    /// [`EnvError::Config`] unless action 1 is FIRE (see [`has_fire_action`]).
    pub fn new(inner: E) -> Result<Self, EnvError> {
        if !has_fire_action(&inner) {
            return Err(EnvError::Config(format!(
                "FireReset needs FIRE as action 1 of at least 3; this env's actions are {:?} \
                 (check has_fire_action before wrapping)",
                inner.action_meanings()
            )));
        }
        let frame = vec![0; inner.observation_spec().len()];
        Ok(Self { inner, frame })
    }

    inner_access!();
}

impl<E: Env> Env for FireReset<E> {
    fn save_state(&self) -> Option<Vec<u8>> {
        self.inner.save_state()
    }

    fn load_state(&mut self, state: &[u8]) -> Result<(), EnvError> {
        self.inner.load_state(state)
    }

    forward_spaces!();
    forward_internals!();

    fn reset(&mut self, seed: Option<u64>) -> Result<Reset<'_>, EnvError> {
        self.inner.reset(seed)?;
        if self.inner.step(Action::Discrete(1))?.done() {
            self.inner.reset(None)?;
        }
        let step = self.inner.step(Action::Discrete(2))?;
        let info = if step.done() {
            let reset = self.inner.reset(None)?;
            self.frame.copy_from_slice(reset.observation);
            reset.info
        } else {
            self.frame.copy_from_slice(step.observation);
            step.info
        };
        Ok(Reset {
            observation: &self.frame,
            info,
        })
    }

    fn step(&mut self, action: Action<'_>) -> Result<Step<'_>, EnvError> {
        self.inner.step(action)
    }
}

/// Replaces each reward by its sign, -1, 0 or +1 (CleanRL's `ClipRewardEnv`); a NaN
/// reward stays NaN, so that it is noticed.
#[derive(Debug)]
pub struct ClipReward<E> {
    inner: E,
}

impl<E: Env> ClipReward<E> {
    /// Wraps `inner`.
    pub fn new(inner: E) -> Self {
        Self { inner }
    }

    inner_access!();
}

impl<E: Env> Env for ClipReward<E> {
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
        let mut step = self.inner.step(action)?;
        step.reward = if step.reward > 0.0 {
            1.0
        } else if step.reward < 0.0 {
            -1.0
        } else {
            step.reward // 0, -0 or NaN
        };
        Ok(step)
    }
}
