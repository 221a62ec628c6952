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
//! On burn-flex the whole recurrence is one operation with its own backward instead
//! ([`crate::fused`]); [`FusedLstm::sequence_reference`] keeps the step-by-step burn-op path.
//!
//! Parameters follow PyTorch's `nn.LSTM` exactly (gate order i, f, g, o; two bias vectors,
//! `4H * (d_in + H) + 8H` parameters), so counts match the paper's code.

use burn::config::Config;
use burn::module::Module;
use burn::nn::Linear;
use burn::tensor::activation::sigmoid;
use burn::tensor::{Device, Tensor, TensorData};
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

    /// One step on inputs `x` `[B, d_in]`; the state is zeroed first where `dones[b]`.
    ///
    /// # Panics
    /// If `dones` does not have one flag per row of `x`.
    pub fn step(&self, x: Tensor<2>, state: LstmState, dones: &[bool]) -> LstmState {
        let (_, state) = self.sequence(x, state, dones);
        state
    }

    /// Run `T` steps over time-major inputs `[T * B, d_in]` from `state`.
    ///
    /// `dones` are the `T * B` done flags, time-major: at a done step the state is zeroed
    /// before the cell. Returns the hidden states of every step, time-major `[T * B, H]`, and
    /// the final state.
    ///
    /// On burn-flex this runs the recurrence as one fused operation with its own backward
    /// ([`crate::fused`]); elsewhere, or with fused ops off, it is
    /// [`sequence_reference`](Self::sequence_reference). Both give the same outputs and
    /// gradients to float rounding.
    ///
    /// ```
    /// use burn::tensor::{Device, Tensor};
    /// use gbac_networks::lstm::{LstmConfig, LstmState};
    ///
    /// let device = Device::flex();
    /// let lstm = LstmConfig::new(3, 4).init(&device);
    /// // 2 steps of 2 sequences; the second sequence starts an episode at step 1.
    /// let x = Tensor::<2>::ones([4, 3], &device);
    /// let (hs, last) = lstm.sequence(x, LstmState::zeros(2, 4, &device), &[false, false, false, true]);
    /// assert_eq!(hs.dims(), [4, 4]);
    /// assert_eq!(last.c.dims(), [2, 4]);
    /// ```
    ///
    /// # Panics
    /// If `x` does not have `dones.len()` rows, or `dones.len()` is not a multiple of `B`.
    pub fn sequence(
        &self,
        x: Tensor<2>,
        state: LstmState,
        dones: &[bool],
    ) -> (Tensor<2>, LstmState) {
        let [rows, _] = x.dims();
        let [batch, _] = state.h.dims();
        let steps = check_rows(rows, batch, dones);
        let projected = self.project(x);
        #[cfg(feature = "flex")]
        {
            let dims = crate::fused::lstm::Dims {
                steps,
                batch,
                hidden: self.d_hidden,
            };
            let weight = self.hidden.weight.val();
            if let Some(out) =
                crate::fused::lstm::sequence(dims, &projected, &weight, &state.h, &state.c, dones)
            {
                let hs = out.clone().narrow(0, 0, rows);
                let h = out.clone().narrow(0, rows - batch, batch);
                let c = out.narrow(0, rows, batch);
                return (hs, LstmState { h, c });
            }
        }
        self.recurrence_reference(projected, state, dones, steps, batch)
    }

    /// [`sequence`](Self::sequence) through plain burn ops, one cell per step: the reference
    /// the fused path is tested against, and the path on every backend but burn-flex.
    ///
    /// # Panics
    /// As [`sequence`](Self::sequence).
    pub fn sequence_reference(
        &self,
        x: Tensor<2>,
        state: LstmState,
        dones: &[bool],
    ) -> (Tensor<2>, LstmState) {
        let [rows, _] = x.dims();
        let [batch, _] = state.h.dims();
        let steps = check_rows(rows, batch, dones);
        let projected = self.project(x);
        self.recurrence_reference(projected, state, dones, steps, batch)
    }

    fn recurrence_reference(
        &self,
        projected: Tensor<2>,
        state: LstmState,
        dones: &[bool],
        steps: usize,
        batch: usize,
    ) -> (Tensor<2>, LstmState) {
        let device = projected.device();
        let mut state = state;
        let mut outputs = Vec::with_capacity(steps);
        for t in 0..steps {
            if let Some(k) = keep_mask(&dones[t * batch..(t + 1) * batch], &device) {
                state = state.masked(k);
            }
            state = self.cell(projected.clone().narrow(0, t * batch, batch), state);
            outputs.push(state.h.clone());
        }
        if outputs.is_empty() {
            return (Tensor::zeros([0, self.d_hidden], &device), state);
        }
        (Tensor::cat(outputs, 0), state)
    }
}

/// The number of steps in `rows` time-major rows of `batch` sequences with `dones` flags.
fn check_rows(rows: usize, batch: usize, dones: &[bool]) -> usize {
    assert_eq!(
        rows,
        dones.len(),
        "LSTM input has {rows} rows but {} done flags were given",
        dones.len()
    );
    assert!(
        batch > 0 && rows.is_multiple_of(batch),
        "LSTM input has {rows} rows, not a multiple of the state's {batch} sequences"
    );
    rows / batch
}

/// `1 - done` masks `[B, 1]` for each of `steps` rows of `dones` (`None` where all are 0).
pub fn keep_masks(
    dones: &[bool],
    steps: usize,
    envs: usize,
    device: &Device,
) -> Vec<Option<Tensor<2>>> {
    (0..steps)
        .map(|t| keep_mask(&dones[t * envs..(t + 1) * envs], device))
        .collect()
}

/// `1 - done` as a `[B, 1]` tensor, or `None` when no env is done.
pub fn keep_mask(dones: &[bool], device: &Device) -> Option<Tensor<2>> {
    if !dones.iter().any(|&d| d) {
        return None;
    }
    let keep: Vec<f32> = dones.iter().map(|&d| if d { 0.0 } else { 1.0 }).collect();
    Some(Tensor::from_data(
        TensorData::new(keep, [dones.len(), 1]),
        device,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_done_step_zeroes_the_state_before_the_cell() {
        let device = Device::flex();
        let lstm = LstmConfig::new(2, 3).init(&device);
        let x = Tensor::<2>::ones([1, 2], &device);
        let big = LstmState {
            h: Tensor::ones([1, 3], &device).mul_scalar(5.0),
            c: Tensor::ones([1, 3], &device).mul_scalar(5.0),
        };
        let reset = lstm.step(x.clone(), big, &[true]);
        let fresh = lstm.step(x, LstmState::zeros(1, 3, &device), &[false]);
        assert_eq!(reset.h.into_data(), fresh.h.into_data());
    }
}
