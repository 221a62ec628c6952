//! Adam's step as one pass over host slices on burn-flex.
//!
//! burn's [`Adam`] runs a dozen whole-tensor operations per parameter per step (each
//! moment's scale and add, the square, the root, the division, the learning rate), each
//! allocating a tensor of the parameter's size: about 9 ms a step on GBAC's 1.7M
//! parameters here. [`FusedAdam`] computes the same expressions in the same order, element
//! by element, in one loop that writes the new parameter and both moments once. Its state is
//! burn's own [`AdamState`], so checkpoints are the same records either way, and every
//! tensor it cannot take (another backend, a strided or non-`f32` tensor, fused ops
//! disabled) goes through burn's [`Adam`].

use std::mem::MaybeUninit;

use burn::backend::Flex;
use burn::optim::{Adam, AdamConfig, AdamState, AdaptiveMomentumState, LearningRate, Optimizer};
use burn::tensor::{Device, Tensor};

use super::{contiguous, flex_tensor, slice};

/// Adam (PyTorch's formulation, as burn's: bias corrections folded into the step) with a
/// one-pass step on burn-flex and burn's [`Adam`] everywhere else. Build it with
/// [`super::adam`].
#[derive(Clone)]
pub struct FusedAdam {
    beta_1: f32,
    beta_2: f32,
    epsilon: f32,
    plain: Adam,
}

impl FusedAdam {
    /// burn's default betas (0.9, 0.999) and `epsilon`, without weight decay or AMSGrad.
    pub(crate) fn new(epsilon: f32) -> Self {
        Self {
            beta_1: 0.9,
            beta_2: 0.999,
            epsilon,
            plain: AdamConfig::new().with_epsilon(epsilon).build(),
        }
    }

    /// The host values of `t` when it is a contiguous-or-copied `f32` burn-flex tensor.
    fn host<const D: usize>(t: &Tensor<D>) -> Option<burn_flex::FlexTensor> {
        contiguous(&t.clone().try_into_primitive::<Flex>().ok()?)
    }

    /// The one-pass step, or `None` when a tensor is not on burn-flex.
    fn flex_step<const D: usize>(
        &self,
        lr: LearningRate,
        tensor: &Tensor<D>,
        grad: &Tensor<D>,
        state: Option<&AdamState<D>>,
    ) -> Option<(Tensor<D>, Option<AdamState<D>>)> {
        let p = Self::host(tensor)?;
        let g = Self::host(grad)?;
        let moments = match state {
            Some(s) if s.momentum.max_moment_2.is_some() => return None,
            Some(s) => Some((
                s.momentum.time,
                Self::host(&s.momentum.moment_1)?,
                Self::host(&s.momentum.moment_2)?,
            )),
            None => None,
        };
        let (p, g) = (slice(&p), slice(&g));
        let n = p.len();
        if g.len() != n {
            return None;
        }
        let (b1, b2) = (self.beta_1, self.beta_2);
        let time = moments.as_ref().map_or(0, |m| m.0) + 1;
        let t = time as i32;
        let bias_correction2_sqrt = (1.0 - b2.powi(t)).sqrt();
        let c = Constants {
            b1,
            b2,
            f1: 1.0 - b1,
            f2: 1.0 - b2,
            combined: bias_correction2_sqrt / (1.0 - b1.powi(t)),
            eps: self.epsilon * bias_correction2_sqrt,
            lr: lr as f32,
        };
        let old = match &moments {
            Some((_, m1, m2)) => {
                let (m1, m2) = (slice(m1), slice(m2));
                if m1.len() != n || m2.len() != n {
                    return None;
                }
                Some((m1, m2))
            }
            None => None,
        };
        // Not zeroed first: the step writes every element (a zeroing pass measured about 2%
        // of a GBAC update in memset).
        let (mut new_p, mut new_m, mut new_v) = (
            Vec::<f32>::with_capacity(n),
            Vec::<f32>::with_capacity(n),
            Vec::<f32>::with_capacity(n),
        );
        let values = Values {
            p,
            g,
            old,
            new_p: &mut new_p.spare_capacity_mut()[..n],
            new_m: &mut new_m.spare_capacity_mut()[..n],
            new_v: &mut new_v.spare_capacity_mut()[..n],
        };
        if n >= PARALLEL_VALUES && !super::on_one_thread() {
            // Elementwise: the halves give the same bits wherever they run.
            let (first, second) = values.split_at(n / 2);
            std::thread::scope(|s| {
                s.spawn(|| step_dispatch(&c, second));
                step_dispatch(&c, first);
            });
        } else {
            step_dispatch(&c, values);
        }
        // SAFETY: `step_values` wrote each of the first `n` elements of all three (it runs
        // over `p`, `g`, the old moments and the outputs together, all `n` long: checked above).
        unsafe {
            new_p.set_len(n);
            new_m.set_len(n);
            new_v.set_len(n);
        }
        let shape: [usize; D] = tensor.dims();
        let wrap = |v: Vec<f32>| Tensor::<D>::from_primitive::<Flex>(flex_tensor(v, shape));
        let momentum = AdaptiveMomentumState::new(time, wrap(new_m), wrap(new_v));
        super::count();
        Some((wrap(new_p), Some(AdamState::new(momentum))))
    }
}

/// Parameters of at least this many values step in two halves, the second on a thread of
/// its own (GBAC's glimpse FC has 614k, its LSTMs 263k and 394k).
const PARALLEL_VALUES: usize = 1 << 18;

/// The step's scalars: the betas, `1 - beta`, the bias corrections folded as burn folds them,
/// and the learning rate.
#[derive(Clone, Copy)]
struct Constants {
    b1: f32,
    b2: f32,
    f1: f32,
    f2: f32,
    combined: f32,
    eps: f32,
    lr: f32,
}

/// One parameter's values: in (`p`, `g`, the moments before the step, none at the first)
/// and out.
struct Values<'a> {
    p: &'a [f32],
    g: &'a [f32],
    old: Option<(&'a [f32], &'a [f32])>,
    new_p: &'a mut [MaybeUninit<f32>],
    new_m: &'a mut [MaybeUninit<f32>],
    new_v: &'a mut [MaybeUninit<f32>],
}

impl<'a> Values<'a> {
    /// The values before `at` and from `at` on.
    fn split_at(self, at: usize) -> (Self, Self) {
        let (p0, p1) = self.p.split_at(at);
        let (g0, g1) = self.g.split_at(at);
        let (old0, old1) = match self.old {
            Some((m1, m2)) => {
                let ((m1a, m1b), (m2a, m2b)) = (m1.split_at(at), m2.split_at(at));
                (Some((m1a, m2a)), Some((m1b, m2b)))
            }
            None => (None, None),
        };
        let (np0, np1) = self.new_p.split_at_mut(at);
        let (nm0, nm1) = self.new_m.split_at_mut(at);
        let (nv0, nv1) = self.new_v.split_at_mut(at);
        (
            Self {
                p: p0,
                g: g0,
                old: old0,
                new_p: np0,
                new_m: nm0,
                new_v: nv0,
            },
            Self {
                p: p1,
                g: g1,
                old: old1,
                new_p: np1,
                new_m: nm1,
                new_v: nv1,
            },
        )
    }
}

/// The step over one parameter's values: the same operations in the same order as burn's
/// Adam, each its own `f32` rounding (Rust never contracts a multiply and an add into a fused
/// multiply-add, and vector square roots and divisions round as scalar ones do), so both give
/// the same bits.
#[inline(always)]
fn step_values(c: &Constants, v: Values<'_>) {
    let update = |p: f32, m: f32, v: f32| p - ((m * c.combined) / (v.sqrt() + c.eps)) * c.lr;
    let out = v
        .new_p
        .iter_mut()
        .zip(v.new_m.iter_mut())
        .zip(v.new_v.iter_mut());
    let inputs = v.p.iter().zip(v.g);
    match v.old {
        Some((m1, m2)) => {
            for (((np, nm), nv), ((&pi, &gi), (&mi, &vi))) in out.zip(inputs.zip(m1.iter().zip(m2)))
            {
                let m = mi * c.b1 + gi * c.f1;
                let v = vi * c.b2 + (gi * gi) * c.f2;
                nm.write(m);
                nv.write(v);
                np.write(update(pi, m, v));
            }
        }
        None => {
            for (((np, nm), nv), (&pi, &gi)) in out.zip(inputs) {
                let m = gi * c.f1;
                let v = (gi * gi) * c.f2;
                nm.write(m);
                nv.write(v);
                np.write(update(pi, m, v));
            }
        }
    }
}

/// [`step_values`] compiled for AVX-512 or AVX2 where the CPU has them (detected at run
/// time, as gemm's kernels are), for plain x86-64 or other targets elsewhere.
fn step_dispatch(c: &Constants, v: Values<'_>) {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx512f")]
        fn avx512(c: &Constants, v: Values<'_>) {
            step_values(c, v);
        }
        #[target_feature(enable = "avx2")]
        fn avx2(c: &Constants, v: Values<'_>) {
            step_values(c, v);
        }
        if std::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F (checked just above).
            return unsafe { avx512(c, v) };
        }
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked just above).
            return unsafe { avx2(c, v) };
        }
    }
    step_values(c, v);
}

impl Optimizer for FusedAdam {
    type State<const D: usize> = AdamState<D>;

    fn step<const D: usize>(
        &self,
        lr: LearningRate,
        tensor: Tensor<D>,
        grad: Tensor<D>,
        state: Option<Self::State<D>>,
    ) -> (Tensor<D>, Option<Self::State<D>>) {
        if super::enabled()
            && let Some(out) = self.flex_step(lr, &tensor, &grad, state.as_ref())
        {
            return out;
        }
        self.plain.step(lr, tensor, grad, state)
    }

    fn to_device<const D: usize>(state: Self::State<D>, device: &Device) -> Self::State<D> {
        <Adam as Optimizer>::to_device(state, device)
    }
}

#[cfg(test)]
mod tests {
    use burn::module::Module;
    use burn::nn::{Linear, LinearConfig};
    use burn::optim::GradientsParams;
    use burn::tensor::{Device, Distribution, Tensor};

    fn values<M: Module>(m: &M) -> Vec<f32> {
        struct Collect(Vec<f32>);
        impl burn::module::ModuleVisitor for Collect {
            fn visit_float<const D: usize>(
                &mut self,
                p: &burn::module::Param<burn::tensor::Tensor<D>>,
            ) {
                self.0
                    .extend(p.val().into_data().try_into_vec::<f32>().unwrap());
            }
        }
        let mut c = Collect(Vec::new());
        m.visit(&mut c);
        c.0
    }

    /// Steps `opt` five times on `layer`'s squared output; the parameters after each.
    fn train(
        mut opt: burn::optim::ModuleOptimizer,
        mut layer: Linear,
        device: &Device,
    ) -> Vec<Vec<f32>> {
        let mut seen = Vec::new();
        for step in 0..5 {
            let [d_in, _] = layer.weight.dims();
            let x = Tensor::<1>::from_floats(
                (0..3 * d_in)
                    .map(|i| ((i * 7 + step) % 11) as f32 / 5.0 - 1.0)
                    .collect::<Vec<_>>()
                    .as_slice(),
                device,
            )
            .reshape([3, d_in]);
            let loss = layer.forward(x).square().sum();
            let grads = GradientsParams::from_grads(loss.backward(), &layer);
            layer = opt.step(1e-2, layer, grads);
            seen.push(values(&layer));
        }
        seen
    }

    #[test]
    fn the_fused_step_gives_burns_adam_bits() {
        let device = Device::flex().autodiff();
        // A small layer, and one whose weight steps in two halves on two threads.
        for (d_in, d_out) in [(7, 5), (512, super::PARALLEL_VALUES / 512)] {
            let layer: Linear = LinearConfig::new(d_in, d_out).init(&device);
            let before = super::super::calls();
            let fused = train(super::super::adam(1e-5), layer.clone(), &device);
            assert!(
                super::super::calls() > before,
                "the fused step was not taken"
            );
            let plain = train(
                burn::optim::AdamConfig::new().with_epsilon(1e-5).init(),
                layer,
                &device,
            );
            assert_eq!(fused, plain, "{d_in} x {d_out}");
        }
    }

    #[test]
    fn its_state_is_burns_adam_record() {
        let device = Device::flex().autodiff();
        let layer: Linear = LinearConfig::new(4, 3).init(&device);
        let x = Tensor::<2>::random([2, 4], Distribution::Default, &device);
        let grads = |layer: &Linear| {
            GradientsParams::from_grads(layer.forward(x.clone()).sum().backward(), layer)
        };
        // One step with burn's Adam, saved; loaded into the fused one and stepped once more,
        // it equals burn's Adam stepped twice.
        let mut plain = burn::optim::AdamConfig::new().with_epsilon(1e-5).init();
        let once = plain.step(1e-2, layer.clone(), grads(&layer));
        let bytes = plain.into_bytes().unwrap();
        let mut fused = super::super::adam(1e-5).from_bytes(bytes).unwrap();
        let twice_fused = fused.step(1e-2, once.clone(), grads(&once));
        let twice_plain = plain.step(1e-2, once.clone(), grads(&once));
        assert_eq!(values(&twice_fused), values(&twice_plain));
    }
}
