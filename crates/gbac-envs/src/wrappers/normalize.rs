//! Running mean/std normalisation of observations and returns (gymnasium's
//! `NormalizeObservation` and `NormalizeReward`, with CleanRL's clip at 10).

use crate::env::{Env, Reset, Step};
use crate::error::EnvError;
use crate::space::Action;
use crate::wrappers::{forward_internals, forward_spaces, inner_access};

/// Running mean and variance of a vector of values, merged batch by batch with the
/// parallel-variance formula, starting from mean 0, variance 1 and a pseudo-count of
/// `1e-4` (gymnasium's `RunningMeanStd`).
///
/// ```
/// use approx::assert_relative_eq;
/// use gbac_envs::wrappers::RunningMeanStd;
///
/// let mut stats = RunningMeanStd::new(1);
/// stats.update(&[1.0, 3.0], 2); // two samples of one value
/// assert_relative_eq!(stats.mean()[0], 2.0, epsilon = 1e-3);
/// assert_relative_eq!(stats.var()[0], 1.0, epsilon = 1e-3);
/// ```
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunningMeanStd {
    mean: Vec<f64>,
    var: Vec<f64>,
    count: f64,
}

impl RunningMeanStd {
    /// Statistics of vectors of `len` values.
    pub fn new(len: usize) -> Self {
        Self {
            mean: vec![0.0; len],
            var: vec![1.0; len],
            count: 1e-4,
        }
    }

    /// Per-value mean.
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }

    /// Per-value (population) variance.
    pub fn var(&self) -> &[f64] {
        &self.var
    }

    /// Samples seen, plus the initial pseudo-count.
    pub fn count(&self) -> f64 {
        self.count
    }

    /// Merges a batch of `batch` vectors laid out one after another.
    ///
    /// # Panics
    /// If `values.len() != batch * len`.
    pub fn update(&mut self, values: &[f64], batch: usize) {
        let len = self.mean.len();
        assert_eq!(values.len(), batch * len, "values length");
        self.update_with(batch, |i, b| values[b * len + i]);
    }

    /// Merges a batch of `batch` `u8` frames laid out one after another.
    fn update_u8(&mut self, frames: &[u8], batch: usize) {
        let len = self.mean.len();
        self.update_with(batch, |i, b| f64::from(frames[b * len + i]));
    }

    fn update_with(&mut self, batch: usize, value: impl Fn(usize, usize) -> f64) {
        if batch == 0 {
            return;
        }
        let n = batch as f64;
        let total = self.count + n;
        for i in 0..self.mean.len() {
            let batch_mean = (0..batch).map(|b| value(i, b)).sum::<f64>() / n;
            let batch_var = (0..batch)
                .map(|b| (value(i, b) - batch_mean).powi(2))
                .sum::<f64>()
                / n;
            let delta = batch_mean - self.mean[i];
            let m2 =
                self.var[i] * self.count + batch_var * n + delta * delta * self.count * n / total;
            self.mean[i] += delta * n / total;
            self.var[i] = m2 / total;
        }
        self.count = total;
    }
}

/// Per-pixel observation normalisation in front of the retina (spec §6, CarRacing):
/// `clip((x - mean) / sqrt(var + 1e-8), -10, 10)` with running statistics of shape
/// `[C, H, W]`, updated with every batch of frames.
///
/// It turns `u8` frames into `f32` ones, so it is a transform the trainer applies to the
/// [`VecEnv`](crate::VecEnv)'s buffer rather than an [`Env`] wrapper. The statistics are
/// shared by the batch (gymnasium's vector-level wrapper); with one env, as for
/// CarRacing, that is the per-env wrapper exactly.
///
/// ```
/// use gbac_envs::wrappers::ObservationNormalizer;
///
/// let mut norm = ObservationNormalizer::new(2);
/// let mut out = [0.0f32; 4];
/// norm.normalize(&[10, 20, 30, 40], 2, true, &mut out);
/// // Mean [20, 30], variance ~[100, 100]: each pixel is one standard deviation off.
/// assert!((out[0] + 1.0).abs() < 1e-3 && (out[3] - 1.0).abs() < 1e-3);
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct ObservationNormalizer {
    stats: RunningMeanStd,
    epsilon: f64,
    clip: f32,
    /// `1 / sqrt(var + epsilon)`, refreshed on update.
    scale: Vec<f64>,
}

impl ObservationNormalizer {
    /// A normaliser for frames of `frame_len` values, epsilon `1e-8`, clip 10.
    pub fn new(frame_len: usize) -> Self {
        let epsilon = 1e-8;
        Self {
            stats: RunningMeanStd::new(frame_len),
            epsilon,
            clip: 10.0,
            scale: vec![1.0 / (1.0 + epsilon).sqrt(); frame_len],
        }
    }

    /// The running statistics.
    pub fn stats(&self) -> &RunningMeanStd {
        &self.stats
    }

    /// A normaliser continuing from saved statistics (a checkpoint's), epsilon `1e-8`,
    /// clip 10.
    ///
    /// ```
    /// use gbac_envs::wrappers::ObservationNormalizer;
    ///
    /// let mut a = ObservationNormalizer::new(2);
    /// let (mut x, mut y) = ([0.0f32; 2], [0.0f32; 2]);
    /// a.normalize(&[10, 20, 30, 40], 2, true, &mut [0.0; 4]);
    /// let mut b = ObservationNormalizer::from_stats(a.stats().clone());
    /// a.normalize(&[25, 35], 1, false, &mut x);
    /// b.normalize(&[25, 35], 1, false, &mut y);
    /// assert_eq!(x, y);
    /// ```
    pub fn from_stats(stats: RunningMeanStd) -> Self {
        let epsilon = 1e-8;
        let scale = stats
            .var
            .iter()
            .map(|v| 1.0 / (v + epsilon).sqrt())
            .collect();
        Self {
            stats,
            epsilon,
            clip: 10.0,
            scale,
        }
    }

    /// Normalises `batch` frames into `out`, first merging them into the statistics if
    /// `update` (training) and not otherwise (evaluation).
    ///
    /// # Panics
    /// If `frames` or `out` are not `batch` frames long.
    pub fn normalize(&mut self, frames: &[u8], batch: usize, update: bool, out: &mut [f32]) {
        let len = self.stats.mean.len();
        assert_eq!(frames.len(), batch * len, "frames length");
        assert_eq!(out.len(), batch * len, "output length");
        if update {
            self.stats.update_u8(frames, batch);
            for (s, v) in self.scale.iter_mut().zip(&self.stats.var) {
                *s = 1.0 / (v + self.epsilon).sqrt();
            }
        }
        for (frame, out) in frames.chunks_exact(len).zip(out.chunks_exact_mut(len)) {
            for i in 0..len {
                let z = (f64::from(frame[i]) - self.stats.mean[i]) * self.scale[i];
                out[i] = (z as f32).clamp(-self.clip, self.clip);
            }
        }
    }
}

/// Scales rewards by the running standard deviation of the discounted return, then clips
/// them to `[-10, 10]` (gymnasium 1.x's `NormalizeReward` followed by CleanRL's clip).
///
/// The discounted return is `G <- G * gamma * (1 - terminated) + r` with the step's own
/// terminal flag, exactly as gymnasium 1.x: a terminal step's `G` is its reward alone, and
/// only a terminal state (not a truncation, not a reset) cuts it.
#[derive(Debug)]
pub struct NormalizeReward<E> {
    inner: E,
    gamma: f64,
    epsilon: f64,
    clip: f32,
    discounted: f64,
    stats: RunningMeanStd,
    update: bool,
}

impl<E: Env> NormalizeReward<E> {
    /// Wraps `inner` with discount `gamma` (the paper: 0.99).
    ///
    /// # Errors
    /// [`EnvError::Config`] unless `0 <= gamma <= 1`.
    pub fn new(inner: E, gamma: f64) -> Result<Self, EnvError> {
        if !(0.0..=1.0).contains(&gamma) {
            return Err(EnvError::Config(format!(
                "NormalizeReward needs a discount in [0, 1], got {gamma}"
            )));
        }
        Ok(Self {
            inner,
            gamma,
            epsilon: 1e-8,
            clip: 10.0,
            discounted: 0.0,
            stats: RunningMeanStd::new(1),
            update: true,
        })
    }

    /// Freezes (`false`, for evaluation) or resumes (`true`) the running statistics.
    pub fn set_update(&mut self, update: bool) {
        self.update = update;
    }

    /// The statistics of the discounted return.
    pub fn stats(&self) -> &RunningMeanStd {
        &self.stats
    }

    inner_access!();
}

impl<E: Env> Env for NormalizeReward<E> {
    fn save_state(&self) -> Option<Vec<u8>> {
        crate::state::nest(&(self.discounted, &self.stats), self.inner.save_state())
    }

    fn load_state(&mut self, state: &[u8]) -> Result<(), EnvError> {
        let ((discounted, stats), inner) = crate::state::unnest(state, "NormalizeReward")?;
        self.inner.load_state(inner)?;
        self.discounted = discounted;
        self.stats = stats;
        Ok(())
    }

    /// The return statistics (not the episode's running discounted return, which belongs
    /// to the game), nested with the inner stack's.
    fn save_statistics(&self) -> Option<Vec<u8>> {
        crate::state::nest_maybe(&self.stats, self.inner.save_statistics())
    }

    fn load_statistics(&mut self, statistics: &[u8]) -> Result<(), EnvError> {
        let (stats, inner) = crate::state::unnest_maybe(statistics, "NormalizeReward")?;
        crate::state::load_statistics_into(
            &mut self.inner,
            inner,
            "the stack inside NormalizeReward",
        )?;
        self.stats = stats;
        Ok(())
    }

    forward_spaces!();
    forward_internals!(without statistics);

    fn reset(&mut self, seed: Option<u64>) -> Result<Reset<'_>, EnvError> {
        self.inner.reset(seed)
    }

    fn step(&mut self, action: Action<'_>) -> Result<Step<'_>, EnvError> {
        let mut step = self.inner.step(action)?;
        let reward = f64::from(step.reward);
        let keep = if step.terminated { 0.0 } else { 1.0 };
        self.discounted = self.discounted * self.gamma * keep + reward;
        if self.update {
            self.stats.update(&[self.discounted], 1);
        }
        let scaled = reward / (self.stats.var[0] + self.epsilon).sqrt();
        step.reward = (scaled as f32).clamp(-self.clip, self.clip);
        Ok(step)
    }
}
