//! One rollout: act, step, bootstrap truncated episodes, and GAE at its end.

use std::time::Instant;

use gbac_envs::VecEnv;
use gbac_networks::{ActMode, Agent, RecurrentState};
use rand::rngs::Xoshiro256PlusPlus;

use crate::metrics::EpisodeRecord;
use crate::rollout::Rollout;
use crate::stepping::{EnvStep, Observer, act_and_step};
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

impl<A: Agent + Clone, V: VecEnv> Trainer<A, V> {
    /// Collect one rollout, compute GAE, and return it with the episodes that finished and
    /// the seconds spent in the envs and in inference.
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
        let mut finished = Vec::new();
        let seq_len = self.config.sequence_length();
        let mut step = EnvStep::default();
        for t in 0..t_max {
            if r.chunks > 1 && t > 0 && t % seq_len == 0 {
                r.chunk_states.push(self.state.clone());
            }
            let act = act_and_step(
                &valid,
                &mut self.envs,
                &mut self.observer,
                true,
                &mut self.starts,
                &self.state,
                ActMode::Sample,
                rng,
                |o| r.push(o.frames, o.starts, o.act),
                &mut step,
            )?;
            (inference_s, env_s) = (inference_s + step.inference_s, env_s + step.env_s);
            self.global_step += n as u64;
            let first_reward = r.rewards.len();
            r.rewards.extend_from_slice(&step.rewards);
            finished.extend(step.episodes.iter().map(|(_, e)| EpisodeRecord {
                global_step: self.global_step,
                episodic_return: e.episode_return,
                episodic_length: e.length,
            }));
            let t2 = Instant::now();
            bootstrap_truncated(
                &valid,
                &mut self.observer,
                &act.state,
                &step,
                self.config.gamma,
                &mut r.rewards[first_reward..],
            )?;
            inference_s += t2.elapsed().as_secs_f64();
            self.state = act.state;
        }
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
