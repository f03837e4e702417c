//! The whole Mamba mixer (paper Eqs. 1-2) and Cycle Mamba's mixer with Eq. 10, as one
//! training op on the CPU backends: a host forward that keeps the activations its backward
//! needs, and a hand-written backward, registered with Burn's autodiff.
//!
//! ```text
//! forward (kept: x_in, z, u, dbc, Δ_raw, y, and Eq. 10's combination c)
//!   xz = x·W_in + b_in [b·l, 2i] ─ cycle order ─► x_in, z [b·s, i]
//!   u = SiLU(conv(x_in))   dbc = u·W_x [b·s, q+2n]   Δ_raw = dbc[:, :q]·W_dt + b_dt
//!   y = scan(u, softplus(Δ_raw), A, B, C, D) ⊙ SiLU(z)
//!   c = σ(θ)·y[l..2l] + (1 − σ(θ))·flip(y[0..l])   (Eq. 10; c = y without the cycle)
//!   out = c·W_out + b_out [b·l, d]
//! backward, given ∂out:
//!   ∂W_out = cᵀ·∂out   ∂b_out = Σ ∂out   ∂c = ∂out·W_outᵀ
//!   ∂y[l+t] = σ(θ)·∂c_t   ∂y[l−1−t] = (1 − σ(θ))·∂c_t   ∂θ = σ'(θ)·Σ ∂c ⊙ (y_fwd − y_bwd)
//!   (∂u, ∂Δ_raw, ∂A, ∂B, ∂C, ∂D, ∂z) = scan backward (recomputes its states)
//!   ∂W_dt = dtᵀ·∂Δ_raw   ∂b_dt = Σ ∂Δ_raw   ∂dbc = [∂Δ_raw·W_dtᵀ, ∂B, ∂C]
//!   ∂W_x = uᵀ·∂dbc   ∂u += ∂dbc·W_xᵀ   (∂x_in, ∂w_conv, ∂b_conv) = conv backward
//!   ∂xz = both cycle halves' (∂x_in, ∂z) summed per token
//!   ∂W_in = xᵀ·∂xz   ∂b_in = Σ ∂xz   ∂x = ∂xz·W_inᵀ   ∂A_log = ∂A ⊙ A
//! ```
//!
//! Burn's autodiff runs the same mixer as about twenty recorded ops, each with its own
//! allocation, broadcast or layout copy in the forward and one to three more in the
//! backward (the narrows of `in_proj`'s halves and of `x_proj`'s three parts, the flips and
//! concatenation of the cycle, Eq. 10's broadcasts, and every matmul's transposes). Here each
//! stage is one pass over host slices: the products through the `gemm` crate with the
//! transposes as strides ([`super::gemm`]), the conv and scan through their host kernels,
//! every stage parallel over rows or output rows, and the sums over tokens in one fixed order
//! (so a run does not depend on the thread count). As in `mamba_ssm`'s `mamba_inner_fn`, the
//! scan's states are recomputed in the backward rather than stored (the scan kernel does so
//! per row), the conv's pre-activations are recomputed from its input, and the activations
//! listed above are kept: about 6 floats per channel per scanned token.
//!
//! The tensor-op route stays behind [`MambaConfig::fused_mixer`](crate::mamba::MambaConfig) = false,
//! and the tests hold this op's values and every gradient to it and to finite differences.
//!
//! Dimension legend: b batch rows, l length, s scanned length (l, or 2l for the cycle),
//! d model, i inner, n state, q dt rank, k conv width, p = q + 2n.

// NdArray, the CI backend, is deprecated in Burn 0.22 (the route names it).
#![allow(deprecated)]

use std::sync::Arc;

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend, TensorMetadata};
use rayon::prelude::*;

use super::conv::{ConvDims, ConvSlices, conv_silu_backward, conv_silu_forward};
use super::fused::{HostWriter, read_f32};
use super::gemm::{Mat, add_column_sums, gemm_par};
use super::host_mixer::{
    HostMixer, HostMixerOps, MIXER_INPUTS, MixerDims, MixerInputs, Sequence, combine_cycle,
    split_bc,
};
use super::kernel::{ScanDims, ScanSlices, scan_backward, scan_forward};

/// What the training forward keeps for its backward, in the scanned sequence's order.
#[derive(Debug, Clone)]
pub struct MixerActivations {
    /// The conv's input `[b, s, i]`.
    x_in: Vec<f32>,
    /// The gate `[b, s, i]`.
    z: Vec<f32>,
    /// The conv + SiLU output `[b, s, i]`.
    u: Vec<f32>,
    /// `x_proj`'s output `[b, s, p]` (Δ's rank-q input, B, C).
    dbc: Vec<f32>,
    /// B and C `[b, s, n]` each (the scan's contiguous copies).
    bs: Vec<f32>,
    cs: Vec<f32>,
    /// `dt_proj`'s output `[b, s, i]`.
    delta_raw: Vec<f32>,
    /// The gated scan output `[b, s, i]`.
    y: Vec<f32>,
    /// Eq. 10's combination `[b, l, i]` (the cycle only; otherwise `y` is out_proj's input).
    combined: Option<Vec<f32>>,
}

/// Gradients of every input of [`HostMixer::forward_train`], laid out as its parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct MixerGrads {
    /// ∂x `[b, l, d]`.
    pub x: Vec<f32>,
    /// ∂`in_proj.weight` `[d, 2i]`.
    pub in_w: Vec<f32>,
    /// ∂`in_proj.bias` `[2i]` (empty without one).
    pub in_b: Vec<f32>,
    /// ∂`conv1d.weight` `[i, k]`.
    pub conv_w: Vec<f32>,
    /// ∂`conv1d.bias` `[i]`.
    pub conv_b: Vec<f32>,
    /// ∂`x_proj.weight` `[i, p]`.
    pub x_w: Vec<f32>,
    /// ∂`dt_proj.weight` `[q, i]`.
    pub dt_w: Vec<f32>,
    /// ∂`dt_proj.bias` `[i]`.
    pub dt_b: Vec<f32>,
    /// ∂A `[i, n]` (of A itself; ∂A_log = ∂A ⊙ A).
    pub a: Vec<f32>,
    /// ∂D `[i]`.
    pub d: Vec<f32>,
    /// ∂`out_proj.weight` `[i, d]`.
    pub out_w: Vec<f32>,
    /// ∂`out_proj.bias` `[d]` (empty without one).
    pub out_b: Vec<f32>,
    /// ∂ of Eq. 10's forward weight σ(θ) (0 without the cycle).
    pub weight_fwd: f32,
}

impl HostMixer<'_> {
    /// The mixer over `b` sequences of `l` tokens, as [`forward`](HostMixer::forward), also
    /// returning the activations [`backward`](Self::backward) reads.
    ///
    /// # Shapes
    /// - `x`: `[b, l, d]` row-major
    /// - output: `[b, l, d]` row-major
    ///
    /// # Panics
    /// When `x` or a parameter does not have its size.
    pub fn forward_train(
        &self,
        x: &[f32],
        b: usize,
        l: usize,
        sequence: Sequence,
    ) -> (Vec<f32>, MixerActivations) {
        self.check();
        let MixerDims { d, i, n, q, k } = self.dims;
        assert_eq!(
            x.len(),
            b * l * d,
            "training mixer: x must be [{b}, {l}, {d}]"
        );
        let s = sequence.len(l);
        let p = q + 2 * n;
        let (tl, ts) = (b * l, b * s);

        let mut xz = vec![0.0; tl * 2 * i];
        let x_mat = Mat::new(x, tl, d);
        gemm_par(
            &mut xz,
            2 * i,
            x_mat,
            Mat::new(self.in_w, d, 2 * i),
            self.in_b,
            false,
        );
        let (mut x_in, mut z) = (vec![0.0; ts * i], vec![0.0; ts * i]);
        if l > 0 {
            x_in.par_chunks_mut(s * i)
                .zip(z.par_chunks_mut(s * i))
                .zip(xz.par_chunks(l * 2 * i))
                .for_each(|((x_in, z), xz)| sequence.scan_order(xz, l, i, x_in, z));
        }
        drop(xz);

        let history = vec![0.0; b * (k - 1) * i];
        let conv = ConvDims { b, l: s, i, k };
        let u = conv_silu_forward(conv, self.conv_slices(&x_in, &history));
        let mut dbc = vec![0.0; ts * p];
        gemm_par(
            &mut dbc,
            p,
            Mat::new(&u, ts, i),
            Mat::new(self.x_w, i, p),
            None,
            false,
        );
        let mut delta_raw = vec![0.0; ts * i];
        let dt = Mat::strided(&dbc, ts, q, p);
        gemm_par(
            &mut delta_raw,
            i,
            dt,
            Mat::new(self.dt_w, q, i),
            Some(self.dt_b),
            false,
        );
        let (mut bs, mut cs) = (vec![0.0; ts * n], vec![0.0; ts * n]);
        split_bc(&dbc, q, n, &mut bs, &mut cs);

        let mut y = vec![0.0; ts * i];
        let scan = ScanDims { b, l: s, i, n };
        scan_forward(
            scan,
            self.scan_slices(&u, &delta_raw, &bs, &cs, &z),
            &mut y,
            None,
        );

        let combined = match sequence {
            Sequence::Plain => None,
            Sequence::Cycle { weight_fwd } => {
                let mut c = vec![0.0; tl * i];
                if l > 0 {
                    c.par_chunks_mut(l * i)
                        .zip(y.par_chunks(s * i))
                        .for_each(|(c, y)| combine_cycle(y, 1, l, i, weight_fwd, c));
                }
                Some(c)
            }
        };
        let mut out = vec![0.0; tl * d];
        let c_mat = Mat::new(combined.as_deref().unwrap_or(&y), tl, i);
        gemm_par(
            &mut out,
            d,
            c_mat,
            Mat::new(self.out_w, i, d),
            self.out_b,
            false,
        );
        let act = MixerActivations {
            x_in,
            z,
            u,
            dbc,
            bs,
            cs,
            delta_raw,
            y,
            combined,
        };
        (out, act)
    }

    /// Gradients of every input of [`forward_train`](Self::forward_train) given `dout`, the
    /// gradient of its output, and the activations it returned.
    ///
    /// # Shapes
    /// - `x`, `dout`: `[b, l, d]` row-major
    ///
    /// # Panics
    /// When a size does not match the forward's.
    pub fn backward(
        &self,
        x: &[f32],
        b: usize,
        l: usize,
        sequence: Sequence,
        act: &MixerActivations,
        dout: &[f32],
    ) -> MixerGrads {
        self.check();
        let MixerDims { d, i, n, q, k } = self.dims;
        let s = sequence.len(l);
        let p = q + 2 * n;
        let (tl, ts) = (b * l, b * s);
        assert_eq!(x.len(), tl * d, "training mixer: x must be [{b}, {l}, {d}]");
        assert_eq!(
            dout.len(),
            tl * d,
            "training mixer: dout must be [{b}, {l}, {d}]"
        );
        assert_eq!(
            act.y.len(),
            ts * i,
            "training mixer: activations of another size"
        );

        // out_proj.
        let bias_grad = |cols: usize, values: &[f32], has: bool| match has {
            true => {
                let mut g = vec![0.0; cols];
                add_column_sums(&mut g, values, cols);
                g
            }
            false => Vec::new(),
        };
        let out_b = bias_grad(d, dout, self.out_b.is_some());
        let c_mat = Mat::new(act.combined.as_deref().unwrap_or(&act.y), tl, i);
        let dout_mat = Mat::new(dout, tl, d);
        let mut out_w = vec![0.0; i * d];
        gemm_par(&mut out_w, d, c_mat.t(), dout_mat, None, false);
        let mut dc = vec![0.0; tl * i];
        gemm_par(
            &mut dc,
            i,
            dout_mat,
            Mat::new(self.out_w, i, d).t(),
            None,
            false,
        );

        // Eq. 10.
        let (dy, weight_fwd) = match sequence {
            Sequence::Plain => (dc, 0.0),
            Sequence::Cycle { weight_fwd } => uncombine_cycle(&dc, &act.y, b, l, i, weight_fwd),
        };

        // The scan, softplus and gate.
        let scan = ScanDims { b, l: s, i, n };
        let slices = self.scan_slices(&act.u, &act.delta_raw, &act.bs, &act.cs, &act.z);
        let sg = scan_backward(scan, slices, &dy, None);
        drop(dy);

        // dt_proj and x_proj.
        let mut dt_b = vec![0.0; i];
        add_column_sums(&mut dt_b, &sg.delta, i);
        let ddelta = Mat::new(&sg.delta, ts, i);
        let mut dt_w = vec![0.0; q * i];
        gemm_par(
            &mut dt_w,
            i,
            Mat::strided(&act.dbc, ts, q, p).t(),
            ddelta,
            None,
            false,
        );
        let mut ddbc = vec![0.0; ts * p];
        gemm_par(
            &mut ddbc,
            p,
            ddelta,
            Mat::new(self.dt_w, q, i).t(),
            None,
            false,
        );
        ddbc.par_chunks_mut(p)
            .zip(sg.b.par_chunks(n))
            .zip(sg.c.par_chunks(n))
            .for_each(|((row, db), dc)| {
                row[q..q + n].copy_from_slice(db);
                row[q + n..].copy_from_slice(dc);
            });
        let ddbc_mat = Mat::new(&ddbc, ts, p);
        let mut x_w = vec![0.0; i * p];
        gemm_par(
            &mut x_w,
            p,
            Mat::new(&act.u, ts, i).t(),
            ddbc_mat,
            None,
            false,
        );
        let mut du = sg.x;
        gemm_par(
            &mut du,
            i,
            ddbc_mat,
            Mat::new(self.x_w, i, p).t(),
            None,
            true,
        );
        drop(ddbc);

        // The conv + SiLU.
        let history = vec![0.0; b * (k - 1) * i];
        let conv = ConvDims { b, l: s, i, k };
        let cg = conv_silu_backward(conv, self.conv_slices(&act.x_in, &history), &du);
        drop(du);

        // Back from the scanned order to the tokens: both halves of the cycle.
        let mut dxz = vec![0.0; tl * 2 * i];
        if l > 0 {
            dxz.par_chunks_mut(l * 2 * i)
                .zip(cg.x.par_chunks(s * i))
                .zip(sg.z.par_chunks(s * i))
                .for_each(|((dxz, dx_in), dz)| {
                    for t in 0..s {
                        let to = sequence.token(l, t) * 2 * i;
                        let (dx_t, dz_t) = (&dx_in[t * i..][..i], &dz[t * i..][..i]);
                        let (left, right) = dxz[to..to + 2 * i].split_at_mut(i);
                        left.iter_mut().zip(dx_t).for_each(|(a, v)| *a += v);
                        right.iter_mut().zip(dz_t).for_each(|(a, v)| *a += v);
                    }
                });
        }

        // in_proj.
        let in_b = bias_grad(2 * i, &dxz, self.in_b.is_some());
        let dxz_mat = Mat::new(&dxz, tl, 2 * i);
        let mut in_w = vec![0.0; d * 2 * i];
        gemm_par(
            &mut in_w,
            2 * i,
            Mat::new(x, tl, d).t(),
            dxz_mat,
            None,
            false,
        );
        let mut dx = vec![0.0; tl * d];
        gemm_par(
            &mut dx,
            d,
            dxz_mat,
            Mat::new(self.in_w, d, 2 * i).t(),
            None,
            false,
        );

        MixerGrads {
            x: dx,
            in_w,
            in_b,
            conv_w: cg.w,
            conv_b: cg.bias,
            x_w,
            dt_w,
            dt_b,
            a: sg.a,
            d: sg.d,
            out_w,
            out_b,
            weight_fwd,
        }
    }

    /// The conv's slices over `x_in` `[b, s, i]` from zeros.
    fn conv_slices<'s>(&'s self, x_in: &'s [f32], history: &'s [f32]) -> ConvSlices<'s> {
        ConvSlices {
            x: x_in,
            w: self.conv_w,
            bias: self.conv_b,
            history,
        }
    }

    /// The gated, softplus scan's slices from the zero state.
    fn scan_slices<'s>(
        &'s self,
        u: &'s [f32],
        delta_raw: &'s [f32],
        bs: &'s [f32],
        cs: &'s [f32],
        z: &'s [f32],
    ) -> ScanSlices<'s> {
        ScanSlices {
            x: u,
            delta: delta_raw,
            a: self.a,
            b: bs,
            c: cs,
            d: self.d_skip,
            h0: None,
            z: Some(z),
            softplus: true,
        }
    }
}

/// Eq. 10's backward: ∂y `[b, 2l, i]` from ∂c `[b, l, i]` and ∂ of the forward weight g, the
/// rows' partial sums added in row order.
fn uncombine_cycle(dc: &[f32], y: &[f32], b: usize, l: usize, i: usize, g: f32) -> (Vec<f32>, f32) {
    let s = 2 * l;
    let mut dy = vec![0.0; b * s * i];
    if l == 0 {
        return (dy, 0.0);
    }
    let partials: Vec<f32> = dy
        .par_chunks_mut(s * i)
        .zip(dc.par_chunks(l * i))
        .zip(y.par_chunks(s * i))
        .map(|((dy, dc), y)| {
            let mut dg = 0.0;
            for t in 0..l {
                let (fwd, bwd) = ((l + t) * i, (l - 1 - t) * i);
                for c in 0..i {
                    let dc = dc[t * i + c];
                    dy[fwd + c] = g * dc;
                    dy[bwd + c] = (1.0 - g) * dc;
                    dg += dc * (y[fwd + c] - y[bwd + c]);
                }
            }
            dg
        })
        .collect();
    (dy, partials.iter().sum())
}

/// The training op's backward node over the host mixer's [`MIXER_INPUTS`] inputs.
#[derive(Debug)]
struct MixerBackward;

/// The node's state: the inputs, the kept activations, and the switches (projection biases,
/// cycle).
type MixerState<B> = (Vec<FloatTensor<B>>, Arc<MixerActivations>, bool, bool);

impl<B: Backend> Backward<B, MIXER_INPUTS> for MixerBackward {
    type State = MixerState<B>;

    fn backward(
        self,
        ops: Ops<Self::State, MIXER_INPUTS>,
        grads: &mut Gradients,
        _: &mut Checkpointer,
    ) {
        let (inputs, act, proj_bias, cycle) = ops.state;
        let inputs: [FloatTensor<B>; MIXER_INPUTS] = inputs
            .try_into()
            .unwrap_or_else(|_| panic!("training mixer: {MIXER_INPUTS} inputs"));
        let dout = read_f32::<B>(grads.consume::<B>(&ops.node));
        let host = MixerInputs::read::<B>(&inputs, proj_bias, cycle);
        let mixer = host.mixer();
        let g = mixer.backward(&host.x, host.b, host.l, host.sequence, &act, &dout);
        let d_a_log: Vec<f32> = g.a.iter().zip(mixer.a).map(|(g, a)| g * a).collect();
        let d_theta = match host.sequence {
            Sequence::Cycle { weight_fwd: w } => vec![g.weight_fwd * w * (1.0 - w)],
            Sequence::Plain => Vec::new(),
        };
        drop(host);
        let values = [
            g.x, g.in_w, g.in_b, g.conv_w, g.conv_b, g.x_w, g.dt_w, g.dt_b, d_a_log, g.d, g.out_w,
            g.out_b, d_theta,
        ];
        let out = HostWriter::<B>::like(&inputs[0]);
        for ((parent, values), input) in ops.parents.into_iter().zip(values).zip(&inputs) {
            if let Some(node) = parent {
                let shape = input.shape();
                assert_eq!(
                    values.len(),
                    shape.num_elements(),
                    "training mixer: a gradient for an input it does not differentiate \
                     (a projection bias without `proj_bias`, or θ without the cycle)"
                );
                grads.register::<B>(node.id, out.write(values, shape));
            }
        }
    }
}

impl<B: Backend + HostMixerOps, C: CheckpointStrategy> HostMixerOps for Autodiff<B, C> {
    fn host_mixer_forward(
        x: FloatTensor<Self>,
        in_w: FloatTensor<Self>,
        in_b: FloatTensor<Self>,
        conv_w: FloatTensor<Self>,
        conv_b: FloatTensor<Self>,
        x_w: FloatTensor<Self>,
        dt_w: FloatTensor<Self>,
        dt_b: FloatTensor<Self>,
        a_log: FloatTensor<Self>,
        d: FloatTensor<Self>,
        out_w: FloatTensor<Self>,
        out_b: FloatTensor<Self>,
        theta: FloatTensor<Self>,
        proj_bias: bool,
        cycle: bool,
    ) -> FloatTensor<Self> {
        let inputs = [
            x, in_w, in_b, conv_w, conv_b, x_w, dt_w, dt_b, a_log, d, out_w, out_b, theta,
        ];
        let nodes = inputs.each_ref().map(|t| t.node());
        let prims = inputs.map(|t| t.into_primitive());
        match MixerBackward.prepare::<C>(nodes).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let host = MixerInputs::read::<B>(&prims, proj_bias, cycle);
                let (y, act) = host
                    .mixer()
                    .forward_train(&host.x, host.b, host.l, host.sequence);
                let shape = [host.b, host.l, host.dims.d];
                drop(host);
                let y = HostWriter::<B>::like(&prims[0]).write(y, shape);
                prep.finish((prims.to_vec(), Arc::new(act), proj_bias, cycle), y)
            }
            OpsKind::UnTracked(prep) => {
                let [
                    x,
                    in_w,
                    in_b,
                    conv_w,
                    conv_b,
                    x_w,
                    dt_w,
                    dt_b,
                    a_log,
                    d,
                    out_w,
                    out_b,
                    theta,
                ] = prims;
                prep.finish(B::host_mixer_forward(
                    x, in_w, in_b, conv_w, conv_b, x_w, dt_w, dt_b, a_log, d, out_w, out_b, theta,
                    proj_bias, cycle,
                ))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mamba::scan::tests::device;
    use crate::mamba::{MambaBlock, MambaConfig};
    use burn::prelude::*;
    use burn::tensor::{Distribution, Tolerance};

    fn values(len: usize, seed: u32, scale: f32) -> Vec<f32> {
        (0..len)
            .map(|x| {
                let h = (x as u32 ^ seed).wrapping_mul(2_654_435_761) >> 8;
                scale * ((h % 2001) as f32 / 1000.0 - 1.0)
            })
            .collect()
    }

    /// A mixer's parameters as owned vectors, in [`HostMixer`]'s field order (in_w, in_b,
    /// conv_w, conv_b, x_w, dt_w, dt_b, A, D, out_w, out_b).
    struct Owned {
        dims: MixerDims,
        p: [Vec<f32>; 11],
        bias: bool,
    }

    impl Owned {
        fn new(dims: MixerDims, bias: bool) -> Self {
            let MixerDims { d, i, n, q, k } = dims;
            let mut a = values(i * n, 8, 1.0);
            a.iter_mut().for_each(|v| *v = -0.3 - 1.5 * (*v + 1.0));
            let mut dt_b = values(i, 7, 1.0);
            dt_b.iter_mut().for_each(|v| *v -= 1.5);
            Self {
                dims,
                p: [
                    values(d * 2 * i, 1, 0.5),
                    values(2 * i, 2, 0.3),
                    values(i * k, 3, 0.5),
                    values(i, 4, 0.3),
                    values(i * (q + 2 * n), 5, 0.5),
                    values(q * i, 6, 0.5),
                    dt_b,
                    a,
                    values(i, 9, 1.0),
                    values(i * d, 10, 0.5),
                    values(d, 11, 0.3),
                ],
                bias,
            }
        }

        fn mixer(&self) -> HostMixer<'_> {
            let p = &self.p;
            HostMixer {
                dims: self.dims,
                in_w: &p[0],
                in_b: self.bias.then_some(&p[1][..]),
                conv_w: &p[2],
                conv_b: &p[3],
                x_w: &p[4],
                dt_w: &p[5],
                dt_b: &p[6],
                a: &p[7],
                d_skip: &p[8],
                out_w: &p[9],
                out_b: self.bias.then_some(&p[10][..]),
            }
        }
    }

    const DIMS: MixerDims = MixerDims {
        d: 4,
        i: 6,
        n: 3,
        q: 2,
        k: 3,
    };

    /// The training forward returns the inference pass's values, plain and cycle.
    #[test]
    fn the_training_forward_equals_the_inference_pass() {
        for (bias, b, l) in [(false, 3, 5), (true, 70, 4), (true, 1, 1)] {
            let own = Owned::new(DIMS, bias);
            let x = values(b * l * DIMS.d, 12, 1.0);
            for sequence in [Sequence::Plain, Sequence::Cycle { weight_fwd: 0.7 }] {
                let want = own.mixer().forward(&x, b, l, sequence);
                let (got, _) = own.mixer().forward_train(&x, b, l, sequence);
                for (k, (g, w)) in got.iter().zip(&want).enumerate() {
                    assert!(
                        (g - w).abs() <= 1e-5 * (1.0 + w.abs()),
                        "{sequence:?} [{k}]"
                    );
                }
            }
        }
    }

    /// Every gradient of the host backward against central differences of the host forward
    /// (L = Σ w ⊙ out), for every element of every input, plain and cycle, with and without
    /// the projections' biases.
    #[test]
    fn the_backward_matches_finite_differences() {
        let (b, l) = (2, 3);
        for (bias, sequence) in [
            (true, Sequence::Plain),
            (false, Sequence::Cycle { weight_fwd: 0.65 }),
            (true, Sequence::Cycle { weight_fwd: 0.3 }),
        ] {
            let mut own = Owned::new(DIMS, bias);
            let mut x = values(b * l * DIMS.d, 12, 1.0);
            let w = values(b * l * DIMS.d, 13, 1.0);
            let loss = |own: &Owned, x: &[f32], seq: Sequence| -> f64 {
                let (out, _) = own.mixer().forward_train(x, b, l, seq);
                out.iter().zip(&w).map(|(o, w)| (o * w) as f64).sum()
            };
            let (_, act) = own.mixer().forward_train(&x, b, l, sequence);
            let g = own.mixer().backward(&x, b, l, sequence, &act, &w);
            let check = |name: &str, k: usize, analytic: f32, up: f64, down: f64, eps: f32| {
                let numeric = (up - down) / (2.0 * eps as f64);
                assert!(
                    (analytic as f64 - numeric).abs() <= 5e-3 * (1.0 + numeric.abs()),
                    "{sequence:?} ∂{name}[{k}]: {analytic} vs {numeric}"
                );
            };
            let eps = 1e-2f32;
            for k in 0..x.len() {
                let base = x[k];
                x[k] = base + eps;
                let up = loss(&own, &x, sequence);
                x[k] = base - eps;
                let down = loss(&own, &x, sequence);
                x[k] = base;
                check("x", k, g.x[k], up, down, eps);
            }
            let names = [
                "in_w", "in_b", "conv_w", "conv_b", "x_w", "dt_w", "dt_b", "a", "d", "out_w",
                "out_b",
            ];
            let analytic = [
                &g.in_w, &g.in_b, &g.conv_w, &g.conv_b, &g.x_w, &g.dt_w, &g.dt_b, &g.a, &g.d,
                &g.out_w, &g.out_b,
            ];
            for (field, (name, grad)) in names.iter().zip(analytic).enumerate() {
                if !bias && (*name == "in_b" || *name == "out_b") {
                    assert!(grad.is_empty(), "∂{name} without a bias");
                    continue;
                }
                assert_eq!(grad.len(), own.p[field].len(), "∂{name} length");
                for (k, &analytic) in grad.iter().enumerate() {
                    let base = own.p[field][k];
                    own.p[field][k] = base + eps;
                    let up = loss(&own, &x, sequence);
                    own.p[field][k] = base - eps;
                    let down = loss(&own, &x, sequence);
                    own.p[field][k] = base;
                    check(name, k, analytic, up, down, eps);
                }
            }
            match sequence {
                Sequence::Cycle { weight_fwd } => {
                    let at = |g: f32| loss(&own, &x, Sequence::Cycle { weight_fwd: g });
                    let (up, down) = (at(weight_fwd + eps), at(weight_fwd - eps));
                    check("σ(θ)", 0, g.weight_fwd, up, down, eps);
                }
                Sequence::Plain => assert_eq!(g.weight_fwd, 0.0),
            }
        }
    }

    /// Every gradient a block's parameter receives (in_proj's and out_proj's biases where it
    /// has them), by name.
    fn parameter_grads(
        block: &MambaBlock,
        grads: &burn::tensor::Gradients,
    ) -> Vec<(&'static str, TensorData)> {
        let mut out = vec![
            (
                "in_proj.weight",
                block.in_proj.weight.grad(grads).map(|g| g.into_data()),
            ),
            (
                "conv1d.weight",
                block.conv1d.weight.grad(grads).map(|g| g.into_data()),
            ),
            (
                "x_proj.weight",
                block.x_proj.weight.grad(grads).map(|g| g.into_data()),
            ),
            (
                "dt_proj.weight",
                block.dt_proj.weight.grad(grads).map(|g| g.into_data()),
            ),
            ("a_log", block.a_log.grad(grads).map(|g| g.into_data())),
            ("d", block.d.grad(grads).map(|g| g.into_data())),
            (
                "out_proj.weight",
                block.out_proj.weight.grad(grads).map(|g| g.into_data()),
            ),
        ];
        let biases = [
            ("in_proj.bias", &block.in_proj.bias),
            ("conv1d.bias", &block.conv1d.bias),
            ("dt_proj.bias", &block.dt_proj.bias),
            ("out_proj.bias", &block.out_proj.bias),
        ];
        for (name, bias) in biases {
            if let Some(p) = bias {
                out.push((name, p.grad(grads).map(|g| g.into_data())));
            }
        }
        out.into_iter()
            .map(|(name, g)| (name, g.unwrap_or_else(|| panic!("{name}: no gradient"))))
            .collect()
    }

    /// Under autodiff the block's forward and cycle take the training op with `fused_mixer`
    /// and Burn's ops without it; the values, ∂x, ∂θ and every parameter's gradient agree to
    /// 1e-5 on ndarray and (where built) flex.
    #[test]
    fn the_training_op_equals_the_tensor_route_with_every_gradient() {
        #[allow(unused_mut)]
        let mut devices = vec![device()];
        #[cfg(feature = "flex")]
        devices.push(Device::flex());
        for device in devices {
            let ad = device.clone().autodiff();
            for (bias, conv_bias, b, l, cycle) in [
                (false, true, 5, 7, true),
                (false, true, 3, 6, false),
                (true, false, 2, 3, true),
                (true, true, 40, 9, false),
                (false, true, 70, 4, true),
            ] {
                ad.seed(5);
                let cfg = MambaConfig::new(16)
                    .with_d_state(4)
                    .with_bias(bias)
                    .with_conv_bias(conv_bias);
                let fused = cfg.init(&ad);
                let mut reference = fused.clone();
                reference.fused_mixer = false;
                let x = Tensor::<3>::random([b, l, 16], Distribution::Normal(0.0, 1.0), &ad);
                let w = Tensor::<3>::random([b, l, 16], Distribution::Normal(0.0, 1.0), &ad);
                assert!(fused.host_route(&x) && !reference.host_route(&x));
                let run = |block: &MambaBlock| {
                    let x = x.clone().require_grad();
                    let theta = Tensor::<1>::from_floats([0.3], &ad).require_grad();
                    let y = match cycle {
                        true => block.forward_cycle(x.clone(), theta.clone()),
                        false => block.forward(x.clone()),
                    };
                    let grads = (y.clone() * w.clone()).sum().backward();
                    let mut all = vec![
                        ("y", y.inner().into_data()),
                        ("x", x.grad(&grads).expect("∂x").into_data()),
                    ];
                    if cycle {
                        all.push(("θ", theta.grad(&grads).expect("∂θ").into_data()));
                    }
                    all.extend(parameter_grads(block, &grads));
                    all
                };
                let (got, want) = (run(&fused), run(&reference));
                assert_eq!(got.len(), want.len());
                for ((name, g), (_, w)) in got.into_iter().zip(want) {
                    println!("{device:?} bias {bias} cycle {cycle}: {name}");
                    g.assert_approx_eq::<f32>(&w, Tolerance::rel_abs(1e-5, 1e-5));
                }
            }
        }
    }
}
