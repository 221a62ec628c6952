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

/// The `k`-th action of [`check_env`]'s fixed sequence: every discrete action in turn in a
/// scrambled order, or a point of a box that moves between its bounds.
fn nth_action(space: &ActionSpace, k: usize) -> RecordedAction {
    match space {
        ActionSpace::Discrete(n) => RecordedAction::Discrete((k * 7 + 3) % n.max(&1)),
        ActionSpace::Box { low, high } => RecordedAction::Continuous(
            low.iter()
                .zip(high)
                .enumerate()
                .map(|(j, (&l, &h))| l + (h - l) * (((k + j) * 5 % 11) as f32 / 10.0))
                .collect(),
        ),
    }
}

impl RecordedAction {
    fn as_action(&self) -> Action<'_> {
        match self {
            Self::Discrete(a) => Action::Discrete(*a),
            Self::Continuous(v) => Action::Continuous(v),
        }
    }
}

/// One step as [`check_env`] compares it.
type Outcome = (Vec<u8>, f32, bool, bool);

/// Steps `env` through `steps` actions of the fixed sequence from `from`, resetting with
/// `None` after each episode's end; what each step returned.
fn run_steps<E: Env>(env: &mut E, from: usize, steps: usize) -> Result<Vec<Outcome>, String> {
    let space = env.action_space().clone();
    let spec = env.observation_spec();
    let mut out = Vec::with_capacity(steps);
    for k in from..from + steps {
        let action = nth_action(&space, k);
        let step = env
            .step(action.as_action())
            .map_err(|e| format!("step {k} with {action:?} failed: {e}"))?;
        if !step.reward.is_finite() {
            return Err(format!("step {k} returned the reward {}", step.reward));
        }
        let done = step.done();
        let o = (
            step.observation.to_vec(),
            step.reward,
            step.terminated,
            step.truncated,
        );
        if o.0.len() != spec.len() {
            return Err(format!(
                "step {k} returned a frame of {} values, the observation spec {spec} has {}",
                o.0.len(),
                spec.len()
            ));
        }
        out.push(o);
        if done {
            env.reset(None)
                .map_err(|e| format!("the reset after step {k} failed: {e}"))?;
        }
    }
    Ok(out)
}

/// Checks an environment against the [`Env`] contract the trainers rely on, as a test of
/// one's own environment would: `make` builds a fresh environment each time it is called.
/// Returns what broke, in words.
///
/// - The observation spec and the action space are not empty.
/// - [`Env::step`] before the first reset is [`EnvError::NotReset`].
/// - Frames have the spec's length; rewards are finite.
/// - An action outside the space is an error, not a silent clamp (for discrete spaces).
/// - Determinism: two environments reset with the same seed and stepped with the same
///   `steps` actions (episodes restarted by `reset(None)`) return the same frames, rewards
///   and flags; a third with another seed is allowed to differ.
/// - When [`Env::save_state`] gives a state: a fresh environment that loads it continues
///   exactly as the saved one does (what exact resume needs).
///
/// ```
/// use gbac_envs::native::{Catch, CatchConfig};
/// use gbac_envs::testing::check_env;
///
/// check_env(|| Catch::new(CatchConfig::small()).unwrap(), 200).unwrap();
/// ```
///
/// # Errors
/// The first rule broken, with the step it broke at.
pub fn check_env<E: Env>(mut make: impl FnMut() -> E, steps: usize) -> Result<(), String> {
    let mut a = make();
    let spec = a.observation_spec();
    if spec.is_empty() {
        return Err(format!("the observation spec {spec} has no pixels"));
    }
    match a.action_space() {
        ActionSpace::Discrete(0) => return Err("the action space Discrete(0) is empty".into()),
        ActionSpace::Box { low, high } if low.is_empty() || low.len() != high.len() => {
            return Err(format!(
                "the action space's bounds have {} and {} components",
                low.len(),
                high.len()
            ));
        }
        _ => {}
    }
    let first = nth_action(a.action_space(), 0);
    match a.step(first.as_action()) {
        Err(EnvError::NotReset) => {}
        Err(e) => return Err(format!("step before reset should be NotReset, got: {e}")),
        Ok(_) => return Err("step before reset should be NotReset, but it stepped".into()),
    }
    let seed = 12_345;
    let frame = a
        .reset(Some(seed))
        .map_err(|e| format!("reset failed: {e}"))?
        .observation
        .to_vec();
    if frame.len() != spec.len() {
        return Err(format!(
            "reset returned a frame of {} values, the observation spec {spec} has {}",
            frame.len(),
            spec.len()
        ));
    }
    if let ActionSpace::Discrete(n) = *a.action_space() {
        let mut p = make();
        p.reset(Some(seed))
            .map_err(|e| format!("reset failed: {e}"))?;
        match p.step(Action::Discrete(n)) {
            Err(EnvError::InvalidAction { .. }) => {}
            Err(e) => {
                return Err(format!(
                    "action {n} of Discrete({n}) should be InvalidAction, got: {e}"
                ));
            }
            Ok(_) => return Err(format!("action {n} of Discrete({n}) was accepted")),
        }
    }
    let mut b = make();
    let frame_b = b
        .reset(Some(seed))
        .map_err(|e| format!("reset failed: {e}"))?
        .observation
        .to_vec();
    if frame != frame_b {
        return Err(format!(
            "two resets with seed {seed} gave different first frames"
        ));
    }
    let half = steps / 2;
    let (run_a, run_b) = (run_steps(&mut a, 0, half)?, run_steps(&mut b, 0, half)?);
    if let Some(k) = (0..half).find(|&k| run_a[k] != run_b[k]) {
        return Err(format!(
            "not deterministic: with seed {seed} and the same actions, step {k} differs ({:?} against {:?})",
            run_a[k], run_b[k]
        ));
    }
    if let Some(state) = a.save_state() {
        let mut c = make();
        c.reset(Some(seed + 1))
            .map_err(|e| format!("reset failed: {e}"))?;
        c.load_state(&state)
            .map_err(|e| format!("load_state of a saved state failed: {e}"))?;
        let rest = steps - half;
        let (run_a, run_c) = (
            run_steps(&mut a, half, rest)?,
            run_steps(&mut c, half, rest)?,
        );
        if let Some(k) = (0..rest).find(|&k| run_a[k] != run_c[k]) {
            return Err(format!(
                "a loaded state does not continue as the saved env: step {} after \
                 loading differs",
                half + k
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_scripted_env_passes_the_check() {
        check_env(|| ScriptedEnv::new(FrameShape::new(1, 3, 2), 5), 40).unwrap();
    }

    /// An env whose frames come from a clock-like counter shared by every instance.
    struct Leaky(ScriptedEnv, u8);

    impl Env for Leaky {
        fn observation_spec(&self) -> FrameShape {
            self.0.observation_spec()
        }
        fn action_space(&self) -> &ActionSpace {
            self.0.action_space()
        }
        fn reset(&mut self, seed: Option<u64>) -> Result<Reset<'_>, EnvError> {
            self.0.reset(seed)
        }
        fn step(&mut self, action: Action<'_>) -> Result<Step<'_>, EnvError> {
            self.1 = self.1.wrapping_add(1);
            let mut step = self.0.step(action)?;
            step.reward = f32::from(self.1);
            Ok(step)
        }
    }

    #[test]
    fn a_broken_env_is_named() {
        let spec = FrameShape::new(1, 2, 2);
        let mut calls = 0u8;
        let err = check_env(
            || {
                calls += 1;
                Leaky(ScriptedEnv::new(spec, 4), calls)
            },
            10,
        )
        .unwrap_err();
        assert!(err.contains("not deterministic"), "{err}");
    }
}
