//! One PPO update over a rollout (spec §5): both policies' clipped losses, the clipped value
//! loss, the action entropy bonus, per-minibatch advantage normalisation, whole-sequence
//! minibatches, K epochs, optional target-KL stop, global grad-norm clip and two learning
//! rates.

use burn::module::ParamId;
use burn::optim::ModuleOptimizer;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Tensor, TensorData};
use gbac_networks::{Agent, Evaluation};
use rand::Rng;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

use crate::grads::clip_global_grad_norm_per_set;
use crate::rollout::{Minibatch, Rollout};
use crate::{PpoError, TrainConfig};

/// Adam for the action/critic/glimpse parameters and Adam for the location parameters, each
/// with its own learning rate.
pub struct Optimizers {
    /// Everything but the location network.
    pub main: ModuleOptimizer,
    /// The location network (`Agent::location_param_ids`).
    pub location: ModuleOptimizer,
    location_ids: Vec<ParamId>,
}

impl Optimizers {
    /// Two Adams with `config.adam_eps`, the second over `model`'s location parameters.
    pub fn new<A: Agent>(model: &A, config: &TrainConfig) -> Self {
        let adam = || {
            AdamConfig::new()
                .with_epsilon(config.adam_eps as f32)
                .init()
        };
        Self {
            main: adam(),
            location: adam(),
            location_ids: model.location_param_ids(),
        }
    }

    /// One step: clip the global norm, then each optimiser on its parameters.
    /// Returns the model and the norms before clipping: `[global, main, location]`.
    pub fn step<A: Agent>(
        &mut self,
        model: A,
        loss: Tensor<1>,
        lr: f64,
        loc_lr: f64,
        max_grad_norm: f64,
    ) -> (A, [f64; 3]) {
        let mut raw = loss.backward();
        let mut location = GradientsParams::from_params(&mut raw, &model, &self.location_ids);
        let mut main = GradientsParams::from_module(&mut raw, &model);
        let (norm, sets) =
            clip_global_grad_norm_per_set(&model, &mut [&mut main, &mut location], max_grad_norm);
        let norms = [norm, sets[0], sets[1]];
        if !norm.is_finite() {
            return (model, norms);
        }
        let model = self.main.step(lr, model, main);
        let model = if location.is_empty() {
            model
        } else {
            self.location.step(loc_lr, model, location)
        };
        (model, norms)
    }
}

/// Means over an update's minibatches, CleanRL's names in [`crate::Metrics`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateStats {
    /// Clipped surrogate loss of the action policy.
    pub policy_loss: f64,
    /// Clipped surrogate loss of the location policy.
    pub loc_loss: f64,
    /// Value loss.
    pub value_loss: f64,
    /// Action policy entropy.
    pub action_entropy: f64,
    /// Location policy entropy.
    pub loc_entropy: f64,
    /// Approximate KL of the action policy (`(r - 1) - ln r`).
    pub action_approx_kl: f64,
    /// Approximate KL of the location policy.
    pub loc_approx_kl: f64,
    /// Fraction of clipped action ratios.
    pub action_clipfrac: f64,
    /// Fraction of clipped location ratios.
    pub loc_clipfrac: f64,
    /// Global gradient norm before clipping.
    pub grad_norm: f64,
    /// Norm of the main (action, critic, glimpse) parameters' gradient before clipping.
    #[serde(default)]
    pub grad_norm_main: f64,
    /// Norm of the location parameters' gradient before clipping.
    #[serde(default)]
    pub grad_norm_location: f64,
    /// Fraction of location samples in the location loss (the rest chose a location for a
    /// frame that starts a new episode, which is glimpsed at the centre instead).
    #[serde(default)]
    pub loc_used_frac: f64,
    /// Epochs run (fewer than configured after a target-KL stop).
    pub epochs: usize,
}

fn tensor(values: &[f32], device: &Device) -> Tensor<1> {
    Tensor::from_data(TensorData::new(values.to_vec(), [values.len()]), device)
}

fn host(t: &Tensor<1>) -> Vec<f32> {
    t.clone().into_data().try_into_vec().expect("f32 tensor")
}

/// Normalised copy (mean 0, unbiased std 1, as `torch.std`), plus 1e-8 in the denominator.
fn normalise(values: &[f32]) -> Vec<f32> {
    let n = values.len() as f64;
    let mean = values.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
    let var = values
        .iter()
        .map(|&v| (f64::from(v) - mean).powi(2))
        .sum::<f64>()
        / (n - 1.0).max(1.0);
    values
        .iter()
        .map(|&v| ((f64::from(v) - mean) / (var.sqrt() + 1e-8)) as f32)
        .collect()
}

/// The samples a loss term averages over: 0/1 per sample, on the host and as a tensor.
struct Mask {
    host: Vec<f32>,
    tensor: Tensor<1>,
    used: usize,
}

impl Mask {
    fn new(host: &[f32], device: &Device) -> Self {
        Self {
            host: host.to_vec(),
            tensor: tensor(host, device),
            used: host.iter().filter(|&&v| v > 0.0).count(),
        }
    }

    fn uses(&self, i: usize) -> bool {
        self.host[i] > 0.0
    }

    /// Mean of `t` over the used samples (0 when there are none).
    fn mean(&self, t: Tensor<1>) -> Tensor<1> {
        t.mul(self.tensor.clone())
            .sum()
            .div_scalar(self.used.max(1) as f64)
    }

    fn used_fraction(&self) -> f64 {
        self.used as f64 / self.host.len().max(1) as f64
    }
}

/// Mean of `t` over `mask`'s samples, or over all of them.
fn mean_over(t: Tensor<1>, mask: Option<&Mask>) -> Tensor<1> {
    match mask {
        Some(m) => m.mean(t),
        None => t.mean(),
    }
}

/// `max(-A r, -A clip(r))`, averaged over the samples `mask` uses (all without one); also
/// returns host `(approx_kl, clipfrac)` over the same samples.
fn clipped_surrogate(
    logratio: Tensor<1>,
    advantages: &Tensor<1>,
    clip: f64,
    mask: Option<&Mask>,
) -> (Tensor<1>, f64, f64) {
    let lr = host(&logratio.clone().detach());
    let used: Vec<f64> = lr
        .iter()
        .enumerate()
        .filter(|&(i, _)| mask.is_none_or(|m| m.uses(i)))
        .map(|(_, &l)| f64::from(l))
        .collect();
    let n = used.len().max(1) as f64;
    let kl = used.iter().map(|&l| (l.exp() - 1.0) - l).sum::<f64>() / n;
    let clipfrac = used
        .iter()
        .filter(|&&l| (l.exp() - 1.0).abs() > clip)
        .count() as f64
        / n;
    let ratio = logratio.exp();
    let a = ratio.clone().mul(advantages.clone()).neg();
    let b = ratio
        .clamp(1.0 - clip, 1.0 + clip)
        .mul(advantages.clone())
        .neg();
    (mean_over(a.max_pair(b), mask), kl, clipfrac)
}

/// One minibatch's loss and what it measured on the host.
struct MinibatchLoss {
    /// The total loss the optimisers step on.
    loss: Tensor<1>,
    stats: MinibatchStats,
}

/// One minibatch's host figures, summed into [`UpdateStats`].
#[derive(Debug, Clone, Copy, Default)]
struct MinibatchStats {
    policy_loss: f64,
    loc_loss: f64,
    value_loss: f64,
    action_entropy: f64,
    loc_entropy: f64,
    action_approx_kl: f64,
    loc_approx_kl: f64,
    action_clipfrac: f64,
    loc_clipfrac: f64,
    loc_used_frac: f64,
}

/// The location policy's terms: its clipped surrogate (with its KL and clip fraction) and
/// its entropy, both over the samples whose location is glimpsed.
struct LocationTerms {
    /// The clipped surrogate, added to the loss.
    surrogate_loss: Option<Tensor<1>>,
    /// `loc_ent_coef` times the entropy, subtracted from the loss.
    entropy_bonus: Option<Tensor<1>>,
    surrogate: f64,
    approx_kl: f64,
    clipfrac: f64,
    entropy: f64,
    used_frac: f64,
}

fn location_terms(
    eval_log_probs: Option<Tensor<1>>,
    eval_entropy: Option<Tensor<1>>,
    mb: &Minibatch,
    adv: &Tensor<1>,
    config: &TrainConfig,
    device: &Device,
) -> LocationTerms {
    // A location chosen on an episode's last step is never glimpsed (the next frame starts
    // an episode, glimpsed at the centre): it leaves the location terms, whose advantage
    // would be noise for it. The paper code's quirk keeps every sample.
    let quirk = config.quirks.minibatch_mean_location_ratio;
    let mask =
        (!quirk && !mb.location_mask.is_empty()).then(|| Mask::new(&mb.location_mask, device));
    let mut terms = LocationTerms {
        surrogate_loss: None,
        entropy_bonus: None,
        surrogate: 0.0,
        approx_kl: 0.0,
        clipfrac: 0.0,
        entropy: 0.0,
        used_frac: mask.as_ref().map_or(1.0, Mask::used_fraction),
    };
    if let Some(llp) = eval_log_probs {
        let logratio = llp.sub(tensor(&mb.location_log_probs, device));
        let logratio = if quirk {
            // The paper code's quirk: one ratio per minibatch.
            let [n] = logratio.dims();
            logratio.mean().expand([n])
        } else {
            logratio
        };
        let (loss, kl, clipfrac) =
            clipped_surrogate(logratio, adv, config.loc_clip_coef, mask.as_ref());
        terms.surrogate = f64::from(loss.clone().into_scalar::<f32>());
        (terms.approx_kl, terms.clipfrac) = (kl, clipfrac);
        terms.surrogate_loss = Some(loss);
    }
    if let Some(h) = eval_entropy {
        let h = mean_over(h, mask.as_ref());
        terms.entropy = f64::from(h.clone().into_scalar::<f32>());
        if config.loc_ent_coef > 0.0 {
            terms.entropy_bonus = Some(h.mul_scalar(config.loc_ent_coef));
        }
    }
    terms
}

/// Half the mean squared error of the values, clipped around the old values by
/// `clip_coef` when `clip_vloss` (CleanRL's).
fn value_loss(
    values: Tensor<1>,
    mb: &Minibatch,
    config: &TrainConfig,
    device: &Device,
) -> Tensor<1> {
    let returns = tensor(&mb.returns, device);
    if config.clip_vloss {
        let old = tensor(&mb.values, device);
        let unclipped = values.clone().sub(returns.clone()).square();
        let clipped = old
            .clone()
            .add(values.sub(old).clamp(-config.clip_coef, config.clip_coef))
            .sub(returns)
            .square();
        unclipped.max_pair(clipped).mean().mul_scalar(0.5)
    } else {
        values.sub(returns).square().mean().mul_scalar(0.5)
    }
}

/// The PPO loss of one minibatch evaluated by the model: the action policy's clipped
/// surrogate, the location policy's terms, the value loss and the action entropy bonus.
fn minibatch_loss(
    eval: Evaluation,
    mb: &Minibatch,
    config: &TrainConfig,
    device: &Device,
) -> MinibatchLoss {
    let adv = if config.norm_adv {
        normalise(&mb.advantages)
    } else {
        mb.advantages.clone()
    };
    let adv = tensor(&adv, device);
    let logratio = eval.action_log_probs.sub(tensor(&mb.log_probs, device));
    let (pg_loss, kl, clipfrac) = clipped_surrogate(logratio, &adv, config.clip_coef, None);
    let loc = location_terms(
        eval.location_log_probs,
        eval.location_entropy,
        mb,
        &adv,
        config,
        device,
    );
    let value_loss = value_loss(eval.values, mb, config, device);
    let entropy = eval.action_entropy.mean();
    let mut loss = pg_loss.clone();
    if let Some(loc_loss) = loc.surrogate_loss {
        loss = loss.add(loc_loss);
    }
    if let Some(bonus) = loc.entropy_bonus {
        loss = loss.sub(bonus);
    }
    let loss = loss
        .add(value_loss.clone().mul_scalar(config.vf_coef))
        .sub(entropy.clone().mul_scalar(config.ent_coef));
    MinibatchLoss {
        loss,
        stats: MinibatchStats {
            policy_loss: f64::from(pg_loss.into_scalar::<f32>()),
            loc_loss: loc.surrogate,
            value_loss: f64::from(value_loss.into_scalar::<f32>()),
            action_entropy: f64::from(entropy.into_scalar::<f32>()),
            loc_entropy: loc.entropy,
            action_approx_kl: kl,
            loc_approx_kl: loc.approx_kl,
            action_clipfrac: clipfrac,
            loc_clipfrac: loc.clipfrac,
            loc_used_frac: loc.used_frac,
        },
    }
}

impl UpdateStats {
    /// Adds one minibatch's figures and its gradient norms (total, main, location).
    fn add(&mut self, mb: &MinibatchStats, [norm, main, location]: [f64; 3]) {
        self.policy_loss += mb.policy_loss;
        self.loc_loss += mb.loc_loss;
        self.value_loss += mb.value_loss;
        self.action_entropy += mb.action_entropy;
        self.loc_entropy += mb.loc_entropy;
        self.action_approx_kl += mb.action_approx_kl;
        self.loc_approx_kl += mb.loc_approx_kl;
        self.action_clipfrac += mb.action_clipfrac;
        self.loc_clipfrac += mb.loc_clipfrac;
        self.loc_used_frac += mb.loc_used_frac;
        self.grad_norm += norm;
        self.grad_norm_main += main;
        self.grad_norm_location += location;
    }

    /// The sums of `count` minibatches as their means.
    fn into_means(mut self, count: f64) -> Self {
        for v in [
            &mut self.policy_loss,
            &mut self.loc_loss,
            &mut self.value_loss,
            &mut self.action_entropy,
            &mut self.loc_entropy,
            &mut self.action_approx_kl,
            &mut self.loc_approx_kl,
            &mut self.action_clipfrac,
            &mut self.loc_clipfrac,
            &mut self.grad_norm,
            &mut self.grad_norm_main,
            &mut self.grad_norm_location,
            &mut self.loc_used_frac,
        ] {
            *v /= count;
        }
        self
    }
}

/// Run the update's epochs over `rollout`; returns the trained model and the mean stats.
///
/// `lr_frac` scales both learning rates (linear annealing); `update` names the update in
/// errors.
pub fn ppo_update<A: Agent, R: Rng + ?Sized>(
    mut model: A,
    optimizers: &mut Optimizers,
    rollout: &Rollout,
    config: &TrainConfig,
    lr_frac: f64,
    update: u64,
    rng: &mut R,
) -> Result<(A, UpdateStats), PpoError> {
    let device = model
        .devices()
        .into_iter()
        .next()
        .expect("a model with parameters");
    let non_finite = |what, value| PpoError::NonFinite {
        update,
        what,
        value,
    };
    let mut envs: Vec<usize> = (0..rollout.num_sequences()).collect();
    let per = config.sequences_per_minibatch();
    let mut stats = UpdateStats::default();
    let mut count = 0.0;
    for epoch in 0..config.update_epochs {
        envs.shuffle(rng);
        let (mut epoch_kl, mut epoch_mbs) = (0.0, 0.0);
        for chunk in envs.chunks(per) {
            let mb = rollout.minibatch(chunk);
            let MinibatchLoss {
                loss,
                stats: mb_stats,
            } = minibatch_loss(model.evaluate(&mb.batch())?, &mb, config, &device);
            let loss_v = f64::from(loss.clone().into_scalar::<f32>());
            if !loss_v.is_finite() {
                return Err(non_finite("the PPO loss", loss_v));
            }
            let (m, norms) = optimizers.step(
                model,
                loss,
                config.learning_rate * lr_frac,
                config.loc_learning_rate * lr_frac,
                config.max_grad_norm,
            );
            model = m;
            if !norms[0].is_finite() {
                return Err(non_finite("the gradient norm", norms[0]));
            }
            stats.add(&mb_stats, norms);
            count += 1.0;
            epoch_kl += mb_stats.action_approx_kl;
            epoch_mbs += 1.0;
        }
        stats.epochs = epoch + 1;
        if config
            .target_kl
            .is_some_and(|target| epoch_kl / epoch_mbs > target)
        {
            break;
        }
    }
    Ok((model, stats.into_means(count)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalise_gives_mean_zero_and_unit_unbiased_std() {
        let v = normalise(&[1.0, 2.0, 3.0, 4.0]);
        let mean: f32 = v.iter().sum::<f32>() / 4.0;
        let var: f32 = v.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / 3.0;
        assert!(mean.abs() < 1e-6 && (var - 1.0).abs() < 1e-5);
    }

    #[test]
    fn clipped_surrogate_by_hand() {
        let device = Device::flex();
        // ratios e^0.5 (clipped at 1.2 for a positive advantage) and e^-0.5 (negative advantage:
        // max(-A r, -A clip) = max(0.6065, 0.8) = 0.8).
        let logratio = tensor(&[0.5, -0.5], &device);
        let adv = tensor(&[1.0, -1.0], &device);
        let (loss, kl, clipfrac) = clipped_surrogate(logratio, &adv, 0.2, None);
        let l: f32 = loss.into_scalar();
        let want = (-(1.2f64) + 0.8) / 2.0;
        assert!((f64::from(l) - want).abs() < 1e-6, "{l} vs {want}");
        assert_eq!(clipfrac, 1.0);
        let want_kl = ((0.5f64.exp() - 1.0 - 0.5) + ((-0.5f64).exp() - 1.0 + 0.5)) / 2.0;
        assert!((kl - want_kl).abs() < 1e-6);
    }

    #[test]
    fn the_masked_surrogate_averages_over_the_used_samples_only() {
        let device = Device::flex();
        // Ratios 1 (log 0): per-sample loss -A. Samples 0 and 2 used: mean of -1 and -3.
        let logratio = tensor(&[0.0, 0.0, 0.0, 0.0], &device);
        let adv = tensor(&[1.0, 2.0, 3.0, 4.0], &device);
        let mask = Mask::new(&[1.0, 0.0, 1.0, 0.0], &device);
        assert_eq!(mask.used_fraction(), 0.5);
        let (loss, kl, clipfrac) = clipped_surrogate(logratio.clone(), &adv, 0.2, Some(&mask));
        assert_eq!(loss.into_scalar::<f32>(), -2.0);
        assert_eq!((kl, clipfrac), (0.0, 0.0));
        // The statistics count the used samples only: one clipped ratio of two used.
        let mixed = tensor(&[0.5, 0.0, 0.0, 0.5], &device);
        let (_, _, clipfrac) = clipped_surrogate(mixed, &adv, 0.2, Some(&mask));
        assert_eq!(clipfrac, 0.5);
        // Nothing used: a zero loss, not a NaN.
        let none = Mask::new(&[0.0; 4], &device);
        let (loss, _, _) = clipped_surrogate(logratio, &adv, 0.2, Some(&none));
        assert_eq!(loss.into_scalar::<f32>(), 0.0);
    }
}
