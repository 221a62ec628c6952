//! One PPO update over a rollout (spec §5): both policies' clipped losses, the clipped value
//! loss, the action entropy bonus, per-minibatch advantage normalisation, whole-sequence
//! minibatches, K epochs, optional target-KL stop, global grad-norm clip and two learning
//! rates.

use burn::module::ParamId;
use burn::optim::ModuleOptimizer;
use burn::optim::{GradientsAccumulator, GradientsParams};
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
    /// Two Adams with `config.adam_eps`, the second over `model`'s location parameters
    /// (burn's Adam, stepped in one pass per parameter on burn-flex:
    /// [`gbac_networks::fused::adam`]).
    pub fn new<A: Agent>(model: &A, config: &TrainConfig) -> Self {
        let adam = || gbac_networks::fused::adam(config.adam_eps as f32);
        Self {
            main: adam(),
            location: adam(),
            location_ids: model.location_param_ids(),
        }
    }

    /// One step on `loss`: its gradients, then [`apply`](Self::apply).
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
        let location = GradientsParams::from_params(&mut raw, &model, &self.location_ids);
        let main = GradientsParams::from_module(&mut raw, &model);
        self.apply(model, main, location, lr, loc_lr, max_grad_norm)
    }

    /// Clip the global norm of `main` and `location` together, then step each optimiser on
    /// its parameters (nothing when the norm is not finite).
    /// Returns the model and the norms before clipping: `[global, main, location]`.
    pub fn apply<A: Agent>(
        &mut self,
        model: A,
        mut main: GradientsParams,
        mut location: GradientsParams,
        lr: f64,
        loc_lr: f64,
        max_grad_norm: f64,
    ) -> (A, [f64; 3]) {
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
}

impl Mask {
    fn new(host: &[f32], device: &Device) -> Self {
        Self {
            host: host.to_vec(),
            tensor: tensor(host, device),
        }
    }

    fn uses(&self, i: usize) -> bool {
        self.host[i] > 0.0
    }

    fn used(&self) -> usize {
        used(&self.host)
    }
}

/// Samples a 0/1 mask uses.
fn used(mask: &[f32]) -> usize {
    mask.iter().filter(|&&v| v > 0.0).count()
}

/// Sum of `t` over `mask`'s samples (all without one), divided by `count`: a shard's part of
/// a mean over the whole minibatch, whose count of (used) samples is `count`.
fn part_of_mean(t: Tensor<1>, mask: Option<&Mask>, count: usize) -> Tensor<1> {
    let t = match mask {
        Some(m) => t.mul(m.tensor.clone()),
        None => t,
    };
    t.sum().div_scalar(count.max(1) as f64)
}

/// Host sums of a ratio's statistics over the samples used: `(r - 1) - ln r` summed, `-ln r`
/// summed, the clipped ratios counted, and the samples counted. Shards add up;
/// [`Ratios::means`] gives the approximate KL and the clip fraction.
#[derive(Debug, Clone, Copy, Default)]
struct Ratios {
    kl_sum: f64,
    neg_logratio_sum: f64,
    clipped: f64,
    samples: f64,
}

impl Ratios {
    fn add(&mut self, other: &Self) {
        self.kl_sum += other.kl_sum;
        self.neg_logratio_sum += other.neg_logratio_sum;
        self.clipped += other.clipped;
        self.samples += other.samples;
    }

    /// `(approx_kl, clipfrac)` over the samples counted (zeros when there are none): the
    /// approximate KL as CleanRL's `mean((r - 1) - ln r)`, never negative.
    fn means(&self) -> (f64, f64) {
        let n = self.samples.max(1.0);
        (self.kl_sum / n, self.clipped / n)
    }

    /// The paper's approximate KL, `mean(old - new log-prob) = mean(-ln r)` (CleanRL's
    /// `old_approx_kl`), which its CarRacing scripts' early stop reads; it can be negative.
    fn old_approx_kl(&self) -> f64 {
        self.neg_logratio_sum / self.samples.max(1.0)
    }
}

/// `max(-A r, -A clip(r))` summed over the samples `mask` uses (all without one) and divided
/// by `count`, the whole minibatch's number of such samples; also the host [`Ratios`] of the
/// same samples.
fn clipped_surrogate(
    logratio: Tensor<1>,
    advantages: &Tensor<1>,
    clip: f64,
    mask: Option<&Mask>,
    count: usize,
) -> (Tensor<1>, Ratios) {
    let lr = host(&logratio.clone().detach());
    let mut ratios = Ratios::default();
    for (i, &l) in lr.iter().enumerate() {
        if mask.is_none_or(|m| m.uses(i)) {
            let l = f64::from(l);
            ratios.kl_sum += (l.exp() - 1.0) - l;
            ratios.neg_logratio_sum -= l;
            ratios.clipped += f64::from(u8::from((l.exp() - 1.0).abs() > clip));
            ratios.samples += 1.0;
        }
    }
    let ratio = logratio.exp();
    let a = ratio.clone().mul(advantages.clone()).neg();
    let b = ratio
        .clamp(1.0 - clip, 1.0 + clip)
        .mul(advantages.clone())
        .neg();
    (part_of_mean(a.max_pair(b), mask, count), ratios)
}

/// The whole minibatch's sample counts that each shard's loss divides by, so that the
/// shards' losses (and gradients) add up to the minibatch's.
#[derive(Debug, Clone, Copy)]
struct Counts {
    /// Samples in the minibatch.
    samples: usize,
    /// Samples whose chosen location is glimpsed (the location terms' mean; `samples` when
    /// every sample counts).
    location_used: usize,
}

/// One shard's loss and what it measured on the host.
struct ShardLoss {
    /// The shard's part of the minibatch loss the optimisers step on.
    loss: Tensor<1>,
    stats: ShardStats,
}

/// One shard's host figures; shards add up ([`ShardStats::add`]) to the minibatch's.
#[derive(Debug, Clone, Copy, Default)]
struct ShardStats {
    /// Parts of the minibatch means (already divided by the minibatch's counts).
    policy_loss: f64,
    loc_loss: f64,
    value_loss: f64,
    action_entropy: f64,
    loc_entropy: f64,
    action: Ratios,
    location: Ratios,
    /// Samples whose location is glimpsed, and samples with a location.
    loc_used: f64,
    loc_samples: f64,
}

impl ShardStats {
    fn add(&mut self, o: &Self) {
        self.policy_loss += o.policy_loss;
        self.loc_loss += o.loc_loss;
        self.value_loss += o.value_loss;
        self.action_entropy += o.action_entropy;
        self.loc_entropy += o.loc_entropy;
        self.action.add(&o.action);
        self.location.add(&o.location);
        self.loc_used += o.loc_used;
        self.loc_samples += o.loc_samples;
    }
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
    /// The paper's estimator of the action KL ([`Ratios::old_approx_kl`]), for
    /// `quirks.kl_stop_last_minibatch`.
    action_old_approx_kl: f64,
    loc_approx_kl: f64,
    action_clipfrac: f64,
    loc_clipfrac: f64,
    loc_used_frac: f64,
}

impl From<ShardStats> for MinibatchStats {
    fn from(s: ShardStats) -> Self {
        let (action_approx_kl, action_clipfrac) = s.action.means();
        let (loc_approx_kl, loc_clipfrac) = s.location.means();
        Self {
            policy_loss: s.policy_loss,
            loc_loss: s.loc_loss,
            value_loss: s.value_loss,
            action_entropy: s.action_entropy,
            loc_entropy: s.loc_entropy,
            action_approx_kl,
            action_old_approx_kl: s.action.old_approx_kl(),
            loc_approx_kl,
            action_clipfrac,
            loc_clipfrac,
            loc_used_frac: if s.loc_samples > 0.0 {
                s.loc_used / s.loc_samples
            } else {
                1.0
            },
        }
    }
}

/// The location policy's terms: its clipped surrogate (with its ratio statistics) and its
/// entropy, both over the samples whose location is glimpsed.
struct LocationTerms {
    /// The clipped surrogate, added to the loss.
    surrogate_loss: Option<Tensor<1>>,
    /// `loc_ent_coef` times the entropy, subtracted from the loss.
    entropy_bonus: Option<Tensor<1>>,
    surrogate: f64,
    ratios: Ratios,
    entropy: f64,
    used: usize,
    samples: usize,
}

/// Whether the location terms leave out the samples whose location is never glimpsed.
fn location_masked(mb: &Minibatch, config: &TrainConfig) -> bool {
    // A location chosen on an episode's last step is never glimpsed (the next frame starts
    // an episode, glimpsed at the centre): it leaves the location terms, whose advantage
    // would be noise for it. The paper code's quirk keeps every sample.
    !config.quirks.minibatch_mean_location_ratio && !mb.location_mask.is_empty()
}

fn location_terms(
    eval_log_probs: Option<Tensor<1>>,
    eval_entropy: Option<Tensor<1>>,
    mb: &Minibatch,
    adv: &Tensor<1>,
    counts: Counts,
    config: &TrainConfig,
    device: &Device,
) -> LocationTerms {
    let quirk = config.quirks.minibatch_mean_location_ratio;
    let mask = location_masked(mb, config).then(|| Mask::new(&mb.location_mask, device));
    let mut terms = LocationTerms {
        surrogate_loss: None,
        entropy_bonus: None,
        surrogate: 0.0,
        ratios: Ratios::default(),
        entropy: 0.0,
        used: mask.as_ref().map_or(mb.location_mask.len(), Mask::used),
        samples: mb.location_mask.len(),
    };
    if let Some(llp) = eval_log_probs {
        let logratio = llp.sub(tensor(&mb.location_log_probs, device));
        let logratio = if quirk {
            // The paper code's quirk: one ratio per minibatch (so the update runs such a
            // minibatch as one shard: `shards_for`).
            let [n] = logratio.dims();
            logratio.mean().expand([n])
        } else {
            logratio
        };
        let (loss, ratios) = clipped_surrogate(
            logratio,
            adv,
            config.loc_clip_coef,
            mask.as_ref(),
            counts.location_used,
        );
        terms.surrogate = f64::from(loss.clone().into_scalar::<f32>());
        terms.ratios = ratios;
        terms.surrogate_loss = Some(loss);
    }
    if let Some(h) = eval_entropy {
        let h = part_of_mean(h, mask.as_ref(), counts.location_used);
        terms.entropy = f64::from(h.clone().into_scalar::<f32>());
        if config.loc_ent_coef > 0.0 {
            terms.entropy_bonus = Some(h.mul_scalar(config.loc_ent_coef));
        }
    }
    terms
}

/// Half the mean squared error of the values, clipped around the old values by
/// `clip_coef` when `clip_vloss` (CleanRL's); this shard's part of the minibatch's mean.
fn value_loss(
    values: Tensor<1>,
    mb: &Minibatch,
    samples: usize,
    config: &TrainConfig,
    device: &Device,
) -> Tensor<1> {
    let returns = tensor(&mb.returns, device);
    let squared = if config.clip_vloss {
        let old = tensor(&mb.values, device);
        let unclipped = values.clone().sub(returns.clone()).square();
        let clipped = old
            .clone()
            .add(values.sub(old).clamp(-config.clip_coef, config.clip_coef))
            .sub(returns)
            .square();
        unclipped.max_pair(clipped)
    } else {
        values.sub(returns).square()
    };
    part_of_mean(squared, None, samples).mul_scalar(0.5)
}

/// One shard's part of the PPO loss of its minibatch, evaluated by the model: the action
/// policy's clipped surrogate, the location policy's terms, the value loss and the action
/// entropy bonus, each summed over the shard and divided by the whole minibatch's `counts`
/// (so a minibatch of one shard is its plain mean). `advantages` are the shard's, already
/// normalised over the whole minibatch.
fn shard_loss(
    eval: Evaluation,
    mb: &Minibatch,
    advantages: &[f32],
    counts: Counts,
    config: &TrainConfig,
    device: &Device,
) -> ShardLoss {
    let adv = tensor(advantages, device);
    let logratio = eval.action_log_probs.sub(tensor(&mb.log_probs, device));
    let (pg_loss, action) =
        clipped_surrogate(logratio, &adv, config.clip_coef, None, counts.samples);
    let loc = location_terms(
        eval.location_log_probs,
        eval.location_entropy,
        mb,
        &adv,
        counts,
        config,
        device,
    );
    let value_loss = value_loss(eval.values, mb, counts.samples, config, device);
    let entropy = part_of_mean(eval.action_entropy, None, counts.samples);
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
    ShardLoss {
        loss,
        stats: ShardStats {
            policy_loss: f64::from(pg_loss.into_scalar::<f32>()),
            loc_loss: loc.surrogate,
            value_loss: f64::from(value_loss.into_scalar::<f32>()),
            action_entropy: f64::from(entropy.into_scalar::<f32>()),
            loc_entropy: loc.entropy,
            action,
            location: loc.ratios,
            loc_used: loc.used as f64,
            loc_samples: loc.samples as f64,
        },
    }
}

/// A shard's loss, its value on the host, and its gradients split into the main and the
/// location parameters'.
struct ShardGrads {
    loss: f64,
    stats: ShardStats,
    main: GradientsParams,
    location: GradientsParams,
}

/// Forward and backward of one shard on `model` (a replica of its own when the shard runs on
/// another thread).
fn shard_grads<A: Agent>(
    model: &A,
    mb: &Minibatch,
    advantages: &[f32],
    counts: Counts,
    location_ids: &[ParamId],
    config: &TrainConfig,
    device: &Device,
) -> Result<ShardGrads, PpoError> {
    let ShardLoss { loss, stats } = shard_loss(
        model.evaluate(&mb.batch())?,
        mb,
        advantages,
        counts,
        config,
        device,
    );
    let value = f64::from(loss.clone().into_scalar::<f32>());
    let mut raw = loss.backward();
    let location = GradientsParams::from_params(&mut raw, model, location_ids);
    let main = GradientsParams::from_module(&mut raw, model);
    Ok(ShardGrads {
        loss: value,
        stats,
        main,
        location,
    })
}

/// How many shards a minibatch of `sequences` runs as: `config.update_shards`, at most one
/// per sequence, and one when the paper code's per-minibatch location ratio needs the whole
/// minibatch at once.
fn shards_for(sequences: usize, config: &TrainConfig) -> usize {
    if config.quirks.minibatch_mean_location_ratio {
        1
    } else {
        config.update_shards.clamp(1, sequences.max(1))
    }
}

/// The sequences of a minibatch in `shards` contiguous parts, as equal as they go.
fn split(seqs: &[usize], shards: usize) -> Vec<&[usize]> {
    let (per, extra) = (seqs.len() / shards, seqs.len() % shards);
    let mut parts = Vec::with_capacity(shards);
    let mut at = 0;
    for i in 0..shards {
        let len = per + usize::from(i < extra);
        parts.push(&seqs[at..at + len]);
        at += len;
    }
    parts
}

/// One minibatch's loss and gradients, its sequences split into shards: shard 0 on the
/// calling thread, each other shard on a scoped thread of its own with a replica of the
/// model (`fork`: same parameters, a graph of its own). Each shard's loss is its part of
/// the minibatch's (the minibatch's advantage normalisation and sample counts), so the
/// summed gradients equal the one-shard gradients up to float summation order. The split
/// is fixed by the minibatch, so a run's numbers do not depend on the machine's load or
/// its cores.
fn minibatch_grads<A: Agent>(
    model: &A,
    rollout: &Rollout,
    seqs: &[usize],
    location_ids: &[ParamId],
    config: &TrainConfig,
    device: &Device,
) -> Result<ShardGrads, PpoError> {
    let (shards, parts): (usize, Vec<Minibatch>) = if config.quirks.steps_as_sequence {
        // `seqs` are steps here, and one sequence cannot be split.
        (1, vec![rollout.steps_as_sequence(seqs)])
    } else {
        let shards = shards_for(seqs.len(), config);
        let parts = split(seqs, shards)
            .into_iter()
            .map(|part| rollout.minibatch(part))
            .collect();
        (shards, parts)
    };
    let all_adv: Vec<f32> = parts
        .iter()
        .flat_map(|mb| mb.advantages.iter().copied())
        .collect();
    let adv = if config.norm_adv {
        normalise(&all_adv)
    } else {
        all_adv
    };
    let samples = adv.len();
    let location_used = if parts.iter().any(|mb| location_masked(mb, config)) {
        parts.iter().map(|mb| used(&mb.location_mask)).sum()
    } else {
        samples
    };
    let counts = Counts {
        samples,
        location_used,
    };
    let mut adv_parts = Vec::with_capacity(shards);
    let mut at = 0;
    for mb in &parts {
        adv_parts.push(&adv[at..at + mb.advantages.len()]);
        at += mb.advantages.len();
    }
    if shards == 1 {
        return shard_grads(
            model,
            &parts[0],
            adv_parts[0],
            counts,
            location_ids,
            config,
            device,
        );
    }
    let mut parts = parts.into_iter();
    let first = parts.next().expect("at least one shard");
    let results: Vec<Result<ShardGrads, PpoError>> = std::thread::scope(|s| {
        let others: Vec<_> = parts
            .zip(&adv_parts[1..])
            .map(|(mb, adv)| {
                let replica = model.clone().fork(device);
                s.spawn(move || {
                    gbac_networks::fused::one_thread(|| {
                        shard_grads(&replica, &mb, adv, counts, location_ids, config, device)
                    })
                })
            })
            .collect();
        let mut results = vec![gbac_networks::fused::one_thread(|| {
            shard_grads(
                model,
                &first,
                adv_parts[0],
                counts,
                location_ids,
                config,
                device,
            )
        })];
        results.extend(
            others
                .into_iter()
                .map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p))),
        );
        results
    });
    let mut results = results.into_iter();
    let mut total = results.next().expect("at least one shard")?;
    let (mut main, mut location) = (
        GradientsAccumulator::<A>::new(),
        GradientsAccumulator::<A>::new(),
    );
    main.accumulate(model, total.main);
    location.accumulate(model, total.location);
    for r in results {
        let r = r?;
        total.loss += r.loss;
        total.stats.add(&r.stats);
        main.accumulate(model, r.main);
        location.accumulate(model, r.location);
    }
    total.main = main.grads();
    total.location = location.grads();
    Ok(total)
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
    // What a minibatch is cut from: the rollout's sequences, or with
    // `quirks.steps_as_sequence` its steps (the paper's CarRacing minibatches).
    let (mut envs, per): (Vec<usize>, usize) = if config.quirks.steps_as_sequence {
        let steps = rollout.num_steps;
        ((0..steps).collect(), steps / config.num_minibatches.max(1))
    } else {
        (
            (0..rollout.num_sequences()).collect(),
            config.sequences_per_minibatch(),
        )
    };
    let mut stats = UpdateStats::default();
    let mut count = 0.0;
    for epoch in 0..config.update_epochs {
        envs.shuffle(rng);
        let (mut epoch_kl, mut epoch_mbs, mut last_kl) = (0.0, 0.0, 0.0);
        for chunk in envs.chunks(per) {
            let ShardGrads {
                loss,
                stats: shard_stats,
                main,
                location,
            } = minibatch_grads(
                &model,
                rollout,
                chunk,
                &optimizers.location_ids,
                config,
                &device,
            )?;
            if !loss.is_finite() {
                return Err(non_finite("the PPO loss", loss));
            }
            let (m, norms) = optimizers.apply(
                model,
                main,
                location,
                config.learning_rate * lr_frac,
                config.loc_learning_rate * lr_frac,
                config.max_grad_norm,
            );
            model = m;
            if !norms[0].is_finite() {
                return Err(non_finite("the gradient norm", norms[0]));
            }
            let mb_stats = MinibatchStats::from(shard_stats);
            stats.add(&mb_stats, norms);
            count += 1.0;
            epoch_kl += mb_stats.action_approx_kl;
            epoch_mbs += 1.0;
            last_kl = mb_stats.action_old_approx_kl;
        }
        stats.epochs = epoch + 1;
        if kl_stops(config, epoch_kl / epoch_mbs, last_kl) {
            break;
        }
    }
    Ok((model, stats.into_means(count)))
}

/// Whether the epochs stop after one whose approximate KL passed `config.target_kl`: the
/// epoch's mean of CleanRL's `(r - 1) - ln r` over its minibatches, or, with
/// `quirks.kl_stop_last_minibatch`, the paper's `mean(old - new log-prob)` of its last
/// minibatch (`last`).
fn kl_stops(config: &TrainConfig, epoch_mean: f64, last: f64) -> bool {
    let kl = if config.quirks.kl_stop_last_minibatch {
        last
    } else {
        epoch_mean
    };
    config.target_kl.is_some_and(|target| kl > target)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_kl_stop_reads_the_epoch_mean_or_the_last_minibatch() {
        let mut config = TrainConfig::car_racing();
        assert!(!kl_stops(&config, 0.02, 0.05), "the mean is under 0.03");
        assert!(kl_stops(&config, 0.031, 0.0));
        config.quirks.kl_stop_last_minibatch = true;
        assert!(kl_stops(&config, 0.02, 0.05), "the last minibatch is over");
        assert!(!kl_stops(&config, 0.5, 0.03), "not over: equal");
        config.target_kl = None;
        assert!(!kl_stops(&config, 9.0, 9.0));
    }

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
        let (loss, ratios) = clipped_surrogate(logratio, &adv, 0.2, None, 2);
        let l: f32 = loss.into_scalar();
        let want = (-(1.2f64) + 0.8) / 2.0;
        assert!((f64::from(l) - want).abs() < 1e-6, "{l} vs {want}");
        let (kl, clipfrac) = ratios.means();
        assert_eq!(clipfrac, 1.0);
        let want_kl = ((0.5f64.exp() - 1.0 - 0.5) + ((-0.5f64).exp() - 1.0 + 0.5)) / 2.0;
        assert!((kl - want_kl).abs() < 1e-6);
    }

    /// One minibatch of CarRacing's Gaussian policy in PyTorch
    /// (`scripts/continuous_policy_reference.py`).
    #[derive(Deserialize)]
    struct TorchCase {
        name: String,
        mean_old: Vec<f32>,
        log_std_old: Vec<f32>,
        mean_new: Vec<f32>,
        log_std_new: Vec<f32>,
        actions: Vec<f32>,
        advantages: Vec<f32>,
        logp_old: Vec<f32>,
        logp_new: Vec<f32>,
        entropy_new: Vec<f32>,
        ratio: Vec<f32>,
        paper_approx_kl: f64,
        cleanrl_old_approx_kl: f64,
        cleanrl_approx_kl: f64,
        cleanrl_clipfrac: f64,
        pg_loss: f64,
    }

    #[derive(Deserialize)]
    struct TorchFixture {
        clip_coef: f64,
        dims: usize,
        cases: Vec<TorchCase>,
    }

    /// gbac's Gaussian log-probs, entropy, ratios, clip fraction, both approximate KLs and
    /// the clipped surrogate on the same minibatches as the paper's CarRacing scripts and
    /// CleanRL's `ppo_continuous_action.py`, each computed in PyTorch: from the initial
    /// log-std to a collapsed one, with most samples clipped in the last case.
    #[test]
    fn the_continuous_policy_figures_match_pytorchs() {
        let fixture: TorchFixture = serde_json::from_str(include_str!(
            "../tests/fixtures/continuous-policy-torch.json"
        ))
        .expect("the fixture parses");
        let device = Device::flex();
        let close = |got: f64, want: f64, tol: f64, what: &str, case: &str| {
            assert!(
                (got - want).abs() <= tol * (1.0 + want.abs()),
                "{case}: {what} {got} vs PyTorch's {want}"
            );
        };
        for c in &fixture.cases {
            let n = c.advantages.len();
            let dist = |mean: &[f32], log_std: &[f32]| {
                gbac_networks::distributions::DiagGaussian::new(
                    tensor(mean, &device).reshape([n, fixture.dims]),
                    tensor(log_std, &device),
                )
            };
            let actions = tensor(&c.actions, &device).reshape([n, fixture.dims]);
            let old = host(&dist(&c.mean_old, &c.log_std_old).log_prob(actions.clone()));
            let new_dist = dist(&c.mean_new, &c.log_std_new);
            let new = host(&new_dist.log_prob(actions));
            let entropy = host(&new_dist.entropy());
            for i in 0..n {
                let name = c.name.as_str();
                close(
                    old[i].into(),
                    c.logp_old[i].into(),
                    1e-5,
                    "old log-prob",
                    name,
                );
                close(
                    new[i].into(),
                    c.logp_new[i].into(),
                    1e-5,
                    "new log-prob",
                    name,
                );
                close(
                    entropy[i].into(),
                    c.entropy_new[i].into(),
                    1e-6,
                    "entropy",
                    name,
                );
                let ratio = f64::from(new[i] - old[i]).exp();
                close(ratio, c.ratio[i].into(), 1e-4, "ratio", name);
            }
            let logratio = tensor(&new, &device).sub(tensor(&old, &device));
            let adv = tensor(&normalise(&c.advantages), &device);
            let (loss, ratios) = clipped_surrogate(logratio, &adv, fixture.clip_coef, None, n);
            let (kl, clipfrac) = ratios.means();
            close(kl, c.cleanrl_approx_kl, 1e-4, "approx KL", &c.name);
            close(
                ratios.old_approx_kl(),
                c.cleanrl_old_approx_kl,
                1e-4,
                "old approx KL",
                &c.name,
            );
            close(
                ratios.old_approx_kl(),
                c.paper_approx_kl,
                1e-4,
                "the paper's KL",
                &c.name,
            );
            // A ratio within float rounding of the clip bound may count on either side.
            assert!(
                (clipfrac - c.cleanrl_clipfrac).abs() <= 1.0 / n as f64 + 1e-12,
                "{}: clip fraction {clipfrac} vs PyTorch's {}",
                c.name,
                c.cleanrl_clipfrac
            );
            close(
                loss.into_scalar::<f32>().into(),
                c.pg_loss,
                1e-4,
                "surrogate",
                &c.name,
            );
        }
        let last = fixture.cases.last().expect("cases");
        assert!(
            last.cleanrl_clipfrac > 0.5,
            "the last case is mostly clipped"
        );
    }

    #[test]
    fn the_masked_surrogate_averages_over_the_used_samples_only() {
        let device = Device::flex();
        // Ratios 1 (log 0): per-sample loss -A. Samples 0 and 2 used: mean of -1 and -3.
        let logratio = tensor(&[0.0, 0.0, 0.0, 0.0], &device);
        let adv = tensor(&[1.0, 2.0, 3.0, 4.0], &device);
        let mask = Mask::new(&[1.0, 0.0, 1.0, 0.0], &device);
        assert_eq!(mask.used(), 2);
        let (loss, ratios) = clipped_surrogate(logratio.clone(), &adv, 0.2, Some(&mask), 2);
        assert_eq!(loss.into_scalar::<f32>(), -2.0);
        assert_eq!(ratios.means(), (0.0, 0.0));
        // The statistics count the used samples only: one clipped ratio of two used.
        let mixed = tensor(&[0.5, 0.0, 0.0, 0.5], &device);
        let (_, ratios) = clipped_surrogate(mixed, &adv, 0.2, Some(&mask), 2);
        assert_eq!(ratios.means().1, 0.5);
        // Nothing used: a zero loss, not a NaN.
        let none = Mask::new(&[0.0; 4], &device);
        let (loss, _) = clipped_surrogate(logratio, &adv, 0.2, Some(&none), 0);
        assert_eq!(loss.into_scalar::<f32>(), 0.0);
    }

    #[test]
    fn two_shards_parts_of_a_mean_add_up_to_the_whole_mean() {
        let device = Device::flex();
        // Samples 0..4 with mask [1, 0, 1, 1] over the minibatch: 3 used. Split [0, 1] | [2, 3].
        let lr = [0.3f32, -0.1, 0.05, -0.4];
        let adv = [1.0f32, -2.0, 0.5, 1.5];
        let mask = [1.0f32, 0.0, 1.0, 1.0];
        let whole = clipped_surrogate(
            tensor(&lr, &device),
            &tensor(&adv, &device),
            0.2,
            Some(&Mask::new(&mask, &device)),
            3,
        );
        let part = |r: std::ops::Range<usize>| {
            clipped_surrogate(
                tensor(&lr[r.clone()], &device),
                &tensor(&adv[r.clone()], &device),
                0.2,
                Some(&Mask::new(&mask[r], &device)),
                3,
            )
        };
        let (a, b) = (part(0..2), part(2..4));
        let sum = a.0.into_scalar::<f32>() + b.0.into_scalar::<f32>();
        approx::assert_relative_eq!(sum, whole.0.into_scalar::<f32>(), max_relative = 1e-6);
        let mut ratios = a.1;
        ratios.add(&b.1);
        let (kl, clip) = ratios.means();
        let (wkl, wclip) = whole.1.means();
        approx::assert_relative_eq!(kl, wkl, max_relative = 1e-12);
        assert_eq!(clip, wclip);
    }

    #[test]
    fn minibatches_split_into_contiguous_near_equal_shards() {
        let seqs = [4, 1, 7, 2, 0];
        assert_eq!(split(&seqs, 2), vec![&[4, 1, 7][..], &[2, 0][..]]);
        assert_eq!(split(&seqs, 1), vec![&seqs[..]]);
        let mut config = TrainConfig::atari();
        config.update_shards = 2;
        assert_eq!(shards_for(2, &config), 2);
        assert_eq!(shards_for(1, &config), 1, "one sequence cannot be split");
        config.quirks.minibatch_mean_location_ratio = true;
        assert_eq!(
            shards_for(2, &config),
            1,
            "the quirk's ratio needs the whole minibatch"
        );
    }
}
