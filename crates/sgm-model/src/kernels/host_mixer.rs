//! The whole Mamba mixer (paper Eqs. 1-2) and Cycle Mamba's mixer with Eq. 10's combination,
//! as one host pass for inference on the CPU backends.
//!
//! ```text
//! per block of batch rows, on one core, every intermediate in that core's cache:
//! x [r,l,d] ─ in_proj (GEMM) ─► (x_in, z) [r,l,i]×2 ─ cycle order ─► [r,s,i]×2
//! x_in ─ causal conv + SiLU ─► u ─ x_proj (GEMM) ─► (dt [r,s,q], B, C [r,s,n])
//! Δ_raw = dt_proj(dt) (GEMM) [r,s,i];  y = scan(u, softplus(Δ_raw), A, B, C, D) ⊙ SiLU(z)
//! cycle: y ← σ(θ)·y[l..2l] + (1 − σ(θ))·flip(y[0..l])  (Eq. 10)   [r,l,i]
//! out = out_proj(y) (GEMM) [r,l,d]
//! ```
//!
//! The tensor route ([`MambaBlock`](crate::mamba::MambaBlock) on any backend, and the only one that
//! records gradients) runs the same stages as a dozen Burn ops, each a pass over memory with
//! its own allocation, layout copy or broadcast, and its matmuls through the backend's GEMM at
//! the `[b·l, ·]` shapes. Here the same arithmetic runs block by block: the rows are split into
//! one block per core or more, each block runs its four projections through the `gemm` crate
//! (single-threaded, on shapes of 64-512 rows where it is near its peak; measured against
//! `matrixmultiply` in docs/results/performance.md) and its conv and scan through the fused
//! scan's host kernels ([`conv_silu_forward`], [`scan_forward`]), so that the activations stay
//! in the core's cache between stages. The cycle order is built from the l in-projected tokens
//! (in_proj runs once per token, as in [`MambaBlock::forward_cycle`](crate::mamba::MambaBlock)).
//!
//! The result equals the tensor route's up to the GEMMs' summation order (≈ 1e-6 relative;
//! the tests hold it to 1e-5). No autodiff: the block takes this route only on a plain
//! (non-autodiff) NdArray or Flex device, in f32, from the zero state.
//!
//! Dimension legend: b batch rows, r rows of one block, l length, s scanned length (l, or 2l
//! for the cycle), d model, i inner, n state, q dt rank, k conv width.

// NdArray, the CI backend, is deprecated in Burn 0.22 (the route names it).
#![allow(deprecated)]

use std::borrow::Cow;

use burn::backend::tensor::FloatTensor;
use burn::backend::{Backend, TensorMetadata, backend_extension};
use rayon::prelude::*;

use super::conv::{ConvDims, ConvSlices, conv_silu_forward_into};
use super::fused::{HostWriter, host_slice};
use super::gemm::gemm_rows;
use super::kernel::{ScanDims, ScanSlices, scan_forward};

/// Sizes of one mixer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MixerDims {
    /// Model width d.
    pub d: usize,
    /// Inner width i.
    pub i: usize,
    /// State size n.
    pub n: usize,
    /// Δ rank q.
    pub q: usize,
    /// Conv width k.
    pub k: usize,
}

/// A mixer's parameters on the host, in Burn's layouts (a linear's weight is `[d_in, d_out]`,
/// row-major, so `x·W` is a plain row-major GEMM), borrowed from the tensors where they are
/// contiguous.
#[derive(Debug, Clone, Copy)]
pub struct HostMixer<'a> {
    /// The sizes.
    pub dims: MixerDims,
    /// `in_proj.weight` `[d, 2i]`.
    pub in_w: &'a [f32],
    /// `in_proj.bias` `[2i]`.
    pub in_b: Option<&'a [f32]>,
    /// `conv1d.weight` `[i, k]` (Burn's `[i, 1, k]`).
    pub conv_w: &'a [f32],
    /// `conv1d.bias` `[i]` (zeros without one).
    pub conv_b: &'a [f32],
    /// `x_proj.weight` `[i, q + 2n]`.
    pub x_w: &'a [f32],
    /// `dt_proj.weight` `[q, i]`.
    pub dt_w: &'a [f32],
    /// `dt_proj.bias` `[i]`.
    pub dt_b: &'a [f32],
    /// A = −exp(A_log) `[i, n]`.
    pub a: &'a [f32],
    /// D `[i]`.
    pub d_skip: &'a [f32],
    /// `out_proj.weight` `[i, d]`.
    pub out_w: &'a [f32],
    /// `out_proj.bias` `[d]`.
    pub out_b: Option<&'a [f32]>,
}

/// The sequence the mixer scans.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Sequence {
    /// x itself (a plain [`MambaBlock::forward`](crate::mamba::MambaBlock::forward)).
    Plain,
    /// The cycle `[flip(x), x]`, its halves combined by Eq. 10 with `weight_fwd` = σ(θ) on the
    /// forward half.
    Cycle {
        /// σ(θ).
        weight_fwd: f32,
    },
}

impl Sequence {
    /// The scanned length of a sequence of `l` tokens: l, or 2l for the cycle.
    pub fn len(self, l: usize) -> usize {
        match self {
            Sequence::Plain => l,
            Sequence::Cycle { .. } => 2 * l,
        }
    }

    /// The token read at step `t` of the scan over `l` tokens: step t of the cycle is token
    /// l − 1 − t (the flipped half), then t − l.
    pub fn token(self, l: usize, t: usize) -> usize {
        match self {
            Sequence::Plain => t,
            Sequence::Cycle { .. } if t < l => l - 1 - t,
            Sequence::Cycle { .. } => t - l,
        }
    }

    /// One row's in_proj output `xz` `[l, 2i]` (branch, then gate) laid out in scan order:
    /// `x_in` and `z` `[s, i]` each.
    pub(crate) fn scan_order(
        self,
        xz: &[f32],
        l: usize,
        i: usize,
        x_in: &mut [f32],
        z: &mut [f32],
    ) {
        for t in 0..self.len(l) {
            let from = self.token(l, t) * 2 * i;
            x_in[t * i..][..i].copy_from_slice(&xz[from..from + i]);
            z[t * i..][..i].copy_from_slice(&xz[from + i..from + 2 * i]);
        }
    }
}

/// B and C `[tokens, n]` each out of x_proj's output `dbc` `[tokens, q + 2n]`.
pub(crate) fn split_bc(dbc: &[f32], q: usize, n: usize, bs: &mut [f32], cs: &mut [f32]) {
    for ((token, b), c) in dbc
        .chunks_exact(q + 2 * n)
        .zip(bs.chunks_exact_mut(n))
        .zip(cs.chunks_exact_mut(n))
    {
        b.copy_from_slice(&token[q..q + n]);
        c.copy_from_slice(&token[q + n..]);
    }
}

/// Eq. 10 over `rows` rows of the gated scan output `y` `[rows, 2l, i]`:
/// `out [rows, l, i] = g·y[l + t] + (1 − g)·y[l − 1 − t]`.
pub(crate) fn combine_cycle(y: &[f32], rows: usize, l: usize, i: usize, g: f32, out: &mut [f32]) {
    let s = 2 * l;
    for row in 0..rows {
        for t in 0..l {
            let fwd = &y[(row * s + l + t) * i..][..i];
            let bwd = &y[(row * s + l - 1 - t) * i..][..i];
            let c_t = &mut out[(row * l + t) * i..][..i];
            for ((c, &f), &b) in c_t.iter_mut().zip(fwd).zip(bwd) {
                *c = f * g + b * (1.0 - g);
            }
        }
    }
}

/// The number of tensor inputs of [`HostMixerOps::host_mixer_forward`].
pub(crate) const MIXER_INPUTS: usize = 13;

/// The host pass as a Burn backend-extension op on the CPU backends, so that it reads the
/// parameters in place: NdArray's generic `into_data` copies a shared array (a module's
/// parameter) element by element, which cost more than the mixer itself. Under autodiff
/// (`Autodiff` over NdArray or Flex) the same op records its own backward node
/// ([`super::train_mixer`]), so that training runs the whole mixer as one op too.
#[backend_extension(NdArray: cfg(feature = "ndarray"), Flex: cfg(feature = "flex"), Autodiff)]
pub trait HostMixerOps: Backend {
    /// [`HostMixer::forward`] on the parameters of a [`MambaBlock`](crate::mamba::MambaBlock):
    /// `in_b` and `out_b` are read only with `proj_bias`, `theta` (σ(θ) is the forward half's
    /// weight, Eq. 10) only with `cycle`; without them any tensor will do (Burn's extension
    /// routing takes tensors, not optional ones) and gets no gradient.
    ///
    /// # Shapes
    /// - `x`: `[b, l, d]`; `in_w` `[d, 2i]`, `in_b` `[2i]`, `conv_w` `[i, 1, k]`, `conv_b` `[i]`,
    ///   `x_w` `[i, q + 2n]`, `dt_w` `[q, i]`, `dt_b` `[i]`, `a_log` `[i, n]`, `d` `[i]`,
    ///   `out_w` `[i, d]`, `out_b` `[d]`, `theta` `[1]`
    /// - output: `[b, l, d]`
    #[allow(clippy::too_many_arguments)]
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
        let host = MixerInputs::read::<Self>(&inputs, proj_bias, cycle);
        let y = host.mixer().forward(&host.x, host.b, host.l, host.sequence);
        let shape = [host.b, host.l, host.dims.d];
        drop(host);
        HostWriter::<Self>::like(&inputs[0]).write(y, shape)
    }
}

/// The op's tensors on the host (borrowed in place where contiguous), with their sizes.
pub(crate) struct MixerInputs<'t> {
    /// x `[b, l, d]`.
    pub(crate) x: Cow<'t, [f32]>,
    /// Batch rows and length.
    pub(crate) b: usize,
    pub(crate) l: usize,
    /// The mixer's sizes.
    pub(crate) dims: MixerDims,
    /// The scanned sequence.
    pub(crate) sequence: Sequence,
    params: [Cow<'t, [f32]>; 8],
    in_b: Option<Cow<'t, [f32]>>,
    out_b: Option<Cow<'t, [f32]>>,
    a: Vec<f32>,
}

impl<'t> MixerInputs<'t> {
    /// Reads the [`MIXER_INPUTS`] tensors of [`HostMixerOps::host_mixer_forward`], in its
    /// argument order.
    pub(crate) fn read<B: Backend>(
        t: &'t [FloatTensor<B>; MIXER_INPUTS],
        proj_bias: bool,
        cycle: bool,
    ) -> Self {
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
        ] = t;
        let shape = x.shape();
        assert_eq!(
            shape.num_dims(),
            3,
            "host mixer: x must be [b, l, d], got {shape:?}"
        );
        let [i, n] = [a_log.shape()[0], a_log.shape()[1]];
        let dims = MixerDims {
            d: shape[2],
            i,
            n,
            q: dt_w.shape()[0],
            k: conv_w.shape().num_elements() / i.max(1),
        };
        let a = host_slice::<B>(a_log).iter().map(|v| -v.exp()).collect();
        let sequence = if cycle {
            let theta = host_slice::<B>(theta)[0];
            Sequence::Cycle {
                weight_fwd: 1.0 / (1.0 + (-theta).exp()),
            }
        } else {
            Sequence::Plain
        };
        let (in_b, out_b) = match proj_bias {
            true => (Some(host_slice::<B>(in_b)), Some(host_slice::<B>(out_b))),
            false => (None, None),
        };
        Self {
            x: host_slice::<B>(x),
            b: shape[0],
            l: shape[1],
            dims,
            sequence,
            params: [in_w, conv_w, conv_b, x_w, dt_w, dt_b, d, out_w].map(host_slice::<B>),
            in_b,
            out_b,
            a,
        }
    }

    /// The mixer over these parameters.
    pub(crate) fn mixer(&self) -> HostMixer<'_> {
        let [in_w, conv_w, conv_b, x_w, dt_w, dt_b, d, out_w] = &self.params;
        HostMixer {
            dims: self.dims,
            in_w,
            in_b: self.in_b.as_deref(),
            conv_w,
            conv_b,
            x_w,
            dt_w,
            dt_b,
            a: &self.a,
            d_skip: d,
            out_w,
            out_b: self.out_b.as_deref(),
        }
    }
}

#[cfg(feature = "ndarray")]
impl HostMixerOps for burn::backend::NdArray {}

#[cfg(feature = "flex")]
impl HostMixerOps for burn::backend::Flex {}

/// Token rows a block aims at: enough for the GEMMs to run near their peak (their packing is
/// paid per call), few enough that a block's activations stay in a core's L2.
const BLOCK_TOKENS: usize = 256;

impl HostMixer<'_> {
    /// Checks that every parameter has its size.
    pub(crate) fn check(&self) {
        let MixerDims { d, i, n, q, k } = self.dims;
        let lens = [
            ("in_proj.weight", self.in_w.len(), d * 2 * i),
            ("in_proj.bias", self.in_b.map_or(2 * i, <[f32]>::len), 2 * i),
            ("conv1d.weight", self.conv_w.len(), i * k),
            ("conv1d.bias", self.conv_b.len(), i),
            ("x_proj.weight", self.x_w.len(), i * (q + 2 * n)),
            ("dt_proj.weight", self.dt_w.len(), q * i),
            ("dt_proj.bias", self.dt_b.len(), i),
            ("A", self.a.len(), i * n),
            ("D", self.d_skip.len(), i),
            ("out_proj.weight", self.out_w.len(), i * d),
            ("out_proj.bias", self.out_b.map_or(d, <[f32]>::len), d),
        ];
        for (name, len, want) in lens {
            assert_eq!(
                len, want,
                "host mixer: `{name}` has {len} elements, {:?} needs {want}",
                self.dims
            );
        }
    }

    /// The mixer over `b` sequences of `l` tokens: x `[b, l, d]` in, `[b, l, d]` out.
    ///
    /// # Shapes
    /// - `x`: `[b, l, d]` row-major
    /// - output: `[b, l, d]` row-major
    ///
    /// # Panics
    /// When `x` or a parameter does not have its size.
    pub fn forward(&self, x: &[f32], b: usize, l: usize, sequence: Sequence) -> Vec<f32> {
        self.check();
        let d = self.dims.d;
        assert_eq!(x.len(), b * l * d, "host mixer: x must be [{b}, {l}, {d}]");
        let mut out = vec![0.0; b * l * d];
        if b == 0 || l == 0 {
            return out;
        }
        let rows = rows_per_block(b, l, rayon::current_num_threads());
        out.par_chunks_mut(rows * l * d)
            .zip(x.par_chunks(rows * l * d))
            .for_each(|(out, x)| self.block(x, x.len() / (l * d), l, sequence, out));
        out
    }

    /// One block of `r` rows, `x` and `out` `[r, l, d]`.
    fn block(&self, x: &[f32], r: usize, l: usize, sequence: Sequence, out: &mut [f32]) {
        let MixerDims { d, i, n, q, k } = self.dims;
        let s = sequence.len(l);
        let p = q + 2 * n;
        // This thread's buffers, taken for the block: a nested rayon call inside the conv or
        // the scan may run another block on this thread, which then finds none and allocates.
        let mut scratch = SCRATCH.take();
        let Scratch {
            xz,
            x_in,
            z,
            u,
            dbc,
            delta_raw,
            bs,
            cs,
            combined,
            history,
        } = &mut scratch;
        let xz = sized(xz, r * l * 2 * i);
        gemm_rows(r * l, d, 2 * i, x, d, self.in_w, self.in_b, xz);

        // The scanned sequence of the branch and of the gate, [r, s, i] each.
        let (x_in, z) = (sized(x_in, r * s * i), sized(z, r * s * i));
        for ((xz, x_in), z) in xz
            .chunks_exact(l * 2 * i)
            .zip(x_in.chunks_exact_mut(s * i))
            .zip(z.chunks_exact_mut(s * i))
        {
            sequence.scan_order(xz, l, i, x_in, z);
        }

        let history = sized(history, r * (k - 1) * i);
        history.fill(0.0);
        let u = sized(u, r * s * i);
        conv_silu_forward_into(
            ConvDims { b: r, l: s, i, k },
            ConvSlices {
                x: x_in,
                w: self.conv_w,
                bias: self.conv_b,
                history,
            },
            u,
        );

        let dbc = sized(dbc, r * s * p);
        gemm_rows(r * s, i, p, u, i, self.x_w, None, dbc);
        let delta_raw = sized(delta_raw, r * s * i);
        gemm_rows(r * s, q, i, dbc, p, self.dt_w, Some(self.dt_b), delta_raw);
        let (bs, cs) = (sized(bs, r * s * n), sized(cs, r * s * n));
        split_bc(dbc, q, n, bs, cs);

        let y = x_in; // reused: the conv has read it
        scan_forward(
            ScanDims { b: r, l: s, i, n },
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
            },
            y,
            None,
        );

        let combined: &[f32] = match sequence {
            Sequence::Plain => y,
            Sequence::Cycle { weight_fwd: g } => {
                let c = sized(combined, r * l * i);
                combine_cycle(y, r, l, i, g, c);
                c
            }
        };
        gemm_rows(r * l, i, d, combined, i, self.out_w, self.out_b, out);
        SCRATCH.set(scratch);
    }
}

/// A block's intermediates, kept per thread between calls: allocating them afresh cost page
/// faults and zeroing (a tenth of a forward at N = 50), as they are above the allocator's
/// threshold for fresh pages.
#[derive(Default)]
struct Scratch {
    xz: Vec<f32>,
    x_in: Vec<f32>,
    z: Vec<f32>,
    u: Vec<f32>,
    dbc: Vec<f32>,
    delta_raw: Vec<f32>,
    bs: Vec<f32>,
    cs: Vec<f32>,
    combined: Vec<f32>,
    history: Vec<f32>,
}

thread_local! {
    static SCRATCH: std::cell::Cell<Scratch> = std::cell::Cell::new(Scratch::default());
}

/// `buf` as a slice of `len` elements (growing it if needed; the contents are whatever the
/// last block left, every caller overwrites them).
fn sized(buf: &mut Vec<f32>, len: usize) -> &mut [f32] {
    if buf.len() < len {
        buf.resize(len, 0.0);
    }
    &mut buf[..len]
}

/// Rows per block of [`HostMixer::forward`] over `b` sequences of `l` tokens on `threads`
/// threads: about [`BLOCK_TOKENS`] tokens, and at least one block per thread while there are
/// rows to split (the benches size their shapes by it).
pub fn rows_per_block(b: usize, l: usize, threads: usize) -> usize {
    let by_cache = BLOCK_TOKENS.div_ceil(l).max(1);
    let by_threads = b.div_ceil(threads.max(1)).max(1);
    by_cache.min(by_threads)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocks_cover_the_rows_with_one_per_thread_at_least() {
        assert_eq!(rows_per_block(50, 9, 2), 25);
        assert_eq!(rows_per_block(1000, 9, 2), 29);
        assert_eq!(rows_per_block(8, 50, 2), 4);
        assert_eq!(rows_per_block(1, 16, 4), 1);
        assert_eq!(rows_per_block(3, 300, 1), 1);
    }

    #[test]
    #[should_panic(expected = "x_proj.weight")]
    fn a_parameter_of_the_wrong_size_is_named() {
        let dims = MixerDims {
            d: 2,
            i: 4,
            n: 2,
            q: 1,
            k: 2,
        };
        let mixer = HostMixer {
            dims,
            in_w: &[0.0; 16],
            in_b: None,
            conv_w: &[0.0; 8],
            conv_b: &[0.0; 4],
            x_w: &[0.0; 3],
            dt_w: &[0.0; 4],
            dt_b: &[0.0; 4],
            a: &[0.0; 8],
            d_skip: &[0.0; 4],
            out_w: &[0.0; 8],
            out_b: None,
        };
        mixer.forward(&[0.0; 4], 1, 2, Sequence::Plain);
    }
}
