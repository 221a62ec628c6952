//! PPO's hyperparameters (spec §5), one serialisable struct saved next to every run.

use serde::{Deserialize, Serialize};

use crate::PpoError;

/// Everything the PPO update and the trainer need; [`TrainConfig::atari`] and
/// [`TrainConfig::car_racing`] are the paper's settings.
///
/// ```
/// let config = gbac_ppo::TrainConfig::atari();
/// assert_eq!((config.num_envs, config.num_steps), (8, 128));
/// assert_eq!(config.batch_size(), 1024);
/// assert_eq!(config.sequences_per_minibatch(), 2); // 2 whole env sequences
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Parallel environments.
    pub num_envs: usize,
    /// Steps per environment per rollout.
    pub num_steps: usize,
    /// Minibatches per epoch; each holds `num_envs / num_minibatches` whole env sequences.
    pub num_minibatches: usize,
    /// Epochs over each rollout.
    pub update_epochs: usize,
    /// Total environment steps (all envs together).
    pub total_timesteps: u64,
    /// Discount.
    pub gamma: f64,
    /// GAE lambda.
    pub gae_lambda: f64,
    /// Clip coefficient of the action policy's ratio (and of the value loss).
    pub clip_coef: f64,
    /// Clip coefficient of the location policy's ratio.
    pub loc_clip_coef: f64,
    /// Clip the value loss around the rollout's values.
    pub clip_vloss: bool,
    /// Entropy bonus of the action policy.
    pub ent_coef: f64,
    /// Entropy bonus of the location policy (0, the paper's, by default; it matters only
    /// for a learned location sigma, which it keeps from collapsing early).
    #[serde(default)]
    pub loc_ent_coef: f64,
    /// Value-loss coefficient.
    pub vf_coef: f64,
    /// Global gradient-norm clip over all parameters together.
    pub max_grad_norm: f64,
    /// Learning rate of the action, critic and glimpse parameters.
    pub learning_rate: f64,
    /// Learning rate of the location parameters.
    pub loc_learning_rate: f64,
    /// Anneal both learning rates linearly to 0 over the run.
    pub anneal_lr: bool,
    /// Normalise advantages per minibatch.
    pub norm_adv: bool,
    /// Stop an update's epochs early when the action policy's approximate KL exceeds this.
    pub target_kl: Option<f64>,
    /// Adam's epsilon.
    pub adam_eps: f64,
    /// Seed of everything: weights, envs, sampling, minibatch order.
    pub seed: u64,
    /// Normalise observations per pixel with running statistics before the model sees
    /// them (CarRacing, spec §6); the frames then reach the model as `f32`.
    #[serde(default)]
    pub normalize_observations: bool,
    /// Quirks of the paper's code, all off by default (spec §5).
    pub quirks: Quirks,
    /// Parts each minibatch's sequences are split into for the update, each part's forward
    /// and backward on a thread of its own, their gradients summed before the clip and the
    /// Adam step (at most one part per sequence). Fixed by the configuration, not by the
    /// machine, so a run's numbers do not depend on its cores or its load; different
    /// values differ only in float summation order (which a long run amplifies into another
    /// trajectory). 1 here, so results equal earlier versions'; the examples' Atari and
    /// CarRacing runs use 2 (both cores of a small machine).
    #[serde(default = "one")]
    pub update_shards: usize,
    /// Parts the envs are acted on in during a rollout: contiguous blocks of envs in env
    /// order (`k * num_envs / act_parts ..`), each one model inference per step, the parts
    /// in turn. With a [`VecEnv`](gbac_envs::VecEnv) that [steps parts
    /// apart](gbac_envs::VecEnv::steps_apart) (the Python bridge's workers, one part per
    /// worker) one part steps while the model acts on the next: the env and the learner
    /// overlap ([`Trainer::with_overlap`](crate::Trainer::with_overlap)). Fixed by the
    /// configuration, not by the backend, so a run's numbers are the same overlapped or not;
    /// another value changes the batches the model infers (float rounding) and the order
    /// actions are drawn in. 1 (the default, also the examples'): results equal earlier
    /// versions'. The overlap pays only where the workers and the learner have cores of
    /// their own: on a 2-core machine, with a worker per core, 2 parts ran 4-15% slower
    /// overlapped than not (docs/networks.md).
    #[serde(default = "one")]
    pub act_parts: usize,
}

fn one() -> usize {
    1
}

/// The paper code's behaviours that gbac does not follow by default, each reproducible.
///
/// One more, the detached locator input, belongs to the network:
/// `GbacConfig::with_detach_locator_input(true)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Quirks {
    /// One location ratio per minibatch, `exp(mean(log-ratio))`, instead of one per sample.
    pub minibatch_mean_location_ratio: bool,
    /// Restart every rollout's first glimpse at the centre instead of carrying the location.
    pub location_reset_each_rollout: bool,
    /// [`TrainConfig::target_kl`] read as the paper's CarRacing code reads it: the epoch's
    /// last minibatch alone, and its estimator `mean(old - new log-prob)` (CleanRL's
    /// `old_approx_kl`, which can be negative), instead of the epoch's mean over its
    /// minibatches of `mean((r - 1) - ln r)` (CarRacing's minibatches are 64 samples: one
    /// is a noisy estimate).
    #[serde(default)]
    pub kl_stop_last_minibatch: bool,
    /// Minibatches as the paper's CarRacing scripts make them (one env): each epoch shuffles
    /// the rollout's steps, and each minibatch's steps, in that shuffled order, are fed
    /// through the recurrences as *one* sequence from the rollout's initial state
    /// ([`Rollout::steps_as_sequence`](crate::Rollout::steps_as_sequence)), so a step's
    /// recurrent state in the update is not the one it acted with. gbac's default replays
    /// consecutive steps from their stored states.
    #[serde(default)]
    pub steps_as_sequence: bool,
}

impl TrainConfig {
    /// The paper's Atari setting: 8 x 128, 4 x 4, clip 0.1 / 0.2, entropy 0.01, LR 2.5e-4 /
    /// 3e-5, 10M steps (set `total_timesteps` per game: Pong 15M, SpaceInvaders 20M).
    pub fn atari() -> Self {
        Self {
            num_envs: 8,
            num_steps: 128,
            num_minibatches: 4,
            update_epochs: 4,
            total_timesteps: 10_000_000,
            gamma: 0.99,
            gae_lambda: 0.95,
            clip_coef: 0.1,
            loc_clip_coef: 0.2,
            clip_vloss: true,
            ent_coef: 0.01,
            loc_ent_coef: 0.0,
            vf_coef: 0.5,
            max_grad_norm: 0.5,
            learning_rate: 2.5e-4,
            loc_learning_rate: 3e-5,
            anneal_lr: true,
            norm_adv: true,
            target_kl: None,
            adam_eps: 1e-5,
            seed: 1,
            normalize_observations: false,
            quirks: Quirks::default(),
            update_shards: 1,
            act_parts: 1,
        }
    }

    /// The paper's CarRacing setting: 1 x 2048, 32 x 10, clip 0.2 / 0.2, no entropy bonus,
    /// LR 3e-4 / 3e-5, the epochs stopped early once the approximate KL passes 0.03 (the
    /// paper's CarRacing scripts' `--kle-stop` with `--target-kl 0.03`, on by default there),
    /// 5M steps.
    ///
    /// ```
    /// assert_eq!(gbac_ppo::TrainConfig::car_racing().target_kl, Some(0.03));
    /// assert_eq!(gbac_ppo::TrainConfig::atari().target_kl, None);
    /// ```
    pub fn car_racing() -> Self {
        Self {
            target_kl: Some(0.03),
            num_envs: 1,
            num_steps: 2048,
            num_minibatches: 32,
            update_epochs: 10,
            total_timesteps: 5_000_000,
            clip_coef: 0.2,
            ent_coef: 0.0,
            learning_rate: 3e-4,
            normalize_observations: true,
            ..Self::atari()
        }
    }

    /// The envs of each of the [`act_parts`](Self::act_parts) parts, in env order.
    ///
    /// ```
    /// let mut config = gbac_ppo::TrainConfig::atari();
    /// config.act_parts = 3;
    /// assert_eq!(config.act_part_ranges(), vec![0..2, 2..5, 5..8]);
    /// ```
    pub fn act_part_ranges(&self) -> Vec<std::ops::Range<usize>> {
        let (n, p) = (self.num_envs, self.act_parts.max(1));
        (0..p).map(|k| k * n / p..(k + 1) * n / p).collect()
    }

    /// Samples per rollout, `num_envs * num_steps`.
    pub fn batch_size(&self) -> usize {
        self.num_envs * self.num_steps
    }

    /// Sequences each env's rollout is cut into for the minibatches: 1 when `num_envs` is a
    /// multiple of `num_minibatches` (whole env sequences), else `num_minibatches /
    /// num_envs` equal pieces, each replayed from the recurrent state at its start
    /// (CarRacing's one env and 32 minibatches: 32 sequences of 64 steps).
    ///
    /// ```
    /// use gbac_ppo::TrainConfig;
    ///
    /// assert_eq!(TrainConfig::atari().chunks_per_env(), 1);
    /// let car = TrainConfig::car_racing();
    /// assert_eq!((car.chunks_per_env(), car.sequence_length(), car.sequences_per_minibatch()), (32, 64, 1));
    /// ```
    pub fn chunks_per_env(&self) -> usize {
        if self.num_envs.is_multiple_of(self.num_minibatches.max(1)) {
            1
        } else {
            self.num_minibatches / self.num_envs.max(1)
        }
    }

    /// Steps per minibatch sequence.
    pub fn sequence_length(&self) -> usize {
        self.num_steps / self.chunks_per_env()
    }

    /// Sequences per minibatch.
    pub fn sequences_per_minibatch(&self) -> usize {
        self.num_envs * self.chunks_per_env() / self.num_minibatches.max(1)
    }

    /// Updates in the run: `total_timesteps` rounded up to whole rollouts, so a run trains
    /// at least the steps it was given.
    ///
    /// ```
    /// let mut config = gbac_ppo::TrainConfig::atari(); // 8 envs x 128 steps = 1,024
    /// config.total_timesteps = 3_000;
    /// assert_eq!((config.num_updates(), config.steps_to_train()), (3, 3_072));
    /// ```
    pub fn num_updates(&self) -> u64 {
        self.total_timesteps
            .div_ceil(self.batch_size().max(1) as u64)
    }

    /// The env steps the run trains: [`num_updates`](Self::num_updates) whole rollouts.
    pub fn steps_to_train(&self) -> u64 {
        self.num_updates() * self.batch_size() as u64
    }

    /// Check that the settings make sense together.
    ///
    /// ```
    /// let mut config = gbac_ppo::TrainConfig::atari();
    /// config.num_minibatches = 3;
    /// let err = config.validate().unwrap_err().to_string();
    /// assert!(err.contains("num_envs (8) must be a multiple of num_minibatches (3)"), "{err}");
    ///
    /// // A budget below one rollout (8 x 128) is refused rather than rounded up 500-fold.
    /// let mut config = gbac_ppo::TrainConfig::atari();
    /// config.total_timesteps = 2;
    /// let err = config.validate().unwrap_err().to_string();
    /// assert!(err.contains("the smallest budget: give total_timesteps of at least 1024"), "{err}");
    /// ```
    pub fn validate(&self) -> Result<(), PpoError> {
        let bad = |msg: String| Err(PpoError::Config(msg));
        for (name, v) in [
            ("num_envs", self.num_envs),
            ("num_steps", self.num_steps),
            ("num_minibatches", self.num_minibatches),
            ("update_epochs", self.update_epochs),
            ("update_shards", self.update_shards),
            ("act_parts", self.act_parts),
        ] {
            if v == 0 {
                return bad(format!("{name} must be positive, got 0"));
            }
        }
        let whole = self.num_envs.is_multiple_of(self.num_minibatches);
        let cut = self.num_minibatches.is_multiple_of(self.num_envs)
            && self
                .num_steps
                .is_multiple_of(self.num_minibatches / self.num_envs);
        if !whole && !cut {
            return bad(format!(
                "num_envs ({}) must be a multiple of num_minibatches ({}) (minibatches of whole env \
                 sequences), or num_minibatches a multiple of num_envs with num_steps ({}) divisible \
                 by their ratio (each env's rollout cut into equal sequences)",
                self.num_envs, self.num_minibatches, self.num_steps
            ));
        }
        if self.quirks.steps_as_sequence && self.num_envs != 1 {
            return bad(format!(
                "quirks.steps_as_sequence (the paper's CarRacing minibatches of shuffled steps) \
                 needs one env, as the paper's scripts assert; num_envs is {}",
                self.num_envs
            ));
        }
        if self.act_parts > self.num_envs {
            return bad(format!(
                "act_parts ({}) is more than num_envs ({}): give each part at least one env",
                self.act_parts, self.num_envs
            ));
        }
        if self.total_timesteps == 0 {
            return bad("total_timesteps must be positive, got 0".into());
        }
        // Rounding up to whole rollouts is fine within one rollout; a budget below one would
        // train up to num_envs * num_steps times what was asked.
        if self.total_timesteps < self.batch_size() as u64 {
            return bad(format!(
                "total_timesteps ({}) is less than one rollout of num_envs ({}) x num_steps ({}) \
                 = {} steps, the smallest budget: give total_timesteps of at least {}, or fewer \
                 num_envs or num_steps",
                self.total_timesteps,
                self.num_envs,
                self.num_steps,
                self.batch_size(),
                self.batch_size()
            ));
        }
        for (name, v) in [("gamma", self.gamma), ("gae_lambda", self.gae_lambda)] {
            if !(0.0..=1.0).contains(&v) {
                return bad(format!("{name} must be in [0, 1], got {v}"));
            }
        }
        for (name, v) in [
            ("clip_coef", self.clip_coef),
            ("loc_clip_coef", self.loc_clip_coef),
            ("learning_rate", self.learning_rate),
            ("loc_learning_rate", self.loc_learning_rate),
            ("max_grad_norm", self.max_grad_norm),
            ("adam_eps", self.adam_eps),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return bad(format!("{name} must be positive, got {v}"));
            }
        }
        if let Some(kl) = self.target_kl
            && !(kl > 0.0 && kl.is_finite())
        {
            return bad(format!(
                "target_kl must be positive (or unset, for no early stop), got {kl}"
            ));
        }
        for (name, v) in [
            ("ent_coef", self.ent_coef),
            ("loc_ent_coef", self.loc_ent_coef),
            ("vf_coef", self.vf_coef),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return bad(format!("{name} must be finite and not negative, got {v}"));
            }
        }
        Ok(())
    }
}
