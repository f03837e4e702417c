//! Gradient clipping by the global L2 norm over all parameters (design §9), as PyTorch's
//! `clip_grad_norm_`: if ‖g‖ = sqrt(Σ_p ‖g_p‖²) exceeds `max_norm`, every gradient is scaled by
//! `max_norm / (‖g‖ + 1e-6)`. Burn's `GradientClippingConfig::Norm` clips each tensor on its own,
//! which is a different thing.

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::prelude::*;

struct SquaredNorm<'a> {
    grads: &'a GradientsParams,
    total: Option<Tensor<1>>,
}

impl ModuleVisitor for SquaredNorm<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.get::<D>(param.id) {
            let s = g.powi_scalar(2).sum();
            self.total = Some(match self.total.take() {
                None => s,
                Some(t) => t + s,
            });
        }
    }
}

struct Scale<'a> {
    grads: &'a mut GradientsParams,
    factor: f64,
}

impl ModuleVisitor for Scale<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.remove::<D>(param.id) {
            self.grads.register(param.id, g * self.factor);
        }
    }
}

/// The global gradient norm of `module`'s parameters.
pub fn global_norm<M: Module>(module: &M, grads: &GradientsParams) -> f64 {
    let mut v = SquaredNorm { grads, total: None };
    module.visit(&mut v);
    v.total
        .map_or(0.0, |t| (t.into_scalar::<f32>() as f64).sqrt())
}

/// Multiplies every gradient of `module` by `factor` in place (clipping, and mixed precision's
/// unscaling).
pub fn scale_grads<M: Module>(module: &M, grads: &mut GradientsParams, factor: f64) {
    module.visit(&mut Scale { grads, factor });
}

/// Clips in place to `max_norm`; returns the norm before clipping.
pub fn clip_global_norm<M: Module>(module: &M, grads: &mut GradientsParams, max_norm: f64) -> f64 {
    let norm = global_norm(module, grads);
    if norm.is_finite() && norm > max_norm {
        scale_grads(module, grads, max_norm / (norm + 1e-6));
    }
    norm
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::{Linear, LinearConfig};

    #[test]
    fn clips_the_global_norm_not_each_tensor() {
        #[allow(deprecated)]
        let device = Device::ndarray().autodiff();
        let mut lin: Linear = LinearConfig::new(2, 1).init(&device);
        lin.weight = Param::from_tensor(Tensor::from_data(
            TensorData::new(vec![0.0f32, 0.0], [2, 1]),
            &device,
        ));
        lin.bias = Some(Param::from_tensor(Tensor::from_data(
            TensorData::new(vec![0.0f32], [1]),
            &device,
        )));
        // y = w·x + b with x = (3, 0): dL/dw = (3, 0), dL/db = 4 for L = y·… use L = 3w₀ + 4b.
        let x = Tensor::<2>::from_data(TensorData::new(vec![3.0f32, 0.0], [1, 2]), &device);
        let y = lin.forward(x).sum() + lin.bias.as_ref().unwrap().val().sum() * 3.0;
        let mut grads = GradientsParams::from_grads(y.backward(), &lin);
        // grads: w = (3, 0), b = 1 + 3 = 4 → global norm 5.
        let before = clip_global_norm(&lin, &mut grads, 1.0);
        assert!((before - 5.0).abs() < 1e-5);
        let after = global_norm(&lin, &grads);
        assert!((after - 1.0).abs() < 1e-4, "{after}");
        // Direction is kept: w and b scaled alike (3/5, 4/5).
        let b: f32 = grads
            .get::<1>(lin.bias.as_ref().unwrap().id)
            .unwrap()
            .into_scalar();
        assert!((b - 0.8).abs() < 1e-4);
    }
}
