//! The policies' distributions: categorical (Atari actions), diagonal Gaussian (CarRacing
//! actions) and the truncated normal on `[low, high]` (glimpse locations, spec §8).
//!
//! Each has two halves. The *tensor* half (log-probabilities and entropies of burn tensors)
//! runs inside the PPO loss, where gradients must flow to the distribution's parameters. The
//! *host* half (`f64`) samples during rollouts from the caller's RNG, so that a run is a
//! function of its seed on every backend, and evaluates densities exactly.
//!
//! burn has no truncated normal; it is written here from its definition (spec §8).

use burn::tensor::activation::log_softmax;
use burn::tensor::{Int, Tensor};
use rand::{Rng, RngExt};
use rand_distr::StandardNormal;
use statrs::function::erf::{erf, erfc, erfc_inv};

/// `ln(sqrt(2 pi))`.
pub const LN_SQRT_2PI: f64 = 0.918_938_533_204_672_8;

/// Categorical distributions over `A` actions, one per row of `logits` `[N, A]`.
///
/// ```
/// use burn::tensor::{Int, Tensor};
/// use gbac_networks::distributions::Categorical;
///
/// let device = burn::tensor::Device::flex();
/// let logits = Tensor::<2>::from_floats([[0.0, 0.0], [0.0, 0.0]], &device);
/// let dist = Categorical::new(logits);
/// let actions = Tensor::<1, Int>::from_ints([0, 1], &device);
/// let lp: Vec<f32> = dist.log_prob(actions).into_data().try_into_vec().unwrap();
/// assert!((lp[0] - 0.5f32.ln()).abs() < 1e-6);
/// ```
#[derive(Debug, Clone)]
pub struct Categorical {
    log_probs: Tensor<2>,
}

impl Categorical {
    /// From unnormalised logits `[N, A]`.
    pub fn new(logits: Tensor<2>) -> Self {
        Self {
            log_probs: log_softmax(logits, 1),
        }
    }

    /// Normalised log-probabilities `[N, A]`.
    pub fn log_probs(&self) -> Tensor<2> {
        self.log_probs.clone()
    }

    /// Log-probability of each row's action `[N]`.
    pub fn log_prob(&self, actions: Tensor<1, Int>) -> Tensor<1> {
        let [n] = actions.dims();
        self.log_probs
            .clone()
            .gather(1, actions.reshape([n, 1]))
            .reshape([n])
    }

    /// Entropy of each row `[N]`.
    pub fn entropy(&self) -> Tensor<1> {
        let [n, _] = self.log_probs.dims();
        let lp = self.log_probs.clone();
        lp.clone().exp().mul(lp).sum_dim(1).neg().reshape([n])
    }
}

/// Diagonal Gaussian distributions with means `[N, A]` and one state-independent log-std `[A]`.
///
/// ```
/// use burn::tensor::Tensor;
/// use gbac_networks::distributions::DiagGaussian;
///
/// let device = burn::tensor::Device::flex();
/// let dist = DiagGaussian::new(Tensor::<2>::zeros([1, 3], &device), Tensor::<1>::zeros([3], &device));
/// let h: f32 = dist.entropy().into_scalar();
/// assert!((h - 3.0 * 1.418_938_5).abs() < 1e-5);
/// ```
#[derive(Debug, Clone)]
pub struct DiagGaussian {
    mean: Tensor<2>,
    log_std: Tensor<2>,
}

impl DiagGaussian {
    /// From means `[N, A]` and the log-std `[A]` shared by all rows.
    pub fn new(mean: Tensor<2>, log_std: Tensor<1>) -> Self {
        let [a] = log_std.dims();
        Self {
            mean,
            log_std: log_std.reshape([1, a]),
        }
    }

    /// Log-density of each row's action `[N, A]`, summed over the action dimensions: `[N]`.
    pub fn log_prob(&self, actions: Tensor<2>) -> Tensor<1> {
        let [n, _] = actions.dims();
        let var2 = self.log_std.clone().mul_scalar(2.0).exp().mul_scalar(2.0);
        actions
            .sub(self.mean.clone())
            .square()
            .div(var2)
            .neg()
            .sub(self.log_std.clone())
            .sub_scalar(LN_SQRT_2PI)
            .sum_dim(1)
            .reshape([n])
    }

    /// Entropy of each row, summed over the action dimensions: `[N]`.
    pub fn entropy(&self) -> Tensor<1> {
        let [n, _] = self.mean.dims();
        let per_row = self
            .log_std
            .clone()
            .add_scalar(0.5 + LN_SQRT_2PI)
            .sum_dim(1);
        per_row.expand([n, 1]).reshape([n])
    }
}

/// Truncated normal distributions `TN(mu, sigma, low, high)` over tensors of means, with a
/// fixed `sigma` (the location policy's, spec §3/§8) or learned log-sigmas
/// ([`with_log_sigma`](Self::with_log_sigma)).
///
/// Exact while `mu` lies in `[low, high]`, which GBAC's `tanh` locator guarantees; outside
/// it the normaliser `Z` is evaluated in `f32` and clamped away from 0 so values stay finite.
///
/// ```
/// use burn::tensor::Tensor;
/// use gbac_networks::distributions::TruncatedNormalTensor;
///
/// let device = burn::tensor::Device::flex();
/// let dist = TruncatedNormalTensor::new(Tensor::<1>::from_floats([0.0], &device), 0.05, -1.0, 1.0);
/// let lp: f32 = dist.log_prob(Tensor::<1>::from_floats([0.0], &device)).into_scalar();
/// assert!((lp - 2.076_793_7).abs() < 1e-5);
/// ```
#[derive(Debug, Clone)]
pub struct TruncatedNormalTensor<const D: usize> {
    mu: Tensor<D>,
    /// The fixed sigma, unless `log_sigma` is given.
    sigma: f64,
    /// Log-sigmas (learned, so gradients reach them), shaped like `mu`.
    log_sigma: Option<Tensor<D>>,
    low: f64,
    high: f64,
}

impl<const D: usize> TruncatedNormalTensor<D> {
    /// Means `mu` (any shape), one `sigma > 0`, bounds `low < high`.
    ///
    /// # Panics
    /// If `sigma` is not positive or the bounds are not ordered.
    pub fn new(mu: Tensor<D>, sigma: f64, low: f64, high: f64) -> Self {
        assert!(sigma > 0.0, "truncated normal needs sigma > 0, got {sigma}");
        Self::checked(mu, sigma, None, low, high)
    }

    /// Means `mu` and log-sigmas `log_sigma` of the same shape (e.g. a learned
    /// per-coordinate parameter expanded over the batch), bounds `low < high`. Log-probs
    /// and entropies carry gradients to `log_sigma`.
    ///
    /// ```
    /// use burn::tensor::Tensor;
    /// use gbac_networks::distributions::TruncatedNormalTensor;
    ///
    /// let device = burn::tensor::Device::flex();
    /// let mu = Tensor::<1>::from_floats([0.0], &device);
    /// let log_sigma = Tensor::<1>::from_floats([0.05f32.ln()], &device);
    /// let dist = TruncatedNormalTensor::with_log_sigma(mu, log_sigma, -1.0, 1.0);
    /// let lp: f32 = dist.log_prob(Tensor::<1>::from_floats([0.0], &device)).into_scalar();
    /// assert!((lp - 2.076_793_7).abs() < 1e-5);
    /// ```
    ///
    /// # Panics
    /// If the bounds are not ordered or the shapes differ.
    pub fn with_log_sigma(mu: Tensor<D>, log_sigma: Tensor<D>, low: f64, high: f64) -> Self {
        assert_eq!(
            mu.dims(),
            log_sigma.dims(),
            "truncated normal needs one log-sigma per mean"
        );
        Self::checked(mu, 1.0, Some(log_sigma), low, high)
    }

    fn checked(
        mu: Tensor<D>,
        sigma: f64,
        log_sigma: Option<Tensor<D>>,
        low: f64,
        high: f64,
    ) -> Self {
        assert!(
            low < high,
            "truncated normal needs low < high, got [{low}, {high}]"
        );
        Self {
            mu,
            sigma,
            log_sigma,
            low,
            high,
        }
    }

    /// `t / sigma`.
    fn scaled(&self, t: Tensor<D>) -> Tensor<D> {
        match &self.log_sigma {
            None => t.div_scalar(self.sigma),
            Some(log_sigma) => t.div(log_sigma.clone().exp()),
        }
    }

    /// `t - ln sigma - c`.
    fn minus_log_sigma(&self, t: Tensor<D>, c: f64) -> Tensor<D> {
        match &self.log_sigma {
            None => t.sub_scalar(c + self.sigma.ln()),
            Some(log_sigma) => t.sub(log_sigma.clone()).sub_scalar(c),
        }
    }

    fn standardised(&self, bound: f64) -> Tensor<D> {
        // (bound - mu) / sigma
        self.scaled(self.mu.clone().neg().add_scalar(bound))
    }

    /// `ln Z` with `Z = Phi(beta) - Phi(alpha)`.
    fn log_z(&self) -> Tensor<D> {
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let alpha = self.standardised(self.low).mul_scalar(s).erf();
        let beta = self.standardised(self.high).mul_scalar(s).erf();
        beta.sub(alpha).mul_scalar(0.5).clamp_min(1e-30).log()
    }

    /// Log-density of `x` (same shape as `mu`); `x` is assumed inside `[low, high]`.
    pub fn log_prob(&self, x: Tensor<D>) -> Tensor<D> {
        let z = self.scaled(x.sub(self.mu.clone()));
        self.minus_log_sigma(z.square().mul_scalar(-0.5), LN_SQRT_2PI)
            .sub(self.log_z())
    }

    /// Entropy of each distribution (same shape as `mu`).
    pub fn entropy(&self) -> Tensor<D> {
        let alpha = self.standardised(self.low);
        let beta = self.standardised(self.high);
        let log_z = self.log_z();
        let a_phi = alpha.clone().mul(std_normal_pdf(alpha));
        let b_phi = beta.clone().mul(std_normal_pdf(beta));
        let ratio = a_phi.sub(b_phi).div(log_z.clone().exp().mul_scalar(2.0));
        // ln Z + 1/2 + ln sqrt(2 pi) + ln sigma + ratio
        let with_sigma = self.minus_log_sigma(log_z.neg(), 0.5 + LN_SQRT_2PI).neg();
        with_sigma.add(ratio)
    }
}

fn std_normal_pdf<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    x.square().mul_scalar(-0.5).sub_scalar(LN_SQRT_2PI).exp()
}

/// One truncated normal `TN(mu, sigma, low, high)` in `f64`, for sampling and exact values.
///
/// Stable when `Z` is tiny (`mu` far outside the interval, or near a bound with small
/// `sigma`): the normaliser is computed in log space from the tail nearer the interval.
///
/// ```
/// use gbac_networks::distributions::TruncatedNormal;
///
/// let tn = TruncatedNormal::new(0.99, 0.05, -1.0, 1.0).unwrap();
/// assert!((tn.log_prob(1.0) - 2.602_798_094).abs() < 1e-8);
/// let x = tn.icdf(0.5);
/// assert!(x > 0.9 && x <= 1.0);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruncatedNormal {
    mu: f64,
    sigma: f64,
    low: f64,
    high: f64,
    alpha: f64,
    beta: f64,
    log_z: f64,
}

impl TruncatedNormal {
    /// A truncated normal; `None` unless `sigma > 0`, `low < high` and all are finite.
    pub fn new(mu: f64, sigma: f64, low: f64, high: f64) -> Option<Self> {
        if !(mu.is_finite() && sigma.is_finite() && low.is_finite() && high.is_finite())
            || sigma <= 0.0
            || low >= high
        {
            return None;
        }
        let alpha = (low - mu) / sigma;
        let beta = (high - mu) / sigma;
        Some(Self {
            mu,
            sigma,
            low,
            high,
            alpha,
            beta,
            log_z: log_diff_ndtr(beta, alpha),
        })
    }

    /// `ln Z`, `Z = Phi(beta) - Phi(alpha)`: the log of the mass the truncation keeps.
    pub fn log_normaliser(&self) -> f64 {
        self.log_z
    }

    /// Log-density at `x`; `-inf` outside `[low, high]`.
    pub fn log_prob(&self, x: f64) -> f64 {
        if !(self.low..=self.high).contains(&x) {
            return f64::NEG_INFINITY;
        }
        let z = (x - self.mu) / self.sigma;
        -0.5 * z * z - LN_SQRT_2PI - self.sigma.ln() - self.log_z
    }

    /// `phi(t) / Z`, computed in log space.
    fn pdf_over_z(&self, t: f64) -> f64 {
        (-0.5 * t * t - LN_SQRT_2PI - self.log_z).exp()
    }

    /// Differential entropy.
    pub fn entropy(&self) -> f64 {
        let (a, b) = (self.alpha, self.beta);
        0.5 + LN_SQRT_2PI
            + self.sigma.ln()
            + self.log_z
            + 0.5 * (a * self.pdf_over_z(a) - b * self.pdf_over_z(b))
    }

    /// Mean.
    pub fn mean(&self) -> f64 {
        let (a, b) = (self.alpha, self.beta);
        (self.mu + self.sigma * (self.pdf_over_z(a) - self.pdf_over_z(b)))
            .clamp(self.low, self.high)
    }

    /// Variance.
    pub fn variance(&self) -> f64 {
        let (a, b) = (self.alpha, self.beta);
        let (pa, pb) = (self.pdf_over_z(a), self.pdf_over_z(b));
        let t = (a * pa - b * pb) - (pa - pb) * (pa - pb);
        self.sigma * self.sigma * (1.0 + t).max(0.0)
    }

    /// Inverse CDF at `u` in `[0, 1]`: `mu + sigma * Phi^-1(Phi(alpha) + u Z)`.
    ///
    /// Evaluated from whichever tail keeps precision, and clamped into `[low, high]`.
    pub fn icdf(&self, u: f64) -> f64 {
        let u = u.clamp(0.0, 1.0);
        let (a, b) = (self.alpha, self.beta);
        let t = if a > 0.0 {
            // Upper tail: Phi(-t) = (1 - u) Phi(-alpha) + u Phi(-beta), in log space.
            -ndtri_log(log_mix(u, log_ndtr(-a), log_ndtr(-b)))
        } else if b < 0.0 {
            // Lower tail: Phi(t) = (1 - u) Phi(alpha) + u Phi(beta), in log space.
            ndtri_log(log_mix(u, log_ndtr(a), log_ndtr(b)))
        } else {
            ndtri(ndtr(a) + u * self.log_z.exp())
        };
        (self.mu + self.sigma * t).clamp(self.low, self.high)
    }

    /// One draw (inverse-CDF sampling from one uniform).
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> f64 {
        self.icdf(rng.random::<f64>())
    }
}

/// Standard normal CDF.
pub fn ndtr(x: f64) -> f64 {
    0.5 * erfc(-x * std::f64::consts::FRAC_1_SQRT_2)
}

/// Standard normal quantile, `Phi^-1(p)`; `-inf` at 0, `+inf` at 1.
pub fn ndtri(p: f64) -> f64 {
    if p <= 0.0 {
        return f64::NEG_INFINITY;
    }
    if p >= 1.0 {
        return f64::INFINITY;
    }
    -std::f64::consts::SQRT_2 * erfc_inv(2.0 * p)
}

/// `ln Phi(x)`, accurate far into the lower tail.
pub fn log_ndtr(x: f64) -> f64 {
    if x > -20.0 {
        ndtr(x).ln()
    } else {
        // Asymptotic series of the Mills ratio: Phi(x) ~ phi(x)/|x| (1 - 1/x^2 + 3/x^4 - 15/x^6).
        let x2 = x * x;
        let series = 1.0 - 1.0 / x2 + 3.0 / (x2 * x2) - 15.0 / (x2 * x2 * x2);
        -0.5 * x2 - LN_SQRT_2PI - (-x).ln() + series.ln()
    }
}

/// `Phi^-1(exp(log_p))`, also where `exp(log_p)` underflows (Newton steps on [`log_ndtr`]).
pub fn ndtri_log(log_p: f64) -> f64 {
    if log_p > -700.0 {
        return ndtri(log_p.exp());
    }
    let mut t = -(-2.0 * log_p).sqrt();
    for _ in 0..50 {
        // d/dt ln Phi(t) = phi(t) / Phi(t).
        let slope = (-0.5 * t * t - LN_SQRT_2PI - log_ndtr(t)).exp();
        let step = (log_ndtr(t) - log_p) / slope;
        t -= step;
        if step.abs() < 1e-14 * t.abs() {
            break;
        }
    }
    t
}

/// `ln((1 - u) e^la + u e^lb)`.
fn log_mix(u: f64, la: f64, lb: f64) -> f64 {
    let x = (1.0 - u).ln() + la;
    let y = u.ln() + lb;
    let m = x.max(y);
    if m == f64::NEG_INFINITY {
        return m;
    }
    m + ((x - m).exp() + (y - m).exp()).ln()
}

/// `ln(Phi(b) - Phi(a))` for `b > a`, without cancellation in either tail.
fn log_diff_ndtr(b: f64, a: f64) -> f64 {
    if a > 0.0 {
        // Both in the upper tail: Phi(b) - Phi(a) = Phi(-a) - Phi(-b).
        return log_diff_ndtr(-a, -b);
    }
    if b < 0.0 {
        let (lb, la) = (log_ndtr(b), log_ndtr(a));
        return lb + (-(la - lb).exp()).ln_1p();
    }
    // The interval straddles 0: no cancellation.
    let s = std::f64::consts::FRAC_1_SQRT_2;
    (0.5 * (erf(b * s) - erf(a * s))).ln()
}

/// Sample an index from a row of log-probabilities (inverse CDF on one uniform).
///
/// ```
/// let mut rng = <rand::rngs::Xoshiro256PlusPlus as rand::SeedableRng>::seed_from_u64(0);
/// assert_eq!(gbac_networks::distributions::sample_categorical(&[0.0, f32::NEG_INFINITY], &mut rng), 0);
/// ```
pub fn sample_categorical<R: Rng + ?Sized>(log_probs: &[f32], rng: &mut R) -> usize {
    let u = rng.random::<f64>();
    let mut acc = 0.0f64;
    let mut last_possible = 0;
    for (i, &lp) in log_probs.iter().enumerate() {
        let p = f64::from(lp).exp();
        if p > 0.0 {
            last_possible = i;
        }
        acc += p;
        if u < acc {
            return i;
        }
    }
    // Rounding left the sum just below 1.
    last_possible
}

/// The index of the largest value (the first on ties).
pub fn argmax(values: &[f32]) -> usize {
    let mut best = 0;
    for (i, &v) in values.iter().enumerate() {
        if v > values[best] {
            best = i;
        }
    }
    best
}

/// A standard normal draw.
pub fn standard_normal<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    rng.sample(StandardNormal)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn ndtr_and_ndtri_are_inverse() {
        for &p in &[1e-12, 1e-6, 0.01, 0.3, 0.5, 0.9, 0.999_999] {
            assert_relative_eq!(ndtr(ndtri(p)), p, max_relative = 1e-9);
        }
        assert_relative_eq!(ndtr(0.0), 0.5);
        assert_relative_eq!(ndtr(1.959_963_984_540_054), 0.975, max_relative = 1e-10);
        assert_relative_eq!(ndtri_log(log_ndtr(-45.0)), -45.0, max_relative = 1e-10);
    }

    #[test]
    fn log_ndtr_is_continuous_at_the_series_switch() {
        let near = log_ndtr(-20.0 + 1e-9);
        let far = log_ndtr(-20.0 - 1e-9);
        assert_relative_eq!(near, far, max_relative = 1e-8);
    }

    #[test]
    fn a_far_tail_interval_has_a_finite_density() {
        // mu 100 sigmas above the interval: Z ~ 1e-2174, not representable as a float.
        let tn = TruncatedNormal::new(6.0, 0.05, -1.0, 1.0).unwrap();
        assert!(tn.log_normaliser().is_finite());
        let lp = tn.log_prob(1.0);
        assert!(lp.is_finite() && lp > 0.0, "mass piles at the bound: {lp}");
        let x = tn.icdf(0.5);
        assert!((0.99..=1.0).contains(&x), "{x}");
        assert!(tn.entropy().is_finite() && tn.mean() <= 1.0 && tn.variance() >= 0.0);
    }

    #[test]
    fn hand_computed_untruncated_limit() {
        // A wide interval is an ordinary normal: log p(mu) = -ln(sigma sqrt(2 pi)).
        let tn = TruncatedNormal::new(0.0, 0.1, -100.0, 100.0).unwrap();
        assert_relative_eq!(
            tn.log_prob(0.0),
            -(0.1f64 * (2.0 * std::f64::consts::PI).sqrt()).ln(),
            max_relative = 1e-12
        );
        assert_relative_eq!(
            tn.entropy(),
            0.5 * (2.0 * std::f64::consts::PI * std::f64::consts::E * 0.01).ln(),
            max_relative = 1e-12
        );
        assert_relative_eq!(tn.variance(), 0.01, max_relative = 1e-12);
    }

    #[test]
    fn invalid_parameters_are_refused() {
        assert!(TruncatedNormal::new(0.0, 0.0, -1.0, 1.0).is_none());
        assert!(TruncatedNormal::new(0.0, 0.1, 1.0, 1.0).is_none());
        assert!(TruncatedNormal::new(f64::NAN, 0.1, -1.0, 1.0).is_none());
    }

    #[test]
    fn categorical_sampling_follows_the_probabilities() {
        let mut rng = <rand::rngs::Xoshiro256PlusPlus as rand::SeedableRng>::seed_from_u64(1);
        let lp = [0.2f32.ln(), 0.5f32.ln(), 0.3f32.ln()];
        let mut counts = [0usize; 3];
        for _ in 0..20_000 {
            counts[sample_categorical(&lp, &mut rng)] += 1;
        }
        for (c, p) in counts.iter().zip([0.2, 0.5, 0.3]) {
            assert!((*c as f64 / 20_000.0 - p).abs() < 0.015, "{counts:?}");
        }
        assert_eq!(argmax(&[0.1, 0.7, 0.7]), 1);
    }
}
