//! The LSTM recurrence over a whole sequence as one autodiff operation.
//!
//! Inputs: the projected gates of every step `P` `[T * B, 4H]` (the input projection and both
//! biases, one matmul outside this op), the recurrent weights `W` `[H, 4H]`, the start state
//! `h0, c0` `[B, H]` and the done flags (data: the state is zeroed before the cell at a done
//! step). Output: `[T * B + B, H]`, the hidden state of every step, time-major, then the final
//! cell state. Gate order i, f, g, o, as PyTorch's `nn.LSTM` and
//! [`FusedLstm::cell`](crate::lstm::FusedLstm::cell).

use std::sync::Arc;

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::{Autodiff, Flex};
use burn::tensor::Tensor;
use burn_flex::FlexTensor;

use super::gemm::{View, matmul};
use super::{Inputs, contiguous, flex_tensor, slice};

/// The sizes of one sequence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Dims {
    /// Steps `T`.
    pub steps: usize,
    /// Sequences `B`.
    pub batch: usize,
    /// Hidden size `H`.
    pub hidden: usize,
}

impl Dims {
    fn gates(&self) -> usize {
        4 * self.hidden
    }
    fn rows(&self) -> usize {
        self.steps * self.batch
    }
}

/// What the backward needs from the forward.
#[derive(Debug)]
pub(crate) struct Tape {
    /// Activated gates `[T * B, 4H]`: sigmoid(i), sigmoid(f), tanh(g), sigmoid(o).
    acts: Vec<f32>,
    /// `tanh(c_t)` `[T * B, H]`.
    tanh_c: Vec<f32>,
    /// The state each cell read, after the done mask: `h` and `c` `[T * B, H]`.
    h_prev: Vec<f32>,
    c_prev: Vec<f32>,
    /// Done flags `[T * B]`.
    dones: Vec<bool>,
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// The forward loop on host slices. Returns the output `[T * B + B, H]` and, with `tape`,
/// what the backward needs.
pub(crate) fn forward(
    d: Dims,
    p: &[f32],
    w: &[f32],
    h0: &[f32],
    c0: &[f32],
    dones: &[bool],
    tape: bool,
) -> (Vec<f32>, Option<Tape>) {
    let (b, h, g4) = (d.batch, d.hidden, d.gates());
    assert_eq!(p.len(), d.rows() * g4, "fused LSTM: projected gates");
    assert_eq!(w.len(), h * g4, "fused LSTM: recurrent weights");
    assert_eq!(h0.len(), b * h, "fused LSTM: h0");
    assert_eq!(c0.len(), b * h, "fused LSTM: c0");
    assert_eq!(dones.len(), d.rows(), "fused LSTM: done flags");
    let bh = b * h;
    let mut out = vec![0.0f32; (d.rows() + b) * h];
    let mut hs = h0.to_vec();
    let mut cs = c0.to_vec();
    let mut gates = vec![0.0f32; b * g4];
    let mut t_acts = if tape {
        vec![0.0f32; d.rows() * g4]
    } else {
        Vec::new()
    };
    let mut t_tanh_c = if tape {
        vec![0.0f32; d.rows() * h]
    } else {
        Vec::new()
    };
    let mut t_h_prev = if tape {
        vec![0.0f32; d.rows() * h]
    } else {
        Vec::new()
    };
    let mut t_c_prev = if tape {
        vec![0.0f32; d.rows() * h]
    } else {
        Vec::new()
    };
    for t in 0..d.steps {
        for e in 0..b {
            if dones[t * b + e] {
                hs[e * h..(e + 1) * h].fill(0.0);
                cs[e * h..(e + 1) * h].fill(0.0);
            }
        }
        if tape {
            t_h_prev[t * bh..(t + 1) * bh].copy_from_slice(&hs);
            t_c_prev[t * bh..(t + 1) * bh].copy_from_slice(&cs);
        }
        gates.copy_from_slice(&p[t * b * g4..(t + 1) * b * g4]);
        matmul(
            b,
            g4,
            h,
            &mut gates,
            true,
            View::rows(&hs, h),
            View::rows(w, g4),
        );
        for e in 0..b {
            let g = &mut gates[e * g4..(e + 1) * g4];
            let (gi, rest) = g.split_at_mut(h);
            let (gf, rest) = rest.split_at_mut(h);
            let (gg, go) = rest.split_at_mut(h);
            let c_row = &mut cs[e * h..(e + 1) * h];
            let h_row = &mut hs[e * h..(e + 1) * h];
            // The tape keeps `tanh(c)` as computed here (a second `tanh` of the same `c`
            // gave the same value at the price of a libm call per element).
            let row = t * b + e;
            let tanh_c = if tape {
                &mut t_tanh_c[row * h..(row + 1) * h]
            } else {
                &mut [][..]
            };
            for j in 0..h {
                let i = sigmoid(gi[j]);
                let f = sigmoid(gf[j]);
                let gt = gg[j].tanh();
                let o = sigmoid(go[j]);
                let c = f * c_row[j] + i * gt;
                let tc = c.tanh();
                c_row[j] = c;
                h_row[j] = o * tc;
                gi[j] = i;
                gf[j] = f;
                gg[j] = gt;
                go[j] = o;
                if let Some(dst) = tanh_c.get_mut(j) {
                    *dst = tc;
                }
            }
        }
        if tape {
            t_acts[t * b * g4..(t + 1) * b * g4].copy_from_slice(&gates);
        }
        out[t * bh..(t + 1) * bh].copy_from_slice(&hs);
    }
    out[d.rows() * h..].copy_from_slice(&cs);
    let tape = tape.then(|| Tape {
        acts: t_acts,
        tanh_c: t_tanh_c,
        h_prev: t_h_prev,
        c_prev: t_c_prev,
        dones: dones.to_vec(),
    });
    (out, tape)
}

/// Gradients of the inputs (those asked for), from the output's gradient `[T * B + B, H]`.
pub(crate) struct InputGrads {
    pub p: Vec<f32>,
    pub w: Option<Vec<f32>>,
    pub h0: Vec<f32>,
    pub c0: Vec<f32>,
}

/// The backward loop: the reverse time loop, then one GEMM for `W`'s gradient.
pub(crate) fn backward(d: Dims, tape: &Tape, w: &[f32], d_out: &[f32], want_w: bool) -> InputGrads {
    let (b, h, g4) = (d.batch, d.hidden, d.gates());
    assert_eq!(
        d_out.len(),
        (d.rows() + b) * h,
        "fused LSTM: output gradient"
    );
    let bh = b * h;
    let mut dp = vec![0.0f32; d.rows() * g4];
    let mut dh_next = vec![0.0f32; bh];
    let mut dc_next = d_out[d.rows() * h..].to_vec();
    for t in (0..d.steps).rev() {
        for e in 0..b {
            let row = t * b + e;
            let acts = &tape.acts[row * g4..(row + 1) * g4];
            let dg = &mut dp[row * g4..(row + 1) * g4];
            for j in 0..h {
                let k = e * h + j;
                let (i, f, gt, o) = (acts[j], acts[h + j], acts[2 * h + j], acts[3 * h + j]);
                let tc = tape.tanh_c[row * h + j];
                let dh = d_out[t * bh + k] + dh_next[k];
                let dc = dh * o * (1.0 - tc * tc) + dc_next[k];
                let c_prev = tape.c_prev[row * h + j];
                dg[j] = dc * gt * i * (1.0 - i);
                dg[h + j] = dc * c_prev * f * (1.0 - f);
                dg[2 * h + j] = dc * i * (1.0 - gt * gt);
                dg[3 * h + j] = dh * tc * o * (1.0 - o);
                dc_next[k] = dc * f;
            }
        }
        // dh_prev = dG_t W^T.
        matmul(
            b,
            h,
            g4,
            &mut dh_next,
            false,
            View::rows(&dp[t * b * g4..(t + 1) * b * g4], g4),
            View::transposed(w, g4),
        );
        for e in 0..b {
            if tape.dones[t * b + e] {
                dh_next[e * h..(e + 1) * h].fill(0.0);
                dc_next[e * h..(e + 1) * h].fill(0.0);
            }
        }
    }
    let dw = want_w.then(|| {
        let mut dw = vec![0.0f32; h * g4];
        matmul(
            h,
            g4,
            d.rows(),
            &mut dw,
            false,
            View::transposed(&tape.h_prev, h),
            View::rows(&dp, g4),
        );
        dw
    });
    InputGrads {
        p: dp,
        w: dw,
        h0: dh_next,
        c0: dc_next,
    }
}

#[derive(Debug, Clone)]
struct LstmState {
    dims: Dims,
    tape: Arc<Tape>,
    w: FlexTensor,
}

#[derive(Debug)]
struct LstmBackward;

impl Backward<Flex, 4> for LstmBackward {
    type State = LstmState;

    fn backward(
        self,
        ops: Ops<Self::State, 4>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        let [node_p, node_w, node_h0, node_c0] = ops.parents;
        let d_out = grads.consume::<Flex>(&ops.node);
        let d_out = contiguous(&d_out).expect("fused LSTM: an f32 output gradient");
        let LstmState { dims, tape, w } = ops.state;
        let g = backward(dims, &tape, slice(&w), slice(&d_out), node_w.is_some());
        let (b, h) = (dims.batch, dims.hidden);
        if let Some(node) = node_p {
            grads.register::<Flex>(node.id, flex_tensor(g.p, [dims.rows(), 4 * h]));
        }
        if let (Some(node), Some(dw)) = (node_w, g.w) {
            grads.register::<Flex>(node.id, flex_tensor(dw, [h, 4 * h]));
        }
        if let Some(node) = node_h0 {
            grads.register::<Flex>(node.id, flex_tensor(g.h0, [b, h]));
        }
        if let Some(node) = node_c0 {
            grads.register::<Flex>(node.id, flex_tensor(g.c0, [b, h]));
        }
    }
}

/// The recurrence as one operation when every input lives on burn-flex, with or without
/// autodiff; `None` (take the plain path) otherwise, or when fused ops are off.
pub(crate) fn sequence(
    d: Dims,
    p: &Tensor<2>,
    w: &Tensor<2>,
    h0: &Tensor<2>,
    c0: &Tensor<2>,
    dones: &[bool],
) -> Option<Tensor<2>> {
    if !super::enabled() || d.steps == 0 || d.batch == 0 || d.hidden == 0 {
        return None;
    }
    let out_shape = [d.rows() + d.batch, d.hidden];
    let all = [super::one(p), super::one(w), super::one(h0), super::one(c0)];
    match super::inputs(all)? {
        Inputs::Autodiff([p, w, h0, c0]) => {
            let host =
                [p.primitive(), w.primitive(), h0.primitive(), c0.primitive()].map(contiguous);
            let [Some(hp), Some(hw), Some(hh), Some(hc)] = host else {
                return None;
            };
            let out = match LstmBackward
                .prepare::<NoCheckpointing>([p.node(), w.node(), h0.node(), c0.node()])
                .compute_bound()
                .stateful()
            {
                OpsKind::Tracked(prep) => {
                    let (out, tape) = forward(
                        d,
                        slice(&hp),
                        slice(&hw),
                        slice(&hh),
                        slice(&hc),
                        dones,
                        true,
                    );
                    let state = LstmState {
                        dims: d,
                        tape: Arc::new(tape.expect("a tape was asked for")),
                        w: hw,
                    };
                    prep.finish(state, flex_tensor(out, out_shape))
                }
                OpsKind::UnTracked(prep) => {
                    let (out, _) = forward(
                        d,
                        slice(&hp),
                        slice(&hw),
                        slice(&hh),
                        slice(&hc),
                        dones,
                        false,
                    );
                    prep.finish(flex_tensor(out, out_shape))
                }
            };
            Some(Tensor::from_primitive::<Autodiff<Flex>>(out))
        }
        Inputs::Plain(all) => {
            let [Some(hp), Some(hw), Some(hh), Some(hc)] = all.each_ref().map(contiguous) else {
                return None;
            };
            let (out, _) = forward(
                d,
                slice(&hp),
                slice(&hw),
                slice(&hh),
                slice(&hc),
                dones,
                false,
            );
            Some(Tensor::from_primitive::<Flex>(flex_tensor(out, out_shape)))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lstm::{FusedLstm, LstmConfig, LstmState};
    use burn::tensor::Device;
    use burn::tensor::TensorData;
    use rand::rngs::Xoshiro256PlusPlus;
    use rand::{RngExt, SeedableRng};

    fn random(rng: &mut Xoshiro256PlusPlus, n: usize, scale: f32) -> Vec<f32> {
        (0..n).map(|_| rng.random_range(-scale..scale)).collect()
    }

    fn tensor(values: Vec<f32>, shape: [usize; 2], device: &Device) -> Tensor<2> {
        Tensor::from_data(TensorData::new(values, shape), device)
    }

    fn host(t: Tensor<2>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap()
    }

    /// `|a - b| <= tol * max(|b|, 0.1 * max|b|)` elementwise: relative, with a floor for
    /// entries near zero (they carry the rounding of their larger neighbours).
    fn assert_close(what: &str, a: &[f32], b: &[f32], tol: f32) {
        assert_eq!(a.len(), b.len(), "{what}: lengths");
        let scale = b.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        if scale == 0.0 {
            // E.g. the start state's gradient when every sequence starts an episode at once.
            assert!(
                a.iter().all(|&x| x == 0.0),
                "{what}: expected all zero, got {a:?}"
            );
            return;
        }
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            let bound = tol * y.abs().max(0.1 * scale);
            assert!(
                (x - y).abs() <= bound,
                "{what}[{i}]: fused {x} vs reference {y} (bound {bound})"
            );
        }
    }

    struct Case {
        steps: usize,
        batch: usize,
        d_in: usize,
        hidden: usize,
        dones: Vec<bool>,
    }

    /// Forward outputs and the gradients of x, both weights, both biases, h0 and c0, fused
    /// against the plain path, under a loss that weighs every output differently.
    fn compare(case: &Case, seed: u64) {
        let device = Device::flex().autodiff();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let mut lstm: FusedLstm =
            LstmConfig::new(case.d_in, case.hidden).init_with_rng(&mut rng, &device);
        // Non-zero biases, so their gradients are tested against a non-trivial forward.
        lstm.input.bias = lstm
            .input
            .bias
            .map(|b| b.map(|t| t.add_scalar(0.1).detach().require_grad()));
        let (rows, b, h) = (case.steps * case.batch, case.batch, case.hidden);
        let x_host = random(&mut rng, rows * case.d_in, 1.0);
        let h0_host = random(&mut rng, b * h, 0.5);
        let c0_host = random(&mut rng, b * h, 0.5);
        let w_hs = random(&mut rng, rows * h, 1.0);
        let w_h = random(&mut rng, b * h, 1.0);
        let w_c = random(&mut rng, b * h, 1.0);
        let run = |fused: bool| {
            let x = tensor(x_host.clone(), [rows, case.d_in], &device).require_grad();
            let h0 = tensor(h0_host.clone(), [b, h], &device).require_grad();
            let c0 = tensor(c0_host.clone(), [b, h], &device).require_grad();
            let state = LstmState {
                h: h0.clone(),
                c: c0.clone(),
            };
            let (hs, last) = if fused {
                let projected = lstm.project(x.clone());
                let dims = Dims {
                    steps: case.steps,
                    batch: b,
                    hidden: h,
                };
                let out = sequence(
                    dims,
                    &projected,
                    &lstm.hidden.weight.val(),
                    &state.h,
                    &state.c,
                    &case.dones,
                )
                .expect("the fused path applies on burn-flex");
                let hs = out.clone().narrow(0, 0, rows);
                let last = LstmState {
                    h: out.clone().narrow(0, rows - b, b),
                    c: out.narrow(0, rows, b),
                };
                (hs, last)
            } else {
                lstm.sequence_reference(x.clone(), state, &case.dones)
            };
            let loss = hs
                .clone()
                .mul(tensor(w_hs.clone(), [rows, h], &device))
                .sum()
                .add(
                    last.h
                        .clone()
                        .mul(tensor(w_h.clone(), [b, h], &device))
                        .sum(),
                )
                .add(
                    last.c
                        .clone()
                        .mul(tensor(w_c.clone(), [b, h], &device))
                        .sum(),
                );
            let grads = loss.backward();
            let g = |t: &Tensor<2>| host(t.grad(&grads).expect("a gradient"));
            let g1 = |t: Tensor<1>| {
                t.grad(&grads)
                    .expect("a gradient")
                    .into_data()
                    .try_to_vec::<f32>()
                    .unwrap()
            };
            vec![
                ("hs", host(hs)),
                ("h_T", host(last.h)),
                ("c_T", host(last.c)),
                ("grad x", g(&x)),
                ("grad h0", g(&h0)),
                ("grad c0", g(&c0)),
                ("grad W_ih", g(&lstm.input.weight.val())),
                ("grad W_hh", g(&lstm.hidden.weight.val())),
                ("grad b_ih", g1(lstm.input.bias.as_ref().unwrap().val())),
                ("grad b_hh", g1(lstm.hidden.bias.as_ref().unwrap().val())),
            ]
        };
        let fused = run(true);
        let reference = run(false);
        for ((what, a), (_, b)) in fused.iter().zip(&reference) {
            assert_close(what, a, b, 1e-5);
        }
    }

    fn dones(steps: usize, batch: usize, at: &[(usize, usize)]) -> Vec<bool> {
        let mut d = vec![false; steps * batch];
        for &(t, e) in at {
            d[t * batch + e] = true;
        }
        d
    }

    #[test]
    fn the_fused_sequence_matches_the_plain_path_with_every_gradient() {
        let (t, d_in, h) = (9, 5, 6);
        for (seed, batch) in [1, 2, 8].into_iter().enumerate() {
            // No starts; then starts at the first, a middle and the last step.
            let none = dones(t, batch, &[]);
            let mut at = vec![(0, 0), (4, batch - 1), (t - 1, 0)];
            if batch > 2 {
                at.push((4, 1));
            }
            let some = dones(t, batch, &at);
            for (k, dones) in [none, some].into_iter().enumerate() {
                let case = Case {
                    steps: t,
                    batch,
                    d_in,
                    hidden: h,
                    dones,
                };
                compare(&case, 10 * seed as u64 + k as u64);
            }
        }
    }

    #[test]
    fn a_single_step_and_a_wide_state_match_too() {
        compare(
            &Case {
                steps: 1,
                batch: 3,
                d_in: 4,
                hidden: 33,
                dones: vec![true, false, true],
            },
            7,
        );
        compare(
            &Case {
                steps: 20,
                batch: 2,
                d_in: 16,
                hidden: 128,
                dones: dones(20, 2, &[(7, 0), (13, 1)]),
            },
            8,
        );
    }

    #[test]
    fn the_backward_matches_central_finite_differences() {
        let d = Dims {
            steps: 3,
            batch: 2,
            hidden: 2,
        };
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
        let p = random(&mut rng, d.rows() * 8, 1.0);
        let w = random(&mut rng, 2 * 8, 1.0);
        let h0 = random(&mut rng, 4, 0.8);
        let c0 = random(&mut rng, 4, 0.8);
        let flags = dones(3, 2, &[(1, 1)]);
        let weights = random(&mut rng, (d.rows() + 2) * 2, 1.0);
        let loss = |p: &[f32], w: &[f32], h0: &[f32], c0: &[f32]| -> f64 {
            let (out, _) = forward(d, p, w, h0, c0, &flags, false);
            out.iter()
                .zip(&weights)
                .map(|(a, b)| f64::from(*a) * f64::from(*b))
                .sum()
        };
        let (_, tape) = forward(d, &p, &w, &h0, &c0, &flags, true);
        let g = backward(d, &tape.unwrap(), &w, &weights, true);
        let eps = 1e-3f32;
        let check = |what: &str, analytic: &[f32], which: usize| {
            for i in 0..analytic.len() {
                let mut args = [p.clone(), w.clone(), h0.clone(), c0.clone()];
                args[which][i] += eps;
                let up = loss(&args[0], &args[1], &args[2], &args[3]);
                args[which][i] -= 2.0 * eps;
                let down = loss(&args[0], &args[1], &args[2], &args[3]);
                let numeric = (up - down) / (2.0 * f64::from(eps));
                let a = f64::from(analytic[i]);
                assert!(
                    (a - numeric).abs() <= 2e-3 * (1.0 + numeric.abs()),
                    "{what}[{i}]: analytic {a} vs finite difference {numeric}"
                );
            }
        };
        check("P", &g.p, 0);
        check("W", g.w.as_ref().unwrap(), 1);
        check("h0", &g.h0, 2);
        check("c0", &g.c0, 3);
    }

    #[test]
    fn a_rollouts_plain_start_state_with_a_trained_model_takes_the_fused_path() {
        // The trainer evaluates on autodiff while the stored start state is a plain
        // burn-flex tensor (recorded by the inference model): lifted in, not refused.
        let device = Device::flex().autodiff();
        let lstm = LstmConfig::new(4, 5).init(&device);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(9);
        let x_host = random(&mut rng, 6 * 4, 1.0);
        let (h0, c0) = (random(&mut rng, 10, 0.5), random(&mut rng, 10, 0.5));
        let plain = Device::flex();
        let state = LstmState {
            h: tensor(h0, [2, 5], &plain),
            c: tensor(c0, [2, 5], &plain),
        };
        let flags = dones(3, 2, &[(2, 1)]);
        let dims = Dims {
            steps: 3,
            batch: 2,
            hidden: 5,
        };
        let x = tensor(x_host.clone(), [6, 4], &device).require_grad();
        let projected = lstm.project(x.clone());
        let out = sequence(
            dims,
            &projected,
            &lstm.hidden.weight.val(),
            &state.h,
            &state.c,
            &flags,
        )
        .expect("mixed autodiff and plain burn-flex inputs take the fused path");
        let g_fused = out.narrow(0, 0, 6).sum().backward();
        let x2 = tensor(x_host, [6, 4], &device).require_grad();
        let reference_state = LstmState {
            h: Tensor::from_data(state.h.to_data(), &device),
            c: Tensor::from_data(state.c.to_data(), &device),
        };
        let (hs, _) = lstm.sequence_reference(x2.clone(), reference_state, &flags);
        let g_ref = hs.sum().backward();
        assert_close(
            "grad x",
            &host(x.grad(&g_fused).unwrap()),
            &host(x2.grad(&g_ref).unwrap()),
            1e-5,
        );
        assert_close(
            "grad W_hh",
            &host(lstm.hidden.weight.val().grad(&g_fused).unwrap()),
            &host(lstm.hidden.weight.val().grad(&g_ref).unwrap()),
            1e-5,
        );
    }

    #[test]
    fn inference_tensors_take_the_fused_forward_and_agree() {
        let device = Device::flex();
        let lstm = LstmConfig::new(4, 5).init(&device);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(4);
        let x = tensor(random(&mut rng, 6 * 4, 1.0), [6, 4], &device);
        let state = LstmState {
            h: tensor(random(&mut rng, 10, 0.5), [2, 5], &device),
            c: tensor(random(&mut rng, 10, 0.5), [2, 5], &device),
        };
        let flags = dones(3, 2, &[(1, 0)]);
        let dims = Dims {
            steps: 3,
            batch: 2,
            hidden: 5,
        };
        let projected = lstm.project(x.clone());
        assert!(
            sequence(
                dims,
                &projected,
                &lstm.hidden.weight.val(),
                &state.h,
                &state.c,
                &flags
            )
            .is_some()
        );
        let (a, la) = lstm.sequence(x.clone(), state.clone(), &flags);
        let (b, lb) = lstm.sequence_reference(x, state, &flags);
        assert_close("hs", &host(a), &host(b), 1e-5);
        assert_close("h_T", &host(la.h), &host(lb.h), 1e-5);
        assert_close("c_T", &host(la.c), &host(lb.c), 1e-5);
    }
}
