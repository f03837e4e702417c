//! Cycle Mamba (paper Sec. III-E, Eq. 10; design §5).
//!
//! One unidirectional scan over `x_cycle = [flip(x), x]` (length 2L): the forward half starts
//! from the state the backward half accumulated.
//!
//! ```text
//! y_cycle = Mixer(RMSNorm([flip(x), x]))        [b, 2l, d]
//! y_bwd = flip(y_cycle[0..l]),  y_fwd = y_cycle[l..2l]
//! y = σ(θ)·y_fwd + (1 − σ(θ))·y_bwd             (Eq. 10, θ a learned scalar, init 0)
//! out = x + y                                    (pre-norm residual layer)
//! ```
//!
//! Computed as the same function with fewer FLOPs ([`MambaBlock::forward_cycle`]): the
//! mixer's in_proj runs over the l tokens of RMSNorm(x) and its outputs are flipped and
//! joined; Eq. 10 combines the halves of the gated scan output before out_proj, which then
//! runs over l tokens. The conv and the scan run over the 2l cycle as before.
//!
//! `CycleMamba^(2)` in Alg. 1 is two such layers, each with its own θ.
//!
//! Dimension legend: b batch, l length, d model.

use burn::module::Param;
use burn::nn::RmsNorm;
use burn::prelude::*;
use burn::tensor::activation::sigmoid;

use super::block::{MambaBlock, MambaConfig};

/// Configuration of a [`CycleMamba`] stack.
#[derive(Config, Debug)]
pub struct CycleMambaConfig {
    /// The mixer of every layer.
    pub mamba: MambaConfig,
    /// Number of layers ("CycleMamba^(layers)").
    #[config(default = 2)]
    pub layers: usize,
    /// Initial θ of every layer (σ(0) = 0.5: balanced).
    #[config(default = 0.0)]
    pub theta_init: f64,
}

/// One Cycle Mamba layer.
#[derive(Module, Debug)]
pub struct CycleMambaLayer {
    /// RMSNorm before the mixer.
    pub norm: RmsNorm,
    /// The mixer, run once over the 2L cycle sequence.
    pub mixer: MambaBlock,
    /// Directional balance θ `[1]`: weight σ(θ) on the forward half.
    pub theta: Param<Tensor<1>>,
}

/// A stack of Cycle Mamba layers.
#[derive(Module, Debug)]
pub struct CycleMamba {
    /// The layers, first to last.
    pub layers: Vec<CycleMambaLayer>,
}

impl CycleMambaConfig {
    /// Builds the stack.
    pub fn init(&self, device: &Device) -> CycleMamba {
        let layers = (0..self.layers)
            .map(|_| {
                let layer = self.mamba.init_layer(device);
                CycleMambaLayer {
                    norm: layer.norm,
                    mixer: layer.mixer,
                    theta: Param::from_tensor(Tensor::full([1], self.theta_init, device)),
                }
            })
            .collect();
        CycleMamba { layers }
    }
}

impl CycleMambaLayer {
    /// Eq. 10's combination of the two halves of a cycle output (at any width: the mixer
    /// combines its inner `[b, 2l, i]` output before `out_proj`).
    ///
    /// # Shapes
    /// - `y_cycle`: `[b, 2l, d]`
    /// - output: `[b, l, d]`
    pub fn combine(&self, y_cycle: Tensor<3>) -> Tensor<3> {
        combine_halves(y_cycle, self.theta.val())
    }

    /// # Shapes
    /// - `x`: `[b, l, d]`
    /// - output: `[b, l, d]`
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        // The mixer over [flip(x̂), x̂], combined before out_proj (MambaBlock::forward_cycle:
        // the same function with in_proj over l tokens and out_proj over l, not 2l).
        let x_norm = self.norm.forward(x.clone());
        x + self.mixer.forward_cycle(x_norm, self.theta.val())
    }
}

/// Eq. 10: the halves of a cycle output combined, `σ(θ)·y_fwd + (1 − σ(θ))·flip(y_bwd)`, at
/// any width (the mixer combines its inner `[b, 2l, i]` output before `out_proj`).
///
/// # Shapes
/// - `y_cycle`: `[b, 2l, d]`, `theta`: `[1]`
/// - output: `[b, l, d]`
pub fn combine_halves(y_cycle: Tensor<3>, theta: Tensor<1>) -> Tensor<3> {
    let [b, l2, d] = y_cycle.dims();
    assert_shape!(theta, [1]);
    let l = l2 / 2;
    let dtype = y_cycle.dtype();
    let y_bwd = y_cycle.clone().narrow(1, 0, l).flip([1]);
    let y_fwd = y_cycle.narrow(1, l, l);
    // In y's type: the mixer combines its inner output in the projections' type, f16 in a
    // mixed-precision working copy (crate::precision), where θ stays f32.
    let g = sigmoid(theta).cast(dtype).reshape([1, 1, 1]);
    let y = y_fwd * g.clone() + y_bwd * (g.neg() + 1.0);
    assert_shape!(y, [b, l, d]);
    y
}

impl CycleMamba {
    /// # Shapes
    /// - `x`: `[b, l, d]`
    /// - output: `[b, l, d]`
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        self.layers.iter().fold(x, |x, layer| layer.forward(x))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mamba::scan::tests::device;
    use burn::tensor::{Distribution, Tolerance};

    fn config() -> CycleMambaConfig {
        CycleMambaConfig::new(MambaConfig::new(8).with_d_state(4))
    }

    #[test]
    fn initial_theta_is_an_even_mix() {
        let device = device();
        device.seed(11);
        let stack = config().with_layers(1).init(&device);
        let layer = &stack.layers[0];
        assert_eq!(layer.theta.val().into_scalar::<f32>(), 0.0);
        let x = Tensor::<3>::random([2, 5, 8], Distribution::Normal(0.0, 1.0), &device);
        // By hand: the mixer on [flip(x̂), x̂], halves averaged, plus the residual.
        let xn = layer.norm.forward(x.clone());
        let yc = layer
            .mixer
            .forward(Tensor::cat(vec![xn.clone().flip([1]), xn], 1));
        let by_hand = x.clone() + (yc.clone().narrow(1, 5, 5) + yc.narrow(1, 0, 5).flip([1])) * 0.5;
        stack
            .forward(x)
            .into_data()
            .assert_approx_eq::<f32>(&by_hand.into_data(), Tolerance::rel_abs(1e-5, 1e-6));
    }

    /// The layer as computed (in_proj over l, halves combined before out_proj) equals Eq. 10
    /// as written (the mixer over the 2l cycle, halves combined after it), values and every
    /// parameter's gradient, with each scan route and with biases on the projections.
    #[test]
    fn the_rewritten_layer_equals_eq_10_as_written_with_its_gradients() {
        use crate::mamba::ScanKind;
        let device = device().autodiff();
        for (scan, bias) in [
            (ScanKind::Fused, false),
            (ScanKind::Sequential, false),
            (ScanKind::Fused, true),
        ] {
            device.seed(21);
            let mut layer = CycleMambaConfig::new(
                MambaConfig::new(8)
                    .with_d_state(4)
                    .with_bias(bias)
                    .with_scan(scan),
            )
            .with_layers(1)
            .with_theta_init(0.7)
            .init(&device)
            .layers
            .remove(0);
            layer.mixer.scan = scan;
            let x0 = Tensor::<3>::random([3, 6, 8], Distribution::Normal(0.0, 1.0), &device);
            let as_written = |x: Tensor<3>| {
                let xn = layer.norm.forward(x.clone());
                let cycle = Tensor::cat(vec![xn.clone().flip([1]), xn], 1);
                x + layer.combine(layer.mixer.forward(cycle))
            };
            let run = |f: &dyn Fn(Tensor<3>) -> Tensor<3>| {
                let x = x0.clone().require_grad();
                let y = f(x.clone());
                let grads = (y.clone() * y.clone()).sum().backward();
                let m = &layer.mixer;
                let mut flat = vec![
                    y.into_data(),
                    x.grad(&grads).unwrap().into_data(),
                    layer.theta.grad(&grads).unwrap().into_data(),
                    m.in_proj.weight.grad(&grads).unwrap().into_data(),
                    m.out_proj.weight.grad(&grads).unwrap().into_data(),
                    m.x_proj.weight.grad(&grads).unwrap().into_data(),
                    m.dt_proj.weight.grad(&grads).unwrap().into_data(),
                    m.conv1d.weight.grad(&grads).unwrap().into_data(),
                    m.a_log.grad(&grads).unwrap().into_data(),
                    m.d.grad(&grads).unwrap().into_data(),
                ];
                if bias {
                    for linear in [&m.out_proj, &m.in_proj] {
                        let b = linear.bias.as_ref().unwrap();
                        flat.push(b.grad(&grads).unwrap().into_data());
                    }
                }
                flat
            };
            let (got, want) = (run(&|x| layer.forward(x)), run(&as_written));
            assert_eq!(got.len(), want.len());
            for (g, w) in got.iter().zip(&want) {
                g.assert_approx_eq::<f32>(w, Tolerance::rel_abs(1e-5, 1e-5));
            }
        }
    }

    /// The rewrite's FLOPs: the 2l cycle's less half of in_proj and out_proj.
    #[test]
    fn the_rewrite_saves_half_of_in_proj_and_out_proj() {
        let m = MambaConfig::new(256);
        let (d, i) = (256u64, 512u64);
        let full = m.forward_flops(50, 16);
        let cycle = m.cycle_forward_flops(50, 8);
        assert_eq!(full - cycle, 50 * 8 * (2 * d * 2 * i + 2 * i * d));
        // At the paper's sizes that is about 40 % of a layer's mixer FLOPs.
        let share = (full - cycle) as f64 / full as f64;
        assert!((0.35..0.5).contains(&share), "{share}");
    }

    #[test]
    fn combine_follows_eq_10() {
        let device = device();
        let mut layer = config().with_layers(1).init(&device).layers.remove(0);
        layer.theta = Param::from_tensor(Tensor::full([1], 2.0, &device));
        // y_cycle = [a0, a1, b0, b1] (one feature): y_t = σ(2)·b_t + (1−σ(2))·a_{1−t}.
        let yc = Tensor::<3>::from_data(
            TensorData::new(vec![1.0f32, 2.0, 10.0, 20.0], [1, 4, 1]),
            &device,
        );
        let s = 1.0 / (1.0 + (-2.0f32).exp());
        let want = [s * 10.0 + (1.0 - s) * 2.0, s * 20.0 + (1.0 - s) * 1.0];
        let got: Vec<f32> = layer.combine(yc).into_data().try_to_vec::<f32>().unwrap();
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() < 1e-5, "{g} vs {w}");
        }
    }

    #[test]
    fn every_output_sees_the_whole_sequence() {
        // Unlike a causal Mamba, the first output depends on the last input.
        let device = device();
        device.seed(12);
        let stack = config().init(&device);
        let x = Tensor::<3>::random([1, 4, 8], Distribution::Normal(0.0, 1.0), &device);
        let mut x2 = x.clone();
        x2 = x2.slice_assign([0..1, 3..4, 0..8], Tensor::ones([1, 1, 8], &device) * 3.0);
        let d = (stack.forward(x).narrow(1, 0, 1) - stack.forward(x2).narrow(1, 0, 1))
            .abs()
            .max()
            .into_scalar::<f32>();
        assert!(d > 1e-4, "first output ignored the last input ({d})");
    }

    /// The cycle layout `[flip(x), x]` through the fused scan: values and every parameter's
    /// gradient equal the reference scan's.
    #[test]
    fn fused_scan_equals_the_reference_on_the_cycle_layout() {
        use crate::mamba::ScanKind;
        let device = device().autodiff();
        // One draw of weights and input (the seeded RNG is shared with concurrent tests).
        device.seed(5);
        let base = config().init(&device);
        let x0 = Tensor::<3>::random([3, 5, 8], Distribution::Normal(0.0, 1.0), &device);
        let run = |scan: ScanKind| {
            let mut cycle = base.clone();
            for layer in &mut cycle.layers {
                layer.mixer.scan = scan;
            }
            let x = x0.clone().require_grad();
            let y = cycle.forward(x.clone());
            let grads = y.clone().powi_scalar(2).sum().backward();
            let mut flat = vec![y.into_data(), x.grad(&grads).unwrap().into_data()];
            for layer in &cycle.layers {
                let m = &layer.mixer;
                flat.push(m.a_log.grad(&grads).unwrap().into_data());
                flat.push(m.d.grad(&grads).unwrap().into_data());
                flat.push(m.x_proj.weight.grad(&grads).unwrap().into_data());
                flat.push(m.dt_proj.weight.grad(&grads).unwrap().into_data());
                flat.push(m.in_proj.weight.grad(&grads).unwrap().into_data());
                flat.push(layer.theta.grad(&grads).unwrap().into_data());
            }
            flat
        };
        let (fused, reference) = (run(ScanKind::Fused), run(ScanKind::Sequential));
        assert_eq!(fused.len(), 14);
        for (f, r) in fused.iter().zip(&reference) {
            f.assert_approx_eq::<f32>(r, Tolerance::rel_abs(1e-4, 1e-5));
        }
    }
}
