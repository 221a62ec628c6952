//! Gradient utilities burn 0.22 lacks: the global norm over all parameters together, as
//! PyTorch's `clip_grad_norm_` computes it (burn's `GradientClippingConfig::Norm` clips each
//! tensor separately).

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::tensor::Tensor;

/// The L2 norm of all of `module`'s gradients in `grads` together.
///
/// ```
/// use burn::module::Param;
/// use burn::tensor::{Device, Tensor};
///
/// let device = Device::flex().autodiff();
/// let w = Param::from_tensor(Tensor::<1>::from_floats([1.0, 2.0], &device));
/// let loss = w.val().mul_scalar(3.0).sum(); // d/dw = [3, 3]
/// let grads = burn::optim::GradientsParams::from_grads(loss.backward(), &w);
/// let norm = gbac_ppo::grads::global_grad_norm(&w, &grads);
/// assert!((norm - 18f64.sqrt()).abs() < 1e-6);
/// ```
pub fn global_grad_norm<M: Module>(module: &M, grads: &GradientsParams) -> f64 {
    sum_squares(module, grads).sqrt()
}

fn sum_squares<M: Module>(module: &M, grads: &GradientsParams) -> f64 {
    struct SumSquares<'a> {
        grads: &'a GradientsParams,
        total: Option<Tensor<1>>,
    }
    impl ModuleVisitor for SumSquares<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            if let Some(g) = self.grads.get::<D>(param.id) {
                let s = g.square().sum();
                self.total = Some(match self.total.take() {
                    Some(t) => t.add(s),
                    None => s,
                });
            }
        }
    }
    let mut v = SumSquares { grads, total: None };
    module.visit(&mut v);
    v.total
        .map_or(0.0, |t| f64::from(t.into_scalar::<f32>()).sqrt())
}

/// Scale every gradient of `module` by `factor`.
pub fn scale_grads<M: Module>(module: &M, grads: &mut GradientsParams, factor: f64) {
    struct Scale<'a> {
        grads: &'a mut GradientsParams,
        factor: f64,
    }
    impl ModuleVisitor for Scale<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            if let Some(g) = self.grads.remove::<D>(param.id) {
                self.grads.register(param.id, g.mul_scalar(self.factor));
            }
        }
    }
    module.visit(&mut Scale { grads, factor });
}

/// Clip the global norm of `module`'s gradients, split over several sets, to `max_norm` as
/// PyTorch's `clip_grad_norm_` does (scale by `max_norm / (norm + 1e-6)` when that is below
/// 1); returns the norm before clipping.
pub fn clip_global_grad_norm<M: Module>(
    module: &M,
    sets: &mut [&mut GradientsParams],
    max_norm: f64,
) -> f64 {
    let norm = sets
        .iter()
        .map(|g| sum_squares(module, g))
        .sum::<f64>()
        .sqrt();
    let coef = max_norm / (norm + 1e-6);
    if coef < 1.0 {
        for g in sets.iter_mut() {
            scale_grads(module, g, coef);
        }
    }
    norm
}
