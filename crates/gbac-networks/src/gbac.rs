//! GBAC, the Glimpse-Based Actor-Critic (spec §3).
//!
//! ```text
//!  frame s_t ──retina(l_{t-1})──> glimpse [P*C, g, g] ──glimpse CNN──> k_t [h_g]
//!  k_t ──action LSTM(128)──> actor (logits | Gaussian mean), critic v_t
//!  l_{t-1} ──FC(2->h_l), ReLU──> l_out
//!  g_t = ReLU(FC(h_g->h_g+h_l)(k_t) + FC(h_l->h_g+h_l)(l_out))
//!  g_t ──location LSTM(128)──> FC(128->64) ReLU FC(64->2) tanh = mu_t;  l_t ~ TN(mu_t, sigma, -1, 1)
//! ```
//!
//! The two recurrences are independent given the stored glimpse locations, so training
//! replays each as one batched input projection plus a stepped recurrence.

use burn::config::Config;
use burn::module::{Module, Param, ParamId};
use burn::nn::Linear;
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};
use gbac_glimpse::{FrameShape, Retina, RetinaConfig};
use rand::Rng;

use crate::NetworkError;
use crate::agent::{
    Act, ActMode, ActionSpec, Agent, Evaluation, Frames, RecurrentState, SequenceBatch, check_len,
    device_of, param_ids,
};
use crate::cnn::{Cnn, CnnConfig};
use crate::distributions::{TruncatedNormal, TruncatedNormalTensor};
use crate::heads::{ActorCritic, read_rows};
use crate::init::{RELU_GAIN, linear};
use crate::lstm::{FusedLstm, LstmConfig, LstmState};
use crate::summary::ModelSummary;

/// Configuration of [`Gbac`]: the frame, the retina, sizes and the location policy's sigma.
///
/// The presets: [`atari`](Self::atari) and [`car_racing`](Self::car_racing) (the paper's),
/// [`small`](Self::small) (the native tasks').
///
/// ```
/// use gbac_glimpse::RetinaConfig;
/// use gbac_networks::{Agent, GbacConfig};
///
/// let model = GbacConfig::atari(6).init(&burn::tensor::Device::flex()).unwrap();
/// assert_eq!(model.summary().total(), 1_729_449);
///
/// let two_of_20 = GbacConfig { retina: RetinaConfig::new(20, 2), ..GbacConfig::atari(6) };
/// assert!(two_of_20.init(&burn::tensor::Device::flex()).is_ok());
/// ```
#[derive(Config, Debug)]
pub struct GbacConfig {
    /// The frames the retina reads.
    pub frame: FrameShape,
    /// The retina: glimpse size `g`, patches `P`, scale between patches.
    pub retina: RetinaConfig,
    /// The actor's action space.
    pub actions: ActionSpec,
    /// Glimpse features `h_g` (Atari 384, CarRacing 512).
    #[config(default = 384)]
    pub h_g: usize,
    /// Location features `h_l`.
    #[config(default = 256)]
    pub h_l: usize,
    /// Hidden size of both LSTMs.
    #[config(default = 128)]
    pub lstm_hidden: usize,
    /// Hidden size of the locator.
    #[config(default = 64)]
    pub locator_hidden: usize,
    /// Sigma of the truncated-normal location policy (paper table 0.1; its code 0.05): fixed,
    /// or the starting value when [`learn_location_sigma`](Self::learn_location_sigma).
    #[config(default = 0.1)]
    pub location_sigma: f64,
    /// Learn the location policy's sigma: a state-independent log-sigma per coordinate,
    /// starting at `location_sigma`, trained by the location loss at the location learning
    /// rate (as the Gaussian actor's log-std). Off by default (the paper's fixed sigma).
    #[config(default = false)]
    pub learn_location_sigma: bool,
    /// Orthogonal gain of the locator's output layer. 0.01 (the default, CleanRL's actor-head
    /// gain) starts every mean near the centre; the paper's code leaves the layer at
    /// PyTorch's default initialisation.
    #[config(default = 0.01)]
    pub locator_gain: f64,
    /// Quirk of the paper's code, off by default: detach the location LSTM's output before
    /// the locator, so the location loss trains only the locator (spec §5).
    #[config(default = false)]
    pub detach_locator_input: bool,
}

impl GbacConfig {
    /// The paper's Atari GBAC: 3 patches of 40 on a gray 210x160 frame, `h_g` 384.
    pub fn atari(num_actions: usize) -> Self {
        Self::new(
            FrameShape::new(1, 210, 160),
            RetinaConfig::new(40, 3),
            ActionSpec::Discrete(num_actions),
        )
    }

    /// The paper's CarRacing GBAC: 2 patches of 40 on a gray 96x96 frame, `h_g` 512,
    /// 3-dimensional Gaussian actions.
    pub fn car_racing() -> Self {
        Self::new(
            FrameShape::new(1, 96, 96),
            RetinaConfig::new(40, 2),
            ActionSpec::Continuous(3),
        )
        .with_h_g(512)
    }

    /// The native tasks' GBAC (Catch, Cue, Pursuit): `h_g` 64, `h_l` 32, LSTMs of 32, a
    /// locator of 16; it trains in minutes on a CPU.
    ///
    /// ```
    /// use gbac_glimpse::{FrameShape, RetinaConfig};
    /// use gbac_networks::{ActionSpec, GbacConfig};
    ///
    /// let catch = GbacConfig::small(FrameShape::new(1, 48, 32), RetinaConfig::new(12, 2), ActionSpec::Discrete(3));
    /// assert_eq!((catch.h_g, catch.lstm_hidden), (64, 32));
    /// ```
    pub fn small(frame: FrameShape, retina: RetinaConfig, actions: ActionSpec) -> Self {
        Self::new(frame, retina, actions)
            .with_h_g(64)
            .with_h_l(32)
            .with_lstm_hidden(32)
            .with_locator_hidden(16)
    }

    /// The glimpse CNN's configuration.
    pub fn glimpse_cnn(&self) -> CnnConfig {
        CnnConfig::glimpse(&self.retina, self.frame.channels, self.h_g)
    }

    fn validate(&self) -> Result<(), NetworkError> {
        if !(self.location_sigma > 0.0 && self.location_sigma.is_finite()) {
            return Err(NetworkError::Config(format!(
                "location_sigma must be positive, got {}",
                self.location_sigma
            )));
        }
        if !(self.locator_gain > 0.0 && self.locator_gain.is_finite()) {
            return Err(NetworkError::Config(format!(
                "locator_gain must be positive, got {}",
                self.locator_gain
            )));
        }
        if self.actions.head_outputs() == 0 {
            return Err(NetworkError::Config(
                "the action space has no actions".into(),
            ));
        }
        Ok(())
    }

    /// Build from a fixed seed (see [`init_with_rng`](Self::init_with_rng)).
    pub fn init(&self, device: &Device) -> Result<Gbac, NetworkError> {
        self.init_with_rng(&mut crate::default_init_rng(), device)
    }

    /// Build, with weights drawn from `rng` (spec §3 initialisation).
    pub fn init_with_rng<R: Rng + ?Sized>(
        &self,
        rng: &mut R,
        device: &Device,
    ) -> Result<Gbac, NetworkError> {
        self.validate()?;
        let retina = Retina::new(&self.retina, self.frame)?;
        let glimpse = self.glimpse_cnn().init_with_rng(rng, device)?;
        let action_lstm = LstmConfig::new(self.h_g, self.lstm_hidden).init_with_rng(rng, device);
        let heads = ActorCritic::new(self.lstm_hidden, self.actions, rng, device);
        let merged = self.h_g + self.h_l;
        let location = LocationNetwork {
            location_fc: linear(2, self.h_l, RELU_GAIN, rng, device),
            what: linear(self.h_g, merged, RELU_GAIN, rng, device),
            where_: linear(self.h_l, merged, RELU_GAIN, rng, device),
            lstm: LstmConfig::new(merged, self.lstm_hidden).init_with_rng(rng, device),
            locator_hidden: linear(
                self.lstm_hidden,
                self.locator_hidden,
                RELU_GAIN,
                rng,
                device,
            ),
            locator_out: linear(self.locator_hidden, 2, self.locator_gain, rng, device),
            log_sigma: self.learn_location_sigma.then(|| {
                let ln = self.location_sigma.ln() as f32;
                Param::from_tensor(Tensor::from_floats([ln, ln], device))
            }),
        };
        Ok(Gbac {
            glimpse,
            action_lstm,
            heads,
            location,
            retina,
            config: GbacSettings {
                sigma: self.location_sigma,
                detach_locator_input: self.detach_locator_input,
                description: format!(
                    "GBAC {}p x {} on {}, h_g {}, h_l {}, LSTM {}, actions {:?}",
                    self.retina.num_patches,
                    self.retina.glimpse_size,
                    self.frame,
                    self.h_g,
                    self.h_l,
                    self.lstm_hidden,
                    self.actions
                ),
                cnn: self.glimpse_cnn(),
            },
        })
    }
}

/// The location network: location features, the what/where merge, the location LSTM and
/// the locator. All but the merge train at the location learning rate
/// ([`Agent::location_param_ids`]).
#[derive(Module, Debug)]
pub struct LocationNetwork {
    /// `l_{t-1} -> l_out`, `2 -> h_l`.
    pub location_fc: Linear,
    /// `k_t -> h_g + h_l` ("what").
    pub what: Linear,
    /// `l_out -> h_g + h_l` ("where").
    pub where_: Linear,
    /// The location LSTM on `g_t`.
    pub lstm: FusedLstm,
    /// Locator hidden layer `128 -> 64`.
    pub locator_hidden: Linear,
    /// Locator output `64 -> 2` (then tanh).
    pub locator_out: Linear,
    /// The learned log-sigma per coordinate `[2]`, when the sigma is learned.
    pub log_sigma: Option<Param<Tensor<1>>>,
}

impl LocationNetwork {
    /// `g_t` from glimpse features `[N, h_g]` (detached: the location loss does not reach the
    /// glimpse CNN) and previous locations `[N, 2]`: `[N, h_g + h_l]`.
    fn merge(&self, k: Tensor<2>, previous: Tensor<2>) -> Tensor<2> {
        let l_out = relu(self.location_fc.forward(previous));
        relu(
            self.what
                .forward(k.detach())
                .add(self.where_.forward(l_out)),
        )
    }

    /// `mu_t` from the location LSTM's hidden states `[N, 128]`: `[N, 2]`.
    fn locate(&self, h: Tensor<2>, detach: bool) -> Tensor<2> {
        let h = if detach { h.detach() } else { h };
        self.locator_out
            .forward(relu(self.locator_hidden.forward(h)))
            .tanh()
    }
}

#[derive(Debug, Clone)]
struct GbacSettings {
    sigma: f64,
    detach_locator_input: bool,
    description: String,
    cnn: CnnConfig,
}

/// The GBAC model (see [`GbacConfig`]); drive it through [`Agent`].
#[derive(Module, Debug)]
pub struct Gbac {
    /// Glimpse network: CNN and FC to `h_g`.
    pub glimpse: Cnn,
    /// Action network's LSTM.
    pub action_lstm: FusedLstm,
    /// Actor and critic on the action LSTM.
    pub heads: ActorCritic,
    /// Location network.
    pub location: LocationNetwork,
    #[module(skip)]
    retina: Retina,
    #[module(skip)]
    config: GbacSettings,
}

impl Gbac {
    /// The retina this model glimpses with.
    pub fn retina(&self) -> &Retina {
        &self.retina
    }

    /// The location policy's sigma per coordinate `[row, col]`: the fixed one, or the
    /// learned one now.
    pub fn location_sigma(&self) -> [f64; 2] {
        match &self.location.log_sigma {
            Some(p) => {
                let v: Vec<f32> = p.val().into_data().try_into_vec().expect("f32 log-sigma");
                [f64::from(v[0]).exp(), f64::from(v[1]).exp()]
            }
            None => [self.config.sigma; 2],
        }
    }

    fn device(&self) -> Device {
        device_of(&self.heads.critic)
    }

    /// The action path of one step: where each frame is glimpsed (centre on a start), the
    /// glimpse features and the action LSTM's new state.
    fn action_step(
        &self,
        frames: Frames<'_>,
        dones: &[bool],
        state: &RecurrentState,
    ) -> Result<ActionStep, NetworkError> {
        let n = dones.len();
        check_len("state.lstm", state.lstm.len(), 2)?;
        check_len("state.location", state.location.len(), n)?;
        let device = self.device();
        let glimpse_at: Vec<[f32; 2]> = state
            .location
            .iter()
            .zip(dones)
            .map(|(&l, &d)| if d { [0.0, 0.0] } else { l })
            .collect();
        let k = glimpse_features(&self.retina, &self.glimpse, frames, &glimpse_at, &device)?;
        let action_state = self
            .action_lstm
            .step(k.clone(), state.lstm[0].clone(), dones);
        Ok(ActionStep {
            glimpse_at,
            k,
            action_state,
        })
    }

    /// One step's tensors: `[N, A + 1 + 2]` columns (actor, value, mu) and the new states.
    fn step(
        &self,
        frames: Frames<'_>,
        dones: &[bool],
        state: &RecurrentState,
    ) -> Result<StepTensors, NetworkError> {
        let ActionStep {
            glimpse_at,
            k,
            action_state,
        } = self.action_step(frames, dones, state)?;
        let previous = locations_tensor(&glimpse_at, &self.device());
        let g = self.location.merge(k, previous);
        let location_state = self.location.lstm.step(g, state.lstm[1].clone(), dones);
        let mu = self
            .location
            .locate(location_state.h.clone(), self.config.detach_locator_input);
        let columns = Tensor::cat(
            vec![self.heads.rollout_columns(action_state.h.clone()), mu],
            1,
        );
        Ok((columns, glimpse_at, action_state, location_state))
    }
}

/// What [`Gbac::action_step`] computes.
struct ActionStep {
    glimpse_at: Vec<[f32; 2]>,
    k: Tensor<2>,
    action_state: LstmState,
}

/// Glimpse features `[N, h_g]`: `frames` `[N, C, H, W]` glimpsed by `retina` at `locations`
/// and encoded by the glimpse network `cnn` (GBAC's and PPO Random's).
pub(crate) fn glimpse_features(
    retina: &Retina,
    cnn: &Cnn,
    frames: Frames<'_>,
    locations: &[[f32; 2]],
    device: &Device,
) -> Result<Tensor<2>, NetworkError> {
    let n = locations.len();
    frames.check(n, retina.frame_shape())?;
    let mut out = vec![0.0f32; retina.output_len(n)];
    match frames {
        Frames::U8(f) => retina.par_extract_into(f, locations, &mut out)?,
        Frames::F32(f) => retina.par_extract_into(f, locations, &mut out)?,
    }
    let [c, g, _] = retina.glimpse_shape();
    Ok(cnn.forward_host(Frames::F32(&out), [n, c, g, g], device))
}

/// One step's outputs: head columns `[N, A + 1 + 2]`, where each frame was glimpsed, and the
/// action and location LSTM states after the step.
type StepTensors = (Tensor<2>, Vec<[f32; 2]>, LstmState, LstmState);

/// `[N, 2]` tensor of locations.
fn locations_tensor(locations: &[[f32; 2]], device: &Device) -> Tensor<2> {
    let flat: Vec<f32> = locations.iter().flatten().copied().collect();
    Tensor::from_data(TensorData::new(flat, [locations.len(), 2]), device)
}

impl Agent for Gbac {
    fn frame_shape(&self) -> FrameShape {
        self.retina.frame_shape()
    }

    fn action_spec(&self) -> ActionSpec {
        self.heads.spec()
    }

    fn has_location_policy(&self) -> bool {
        true
    }

    fn has_retina(&self) -> bool {
        true
    }

    fn location_policy_sigma(&self) -> Option<[f64; 2]> {
        Some(self.location_sigma())
    }

    fn initial_state(&self, num_envs: usize) -> RecurrentState {
        let device = self.device();
        let h = self.action_lstm.d_hidden();
        RecurrentState {
            lstm: vec![
                LstmState::zeros(num_envs, h, &device),
                LstmState::zeros(num_envs, self.location.lstm.d_hidden(), &device),
            ],
            location: vec![[0.0, 0.0]; num_envs],
        }
    }

    fn act<R: Rng + ?Sized>(
        &self,
        frames: Frames<'_>,
        dones: &[bool],
        state: &RecurrentState,
        mode: ActMode,
        rng: &mut R,
    ) -> Result<Act, NetworkError> {
        let n = dones.len();
        let (columns, glimpse_at, action_state, location_state) =
            self.step(frames, dones, state)?;
        let rows = read_rows(columns, self.heads.log_std_host());
        let (actions, action_log_probs, values) = self.heads.choose(&rows, n, mode, rng);
        let a = self.heads.spec().head_outputs();
        let sigma = self.location_sigma();
        let mut locations = Vec::with_capacity(n);
        let mut location_log_probs = Vec::with_capacity(n);
        for i in 0..n {
            let mu = &rows.values[i * rows.cols + a + 1..i * rows.cols + a + 3];
            let mut l = [0.0f32; 2];
            let mut lp = 0.0f64;
            for d in 0..2 {
                let tn = TruncatedNormal::new(f64::from(mu[d]), sigma[d], -1.0, 1.0)
                    .expect("tanh keeps mu finite and sigma is positive");
                let x = match mode {
                    ActMode::Sample => tn.sample(rng),
                    ActMode::Greedy => f64::from(mu[d]),
                } as f32;
                l[d] = x;
                lp += tn.log_prob(f64::from(x));
            }
            locations.push(l);
            location_log_probs.push(lp as f32);
        }
        Ok(Act {
            actions,
            action_log_probs,
            values,
            glimpse_locations: Some(glimpse_at),
            locations: Some(locations.clone()),
            location_log_probs: Some(location_log_probs),
            state: RecurrentState {
                lstm: vec![action_state, location_state],
                location: locations,
            },
        })
    }

    fn value(
        &self,
        frames: Frames<'_>,
        dones: &[bool],
        state: &RecurrentState,
    ) -> Result<Vec<f32>, NetworkError> {
        // The critic reads the action LSTM only: the location network is not run.
        let step = self.action_step(frames, dones, state)?;
        Ok(self.heads.value_host(step.action_state.h))
    }

    fn evaluate(&self, batch: &SequenceBatch<'_>) -> Result<Evaluation, NetworkError> {
        let (t, b) = (batch.num_steps, batch.num_envs);
        let n = t * b;
        check_len("dones", batch.dones.len(), n)?;
        check_len("initial_state.lstm", batch.initial_state.lstm.len(), 2)?;
        let glimpse_at = batch.glimpse_locations.ok_or_else(|| {
            NetworkError::Config("GBAC needs the stored glimpse locations".into())
        })?;
        let chosen = batch
            .locations
            .ok_or_else(|| NetworkError::Config("GBAC needs the stored chosen locations".into()))?;
        check_len("glimpse_locations", glimpse_at.len(), n)?;
        check_len("locations", chosen.len(), n)?;
        let device = self.device();

        let k = glimpse_features(
            &self.retina,
            &self.glimpse,
            batch.frames,
            glimpse_at,
            &device,
        )?;
        let (h_action, _) =
            self.action_lstm
                .sequence(k.clone(), batch.initial_state.lstm[0].clone(), batch.dones);
        let (action_log_probs, action_entropy, values) =
            self.heads.evaluate(h_action, batch.actions)?;
        let g = self
            .location
            .merge(k, locations_tensor(glimpse_at, &device));
        let (h_location, _) =
            self.location
                .lstm
                .sequence(g, batch.initial_state.lstm[1].clone(), batch.dones);
        let mu = self
            .location
            .locate(h_location, self.config.detach_locator_input);
        let dist = match &self.location.log_sigma {
            Some(log_sigma) => {
                let log_sigma = log_sigma.val().reshape([1, 2]).expand([n, 2]);
                TruncatedNormalTensor::with_log_sigma(mu, log_sigma, -1.0, 1.0)
            }
            None => TruncatedNormalTensor::new(mu, self.config.sigma, -1.0, 1.0),
        };
        let location_log_probs = dist
            .log_prob(locations_tensor(chosen, &device))
            .sum_dim(1)
            .reshape([n]);
        let location_entropy = dist.entropy().sum_dim(1).reshape([n]);
        Ok(Evaluation {
            action_log_probs,
            action_entropy,
            values,
            location_log_probs: Some(location_log_probs),
            location_entropy: Some(location_entropy),
        })
    }

    fn summary(&self) -> ModelSummary {
        let mut s = ModelSummary::new(self.config.description.clone());
        s.push_retina(&self.retina);
        s.push_cnn("glimpse", &self.glimpse, &self.config.cnn);
        let h = self.action_lstm.d_hidden();
        s.push("action.lstm", vec![h], &self.action_lstm);
        s.push_heads("action", &self.heads);
        let loc = &self.location;
        s.push(
            "location.fc",
            vec![loc.location_fc.weight.dims()[1]],
            &loc.location_fc,
        );
        s.push("location.what", vec![loc.what.weight.dims()[1]], &loc.what);
        s.push(
            "location.where",
            vec![loc.where_.weight.dims()[1]],
            &loc.where_,
        );
        s.push("location.lstm", vec![loc.lstm.d_hidden()], &loc.lstm);
        s.push(
            "location.locator1",
            vec![loc.locator_hidden.weight.dims()[1]],
            &loc.locator_hidden,
        );
        s.push("location.locator2", vec![2], &loc.locator_out);
        if let Some(log_sigma) = &loc.log_sigma {
            s.push("location.log_sigma", vec![2], log_sigma);
        }
        s
    }

    /// The location FC, the location LSTM, the locator and the learned log-sigma, as in the
    /// paper's code (spec §5); the what/where merge layers train with the main parameters
    /// (they get gradient from the location loss only).
    fn location_param_ids(&self) -> Vec<ParamId> {
        let loc = &self.location;
        let mut ids = param_ids(&loc.location_fc);
        ids.extend(param_ids(&loc.lstm));
        ids.extend(param_ids(&loc.locator_hidden));
        ids.extend(param_ids(&loc.locator_out));
        if let Some(log_sigma) = &loc.log_sigma {
            ids.push(log_sigma.id);
        }
        ids
    }
}
