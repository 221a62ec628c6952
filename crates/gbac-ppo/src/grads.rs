//! Gradient utilities burn 0.22 lacks: the global norm over all parameters together, as
//! PyTorch's `clip_grad_norm_` computes it (burn's `GradientClippingConfig::Norm` clips each
//! tensor separately).

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::tensor::Tensor;

/// The L2 norm of all of `module`'s gradients in `grads` together.
///
/// ```
/// use burn::nn::LinearConfig;
/// use burn::tensor::{Device, Tensor};
///
/// let device = Device::flex().autodiff();
/// let layer = LinearConfig::new(2, 1).init(&device);
/// let x = Tensor::<2>::from_floats([[1.0, 2.0]], &device);
/// let loss = layer.forward(x).sum(); // d/dW = [1, 2], d/db = 1
/// let grads = burn::optim::GradientsParams::from_grads(loss.backward(), &layer);
/// let norm = gbac_ppo::grads::global_grad_norm(&layer, &grads);
/// assert!((norm - 6f64.sqrt()).abs() < 1e-6, "{norm}");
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
    v.total.map_or(0.0, |t| f64::from(t.into_scalar::<f32>()))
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
    clip_global_grad_norm_per_set(module, sets, max_norm).0
}

/// [`clip_global_grad_norm`], also returning each set's own norm before clipping (e.g. the
/// action and the location parameters', to compare their sizes).
pub fn clip_global_grad_norm_per_set<M: Module>(
    module: &M,
    sets: &mut [&mut GradientsParams],
    max_norm: f64,
) -> (f64, Vec<f64>) {
    let squares: Vec<f64> = sets.iter().map(|g| sum_squares(module, g)).collect();
    let norm = squares.iter().sum::<f64>().sqrt();
    let coef = max_norm / (norm + 1e-6);
    if coef < 1.0 {
        for g in sets.iter_mut() {
            scale_grads(module, g, coef);
        }
    }
    (norm, squares.into_iter().map(f64::sqrt).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::LinearConfig;
    use burn::tensor::Device;

    #[test]
    fn the_clip_scales_all_sets_by_one_global_factor() {
        let device = Device::flex().autodiff();
        let layer = LinearConfig::new(2, 1).init(&device);
        let x = Tensor::<2>::from_floats([[3.0, 4.0]], &device);
        // dW = [3, 4], db = 1: global norm sqrt(26).
        let mut raw = layer.forward(x).sum().backward();
        let mut bias =
            GradientsParams::from_params(&mut raw, &layer, &[layer.bias.as_ref().unwrap().id]);
        let mut weight = GradientsParams::from_module(&mut raw, &layer);
        let (norm, per_set) =
            clip_global_grad_norm_per_set(&layer, &mut [&mut weight, &mut bias], 1.0);
        assert!((norm - 26f64.sqrt()).abs() < 1e-5, "{norm}");
        assert!((per_set[0] - 5.0).abs() < 1e-5 && (per_set[1] - 1.0).abs() < 1e-5);
        let after = (sum_squares(&layer, &weight) + sum_squares(&layer, &bias)).sqrt();
        assert!((after - 1.0).abs() < 1e-5, "clipped to {after}");
        let w: Vec<f32> = weight
            .get::<2>(layer.weight.id)
            .unwrap()
            .into_data()
            .try_into_vec()
            .unwrap();
        assert!((w[0] / w[1] - 0.75).abs() < 1e-6, "direction kept: {w:?}");
        // Below the limit nothing changes.
        let n2 = clip_global_grad_norm(&layer, &mut [&mut weight, &mut bias], 10.0);
        assert!((n2 - 1.0).abs() < 1e-5);
    }
}
