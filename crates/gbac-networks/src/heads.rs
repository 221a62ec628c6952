//! The actor and critic heads every model ends in.

use burn::module::{Module, Param};
use burn::nn::Linear;
use burn::tensor::activation::log_softmax;
use burn::tensor::{Device, Int, Tensor, TensorData};
use rand::Rng;

use crate::NetworkError;
use crate::choice::{ActMode, Actions, ActionsRef, check_len};
use crate::distributions::{
    Categorical, DiagGaussian, LN_SQRT_2PI, argmax, sample_categorical, standard_normal,
};
use crate::init::{ACTOR_GAIN, UNIT_GAIN, linear};
use gbac_spaces::ActionSpec;

/// Actor (categorical logits or Gaussian means with a state-independent log-std initialised
/// at 0) and critic, both linear on the same features.
#[derive(Module, Debug)]
pub struct ActorCritic {
    /// Logits or means, orthogonal gain 0.01.
    pub actor: Linear,
    /// Log-std `[dims]` of a Gaussian actor.
    pub log_std: Option<Param<Tensor<1>>>,
    /// Value, orthogonal gain 1.
    pub critic: Linear,
    #[module(skip)]
    spec: ActionSpec,
}

/// Per-env rollout values of the heads, read back from the device in one transfer.
pub(crate) struct HeadRows {
    /// `[N, cols]`: actor outputs (log-probs or means), value, then any extra columns.
    pub values: Vec<f32>,
    pub cols: usize,
    /// Gaussian log-std, `[dims]`.
    pub log_std: Vec<f32>,
}

impl ActorCritic {
    pub(crate) fn new<R: Rng + ?Sized>(
        d_in: usize,
        spec: ActionSpec,
        rng: &mut R,
        device: &Device,
    ) -> Self {
        let actor = linear(d_in, spec.head_outputs(), ACTOR_GAIN, rng, device);
        let critic = linear(d_in, 1, UNIT_GAIN, rng, device);
        let log_std = match spec {
            ActionSpec::Discrete(_) => None,
            ActionSpec::Continuous(dims) => Some(Param::from_tensor(Tensor::zeros([dims], device))),
        };
        Self {
            actor,
            log_std,
            critic,
            spec,
        }
    }

    /// The action space.
    pub fn spec(&self) -> ActionSpec {
        self.spec
    }

    /// Values `[N]` from features `[N, d]`.
    pub fn value(&self, features: Tensor<2>) -> Tensor<1> {
        let [n, _] = features.dims();
        self.critic.forward(features).reshape([n])
    }

    /// Values read back to the host, from features `[N, d]`.
    pub(crate) fn value_host(&self, features: Tensor<2>) -> Vec<f32> {
        self.value(features)
            .into_data()
            .try_into_vec::<f32>()
            .expect("values are f32")
    }

    /// The rollout step of a model whose heads read `features` `[N, d]` alone: actions,
    /// their log-probs and the values, from one transfer back to the host.
    pub(crate) fn act<R: Rng + ?Sized>(
        &self,
        features: Tensor<2>,
        mode: ActMode,
        rng: &mut R,
    ) -> (Actions, Vec<f32>, Vec<f32>) {
        let [n, _] = features.dims();
        let rows = read_rows(self.rollout_columns(features), self.log_std_host());
        self.choose(&rows, n, mode, rng)
    }

    /// `[N, A + 1]`: log-probs (discrete) or means (continuous), then the value.
    pub(crate) fn rollout_columns(&self, features: Tensor<2>) -> Tensor<2> {
        let out = self.actor.forward(features.clone());
        let out = match self.spec {
            ActionSpec::Discrete(_) => log_softmax(out, 1),
            ActionSpec::Continuous(_) => out,
        };
        Tensor::cat(vec![out, self.critic.forward(features)], 1)
    }

    pub(crate) fn log_std_host(&self) -> Vec<f32> {
        self.log_std
            .as_ref()
            .map(|p| {
                p.val()
                    .into_data()
                    .try_into_vec::<f32>()
                    .expect("log-std is f32")
            })
            .unwrap_or_default()
    }

    /// Sample (or pick greedily) one action per row; returns actions, log-probs and values.
    pub(crate) fn choose<R: Rng + ?Sized>(
        &self,
        rows: &HeadRows,
        envs: usize,
        mode: ActMode,
        rng: &mut R,
    ) -> (Actions, Vec<f32>, Vec<f32>) {
        let a = self.spec.head_outputs();
        let row = |i: usize| &rows.values[i * rows.cols..i * rows.cols + rows.cols];
        let values = (0..envs).map(|i| row(i)[a]).collect();
        match self.spec {
            ActionSpec::Discrete(_) => {
                let mut actions = Vec::with_capacity(envs);
                let mut lps = Vec::with_capacity(envs);
                for i in 0..envs {
                    let lp = &row(i)[..a];
                    let k = match mode {
                        ActMode::Sample => sample_categorical(lp, rng),
                        ActMode::Greedy => argmax(lp),
                    };
                    actions.push(k);
                    lps.push(lp[k]);
                }
                (Actions::Discrete(actions), lps, values)
            }
            ActionSpec::Continuous(dims) => {
                let mut out = Vec::with_capacity(envs * dims);
                let mut lps = Vec::with_capacity(envs);
                for i in 0..envs {
                    let mean = &row(i)[..dims];
                    let mut lp = 0.0f64;
                    for (d, &m) in mean.iter().enumerate() {
                        let log_std = f64::from(rows.log_std[d]);
                        let eps = match mode {
                            ActMode::Sample => standard_normal(rng),
                            ActMode::Greedy => 0.0,
                        };
                        let x = f64::from(m) + log_std.exp() * eps;
                        let x32 = x as f32;
                        let z = (f64::from(x32) - f64::from(m)) / log_std.exp();
                        lp += -0.5 * z * z - log_std - LN_SQRT_2PI;
                        out.push(x32);
                    }
                    lps.push(lp as f32);
                }
                (
                    Actions::Continuous {
                        dim: dims,
                        values: out,
                    },
                    lps,
                    values,
                )
            }
        }
    }

    /// Log-probs, entropies and values `[N]` for stored actions, from features `[N, d]`.
    pub(crate) fn evaluate(
        &self,
        features: Tensor<2>,
        actions: ActionsRef<'_>,
    ) -> Result<(Tensor<1>, Tensor<1>, Tensor<1>), NetworkError> {
        let [n, _] = features.dims();
        let device = features.device();
        let out = self.actor.forward(features.clone());
        let values = self.value(features);
        match (self.spec, actions) {
            (ActionSpec::Discrete(k), ActionsRef::Discrete(a)) => {
                check_len("actions", a.len(), n)?;
                if let Some(bad) = a.iter().find(|&&x| x >= k) {
                    return Err(NetworkError::Actions(format!(
                        "action {bad} is outside Discrete({k})"
                    )));
                }
                let idx = Tensor::<1, Int>::from_data(
                    TensorData::new(a.iter().map(|&x| x as i64).collect::<Vec<_>>(), [n]),
                    &device,
                );
                let dist = Categorical::new(out);
                Ok((dist.log_prob(idx), dist.entropy(), values))
            }
            (ActionSpec::Continuous(dims), ActionsRef::Continuous(a)) => {
                check_len("actions", a.len(), n * dims)?;
                let x = Tensor::<2>::from_data(TensorData::new(a.to_vec(), [n, dims]), &device);
                let log_std = self
                    .log_std
                    .as_ref()
                    .expect("Gaussian actor has a log-std")
                    .val();
                let dist = DiagGaussian::new(out, log_std);
                Ok((dist.log_prob(x), dist.entropy(), values))
            }
            (spec, _) => Err(NetworkError::Actions(format!(
                "stored actions do not match the model's action space {spec:?}"
            ))),
        }
    }
}

/// Read `[N, cols]` columns back to the host in one transfer.
pub(crate) fn read_rows(columns: Tensor<2>, log_std: Vec<f32>) -> HeadRows {
    let [_, cols] = columns.dims();
    HeadRows {
        values: columns
            .into_data()
            .try_into_vec::<f32>()
            .expect("head outputs are f32"),
        cols,
        log_std,
    }
}
