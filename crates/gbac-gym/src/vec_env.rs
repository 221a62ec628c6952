//! Bridged games stepped together.

use std::ops::Range;
use std::sync::{Arc, Mutex, MutexGuard};

use gbac_envs::{
    ActionSpace, Actions, Env, EnvError, FrameShape, Parallelism, ThreadedVecEnv, VecEnv, VecStep,
    check_part,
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
/// Parts of the batch can step while the caller works ([`VecEnv::step_begin`] sends their
/// workers the actions and returns, [`VecEnv::step_end`] reads the replies): each worker
/// takes one request at a time, so [`VecEnv::steps_apart`] holds for parts that no worker
/// hosts envs of two of. The workers wait for requests blocked in a read, not spinning.
///
/// Dropping the batch stops its workers.
pub struct GymVecEnv {
    inner: ThreadedVecEnv<Box<dyn Env>>,
    workers: Vec<Arc<Mutex<Worker>>>,
    /// Per worker: the envs it hosts, as (env index, slot).
    hosted: Vec<Vec<(usize, u32)>>,
    is_reset: bool,
    /// Parts begun by [`VecEnv::step_begin`]: the envs, their actions, the workers hosting
    /// them (each busy until the part ends).
    in_flight: Vec<(Range<usize>, Actions, Vec<usize>)>,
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
            in_flight: Vec::new(),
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

    fn check(&self, part: &Range<usize>, actions: &Actions) -> Result<(), EnvError> {
        check_part(self.inner.num_envs(), part, actions)?;
        if !self.is_reset {
            return Err(EnvError::NotReset);
        }
        let space = self.inner.action_space();
        (0..part.len()).try_for_each(|i| check_action(space, actions.get(i)))?;
        Ok(())
    }

    /// Per worker hosting envs of `part`: the worker and its slots' actions (`actions`
    /// are the part's, index 0 env `part.start`).
    fn batches<'a>(
        &self,
        part: &Range<usize>,
        actions: &'a Actions,
    ) -> Vec<(usize, Vec<(u32, gbac_envs::Action<'a>)>)> {
        self.hosted
            .iter()
            .enumerate()
            .filter_map(|(w, hosted)| {
                let batch: Vec<_> = hosted
                    .iter()
                    .filter(|(i, _)| part.contains(i))
                    .map(|&(i, slot)| (slot, actions.get(i - part.start)))
                    .collect();
                (!batch.is_empty()).then_some((w, batch))
            })
            .collect()
    }

    /// After a failed step (or a reset): the replies of the parts still in flight are read
    /// (so that none is taken for the answer to a later request) and dropped, with every
    /// step run ahead; the batch must be reset.
    fn abandon(&mut self) {
        for (part, actions, _) in std::mem::take(&mut self.in_flight) {
            let _ = recv_batches(&self.workers, &self.batches(&part, &actions));
        }
        for worker in &self.workers {
            lock(worker).clear_pending();
        }
        self.is_reset = false;
    }
}

fn lock(worker: &Mutex<Worker>) -> MutexGuard<'_, Worker> {
    worker.lock().unwrap_or_else(|p| p.into_inner())
}

/// Per worker, the worker and its slots' actions ([`GymVecEnv::batches`]).
type Batches<'a> = [(usize, Vec<(u32, gbac_envs::Action<'a>)>)];

/// Sends each worker of `batches` its slots' actions. On a failure, the replies of the
/// workers already sent theirs are read (so that none is left in a pipe to be mistaken for
/// a later answer) and the error returned: after an error nothing is in flight.
fn send_batches(workers: &[Arc<Mutex<Worker>>], batches: &Batches<'_>) -> Result<(), EnvError> {
    for (k, (w, batch)) in batches.iter().enumerate() {
        if let Err(e) = lock(&workers[*w]).send_steps(batch) {
            let _ = recv_batches(workers, &batches[..k]);
            return Err(e);
        }
    }
    Ok(())
}

/// Reads the replies of every worker of `batches` (sent by [`send_batches`]), each one even
/// after another failed; the first error.
fn recv_batches(workers: &[Arc<Mutex<Worker>>], batches: &Batches<'_>) -> Result<(), EnvError> {
    let mut first_error = None;
    for (w, batch) in batches {
        if let Err(e) = lock(&workers[*w]).recv_steps(batch) {
            first_error.get_or_insert(e);
        }
    }
    first_error.map_or(Ok(()), Err)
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
        self.abandon();
        let frames = self.inner.reset(seed)?;
        self.is_reset = true;
        Ok(frames)
    }

    fn step(&mut self, actions: &Actions) -> Result<VecStep<'_>, EnvError> {
        let n = self.inner.num_envs();
        if let Some((part, ..)) = self.in_flight.first() {
            return Err(EnvError::Config(format!(
                "envs {part:?} were begun with step_begin: end them with step_end before a \
                 whole step"
            )));
        }
        self.check(&(0..n), actions)?;
        self.is_reset = false;
        let batches = self.batches(&(0..n), actions);
        let result = send_batches(&self.workers, &batches)
            .and_then(|()| recv_batches(&self.workers, &batches));
        if let Err(e) = result {
            self.abandon();
            return Err(e);
        }
        let step = self.inner.step(actions)?;
        self.is_reset = true;
        Ok(step)
    }

    fn steps_apart(&self, parts: &[Range<usize>]) -> bool {
        self.hosted.iter().all(|hosted| {
            parts
                .iter()
                .filter(|p| hosted.iter().any(|(i, _)| p.contains(i)))
                .count()
                <= 1
        })
    }

    fn step_begin(&mut self, part: Range<usize>, actions: &Actions) -> Result<(), EnvError> {
        self.check(&part, actions)?;
        let batches = self.batches(&part, actions);
        let workers: Vec<usize> = batches.iter().map(|(w, _)| *w).collect();
        if let Some((other, ..)) = self.in_flight.iter().find(|(other, _, busy)| {
            (other.start < part.end && part.start < other.end)
                || busy.iter().any(|w| workers.contains(w))
        }) {
            return Err(EnvError::Config(format!(
                "envs {part:?} share envs or a worker with envs {other:?}, begun and not yet \
                 ended: end that part first (steps_apart tells which parts can be in flight \
                 together)"
            )));
        }
        if let Err(e) = send_batches(&self.workers, &batches) {
            self.abandon();
            return Err(e);
        }
        self.in_flight.push((part, actions.clone(), workers));
        Ok(())
    }

    fn step_end(&mut self, part: Range<usize>) -> Result<VecStep<'_>, EnvError> {
        let Some(k) = self.in_flight.iter().position(|(p, ..)| *p == part) else {
            return Err(EnvError::Config(format!(
                "envs {part:?} were not begun: call step_begin for them first"
            )));
        };
        let (part, actions, _) = self.in_flight.swap_remove(k);
        if let Err(e) = recv_batches(&self.workers, &self.batches(&part, &actions)) {
            self.abandon();
            return Err(e);
        }
        // The wrappers take the steps run for them (ThreadedVecEnv steps at its begin).
        if let Err(e) = self.inner.step_begin(part.clone(), &actions) {
            self.abandon();
            return Err(e);
        }
        self.inner.step_end(part)
    }

    fn observations(&self) -> &[u8] {
        self.inner.observations()
    }

    /// Every game's state (gymnasium's Atari games by ALE's saved state; CarRacing and
    /// envpool's games by replay from their last seeded reset; `None` when a game could not
    /// be saved) with the Rust wrappers' and the current frames.
    fn save_state(&self) -> Option<Vec<u8>> {
        self.inner.save_state()
    }

    fn load_state(&mut self, state: &[u8]) -> Result<(), EnvError> {
        self.abandon();
        self.inner.load_state(state)?;
        self.is_reset = true;
        Ok(())
    }

    fn save_statistics(&self) -> Option<Vec<u8>> {
        self.inner.save_statistics()
    }

    fn load_statistics(&mut self, statistics: &[u8]) -> Result<(), EnvError> {
        // The statistics live in the Rust wrappers; the Python games are not touched.
        self.inner.load_statistics(statistics)
    }
}
