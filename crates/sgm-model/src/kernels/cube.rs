//! The fused selective scan on the CubeCL backend (wgpu, and any other CubeCL runtime compiled
//! in): the `Cube` route of [`SelectiveScanOps`], as two kernels (paper Eqs. 1-2):
//!
//! ```text
//! forward  (one thread per (batch row, channel); its n states in registers, t = 0 … l-1):
//!   δ_t = softplus(raw_t)                       (with `softplus`)
//!   h_t = exp(δ_t a) ⊙ h_{t-1} + δ_t x_t B_t     [n]
//!   y_t = ⟨C_t, h_t⟩ + D x_t,   out_t = y_t · SiLU(z_t)   (with `gate`)
//! backward (same threads): the forward again, keeping every h_t, then t = l-1 … 0:
//!   g += ∂y_t C_t                               (∂h_t, [n])
//!   ∂x_t = ∂y_t D + δ_t ⟨g, B_t⟩,   ∂δ_t = ⟨g, a ⊙ Ā_t ⊙ h_{t-1} + B_t x_t⟩
//!   ∂B_t += g δ_t x_t,  ∂C_t += ∂y_t h_t,  ∂A += g δ_t Ā_t h_{t-1},  g ← Ā_t ⊙ g
//! ```
//!
//! ∂B, ∂C (summed over channels) and ∂A, ∂D (summed over the batch) are written as per-thread
//! partials and reduced by Burn's `sum_dim`, so every thread writes only its own elements and
//! the result does not depend on the order threads run in. The backward keeps the states of
//! the whole sequence (`[b, i, l, n]`) rather than recomputing blocks as the host kernels do:
//! GPU memory is plentiful at this model's lengths (l ≤ 20) and the kernel stays one pass.
//!
//! The same contract as the host route ([`super::fused`]): without `state` h₀ is not read, the
//! second output is a one-element placeholder and `dh` is not read; without `gate` z is not
//! read. The Autodiff route is the generic one in [`super::fused`], so it records this
//! backward.
//!
//! Dimension legend: b batch, l length, i channels (d_inner), n state size.

use burn::backend::cubecl::dtype_to_storage_type;
use burn::backend::ops::FloatTensorOps;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Cube, TensorMetadata};
use burn::tensor::Shape;
use burn_cubecl::kernel::into_contiguous;
use burn_cubecl::ops::numeric::{empty_device_contiguous_dtype, zeros_client};
use burn_cubecl::tensor::CubeTensor;
use cubecl::prelude::*;

use super::fused::SelectiveScanOps;

#[cube]
fn sigmoid<F: Float>(v: F) -> F {
    F::new(1.0) / (F::new(1.0) + (-v).exp())
}

/// `softplus(v)` when `on`, else `v` (as Burn's: `v` itself above its threshold of 20).
#[cube]
fn step_size<F: Float>(v: F, #[comptime] on: bool) -> F {
    if on {
        if v > F::new(20.0) { v } else { v.exp().log1p() }
    } else {
        v
    }
}

/// ∂softplus(v)/∂v, as [`step_size`] (1 above the threshold, 1 without `on`).
#[cube]
fn step_size_grad<F: Float>(v: F, #[comptime] on: bool) -> F {
    if on {
        if v > F::new(20.0) {
            F::new(1.0)
        } else {
            sigmoid::<F>(v)
        }
    } else {
        F::new(1.0)
    }
}

/// The forward scan. Thread `p = bb·i + ch` runs channel `ch` of batch row `bb`.
#[cube(launch)]
#[allow(clippy::too_many_arguments)]
fn scan_forward_kernel<F: Float>(
    x: &Tensor<F>,      // [b, l, i]
    delta: &Tensor<F>,  // [b, l, i]
    a: &Tensor<F>,      // [i, n]
    bm: &Tensor<F>,     // [b, l, n]
    cm: &Tensor<F>,     // [b, l, n]
    d: &Tensor<F>,      // [i]
    h0: &Tensor<F>,     // [b, i, n] (read with `state`)
    z: &Tensor<F>,      // [b, l, i] (read with `gate`)
    y: &mut Tensor<F>,  // [b, l, i]
    hl: &mut Tensor<F>, // [b, i, n] (written with `state`)
    rows: u32,
    len: u32,
    channels: u32,
    #[comptime] n: usize,
    #[comptime] gate: bool,
    #[comptime] state: bool,
    #[comptime] softplus: bool,
    #[define(F)] _dtype: ElemType,
) {
    let p = ABSOLUTE_POS;
    let len = len as usize;
    let ch_count = channels as usize;
    if p >= rows as usize * ch_count {
        terminate!();
    }
    let bb = p / ch_count;
    let ch = p % ch_count;
    let mut h = Array::<F>::new(n);
    #[unroll]
    for s in 0..n {
        if state {
            h[s] = h0[p * n + s];
        } else {
            h[s] = F::new(0.0);
        }
    }
    let dv = d[ch];
    for t in 0..len {
        let idx = (bb * len + t) * ch_count + ch;
        let row = (bb * len + t) * n;
        let dt = step_size::<F>(delta[idx], softplus);
        let xt = x[idx];
        let mut acc = dv * xt;
        #[unroll]
        for s in 0..n {
            let hs = (dt * a[ch * n + s]).exp() * h[s] + dt * xt * bm[row + s];
            h[s] = hs;
            acc += cm[row + s] * hs;
        }
        if gate {
            let zt = z[idx];
            acc *= zt * sigmoid::<F>(zt);
        }
        y[idx] = acc;
    }
    if state {
        #[unroll]
        for s in 0..n {
            hl[p * n + s] = h[s];
        }
    }
}

/// The backward scan (see the module docs). Per-thread partials: `db`, `dc` `[b, l, i, n]`,
/// `da` `[b, i, n]`, `dd` `[b, i]`; `hs` `[b, i, l, n]` is scratch for the states.
#[cube(launch)]
#[allow(clippy::too_many_arguments)]
fn scan_backward_kernel<F: Float>(
    x: &Tensor<F>,
    delta: &Tensor<F>,
    a: &Tensor<F>,
    bm: &Tensor<F>,
    cm: &Tensor<F>,
    d: &Tensor<F>,
    h0: &Tensor<F>,
    z: &Tensor<F>,
    dy: &Tensor<F>,      // [b, l, i]
    dh: &Tensor<F>,      // [b, i, n] (read with `state`)
    hs: &mut Tensor<F>,  // [b, i, l, n]
    dx: &mut Tensor<F>,  // [b, l, i]
    ddt: &mut Tensor<F>, // [b, l, i]
    dz: &mut Tensor<F>,  // [b, l, i] (written with `gate`)
    db: &mut Tensor<F>,  // [b, l, i, n]
    dc: &mut Tensor<F>,  // [b, l, i, n]
    da: &mut Tensor<F>,  // [b, i, n]
    dd: &mut Tensor<F>,  // [b, i]
    dh0: &mut Tensor<F>, // [b, i, n] (written with `state`)
    rows: u32,
    len: u32,
    channels: u32,
    #[comptime] n: usize,
    #[comptime] gate: bool,
    #[comptime] state: bool,
    #[comptime] softplus: bool,
    #[define(F)] _dtype: ElemType,
) {
    let p = ABSOLUTE_POS;
    let len = len as usize;
    let ch_count = channels as usize;
    if p >= rows as usize * ch_count {
        terminate!();
    }
    let bb = p / ch_count;
    let ch = p % ch_count;
    let dv = d[ch];

    // The forward again, every state kept.
    let mut g = Array::<F>::new(n);
    #[unroll]
    for s in 0..n {
        if state {
            g[s] = h0[p * n + s];
        } else {
            g[s] = F::new(0.0);
        }
    }
    for t in 0..len {
        let idx = (bb * len + t) * ch_count + ch;
        let row = (bb * len + t) * n;
        let dt = step_size::<F>(delta[idx], softplus);
        let xt = x[idx];
        #[unroll]
        for s in 0..n {
            let h = (dt * a[ch * n + s]).exp() * g[s] + dt * xt * bm[row + s];
            g[s] = h;
            hs[(p * len + t) * n + s] = h;
        }
    }

    // Reverse time; g is ∂h_t.
    let mut ga = Array::<F>::new(n);
    #[unroll]
    for s in 0..n {
        ga[s] = F::new(0.0);
        if state {
            g[s] = dh[p * n + s];
        } else {
            g[s] = F::new(0.0);
        }
    }
    let mut gd = F::new(0.0);
    for k in 0..len {
        let t = len - 1 - k;
        let idx = (bb * len + t) * ch_count + ch;
        let row = (bb * len + t) * n;
        let raw = delta[idx];
        let dt = step_size::<F>(raw, softplus);
        let xt = x[idx];
        let mut gy = dy[idx];
        if gate {
            // out = y · SiLU(z): ∂y = ∂out · SiLU(z), ∂z = ∂out · y · SiLU'(z).
            let zt = z[idx];
            let sg = sigmoid::<F>(zt);
            let mut yt = dv * xt;
            #[unroll]
            for s in 0..n {
                yt += cm[row + s] * hs[(p * len + t) * n + s];
            }
            dz[idx] = gy * yt * sg * (F::new(1.0) + zt * (F::new(1.0) - sg));
            gy *= zt * sg;
        }
        gd += gy * xt;
        let mut gx = gy * dv;
        let mut gdt = F::new(0.0);
        let part = ((bb * len + t) * ch_count + ch) * n;
        #[unroll]
        for s in 0..n {
            let h = hs[(p * len + t) * n + s];
            let mut prev = F::new(0.0);
            if t > 0 {
                prev = hs[(p * len + t - 1) * n + s];
            } else {
                if state {
                    prev = h0[p * n + s];
                }
            }
            let an = a[ch * n + s];
            let bn = bm[row + s];
            let decay = (dt * an).exp();
            dc[part + s] = gy * h;
            let gs = g[s] + gy * cm[row + s];
            gx += gs * dt * bn;
            gdt += gs * (an * decay * prev + bn * xt);
            db[part + s] = gs * dt * xt;
            ga[s] += gs * dt * decay * prev;
            g[s] = gs * decay;
        }
        dx[idx] = gx;
        ddt[idx] = gdt * step_size_grad::<F>(raw, softplus);
    }
    #[unroll]
    for s in 0..n {
        da[p * n + s] = ga[s];
        if state {
            dh0[p * n + s] = g[s];
        }
    }
    dd[p] = gd;
}

/// A contiguous tensor like `like` (client, device, dtype) of `shape`: zeros, or uninitialised
/// memory for an output the kernel writes in full.
fn new_like(like: &CubeTensor, shape: impl Into<Shape>, zeros: bool) -> CubeTensor {
    let (client, device) = (like.client.clone(), like.device.clone());
    match zeros {
        true => zeros_client(client, device, shape.into(), like.dtype),
        false => empty_device_contiguous_dtype(client, device, shape.into(), like.dtype),
    }
}

/// A one-element zero tensor like `like`: the placeholder output (and the stand-in for
/// unwritten outputs) where a switch is off.
fn placeholder(like: &CubeTensor) -> CubeTensor {
    new_like(like, [1], true)
}

/// The launch geometry for `threads` threads, one per (batch row, channel).
fn geometry(client: &cubecl::client::Client, threads: usize) -> (CubeCount, CubeDim) {
    let dim = CubeDim::new(client, threads);
    let count = cubecl::calculate_cube_count_elemwise(client, threads, dim);
    (count, dim)
}

/// `[b, l, i, n]` of the inputs (contiguous by now).
fn dims(x: &CubeTensor, a: &CubeTensor) -> [usize; 4] {
    let [b, l, i] = x.shape().dims::<3>();
    [b, l, i, a.shape().dims::<2>()[1]]
}

/// `t` summed over `dim` and reshaped to `shape`.
fn sum_to(t: CubeTensor, dim: usize, shape: impl Into<Shape>) -> CubeTensor {
    Cube::float_reshape(Cube::float_sum_dim(t, dim), shape.into())
}

impl SelectiveScanOps for Cube {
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
        let [x, delta, a, b, c, d, h0, z] = [x, delta, a, b, c, d, h0, z].map(into_contiguous);
        let [rows, l, i, n] = dims(&x, &a);
        if rows * i == 0 || l == 0 {
            // Nothing to scan: y is empty or zero-length, the state passes through.
            let h_last = if state { h0 } else { placeholder(&x) };
            return (new_like(&x, [rows, l, i], true), h_last);
        }
        let y = new_like(&x, [rows, l, i], false);
        let h_last = if state {
            new_like(&x, [rows, i, n], false)
        } else {
            placeholder(&x)
        };
        let (count, dim) = geometry(&x.client, rows * i);
        let (client, dtype) = (x.client.clone(), dtype_to_storage_type(x.dtype));
        scan_forward_kernel::launch(
            &client,
            count,
            dim,
            x.into_tensor_arg(),
            delta.into_tensor_arg(),
            a.into_tensor_arg(),
            b.into_tensor_arg(),
            c.into_tensor_arg(),
            d.into_tensor_arg(),
            h0.into_tensor_arg(),
            z.into_tensor_arg(),
            y.clone().into_tensor_arg(),
            h_last.clone().into_tensor_arg(),
            rows as u32,
            l as u32,
            i as u32,
            n,
            gate,
            state,
            softplus,
            dtype,
        );
        (y, h_last)
    }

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
        let [x, delta, a, b, c, d, h0, z, dy, dh] =
            [x, delta, a, b, c, d, h0, z, dy, dh].map(into_contiguous);
        let [rows, l, i, n] = dims(&x, &a);
        // Nothing to scan: every gradient is zero but ∂h₀ = ∂h_last.
        let empty = rows * i == 0 || l == 0;
        let out = |shape: &[usize]| new_like(&x, shape.to_vec(), empty);
        let bli = [rows, l, i];
        let (dx, ddt) = (out(&bli), out(&bli));
        let dz = if gate { out(&bli) } else { placeholder(&x) };
        let (db, dc) = (out(&[rows, l, i, n]), out(&[rows, l, i, n]));
        let (da, dd) = (out(&[rows, i, n]), out(&[rows, i]));
        let dh0 = match (state, empty) {
            (true, true) => dh.clone(),
            (true, false) => out(&[rows, i, n]),
            (false, _) => placeholder(&x),
        };
        if !empty {
            let hs = new_like(&x, [rows * i * l * n], false);
            let (count, dim) = geometry(&x.client, rows * i);
            let (client, dtype) = (x.client.clone(), dtype_to_storage_type(x.dtype));
            scan_backward_kernel::launch(
                &client,
                count,
                dim,
                x.into_tensor_arg(),
                delta.into_tensor_arg(),
                a.into_tensor_arg(),
                b.into_tensor_arg(),
                c.into_tensor_arg(),
                d.into_tensor_arg(),
                h0.into_tensor_arg(),
                z.into_tensor_arg(),
                dy.into_tensor_arg(),
                dh.clone().into_tensor_arg(),
                hs.into_tensor_arg(),
                dx.clone().into_tensor_arg(),
                ddt.clone().into_tensor_arg(),
                dz.clone().into_tensor_arg(),
                db.clone().into_tensor_arg(),
                dc.clone().into_tensor_arg(),
                da.clone().into_tensor_arg(),
                dd.clone().into_tensor_arg(),
                dh0.clone().into_tensor_arg(),
                rows as u32,
                l as u32,
                i as u32,
                n,
                gate,
                state,
                softplus,
                dtype,
            );
        }
        let mut grads = vec![
            dx,
            ddt,
            sum_to(da, 0, [i, n]),
            sum_to(db, 2, [rows, l, n]),
            sum_to(dc, 2, [rows, l, n]),
            sum_to(dd, 0, [i]),
        ];
        if state {
            grads.push(dh0);
        }
        if gate {
            grads.push(dz);
        }
        grads
    }
}

#[cfg(test)]
mod tests {
    // The op's values and every gradient against the tensor-op scan, on wgpu, are the tests of
    // `crate::kernels::fused` (each runs on every route); here, the block that uses them.
    use crate::kernels::fused::tests::gpu_device;
    use crate::mamba::{MambaConfig, ScanKind, fused_scan_available, host_kernels_available};
    use burn::prelude::*;
    use burn::tensor::{Distribution, Tolerance};

    /// On the GPU the default block (`ScanKind::Fused`: the CubeCL scan with softplus and the gate,
    /// Burn's conv) gives the tensor-op scan's output, its gradients (input and every weight),
    /// and the same carried state and continuation.
    #[test]
    fn the_block_on_the_gpu_equals_the_tensor_op_scan() {
        let Some(device) = gpu_device() else { return };
        let device = device.autodiff();
        assert!(fused_scan_available(&device) && !host_kernels_available(&device));
        device.seed(5);
        let block = MambaConfig::new(12).with_d_conv(4).init(&device);
        let normal = Distribution::Normal(0.0, 1.0);
        let x = Tensor::<3>::random([3, 9, 12], normal, &device);
        let w = Tensor::<3>::random([3, 9, 12], normal, &device);
        let run = |scan: ScanKind| {
            let mut block = block.clone();
            block.scan = scan;
            let xg = x.clone().require_grad();
            let y = block.forward(xg.clone());
            let grads = (y.clone() * w.clone()).sum().backward();
            let g2 = |p: &burn::module::Param<Tensor<2>>| p.grad(&grads).expect("a gradient");
            let mut out = vec![
                y.inner().flatten::<1>(0, 2),
                xg.grad(&grads).expect("∂x").flatten::<1>(0, 2),
                g2(&block.in_proj.weight).flatten::<1>(0, 1),
                g2(&block.x_proj.weight).flatten::<1>(0, 1),
                g2(&block.dt_proj.weight).flatten::<1>(0, 1),
                g2(&block.out_proj.weight).flatten::<1>(0, 1),
                g2(&block.a_log).flatten::<1>(0, 1),
                block.d.grad(&grads).expect("∂D"),
                block
                    .conv1d
                    .weight
                    .grad(&grads)
                    .expect("∂conv")
                    .flatten::<1>(0, 2),
            ];
            // A carried state: the first 5 steps, then the last 4 from their state.
            let x = x.clone();
            let (head, state) = block.forward_with_state(x.clone().narrow(1, 0, 5), None);
            let (tail, last) = block.forward_with_state(x.narrow(1, 5, 4), Some(state));
            out.push(Tensor::cat(vec![head, tail], 1).flatten::<1>(0, 2));
            out.push(last.ssm_bin.flatten::<1>(0, 2));
            out
        };
        let names = [
            "y",
            "∂x",
            "∂in_proj",
            "∂x_proj",
            "∂dt_proj",
            "∂out_proj",
            "∂a_log",
            "∂d",
            "∂conv1d",
            "y with a carried state",
            "last state",
        ];
        let (fused, reference) = (run(ScanKind::Fused), run(ScanKind::Sequential));
        assert_eq!((fused.len(), reference.len()), (names.len(), names.len()));
        for ((name, f), r) in names.iter().zip(fused).zip(reference) {
            println!(
                "{name}: max |fused - tensor-op| {}",
                (f.clone() - r.clone()).abs().max().into_scalar::<f32>()
            );
            f.into_data()
                .assert_approx_eq::<f32>(&r.into_data(), Tolerance::rel_abs(1e-4, 1e-5));
        }
    }
}
