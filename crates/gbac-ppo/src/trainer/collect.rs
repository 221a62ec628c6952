//! One rollout: act, step, bootstrap truncated episodes, and GAE at its end.

use std::ops::Range;
use std::time::Instant;

use gbac_envs::{VecEnv, VecStep};
use gbac_networks::{ActMode, Agent, RecurrentState};
use rand::rngs::Xoshiro256PlusPlus;

use crate::metrics::EpisodeRecord;
use crate::rollout::Rollout;
use crate::stepping::{EnvStep, Observer};
use crate::{PpoError, gae};

use super::Trainer;

/// Truncation: adds `gamma` times the value of each truncated env's final frame to its
/// reward `rewards[i]` (the return is cut only on termination; the recursion is cut on both
/// by the next start flag).
fn bootstrap_truncated<A: Agent>(
    valid: &A,
    observer: &mut Observer,
    state: &RecurrentState,
    step: &EnvStep,
    gamma: f64,
    rewards: &mut [f32],
) -> Result<(), PpoError> {
    if step.truncated.is_empty() {
        return Ok(());
    }
    let sub = state.select(&step.truncated);
    let mut finals_f32 = Vec::new();
    let frames = observer.frozen(&step.finals, step.truncated.len(), &mut finals_f32);
    let v = valid.value(frames, &vec![false; step.truncated.len()], &sub)?;
    for (k, &i) in step.truncated.iter().enumerate() {
        rewards[i] += (gamma * f64::from(v[k])) as f32;
    }
    Ok(())
}

/// Where a rollout writes what the envs of one part did on a step.
struct Sink<'a> {
    rewards: &'a mut Vec<f32>,
    finished: &'a mut Vec<EpisodeRecord>,
    global_step: &'a mut u64,
    gamma: f64,
}

/// Takes in one part's step (`step`, its envs numbered from 0): marks their starts,
/// observes their new frames, records rewards (truncated episodes bootstrapped from
/// `state`, the part's state after the act that chose the step's actions) and finished
/// episodes. Returns the seconds spent in the model.
#[allow(clippy::too_many_arguments)]
fn take_part<A: Agent>(
    valid: &A,
    observer: &mut Observer,
    starts: &mut [bool],
    part: Range<usize>,
    n: usize,
    step: &VecStep<'_>,
    state: &RecurrentState,
    out: &mut EnvStep,
    sink: Sink<'_>,
) -> Result<f64, PpoError> {
    out.take(step, &mut starts[part.clone()]);
    observer.observe_part(step.observations, part.clone(), n, true);
    *sink.global_step += part.len() as u64;
    let first_reward = sink.rewards.len();
    sink.rewards.extend_from_slice(&out.rewards);
    let global_step = *sink.global_step;
    sink.finished
        .extend(out.episodes.iter().map(|(_, e)| EpisodeRecord {
            global_step,
            episodic_return: e.episode_return,
            episodic_length: e.length,
        }));
    let t = Instant::now();
    bootstrap_truncated(
        valid,
        observer,
        state,
        out,
        sink.gamma,
        &mut sink.rewards[first_reward..],
    )?;
    Ok(t.elapsed().as_secs_f64())
}

impl<A: Agent + Clone, V: VecEnv> Trainer<A, V> {
    /// Collect one rollout, compute GAE, and return it with the episodes that finished and
    /// the seconds spent in the envs and in inference.
    ///
    /// The envs are acted on in [`TrainConfig::act_parts`](crate::TrainConfig::act_parts)
    /// parts, in turn. Overlapped ([`Trainer::overlaps`]), a part's step is begun as soon
    /// as the model has chosen its actions and ended just before the model acts on that part
    /// again, so while one part steps the model acts on the other; otherwise the parts are
    /// acted on and then the whole batch stepped. The model's calls, the draws from `rng`
    /// and what is recorded come in the same order either way, so the rollout is the same.
    pub(super) fn rollout(
        &mut self,
        rng: &mut Xoshiro256PlusPlus,
    ) -> Result<(Rollout, Vec<EpisodeRecord>, [f64; 2]), PpoError> {
        let (mut env_s, mut inference_s) = (0.0, 0.0);
        let (n, t_max) = (self.config.num_envs, self.config.num_steps);
        let valid = self.model.valid();
        if self.config.quirks.location_reset_each_rollout {
            self.state.location.iter_mut().for_each(|l| *l = [0.0, 0.0]);
        }
        let mut r = Rollout::new(
            t_max,
            n,
            self.frame_len,
            valid.action_spec(),
            self.state.clone(),
            self.config.chunks_per_env(),
        );
        let overlap = self.overlaps();
        let parts = self.config.act_part_ranges();
        let mut states: Vec<RecurrentState> = if parts.len() == 1 {
            vec![self.state.clone()]
        } else {
            parts
                .iter()
                .map(|p| self.state.select(&p.clone().collect::<Vec<_>>()))
                .collect()
        };
        let whole = |states: &[RecurrentState]| {
            if states.len() == 1 {
                states[0].clone()
            } else {
                RecurrentState::cat(states.to_vec())
            }
        };
        let mut finished = Vec::new();
        let seq_len = self.config.sequence_length();
        let mut out = EnvStep::default();
        let gamma = self.config.gamma;
        // Overlapped, step t ends each part's step t - 1 before acting on it: one step past
        // the last ends the last.
        let steps = if overlap { t_max + 1 } else { t_max };
        for t in 0..steps {
            if r.chunks > 1 && t > 0 && t % seq_len == 0 && t < t_max {
                r.chunk_states.push(whole(&states));
            }
            let mut actions = valid.action_spec().no_actions();
            for (k, part) in parts.iter().enumerate() {
                if overlap && t > 0 {
                    let t0 = Instant::now();
                    let step = self.envs.step_end(part.clone())?;
                    env_s += t0.elapsed().as_secs_f64();
                    inference_s += take_part(
                        &valid,
                        &mut self.observer,
                        &mut self.starts,
                        part.clone(),
                        n,
                        &step,
                        &states[k],
                        &mut out,
                        Sink {
                            rewards: &mut r.rewards,
                            finished: &mut finished,
                            global_step: &mut self.global_step,
                            gamma,
                        },
                    )?;
                }
                if t == t_max {
                    continue;
                }
                let t0 = Instant::now();
                let frames = self.observer.part_frames(
                    self.envs.observations(),
                    part.clone(),
                    self.frame_len,
                );
                let starts = &self.starts[part.clone()];
                let act = valid.act(frames, starts, &states[k], ActMode::Sample, rng)?;
                r.push(frames, starts, &act);
                inference_s += t0.elapsed().as_secs_f64();
                if overlap {
                    let t0 = Instant::now();
                    self.envs.step_begin(part.clone(), &act.actions)?;
                    env_s += t0.elapsed().as_secs_f64();
                } else {
                    actions.append(&act.actions);
                }
                states[k] = act.state;
            }
            if !overlap {
                let t0 = Instant::now();
                let step = self.envs.step(&actions)?;
                env_s += t0.elapsed().as_secs_f64();
                for (k, part) in parts.iter().enumerate() {
                    inference_s += take_part(
                        &valid,
                        &mut self.observer,
                        &mut self.starts,
                        part.clone(),
                        n,
                        &step.part(part.clone()),
                        &states[k],
                        &mut out,
                        Sink {
                            rewards: &mut r.rewards,
                            finished: &mut finished,
                            global_step: &mut self.global_step,
                            gamma,
                        },
                    )?;
                }
            }
        }
        self.state = if states.len() == 1 {
            states.pop().expect("one part")
        } else {
            RecurrentState::cat(states)
        };
        self.remember(&finished);
        self.finish_rollout(&valid, &mut r)?;
        Ok((r, finished, [env_s, inference_s]))
    }

    /// Counts `finished` episodes and keeps the last 100 for the running average.
    pub(super) fn remember(&mut self, finished: &[EpisodeRecord]) {
        for e in finished {
            self.episodes += 1;
            if self.recent.len() == 100 {
                self.recent.pop_front();
            }
            self.recent
                .push_back((e.episodic_return, e.episodic_length));
        }
    }

    /// Advantages and returns of a collected rollout (GAE, bootstrapped from the value of
    /// the envs' current frames), and its closing start flags.
    pub(super) fn finish_rollout<M: Agent>(
        &self,
        valid: &M,
        r: &mut Rollout,
    ) -> Result<(), PpoError> {
        let next_value = valid.value(
            self.observer.frames(self.envs.observations()),
            &self.starts,
            &self.state,
        )?;
        let (adv, ret) = gae(
            &r.rewards,
            &r.values,
            &r.starts,
            &next_value,
            &self.starts,
            self.config.gamma,
            self.config.gae_lambda,
        );
        r.advantages = adv;
        r.returns = ret;
        r.finish(&self.starts);
        Ok(())
    }
}
