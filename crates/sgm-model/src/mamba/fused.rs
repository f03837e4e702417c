//! The fused selective scan as a Burn backend extension (paper Eqs. 1-2): one custom op with a
//! hand-written backward, in place of the ≈ 10 tensor ops per time step of
//! [`selective_scan_naive`](super::scan::selective_scan_naive).
//!
//! ```text
//! (y [b,l,i], h_last [b,i,n]) = SelectiveScanOps::selective_scan_fused(x, Δ, A, B, C, D, h₀)
//! ```
//!
//! Routes (Burn 0.22 `#[backend_extension]`, enabled by this crate's features):
//! - `NdArray` (feature `ndarray`), `Flex` (feature `flex`): the host kernels of
//!   [`super::kernel`]: the tensors are read once, scanned in one pass with the state in cache
//!   (batch rows in parallel), and written once.
//! - `Autodiff` over either: the forward above, and a backward node that calls the host
//!   backward kernel (reverse-time scan) for the gradients of all seven inputs. Second-order
//!   gradients through the scan are not supported.
//! - Everything else (wgpu and the other CubeCL runtimes): no route. [`fused_scan_available`]
//!   says so and [`MambaBlock`](super::MambaBlock) falls back to the tensor-op scan, which on a
//!   GPU runs as a handful of kernels per step. A CubeCL kernel is future work.
//!
//! Dimension legend: b batch, l length, i channels (d_inner), n state size.

// NdArray, the CI backend, is deprecated in Burn 0.22 (the route names it).
#![allow(deprecated)]

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::ops::FloatTensorOps;
use burn::backend::tensor::FloatTensor;
use burn::backend::try_read_sync;
use burn::backend::{
    Autodiff, Backend, Dispatch, DispatchDevice, TensorMetadata, backend_extension,
};
use burn::prelude::*;
use burn::tensor::{DType, Slice, TensorData};

use super::kernel::{ScanDims, ScanSlices, scan_backward, scan_forward};
use super::scan::{ScanInput, ScanOutput};

/// The fused scan op. Both methods have host bodies (read, scan on the CPU, write) that the CPU
/// backends use as they are; [`Autodiff`] overrides the forward to record the backward.
#[backend_extension(
    NdArray: cfg(feature = "ndarray"),
    Flex: cfg(feature = "flex"),
    Autodiff,
)]
pub trait SelectiveScanOps: Backend {
    /// Forward scan.
    ///
    /// # Shapes
    /// - `x`, `delta`: `[b, l, i]`; `a`: `[i, n]`; `b`, `c`: `[b, l, n]`; `d`: `[i]`;
    ///   `h0`: `[b, i, n]`
    /// - output: `y` `[b, l, i]` and the last state `[b, i, n]`
    #[allow(clippy::too_many_arguments)]
    fn selective_scan_fused(
        x: FloatTensor<Self>,
        delta: FloatTensor<Self>,
        a: FloatTensor<Self>,
        b: FloatTensor<Self>,
        c: FloatTensor<Self>,
        d: FloatTensor<Self>,
        h0: FloatTensor<Self>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>) {
        host_forward::<Self>([x, delta, a, b, c, d, h0])
    }

    /// Gradients of the seven inputs of [`selective_scan_fused`](Self::selective_scan_fused)
    /// given those of its outputs, `dy` `[b, l, i]` and `dh` `[b, i, n]`; returned in input
    /// order (x, Δ, A, B, C, D, h₀).
    #[allow(clippy::too_many_arguments, clippy::type_complexity)]
    fn selective_scan_fused_backward(
        x: FloatTensor<Self>,
        delta: FloatTensor<Self>,
        a: FloatTensor<Self>,
        b: FloatTensor<Self>,
        c: FloatTensor<Self>,
        d: FloatTensor<Self>,
        h0: FloatTensor<Self>,
        dy: FloatTensor<Self>,
        dh: FloatTensor<Self>,
    ) -> (
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
    ) {
        host_backward::<Self>([x, delta, a, b, c, d, h0], dy, dh)
    }
}

#[cfg(feature = "ndarray")]
impl SelectiveScanOps for burn::backend::NdArray {}

#[cfg(feature = "flex")]
impl SelectiveScanOps for burn::backend::Flex {}

/// The seven gradients of [`SelectiveScanOps::selective_scan_fused_backward`], in input order.
pub type ScanGradTensors<B> = (
    FloatTensor<B>,
    FloatTensor<B>,
    FloatTensor<B>,
    FloatTensor<B>,
    FloatTensor<B>,
    FloatTensor<B>,
    FloatTensor<B>,
);

fn host_forward<B: Backend>(inputs: [FloatTensor<B>; 7]) -> (FloatTensor<B>, FloatTensor<B>) {
    let host = HostScan::<B>::read(inputs);
    let ScanDims { b, l, i, n } = host.dims;
    let mut y = vec![0.0; b * l * i];
    let mut h = vec![0.0; b * i * n];
    scan_forward(host.dims, host.slices(), &mut y, &mut h);
    (host.write(y, [b, l, i]), host.write(h, [b, i, n]))
}

fn host_backward<B: Backend>(
    inputs: [FloatTensor<B>; 7],
    dy: FloatTensor<B>,
    dh: FloatTensor<B>,
) -> ScanGradTensors<B> {
    let host = HostScan::<B>::read(inputs);
    let ScanDims { b, l, i, n } = host.dims;
    let g = scan_backward(
        host.dims,
        host.slices(),
        &read_f32::<B>(dy),
        &read_f32::<B>(dh),
    );
    (
        host.write(g.x, [b, l, i]),
        host.write(g.delta, [b, l, i]),
        host.write(g.a, [i, n]),
        host.write(g.b, [b, l, n]),
        host.write(g.c, [b, l, n]),
        host.write(g.d, [i]),
        host.write(g.h0, [b, i, n]),
    )
}

/// The seven inputs on the host as `f32`, with the device and type to write results back in.
struct HostScan<B: Backend> {
    dims: ScanDims,
    data: [Vec<f32>; 7],
    out: HostWriter<B>,
}

/// Writes host `f32` results back as tensors on a CPU backend's device, in the inputs' type.
pub(crate) struct HostWriter<B: Backend> {
    device: burn::backend::tensor::Device<B>,
    dtype: DType,
}

impl<B: Backend> HostWriter<B> {
    /// A writer for the device and type of `tensor`.
    pub(crate) fn like(tensor: &FloatTensor<B>) -> Self {
        Self {
            device: tensor.device(),
            dtype: tensor.dtype(),
        }
    }

    /// `values` as a tensor of `shape`.
    pub(crate) fn write(&self, values: Vec<f32>, shape: impl Into<Shape>) -> FloatTensor<B> {
        let data = TensorData::new(values, shape.into());
        let data = if self.dtype == DType::F32 {
            data
        } else {
            data.convert_dtype(self.dtype)
        };
        B::float_from_data(data, &self.device)
    }
}

impl<B: Backend> HostScan<B> {
    fn read(inputs: [FloatTensor<B>; 7]) -> Self {
        let [b, l, i] = dims3(&inputs[0].shape());
        let n = inputs[2].shape()[1];
        let out = HostWriter::like(&inputs[0]);
        Self {
            dims: ScanDims { b, l, i, n },
            data: inputs.map(read_f32::<B>),
            out,
        }
    }

    fn slices(&self) -> ScanSlices<'_> {
        let [x, delta, a, b, c, d, h0] = &self.data;
        ScanSlices {
            x,
            delta,
            a,
            b,
            c,
            d,
            h0,
        }
    }

    fn write(&self, values: Vec<f32>, shape: impl Into<Shape>) -> FloatTensor<B> {
        self.out.write(values, shape)
    }
}

fn dims3(shape: &Shape) -> [usize; 3] {
    assert_eq!(
        shape.num_dims(),
        3,
        "fused scan: x must be [b, l, i], got {shape:?}"
    );
    [shape[0], shape[1], shape[2]]
}

/// A CPU tensor's values as `f32` (its read future is ready at once). An NdArray f32 tensor is
/// read from its array (a slice copy, or one strided copy for a view such as the narrowed B and
/// C or the transposed conv output): NdArray's generic `into_data` walks views element by
/// element, which cost more than the scan itself.
pub(crate) fn read_f32<B: Backend>(tensor: FloatTensor<B>) -> Vec<f32> {
    #[cfg(feature = "ndarray")]
    if let Some(burn::backend::ndarray::NdArrayTensor::F32(storage)) =
        (&tensor as &dyn std::any::Any).downcast_ref()
    {
        let view = storage.view();
        return match view.as_slice() {
            Some(values) => values.to_vec(),
            None => view
                .as_standard_layout()
                .as_slice()
                .expect("a standard-layout array is a slice")
                .to_vec(),
        };
    }
    let data = try_read_sync(B::float_into_data(tensor))
        .expect("fused scan: a CPU tensor reads synchronously")
        .expect("fused scan: reading a CPU tensor");
    data.convert::<f32>()
        .try_into_vec::<f32>()
        .expect("fused scan: f32 data")
}

impl<B: Backend + SelectiveScanOps, C: CheckpointStrategy> SelectiveScanOps for Autodiff<B, C> {
    fn selective_scan_fused(
        x: FloatTensor<Self>,
        delta: FloatTensor<Self>,
        a: FloatTensor<Self>,
        b: FloatTensor<Self>,
        c: FloatTensor<Self>,
        d: FloatTensor<Self>,
        h0: FloatTensor<Self>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>) {
        /// Backward node of the fused scan: its single output is `[y.flatten(), h.flatten()]`.
        #[derive(Debug)]
        struct FusedScanBackward;

        impl<B: Backend + SelectiveScanOps> Backward<B, 7> for FusedScanBackward {
            type State = ([FloatTensor<B>; 7], Shape, Shape);

            fn backward(
                self,
                ops: Ops<Self::State, 7>,
                grads: &mut Gradients,
                _checkpointer: &mut Checkpointer,
            ) {
                let ([x, delta, a, b, c, d, h0], y_shape, h_shape) = ops.state;
                let grad = grads.consume::<B>(&ops.node);
                let ny = y_shape.num_elements();
                let nh = h_shape.num_elements();
                let dy =
                    B::float_reshape(B::float_slice(grad.clone(), &[Slice::from(0..ny)]), y_shape);
                let dh =
                    B::float_reshape(B::float_slice(grad, &[Slice::from(ny..ny + nh)]), h_shape);
                let (gx, gdelta, ga, gb, gc, gd, gh0) =
                    B::selective_scan_fused_backward(x, delta, a, b, c, d, h0, dy, dh);
                for (parent, g) in ops
                    .parents
                    .into_iter()
                    .zip([gx, gdelta, ga, gb, gc, gd, gh0])
                {
                    if let Some(node) = parent {
                        grads.register::<B>(node.id, g);
                    }
                }
            }
        }

        let inputs = [x, delta, a, b, c, d, h0];
        let nodes = inputs.each_ref().map(|t| t.node());
        let prims = inputs.map(|t| t.into_primitive());
        let [px, pdelta, pa, pb, pc, pd, ph0] = prims.clone();
        let (y, h) = B::selective_scan_fused(px, pdelta, pa, pb, pc, pd, ph0);
        let (y_shape, h_shape) = (y.shape(), h.shape());
        let (ny, nh) = (y_shape.num_elements(), h_shape.num_elements());
        let flat = B::float_cat(
            vec![
                B::float_reshape(y, Shape::new([ny])),
                B::float_reshape(h, Shape::new([nh])),
            ],
            0,
        );
        let out = match FusedScanBackward
            .prepare::<C>(nodes)
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => prep.finish((prims, y_shape.clone(), h_shape.clone()), flat),
            OpsKind::UnTracked(prep) => prep.finish(flat),
        };
        let y = Self::float_reshape(
            Self::float_slice(out.clone(), &[Slice::from(0..ny)]),
            y_shape,
        );
        let h = Self::float_reshape(Self::float_slice(out, &[Slice::from(ny..ny + nh)]), h_shape);
        (y, h)
    }
}

/// Whether `device` has a fused-scan route in this build: NdArray with the `ndarray` feature,
/// Flex with `flex`, and autodiff over either.
pub fn fused_scan_available(device: &Device) -> bool {
    fn routed(device: &DispatchDevice) -> bool {
        #[allow(unreachable_patterns)]
        match device {
            #[cfg(feature = "ndarray")]
            DispatchDevice::NdArray(_) => true,
            #[cfg(feature = "flex")]
            DispatchDevice::Flex(_) => true,
            DispatchDevice::Autodiff(inner) => routed(inner),
            _ => false,
        }
    }
    routed(device.as_dispatch())
}

/// The selective scan through [`SelectiveScanOps`]: same contract as
/// [`selective_scan_naive`](super::scan::selective_scan_naive).
///
/// # Shapes
/// See [`ScanInput`]; returns `y` `[b, l, i]` and the last state `[b, i, n]`.
///
/// # Panics
/// On a device without a route (see [`fused_scan_available`]).
pub fn selective_scan_fused(input: ScanInput) -> ScanOutput {
    let [b, _, i, n] = input.dims();
    let device = input.x_bli.device();
    assert!(
        fused_scan_available(&device),
        "the fused selective scan has no route for {device:?}; use ScanKind::Sequential"
    );
    let h0 = input
        .h0_bin
        .unwrap_or_else(|| Tensor::zeros([b, i, n], (&device, input.x_bli.dtype())));
    let (y, h) = <Dispatch as SelectiveScanOps>::selective_scan_fused(
        input.x_bli.into_dispatch(),
        input.delta_bli.into_dispatch(),
        input.a_in.into_dispatch(),
        input.b_bln.into_dispatch(),
        input.c_bln.into_dispatch(),
        input.d_i.into_dispatch(),
        h0.into_dispatch(),
    );
    ScanOutput {
        y_bli: Tensor::from_dispatch(y),
        h_bin: Tensor::from_dispatch(h),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mamba::scan::selective_scan_naive;
    use crate::mamba::scan::tests::{device, random_input};
    use burn::tensor::Distribution;

    const TOL: f64 = 1e-4;

    fn close(got: Tensor<3>, want: Tensor<3>, what: &str) {
        assert_eq!(got.dims(), want.dims(), "{what}: shape");
        let g = got.into_data().to_vec::<f32>().unwrap();
        let w = want.into_data().to_vec::<f32>().unwrap();
        for (k, (a, b)) in g.iter().zip(&w).enumerate() {
            assert!(
                ((a - b).abs() as f64) <= TOL * (1.0 + b.abs() as f64),
                "{what}[{k}]: fused {a} vs reference {b}"
            );
        }
    }

    #[test]
    fn values_equal_the_reference_scan() {
        let device = device();
        assert!(fused_scan_available(&device));
        // Length 1, odd sizes, a carried state, and the model's shape.
        for (b, l, i, n, h0) in [
            (1, 1, 1, 1, false),
            (1, 1, 4, 3, true),
            (3, 7, 5, 3, false),
            (2, 17, 33, 16, true),
            (4, 16, 64, 16, false),
        ] {
            let input = random_input(b, l, i, n, h0, &device);
            let fused = selective_scan_fused(input.clone());
            let reference = selective_scan_naive(input);
            let what = format!("[{b}, {l}, {i}] n {n} h0 {h0}");
            close(fused.y_bli, reference.y_bli, &format!("y {what}"));
            close(fused.h_bin, reference.h_bin, &format!("h {what}"));
        }
    }

    /// Gradients of `Σ w_y ⊙ y + Σ w_h ⊙ h_last` for every input, fused against the autodiff of
    /// the reference.
    #[test]
    fn gradients_equal_the_reference_scan() {
        let device = device().autodiff();
        assert!(fused_scan_available(&device));
        for (b, l, i, n) in [(1, 1, 2, 1), (2, 5, 3, 4), (3, 9, 17, 16)] {
            let base = random_input(b, l, i, n, true, &device);
            let w_y = Tensor::<3>::random([b, l, i], Distribution::Normal(0.0, 1.0), &device);
            let w_h = Tensor::<3>::random([b, i, n], Distribution::Normal(0.0, 1.0), &device);
            let grads_of = |scan: fn(ScanInput) -> ScanOutput| {
                let input = ScanInput {
                    x_bli: base.x_bli.clone().require_grad(),
                    delta_bli: base.delta_bli.clone().require_grad(),
                    a_in: base.a_in.clone().require_grad(),
                    b_bln: base.b_bln.clone().require_grad(),
                    c_bln: base.c_bln.clone().require_grad(),
                    d_i: base.d_i.clone().require_grad(),
                    h0_bin: base.h0_bin.clone().map(Tensor::require_grad),
                };
                let leaves = input.clone();
                let out = scan(input);
                let loss = (out.y_bli * w_y.clone()).sum() + (out.h_bin * w_h.clone()).sum();
                let grads = loss.backward();
                let g3 = |t: &Tensor<3>| t.grad(&grads).expect("a gradient");
                [
                    g3(&leaves.x_bli),
                    g3(&leaves.delta_bli),
                    leaves.a_in.grad(&grads).expect("∂A").unsqueeze::<3>(),
                    g3(&leaves.b_bln),
                    g3(&leaves.c_bln),
                    leaves.d_i.grad(&grads).expect("∂D").unsqueeze::<3>(),
                    g3(leaves.h0_bin.as_ref().unwrap()),
                ]
            };
            let fused = grads_of(selective_scan_fused);
            let reference = grads_of(selective_scan_naive);
            for ((name, f), r) in ["x", "delta", "a", "b", "c", "d", "h0"]
                .iter()
                .zip(fused)
                .zip(reference)
            {
                close(f, r, &format!("∂{name} [{b}, {l}, {i}] n {n}"));
            }
        }
    }

    /// Only `y` used (the model's case): the unused final state contributes nothing.
    #[test]
    fn gradients_with_the_final_state_unused() {
        let device = device().autodiff();
        let base = random_input(2, 6, 5, 4, false, &device);
        let grad_x = |scan: fn(ScanInput) -> ScanOutput| {
            let x = base.x_bli.clone().require_grad();
            let input = ScanInput {
                x_bli: x.clone(),
                ..base.clone()
            };
            let grads = scan(input).y_bli.powi_scalar(2).sum().backward();
            x.grad(&grads).unwrap()
        };
        close(
            grad_x(selective_scan_fused),
            grad_x(selective_scan_naive),
            "∂x",
        );
    }

    /// The Flex route (`cargo test -p sgm-model --features flex`): values and ∂x.
    #[cfg(feature = "flex")]
    #[test]
    fn the_flex_route_equals_the_reference_scan() {
        for device in [Device::flex(), Device::flex().autodiff()] {
            assert!(fused_scan_available(&device));
            let base = random_input(2, 7, 9, 5, true, &device);
            let run = |scan: fn(ScanInput) -> ScanOutput| {
                let x = match device.is_autodiff() {
                    true => base.x_bli.clone().require_grad(),
                    false => base.x_bli.clone(),
                };
                let out = scan(ScanInput {
                    x_bli: x.clone(),
                    ..base.clone()
                });
                let y = out.y_bli.clone();
                match device.is_autodiff() {
                    true => {
                        let grads = out.y_bli.powi_scalar(2).sum().backward();
                        (y, Some(x.grad(&grads).unwrap()))
                    }
                    false => (y, None),
                }
            };
            let (fused, reference) = (run(selective_scan_fused), run(selective_scan_naive));
            close(fused.0, reference.0, "flex y");
            if let (Some(f), Some(r)) = (fused.1, reference.1) {
                close(f, r, "flex ∂x");
            }
        }
    }
}
