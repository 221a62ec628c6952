//! The paper's baselines (spec §4), trained by the same PPO through the same [`Agent`]
//! interface: PPO (CNN on 4 stacked frames), PPO+LSTM (CNN on one frame, LSTM 512 -> 128) and
//! PPO Random (GBAC's glimpse network and an LSTM on glimpses at uniformly random locations,
//! no location policy).

use burn::config::Config;
use burn::module::Module;
use burn::tensor::{Device, Tensor};
use gbac_glimpse::{FrameShape, Retina, RetinaConfig};
use rand::{Rng, RngExt};

use crate::NetworkError;
use crate::agent::{
    Act, ActMode, ActionSpec, Agent, Evaluation, Frames, RecurrentState, SequenceBatch, check_len,
    device_of,
};
use crate::cnn::{Cnn, CnnConfig, ConvLayer, small_frame_conv_layout};
use crate::gbac::{GbacConfig, glimpse_features};
use crate::heads::ActorCritic;
use crate::lstm::{FusedLstm, LstmConfig, LstmState};
use crate::summary::ModelSummary;

/// An LSTM with actor and critic heads on its hidden state: the recurrent core PPO+LSTM and
/// PPO Random share.
#[derive(Module, Debug)]
pub struct RecurrentCore {
    /// The LSTM.
    pub lstm: FusedLstm,
    /// Actor and critic.
    pub heads: ActorCritic,
}

impl RecurrentCore {
    fn new<R: Rng + ?Sized>(
        d_in: usize,
        hidden: usize,
        actions: ActionSpec,
        rng: &mut R,
        device: &Device,
    ) -> Self {
        Self {
            lstm: LstmConfig::new(d_in, hidden).init_with_rng(rng, device),
            heads: ActorCritic::new(hidden, actions, rng, device),
        }
    }

    fn initial_state(&self, n: usize) -> RecurrentState {
        RecurrentState {
            lstm: vec![LstmState::zeros(
                n,
                self.lstm.d_hidden(),
                &device_of(&self.heads.critic),
            )],
            location: Vec::new(),
        }
    }

    /// The LSTM's state after one step on features `[N, d]`.
    fn step(
        &self,
        features: Tensor<2>,
        dones: &[bool],
        state: &RecurrentState,
    ) -> Result<LstmState, NetworkError> {
        check_len("state.lstm", state.lstm.len(), 1)?;
        Ok(self.lstm.step(features, state.lstm[0].clone(), dones))
    }

    fn act<R: Rng + ?Sized>(
        &self,
        features: Tensor<2>,
        dones: &[bool],
        state: &RecurrentState,
        mode: ActMode,
        rng: &mut R,
        glimpse_locations: Option<Vec<[f32; 2]>>,
    ) -> Result<Act, NetworkError> {
        let s = self.step(features, dones, state)?;
        let (actions, action_log_probs, values) = self.heads.act(s.h.clone(), mode, rng);
        Ok(Act {
            actions,
            action_log_probs,
            values,
            glimpse_locations,
            locations: None,
            location_log_probs: None,
            state: RecurrentState {
                lstm: vec![s],
                location: Vec::new(),
            },
        })
    }

    fn value(
        &self,
        features: Tensor<2>,
        dones: &[bool],
        state: &RecurrentState,
    ) -> Result<Vec<f32>, NetworkError> {
        Ok(self.heads.value_host(self.step(features, dones, state)?.h))
    }

    fn evaluate(
        &self,
        features: Tensor<2>,
        batch: &SequenceBatch<'_>,
    ) -> Result<Evaluation, NetworkError> {
        check_len("dones", batch.dones.len(), batch.len())?;
        check_len("initial_state.lstm", batch.initial_state.lstm.len(), 1)?;
        let (h, _) = self
            .lstm
            .sequence(features, batch.initial_state.lstm[0].clone(), batch.dones);
        let (action_log_probs, action_entropy, values) = self.heads.evaluate(h, batch.actions)?;
        Ok(Evaluation {
            action_log_probs,
            action_entropy,
            values,
            location_log_probs: None,
            location_entropy: None,
        })
    }

    fn summarise(&self, s: &mut ModelSummary) {
        s.push("lstm", vec![self.lstm.d_hidden()], &self.lstm);
        s.push_heads("", &self.heads);
    }
}

/// A frame CNN's features `[N, d]` of `n` frames of `frame`.
fn frame_features(
    cnn: &Cnn,
    frame: FrameShape,
    frames: Frames<'_>,
    n: usize,
    device: &Device,
) -> Result<Tensor<2>, NetworkError> {
    frames.check(n, frame)?;
    Ok(cnn.forward_host(
        frames,
        [n, frame.channels, frame.height, frame.width],
        device,
    ))
}

/// Configuration of [`Ppo`]: a frame CNN on a stack of frames, FC 512, actor and critic.
///
/// ```
/// use gbac_networks::{ActionSpec, Agent, PpoConfig};
///
/// let model = PpoConfig::atari(6).init(&burn::tensor::Device::flex()).unwrap();
/// assert_eq!(model.frame_shape().channels, 4);
/// ```
#[derive(Config, Debug)]
pub struct PpoConfig {
    /// The stacked frames: channels are the stack (4 in the paper).
    pub frame: FrameShape,
    /// The actor's action space.
    pub actions: ActionSpec,
    /// Features out of the CNN's FC.
    #[config(default = 512)]
    pub hidden: usize,
    /// Conv layers instead of [`frame_conv_layout`](crate::cnn::frame_conv_layout)'s choice (small native tasks).
    #[config(default = "None")]
    pub layers: Option<Vec<ConvLayer>>,
}

impl PpoConfig {
    /// CleanRL's `ppo_atari`: 4 stacked gray 84x84 frames, Nature-DQN's CNN, FC 512.
    pub fn atari(num_actions: usize) -> Self {
        Self::new(
            FrameShape::new(4, 84, 84),
            ActionSpec::Discrete(num_actions),
        )
    }

    /// The native tasks' PPO: [`small_frame_conv_layout`], FC 64.
    pub fn small(frame: FrameShape, actions: ActionSpec) -> Self {
        Self::new(frame, actions)
            .with_layers(Some(small_frame_conv_layout()))
            .with_hidden(64)
    }

    /// The CNN's configuration ([`frame_conv_layout`](crate::cnn::frame_conv_layout) for the frame size).
    pub fn cnn(&self) -> CnnConfig {
        CnnConfig::frame(self.frame, self.layers.as_deref(), self.hidden)
    }

    /// Build from a fixed seed.
    pub fn init(&self, device: &Device) -> Result<Ppo, NetworkError> {
        self.init_with_rng(&mut crate::default_init_rng(), device)
    }

    /// Build, with weights drawn from `rng`.
    pub fn init_with_rng<R: Rng + ?Sized>(
        &self,
        rng: &mut R,
        device: &Device,
    ) -> Result<Ppo, NetworkError> {
        let cnn_config = self.cnn();
        let cnn = cnn_config.init_with_rng(rng, device)?;
        let heads = ActorCritic::new(self.hidden, self.actions, rng, device);
        Ok(Ppo {
            cnn,
            heads,
            frame: self.frame,
            cnn_config,
        })
    }
}

/// PPO's feed-forward model (see [`PpoConfig`]).
#[derive(Module, Debug)]
pub struct Ppo {
    /// The frame CNN.
    pub cnn: Cnn,
    /// Actor and critic.
    pub heads: ActorCritic,
    #[module(skip)]
    frame: FrameShape,
    #[module(skip)]
    cnn_config: CnnConfig,
}

impl Ppo {
    fn features(&self, frames: Frames<'_>, n: usize) -> Result<Tensor<2>, NetworkError> {
        frame_features(
            &self.cnn,
            self.frame,
            frames,
            n,
            &device_of(&self.heads.critic),
        )
    }
}

impl Agent for Ppo {
    fn frame_shape(&self) -> FrameShape {
        self.frame
    }

    fn action_spec(&self) -> ActionSpec {
        self.heads.spec()
    }

    fn initial_state(&self, _num_envs: usize) -> RecurrentState {
        RecurrentState::default()
    }

    fn act<R: Rng + ?Sized>(
        &self,
        frames: Frames<'_>,
        dones: &[bool],
        _state: &RecurrentState,
        mode: ActMode,
        rng: &mut R,
    ) -> Result<Act, NetworkError> {
        let features = self.features(frames, dones.len())?;
        let (actions, action_log_probs, values) = self.heads.act(features, mode, rng);
        Ok(Act {
            actions,
            action_log_probs,
            values,
            glimpse_locations: None,
            locations: None,
            location_log_probs: None,
            state: RecurrentState::default(),
        })
    }

    fn value(
        &self,
        frames: Frames<'_>,
        dones: &[bool],
        _state: &RecurrentState,
    ) -> Result<Vec<f32>, NetworkError> {
        Ok(self.heads.value_host(self.features(frames, dones.len())?))
    }

    fn evaluate(&self, batch: &SequenceBatch<'_>) -> Result<Evaluation, NetworkError> {
        let features = self.features(batch.frames, batch.len())?;
        let (action_log_probs, action_entropy, values) =
            self.heads.evaluate(features, batch.actions)?;
        Ok(Evaluation {
            action_log_probs,
            action_entropy,
            values,
            location_log_probs: None,
            location_entropy: None,
        })
    }

    fn summary(&self) -> ModelSummary {
        let f = self.frame;
        let mut s = ModelSummary::new(format!(
            "PPO on {f}, FC {}, actions {:?}",
            self.cnn_config.d_output,
            self.heads.spec()
        ));
        s.push_cnn("cnn", &self.cnn, &self.cnn_config);
        s.push_heads("", &self.heads);
        s
    }
}

/// Configuration of [`PpoLstm`]: a frame CNN on one frame, FC 512, LSTM 128, heads
/// (CleanRL's `ppo_atari_lstm`).
///
/// ```
/// use gbac_networks::{Agent, PpoLstmConfig};
///
/// let model = PpoLstmConfig::atari(6).init(&burn::tensor::Device::flex()).unwrap();
/// assert_eq!(model.summary().total(), 2_031_175);
/// ```
#[derive(Config, Debug)]
pub struct PpoLstmConfig {
    /// The frame (one gray frame: 1 channel).
    pub frame: FrameShape,
    /// The actor's action space.
    pub actions: ActionSpec,
    /// Features out of the CNN's FC.
    #[config(default = 512)]
    pub hidden: usize,
    /// LSTM hidden size.
    #[config(default = 128)]
    pub lstm_hidden: usize,
    /// Conv layers instead of [`frame_conv_layout`](crate::cnn::frame_conv_layout)'s choice (small native tasks).
    #[config(default = "None")]
    pub layers: Option<Vec<ConvLayer>>,
}

impl PpoLstmConfig {
    /// PPO+LSTM on the full gray 210x160 Atari frame.
    pub fn atari(num_actions: usize) -> Self {
        Self::new(
            FrameShape::new(1, 210, 160),
            ActionSpec::Discrete(num_actions),
        )
    }

    /// The native tasks' PPO+LSTM: [`small_frame_conv_layout`], FC 64, LSTM 32.
    pub fn small(frame: FrameShape, actions: ActionSpec) -> Self {
        Self::new(frame, actions)
            .with_layers(Some(small_frame_conv_layout()))
            .with_hidden(64)
            .with_lstm_hidden(32)
    }

    /// The CNN's configuration.
    pub fn cnn(&self) -> CnnConfig {
        CnnConfig::frame(self.frame, self.layers.as_deref(), self.hidden)
    }

    /// Build from a fixed seed.
    pub fn init(&self, device: &Device) -> Result<PpoLstm, NetworkError> {
        self.init_with_rng(&mut crate::default_init_rng(), device)
    }

    /// Build, with weights drawn from `rng`.
    pub fn init_with_rng<R: Rng + ?Sized>(
        &self,
        rng: &mut R,
        device: &Device,
    ) -> Result<PpoLstm, NetworkError> {
        let cnn_config = self.cnn();
        let cnn = cnn_config.init_with_rng(rng, device)?;
        let core = RecurrentCore::new(self.hidden, self.lstm_hidden, self.actions, rng, device);
        Ok(PpoLstm {
            cnn,
            core,
            frame: self.frame,
            cnn_config,
        })
    }
}

/// PPO+LSTM (see [`PpoLstmConfig`]).
#[derive(Module, Debug)]
pub struct PpoLstm {
    /// The frame CNN.
    pub cnn: Cnn,
    /// LSTM and heads.
    pub core: RecurrentCore,
    #[module(skip)]
    frame: FrameShape,
    #[module(skip)]
    cnn_config: CnnConfig,
}

impl PpoLstm {
    fn features(&self, frames: Frames<'_>, n: usize) -> Result<Tensor<2>, NetworkError> {
        frame_features(
            &self.cnn,
            self.frame,
            frames,
            n,
            &device_of(&self.core.heads.critic),
        )
    }
}

impl Agent for PpoLstm {
    fn frame_shape(&self) -> FrameShape {
        self.frame
    }

    fn action_spec(&self) -> ActionSpec {
        self.core.heads.spec()
    }

    fn initial_state(&self, num_envs: usize) -> RecurrentState {
        self.core.initial_state(num_envs)
    }

    fn act<R: Rng + ?Sized>(
        &self,
        frames: Frames<'_>,
        dones: &[bool],
        state: &RecurrentState,
        mode: ActMode,
        rng: &mut R,
    ) -> Result<Act, NetworkError> {
        let features = self.features(frames, dones.len())?;
        self.core.act(features, dones, state, mode, rng, None)
    }

    fn value(
        &self,
        frames: Frames<'_>,
        dones: &[bool],
        state: &RecurrentState,
    ) -> Result<Vec<f32>, NetworkError> {
        let features = self.features(frames, dones.len())?;
        self.core.value(features, dones, state)
    }

    fn evaluate(&self, batch: &SequenceBatch<'_>) -> Result<Evaluation, NetworkError> {
        let features = self.features(batch.frames, batch.len())?;
        self.core.evaluate(features, batch)
    }

    fn summary(&self) -> ModelSummary {
        let f = self.frame;
        let mut s = ModelSummary::new(format!(
            "PPO+LSTM on {f}, FC {}, LSTM {}, actions {:?}",
            self.cnn_config.d_output,
            self.core.lstm.d_hidden(),
            self.core.heads.spec()
        ));
        s.push_cnn("cnn", &self.cnn, &self.cnn_config);
        self.core.summarise(&mut s);
        s
    }
}

/// Configuration of [`PpoRandom`]: GBAC's retina and glimpse network, an LSTM and heads; the
/// glimpse goes to a uniformly random location every step.
///
/// ```
/// use gbac_networks::{Agent, PpoRandomConfig};
///
/// let model = PpoRandomConfig::atari(6).init(&burn::tensor::Device::flex()).unwrap();
/// assert!(model.has_retina() && !model.has_location_policy());
/// ```
#[derive(Config, Debug)]
pub struct PpoRandomConfig {
    /// The frames the retina reads.
    pub frame: FrameShape,
    /// The retina: glimpse size `g`, patches `P`, scale between patches.
    pub retina: RetinaConfig,
    /// The actor's action space.
    pub actions: ActionSpec,
    /// Glimpse features `h_g`.
    #[config(default = 384)]
    pub h_g: usize,
    /// LSTM hidden size.
    #[config(default = 128)]
    pub lstm_hidden: usize,
    /// A control, not the paper's baseline: glimpse every frame at this `[row, col]` instead
    /// of a random location (e.g. where the target is known to be, for the action learner's
    /// own ceiling with a glimpse that always sees it).
    #[config(default = "None")]
    pub fixed_location: Option<[f32; 2]>,
}

/// PPO Random's glimpse features in the paper's code: its glimpse network ends in an FC of
/// 512 on every game (GBAC's `h_g` is 384 on Atari).
pub const PAPER_RANDOM_H_G: usize = 512;

impl PpoRandomConfig {
    /// The paper code's PPO Random on Atari: 3 patches of 40 on the gray 210x160 frame,
    /// GBAC's glimpse CNN ending in an FC of [`PAPER_RANDOM_H_G`], an LSTM of 128.
    ///
    /// ```
    /// use gbac_networks::{GbacConfig, PpoRandomConfig};
    ///
    /// assert_eq!(PpoRandomConfig::atari(6).h_g, 512);
    /// assert_eq!(PpoRandomConfig::matching(&GbacConfig::atari(6)).h_g, 384);
    /// ```
    pub fn atari(num_actions: usize) -> Self {
        Self::matching(&GbacConfig::atari(num_actions)).with_h_g(PAPER_RANDOM_H_G)
    }

    /// The comparison for `gbac`: its frame, retina, action space, glimpse features and
    /// LSTM size, with random glimpses in place of the location policy. Every GBAC preset
    /// has its PPO Random this way.
    ///
    /// ```
    /// use gbac_networks::{GbacConfig, PpoRandomConfig};
    ///
    /// let random = PpoRandomConfig::matching(&GbacConfig::car_racing());
    /// assert_eq!((random.h_g, random.retina.num_patches), (512, 2));
    /// ```
    pub fn matching(gbac: &GbacConfig) -> Self {
        Self::new(gbac.frame, gbac.retina, gbac.actions)
            .with_h_g(gbac.h_g)
            .with_lstm_hidden(gbac.lstm_hidden)
    }

    /// The glimpse CNN's configuration.
    pub fn glimpse_cnn(&self) -> CnnConfig {
        CnnConfig::glimpse(&self.retina, self.frame.channels, self.h_g)
    }

    /// Build from a fixed seed.
    pub fn init(&self, device: &Device) -> Result<PpoRandom, NetworkError> {
        self.init_with_rng(&mut crate::default_init_rng(), device)
    }

    /// Build, with weights drawn from `rng`.
    pub fn init_with_rng<R: Rng + ?Sized>(
        &self,
        rng: &mut R,
        device: &Device,
    ) -> Result<PpoRandom, NetworkError> {
        let retina = Retina::new(&self.retina, self.frame)?;
        let cnn_config = self.glimpse_cnn();
        let glimpse = cnn_config.init_with_rng(rng, device)?;
        if let Some(l) = self.fixed_location
            && !l.iter().all(|v| (-1.0..=1.0).contains(v))
        {
            return Err(NetworkError::Config(format!(
                "fixed_location must lie in [-1, 1]^2, got {l:?}"
            )));
        }
        let core = RecurrentCore::new(self.h_g, self.lstm_hidden, self.actions, rng, device);
        Ok(PpoRandom {
            glimpse,
            core,
            retina,
            cnn_config,
            fixed_location: self.fixed_location,
        })
    }
}

/// PPO Random (see [`PpoRandomConfig`]).
#[derive(Module, Debug)]
pub struct PpoRandom {
    /// Glimpse network.
    pub glimpse: Cnn,
    /// LSTM and heads.
    pub core: RecurrentCore,
    #[module(skip)]
    retina: Retina,
    #[module(skip)]
    cnn_config: CnnConfig,
    #[module(skip)]
    fixed_location: Option<[f32; 2]>,
}

impl PpoRandom {
    fn features(
        &self,
        frames: Frames<'_>,
        locations: &[[f32; 2]],
    ) -> Result<Tensor<2>, NetworkError> {
        let device = device_of(&self.core.heads.critic);
        glimpse_features(&self.retina, &self.glimpse, frames, locations, &device)
    }
}

impl Agent for PpoRandom {
    fn frame_shape(&self) -> FrameShape {
        self.retina.frame_shape()
    }

    fn action_spec(&self) -> ActionSpec {
        self.core.heads.spec()
    }

    fn has_retina(&self) -> bool {
        true
    }

    fn initial_state(&self, num_envs: usize) -> RecurrentState {
        self.core.initial_state(num_envs)
    }

    /// Glimpses each frame at a fresh uniform location in `[-1, 1]^2` drawn from `rng` (at
    /// the fixed location, when one is configured).
    fn act<R: Rng + ?Sized>(
        &self,
        frames: Frames<'_>,
        dones: &[bool],
        state: &RecurrentState,
        mode: ActMode,
        rng: &mut R,
    ) -> Result<Act, NetworkError> {
        let locations: Vec<[f32; 2]> = (0..dones.len())
            .map(|_| match self.fixed_location {
                Some(l) => l,
                None => [
                    rng.random_range(-1.0f32..=1.0),
                    rng.random_range(-1.0f32..=1.0),
                ],
            })
            .collect();
        let features = self.features(frames, &locations)?;
        self.core
            .act(features, dones, state, mode, rng, Some(locations))
    }

    /// Values at the centre location (the critic's bootstrap needs no random draw), or at
    /// the fixed location.
    fn value(
        &self,
        frames: Frames<'_>,
        dones: &[bool],
        state: &RecurrentState,
    ) -> Result<Vec<f32>, NetworkError> {
        let at = self.fixed_location.unwrap_or([0.0, 0.0]);
        let features = self.features(frames, &vec![at; dones.len()])?;
        self.core.value(features, dones, state)
    }

    fn evaluate(&self, batch: &SequenceBatch<'_>) -> Result<Evaluation, NetworkError> {
        let at = batch.glimpse_locations.ok_or_else(|| {
            NetworkError::Config("PPO Random needs the stored glimpse locations".into())
        })?;
        check_len("glimpse_locations", at.len(), batch.len())?;
        let features = self.features(batch.frames, at)?;
        self.core.evaluate(features, batch)
    }

    fn summary(&self) -> ModelSummary {
        let f = self.retina.frame_shape();
        let r = self.retina.config();
        let mut s = ModelSummary::new(format!(
            "PPO Random {}p x {} on {f}, h_g {}, LSTM {}, actions {:?}",
            r.num_patches,
            r.glimpse_size,
            self.cnn_config.d_output,
            self.core.lstm.d_hidden(),
            self.core.heads.spec()
        ));
        s.push_retina(&self.retina);
        s.push_cnn("glimpse", &self.glimpse, &self.cnn_config);
        self.core.summarise(&mut s);
        s
    }
}
