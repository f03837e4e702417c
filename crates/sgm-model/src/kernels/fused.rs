//! The fused selective scan as a Burn backend extension (paper Eqs. 1-2): one custom op with a
//! hand-written backward, in place of the ≈ 10 tensor ops per time step of
//! [`selective_scan_naive`](crate::mamba::scan::selective_scan_naive).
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
//! - `Cube` (features `wgpu` and `cuda`: every CubeCL runtime compiled in): two CubeCL
//!   kernels, forward and backward, one thread per (batch row, channel) (`cube.rs`).
//! - Everything else (LibTorch, Remote): no route. [`fused_scan_available`] says so and
//!   [`MambaBlock`](crate::mamba::MambaBlock) falls back to the tensor-op scan.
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
    Autodiff, AutodiffBackend, Backend, Dispatch, DispatchDevice, TensorMetadata, backend_extension,
};
use burn::prelude::*;
use burn::tensor::{DType, Slice, TensorData};

use super::kernel::{ScanDims, ScanSlices, scan_backward, scan_forward};
use crate::mamba::scan::{ScanInput, ScanOutput};

/// The fused scan op. Both methods have host bodies (read, scan on the CPU, write) that the CPU
/// backends use as they are; [`Autodiff`] overrides the forward to record the backward.
///
/// Two stages of the mixer around the scan can run inside it (see [`super::kernel`]):
/// `softplus` (the Δ input is the raw `dt_proj` output) and, with `gate`, the gate `z` (the
/// output is `y ⊙ SiLU(z)`). Without `gate`, `z` is not read (any tensor will do; the callers
/// pass `x`) and gets no gradient: Burn's extension routing takes tensors, not optional ones.
/// Likewise `state`: with it, h₀ is read and the last state returned; without it the scan
/// starts from zeros, `h0` is not read and gets no gradient, the second output is a
/// one-element placeholder and `dh` is not read, so that a plain forward (training) carries no
/// `[b, i, n]` tensor in or out.
#[backend_extension(
    NdArray: cfg(feature = "ndarray"),
    Flex: cfg(feature = "flex"),
    Cube: cfg(feature = "cube"),
    Autodiff,
)]
pub trait SelectiveScanOps: Backend {
    /// Forward scan.
    ///
    /// # Shapes
    /// - `x`, `delta`: `[b, l, i]`; `a`: `[i, n]`; `b`, `c`: `[b, l, n]`; `d`: `[i]`;
    ///   `h0`: `[b, i, n]`; `z`: `[b, l, i]`
    /// - output: `y` `[b, l, i]` and the last state `[b, i, n]` (`[1]` without `state`)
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
        state: bool,
        softplus: bool,
    ) -> (FloatTensor<Self>, FloatTensor<Self>) {
        let opt = Optional {
            h0: state.then_some(h0),
            z: gate.then_some(z),
        };
        host_forward::<Self>([x, delta, a, b, c, d], opt, softplus)
    }

    /// Gradients of the inputs of [`selective_scan_fused`](Self::selective_scan_fused) given
    /// those of its outputs, `dy` `[b, l, i]` and `dh` `[b, i, n]`; returned in input order
    /// (x, Δ, A, B, C, D, h₀ with `state`, and z with `gate`).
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
        state: bool,
        softplus: bool,
        dy: FloatTensor<Self>,
        dh: FloatTensor<Self>,
    ) -> Vec<FloatTensor<Self>> {
        let opt = Optional {
            h0: state.then_some(h0),
            z: gate.then_some(z),
        };
        host_backward::<Self>([x, delta, a, b, c, d], opt, softplus, dy, dh)
    }
}

#[cfg(feature = "ndarray")]
impl SelectiveScanOps for burn::backend::NdArray {}

#[cfg(feature = "flex")]
impl SelectiveScanOps for burn::backend::Flex {}

/// The op's optional inputs: h₀ (with `state`) and z (with `gate`).
struct Optional<T> {
    h0: Option<T>,
    z: Option<T>,
}

fn host_forward<B: Backend>(
    inputs: [FloatTensor<B>; 6],
    opt: Optional<FloatTensor<B>>,
    softplus: bool,
) -> (FloatTensor<B>, FloatTensor<B>) {
    let host = HostScan::<B>::read(inputs, opt, softplus);
    let ScanDims { b, l, i, n } = host.dims;
    let mut y = vec![0.0; b * l * i];
    if host.h0.is_some() {
        let mut h = vec![0.0; b * i * n];
        scan_forward(host.dims, host.slices(), &mut y, Some(&mut h));
        (host.write(y, [b, l, i]), host.write(h, [b, i, n]))
    } else {
        scan_forward(host.dims, host.slices(), &mut y, None);
        (host.write(y, [b, l, i]), host.write(vec![0.0], [1]))
    }
}

fn host_backward<B: Backend>(
    inputs: [FloatTensor<B>; 6],
    opt: Optional<FloatTensor<B>>,
    softplus: bool,
    dy: FloatTensor<B>,
    dh: FloatTensor<B>,
) -> Vec<FloatTensor<B>> {
    let host = HostScan::<B>::read(inputs, opt, softplus);
    let ScanDims { b, l, i, n } = host.dims;
    let state = host.h0.is_some();
    let dh = state.then(|| read_f32::<B>(dh));
    let g = scan_backward(host.dims, host.slices(), &read_f32::<B>(dy), dh.as_deref());
    let mut out = vec![
        host.write(g.x, [b, l, i]),
        host.write(g.delta, [b, l, i]),
        host.write(g.a, [i, n]),
        host.write(g.b, [b, l, n]),
        host.write(g.c, [b, l, n]),
        host.write(g.d, [i]),
    ];
    if state {
        out.push(host.write(g.h0, [b, i, n]));
    }
    if host.z.is_some() {
        out.push(host.write(g.z, [b, l, i]));
    }
    out
}

/// The inputs on the host as `f32`, with the device and type to write results back in.
struct HostScan<B: Backend> {
    dims: ScanDims,
    data: [Vec<f32>; 6],
    h0: Option<Vec<f32>>,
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
    fn read(inputs: [FloatTensor<B>; 6], opt: Optional<FloatTensor<B>>, softplus: bool) -> Self {
        let [b, l, i] = dims3(&inputs[0].shape());
        let n = inputs[2].shape()[1];
        let out = HostWriter::like(&inputs[0]);
        Self {
            dims: ScanDims { b, l, i, n },
            data: inputs.map(read_f32::<B>),
            h0: opt.h0.map(read_f32::<B>),
            z: opt.z.map(read_f32::<B>),
            softplus,
            out,
        }
    }

    fn slices(&self) -> ScanSlices<'_> {
        let [x, delta, a, b, c, d] = &self.data;
        ScanSlices {
            x,
            delta,
            a,
            b,
            c,
            d,
            h0: self.h0.as_deref(),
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

/// A CPU tensor's `f32` values in place where they are contiguous (an NdArray array in standard
/// layout, a contiguous Flex tensor), else read as [`read_f32`] does.
pub(crate) fn host_slice<B: Backend>(tensor: &FloatTensor<B>) -> std::borrow::Cow<'_, [f32]> {
    use std::borrow::Cow;
    #[cfg(feature = "ndarray")]
    if let Some(burn::backend::ndarray::NdArrayTensor::F32(storage)) =
        (tensor as &dyn std::any::Any).downcast_ref()
        && let Some(values) = storage.view().to_slice()
    {
        return Cow::Borrowed(values);
    }
    #[cfg(feature = "flex")]
    if let Some(flex) =
        (tensor as &dyn std::any::Any).downcast_ref::<burn::backend::flex::FlexTensor>()
        && let Some(values) = flex.as_slice::<f32>()
    {
        return Cow::Borrowed(values);
    }
    Cow::Owned(read_f32::<B>(tensor.clone()))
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
        state: bool,
        softplus: bool,
    ) -> (FloatTensor<Self>, FloatTensor<Self>) {
        let flags = Flags {
            gate,
            state,
            softplus,
        };
        match (state, gate) {
            (false, false) => record::<B, C, 6>([x, delta, a, b, c, d], flags),
            (true, false) => record::<B, C, 7>([x, delta, a, b, c, d, h0], flags),
            (false, true) => record::<B, C, 7>([x, delta, a, b, c, d, z], flags),
            (true, true) => record::<B, C, 8>([x, delta, a, b, c, d, h0, z], flags),
        }
    }
}

/// The op's switches.
#[derive(Debug, Clone, Copy)]
struct Flags {
    gate: bool,
    state: bool,
    softplus: bool,
}

/// Backward node of the fused scan over its `N` inputs (x, Δ, A, B, C, D, then h₀ with
/// `state` and z with `gate`); its single output is `[y.flatten(), h.flatten()]` with `state`,
/// `y` without.
#[derive(Debug)]
struct FusedScanBackward<const N: usize>;

impl<B: Backend + SelectiveScanOps, const N: usize> Backward<B, N> for FusedScanBackward<N> {
    /// The inputs, the switches, and the shapes of y and h.
    type State = (Vec<FloatTensor<B>>, Flags, Shape, Shape);

    fn backward(self, ops: Ops<Self::State, N>, grads: &mut Gradients, _: &mut Checkpointer) {
        let (inputs, flags, y_shape, h_shape) = ops.state;
        let grad = grads.consume::<B>(&ops.node);
        let (ny, nh) = (y_shape.num_elements(), h_shape.num_elements());
        let (dy, dh) = if flags.state {
            let dy = B::float_slice(grad.clone(), &[Slice::from(0..ny)]);
            let dh = B::float_slice(grad, &[Slice::from(ny..ny + nh)]);
            (dy, B::float_reshape(dh, h_shape))
        } else {
            // No state: `dh` is not read; `grad` stands in.
            (grad.clone(), grad)
        };
        let dy = B::float_reshape(dy, y_shape);
        let [x, delta, a, b, c, d, h0, z] = op_arguments(inputs, flags);
        let gradients = B::selective_scan_fused_backward(
            x,
            delta,
            a,
            b,
            c,
            d,
            h0,
            z,
            flags.gate,
            flags.state,
            flags.softplus,
            dy,
            dh,
        );
        for (parent, g) in ops.parents.into_iter().zip(gradients) {
            if let Some(node) = parent {
                grads.register::<B>(node.id, g);
            }
        }
    }
}

/// A float tensor of the autodiff backend over `B`.
type AdTensor<B, C> = FloatTensor<Autodiff<B, C>>;

/// The op's inputs in order, x, Δ, A, B, C, D, then h₀ with `state` and z with `gate`, as the
/// six and the optional two.
fn split_inputs<T>(inputs: Vec<T>, flags: Flags) -> ([T; 6], Optional<T>) {
    let mut it = inputs.into_iter();
    let six: [T; 6] = std::array::from_fn(|_| it.next().expect("six scan inputs"));
    let h0 = if flags.state { it.next() } else { None };
    let z = if flags.gate { it.next() } else { None };
    assert_eq!(
        (h0.is_some(), z.is_some()),
        (flags.state, flags.gate),
        "fused scan: inputs do not match the switches"
    );
    (six, Optional { h0, z })
}

/// The node's inputs as the op's eight arguments, `x` standing in for an absent h₀ or z.
fn op_arguments<T: Clone>(inputs: Vec<T>, flags: Flags) -> [T; 8] {
    let ([x, delta, a, b, c, d], opt) = split_inputs(inputs, flags);
    let h0 = opt.h0.unwrap_or_else(|| x.clone());
    let z = opt.z.unwrap_or_else(|| x.clone());
    [x, delta, a, b, c, d, h0, z]
}

/// The Autodiff forward over `N` inputs: the inner backend's fused scan, recorded with a
/// [`FusedScanBackward`] node.
fn record<B: Backend + SelectiveScanOps, C: CheckpointStrategy, const N: usize>(
    inputs: [AdTensor<B, C>; N],
    flags: Flags,
) -> (AdTensor<B, C>, AdTensor<B, C>) {
    type Ad<B, C> = Autodiff<B, C>;
    let nodes = inputs.each_ref().map(|t| t.node());
    let prims: Vec<FloatTensor<B>> = inputs.into_iter().map(|t| t.into_primitive()).collect();
    let [x, delta, a, b, c, d, h0, z] = op_arguments(prims.clone(), flags);
    let (y, h) = B::selective_scan_fused(
        x,
        delta,
        a,
        b,
        c,
        d,
        h0,
        z,
        flags.gate,
        flags.state,
        flags.softplus,
    );
    let (y_shape, h_shape) = (y.shape(), h.shape());
    let (ny, nh) = (y_shape.num_elements(), h_shape.num_elements());
    // With a state both outputs go through one node (as one flat tensor); without, y alone,
    // and the placeholder h is a constant.
    let (flat, placeholder) = if flags.state {
        let flat = B::float_cat(
            vec![
                B::float_reshape(y, Shape::new([ny])),
                B::float_reshape(h, Shape::new([nh])),
            ],
            0,
        );
        (flat, None)
    } else {
        (y, Some(h))
    };
    let out = match FusedScanBackward::<N>
        .prepare::<C>(nodes)
        .compute_bound()
        .stateful()
    {
        OpsKind::Tracked(prep) => {
            prep.finish((prims, flags, y_shape.clone(), h_shape.clone()), flat)
        }
        OpsKind::UnTracked(prep) => prep.finish(flat),
    };
    if let Some(h) = placeholder {
        return (out, <Ad<B, C> as AutodiffBackend>::from_inner(h));
    }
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
/// Flex with `flex`, the CubeCL runtimes with `wgpu` or `cuda` ([`super::cube`]), and autodiff
/// over any of them.
pub fn fused_scan_available(device: &Device) -> bool {
    fn routed(device: &DispatchDevice) -> bool {
        #[allow(unreachable_patterns)]
        match device {
            #[cfg(feature = "cube")]
            DispatchDevice::Cube(_) => true,
            DispatchDevice::Autodiff(inner) => routed(inner),
            other => host_route(other),
        }
    }
    routed(device.as_dispatch())
}

/// Whether `device` is a CPU backend with the host kernels in this build (NdArray with the
/// `ndarray` feature, Flex with `flex`, autodiff over either): where the fused conv and the
/// interaction graph's host pass run, which read their tensors back to the host.
pub fn host_kernels_available(device: &Device) -> bool {
    host_route(device.as_dispatch())
}

/// Whether `device` is a plain CPU backend with the host kernels in this build (NdArray or
/// Flex, not under autodiff): where a mixer's inference forward runs as one host pass
/// ([`super::host_mixer`]), which records no gradients.
pub fn host_inference_available(device: &Device) -> bool {
    !matches!(device.as_dispatch(), DispatchDevice::Autodiff(_)) && host_kernels_available(device)
}

/// Whether `device` is autodiff over a CPU backend with the host kernels in this build: where
/// a mixer's training forward runs as one op with its own backward ([`super::train_mixer`]).
pub fn host_training_available(device: &Device) -> bool {
    matches!(device.as_dispatch(), DispatchDevice::Autodiff(_)) && host_kernels_available(device)
}

fn host_route(device: &DispatchDevice) -> bool {
    #[allow(unreachable_patterns)]
    match device {
        #[cfg(feature = "ndarray")]
        DispatchDevice::NdArray(_) => true,
        #[cfg(feature = "flex")]
        DispatchDevice::Flex(_) => true,
        DispatchDevice::Autodiff(inner) => host_route(inner),
        _ => false,
    }
}

/// The selective scan through [`SelectiveScanOps`]: same contract as
/// [`selective_scan_naive`](crate::mamba::scan::selective_scan_naive).
///
/// # Shapes
/// See [`ScanInput`]; returns `y` `[b, l, i]` and the last state `[b, i, n]`.
///
/// # Panics
/// On a device without a route (see [`fused_scan_available`]).
pub fn selective_scan_fused(input: ScanInput) -> ScanOutput {
    let (y_bli, h_bin) = fused_call(input, None, true, false);
    ScanOutput {
        y_bli,
        h_bin: h_bin.expect("a state"),
    }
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
/// On a device without a route, or a `z_bli` of another shape than `x`.
pub fn selective_scan_fused_gated(input: ScanInput, z_bli: Tensor<3>) -> ScanOutput {
    let (y_bli, h_bin) = fused_call(input, Some(z_bli), true, true);
    ScanOutput {
        y_bli,
        h_bin: h_bin.expect("a state"),
    }
}

/// [`selective_scan_fused_gated`] for a sequence that starts from zeros and whose last state
/// is not needed (a mixer's plain forward, as in training): no `[b, i, n]` tensor is made,
/// read, or differentiated.
///
/// # Shapes
/// See [`ScanInput`] (`h0_bin` must be `None`); `z_bli` `[b, l, i]`; returns the gated `y`
/// `[b, l, i]`.
///
/// # Panics
/// As [`selective_scan_fused_gated`], and on a given `h0_bin`.
pub fn selective_scan_fused_gated_stateless(input: ScanInput, z_bli: Tensor<3>) -> Tensor<3> {
    assert!(
        input.h0_bin.is_none(),
        "fused scan: a stateless scan starts from zeros (h0_bin must be None)"
    );
    fused_call(input, Some(z_bli), false, true).0
}

/// The op on `input`; `state`: read `h0_bin` (zeros when `None`) and return the last state.
fn fused_call(
    input: ScanInput,
    z_bli: Option<Tensor<3>>,
    state: bool,
    softplus: bool,
) -> (Tensor<3>, Option<Tensor<3>>) {
    let [b, _, i, n] = input.dims();
    let device = input.x_bli.device();
    assert!(
        fused_scan_available(&device),
        "the fused selective scan has no route for {device:?}; use ScanKind::Sequential"
    );
    if let Some(z) = &z_bli {
        assert_eq!(
            z.dims(),
            input.x_bli.dims(),
            "fused scan: z must be [b, l, i]"
        );
    }
    let h0 = match (state, input.h0_bin) {
        (true, h0) => {
            h0.unwrap_or_else(|| Tensor::zeros([b, i, n], (&device, input.x_bli.dtype())))
        }
        (false, _) => input.x_bli.clone(),
    };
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
        state,
        softplus,
    );
    (
        Tensor::from_dispatch(y),
        state.then(|| Tensor::from_dispatch(h)),
    )
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::mamba::scan::selective_scan_naive;
    use crate::mamba::scan::tests::{device, random_input};
    use burn::tensor::Distribution;

    const TOL: f64 = 1e-4;

    /// The routes under test, each on its own device (wrapped in autodiff with `autodiff`):
    /// ndarray's host kernels, and with the `wgpu` or `cuda` feature the CubeCL kernels on the
    /// GPU of [`gpu_device`] (lavapipe in CI), always against the tensor-op scan on the same
    /// device.
    fn routes(autodiff: bool) -> Vec<Device> {
        #[allow(unused_mut)]
        let mut all = vec![device()];
        #[cfg(feature = "cube")]
        all.extend(gpu_device());
        all.into_iter()
            .map(|d| {
                println!("fused scan route on {d:?}");
                if autodiff { d.autodiff() } else { d }
            })
            .collect()
    }

    /// The CubeCL device the tests run on: CUDA's first GPU where `SGM_TEST_GPU=cuda` (in a
    /// build with the `cuda` feature; `scripts/gpu_check.sh` sets it), else [`wgpu_device`].
    #[cfg(feature = "cube")]
    pub(crate) fn gpu_device() -> Option<Device> {
        if std::env::var("SGM_TEST_GPU").as_deref() == Ok("cuda") {
            #[cfg(feature = "cuda")]
            return Some(Device::cuda(0));
            #[cfg(not(feature = "cuda"))]
            panic!("SGM_TEST_GPU=cuda in a build without the `cuda` feature");
        }
        #[cfg(feature = "wgpu")]
        return wgpu_device();
        #[cfg(not(feature = "wgpu"))]
        {
            println!("SKIPPED on the GPU: SGM_TEST_GPU is not `cuda` and wgpu is not built");
            None
        }
    }

    /// wgpu's adapter, or `None` (SKIPPED) where there is none, unless `SGM_REQUIRE_WGPU` is set
    /// (`.ci/run` sets it after installing lavapipe, so CI cannot skip).
    #[cfg(feature = "wgpu")]
    pub(crate) fn wgpu_device() -> Option<Device> {
        use burn::tensor::DeviceType;
        if Device::enumerate(DeviceType::Wgpu).into_vec().is_empty() {
            assert!(
                std::env::var_os("SGM_REQUIRE_WGPU").is_none(),
                "SGM_REQUIRE_WGPU is set but wgpu finds no adapter (Debian: apt-get install mesa-vulkan-drivers)"
            );
            println!("SKIPPED on wgpu: no adapter (Debian: apt-get install mesa-vulkan-drivers)");
            return None;
        }
        Some(Device::wgpu(DeviceKind::DefaultDevice))
    }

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
        for device in routes(false) {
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
    }

    /// `base` with every input (h₀ where given) a leaf that records its gradient.
    fn tracked(base: &ScanInput) -> ScanInput {
        ScanInput {
            x_bli: base.x_bli.clone().require_grad(),
            delta_bli: base.delta_bli.clone().require_grad(),
            a_in: base.a_in.clone().require_grad(),
            b_bln: base.b_bln.clone().require_grad(),
            c_bln: base.c_bln.clone().require_grad(),
            d_i: base.d_i.clone().require_grad(),
            h0_bin: base.h0_bin.clone().map(Tensor::require_grad),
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
        let input = tracked(base);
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
        for device in routes(true) {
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
        for device in routes(false) {
            for (b, l, i, n) in [(1, 1, 1, 1), (3, 7, 5, 3), (2, 17, 33, 16)] {
                let (input, z) = gated_case(b, l, i, n, &device);
                let fused = selective_scan_fused_gated(input.clone(), z.clone());
                let reference = gated_reference(input, z);
                let what = format!("[{b}, {l}, {i}] n {n}");
                close(fused.y_bli, reference.y_bli, &format!("gated y {what}"));
                close(fused.h_bin, reference.h_bin, &format!("gated h {what}"));
            }
        }
    }

    /// All eight gradients (x, raw Δ, A, B, C, D, h₀, z) of the gated op against the autodiff of
    /// softplus + tensor-op scan + SiLU gate.
    #[test]
    fn gated_gradients_equal_the_reference() {
        for device in routes(true) {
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
    }

    /// The stateless gated op (the mixer's plain forward: zero h₀, no last state): its values
    /// and the seven gradients (x, raw Δ, A, B, C, D, z) against the reference from zeros.
    #[test]
    fn stateless_gated_op_equals_the_reference_from_zeros() {
        for device in routes(true) {
            for (b, l, i, n) in [(1, 1, 2, 1), (2, 5, 3, 4), (3, 9, 17, 16)] {
                let (mut base, base_z) = gated_case(b, l, i, n, &device);
                base.h0_bin = None;
                let w_y = Tensor::<3>::random([b, l, i], Distribution::Normal(0.0, 1.0), &device);
                let run = |stateless: bool| {
                    let input = tracked(&base);
                    let z = base_z.clone().require_grad();
                    let leaves = input.clone();
                    let y = if stateless {
                        selective_scan_fused_gated_stateless(input, z.clone())
                    } else {
                        gated_reference(input, z.clone()).y_bli
                    };
                    let grads = (y.clone() * w_y.clone()).sum().backward();
                    let g3 = |t: &Tensor<3>| t.grad(&grads).expect("a gradient");
                    let all = vec![
                        y.inner(),
                        g3(&leaves.x_bli),
                        g3(&leaves.delta_bli),
                        leaves.a_in.grad(&grads).expect("∂A").unsqueeze::<3>(),
                        g3(&leaves.b_bln),
                        g3(&leaves.c_bln),
                        leaves.d_i.grad(&grads).expect("∂D").unsqueeze::<3>(),
                        g3(&z),
                    ];
                    all
                };
                for ((name, f), r) in ["y", "x", "raw delta", "a", "b", "c", "d", "z"]
                    .iter()
                    .zip(run(true))
                    .zip(run(false))
                {
                    close(f, r, &format!("stateless ∂{name} [{b}, {l}, {i}] n {n}"));
                }
            }
        }
    }

    /// Only `y` used (the model's case): the unused final state contributes nothing.
    #[test]
    fn gradients_with_the_final_state_unused() {
        for device in routes(true) {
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
