//! A scripted environment for testing wrappers, vectorised stepping and trainers against
//! hand computations.

use crate::env::{Env, Info, Reset, Step};
use crate::error::EnvError;
use crate::space::{Action, ActionSpace, FrameShape};

/// An action as [`ScriptedEnv`] recorded it.
#[derive(Debug, Clone, PartialEq)]
pub enum RecordedAction {
    /// A discrete action.
    Discrete(usize),
    /// A continuous action.
    Continuous(Vec<f32>),
}

/// An environment whose frames, rewards and lives follow a fixed script, and which records
/// every call it gets.
///
/// - Frame at step `t` of episode `e` (step 0 is the reset): [`ScriptedEnv::frame_at`].
/// - Reward of step `t` (the `t`-th action, from 1): `rewards[(t - 1) % rewards.len()]`.
/// - Episodes terminate after `episode_len` steps, or when the lives run out.
/// - With lives `(start, every)`, a life is lost every `every` steps.
///
/// ```
/// use gbac_envs::testing::ScriptedEnv;
/// use gbac_envs::{Action, Env, FrameShape};
///
/// let mut env = ScriptedEnv::new(FrameShape::new(1, 2, 2), 3).with_rewards(vec![1.0, -2.0]);
/// env.reset(Some(5)).unwrap();
/// assert_eq!(env.step(Action::Discrete(0)).unwrap().reward, 1.0);
/// assert_eq!(env.step(Action::Discrete(1)).unwrap().reward, -2.0);
/// assert!(env.step(Action::Discrete(0)).unwrap().terminated);
/// assert_eq!(env.seeds, vec![Some(5)]);
/// ```
#[derive(Debug, Clone)]
pub struct ScriptedEnv {
    spec: FrameShape,
    space: ActionSpace,
    meanings: Vec<String>,
    episode_len: u64,
    rewards: Vec<f32>,
    lives: Option<(u32, u64)>,
    frame: Vec<u8>,
    episode: u64,
    t: u64,
    /// Seeds of every reset, in order.
    pub seeds: Vec<Option<u64>>,
    /// Every action stepped, in order.
    pub actions: Vec<RecordedAction>,
}

impl ScriptedEnv {
    /// A scripted env of `spec` frames, `Discrete(4)` actions, episodes of `episode_len`
    /// steps and a reward of 1 per step.
    pub fn new(spec: FrameShape, episode_len: u64) -> Self {
        Self {
            spec,
            space: ActionSpace::Discrete(4),
            meanings: Vec::new(),
            episode_len,
            rewards: vec![1.0],
            lives: None,
            frame: vec![0; spec.len()],
            episode: 0,
            t: 0,
            seeds: Vec::new(),
            actions: Vec::new(),
        }
    }

    /// The same env with rewards cycling through `rewards`.
    pub fn with_rewards(mut self, rewards: Vec<f32>) -> Self {
        assert!(!rewards.is_empty(), "at least one reward");
        self.rewards = rewards;
        self
    }

    /// The same env with `start` lives, one lost every `every` steps.
    pub fn with_lives(mut self, start: u32, every: u64) -> Self {
        assert!(every > 0, "lives are lost every at least 1 step");
        self.lives = Some((start, every));
        self
    }

    /// The same env with another action space.
    pub fn with_action_space(mut self, space: ActionSpace) -> Self {
        self.space = space;
        self
    }

    /// The same env with named actions.
    pub fn with_action_meanings(mut self, meanings: &[&str]) -> Self {
        self.meanings = meanings.iter().map(|m| m.to_string()).collect();
        self
    }

    /// Value of pixel `i` of the frame at step `t` of episode `e` (episodes count from 1 at
    /// the first reset): `(31 e + 7 t + i) mod 251`.
    pub fn frame_at(episode: u64, t: u64, i: usize) -> u8 {
        ((31 * episode + 7 * t + i as u64) % 251) as u8
    }

    /// Steps taken in the current episode.
    pub fn t(&self) -> u64 {
        self.t
    }

    /// Episodes started (resets).
    pub fn episodes(&self) -> u64 {
        self.episode
    }

    fn current_lives(&self) -> Option<u32> {
        self.lives
            .map(|(start, every)| start.saturating_sub((self.t / every) as u32))
    }

    fn render(&mut self) {
        for (i, p) in self.frame.iter_mut().enumerate() {
            *p = Self::frame_at(self.episode, self.t, i);
        }
    }
}

impl Env for ScriptedEnv {
    fn observation_spec(&self) -> FrameShape {
        self.spec
    }

    fn action_space(&self) -> &ActionSpace {
        &self.space
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<Reset<'_>, EnvError> {
        self.seeds.push(seed);
        self.episode += 1;
        self.t = 0;
        self.render();
        Ok(Reset {
            observation: &self.frame,
            info: Info::with_lives(self.current_lives()),
        })
    }

    fn step(&mut self, action: Action<'_>) -> Result<Step<'_>, EnvError> {
        if self.episode == 0 {
            return Err(EnvError::NotReset);
        }
        self.space.check(action)?;
        self.actions.push(match action {
            Action::Discrete(a) => RecordedAction::Discrete(a),
            Action::Continuous(a) => RecordedAction::Continuous(a.to_vec()),
        });
        self.t += 1;
        let reward = self.rewards[((self.t - 1) % self.rewards.len() as u64) as usize];
        let lives = self.current_lives();
        let terminated = self.t >= self.episode_len || lives == Some(0);
        self.render();
        Ok(Step {
            observation: &self.frame,
            reward,
            terminated,
            truncated: false,
            info: Info::with_lives(lives),
        })
    }

    fn lives(&self) -> Option<u32> {
        self.current_lives()
    }

    fn action_meanings(&self) -> Vec<String> {
        self.meanings.clone()
    }
}
