//! Rollout storage: what one rollout of `N` envs x `T` steps records, time-major `[T, N]`.

use gbac_networks::{Actions, ActionsRef, Frames, RecurrentState, SequenceBatch};

/// One rollout's data. Frames stay `u8` (a 210x160 gray frame is 33.6 kB, not 134 kB of f32).
#[derive(Debug, Clone)]
pub struct Rollout {
    /// Steps `T`.
    pub num_steps: usize,
    /// Envs `N`.
    pub num_envs: usize,
    /// Values per frame.
    pub frame_len: usize,
    /// Frames `[T, N, C, H, W]`.
    pub frames: Vec<u8>,
    /// `[T, N]`: the frame starts a new episode.
    pub starts: Vec<bool>,
    /// Actions taken, `[T, N]` (or `[T, N, dims]`), as sampled (unclipped).
    pub actions: Actions,
    /// Their log-probabilities.
    pub log_probs: Vec<f32>,
    /// Critic values.
    pub values: Vec<f32>,
    /// Rewards (plus `gamma * V(final)` on truncated steps).
    pub rewards: Vec<f32>,
    /// Where each frame was glimpsed (empty without a retina).
    pub glimpse_locations: Vec<[f32; 2]>,
    /// Chosen next locations (empty without a location policy).
    pub locations: Vec<[f32; 2]>,
    /// Their log-probabilities.
    pub location_log_probs: Vec<f32>,
    /// The recurrent state before the first step.
    pub initial_state: RecurrentState,
    /// GAE advantages.
    pub advantages: Vec<f32>,
    /// GAE returns.
    pub returns: Vec<f32>,
}

/// The rows of a set of envs, gathered time-major, with owned buffers for a [`SequenceBatch`].
#[derive(Debug, Clone)]
pub struct Minibatch {
    /// Envs in the minibatch, in order.
    pub envs: Vec<usize>,
    frames: Vec<u8>,
    starts: Vec<bool>,
    actions: Actions,
    glimpse_locations: Vec<[f32; 2]>,
    locations: Vec<[f32; 2]>,
    initial_state: RecurrentState,
    /// Old log-probs `[T * B]`.
    pub log_probs: Vec<f32>,
    /// Old location log-probs `[T * B]` (empty without a location policy).
    pub location_log_probs: Vec<f32>,
    /// Old values.
    pub values: Vec<f32>,
    /// Advantages.
    pub advantages: Vec<f32>,
    /// Returns.
    pub returns: Vec<f32>,
    num_steps: usize,
}

fn gather<T: Copy>(src: &[T], steps: usize, n: usize, per: usize, envs: &[usize]) -> Vec<T> {
    if src.is_empty() {
        return Vec::new();
    }
    let mut out = Vec::with_capacity(steps * envs.len() * per);
    for t in 0..steps {
        for &e in envs {
            let k = (t * n + e) * per;
            out.extend_from_slice(&src[k..k + per]);
        }
    }
    out
}

impl Rollout {
    /// The sequences of `envs`, time-major.
    pub fn minibatch(&self, envs: &[usize]) -> Minibatch {
        let (t, n) = (self.num_steps, self.num_envs);
        let actions = match &self.actions {
            Actions::Discrete(a) => Actions::Discrete(gather(a, t, n, 1, envs)),
            Actions::Continuous { dim, values } => Actions::Continuous {
                dim: *dim,
                values: gather(values, t, n, *dim, envs),
            },
        };
        Minibatch {
            envs: envs.to_vec(),
            frames: gather(&self.frames, t, n, self.frame_len, envs),
            starts: gather(&self.starts, t, n, 1, envs),
            actions,
            glimpse_locations: gather(&self.glimpse_locations, t, n, 1, envs),
            locations: gather(&self.locations, t, n, 1, envs),
            initial_state: self.initial_state.select(envs),
            log_probs: gather(&self.log_probs, t, n, 1, envs),
            location_log_probs: gather(&self.location_log_probs, t, n, 1, envs),
            values: gather(&self.values, t, n, 1, envs),
            advantages: gather(&self.advantages, t, n, 1, envs),
            returns: gather(&self.returns, t, n, 1, envs),
            num_steps: t,
        }
    }
}

impl Minibatch {
    /// The batch the agent evaluates.
    pub fn batch(&self) -> SequenceBatch<'_> {
        SequenceBatch {
            frames: Frames::U8(&self.frames),
            num_steps: self.num_steps,
            num_envs: self.envs.len(),
            dones: &self.starts,
            actions: ActionsRef::from(&self.actions),
            glimpse_locations: (!self.glimpse_locations.is_empty())
                .then_some(self.glimpse_locations.as_slice()),
            locations: (!self.locations.is_empty()).then_some(self.locations.as_slice()),
            initial_state: &self.initial_state,
        }
    }
}
