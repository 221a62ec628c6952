//! Pursuit: steer a cursor onto a moving target.

use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};

use super::fill_rect;
use crate::env::{Env, Info, Reset, Step};
use crate::error::EnvError;
use crate::space::{Action, ActionSpace, FrameShape};

/// Pixel value of the cursor.
const CURSOR: u8 = 255;
/// Pixel value of the target.
const TARGET: u8 = 128;

/// The shape and rules of a [`Pursuit`] task.
///
/// ```
/// use gbac_envs::native::PursuitConfig;
///
/// let config = PursuitConfig { max_steps: 50, ..PursuitConfig::default() };
/// assert_eq!((config.height, config.width), (210, 160));
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PursuitConfig {
    /// Frame height.
    pub height: usize,
    /// Frame width.
    pub width: usize,
    /// Side of the square target.
    pub target_size: usize,
    /// Side of the square cursor.
    pub cursor_size: usize,
    /// Pixels the target moves per step (it bounces off the frame's edges).
    pub target_speed: f32,
    /// Pixels the cursor moves per step at full action, per axis.
    pub cursor_speed: f32,
    /// Steps per episode; the episode is truncated after the last.
    pub max_steps: u64,
}

impl Default for PursuitConfig {
    /// Atari size: a 6-pixel target at 2 pixels a step, a 6-pixel cursor at up to 4 a
    /// step per axis, 200 steps.
    fn default() -> Self {
        Self {
            height: 210,
            width: 160,
            target_size: 6,
            cursor_size: 6,
            target_speed: 2.0,
            cursor_speed: 4.0,
            max_steps: 200,
        }
    }
}

impl PursuitConfig {
    fn validate(&self) -> Result<(), EnvError> {
        let fits = |size: usize| size > 0 && size < self.height && size < self.width;
        if !fits(self.target_size) || !fits(self.cursor_size) {
            return Err(EnvError::Config(format!(
                "Pursuit's target ({}) and cursor ({}) must be at least 1 and smaller than the frame {}x{}",
                self.target_size, self.cursor_size, self.height, self.width
            )));
        }
        let speeds = [self.target_speed, self.cursor_speed];
        if speeds.iter().any(|s| !(s.is_finite() && *s >= 0.0)) {
            return Err(EnvError::Config(format!(
                "Pursuit's speeds must be finite and non-negative, got target {} and cursor {}",
                self.target_speed, self.cursor_speed
            )));
        }
        if self.max_steps == 0 {
            return Err(EnvError::Config(
                "Pursuit needs max_steps of at least 1".into(),
            ));
        }
        Ok(())
    }

    fn diagonal(&self) -> f32 {
        ((self.height * self.height + self.width * self.width) as f32).sqrt()
    }
}

/// Pursuit: a target drifts across the frame, bouncing off its edges; the agent moves a
/// cursor with a continuous action `[d_row, d_col]` in `[-1, 1]^2` (scaled by
/// [`PursuitConfig::cursor_speed`]); the reward each step is minus the distance between
/// their centres over the frame's diagonal, in `[-1, 0]`. Episodes are truncated after
/// [`PursuitConfig::max_steps`] steps. One gray channel: target 128, cursor 255.
///
/// Reference returns over the default 200 steps (measured over 100 seeded episodes and
/// pinned down in the crate's tests): uniformly random actions score -72 on average,
/// [`Pursuit::oracle_action`] -5.5 (the cursor first has to reach the target).
///
/// ```
/// use gbac_envs::native::{Pursuit, PursuitConfig};
/// use gbac_envs::{Action, Env};
///
/// let mut env = Pursuit::new(PursuitConfig::default()).unwrap();
/// env.reset(Some(1)).unwrap();
/// let step = env.step(Action::Continuous(&env.oracle_action())).unwrap();
/// assert!((-1.0..=0.0).contains(&step.reward));
/// ```
#[derive(Debug)]
pub struct Pursuit {
    config: PursuitConfig,
    space: ActionSpace,
    rng: Xoshiro256PlusPlus,
    target: [f32; 2],
    velocity: [f32; 2],
    cursor: [f32; 2],
    steps: u64,
    frame: Vec<u8>,
    is_reset: bool,
}

impl Pursuit {
    /// A Pursuit task.
    ///
    /// # Errors
    /// [`EnvError::Config`] for objects that do not fit the frame, bad speeds or zero
    /// steps.
    pub fn new(config: PursuitConfig) -> Result<Self, EnvError> {
        config.validate()?;
        Ok(Self {
            config,
            space: ActionSpace::continuous(vec![-1.0; 2], vec![1.0; 2])?,
            rng: Xoshiro256PlusPlus::seed_from_u64(0),
            target: [0.0; 2],
            velocity: [0.0; 2],
            cursor: [0.0; 2],
            steps: 0,
            frame: vec![0; config.height * config.width],
            is_reset: false,
        })
    }

    /// The task's configuration.
    pub fn config(&self) -> &PursuitConfig {
        &self.config
    }

    /// The target's top-left corner `[row, col]`, in pixels.
    pub fn target(&self) -> [f32; 2] {
        self.target
    }

    /// The cursor's top-left corner `[row, col]`, in pixels.
    pub fn cursor(&self) -> [f32; 2] {
        self.cursor
    }

    /// The action of a player who sees everything: head for the target's centre at up to
    /// full speed.
    pub fn oracle_action(&self) -> [f32; 2] {
        let [target, cursor] = [
            self.centre(self.target, self.config.target_size),
            self.centre(self.cursor, self.config.cursor_size),
        ];
        let speed = self.config.cursor_speed.max(f32::MIN_POSITIVE);
        std::array::from_fn(|a| ((target[a] - cursor[a]) / speed).clamp(-1.0, 1.0))
    }

    fn centre(&self, corner: [f32; 2], size: usize) -> [f32; 2] {
        corner.map(|v| v + size as f32 / 2.0)
    }

    fn extents(&self, size: usize) -> [f32; 2] {
        [
            (self.config.height - size) as f32,
            (self.config.width - size) as f32,
        ]
    }

    fn distance(&self) -> f32 {
        let t = self.centre(self.target, self.config.target_size);
        let c = self.centre(self.cursor, self.config.cursor_size);
        ((t[0] - c[0]).powi(2) + (t[1] - c[1]).powi(2)).sqrt()
    }

    fn render(&mut self) {
        let width = self.config.width;
        self.frame.fill(0);
        let corner = |p: [f32; 2]| p.map(|v| v.round() as usize);
        let (t, c) = (self.config.target_size, self.config.cursor_size);
        fill_rect(&mut self.frame, width, corner(self.target), [t, t], TARGET);
        fill_rect(&mut self.frame, width, corner(self.cursor), [c, c], CURSOR);
    }
}

impl Env for Pursuit {
    fn save_state(&self) -> Option<Vec<u8>> {
        crate::state::encode(&(
            &self.rng,
            self.target,
            self.velocity,
            self.cursor,
            self.steps,
            &self.frame,
            self.is_reset,
        ))
    }

    fn load_state(&mut self, state: &[u8]) -> Result<(), EnvError> {
        type Saved = (
            Xoshiro256PlusPlus,
            [f32; 2],
            [f32; 2],
            [f32; 2],
            u64,
            Vec<u8>,
            bool,
        );
        let (rng, target, velocity, cursor, steps, frame, is_reset): Saved =
            crate::state::decode(state, "Pursuit")?;
        if frame.len() != self.observation_spec().len() {
            return Err(EnvError::State(
                "the saved Pursuit has another frame size".into(),
            ));
        }
        (self.rng, self.target, self.velocity, self.cursor) = (rng, target, velocity, cursor);
        (self.steps, self.frame, self.is_reset) = (steps, frame, is_reset);
        Ok(())
    }

    fn observation_spec(&self) -> FrameShape {
        FrameShape::new(1, self.config.height, self.config.width)
    }

    fn action_space(&self) -> &ActionSpace {
        &self.space
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<Reset<'_>, EnvError> {
        if let Some(seed) = seed {
            self.rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        }
        let target_max = self.extents(self.config.target_size);
        let cursor_max = self.extents(self.config.cursor_size);
        self.target = target_max.map(|m| self.rng.random_range(0.0..=m));
        self.cursor = cursor_max.map(|m| self.rng.random_range(0.0..=m));
        let angle = self.rng.random_range(0.0..std::f32::consts::TAU);
        self.velocity = [angle.sin(), angle.cos()].map(|v| v * self.config.target_speed);
        self.steps = 0;
        self.render();
        self.is_reset = true;
        Ok(Reset {
            observation: &self.frame,
            info: Info::default(),
        })
    }

    fn step(&mut self, action: Action<'_>) -> Result<Step<'_>, EnvError> {
        if !self.is_reset {
            return Err(EnvError::NotReset);
        }
        self.space.check(action)?;
        let Action::Continuous(delta) = action else {
            unreachable!("checked against a Box space")
        };
        let target_max = self.extents(self.config.target_size);
        let cursor_max = self.extents(self.config.cursor_size);
        for a in 0..2 {
            self.cursor[a] =
                (self.cursor[a] + delta[a] * self.config.cursor_speed).clamp(0.0, cursor_max[a]);
            let mut t = self.target[a] + self.velocity[a];
            if t < 0.0 || t > target_max[a] {
                self.velocity[a] = -self.velocity[a];
                t = t.clamp(0.0, target_max[a]);
            }
            self.target[a] = t;
        }
        self.steps += 1;
        let reward = -self.distance() / self.config.diagonal();
        let truncated = self.steps >= self.config.max_steps;
        self.render();
        if truncated {
            self.is_reset = false;
        }
        Ok(Step {
            observation: &self.frame,
            reward,
            terminated: false,
            truncated,
            info: Info::default(),
        })
    }
}
