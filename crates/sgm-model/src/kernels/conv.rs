//! The Mamba mixer's causal depthwise conv and its SiLU as one Burn backend-extension op with a
//! hand-written backward (design §5; `mamba_simple.py`'s `act(conv1d(x)[..., :l])`).
//!
//! ```text
//! x̃ = [history ; x]                            [b, k−1+l, i]   (history: zeros, or a carried state)
//! p_t,c = bias_c + Σ_{j<k} w_c,j · x̃_{t+j,c}    [b, l, i]
//! u = SiLU(p) = p · σ(p)                        [b, l, i]
//! backward: g = ∂u ⊙ σ(p)(1 + p(1 − σ(p)))
//!   ∂x̃_{s,c} = Σ_j w_c,j g_{s−j,c}     ∂w_c,j = Σ_{b,t} g_t,c x̃_{t+j,c}     ∂bias_c = Σ_{b,t} g_t,c
//! ```
//!
//! The tensor-op path ([`MambaBlock`](crate::mamba::MambaBlock) with `ScanKind::Sequential` or
//! `Prefix`) transposes x to `[b, i, l]`, runs Burn's `Conv1d` (on ndarray a grouped conv2d),
//! transposes back and applies SiLU: four ops, two copies and a libm `exp` per element, and a
//! grouped-conv backward. Here the conv reads x in its `[b, l, i]` layout (channels contiguous,
//! so the inner loops vectorise), the pre-activation is never stored (the backward recomputes
//! it), and σ uses the scan's polynomial `exp` ([`exp_fast`](super::kernel::exp_fast)). Batch rows run in parallel.
//!
//! Routes: NdArray, Flex and Autodiff over either (the host routes of [`super::fused`]; no CubeCL
//! kernel: on wgpu the block runs Burn's `Conv1d`);
//! [`host_kernels_available`](super::fused::host_kernels_available) says whether a device has them.
//!
//! Dimension legend: b batch rows, l length, i channels (d_inner), k conv width.

// NdArray, the CI backend, is deprecated in Burn 0.22 (the route names it).
#![allow(deprecated)]

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend, Dispatch, TensorMetadata, backend_extension};
use burn::prelude::*;
use rayon::prelude::*;

use super::fused::{HostWriter, host_kernels_available, read_f32};
use super::kernel::{sigmoid_fast as sigmoid, sigmoid_poly, simd_fn, transpose};

/// Sizes of one conv.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvDims {
    /// Batch rows b.
    pub b: usize,
    /// Length l.
    pub l: usize,
    /// Channels i.
    pub i: usize,
    /// Width k.
    pub k: usize,
}

/// The inputs as row-major slices: `x` `[b, l, i]`, `w` `[i, k]`, `bias` `[i]`, `history`
/// `[b, k−1, i]`.
#[derive(Debug, Clone, Copy)]
pub struct ConvSlices<'a> {
    /// x `[b, l, i]`.
    pub x: &'a [f32],
    /// Weights `[i, k]` (Burn's and PyTorch's `conv1d.weight` `[i, 1, k]`).
    pub w: &'a [f32],
    /// Bias `[i]`.
    pub bias: &'a [f32],
    /// The k − 1 steps before x `[b, k−1, i]`.
    pub history: &'a [f32],
}

impl ConvSlices<'_> {
    fn check(&self, s: ConvDims) {
        let ConvDims { b, l, i, k } = s;
        assert!(k >= 1, "fused conv: width k must be at least 1");
        for (name, len, want) in [
            ("x", self.x.len(), b * l * i),
            ("w", self.w.len(), i * k),
            ("bias", self.bias.len(), i),
            ("history", self.history.len(), b * (k - 1) * i),
        ] {
            assert_eq!(
                len, want,
                "fused conv: `{name}` has {len} elements, {s:?} needs {want}"
            );
        }
    }

    /// x̃ at step `s` of `row` (`s < k − 1`: the history), channels `[i]`.
    fn padded(&self, dims: ConvDims, row: usize, s: usize) -> &[f32] {
        let ConvDims { l, i, k, .. } = dims;
        if s < k - 1 {
            let at = (row * (k - 1) + s) * i;
            &self.history[at..at + i]
        } else {
            let at = (row * l + s - (k - 1)) * i;
            &self.x[at..at + i]
        }
    }

    /// The weights transposed to `[k, i]`, so that every inner loop runs over channels.
    fn weights_ki(&self, dims: ConvDims) -> Vec<f32> {
        transpose(self.w, dims.i, dims.k)
    }

    /// The pre-activations of one row `[l, i]` into `p`, given [`weights_ki`](Self::weights_ki).
    #[inline(always)]
    fn pre_activation(&self, dims: ConvDims, w_ki: &[f32], row: usize, p: &mut [f32]) {
        let ConvDims { l, i, k, .. } = dims;
        for t in 0..l {
            let p_t = &mut p[t * i..(t + 1) * i];
            p_t.copy_from_slice(self.bias);
            for j in 0..k {
                let x = self.padded(dims, row, t + j);
                for ((p, &x), &w) in p_t.iter_mut().zip(x).zip(&w_ki[j * i..(j + 1) * i]) {
                    *p += w * x;
                }
            }
        }
    }
}

/// Forward: u = SiLU(conv(x̃)) `[b, l, i]`.
pub fn conv_silu_forward(s: ConvDims, inp: ConvSlices<'_>) -> Vec<f32> {
    let mut u = vec![0.0; s.b * s.l * s.i];
    conv_silu_forward_into(s, inp, &mut u);
    u
}

/// [`conv_silu_forward`] into `u` `[b, l, i]`, every element of which it writes.
pub fn conv_silu_forward_into(s: ConvDims, inp: ConvSlices<'_>, u: &mut [f32]) {
    inp.check(s);
    let ConvDims { b, l, i, .. } = s;
    assert_eq!(u.len(), b * l * i, "fused conv: u must be [{b}, {l}, {i}]");
    let w_ki = inp.weights_ki(s);
    u.par_chunks_mut((l * i).max(1))
        .enumerate()
        .for_each(|(row, u)| forward_row(&inp, s, &w_ki, row, u));
}

simd_fn! {
    /// One row of [`conv_silu_forward_into`], compiled for the widest of AVX-512 and AVX2 + FMA
    /// the CPU has.
    fn forward_row(inp: &ConvSlices<'_>, s: ConvDims, w_ki: &[f32], row: usize, u: &mut [f32])
    => fn forward_row_impl<const FMA: bool> {
        inp.pre_activation(s, w_ki, row, u);
        for v in u.iter_mut() {
            *v *= sigmoid_poly::<FMA>(*v);
        }
    }
}

/// Gradients of [`conv_silu_forward`]'s inputs.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvGrads {
    /// ∂x `[b, l, i]`.
    pub x: Vec<f32>,
    /// ∂w `[i, k]`.
    pub w: Vec<f32>,
    /// ∂bias `[i]`.
    pub bias: Vec<f32>,
    /// ∂history `[b, k−1, i]`.
    pub history: Vec<f32>,
}

/// Backward given `du` `[b, l, i]`: recomputes the pre-activations row by row.
pub fn conv_silu_backward(s: ConvDims, inp: ConvSlices<'_>, du: &[f32]) -> ConvGrads {
    inp.check(s);
    let ConvDims { b, l, i, k } = s;
    assert_eq!(du.len(), b * l * i, "fused conv: du");
    let pad = k - 1;
    let w_ki = inp.weights_ki(s);
    // Per row: ∂x̃ [k−1+l, i] and the partial ∂w [k, i] (channels inner) and ∂bias [i].
    let rows: Vec<(Vec<f32>, Vec<f32>, Vec<f32>)> = (0..b)
        .into_par_iter()
        .map(|row| {
            let mut g = vec![0.0; l * i];
            inp.pre_activation(s, &w_ki, row, &mut g);
            for (g, &d) in g.iter_mut().zip(&du[row * l * i..(row + 1) * l * i]) {
                let sig = sigmoid(*g);
                *g = d * sig * (1.0 + *g * (1.0 - sig));
            }
            let mut dx = vec![0.0; (pad + l) * i];
            let mut dw = vec![0.0; k * i];
            let mut db = vec![0.0; i];
            for t in 0..l {
                let g_t = &g[t * i..(t + 1) * i];
                for (db, &g) in db.iter_mut().zip(g_t) {
                    *db += g;
                }
                for j in 0..k {
                    let x = inp.padded(s, row, t + j);
                    let dw_j = &mut dw[j * i..(j + 1) * i];
                    for ((dw, &g), &x) in dw_j.iter_mut().zip(g_t).zip(x) {
                        *dw += g * x;
                    }
                    let dx_s = &mut dx[(t + j) * i..(t + j + 1) * i];
                    for ((dx, &g), &w) in dx_s.iter_mut().zip(g_t).zip(&w_ki[j * i..(j + 1) * i]) {
                        *dx += g * w;
                    }
                }
            }
            (dx, dw, db)
        })
        .collect();
    let mut grads = ConvGrads {
        x: Vec::with_capacity(b * l * i),
        w: vec![0.0; i * k],
        bias: vec![0.0; i],
        history: Vec::with_capacity(b * pad * i),
    };
    let mut dw_ki = vec![0.0; k * i];
    for (dx, dw, db) in rows {
        grads.history.extend_from_slice(&dx[..pad * i]);
        grads.x.extend_from_slice(&dx[pad * i..]);
        for (acc, v) in dw_ki.iter_mut().zip(&dw) {
            *acc += v;
        }
        for (acc, v) in grads.bias.iter_mut().zip(&db) {
            *acc += v;
        }
    }
    for (v, &g) in dw_ki.iter().enumerate() {
        grads.w[(v % i) * k + v / i] = g;
    }
    grads
}

/// The fused conv op. Host bodies for the CPU backends; [`Autodiff`] records the backward.
#[backend_extension(
    NdArray: cfg(feature = "ndarray"),
    Flex: cfg(feature = "flex"),
    Autodiff,
)]
pub trait CausalConvSiluOps: Backend {
    /// u = SiLU(causal depthwise conv of [history ; x]).
    ///
    /// # Shapes
    /// - `x`: `[b, l, i]`; `w`: `[i, k]`; `bias`: `[i]`; `history`: `[b, k−1, i]`
    /// - output: `[b, l, i]`
    fn causal_conv_silu(
        x: FloatTensor<Self>,
        w: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        history: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let (dims, data, out) = host_inputs::<Self>([x, w, bias, history]);
        let [x, w, bias, history] = &data;
        let u = conv_silu_forward(
            dims,
            ConvSlices {
                x,
                w,
                bias,
                history,
            },
        );
        out.write(u, [dims.b, dims.l, dims.i])
    }

    /// Gradients of x, w, bias and history given `du` `[b, l, i]`, in that order.
    #[allow(clippy::type_complexity)]
    fn causal_conv_silu_backward(
        x: FloatTensor<Self>,
        w: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        history: FloatTensor<Self>,
        du: FloatTensor<Self>,
    ) -> (
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
    ) {
        let (dims, data, out) = host_inputs::<Self>([x, w, bias, history]);
        let [x, w, bias, history] = &data;
        let ConvDims { b, l, i, k } = dims;
        let g = conv_silu_backward(
            dims,
            ConvSlices {
                x,
                w,
                bias,
                history,
            },
            &read_f32::<Self>(du),
        );
        (
            out.write(g.x, [b, l, i]),
            out.write(g.w, [i, k]),
            out.write(g.bias, [i]),
            out.write(g.history, [b, k - 1, i]),
        )
    }
}

#[cfg(feature = "ndarray")]
impl CausalConvSiluOps for burn::backend::NdArray {}

#[cfg(feature = "flex")]
impl CausalConvSiluOps for burn::backend::Flex {}

fn host_inputs<B: Backend>(
    inputs: [FloatTensor<B>; 4],
) -> (ConvDims, [Vec<f32>; 4], HostWriter<B>) {
    let shape = inputs[0].shape();
    assert_eq!(
        shape.num_dims(),
        3,
        "fused conv: x must be [b, l, i], got {shape:?}"
    );
    let (b, l, i) = (shape[0], shape[1], shape[2]);
    let k = inputs[1].shape()[1];
    let out = HostWriter::<B>::like(&inputs[0]);
    (ConvDims { b, l, i, k }, inputs.map(read_f32::<B>), out)
}

impl<B: Backend + CausalConvSiluOps, C: CheckpointStrategy> CausalConvSiluOps for Autodiff<B, C> {
    fn causal_conv_silu(
        x: FloatTensor<Self>,
        w: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        history: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        #[derive(Debug)]
        struct ConvSiluBackward;

        impl<B: Backend + CausalConvSiluOps> Backward<B, 4> for ConvSiluBackward {
            type State = [FloatTensor<B>; 4];

            fn backward(
                self,
                ops: Ops<Self::State, 4>,
                grads: &mut Gradients,
                _checkpointer: &mut Checkpointer,
            ) {
                let [x, w, bias, history] = ops.state;
                let du = grads.consume::<B>(&ops.node);
                let (gx, gw, gb, gh) = B::causal_conv_silu_backward(x, w, bias, history, du);
                for (parent, g) in ops.parents.into_iter().zip([gx, gw, gb, gh]) {
                    if let Some(node) = parent {
                        grads.register::<B>(node.id, g);
                    }
                }
            }
        }

        let inputs = [x, w, bias, history];
        let nodes = inputs.each_ref().map(|t| t.node());
        let prims = inputs.map(|t| t.into_primitive());
        let [px, pw, pb, ph] = prims.clone();
        let u = B::causal_conv_silu(px, pw, pb, ph);
        match ConvSiluBackward
            .prepare::<C>(nodes)
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => prep.finish(prims, u),
            OpsKind::UnTracked(prep) => prep.finish(u),
        }
    }
}

/// SiLU of the causal depthwise conv of `[history ; x]` through [`CausalConvSiluOps`].
///
/// # Shapes
/// - `x`: `[b, l, i]`; `weight`: `[i, 1, k]` (the `Conv1d` layer's); `bias`: `[i]`;
///   `history`: `[b, k−1, i]` (zeros when `None`)
/// - output: `[b, l, i]`
///
/// # Panics
/// On a device without a route (see [`host_kernels_available`]).
pub fn causal_conv_silu(
    x: Tensor<3>,
    weight: Tensor<3>,
    bias: Option<Tensor<1>>,
    history: Option<Tensor<3>>,
) -> Tensor<3> {
    let [b, l, i] = x.dims();
    let k = weight.dims()[2];
    let device = x.device();
    assert!(
        host_kernels_available(&device),
        "the fused conv has no route for {device:?}; use ScanKind::Sequential"
    );
    let dtype = x.dtype();
    let bias = bias.unwrap_or_else(|| Tensor::zeros([i], (&device, dtype)));
    let history = history.unwrap_or_else(|| Tensor::zeros([b, k - 1, i], (&device, dtype)));
    let u = <Dispatch as CausalConvSiluOps>::causal_conv_silu(
        x.into_dispatch(),
        weight.reshape([i, k]).into_dispatch(),
        bias.into_dispatch(),
        history.into_dispatch(),
    );
    let u = Tensor::from_dispatch(u);
    assert_shape!(u, [b, l, i]);
    u
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mamba::scan::tests::device;
    use burn::nn::PaddingConfig1d;
    use burn::nn::conv::Conv1dConfig;
    use burn::tensor::activation::silu;
    use burn::tensor::{Distribution, Tolerance};

    /// The tensor-op path of the mixer: transpose, Burn's Conv1d over [history ; x], SiLU.
    fn reference(
        x: Tensor<3>,
        weight: Tensor<3>,
        bias: Tensor<1>,
        history: Tensor<3>,
    ) -> Tensor<3> {
        let [_, _, i] = x.dims();
        let k = weight.dims()[2];
        let mut conv = Conv1dConfig::new(i, i, k)
            .with_groups(i)
            .with_padding(PaddingConfig1d::Explicit(0, 0))
            .init(&x.device());
        conv.weight = burn::module::Param::from_tensor(weight);
        conv.bias = Some(burn::module::Param::from_tensor(bias));
        let full = Tensor::cat(vec![history, x], 1).swap_dims(1, 2);
        silu(conv.forward(full).swap_dims(1, 2))
    }

    type Case = (Tensor<3>, Tensor<3>, Tensor<1>, Tensor<3>);

    fn case(b: usize, l: usize, i: usize, k: usize, device: &Device) -> Case {
        let n = Distribution::Normal(0.0, 1.0);
        (
            Tensor::random([b, l, i], n, device),
            Tensor::random([i, 1, k], n, device),
            Tensor::random([i], n, device),
            Tensor::random([b, k - 1, i], n, device),
        )
    }

    const SIZES: [(usize, usize, usize, usize); 5] = [
        (1, 1, 1, 1),
        (1, 1, 3, 4),
        (2, 5, 7, 4),
        (3, 9, 33, 3),
        (4, 8, 128, 4),
    ];

    #[test]
    fn values_equal_the_tensor_op_conv_and_silu() {
        let device = device();
        device.seed(71);
        for (b, l, i, k) in SIZES {
            let (x, w, bias, h) = case(b, l, i, k, &device);
            let got = causal_conv_silu(x.clone(), w.clone(), Some(bias.clone()), Some(h.clone()));
            let want = reference(x, w, bias, h);
            got.into_data()
                .assert_approx_eq::<f32>(&want.into_data(), Tolerance::rel_abs(1e-4, 1e-5));
        }
    }

    #[test]
    fn without_history_the_conv_pads_zeros_on_the_left() {
        let device = device();
        device.seed(72);
        let (x, w, bias, h) = case(2, 6, 5, 4, &device);
        let got = causal_conv_silu(x.clone(), w.clone(), None, None);
        let want = reference(x, w, bias.zeros_like(), h.zeros_like());
        got.into_data()
            .assert_approx_eq::<f32>(&want.into_data(), Tolerance::rel_abs(1e-4, 1e-5));
    }

    /// Gradients of `Σ r ⊙ u` for all four inputs against the autodiff of the tensor-op path.
    #[test]
    fn gradients_equal_the_tensor_op_conv_and_silu() {
        let device = device().autodiff();
        device.seed(73);
        for (b, l, i, k) in SIZES {
            let base = case(b, l, i, k, &device);
            let r = Tensor::<3>::random([b, l, i], Distribution::Normal(0.0, 1.0), &device);
            let grads_of = |fused: bool| {
                let (x, w, bias, h) = (
                    base.0.clone().require_grad(),
                    base.1.clone().require_grad(),
                    base.2.clone().require_grad(),
                    base.3.clone().require_grad(),
                );
                let u = if fused {
                    causal_conv_silu(x.clone(), w.clone(), Some(bias.clone()), Some(h.clone()))
                } else {
                    reference(x.clone(), w.clone(), bias.clone(), h.clone())
                };
                let grads = (u * r.clone()).sum().backward();
                [
                    x.grad(&grads).unwrap().into_data(),
                    w.grad(&grads).unwrap().into_data(),
                    bias.grad(&grads).unwrap().into_data(),
                    // k = 1 has an empty history, which the reference's cat leaves ungraded.
                    h.grad(&grads).map_or_else(
                        || TensorData::new(Vec::<f32>::new(), [b, k - 1, i]),
                        |g| g.into_data(),
                    ),
                ]
            };
            let (got, want) = (grads_of(true), grads_of(false));
            for ((name, g), w) in ["x", "w", "bias", "history"].iter().zip(got).zip(want) {
                assert_eq!(g.shape(), w.shape(), "∂{name} [{b}, {l}, {i}] k {k}");
                g.assert_approx_eq::<f32>(&w, Tolerance::rel_abs(1e-4, 1e-5));
            }
        }
    }
}
