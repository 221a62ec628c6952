//! Initialisation as the paper's code does it (spec §3): orthogonal weights, zero biases.
//!
//! burn 0.22.1's `Initializer::Orthogonal` is applied to biases too (where it panics) and runs
//! a tensor-level QR that takes minutes on tall matrices, so gbac draws orthogonal weights on
//! the host: a Gaussian matrix orthonormalised by modified Gram-Schmidt (run twice, which
//! keeps it orthogonal to f64 rounding), then moved to the device once. The random draws come
//! from the caller's RNG, so a model is a function of its config and seed on every backend.

use burn::module::Param;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{Initializer, Linear, LinearConfig};
use burn::tensor::{Device, Tensor, TensorData};
use rand::{Rng, RngExt};
use rand_distr::StandardNormal;

/// `sqrt(2)`: the gain CleanRL gives hidden conv and linear layers.
pub const RELU_GAIN: f64 = std::f64::consts::SQRT_2;
/// The gain of actor heads: near-zero logits, so the first policy is near uniform.
pub const ACTOR_GAIN: f64 = 0.01;
/// The gain of critic heads and of LSTM weights.
pub const UNIT_GAIN: f64 = 1.0;

/// An orthogonal `[rows, cols]` matrix times `gain`, row-major, as
/// `torch.nn.init.orthogonal_` draws it: rows orthonormal when `rows <= cols`, columns
/// orthonormal otherwise.
///
/// ```
/// use gbac_networks::init::orthogonal;
/// use rand::SeedableRng;
///
/// let mut rng = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(0);
/// let w = orthogonal(3, 5, 1.0, &mut rng);
/// let dot: f64 = (0..5).map(|j| (w[j] * w[5 + j]) as f64).sum();
/// assert!(dot.abs() < 1e-6);
/// ```
pub fn orthogonal<R: Rng + ?Sized>(rows: usize, cols: usize, gain: f64, rng: &mut R) -> Vec<f32> {
    assert!(
        rows > 0 && cols > 0,
        "orthogonal init needs a non-empty matrix"
    );
    // Orthonormalise `k` vectors of length `n`, n >= k.
    let (n, k) = if rows >= cols {
        (rows, cols)
    } else {
        (cols, rows)
    };
    let mut q: Vec<Vec<f64>> = (0..k)
        .map(|_| {
            (0..n)
                .map(|_| rng.sample::<f64, _>(StandardNormal))
                .collect()
        })
        .collect();
    for j in 0..k {
        let (done, rest) = q.split_at_mut(j);
        let v = &mut rest[0];
        for _pass in 0..2 {
            for u in done.iter() {
                let dot: f64 = u.iter().zip(v.iter()).map(|(a, b)| a * b).sum();
                v.iter_mut().zip(u).for_each(|(x, a)| *x -= dot * a);
            }
        }
        let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        assert!(norm > 0.0, "degenerate Gaussian draw in orthogonal init");
        v.iter_mut().for_each(|x| *x /= norm);
    }
    let mut out = vec![0.0f32; rows * cols];
    for (j, v) in q.iter().enumerate() {
        for (i, x) in v.iter().enumerate() {
            // Vector j is column j of a tall result, or row j of a wide one.
            let idx = if rows >= cols {
                i * cols + j
            } else {
                j * cols + i
            };
            out[idx] = (x * gain) as f32;
        }
    }
    out
}

/// A `d_in -> d_out` linear layer with orthogonal weights (`gain`) and a zero bias.
///
/// ```
/// use gbac_networks::init::{linear, RELU_GAIN};
/// use rand::SeedableRng;
///
/// let device = burn::tensor::Device::flex();
/// let mut rng = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(0);
/// let layer = linear(4, 2, RELU_GAIN, &mut rng, &device);
/// assert_eq!(layer.weight.dims(), [4, 2]);
/// ```
pub fn linear<R: Rng + ?Sized>(
    d_in: usize,
    d_out: usize,
    gain: f64,
    rng: &mut R,
    device: &Device,
) -> Linear {
    let mut layer = LinearConfig::new(d_in, d_out)
        .with_initializer(Initializer::Zeros)
        .init(device);
    // PyTorch's weight is [out, in]; burn's is [in, out].
    let torch = orthogonal(d_out, d_in, gain, rng);
    layer.weight = Param::from_tensor(Tensor::from_data(
        TensorData::new(transpose(&torch, d_out, d_in), [d_in, d_out]),
        device,
    ));
    layer
}

/// A valid-padding conv layer with orthogonal weights (`gain`) and a zero bias.
///
/// ```
/// use gbac_networks::init::{conv2d, RELU_GAIN};
/// use rand::SeedableRng;
///
/// let device = burn::tensor::Device::flex();
/// let mut rng = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(0);
/// let conv = conv2d([1, 32], [8, 8], [4, 4], RELU_GAIN, &mut rng, &device);
/// assert_eq!(conv.weight.dims(), [32, 1, 8, 8]);
/// ```
pub fn conv2d<R: Rng + ?Sized>(
    channels: [usize; 2],
    kernel: [usize; 2],
    stride: [usize; 2],
    gain: f64,
    rng: &mut R,
    device: &Device,
) -> Conv2d {
    let [c_in, c_out] = channels;
    let mut conv = Conv2dConfig::new(channels, kernel)
        .with_stride(stride)
        .with_initializer(Initializer::Zeros)
        .init(device);
    // Same layout as PyTorch ([out, in, kh, kw], flattened to [out, in * kh * kw]).
    let w = orthogonal(c_out, c_in * kernel[0] * kernel[1], gain, rng);
    conv.weight = Param::from_tensor(Tensor::from_data(
        TensorData::new(w, [c_out, c_in, kernel[0], kernel[1]]),
        device,
    ));
    conv
}

/// A `[rows, cols]` row-major matrix transposed to `[cols, rows]`.
pub(crate) fn transpose(m: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut out = vec![0.0; m.len()];
    for r in 0..rows {
        for c in 0..cols {
            out[c * rows + r] = m[r * cols + c];
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;
    use rand::SeedableRng;

    fn gram(w: &[f32], rows: usize, cols: usize, by_rows: bool) -> Vec<f64> {
        let k = if by_rows { rows } else { cols };
        let n = if by_rows { cols } else { rows };
        let at = |v: usize, i: usize| {
            if by_rows {
                w[v * cols + i]
            } else {
                w[i * cols + v]
            }
        } as f64;
        let mut g = vec![0.0; k * k];
        for a in 0..k {
            for b in 0..k {
                g[a * k + b] = (0..n).map(|i| at(a, i) * at(b, i)).sum();
            }
        }
        g
    }

    #[test]
    fn tall_and_wide_matrices_are_orthogonal_times_gain() {
        let mut rng = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(7);
        for &(rows, cols, gain) in &[(64, 16, 2.0f64.sqrt()), (16, 64, 1.0), (32, 32, 0.01)] {
            let w = orthogonal(rows, cols, gain, &mut rng);
            let by_rows = rows <= cols;
            let g = gram(&w, rows, cols, by_rows);
            let k = rows.min(cols);
            for a in 0..k {
                for b in 0..k {
                    let want = if a == b { gain * gain } else { 0.0 };
                    assert_abs_diff_eq!(g[a * k + b], want, epsilon = 1e-5);
                }
            }
        }
    }

    #[test]
    fn the_same_seed_gives_the_same_matrix() {
        let a = orthogonal(
            10,
            7,
            1.0,
            &mut rand::rngs::Xoshiro256PlusPlus::seed_from_u64(3),
        );
        let b = orthogonal(
            10,
            7,
            1.0,
            &mut rand::rngs::Xoshiro256PlusPlus::seed_from_u64(3),
        );
        assert_eq!(a, b);
    }

    #[test]
    fn transpose_swaps_axes() {
        assert_eq!(
            transpose(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], 2, 3),
            vec![1.0, 4.0, 2.0, 5.0, 3.0, 6.0]
        );
    }
}
