//! Bridged games stepped together.

use std::sync::{Arc, Mutex, MutexGuard};

use gbac_envs::{
    ActionSpace, Actions, Env, EnvError, FrameShape, Parallelism, ThreadedVecEnv, VecEnv, VecStep,
};

use crate::remote::check_action;
use crate::worker::Worker;

/// Bridged games behind [`VecEnv`], stepped in parallel across their worker processes.
///
/// Each step sends every worker one message with the actions of all the envs it hosts,
/// and only then reads the replies, so the workers run at the same time; each env's Rust
/// wrappers then take the step that was run for them. Resets (and the extra steps of fire
/// and life resets) go to their env's worker on their own. Semantics are
/// [`VecEnv`]'s: same-step autoreset, env `i` seeded `seed + i`.
///
/// Dropping the batch stops its workers.
pub struct GymVecEnv {
    inner: ThreadedVecEnv<Box<dyn Env>>,
    workers: Vec<Arc<Mutex<Worker>>>,
    /// Per worker: the envs it hosts, as (env index, slot).
    hosted: Vec<Vec<(usize, u32)>>,
    is_reset: bool,
}

impl std::fmt::Debug for GymVecEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GymVecEnv")
            .field("num_envs", &self.inner.num_envs())
            .field("workers", &self.workers.len())
            .finish_non_exhaustive()
    }
}

impl GymVecEnv {
    /// Envs `envs` (contiguous blocks per worker, in worker order) over `workers`.
    pub(crate) fn new(
        envs: Vec<Box<dyn Env>>,
        workers: Vec<Arc<Mutex<Worker>>>,
    ) -> Result<Self, EnvError> {
        let n = envs.len();
        let mut hosted = Vec::with_capacity(workers.len());
        let mut next = 0;
        for worker in &workers {
            let slots = lock(worker).slots.len();
            hosted.push((0..slots).map(|s| (next + s, s as u32)).collect());
            next += slots;
        }
        if next != n {
            return Err(EnvError::Backend(format!(
                "the workers host {next} games for {n} envs"
            )));
        }
        let inner = ThreadedVecEnv::new(envs)?.with_parallelism(Parallelism::Never);
        Ok(Self {
            inner,
            workers,
            hosted,
            is_reset: false,
        })
    }

    /// The worker processes' ids, worker by worker.
    pub fn worker_pids(&self) -> Vec<u32> {
        self.workers.iter().map(|w| lock(w).pid()).collect()
    }

    /// Number of worker processes.
    pub fn num_workers(&self) -> usize {
        self.workers.len()
    }

    /// The wrapped envs, for inspection.
    pub fn envs(&self) -> &[Box<dyn Env>] {
        self.inner.envs()
    }

    fn check(&self, actions: &Actions) -> Result<(), EnvError> {
        let n = self.inner.num_envs();
        if actions.len() != n {
            return Err(EnvError::ActionCount {
                got: actions.len(),
                expected: n,
            });
        }
        if !self.is_reset {
            return Err(EnvError::NotReset);
        }
        let space = self.inner.action_space();
        (0..n).try_for_each(|i| check_action(space, actions.get(i)))?;
        Ok(())
    }

    /// Runs every env's step in its worker, all workers at once. Every worker that was
    /// sent its message has its reply read, even after another worker failed, so that no
    /// reply is left in a pipe to be mistaken for the answer to a later request.
    fn run_ahead(&mut self, actions: &Actions) -> Result<(), EnvError> {
        let batches: Vec<Vec<(u32, gbac_envs::Action<'_>)>> = self
            .hosted
            .iter()
            .map(|hosted| {
                hosted
                    .iter()
                    .map(|&(i, slot)| (slot, actions.get(i)))
                    .collect()
            })
            .collect();
        let mut sent = vec![false; self.workers.len()];
        let mut first_error = None;
        for ((worker, batch), sent) in self.workers.iter().zip(&batches).zip(&mut sent) {
            match lock(worker).send_steps(batch) {
                Ok(()) => *sent = true,
                Err(e) => {
                    first_error.get_or_insert(e);
                }
            }
        }
        for ((worker, batch), sent) in self.workers.iter().zip(&batches).zip(&sent) {
            if *sent && let Err(e) = lock(worker).recv_steps(batch) {
                first_error.get_or_insert(e);
            }
        }
        first_error.map_or(Ok(()), Err)
    }
}

fn lock(worker: &Mutex<Worker>) -> MutexGuard<'_, Worker> {
    worker.lock().unwrap_or_else(|p| p.into_inner())
}

impl VecEnv for GymVecEnv {
    fn num_envs(&self) -> usize {
        self.inner.num_envs()
    }

    fn observation_spec(&self) -> FrameShape {
        self.inner.observation_spec()
    }

    fn action_space(&self) -> &ActionSpace {
        self.inner.action_space()
    }

    fn reset(&mut self, seed: u64) -> Result<&[u8], EnvError> {
        self.is_reset = false;
        for worker in &self.workers {
            lock(worker).clear_pending();
        }
        let frames = self.inner.reset(seed)?;
        self.is_reset = true;
        Ok(frames)
    }

    fn step(&mut self, actions: &Actions) -> Result<VecStep<'_>, EnvError> {
        self.check(actions)?;
        self.is_reset = false;
        if let Err(e) = self.run_ahead(actions) {
            for worker in &self.workers {
                lock(worker).clear_pending();
            }
            return Err(e);
        }
        let step = self.inner.step(actions)?;
        self.is_reset = true;
        Ok(step)
    }

    fn observations(&self) -> &[u8] {
        self.inner.observations()
    }

    /// Every game's state (gymnasium's Atari games can; CarRacing and envpool cannot, and
    /// then this is `None`) with the Rust wrappers' and the current frames.
    fn save_state(&self) -> Option<Vec<u8>> {
        self.inner.save_state()
    }

    fn load_state(&mut self, state: &[u8]) -> Result<(), EnvError> {
        for worker in &self.workers {
            lock(worker).clear_pending();
        }
        self.is_reset = false;
        self.inner.load_state(state)?;
        self.is_reset = true;
        Ok(())
    }
}
