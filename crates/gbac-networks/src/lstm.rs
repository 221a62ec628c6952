//! A fused LSTM cell: one `[H, 4H]` matmul per timestep.
//!
//! burn's `nn::Lstm` runs eight small matmuls per step (an input and a hidden linear for each
//! gate) and has no reset mask. GBAC's recurrences are stepped one timestep at a time with the
//! state zeroed at episode boundaries, and the training minibatch is bound by the number of
//! operations, not by arithmetic, so this cell
//!
//! - projects the inputs of *all* timesteps in one `[T * B, d_in] x [d_in, 4H]` matmul (both
//!   bias vectors folded in once),
//! - then steps only the recurrence: one `[B, H] x [H, 4H]` matmul, one sigmoid and one tanh
//!   over the gates, and multiplies `h, c` by `1 - done` only at steps where some env is done.
//!
//! Parameters follow PyTorch's `nn.LSTM` exactly (gate order i, f, g, o; two bias vectors,
//! `4H * (d_in + H) + 8H` parameters), so counts match the paper's code.

use burn::config::Config;
use burn::module::Module;
use burn::nn::Linear;
use burn::tensor::activation::sigmoid;
use burn::tensor::{Device, Tensor};
use rand::Rng;

use crate::init::{UNIT_GAIN, linear};

/// Configuration of a [`FusedLstm`].
///
/// ```
/// use gbac_networks::lstm::LstmConfig;
///
/// let lstm = LstmConfig::new(384, 128).init(&burn::tensor::Device::flex());
/// assert_eq!(burn::module::Module::num_params(&lstm), 4 * 128 * (384 + 128) + 8 * 128);
/// ```
#[derive(Config, Debug)]
pub struct LstmConfig {
    /// Input features.
    pub d_input: usize,
    /// Hidden (and cell) size `H`.
    pub d_hidden: usize,
}

impl LstmConfig {
    /// Build with orthogonal weights (gain 1) and zero biases (spec §3), from a fixed seed.
    pub fn init(&self, device: &Device) -> FusedLstm {
        self.init_with_rng(&mut crate::default_init_rng(), device)
    }

    /// Build with orthogonal weights (gain 1) and zero biases, drawing from `rng`.
    pub fn init_with_rng<R: Rng + ?Sized>(&self, rng: &mut R, device: &Device) -> FusedLstm {
        let gates = 4 * self.d_hidden;
        FusedLstm {
            input: linear(self.d_input, gates, UNIT_GAIN, rng, device),
            hidden: linear(self.d_hidden, gates, UNIT_GAIN, rng, device),
            d_hidden: self.d_hidden,
        }
    }
}

/// An LSTM layer stepped one timestep at a time (see the [module docs](self)).
#[derive(Module, Debug)]
pub struct FusedLstm {
    /// Input weights `[d_in, 4H]` and `bias_ih`.
    pub input: Linear,
    /// Hidden weights `[H, 4H]` and `bias_hh`.
    pub hidden: Linear,
    d_hidden: usize,
}

/// The state of an LSTM over a batch: hidden `h` and cell `c`, each `[B, H]`.
#[derive(Debug, Clone)]
pub struct LstmState {
    /// Hidden state `[B, H]`.
    pub h: Tensor<2>,
    /// Cell state `[B, H]`.
    pub c: Tensor<2>,
}

impl LstmState {
    /// All-zero state for `batch` sequences.
    pub fn zeros(batch: usize, d_hidden: usize, device: &Device) -> Self {
        Self {
            h: Tensor::zeros([batch, d_hidden], device),
            c: Tensor::zeros([batch, d_hidden], device),
        }
    }

    /// The state multiplied by `keep` `[B, 1]` (`1 - done`): zero where an episode starts.
    pub fn masked(self, keep: Tensor<2>) -> Self {
        Self {
            h: self.h.mul(keep.clone()),
            c: self.c.mul(keep),
        }
    }

    /// The rows `indices` of the state (a minibatch of envs).
    pub fn select(&self, indices: &[usize]) -> Self {
        let device = self.h.device();
        let idx = Tensor::<1, burn::tensor::Int>::from_data(
            burn::tensor::TensorData::new(
                indices.iter().map(|&i| i as i64).collect::<Vec<_>>(),
                [indices.len()],
            ),
            &device,
        );
        Self {
            h: self.h.clone().select(0, idx.clone()),
            c: self.c.clone().select(0, idx),
        }
    }

    /// The state without autodiff history.
    pub fn detach(self) -> Self {
        Self {
            h: self.h.detach(),
            c: self.c.detach(),
        }
    }
}

impl FusedLstm {
    /// Hidden size `H`.
    pub fn d_hidden(&self) -> usize {
        self.d_hidden
    }

    /// Gate pre-activations from the inputs, both biases included: `[N, d_in] -> [N, 4H]`.
    pub fn project(&self, x: Tensor<2>) -> Tensor<2> {
        let bias_hh = self.hidden.bias.as_ref().map(|b| b.val());
        let projected = self.input.forward(x);
        match bias_hh {
            Some(b) => {
                let [g] = b.dims();
                projected.add(b.reshape([1, g]))
            }
            None => projected,
        }
    }

    /// One step from projected inputs `[B, 4H]` (see [`project`](Self::project)).
    pub fn cell(&self, projected: Tensor<2>, state: LstmState) -> LstmState {
        let h_dim = self.d_hidden;
        let gates = projected.add(state.h.matmul(self.hidden.weight.val()));
        let sig = sigmoid(gates.clone());
        let i = sig.clone().narrow(1, 0, h_dim);
        let f = sig.clone().narrow(1, h_dim, h_dim);
        let o = sig.narrow(1, 3 * h_dim, h_dim);
        let g = gates.narrow(1, 2 * h_dim, h_dim).tanh();
        let c = f.mul(state.c).add(i.mul(g));
        let h = o.mul(c.clone().tanh());
        LstmState { h, c }
    }

    /// One step on inputs `x` `[B, d_in]`; `keep` `[B, 1]` (`1 - done`) zeroes the state first.
    pub fn step(&self, x: Tensor<2>, state: LstmState, keep: Option<Tensor<2>>) -> LstmState {
        let state = match keep {
            Some(k) => state.masked(k),
            None => state,
        };
        self.cell(self.project(x), state)
    }

    /// Run `T` steps over time-major inputs `[T * B, d_in]` from `state`.
    ///
    /// `keep[t]` is `1 - done` `[B, 1]` for step `t`, or `None` when no env starts an episode
    /// there. Returns the hidden states of every step, time-major `[T * B, H]`, and the
    /// final state.
    ///
    /// # Panics
    /// If `x` does not have `keep.len() * B` rows.
    pub fn sequence(
        &self,
        x: Tensor<2>,
        state: LstmState,
        keep: &[Option<Tensor<2>>],
    ) -> (Tensor<2>, LstmState) {
        let steps = keep.len();
        let [rows, _] = x.dims();
        let [batch, _] = state.h.dims();
        assert_eq!(
            rows,
            steps * batch,
            "LSTM input has {rows} rows, expected {steps} x {batch}"
        );
        let projected = self.project(x);
        let mut state = state;
        let mut outputs = Vec::with_capacity(steps);
        for (t, k) in keep.iter().enumerate() {
            if let Some(k) = k {
                state = state.masked(k.clone());
            }
            state = self.cell(projected.clone().narrow(0, t * batch, batch), state);
            outputs.push(state.h.clone());
        }
        (Tensor::cat(outputs, 0), state)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agent::keep_mask;

    #[test]
    fn a_done_step_zeroes_the_state_before_the_cell() {
        let device = Device::flex();
        let lstm = LstmConfig::new(2, 3).init(&device);
        let x = Tensor::<2>::ones([1, 2], &device);
        let big = LstmState {
            h: Tensor::ones([1, 3], &device).mul_scalar(5.0),
            c: Tensor::ones([1, 3], &device).mul_scalar(5.0),
        };
        let reset = lstm.step(x.clone(), big, keep_mask(&[true], &device));
        let fresh = lstm.step(x, LstmState::zeros(1, 3, &device), None);
        assert_eq!(reset.h.into_data(), fresh.h.into_data());
    }
}
