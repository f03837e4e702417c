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
///
/// Two stages of the mixer around the scan can run inside it (see [`super::kernel`]):
/// `softplus` (the Δ input is the raw `dt_proj` output) and, with `gate`, the gate `z` (the
/// output is `y ⊙ SiLU(z)`). Without `gate`, `z` is not read (any tensor will do; the callers
/// pass `x`) and gets no gradient: Burn's extension routing takes tensors, not optional ones.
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
    ///   `h0`: `[b, i, n]`; `z`: `[b, l, i]`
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
        z: FloatTensor<Self>,
        gate: bool,
        softplus: bool,
    ) -> (FloatTensor<Self>, FloatTensor<Self>) {
        host_forward::<Self>([x, delta, a, b, c, d, h0], gate.then_some(z), softplus)
    }

    /// Gradients of the inputs of [`selective_scan_fused`](Self::selective_scan_fused) given
    /// those of its outputs, `dy` `[b, l, i]` and `dh` `[b, i, n]`; returned in input order
    /// (x, Δ, A, B, C, D, h₀, and z with `gate`).
    #[allow(clippy::too_many_arguments)]
    fn selective_scan_fused_backward(
        x: FloatTensor<Self>,
        delta: FloatTensor<Self>,
        a: FloatTensor<Self>,
        b: FloatTensor<Self>,
        c: FloatTensor<Self>,
        d: FloatTensor<Self>,
        h0: FloatTensor<Self>,
        z: FloatTensor<Self>,
        gate: bool,
        softplus: bool,
        dy: FloatTensor<Self>,
        dh: FloatTensor<Self>,
    ) -> Vec<FloatTensor<Self>> {
        host_backward::<Self>(
            [x, delta, a, b, c, d, h0],
            gate.then_some(z),
            softplus,
            dy,
            dh,
        )
    }
}

#[cfg(feature = "ndarray")]
impl SelectiveScanOps for burn::backend::NdArray {}

#[cfg(feature = "flex")]
impl SelectiveScanOps for burn::backend::Flex {}

fn host_forward<B: Backend>(
    inputs: [FloatTensor<B>; 7],
    z: Option<FloatTensor<B>>,
    softplus: bool,
) -> (FloatTensor<B>, FloatTensor<B>) {
    let host = HostScan::<B>::read(inputs, z, softplus);
    let ScanDims { b, l, i, n } = host.dims;
    let mut y = vec![0.0; b * l * i];
    let mut h = vec![0.0; b * i * n];
    scan_forward(host.dims, host.slices(), &mut y, &mut h);
    (host.write(y, [b, l, i]), host.write(h, [b, i, n]))
}

fn host_backward<B: Backend>(
    inputs: [FloatTensor<B>; 7],
    z: Option<FloatTensor<B>>,
    softplus: bool,
    dy: FloatTensor<B>,
    dh: FloatTensor<B>,
) -> Vec<FloatTensor<B>> {
    let host = HostScan::<B>::read(inputs, z, softplus);
    let ScanDims { b, l, i, n } = host.dims;
    let g = scan_backward(
        host.dims,
        host.slices(),
        &read_f32::<B>(dy),
        &read_f32::<B>(dh),
    );
    let gated = host.z.is_some();
    let mut out = vec![
        host.write(g.x, [b, l, i]),
        host.write(g.delta, [b, l, i]),
        host.write(g.a, [i, n]),
        host.write(g.b, [b, l, n]),
        host.write(g.c, [b, l, n]),
        host.write(g.d, [i]),
        host.write(g.h0, [b, i, n]),
    ];
    if gated {
        out.push(host.write(g.z, [b, l, i]));
    }
    out
}

/// The inputs on the host as `f32`, with the device and type to write results back in.
struct HostScan<B: Backend> {
    dims: ScanDims,
    data: [Vec<f32>; 7],
    z: Option<Vec<f32>>,
    softplus: bool,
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
    fn read(inputs: [FloatTensor<B>; 7], z: Option<FloatTensor<B>>, softplus: bool) -> Self {
        let [b, l, i] = dims3(&inputs[0].shape());
        let n = inputs[2].shape()[1];
        let out = HostWriter::like(&inputs[0]);
        Self {
            dims: ScanDims { b, l, i, n },
            data: inputs.map(read_f32::<B>),
            z: z.map(read_f32::<B>),
            softplus,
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
            z: self.z.as_deref(),
            softplus: self.softplus,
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
        z: FloatTensor<Self>,
        gate: bool,
        softplus: bool,
    ) -> (FloatTensor<Self>, FloatTensor<Self>) {
        match gate {
            false => record::<B, C, 7>([x, delta, a, b, c, d, h0], softplus),
            true => record::<B, C, 8>([x, delta, a, b, c, d, h0, z], softplus),
        }
    }
}

/// Backward node of the fused scan over its `N` inputs (x, Δ, A, B, C, D, h₀, and z when
/// gated); its single output is `[y.flatten(), h.flatten()]`.
#[derive(Debug)]
struct FusedScanBackward<const N: usize>;

impl<B: Backend + SelectiveScanOps, const N: usize> Backward<B, N> for FusedScanBackward<N> {
    /// The inputs, the softplus switch, and the shapes of y and h.
    type State = (Vec<FloatTensor<B>>, bool, Shape, Shape);

    fn backward(self, ops: Ops<Self::State, N>, grads: &mut Gradients, _: &mut Checkpointer) {
        let (inputs, softplus, y_shape, h_shape) = ops.state;
        let grad = grads.consume::<B>(&ops.node);
        let (ny, nh) = (y_shape.num_elements(), h_shape.num_elements());
        let dy = B::float_reshape(B::float_slice(grad.clone(), &[Slice::from(0..ny)]), y_shape);
        let dh = B::float_reshape(B::float_slice(grad, &[Slice::from(ny..ny + nh)]), h_shape);
        let ([x, delta, a, b, c, d, h0], z, gate) = split_inputs(inputs);
        let gradients =
            B::selective_scan_fused_backward(x, delta, a, b, c, d, h0, z, gate, softplus, dy, dh);
        for (parent, g) in ops.parents.into_iter().zip(gradients) {
            if let Some(node) = parent {
                grads.register::<B>(node.id, g);
            }
        }
    }
}

/// A float tensor of the autodiff backend over `B`.
type AdTensor<B, C> = FloatTensor<Autodiff<B, C>>;

/// The op's inputs in order, x, Δ, A, B, C, D, h₀ and z when gated, as the seven, the z argument
/// (`x` standing in when there is no gate) and the gate switch.
fn split_inputs<T: Clone>(inputs: Vec<T>) -> ([T; 7], T, bool) {
    let mut it = inputs.into_iter();
    let seven: [T; 7] = std::array::from_fn(|_| it.next().expect("seven scan inputs"));
    match it.next() {
        Some(z) => (seven, z, true),
        None => {
            let x = seven[0].clone();
            (seven, x, false)
        }
    }
}

/// The Autodiff forward over `N` inputs: the inner backend's fused scan, recorded with a
/// [`FusedScanBackward`] node.
fn record<B: Backend + SelectiveScanOps, C: CheckpointStrategy, const N: usize>(
    inputs: [AdTensor<B, C>; N],
    softplus: bool,
) -> (AdTensor<B, C>, AdTensor<B, C>) {
    type Ad<B, C> = Autodiff<B, C>;
    let nodes = inputs.each_ref().map(|t| t.node());
    let prims: Vec<FloatTensor<B>> = inputs.into_iter().map(|t| t.into_primitive()).collect();
    let ([x, delta, a, b, c, d, h0], z, gate) = split_inputs(prims.clone());
    let (y, h) = B::selective_scan_fused(x, delta, a, b, c, d, h0, z, gate, softplus);
    let (y_shape, h_shape) = (y.shape(), h.shape());
    let (ny, nh) = (y_shape.num_elements(), h_shape.num_elements());
    let flat = B::float_cat(
        vec![
            B::float_reshape(y, Shape::new([ny])),
            B::float_reshape(h, Shape::new([nh])),
        ],
        0,
    );
    let out = match FusedScanBackward::<N>
        .prepare::<C>(nodes)
        .compute_bound()
        .stateful()
    {
        OpsKind::Tracked(prep) => {
            prep.finish((prims, softplus, y_shape.clone(), h_shape.clone()), flat)
        }
        OpsKind::UnTracked(prep) => prep.finish(flat),
    };
    let y = Ad::<B, C>::float_reshape(
        Ad::<B, C>::float_slice(out.clone(), &[Slice::from(0..ny)]),
        y_shape,
    );
    let h = Ad::<B, C>::float_reshape(
        Ad::<B, C>::float_slice(out, &[Slice::from(ny..ny + nh)]),
        h_shape,
    );
    (y, h)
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
    fused_call(input, None, false)
}

/// The mixer's scan stage in one op: `Δ = softplus(raw)` on entry and `y ⊙ SiLU(z)` on exit,
/// where `input.delta_bli` holds the raw `dt_proj` output. Equal to
/// `selective_scan_naive` on `softplus(raw)` followed by `y * silu(z)`, values and gradients.
///
/// # Shapes
/// See [`ScanInput`]; `z_bli` `[b, l, i]`; returns the gated `y` `[b, l, i]` and the last state
/// `[b, i, n]`.
///
/// # Panics
/// On a device without a route (see [`fused_scan_available`]).
pub fn selective_scan_fused_gated(input: ScanInput, z_bli: Tensor<3>) -> ScanOutput {
    assert_eq!(
        z_bli.dims(),
        input.x_bli.dims(),
        "fused scan: z must be [b, l, i]"
    );
    fused_call(input, Some(z_bli), true)
}

fn fused_call(input: ScanInput, z_bli: Option<Tensor<3>>, softplus: bool) -> ScanOutput {
    let [b, _, i, n] = input.dims();
    let device = input.x_bli.device();
    assert!(
        fused_scan_available(&device),
        "the fused selective scan has no route for {device:?}; use ScanKind::Sequential"
    );
    let h0 = input
        .h0_bin
        .unwrap_or_else(|| Tensor::zeros([b, i, n], (&device, input.x_bli.dtype())));
    let gate = z_bli.is_some();
    let z_bli = z_bli.unwrap_or_else(|| input.x_bli.clone());
    let (y, h) = <Dispatch as SelectiveScanOps>::selective_scan_fused(
        input.x_bli.into_dispatch(),
        input.delta_bli.into_dispatch(),
        input.a_in.into_dispatch(),
        input.b_bln.into_dispatch(),
        input.c_bln.into_dispatch(),
        input.d_i.into_dispatch(),
        h0.into_dispatch(),
        z_bli.into_dispatch(),
        gate,
        softplus,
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

    /// Gradients of `Σ w_y ⊙ y + Σ w_h ⊙ h_last` with respect to every input of `scan` run on
    /// `base` (and the gate `z`, last, when given); ∂A and ∂D lifted to rank 3.
    fn input_grads(
        base: &ScanInput,
        z: Option<&Tensor<3>>,
        [w_y, w_h]: [&Tensor<3>; 2],
        scan: impl FnOnce(ScanInput, Option<Tensor<3>>) -> ScanOutput,
    ) -> Vec<Tensor<3>> {
        let input = ScanInput {
            x_bli: base.x_bli.clone().require_grad(),
            delta_bli: base.delta_bli.clone().require_grad(),
            a_in: base.a_in.clone().require_grad(),
            b_bln: base.b_bln.clone().require_grad(),
            c_bln: base.c_bln.clone().require_grad(),
            d_i: base.d_i.clone().require_grad(),
            h0_bin: base.h0_bin.clone().map(Tensor::require_grad),
        };
        let z = z.map(|z| z.clone().require_grad());
        let leaves = input.clone();
        let out = scan(input, z.clone());
        let loss = (out.y_bli * w_y.clone()).sum() + (out.h_bin * w_h.clone()).sum();
        let grads = loss.backward();
        let g3 = |t: &Tensor<3>| t.grad(&grads).expect("a gradient");
        let mut all = vec![
            g3(&leaves.x_bli),
            g3(&leaves.delta_bli),
            leaves.a_in.grad(&grads).expect("∂A").unsqueeze::<3>(),
            g3(&leaves.b_bln),
            g3(&leaves.c_bln),
            leaves.d_i.grad(&grads).expect("∂D").unsqueeze::<3>(),
            g3(leaves.h0_bin.as_ref().expect("a carried state")),
        ];
        all.extend(z.as_ref().map(g3));
        all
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
            let w = [&w_y, &w_h];
            let fused = input_grads(&base, None, w, |input, _| selective_scan_fused(input));
            let reference = input_grads(&base, None, w, |input, _| selective_scan_naive(input));
            assert_eq!((fused.len(), reference.len()), (7, 7));
            for ((name, f), r) in ["x", "delta", "a", "b", "c", "d", "h0"]
                .iter()
                .zip(fused)
                .zip(reference)
            {
                close(f, r, &format!("∂{name} [{b}, {l}, {i}] n {n}"));
            }
        }
    }

    /// The reference for the gated op: softplus(raw Δ), the tensor-op scan, then `y ⊙ SiLU(z)`.
    fn gated_reference(input: ScanInput, z: Tensor<3>) -> ScanOutput {
        let out = selective_scan_naive(ScanInput {
            delta_bli: burn::tensor::activation::softplus(input.delta_bli.clone(), 1.0),
            ..input
        });
        ScanOutput {
            y_bli: out.y_bli * burn::tensor::activation::silu(z),
            h_bin: out.h_bin,
        }
    }

    /// A raw Δ around the model's dt bias (softplus⁻¹ of 0.001-0.1 is −6.9 … −2.3), above it,
    /// and past Burn's softplus threshold of 20; and a gate z.
    fn gated_case(
        b: usize,
        l: usize,
        i: usize,
        n: usize,
        device: &Device,
    ) -> (ScanInput, Tensor<3>) {
        let mut input = random_input(b, l, i, n, true, device);
        input.delta_bli = Tensor::random([b, l, i], Distribution::Uniform(-7.0, 2.0), device);
        if b * l * i > 2 {
            let spike = Tensor::<3>::full([1, 1, 1], 25.0, device);
            input.delta_bli = input.delta_bli.slice_assign([0..1, 0..1, 0..1], spike);
        }
        let z = Tensor::random([b, l, i], Distribution::Normal(0.0, 2.0), device);
        (input, z)
    }

    #[test]
    fn gated_values_equal_softplus_scan_and_silu_gate() {
        let device = device();
        for (b, l, i, n) in [(1, 1, 1, 1), (3, 7, 5, 3), (2, 17, 33, 16)] {
            let (input, z) = gated_case(b, l, i, n, &device);
            let fused = selective_scan_fused_gated(input.clone(), z.clone());
            let reference = gated_reference(input, z);
            let what = format!("[{b}, {l}, {i}] n {n}");
            close(fused.y_bli, reference.y_bli, &format!("gated y {what}"));
            close(fused.h_bin, reference.h_bin, &format!("gated h {what}"));
        }
    }

    /// All eight gradients (x, raw Δ, A, B, C, D, h₀, z) of the gated op against the autodiff of
    /// softplus + tensor-op scan + SiLU gate.
    #[test]
    fn gated_gradients_equal_the_reference() {
        let device = device().autodiff();
        for (b, l, i, n) in [(1, 1, 2, 1), (2, 5, 3, 4), (3, 9, 17, 16)] {
            let (base, base_z) = gated_case(b, l, i, n, &device);
            let w_y = Tensor::<3>::random([b, l, i], Distribution::Normal(0.0, 1.0), &device);
            let w_h = Tensor::<3>::random([b, i, n], Distribution::Normal(0.0, 1.0), &device);
            let (w, z) = ([&w_y, &w_h], Some(&base_z));
            let gated = |scan: fn(ScanInput, Tensor<3>) -> ScanOutput| {
                move |input, z: Option<Tensor<3>>| scan(input, z.expect("a gate"))
            };
            let fused = input_grads(&base, z, w, gated(selective_scan_fused_gated));
            let reference = input_grads(&base, z, w, gated(gated_reference));
            assert_eq!((fused.len(), reference.len()), (8, 8));
            for ((name, f), r) in ["x", "raw delta", "a", "b", "c", "d", "h0", "z"]
                .iter()
                .zip(fused)
                .zip(reference)
            {
                close(f, r, &format!("gated ∂{name} [{b}, {l}, {i}] n {n}"));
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
