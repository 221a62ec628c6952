//! One PPO update over a rollout (spec §5): both policies' clipped losses, the clipped value
//! loss, the action entropy bonus, per-minibatch advantage normalisation, whole-sequence
//! minibatches, K epochs, optional target-KL stop, global grad-norm clip and two learning
//! rates.

use burn::module::ParamId;
use burn::optim::ModuleOptimizer;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Tensor, TensorData};
use gbac_networks::Agent;
use rand::Rng;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

use crate::grads::clip_global_grad_norm_per_set;
use crate::rollout::Rollout;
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
    let mut envs: Vec<usize> = (0..rollout.num_sequences()).collect();
    let per = config.sequences_per_minibatch();
    let mut stats = UpdateStats::default();
    let mut count = 0.0;
    let mut used_frac = 0.0;
    for epoch in 0..config.update_epochs {
        envs.shuffle(rng);
        let mut epoch_kl = 0.0;
        let mut epoch_mbs = 0.0;
        for chunk in envs.chunks(per) {
            let mb = rollout.minibatch(chunk);
            let eval = model.evaluate(&mb.batch())?;
            let adv = if config.norm_adv {
                normalise(&mb.advantages)
            } else {
                mb.advantages.clone()
            };
            let adv = tensor(&adv, &device);

            let logratio = eval.action_log_probs.sub(tensor(&mb.log_probs, &device));
            let (pg_loss, kl, clipfrac) = clipped_surrogate(logratio, &adv, config.clip_coef, None);

            let mut loss = pg_loss.clone();
            let (mut loc_loss_v, mut loc_kl, mut loc_clipfrac, mut loc_entropy) =
                (0.0, 0.0, 0.0, 0.0);
            // A location chosen on an episode's last step is never glimpsed (the next frame
            // starts an episode, glimpsed at the centre): it leaves the location terms, whose
            // advantage would be noise for it. The paper code's quirk keeps every sample.
            let quirk = config.quirks.minibatch_mean_location_ratio;
            let loc_mask = (!quirk && !mb.location_mask.is_empty())
                .then(|| Mask::new(&mb.location_mask, &device));
            used_frac += loc_mask.as_ref().map_or(1.0, Mask::used_fraction);
            if let Some(llp) = eval.location_log_probs {
                let loc_logratio = llp.sub(tensor(&mb.location_log_probs, &device));
                let loc_logratio = if quirk {
                    // The paper code's quirk: one ratio per minibatch.
                    let [n] = loc_logratio.dims();
                    loc_logratio.mean().expand([n])
                } else {
                    loc_logratio
                };
                let (loc_loss, k, c) =
                    clipped_surrogate(loc_logratio, &adv, config.loc_clip_coef, loc_mask.as_ref());
                loc_loss_v = f64::from(loc_loss.clone().into_scalar::<f32>());
                (loc_kl, loc_clipfrac) = (k, c);
                loss = loss.add(loc_loss);
            }
            if let Some(h) = eval.location_entropy {
                let h = mean_over(h, loc_mask.as_ref());
                loc_entropy = f64::from(h.clone().into_scalar::<f32>());
                if config.loc_ent_coef > 0.0 {
                    loss = loss.sub(h.mul_scalar(config.loc_ent_coef));
                }
            }

            let returns = tensor(&mb.returns, &device);
            let value_loss = if config.clip_vloss {
                let old = tensor(&mb.values, &device);
                let unclipped = eval.values.clone().sub(returns.clone()).square();
                let clipped = old
                    .clone()
                    .add(
                        eval.values
                            .sub(old)
                            .clamp(-config.clip_coef, config.clip_coef),
                    )
                    .sub(returns)
                    .square();
                unclipped.max_pair(clipped).mean().mul_scalar(0.5)
            } else {
                eval.values.sub(returns).square().mean().mul_scalar(0.5)
            };
            let entropy = eval.action_entropy.mean();
            let loss = loss
                .add(value_loss.clone().mul_scalar(config.vf_coef))
                .sub(entropy.clone().mul_scalar(config.ent_coef));

            let loss_v = f64::from(loss.clone().into_scalar::<f32>());
            if !loss_v.is_finite() {
                return Err(PpoError::NonFinite {
                    update,
                    what: "the PPO loss",
                    value: loss_v,
                });
            }
            let (m, [norm, norm_main, norm_location]) = optimizers.step(
                model,
                loss,
                config.learning_rate * lr_frac,
                config.loc_learning_rate * lr_frac,
                config.max_grad_norm,
            );
            model = m;
            if !norm.is_finite() {
                return Err(PpoError::NonFinite {
                    update,
                    what: "the gradient norm",
                    value: norm,
                });
            }
            stats.policy_loss += f64::from(pg_loss.into_scalar::<f32>());
            stats.loc_loss += loc_loss_v;
            stats.value_loss += f64::from(value_loss.into_scalar::<f32>());
            stats.action_entropy += f64::from(entropy.into_scalar::<f32>());
            stats.loc_entropy += loc_entropy;
            stats.action_approx_kl += kl;
            stats.loc_approx_kl += loc_kl;
            stats.action_clipfrac += clipfrac;
            stats.loc_clipfrac += loc_clipfrac;
            stats.grad_norm += norm;
            stats.grad_norm_main += norm_main;
            stats.grad_norm_location += norm_location;
            count += 1.0;
            epoch_kl += kl;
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
    for v in [
        &mut stats.policy_loss,
        &mut stats.loc_loss,
        &mut stats.value_loss,
        &mut stats.action_entropy,
        &mut stats.loc_entropy,
        &mut stats.action_approx_kl,
        &mut stats.loc_approx_kl,
        &mut stats.action_clipfrac,
        &mut stats.loc_clipfrac,
        &mut stats.grad_norm,
        &mut stats.grad_norm_main,
        &mut stats.grad_norm_location,
    ] {
        *v /= count;
    }
    stats.loc_used_frac = used_frac / count;
    Ok((model, stats))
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
