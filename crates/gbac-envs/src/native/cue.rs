//! Cue: a small symbol in a fixed corner says which action pays; look there or guess.

use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};

use super::fill_rect;
use crate::env::{Env, Info, Reset, Step};
use crate::error::EnvError;
use crate::space::{Action, ActionSpace, FrameShape};

/// Pixel value of a lit block of the cue.
const LIT: u8 = 255;
/// Pixel value of a lit block of a decoy: visible, and told apart from the cue.
const DIM: u8 = 96;

/// The symbols: which 2 of the cue's 2x2 blocks (top-left, top-right, bottom-left,
/// bottom-right) are lit for each action. Every symbol lights the same area, so the cue's
/// mean brightness says nothing; each block of the first three tells some of them apart, so
/// a glimpse that sees part of the cue knows part of the answer.
const SYMBOLS: [[bool; 4]; 6] = [
    [true, true, false, false], // top bar
    [false, false, true, true], // bottom bar
    [true, false, true, false], // left bar
    [false, true, false, true], // right bar
    [true, false, false, true], // diagonal
    [false, true, true, false], // anti-diagonal
];

/// The shape and rules of a [`Cue`] task.
///
/// ```
/// use gbac_envs::native::CueConfig;
///
/// let config = CueConfig::default();
/// assert_eq!((config.height, config.width, config.num_actions), (32, 32, 3));
/// // A glimpse that sees the cue on every step but the first (glimpsed at the centre):
/// assert!((config.optimal_return() - (7.0 + 1.0 / 3.0)).abs() < 1e-12);
/// assert!((config.chance_return() - 8.0 / 3.0).abs() < 1e-12);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CueConfig {
    /// Frame height.
    pub height: usize,
    /// Frame width.
    pub width: usize,
    /// Side of the square cue (even: 2x2 blocks of `cue_size / 2` pixels), in the frame's
    /// bottom-right corner.
    pub cue_size: usize,
    /// Actions, one symbol each (2 to 6).
    pub num_actions: usize,
    /// Steps per episode; the episode terminates after the last.
    pub steps: u64,
    /// Decoy symbols drawn at random places away from the corner each step, dimmer than the
    /// cue; they say nothing.
    pub decoys: usize,
}

impl Default for CueConfig {
    /// 32x32 frames, a 4x4 cue, 3 actions, 8 steps per episode, 4 decoys. A glimpse of 2
    /// patches of 8 (8x8 and 16x16 pixels) at the centre does not see the cue; one at
    /// `[1, 1]` does.
    fn default() -> Self {
        Self {
            height: 32,
            width: 32,
            cue_size: 8,
            num_actions: 3,
            steps: 8,
            decoys: 4,
        }
    }
}

impl CueConfig {
    /// The cue's box `[row, col, height, width]`: the frame's bottom-right corner.
    pub fn cue_box(&self) -> [usize; 4] {
        [
            self.height - self.cue_size,
            self.width - self.cue_size,
            self.cue_size,
            self.cue_size,
        ]
    }

    /// Expected return of a policy that never sees the cue: `steps / num_actions`.
    pub fn chance_return(&self) -> f64 {
        self.steps as f64 / self.num_actions as f64
    }

    /// Expected return of a glimpse agent that looks at the cue on every step but the
    /// first, whose frame is glimpsed at the centre: `steps - 1 + 1 / num_actions`.
    pub fn optimal_return(&self) -> f64 {
        (self.steps - 1) as f64 + 1.0 / self.num_actions as f64
    }

    fn validate(&self) -> Result<(), EnvError> {
        if self.cue_size < 2 || !self.cue_size.is_multiple_of(2) {
            return Err(EnvError::Config(format!(
                "Cue's cue_size must be even and at least 2 (2x2 blocks), got {}",
                self.cue_size
            )));
        }
        if 4 * self.cue_size > self.height.min(self.width) {
            return Err(EnvError::Config(format!(
                "Cue's frame {}x{} is too small for a cue of {}: each side must be at least 4 cues",
                self.height, self.width, self.cue_size
            )));
        }
        if !(2..=SYMBOLS.len()).contains(&self.num_actions) {
            return Err(EnvError::Config(format!(
                "Cue's num_actions must be 2 to {}, got {}",
                SYMBOLS.len(),
                self.num_actions
            )));
        }
        if self.steps == 0 {
            return Err(EnvError::Config("Cue needs steps of at least 1".into()));
        }
        Ok(())
    }
}

/// Cue: each step the frame shows a bright symbol in its bottom-right corner, a bar (top,
/// bottom or left for the default three actions) of 2 of its 2x2 blocks, and `decoys` dim
/// symbols elsewhere; the action equal to the corner symbol's index scores +1, any other 0.
/// A new frame (new symbol, new decoys) follows every step; an episode is
/// [`CueConfig::steps`] steps. One gray channel.
///
/// It isolates the location policy's credit: nothing but the corner says which action pays,
/// a glimpse from the centre does not cover it, and random glimpses cover it only by luck,
/// so beating chance takes learning where to look. With the default configuration and a
/// glimpse of 2 patches of 8: chance 2.67 per episode, a glimpse agent that always looks at
/// the corner 7.33 ([`CueConfig::optimal_return`]), a player who sees the whole frame 8.
///
/// ```
/// use gbac_envs::native::{Cue, CueConfig};
/// use gbac_envs::{Action, Env};
///
/// let mut env = Cue::new(CueConfig::default()).unwrap();
/// env.reset(Some(1)).unwrap();
/// let mut score = 0.0;
/// loop {
///     let step = env.step(Action::Discrete(env.oracle_action())).unwrap();
///     score += step.reward;
///     if step.done() {
///         break;
///     }
/// }
/// assert_eq!(score, 8.0);
/// ```
#[derive(Debug)]
pub struct Cue {
    config: CueConfig,
    space: ActionSpace,
    rng: Xoshiro256PlusPlus,
    symbol: usize,
    decoys: Vec<(usize, [usize; 2])>,
    step: u64,
    frame: Vec<u8>,
    is_reset: bool,
}

impl Cue {
    /// A Cue task.
    ///
    /// # Errors
    /// [`EnvError::Config`] for an odd or too large cue, or a number of actions outside 2 to 6.
    pub fn new(config: CueConfig) -> Result<Self, EnvError> {
        config.validate()?;
        Ok(Self {
            config,
            space: ActionSpace::Discrete(config.num_actions),
            rng: Xoshiro256PlusPlus::seed_from_u64(0),
            symbol: 0,
            decoys: Vec::with_capacity(config.decoys),
            step: 0,
            frame: vec![0; config.height * config.width],
            is_reset: false,
        })
    }

    /// The task's configuration.
    pub fn config(&self) -> &CueConfig {
        &self.config
    }

    /// The action the current frame's cue names: the one that pays.
    pub fn oracle_action(&self) -> usize {
        self.symbol
    }

    /// Draw a new frame: a new corner symbol and new decoys away from the corner (outside
    /// the cue's box grown by one cue on its inner sides).
    fn draw(&mut self) {
        let c = self.config;
        let s = c.cue_size;
        self.symbol = self.rng.random_range(0..c.num_actions);
        self.decoys.clear();
        for _ in 0..c.decoys {
            let symbol = self.rng.random_range(0..c.num_actions);
            let (row, col) = loop {
                let row = self.rng.random_range(0..=c.height - s);
                let col = self.rng.random_range(0..=c.width - s);
                if row + s <= c.height - 2 * s || col + s <= c.width - 2 * s {
                    break (row, col);
                }
            };
            self.decoys.push((symbol, [row, col]));
        }
        self.frame.fill(0);
        let corner = [c.height - s, c.width - s];
        let half = s / 2;
        for (symbol, at, value) in self
            .decoys
            .iter()
            .map(|&(symbol, at)| (symbol, at, DIM))
            .chain(std::iter::once((self.symbol, corner, LIT)))
        {
            for (block, &lit) in SYMBOLS[symbol].iter().enumerate() {
                if lit {
                    let at = [at[0] + (block / 2) * half, at[1] + (block % 2) * half];
                    fill_rect(&mut self.frame, c.width, at, [half, half], value);
                }
            }
        }
    }
}

impl Env for Cue {
    fn save_state(&self) -> Option<Vec<u8>> {
        crate::state::encode(&(
            &self.rng,
            self.symbol,
            &self.decoys,
            self.step,
            &self.frame,
            self.is_reset,
        ))
    }

    fn load_state(&mut self, state: &[u8]) -> Result<(), EnvError> {
        type Saved = (
            Xoshiro256PlusPlus,
            usize,
            Vec<(usize, [usize; 2])>,
            u64,
            Vec<u8>,
            bool,
        );
        let (rng, symbol, decoys, step, frame, is_reset): Saved =
            crate::state::decode(state, "Cue")?;
        if frame.len() != self.config.height * self.config.width
            || decoys.len() != self.config.decoys
            || symbol >= self.config.num_actions
        {
            return Err(EnvError::State(
                "the saved Cue has another configuration".into(),
            ));
        }
        (self.rng, self.symbol, self.decoys, self.step) = (rng, symbol, decoys, step);
        (self.frame, self.is_reset) = (frame, is_reset);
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
        self.step = 0;
        self.draw();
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
        let reward = if action == Action::Discrete(self.symbol) {
            1.0
        } else {
            0.0
        };
        self.step += 1;
        let terminated = self.step == self.config.steps;
        if terminated {
            self.is_reset = false;
        } else {
            self.draw();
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
