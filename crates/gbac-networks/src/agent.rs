//! The one interface the trainer drives every model through: GBAC, PPO, PPO+LSTM and PPO
//! Random.
//!
//! Two paths, kept numerically identical:
//! - [`Agent::act`], the **rollout step**: a batch of envs, one timestep, no autodiff (call it
//!   on `model.valid()`); it samples on the host from the caller's RNG and returns plain
//!   vectors ready for rollout storage.
//! - [`Agent::evaluate`], the **sequence evaluation** for training: a minibatch of whole env
//!   sequences replayed from their initial recurrent states with per-step done masks, given
//!   the stored actions and locations; it returns tensors the PPO loss differentiates.
//!
//! Done semantics (CleanRL's, spec §5): `dones[i]` says that frame `i` *starts* a new episode.
//! Before such a frame is processed, the recurrent state is multiplied by `1 - done` and the
//! glimpse location is reset to the centre `[0, 0]`, in both paths.

use burn::module::{Module, ModuleVisitor, Param, ParamId};
use burn::tensor::{Device, Tensor};

pub use crate::frames::Frames;
use gbac_glimpse::FrameShape;
/// Actions for a batch of envs and the action space an actor covers: the vocabulary the
/// environments speak too, so actions step without conversion.
pub use gbac_spaces::{ActionSpec, Actions};
use rand::Rng;

use crate::NetworkError;
pub(crate) use crate::choice::check_len;
pub use crate::choice::{ActMode, ActionsRef};
use crate::lstm::LstmState;
pub use crate::lstm::{keep_mask, keep_masks};
use crate::summary::ModelSummary;

/// A model's recurrent state over a batch of envs: its LSTM states and the location each env
/// will glimpse next (empty for models without them).
#[derive(Debug, Clone, Default)]
pub struct RecurrentState {
    /// One state per LSTM, each `[N, H]` (GBAC: action then location network).
    pub lstm: Vec<LstmState>,
    /// Per env, the location its next frame is glimpsed at (GBAC's `l_{t-1}`).
    pub location: Vec<[f32; 2]>,
}

impl RecurrentState {
    /// The state of the envs `indices` (a minibatch), in that order.
    pub fn select(&self, indices: &[usize]) -> Self {
        Self {
            lstm: self.lstm.iter().map(|s| s.select(indices)).collect(),
            location: if self.location.is_empty() {
                Vec::new()
            } else {
                indices.iter().map(|&i| self.location[i]).collect()
            },
        }
    }

    /// The states of `parts` stacked in order, as one batch (`lstm` rows concatenated).
    ///
    /// # Panics
    /// If `parts` is empty or the parts have different numbers of LSTMs.
    pub fn cat(parts: Vec<RecurrentState>) -> Self {
        assert!(!parts.is_empty(), "nothing to concatenate");
        let lstms = parts[0].lstm.len();
        let mut location = Vec::new();
        let mut columns: Vec<(Vec<Tensor<2>>, Vec<Tensor<2>>)> =
            vec![(Vec::new(), Vec::new()); lstms];
        for part in parts {
            assert_eq!(part.lstm.len(), lstms, "states of different models");
            location.extend(part.location);
            for (k, s) in part.lstm.into_iter().enumerate() {
                columns[k].0.push(s.h);
                columns[k].1.push(s.c);
            }
        }
        Self {
            lstm: columns
                .into_iter()
                .map(|(h, c)| LstmState {
                    h: Tensor::cat(h, 0),
                    c: Tensor::cat(c, 0),
                })
                .collect(),
            location,
        }
    }

    /// The state without autodiff history.
    pub fn detach(self) -> Self {
        Self {
            lstm: self.lstm.into_iter().map(LstmState::detach).collect(),
            location: self.location,
        }
    }
}

/// What one rollout step returns, one entry per env.
#[derive(Debug, Clone)]
pub struct Act {
    /// Chosen actions.
    pub actions: Actions,
    /// Their log-probabilities.
    pub action_log_probs: Vec<f32>,
    /// Critic values of the frames.
    pub values: Vec<f32>,
    /// Where each frame was glimpsed (after the done reset); `None` without a retina.
    pub glimpse_locations: Option<Vec<[f32; 2]>>,
    /// Chosen next locations `l_t`; `None` without a location policy.
    pub locations: Option<Vec<[f32; 2]>>,
    /// Their log-probabilities, summed over the two coordinates.
    pub location_log_probs: Option<Vec<f32>>,
    /// The state after this step.
    pub state: RecurrentState,
}

/// A minibatch of whole env sequences for [`Agent::evaluate`]; every per-step input is
/// time-major, `[T, B, ..]`, index `t * B + b`.
#[derive(Debug, Clone, Copy)]
pub struct SequenceBatch<'a> {
    /// Frames `[T, B, C, H, W]`.
    pub frames: Frames<'a>,
    /// Timesteps `T`.
    pub num_steps: usize,
    /// Envs `B`.
    pub num_envs: usize,
    /// `[T, B]`: frame starts a new episode.
    pub dones: &'a [bool],
    /// The stored actions.
    pub actions: ActionsRef<'a>,
    /// `[T, B]`: where each frame was glimpsed (models with a retina).
    pub glimpse_locations: Option<&'a [[f32; 2]]>,
    /// `[T, B]`: the chosen next locations (models with a location policy).
    pub locations: Option<&'a [[f32; 2]]>,
    /// The state of these `B` envs at the rollout's start.
    pub initial_state: &'a RecurrentState,
}

impl SequenceBatch<'_> {
    /// Samples in the batch, `T * B`.
    pub fn len(&self) -> usize {
        self.num_steps * self.num_envs
    }

    /// Whether the batch is empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// `1 - done` masks `[B, 1]` per step, `None` at steps where no env is done.
    pub fn keep_masks(&self, device: &Device) -> Vec<Option<Tensor<2>>> {
        keep_masks(self.dones, self.num_steps, self.num_envs, device)
    }
}

/// What [`Agent::evaluate`] returns, each `[T * B]` time-major, differentiable.
#[derive(Debug, Clone)]
pub struct Evaluation {
    /// Log-probabilities of the stored actions.
    pub action_log_probs: Tensor<1>,
    /// Entropies of the action policy.
    pub action_entropy: Tensor<1>,
    /// Critic values.
    pub values: Tensor<1>,
    /// Log-probabilities of the stored locations (summed over coordinates).
    pub location_log_probs: Option<Tensor<1>>,
    /// Entropies of the location policy (summed over coordinates).
    pub location_entropy: Option<Tensor<1>>,
}

/// A model the PPO trainer can drive (see the [module docs](self)).
pub trait Agent: Module + Sized {
    /// The frames this model reads, `[C, H, W]`.
    fn frame_shape(&self) -> FrameShape;

    /// Its action space.
    fn action_spec(&self) -> ActionSpec;

    /// Whether it learns where to look (GBAC).
    fn has_location_policy(&self) -> bool {
        false
    }

    /// Whether it reads glimpses, and so stores glimpse locations.
    fn has_retina(&self) -> bool {
        false
    }

    /// The state at the start of training, for `num_envs` envs.
    fn initial_state(&self, num_envs: usize) -> RecurrentState;

    /// One rollout step (see the [module docs](self)); call on a model without autodiff.
    fn act<R: Rng + ?Sized>(
        &self,
        frames: Frames<'_>,
        dones: &[bool],
        state: &RecurrentState,
        mode: ActMode,
        rng: &mut R,
    ) -> Result<Act, NetworkError>;

    /// Critic values of one step's frames from `state` (GAE's bootstrap values).
    fn value(
        &self,
        frames: Frames<'_>,
        dones: &[bool],
        state: &RecurrentState,
    ) -> Result<Vec<f32>, NetworkError>;

    /// Replay stored sequences for the PPO loss.
    fn evaluate(&self, batch: &SequenceBatch<'_>) -> Result<Evaluation, NetworkError>;

    /// The layer table: names, output shapes, parameter counts.
    fn summary(&self) -> ModelSummary;

    /// The parameters trained at the location learning rate (spec §5); empty by default.
    fn location_param_ids(&self) -> Vec<ParamId> {
        Vec::new()
    }

    /// The location policy's sigma per coordinate `[row, col]` now (the fixed one, or the
    /// learned one after the updates so far); `None` (the default) for a model without a
    /// location policy. The trainer logs it each update as `charts/location_sigma`.
    fn location_policy_sigma(&self) -> Option<[f64; 2]> {
        None
    }
}

/// The ids of every float parameter of `module`.
pub fn param_ids<M: Module>(module: &M) -> Vec<ParamId> {
    struct Ids(Vec<ParamId>);
    impl ModuleVisitor for Ids {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            self.0.push(param.id);
        }
    }
    let mut ids = Ids(Vec::new());
    module.visit(&mut ids);
    ids.0
}

/// The device a module's parameters live on.
pub(crate) fn device_of(linear: &burn::nn::Linear) -> Device {
    linear.weight.val().device()
}
