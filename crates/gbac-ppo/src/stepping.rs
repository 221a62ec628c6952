//! One step of the envs under a model: observe, act, step, mark the episodes that start.
//! The trainer's rollout and the test episodes both step through [`act_and_step`].

use std::ops::Range;
use std::time::Instant;

use gbac_envs::wrappers::ObservationNormalizer;
use gbac_envs::{EpisodeStats, VecEnv, VecStep};
use gbac_networks::{Act, ActMode, Agent, Frames, RecurrentState};
use rand::Rng;

use crate::PpoError;

/// The frames a model reads: the envs' own `u8` frames, or their copy normalised per pixel
/// (CarRacing's observation normalisation).
///
/// ```
/// use gbac_ppo::Observer;
/// use gbac_networks::Frames;
///
/// let raw = [0u8, 255];
/// assert!(matches!(Observer::raw().frames(&raw), Frames::U8(_)));
/// ```
#[derive(Debug, Clone, Default)]
pub struct Observer {
    norm: Option<ObservationNormalizer>,
    buf: Vec<f32>,
}

impl Observer {
    /// The envs' frames as they are.
    pub fn raw() -> Self {
        Self::default()
    }

    /// Frames normalised by `norm` (call [`observe`](Self::observe) after each step).
    pub fn new(norm: Option<ObservationNormalizer>) -> Self {
        Self {
            norm,
            buf: Vec::new(),
        }
    }

    /// Takes in the envs' current frames (`n` of them): with a normaliser, refreshes the
    /// normalised copy, counting the frames in its statistics when `update`.
    pub fn observe(&mut self, raw: &[u8], n: usize, update: bool) {
        if let Some(norm) = &mut self.norm {
            self.buf.resize(raw.len(), 0.0);
            norm.normalize(raw, n, update, &mut self.buf);
        }
    }

    /// Takes in the new frames `raw` of the envs `part` of `n` (a batch stepped in parts):
    /// as [`observe`](Self::observe) of those envs alone, the others' normalised frames
    /// left as they are. Statistics updated part by part differ from a whole batch's update
    /// in float rounding only.
    pub fn observe_part(&mut self, raw: &[u8], part: Range<usize>, n: usize, update: bool) {
        if let Some(norm) = &mut self.norm {
            let frame_len = raw.len() / part.len().max(1);
            self.buf.resize(n * frame_len, 0.0);
            let out = &mut self.buf[part.start * frame_len..part.end * frame_len];
            norm.normalize(raw, part.len(), update, out);
        }
    }

    /// What the model reads of the envs' current frames `raw` (as last observed).
    pub fn frames<'a>(&'a self, raw: &'a [u8]) -> Frames<'a> {
        if self.norm.is_some() {
            Frames::F32(&self.buf)
        } else {
            Frames::U8(raw)
        }
    }

    /// What the model reads of the envs `part` of the current frames `raw` (all the envs',
    /// `frame_len` values each).
    pub fn part_frames<'a>(
        &'a self,
        raw: &'a [u8],
        part: Range<usize>,
        frame_len: usize,
    ) -> Frames<'a> {
        let values = part.start * frame_len..part.end * frame_len;
        match self.frames(raw) {
            Frames::U8(f) => Frames::U8(&f[values]),
            Frames::F32(f) => Frames::F32(&f[values]),
        }
    }

    /// Other frames (`n` of them, e.g. truncated episodes' final frames) as the model reads
    /// them, normalised into `out` with the statistics frozen.
    pub fn frozen<'a>(&mut self, frames: &'a [u8], n: usize, out: &'a mut Vec<f32>) -> Frames<'a> {
        match &mut self.norm {
            Some(norm) => {
                out.resize(frames.len(), 0.0);
                norm.normalize(frames, n, false, out);
                Frames::F32(out)
            }
            None => Frames::U8(frames),
        }
    }

    /// The normaliser, when frames are normalised.
    pub fn normalizer(&self) -> Option<&ObservationNormalizer> {
        self.norm.as_ref()
    }

    /// Replaces the normaliser (a resumed run's statistics); call
    /// [`observe`](Self::observe) before the next act.
    pub fn set_normalizer(&mut self, norm: ObservationNormalizer) {
        self.norm = Some(norm);
    }
}

/// What [`act_and_step`] shows its caller between acting and stepping.
pub struct Acted<'a> {
    /// The frames the model read.
    pub frames: Frames<'a>,
    /// The envs' `u8` frames (`[N, C, H, W]`).
    pub raw: &'a [u8],
    /// Which envs' frames start an episode.
    pub starts: &'a [bool],
    /// What the model chose.
    pub act: &'a Act,
}

/// One step's outcome besides the model's [`Act`], copied out of the envs' buffers (which
/// move on with the next step) into buffers the caller keeps from step to step, so that
/// stepping allocates nothing once they have grown.
#[derive(Debug, Clone, Default)]
pub struct EnvStep {
    /// Rewards, one per env.
    pub rewards: Vec<f32>,
    /// Envs truncated (not terminated) at this step, whose return bootstraps from the
    /// value of their final frame.
    pub truncated: Vec<usize>,
    /// Those envs' final frames, in that order.
    pub finals: Vec<u8>,
    /// Episodes that finished at this step: the env and its statistics.
    pub episodes: Vec<(usize, EpisodeStats)>,
    /// Seconds spent acting (the model and `on_act`).
    pub inference_s: f64,
    /// Seconds spent stepping the envs and observing their new frames.
    pub env_s: f64,
}

impl EnvStep {
    /// Copies `step`'s outcome in (its envs numbered from 0, a part's as well as a
    /// whole batch's) and marks in `starts` the envs whose next frame starts an episode.
    pub fn take(&mut self, step: &VecStep<'_>, starts: &mut [bool]) {
        let n = step.num_envs();
        self.rewards.clear();
        self.rewards.extend_from_slice(step.rewards);
        self.truncated.clear();
        self.truncated
            .extend((0..n).filter(|&i| step.truncated[i] && !step.terminated[i]));
        self.finals.clear();
        for &i in &self.truncated {
            self.finals.extend_from_slice(
                step.final_observation(i)
                    .expect("a truncated env keeps its final frame"),
            );
        }
        self.episodes.clear();
        self.episodes.extend(
            step.infos
                .iter()
                .enumerate()
                .filter_map(|(i, info)| info.episode.map(|e| (i, e))),
        );
        for (i, start) in starts.iter_mut().enumerate() {
            *start = step.done(i);
        }
    }
}

/// Observe, act, step, mark starts: `model` acts on the envs' current frames (as `observer`
/// reads them) by `mode`; `on_act` sees what it chose before the envs step; the envs step
/// with its actions; `starts` marks the envs whose next frame starts an episode; `observer`
/// takes in the new frames (`learn_norm`: counting them in its statistics). The step's
/// outcome is written into `out`; the model's choice (with the recurrent state after this
/// step) is returned.
///
/// # Errors
/// The model's and the envs' errors.
#[allow(clippy::too_many_arguments)]
pub fn act_and_step<A: Agent, V: VecEnv + ?Sized, R: Rng + ?Sized>(
    model: &A,
    envs: &mut V,
    observer: &mut Observer,
    learn_norm: bool,
    starts: &mut [bool],
    state: &RecurrentState,
    mode: ActMode,
    rng: &mut R,
    on_act: impl FnOnce(Acted<'_>),
    out: &mut EnvStep,
) -> Result<Act, PpoError> {
    let n = starts.len();
    let t0 = Instant::now();
    let raw = envs.observations();
    let frames = observer.frames(raw);
    let act = model.act(frames, starts, state, mode, rng)?;
    on_act(Acted {
        frames,
        raw,
        starts,
        act: &act,
    });
    let inference_s = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let step = envs.step(&act.actions)?;
    out.take(&step, starts);
    observer.observe(envs.observations(), n, learn_norm);
    out.inference_s = inference_s;
    out.env_s = t1.elapsed().as_secs_f64();
    Ok(act)
}
