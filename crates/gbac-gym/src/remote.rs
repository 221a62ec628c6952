//! The Python half of one game as an [`Env`].

use std::sync::{Arc, Mutex, MutexGuard};

use gbac_envs::{Action, ActionSpace, Env, EnvError, FrameShape, Info, Reset, Step};

use crate::wire::GameSpec;
use crate::worker::Worker;

/// The part of a game that runs in a Python worker, as an [`Env`]: for Atari the raw
/// emulator with whole-game episode statistics, no-op resets and max-and-skip; for
/// CarRacing the Box2D game with action clipping and max-and-skip. Frames are RGB
/// `[3, H, W]`.
///
/// [`GymConfig::build_env`](crate::GymConfig::build_env) puts gbac's Rust wrappers on top;
/// [`GymConfig::build_game`](crate::GymConfig::build_game) gives this alone.
///
/// Continuous actions are clipped into the space by the worker (NaN to 0 first), so any
/// finite or NaN vector of the right length can be stepped.
pub struct RemoteEnv {
    worker: Arc<Mutex<Worker>>,
    slot: u32,
    spec: FrameShape,
    space: ActionSpace,
    meanings: Vec<String>,
    frame: Vec<u8>,
    lives: Option<u32>,
    is_reset: bool,
    savable: bool,
}

impl std::fmt::Debug for RemoteEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RemoteEnv")
            .field("slot", &self.slot)
            .field("spec", &self.spec)
            .field("space", &self.space)
            .finish_non_exhaustive()
    }
}

impl RemoteEnv {
    /// The game's saved state (as [`Env::save_state`]), with a failure to save it (a dead or
    /// stuck worker, a Python error) as an error instead of `None`; `Ok(None)` for a game
    /// the worker cannot save.
    ///
    /// # Errors
    /// The worker's failure, naming it.
    pub fn try_save_state(&self) -> Result<Option<Vec<u8>>, EnvError> {
        if !self.savable {
            return Ok(None);
        }
        let python = self.lock().save(self.slot)?;
        let mut state = Vec::with_capacity(python.len() + 9);
        state.push(u8::from(self.is_reset));
        state.extend_from_slice(&self.lives.map_or(-1, i64::from).to_le_bytes());
        state.extend_from_slice(&python);
        Ok(Some(state))
    }

    pub(crate) fn new(worker: Arc<Mutex<Worker>>, spec: &GameSpec) -> Result<Self, EnvError> {
        let obs = spec.observation_spec()?;
        Ok(Self {
            worker,
            slot: spec.slot,
            spec: obs,
            space: spec.action_space()?,
            meanings: spec.meanings.clone(),
            frame: vec![0; obs.len()],
            lives: None,
            is_reset: false,
            savable: spec.savable,
        })
    }

    /// The last frame the game returned, `[C, H, W]`.
    pub fn frame(&self) -> &[u8] {
        &self.frame
    }

    /// The worker's process id (for diagnostics).
    pub fn worker_pid(&self) -> u32 {
        self.lock().pid()
    }

    fn lock(&self) -> MutexGuard<'_, Worker> {
        self.worker.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// Checks an action for a bridged game: discrete ones against the space; continuous ones
/// only for their length, since the worker clips them into the box (NaN to 0 first).
pub(crate) fn check_action(space: &ActionSpace, action: Action<'_>) -> Result<(), EnvError> {
    match (space, action) {
        (ActionSpace::Box { low, .. }, Action::Continuous(a)) if a.len() == low.len() => Ok(()),
        _ => Ok(space.check(action)?),
    }
}

impl Env for RemoteEnv {
    fn observation_spec(&self) -> FrameShape {
        self.spec
    }

    fn action_space(&self) -> &ActionSpace {
        &self.space
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<Reset<'_>, EnvError> {
        self.is_reset = false;
        let lives = {
            let mut worker = self.worker.lock().unwrap_or_else(|p| p.into_inner());
            worker.reset_now(self.slot, seed, &mut self.frame)?
        };
        self.lives = lives;
        self.is_reset = true;
        Ok(Reset {
            observation: &self.frame,
            info: Info::with_lives(lives),
        })
    }

    fn step(&mut self, action: Action<'_>) -> Result<Step<'_>, EnvError> {
        if !self.is_reset {
            return Err(EnvError::NotReset);
        }
        check_action(&self.space, action)?;
        let record = {
            let mut worker = self.worker.lock().unwrap_or_else(|p| p.into_inner());
            match worker.take_pending(self.slot) {
                Some(pending) => {
                    if !pending.action.matches(action) {
                        return Err(EnvError::Backend(format!(
                            "the step run ahead for this env was for {:?}, the env was stepped \
                             with {action:?}: a wrapper between the batch and the game changed \
                             the action",
                            pending.action
                        )));
                    }
                    let old = std::mem::replace(&mut self.frame, pending.frame);
                    worker.recycle(old);
                    pending.record
                }
                None => worker.step_now(self.slot, action, &mut self.frame)?,
            }
        };
        self.lives = record.lives;
        if record.terminated || record.truncated {
            self.is_reset = false;
        }
        let mut info = Info::with_lives(record.lives);
        info.episode = record.episode;
        Ok(Step {
            observation: &self.frame,
            reward: record.reward,
            terminated: record.terminated,
            truncated: record.truncated,
            info,
        })
    }

    fn lives(&self) -> Option<u32> {
        self.lives
    }

    fn action_meanings(&self) -> Vec<String> {
        self.meanings.clone()
    }

    /// gymnasium's Atari games: the emulator with its RNG, the no-op generator and the
    /// episode counters (ALE's `cloneState`); CarRacing (Box2D, on gymnasium or envpool) and
    /// envpool's Atari games: the seed of their last seeded reset, the stream the next seeds
    /// come from and the actions of every episode since, which a load plays again and
    /// checks against a hash of the last frame. A
    /// failure while saving ([`RemoteEnv::try_save_state`]) is printed and gives `None`: the
    /// checkpoint then holds no env state and its resume restarts the games, and says so.
    fn save_state(&self) -> Option<Vec<u8>> {
        match self.try_save_state() {
            Ok(state) => state,
            Err(e) => {
                eprintln!(
                    "warning: could not save the state of env {} ({e}); this checkpoint's games \
                     restart on resume, which is then not exact",
                    self.slot
                );
                None
            }
        }
    }

    fn load_state(&mut self, state: &[u8]) -> Result<(), EnvError> {
        if !self.savable {
            return Err(EnvError::State(
                "this game's state cannot be restored".into(),
            ));
        }
        if state.len() < 9 {
            return Err(EnvError::State(format!(
                "a bridged game's state has at least 9 bytes, got {}",
                state.len()
            )));
        }
        let lives = i64::from_le_bytes(state[1..9].try_into().expect("8 bytes"));
        self.lock().load(self.slot, &state[9..])?;
        self.is_reset = state[0] != 0;
        self.lives = u32::try_from(lives).ok();
        Ok(())
    }
}
