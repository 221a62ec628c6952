//! Catch: a ball falls, a paddle catches it.

use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};

use super::fill_rect;
use crate::env::{Env, Info, Reset, Step};
use crate::error::EnvError;
use crate::space::{Action, ActionSpace, FrameShape};

/// Pixel value of the ball and the paddle.
const BRIGHT: u8 = 255;
/// Pixel value of the distractors: visible, but not the ball.
const DIM: u8 = 96;

/// The shape and rules of a [`Catch`] game.
///
/// ```
/// use gbac_envs::native::CatchConfig;
///
/// let config = CatchConfig { num_balls: 5, distractors: 3, ..CatchConfig::default() };
/// assert_eq!((config.height, config.width), (210, 160));
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CatchConfig {
    /// Frame height.
    pub height: usize,
    /// Frame width.
    pub width: usize,
    /// Side of the square ball.
    pub ball_size: usize,
    /// Rows the ball falls per step.
    pub ball_speed: usize,
    /// Paddle width.
    pub paddle_width: usize,
    /// Paddle height (it sits on the bottom rows).
    pub paddle_height: usize,
    /// Columns the paddle moves per LEFT or RIGHT.
    pub paddle_speed: usize,
    /// Balls per episode; the episode terminates after the last one lands.
    pub num_balls: u32,
    /// Dim falling squares of the ball's size that score nothing.
    pub distractors: usize,
}

impl Default for CatchConfig {
    /// Atari size: a 4x4 ball falling 3 rows a step on 210x160, a 16-wide paddle moving 4
    /// columns a step (always fast enough to reach the ball), 10 balls, no distractors.
    fn default() -> Self {
        Self {
            height: 210,
            width: 160,
            ball_size: 4,
            ball_speed: 3,
            paddle_width: 16,
            paddle_height: 4,
            paddle_speed: 4,
            num_balls: 10,
            distractors: 0,
        }
    }
}

impl CatchConfig {
    /// A small Catch where the glimpse matters: 48x32 frames, a 2x2 ball falling 2 rows a
    /// step, a 6x2 paddle moving 2 columns a step, 5 balls (+1 a catch, -1 a miss; random
    /// play about -2.8). A glimpse of 2 patches of 12 at the centre does not see the paddle.
    /// The `catch` example and gbac's glimpse test train on it.
    ///
    /// ```
    /// let c = gbac_envs::native::CatchConfig::small();
    /// assert_eq!((c.height, c.width, c.num_balls), (48, 32, 5));
    /// ```
    pub fn small() -> Self {
        Self {
            height: 48,
            width: 32,
            ball_size: 2,
            ball_speed: 2,
            paddle_width: 6,
            paddle_height: 2,
            paddle_speed: 2,
            num_balls: 5,
            distractors: 0,
        }
    }

    /// Steps from a ball's appearance to its landing.
    pub fn steps_per_ball(&self) -> usize {
        (self.landing_row()).div_ceil(self.ball_speed)
    }

    /// The row at which the ball's top is level with the paddle's top minus its side.
    fn landing_row(&self) -> usize {
        self.height - self.paddle_height - self.ball_size
    }

    fn validate(&self) -> Result<(), EnvError> {
        let sizes = [
            (self.height, "height"),
            (self.width, "width"),
            (self.ball_size, "ball_size"),
            (self.ball_speed, "ball_speed"),
            (self.paddle_width, "paddle_width"),
            (self.paddle_height, "paddle_height"),
            (self.paddle_speed, "paddle_speed"),
        ];
        if let Some((_, name)) = sizes.iter().find(|(v, _)| *v == 0) {
            return Err(EnvError::Config(format!(
                "Catch's {name} is 0; it must be at least 1"
            )));
        }
        if self.num_balls == 0 {
            return Err(EnvError::Config("Catch needs at least one ball".into()));
        }
        if self.ball_size > self.width || self.paddle_width > self.width {
            return Err(EnvError::Config(format!(
                "Catch's ball ({}) and paddle ({}) must fit the width {}",
                self.ball_size, self.paddle_width, self.width
            )));
        }
        if self.paddle_height + self.ball_size >= self.height {
            return Err(EnvError::Config(format!(
                "Catch's frame of height {} leaves no room for a ball of {} to fall onto a paddle of {}",
                self.height, self.ball_size, self.paddle_height
            )));
        }
        Ok(())
    }
}

/// A falling object: top-left corner and rows per step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
struct Faller {
    row: usize,
    col: usize,
    speed: usize,
}

/// Catch: a ball falls from a random column at the top; a paddle at the bottom moves
/// left, stays or moves right; +1 for a catch, -1 for a miss; an episode is
/// [`CatchConfig::num_balls`] balls. Actions: 0 NOOP, 1 LEFT, 2 RIGHT. One gray channel.
///
/// With a small glimpse (e.g. 2 patches of 20 on the default 210x160 frame) an agent must
/// move its attention to the ball to score; at random locations it mostly cannot see it.
/// Reference returns over the default 10 balls (measured over 500 seeded episodes and
/// pinned down in the crate's tests): a uniformly random policy scores -7.6 on average (it
/// catches about one ball in eight), a paddle that never moves -7.8, and the
/// [`Catch::oracle_action`] policy always +10.
///
/// ```
/// use gbac_envs::native::{Catch, CatchConfig};
/// use gbac_envs::{Action, Env};
///
/// let mut env = Catch::new(CatchConfig::default()).unwrap();
/// env.reset(Some(3)).unwrap();
/// let mut score = 0.0;
/// loop {
///     let step = env.step(Action::Discrete(env.oracle_action())).unwrap();
///     score += step.reward;
///     if step.done() {
///         break;
///     }
/// }
/// assert_eq!(score, 10.0);
/// ```
#[derive(Debug)]
pub struct Catch {
    config: CatchConfig,
    space: ActionSpace,
    rng: Xoshiro256PlusPlus,
    ball: Faller,
    distractors: Vec<Faller>,
    paddle_col: usize,
    balls_landed: u32,
    frame: Vec<u8>,
    is_reset: bool,
}

impl Catch {
    /// A Catch game.
    ///
    /// # Errors
    /// [`EnvError::Config`] for zero sizes or objects that do not fit the frame.
    pub fn new(config: CatchConfig) -> Result<Self, EnvError> {
        config.validate()?;
        Ok(Self {
            config,
            space: ActionSpace::Discrete(3),
            rng: Xoshiro256PlusPlus::seed_from_u64(0),
            ball: Faller {
                row: 0,
                col: 0,
                speed: config.ball_speed,
            },
            distractors: Vec::with_capacity(config.distractors),
            paddle_col: 0,
            balls_landed: 0,
            frame: vec![0; config.height * config.width],
            is_reset: false,
        })
    }

    /// The game's configuration.
    pub fn config(&self) -> &CatchConfig {
        &self.config
    }

    /// The ball's top-left corner `[row, col]`.
    pub fn ball(&self) -> [usize; 2] {
        [self.ball.row, self.ball.col]
    }

    /// The paddle's leftmost column.
    pub fn paddle_col(&self) -> usize {
        self.paddle_col
    }

    /// The action of a player who sees everything: move the paddle's centre towards the
    /// ball's (the task's upper bound, +1 per ball with the default configuration).
    pub fn oracle_action(&self) -> usize {
        let ball = 2 * self.ball.col + self.config.ball_size;
        let paddle = 2 * self.paddle_col + self.config.paddle_width;
        let slack = self.config.paddle_speed; // in doubled units: half a move
        if ball + slack < paddle {
            1
        } else if ball > paddle + slack {
            2
        } else {
            0
        }
    }

    fn spawn(&mut self, row: usize, speed: usize) -> Faller {
        let col = self
            .rng
            .random_range(0..=self.config.width - self.config.ball_size);
        Faller { row, col, speed }
    }

    fn render(&mut self) {
        let c = &self.config;
        self.frame.fill(0);
        let square = [c.ball_size, c.ball_size];
        for d in &self.distractors {
            fill_rect(&mut self.frame, c.width, [d.row, d.col], square, DIM);
        }
        fill_rect(
            &mut self.frame,
            c.width,
            [self.ball.row, self.ball.col],
            square,
            BRIGHT,
        );
        fill_rect(
            &mut self.frame,
            c.width,
            [c.height - c.paddle_height, self.paddle_col],
            [c.paddle_height, c.paddle_width],
            BRIGHT,
        );
    }
}

impl Env for Catch {
    fn save_state(&self) -> Option<Vec<u8>> {
        crate::state::encode(&(
            &self.rng,
            self.ball,
            &self.distractors,
            self.paddle_col,
            self.balls_landed,
            &self.frame,
            self.is_reset,
        ))
    }

    fn load_state(&mut self, state: &[u8]) -> Result<(), EnvError> {
        let (rng, ball, distractors, paddle_col, balls_landed, frame, is_reset): (
            Xoshiro256PlusPlus,
            Faller,
            Vec<Faller>,
            usize,
            u32,
            Vec<u8>,
            bool,
        ) = crate::state::decode(state, "Catch")?;
        if frame.len() != self.config.height * self.config.width
            || distractors.len() != self.config.distractors
        {
            return Err(EnvError::State(
                "the saved Catch has another configuration".into(),
            ));
        }
        (self.rng, self.ball, self.distractors, self.paddle_col) =
            (rng, ball, distractors, paddle_col);
        (self.balls_landed, self.frame, self.is_reset) = (balls_landed, frame, is_reset);
        Ok(())
    }

    fn observation_spec(&self) -> FrameShape {
        FrameShape::new(1, self.config.height, self.config.width)
    }

    fn action_space(&self) -> &ActionSpace {
        &self.space
    }

    fn action_meanings(&self) -> Vec<String> {
        ["NOOP", "LEFT", "RIGHT"].map(String::from).to_vec()
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<Reset<'_>, EnvError> {
        if let Some(seed) = seed {
            self.rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        }
        let c = self.config;
        self.balls_landed = 0;
        self.paddle_col = (c.width - c.paddle_width) / 2;
        self.ball = self.spawn(0, c.ball_speed);
        self.distractors.clear();
        for _ in 0..c.distractors {
            let row = self.rng.random_range(0..c.landing_row());
            let speed = self.rng.random_range(1..=2 * c.ball_speed);
            let distractor = self.spawn(row, speed);
            self.distractors.push(distractor);
        }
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
        let c = self.config;
        let max_col = c.width - c.paddle_width;
        self.paddle_col = match action {
            Action::Discrete(1) => self.paddle_col.saturating_sub(c.paddle_speed),
            Action::Discrete(2) => (self.paddle_col + c.paddle_speed).min(max_col),
            _ => self.paddle_col,
        };
        for i in 0..self.distractors.len() {
            let d = self.distractors[i];
            self.distractors[i] = if d.row + d.speed >= c.landing_row() {
                self.spawn(0, d.speed)
            } else {
                Faller {
                    row: d.row + d.speed,
                    ..d
                }
            };
        }
        let mut reward = 0.0;
        let mut terminated = false;
        self.ball.row += self.ball.speed;
        if self.ball.row >= c.landing_row() {
            let caught = self.ball.col < self.paddle_col + c.paddle_width
                && self.paddle_col < self.ball.col + c.ball_size;
            reward = if caught { 1.0 } else { -1.0 };
            self.balls_landed += 1;
            if self.balls_landed == c.num_balls {
                terminated = true;
                self.ball.row = c.landing_row();
            } else {
                self.ball = self.spawn(0, c.ball_speed);
            }
        }
        self.render();
        if terminated {
            self.is_reset = false;
        }
        Ok(Step {
            observation: &self.frame,
            reward,
            terminated,
            truncated: false,
            info: Info::default(),
        })
    }
}
