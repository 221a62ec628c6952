//! Vectorised stepping: N environments stepped together into one contiguous buffer.

use std::ops::Range;
use std::time::{Duration, Instant};

use rayon::prelude::*;

use crate::env::{Env, Info};
use crate::error::EnvError;
use crate::space::{Action, ActionSpace, Actions, FrameShape};

/// What [`VecEnv::step`] returns: one entry per environment, observations in one
/// contiguous `[N, C, H, W]` buffer.
///
/// Same-step autoreset: when environment `i` ends an episode (`terminated[i] ||
/// truncated[i]`), `observations` already holds the first frame of its next episode and
/// [`VecStep::final_observation`] the last frame of the one that ended (what a truncated
/// episode's value is bootstrapped from).
#[derive(Debug, Clone, Copy)]
pub struct VecStep<'a> {
    /// Frames after the step (after autoreset), `[N, C, H, W]`.
    pub observations: &'a [u8],
    /// Rewards, one per environment.
    pub rewards: &'a [f32],
    /// Terminal flags.
    pub terminated: &'a [bool],
    /// Truncation flags.
    pub truncated: &'a [bool],
    /// Infos of the steps (finished-episode statistics among them).
    pub infos: &'a [Info],
    final_observations: &'a [u8],
    has_final: &'a [bool],
    frame_len: usize,
}

impl<'a> VecStep<'a> {
    /// The last frame of the episode environment `i` just ended, if it ended one.
    pub fn final_observation(&self, i: usize) -> Option<&'a [u8]> {
        self.has_final[i]
            .then(|| &self.final_observations[i * self.frame_len..(i + 1) * self.frame_len])
    }

    /// Whether environment `i` ended an episode on this step.
    pub fn done(&self, i: usize) -> bool {
        self.terminated[i] || self.truncated[i]
    }

    /// Number of environments.
    pub fn num_envs(&self) -> usize {
        self.rewards.len()
    }

    /// The same step of the environments `part` alone (index 0 is environment
    /// `part.start`).
    ///
    /// # Panics
    /// If `part` is not inside the batch.
    ///
    /// ```
    /// use gbac_envs::native::{Catch, CatchConfig};
    /// use gbac_envs::{Actions, ThreadedVecEnv, VecEnv};
    ///
    /// # fn main() -> Result<(), gbac_envs::EnvError> {
    /// let envs = (0..4).map(|_| Catch::new(CatchConfig::default())).collect::<Result<_, _>>()?;
    /// let mut envs = ThreadedVecEnv::new(envs)?;
    /// envs.reset(7)?;
    /// let step = envs.step(&Actions::Discrete(vec![0, 1, 2, 1]))?;
    /// let part = step.part(2..4);
    /// assert_eq!(part.num_envs(), 2);
    /// assert_eq!(part.observations, &step.observations[2 * 210 * 160..]);
    /// # Ok(())
    /// # }
    /// ```
    pub fn part(&self, part: Range<usize>) -> VecStep<'a> {
        let frames = part.start * self.frame_len..part.end * self.frame_len;
        VecStep {
            observations: &self.observations[frames.clone()],
            rewards: &self.rewards[part.clone()],
            terminated: &self.terminated[part.clone()],
            truncated: &self.truncated[part.clone()],
            infos: &self.infos[part.clone()],
            final_observations: &self.final_observations[frames],
            has_final: &self.has_final[part],
            frame_len: self.frame_len,
        }
    }
}

/// Checks that `part` lies in a batch of `num_envs` environments and that `actions` has one
/// action per environment of it: what every [`VecEnv::step_begin`] checks first.
///
/// # Errors
/// [`EnvError::Config`] for a part outside the batch, [`EnvError::ActionCount`] for the
/// wrong number of actions.
///
/// ```
/// use gbac_envs::{Actions, EnvError, check_part};
///
/// assert!(check_part(4, &(2..4), &Actions::Discrete(vec![0, 1])).is_ok());
/// assert!(matches!(
///     check_part(4, &(2..4), &Actions::Discrete(vec![0])),
///     Err(EnvError::ActionCount { got: 1, expected: 2 })
/// ));
/// assert!(check_part(4, &(3..6), &Actions::Discrete(vec![0; 3])).is_err());
/// ```
pub fn check_part(num_envs: usize, part: &Range<usize>, actions: &Actions) -> Result<(), EnvError> {
    if part.start > part.end || part.end > num_envs {
        return Err(EnvError::Config(format!(
            "envs {part:?} are not a part of this batch of {num_envs}"
        )));
    }
    if actions.len() != part.len() {
        return Err(EnvError::ActionCount {
            got: actions.len(),
            expected: part.len(),
        });
    }
    Ok(())
}

/// A batch of environments stepped together.
///
/// Environment `i` is seeded with `seed + i` (gymnasium's convention) by
/// [`VecEnv::reset`]; a run is deterministic given the seed and the actions.
pub trait VecEnv {
    /// Number of environments, `N`.
    fn num_envs(&self) -> usize;

    /// Shape of one environment's observation.
    fn observation_spec(&self) -> FrameShape;

    /// The action space every environment shares.
    fn action_space(&self) -> &ActionSpace;

    /// Resets every environment, environment `i` with seed `seed + i`, and returns the
    /// first frames, `[N, C, H, W]`.
    ///
    /// # Errors
    /// The first error of any environment.
    fn reset(&mut self, seed: u64) -> Result<&[u8], EnvError>;

    /// Steps every environment with its action, resetting those whose episode ends.
    ///
    /// # Errors
    /// [`EnvError::ActionCount`] for a batch of the wrong size, [`EnvError::NotReset`]
    /// before the first reset, and the first error of any environment; after an error
    /// the batch must be reset.
    fn step(&mut self, actions: &Actions) -> Result<VecStep<'_>, EnvError>;

    /// The current frames, `[N, C, H, W]`.
    fn observations(&self) -> &[u8];

    /// Whether [`step_begin`](VecEnv::step_begin) of each of `parts` (disjoint ranges of
    /// environments) returns before their step is done, so that the caller can work while
    /// they step: true for batches whose environments step elsewhere (the Python bridge's
    /// worker processes, when no worker hosts environments of two parts). `false` (the
    /// default) for batches that step on the calling thread; their
    /// [`step_begin`](VecEnv::step_begin) may still work, stepping at once.
    ///
    /// Stepping in parts never changes what the environments do: each one's trajectory
    /// depends only on its own actions.
    fn steps_apart(&self, parts: &[Range<usize>]) -> bool {
        let _ = parts;
        false
    }

    /// Starts the step of the environments `part` with `actions` (one per environment of
    /// the part), to be finished by [`step_end`](VecEnv::step_end) of the same part; other
    /// parts may be begun and ended meanwhile. Same-step autoreset as
    /// [`step`](VecEnv::step).
    ///
    /// # Errors
    /// The default: [`EnvError::Config`], this batch steps only as a whole. Otherwise
    /// [`step`](VecEnv::step)'s errors, a part outside the batch, and a part begun
    /// twice or overlapping one in flight.
    fn step_begin(&mut self, part: Range<usize>, actions: &Actions) -> Result<(), EnvError> {
        let _ = (part, actions);
        Err(EnvError::Config(
            "this VecEnv steps all its envs at once: call step".into(),
        ))
    }

    /// Waits for the step [`step_begin`](VecEnv::step_begin) started for `part` and
    /// returns it, a [`VecStep`] of the part's environments (index 0 is environment
    /// `part.start`); [`observations`](VecEnv::observations) then shows the part's new
    /// frames.
    ///
    /// # Errors
    /// The step's errors (after which the batch must be reset), and a part that was not
    /// begun.
    fn step_end(&mut self, part: Range<usize>) -> Result<VecStep<'_>, EnvError> {
        let _ = part;
        Err(EnvError::Config(
            "this VecEnv steps all its envs at once: call step".into(),
        ))
    }

    /// Every environment's state and the current frames as bytes, so a checkpoint can
    /// resume the batch exactly; `None` (the default) when some environment cannot be saved.
    fn save_state(&self) -> Option<Vec<u8>> {
        None
    }

    /// Restore a state taken by [`VecEnv::save_state`] from a batch built the same way.
    ///
    /// # Errors
    /// [`EnvError::State`] when the batch cannot restore states or the bytes do not fit it.
    fn load_state(&mut self, state: &[u8]) -> Result<(), EnvError> {
        let _ = state;
        Err(EnvError::State(
            "this VecEnv cannot restore a saved state".into(),
        ))
    }

    /// Every environment's [`Env::save_statistics`] as bytes: what a checkpoint keeps where
    /// the games themselves cannot be saved, so a resumed run's reseeded games keep their
    /// wrappers' running statistics. `None` (the default) when no environment keeps any.
    fn save_statistics(&self) -> Option<Vec<u8>> {
        None
    }

    /// Restore statistics taken by [`VecEnv::save_statistics`] from a batch built the same
    /// way; the games are left as they are.
    ///
    /// # Errors
    /// [`EnvError::State`] when the bytes do not fit the batch (the default refuses any).
    fn load_statistics(&mut self, statistics: &[u8]) -> Result<(), EnvError> {
        let _ = statistics;
        Err(EnvError::State(
            "this VecEnv keeps no statistics to restore".into(),
        ))
    }
}

/// Per-environment results of one step, filled in parallel.
#[derive(Debug, Clone, Copy, Default)]
struct Slot {
    reward: f32,
    terminated: bool,
    truncated: bool,
    info: Info,
    has_final: bool,
    /// Time the env took, autoreset included.
    work: Duration,
}

/// When [`ThreadedVecEnv`] spreads a step over rayon's threads.
///
/// Waking another core costs tens of microseconds here, more than a native task's whole
/// step (about 0.2 us for [`Catch`](crate::native::Catch)), so stepping in parallel only
/// pays for environments that do real work per step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Parallelism {
    /// In parallel when the previous step's environments took at least 200 us together,
    /// measured as the batch runs; on the calling thread otherwise. The default.
    #[default]
    Auto,
    /// Always on rayon's thread pool (for a batch of more than one).
    Always,
    /// Always on the calling thread.
    Never,
}

/// The total environment time above which [`Parallelism::Auto`] steps in parallel.
const PARALLEL_MIN_WORK: Duration = Duration::from_micros(200);

/// Steps environment `i` with its action, autoresetting it at the end of an episode.
fn step_slot<E: Env>(
    env: &mut E,
    action: Action<'_>,
    obs: &mut [u8],
    last: &mut [u8],
    slot: &mut Slot,
) -> Result<(), EnvError> {
    let start = Instant::now();
    let step = env.step(action)?;
    *slot = Slot {
        reward: step.reward,
        terminated: step.terminated,
        truncated: step.truncated,
        info: step.info,
        has_final: step.done(),
        work: Duration::ZERO,
    };
    if step.done() {
        last.copy_from_slice(step.observation);
        let reset = env.reset(None)?;
        obs.copy_from_slice(reset.observation);
    } else {
        obs.copy_from_slice(step.observation);
    }
    slot.work = start.elapsed();
    Ok(())
}

/// A [`VecEnv`] over any [`Env`], stepping the environments in parallel on rayon's thread
/// pool when that pays (see [`Parallelism`]). Results do not depend on the threads.
///
/// ```
/// use gbac_envs::native::{Catch, CatchConfig};
/// use gbac_envs::{Actions, ThreadedVecEnv, VecEnv};
///
/// # fn main() -> Result<(), gbac_envs::EnvError> {
/// let envs = (0..4).map(|_| Catch::new(CatchConfig::default())).collect::<Result<_, _>>()?;
/// let mut envs = ThreadedVecEnv::new(envs)?;
/// let first = envs.reset(7)?;
/// assert_eq!(first.len(), 4 * 210 * 160);
/// let step = envs.step(&Actions::Discrete(vec![0, 1, 2, 1]))?;
/// assert_eq!(step.rewards.len(), 4);
/// # Ok(())
/// # }
/// ```
#[derive(Debug)]
pub struct ThreadedVecEnv<E> {
    envs: Vec<E>,
    spec: FrameShape,
    space: ActionSpace,
    observations: Vec<u8>,
    final_observations: Vec<u8>,
    slots: Vec<Slot>,
    rewards: Vec<f32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    infos: Vec<Info>,
    has_final: Vec<bool>,
    is_reset: bool,
    parallelism: Parallelism,
    /// Environment time of the last step, summed over the batch.
    last_work: Duration,
    /// Parts stepped by [`VecEnv::step_begin`] whose [`VecEnv::step_end`] is to come.
    begun: Vec<Range<usize>>,
}

impl<E: Env> ThreadedVecEnv<E> {
    /// Batches `envs`, which must share one observation spec and action space.
    ///
    /// # Errors
    /// [`EnvError::Config`] for an empty batch or environments that differ.
    pub fn new(envs: Vec<E>) -> Result<Self, EnvError> {
        let first = envs
            .first()
            .ok_or_else(|| EnvError::Config("a vectorised env needs at least one env".into()))?;
        let spec = first.observation_spec();
        let space = first.action_space().clone();
        for (i, env) in envs.iter().enumerate() {
            if env.observation_spec() != spec || env.action_space() != &space {
                return Err(EnvError::Config(format!(
                    "env {i} observes {} with actions {}, env 0 {spec} with {space}: \
                     batch only identical envs",
                    env.observation_spec(),
                    env.action_space()
                )));
            }
        }
        let n = envs.len();
        Ok(Self {
            envs,
            spec,
            space,
            observations: vec![0; n * spec.len()],
            final_observations: vec![0; n * spec.len()],
            slots: vec![Slot::default(); n],
            rewards: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            infos: vec![Info::default(); n],
            has_final: vec![false; n],
            is_reset: false,
            parallelism: Parallelism::Auto,
            last_work: Duration::ZERO,
            begun: Vec::new(),
        })
    }

    /// The same batch with another [`Parallelism`]; results are identical either way.
    pub fn with_parallelism(mut self, parallelism: Parallelism) -> Self {
        self.parallelism = parallelism;
        self
    }

    /// Whether the next step runs on rayon's thread pool.
    pub fn steps_in_parallel(&self) -> bool {
        self.envs.len() > 1
            && match self.parallelism {
                Parallelism::Auto => self.last_work >= PARALLEL_MIN_WORK,
                Parallelism::Always => true,
                Parallelism::Never => false,
            }
    }

    /// The environments, for inspection.
    pub fn envs(&self) -> &[E] {
        &self.envs
    }

    /// Consumes the batch, giving the environments back.
    pub fn into_envs(self) -> Vec<E> {
        self.envs
    }

    /// Steps the environments `part` with `actions` (one per environment of the part),
    /// resetting those whose episode ends, and returns their step (index 0 is environment
    /// `part.start`); the other environments are left as they are. Each environment's
    /// trajectory is the same whether the batch steps whole or in parts.
    ///
    /// # Errors
    /// [`VecEnv::step`]'s, and a part outside the batch.
    pub fn step_part(
        &mut self,
        part: Range<usize>,
        actions: &Actions,
    ) -> Result<VecStep<'_>, EnvError> {
        self.step_range(part.clone(), actions)?;
        Ok(self.view(part))
    }

    fn step_range(&mut self, part: Range<usize>, actions: &Actions) -> Result<(), EnvError> {
        if !self.is_reset {
            return Err(EnvError::NotReset);
        }
        let n = self.envs.len();
        check_part(n, &part, actions)?;
        let frame_len = self.spec.len();
        let frames = part.start * frame_len..part.end * frame_len;
        let parallel = self.steps_in_parallel() && part.len() > 1;
        self.is_reset = false;
        let envs = &mut self.envs[part.clone()];
        let observations = &mut self.observations[frames.clone()];
        let finals = &mut self.final_observations[frames];
        let slots = &mut self.slots[part.clone()];
        if !parallel {
            envs.iter_mut()
                .zip(observations.chunks_exact_mut(frame_len))
                .zip(finals.chunks_exact_mut(frame_len))
                .zip(slots.iter_mut())
                .enumerate()
                .try_for_each(|(i, (((env, obs), last), slot))| {
                    step_slot(env, actions.get(i), obs, last, slot)
                })?;
        } else {
            envs.par_iter_mut()
                .zip(observations.par_chunks_exact_mut(frame_len))
                .zip(finals.par_chunks_exact_mut(frame_len))
                .zip(slots.par_iter_mut())
                .enumerate()
                .try_for_each(|(i, (((env, obs), last), slot))| {
                    step_slot(env, actions.get(i), obs, last, slot)
                })?;
        }
        // The work of the whole batch's last step: a part's time stands in for the rest.
        let mut work = Duration::ZERO;
        for i in part.clone() {
            let slot = self.slots[i];
            work += slot.work;
            self.rewards[i] = slot.reward;
            self.terminated[i] = slot.terminated;
            self.truncated[i] = slot.truncated;
            self.infos[i] = slot.info;
            self.has_final[i] = slot.has_final;
        }
        self.last_work = work.mul_f64(n as f64 / part.len().max(1) as f64);
        self.is_reset = true;
        Ok(())
    }

    fn view(&self, part: Range<usize>) -> VecStep<'_> {
        VecStep {
            observations: &self.observations,
            rewards: &self.rewards,
            terminated: &self.terminated,
            truncated: &self.truncated,
            infos: &self.infos,
            final_observations: &self.final_observations,
            has_final: &self.has_final,
            frame_len: self.spec.len(),
        }
        .part(part)
    }
}

impl<E: Env> VecEnv for ThreadedVecEnv<E> {
    fn num_envs(&self) -> usize {
        self.envs.len()
    }

    fn observation_spec(&self) -> FrameShape {
        self.spec
    }

    fn action_space(&self) -> &ActionSpace {
        &self.space
    }

    fn reset(&mut self, seed: u64) -> Result<&[u8], EnvError> {
        self.is_reset = false;
        self.begun.clear();
        let frame_len = self.spec.len();
        let reset_one = |(i, (env, obs)): (usize, (&mut E, &mut [u8]))| {
            let reset = env.reset(Some(seed.wrapping_add(i as u64)))?;
            obs.copy_from_slice(reset.observation);
            Ok::<_, EnvError>(())
        };
        if !self.steps_in_parallel() {
            self.envs
                .iter_mut()
                .zip(self.observations.chunks_exact_mut(frame_len))
                .enumerate()
                .try_for_each(reset_one)?;
        } else {
            self.envs
                .par_iter_mut()
                .zip(self.observations.par_chunks_exact_mut(frame_len))
                .enumerate()
                .try_for_each(reset_one)?;
        }
        self.has_final.fill(false);
        self.is_reset = true;
        Ok(&self.observations)
    }

    fn step(&mut self, actions: &Actions) -> Result<VecStep<'_>, EnvError> {
        if !self.begun.is_empty() {
            return Err(EnvError::Config(format!(
                "envs {:?} were begun with step_begin: end them with step_end before a \
                 whole step",
                self.begun[0]
            )));
        }
        let n = self.envs.len();
        self.step_range(0..n, actions)?;
        Ok(self.view(0..n))
    }

    fn step_begin(&mut self, part: Range<usize>, actions: &Actions) -> Result<(), EnvError> {
        if let Some(other) = self
            .begun
            .iter()
            .find(|b| b.start < part.end && part.start < b.end)
        {
            return Err(EnvError::Config(format!(
                "envs {part:?} overlap envs {other:?}, begun and not yet ended: end a part \
                 before beginning its envs again"
            )));
        }
        self.step_range(part.clone(), actions)?;
        self.begun.push(part);
        Ok(())
    }

    fn step_end(&mut self, part: Range<usize>) -> Result<VecStep<'_>, EnvError> {
        let Some(k) = self.begun.iter().position(|b| *b == part) else {
            return Err(EnvError::Config(format!(
                "envs {part:?} were not begun: call step_begin for them first"
            )));
        };
        self.begun.swap_remove(k);
        Ok(self.view(part))
    }

    fn observations(&self) -> &[u8] {
        &self.observations
    }

    fn save_state(&self) -> Option<Vec<u8>> {
        if !self.is_reset {
            return None;
        }
        let states = self
            .envs
            .iter()
            .map(Env::save_state)
            .collect::<Option<Vec<_>>>()?;
        Some(crate::state::encode_batch(&states, &self.observations))
    }

    fn load_state(&mut self, state: &[u8]) -> Result<(), EnvError> {
        let (states, observations): (Vec<Vec<u8>>, Vec<u8>) =
            crate::state::decode_batch(state, "ThreadedVecEnv state")?;
        if states.len() != self.envs.len() || observations.len() != self.observations.len() {
            return Err(EnvError::State(format!(
                "the saved batch has {} envs and {} frame values, this one {} and {}",
                states.len(),
                observations.len(),
                self.envs.len(),
                self.observations.len()
            )));
        }
        self.begun.clear();
        for (env, s) in self.envs.iter_mut().zip(&states) {
            env.load_state(s)?;
        }
        self.observations = observations;
        self.is_reset = true;
        Ok(())
    }

    fn save_statistics(&self) -> Option<Vec<u8>> {
        let all: Vec<Option<Vec<u8>>> = self.envs.iter().map(Env::save_statistics).collect();
        if all.iter().all(Option::is_none) {
            return None;
        }
        Some(crate::state::encode_statistics(&all))
    }

    fn load_statistics(&mut self, statistics: &[u8]) -> Result<(), EnvError> {
        let all: Vec<Option<Vec<u8>>> =
            crate::state::decode_statistics(statistics, "ThreadedVecEnv statistics")?;
        if all.len() != self.envs.len() {
            return Err(EnvError::State(format!(
                "the saved statistics are of {} envs, this batch has {}",
                all.len(),
                self.envs.len()
            )));
        }
        for (i, (env, s)) in self.envs.iter_mut().zip(&all).enumerate() {
            crate::state::load_statistics_into(env, s.as_deref(), &format!("env {i}"))?;
        }
        Ok(())
    }
}

impl<V: VecEnv + ?Sized> VecEnv for Box<V> {
    fn num_envs(&self) -> usize {
        (**self).num_envs()
    }

    fn observation_spec(&self) -> FrameShape {
        (**self).observation_spec()
    }

    fn action_space(&self) -> &ActionSpace {
        (**self).action_space()
    }

    fn reset(&mut self, seed: u64) -> Result<&[u8], EnvError> {
        (**self).reset(seed)
    }

    fn step(&mut self, actions: &Actions) -> Result<VecStep<'_>, EnvError> {
        (**self).step(actions)
    }

    fn observations(&self) -> &[u8] {
        (**self).observations()
    }

    fn steps_apart(&self, parts: &[Range<usize>]) -> bool {
        (**self).steps_apart(parts)
    }

    fn step_begin(&mut self, part: Range<usize>, actions: &Actions) -> Result<(), EnvError> {
        (**self).step_begin(part, actions)
    }

    fn step_end(&mut self, part: Range<usize>) -> Result<VecStep<'_>, EnvError> {
        (**self).step_end(part)
    }

    fn save_state(&self) -> Option<Vec<u8>> {
        (**self).save_state()
    }

    fn load_state(&mut self, state: &[u8]) -> Result<(), EnvError> {
        (**self).load_state(state)
    }

    fn save_statistics(&self) -> Option<Vec<u8>> {
        (**self).save_statistics()
    }

    fn load_statistics(&mut self, statistics: &[u8]) -> Result<(), EnvError> {
        (**self).load_statistics(statistics)
    }
}
