//! The Mamba-1 mixer (Gu & Dao 2023; paper Sec. II-C, Eqs. 1-2; design §5) and its pre-norm
//! residual layer.
//!
//! ```text
//! x [b,l,d] ─ in_proj ─► (x_in, z) [b,l,i]×2
//! x_in ─ conv1d (causal, depthwise, width k) ─ SiLU ─► u [b,l,i]
//! u ─ x_proj ─► (dt [b,l,r], B [b,l,n], C [b,l,n]);  Δ = softplus(dt_proj(dt)) [b,l,i]
//! y = selective_scan(u, Δ, A = −exp(a_log), B, C, d) ⊙ SiLU(z) ─ out_proj ─► [b,l,d]
//! ```
//!
//! Parameter names follow `mamba_simple.py` so PyTorch weights map over one to one:
//! `in_proj`, `conv1d`, `x_proj`, `dt_proj`, `a_log` (`A_log`), `d` (`D`), `out_proj`. Burn's
//! `Linear.weight` is `[d_in, d_out]`, the transpose of PyTorch's; burn-store's
//! `PyTorchToBurnAdapter` transposes on import. Initialisation follows `mamba_simple.py`:
//! Kaiming-uniform linears, `dt_proj.weight ~ U(±dt_scale·r^-½)`, `dt_proj.bias` the inverse
//! softplus of a log-uniform Δ in `[dt_min, dt_max]` (floored at `dt_init_floor`),
//! `a_log[c, s] = ln(s + 1)`, `d = 1`. `a_log` and `d` take no weight decay (the trainer's job).
//!
//! Dimension legend: b batch, l length, d model, i inner (= expand·d), n state, r dt rank,
//! k conv width.

use burn::backend::Dispatch;
use burn::module::Param;
use burn::nn::conv::{Conv1d, Conv1dConfig};
use burn::nn::{Initializer, Linear, LinearConfig, PaddingConfig1d, RmsNorm, RmsNormConfig};
use burn::prelude::*;
use burn::tensor::activation::{silu, softplus};
use burn::tensor::{DType, Distribution};

use super::cycle::combine_halves;
use super::scan::{ScanInput, selective_scan, selective_scan_naive};
use crate::kernels::conv::causal_conv_silu;
use crate::kernels::fused::{
    fused_scan_available, host_inference_available, host_kernels_available,
    host_training_available, selective_scan_fused_gated, selective_scan_fused_gated_stateless,
};
use crate::kernels::host_mixer::HostMixerOps;

/// How the selective scan is evaluated (same result, different cost).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScanKind {
    /// Parallel prefix over time: ⌈log₂ l⌉ whole-tensor steps (fewer launches; for GPUs).
    Prefix,
    /// One step at a time, the reference recurrence.
    Sequential,
    /// One fused op with a hand-written backward (`crate::kernels::fused`), and the causal conv +
    /// SiLU as another (`crate::kernels::conv`), the default: the scan on backends with a route
    /// (NdArray, Flex, CubeCL/wgpu with the `wgpu` feature, autodiff over them; see
    /// [`fused_scan_available`]), the conv on the CPU ones ([`host_kernels_available`]);
    /// elsewhere the same as `Sequential`.
    Fused,
}

crate::config_enum!(ScanKind { Prefix => "prefix", Sequential => "sequential", Fused => "fused" });

/// Configuration of a [`MambaBlock`]; defaults are `mamba_simple.py`'s.
#[derive(Config, Debug)]
pub struct MambaConfig {
    /// Model width d.
    pub d_model: usize,
    /// SSM state size n.
    #[config(default = 16)]
    pub d_state: usize,
    /// Causal conv width k.
    #[config(default = 4)]
    pub d_conv: usize,
    /// Inner width factor: i = expand·d.
    #[config(default = 2)]
    pub expand: usize,
    /// Rank r of Δ's projection; `None` means ⌈d/16⌉.
    #[config(default = "None")]
    pub dt_rank: Option<usize>,
    /// Smallest initial Δ.
    #[config(default = 0.001)]
    pub dt_min: f64,
    /// Largest initial Δ.
    #[config(default = 0.1)]
    pub dt_max: f64,
    /// Floor of the initial Δ.
    #[config(default = 1e-4)]
    pub dt_init_floor: f64,
    /// Scale of `dt_proj.weight`'s uniform init.
    #[config(default = 1.0)]
    pub dt_scale: f64,
    /// Bias on the conv (reference: true).
    #[config(default = true)]
    pub conv_bias: bool,
    /// Bias on in_proj / out_proj (reference: false).
    #[config(default = false)]
    pub bias: bool,
    /// Scan evaluation.
    #[config(default = "ScanKind::Fused")]
    pub scan: ScanKind,
    /// With the fused scan, training on the CPU backends runs the whole mixer as one op with
    /// a hand-written backward ([`crate::kernels::train_mixer`]); false: Burn's autodiff over the
    /// mixer's ops (the fused scan and conv among Burn's), the reference it is tested against.
    /// Inference is one host pass either way.
    #[config(default = true)]
    pub fused_mixer: bool,
}

impl MambaConfig {
    /// Inner width i = expand·d.
    pub fn d_inner(&self) -> usize {
        self.expand * self.d_model
    }

    /// Rank r of Δ's projection.
    pub fn dt_rank(&self) -> usize {
        self.dt_rank.unwrap_or(self.d_model.div_ceil(16)).max(1)
    }

    /// Analytic floating-point operations of one [`MambaBlock::forward`] over `b` sequences of
    /// length `l` (a multiply-add is 2): the four projections, the depthwise conv, the scan
    /// (7 per state element: Δ·a, exp, decay, drive, add, readout multiply-add; see
    /// [`ScanDims::forward_flops`](crate::kernels::kernel::ScanDims::forward_flops)) and the gate. Biases,
    /// softplus and SiLU are not counted.
    pub fn forward_flops(&self, b: usize, l: usize) -> u64 {
        let (d, i, n, r, k) = (
            self.d_model as u64,
            self.d_inner() as u64,
            self.d_state as u64,
            self.dt_rank() as u64,
            self.d_conv as u64,
        );
        let tokens = (b * l) as u64;
        let projections = 2 * tokens * (d * 2 * i + i * (r + 2 * n) + r * i + i * d);
        let conv = 2 * tokens * i * k;
        let scan = crate::kernels::kernel::ScanDims {
            b,
            l,
            i: i as usize,
            n: n as usize,
        }
        .forward_flops();
        projections + conv + scan + tokens * i
    }

    /// Analytic floating-point operations of one [`MambaBlock::forward_cycle`] over `b`
    /// sequences of length `l`: [`forward_flops`](Self::forward_flops) of the 2l-step cycle
    /// less the half of `in_proj` (2·d·2i per token) and of `out_proj` (2·i·d) that it saves.
    pub fn cycle_forward_flops(&self, b: usize, l: usize) -> u64 {
        let (d, i) = (self.d_model as u64, self.d_inner() as u64);
        self.forward_flops(b, 2 * l) - 6 * (b * l) as u64 * d * i
    }

    /// Builds the mixer with the reference initialisation.
    pub fn init(&self, device: &Device) -> MambaBlock {
        let (d, i, n, r, k) = (
            self.d_model,
            self.d_inner(),
            self.d_state,
            self.dt_rank(),
            self.d_conv,
        );
        let in_proj = LinearConfig::new(d, 2 * i)
            .with_bias(self.bias)
            .init(device);
        let conv1d = Conv1dConfig::new(i, i, k)
            .with_groups(i)
            .with_padding(PaddingConfig1d::Explicit(k - 1, 0))
            .with_bias(self.conv_bias)
            .init(device);
        let x_proj = LinearConfig::new(i, r + 2 * n)
            .with_bias(false)
            .init(device);
        let std = self.dt_scale / (r as f64).sqrt();
        let mut dt_proj = LinearConfig::new(r, i)
            .with_initializer(Initializer::Uniform {
                min: -std,
                max: std,
            })
            .init(device);
        // Δ ~ log-uniform in [dt_min, dt_max]; bias = softplus⁻¹(Δ) = Δ + ln(1 − e^{−Δ}).
        let (lo, hi) = (self.dt_min.ln(), self.dt_max.ln());
        let dt = Tensor::<1>::random([i], Distribution::Uniform(lo, hi), device)
            .exp()
            .clamp_min(self.dt_init_floor);
        let inv_softplus = dt.clone() + (-(dt.neg().exp()) + 1.0).log();
        dt_proj.bias = Some(Param::from_tensor(inv_softplus));
        let a = Tensor::<1, Int>::arange(1..n as i64 + 1, device)
            .float()
            .log()
            .reshape([1, n])
            .repeat_dim(0, i);
        MambaBlock {
            in_proj,
            conv1d,
            x_proj,
            dt_proj,
            a_log: Param::from_tensor(a),
            d: Param::from_tensor(Tensor::ones([i], device)),
            out_proj: LinearConfig::new(i, d).with_bias(self.bias).init(device),
            d_state: n,
            dt_rank: r,
            scan: self.scan,
            fused_mixer: self.fused_mixer,
        }
    }
}

/// The Mamba-1 mixer.
#[derive(Module, Debug)]
pub struct MambaBlock {
    /// d → 2i: the scanned branch `x_in` and the gate `z`.
    pub in_proj: Linear,
    /// Causal depthwise conv over time, weight `[i, 1, k]`.
    pub conv1d: Conv1d,
    /// i → r + 2n: Δ's low-rank input, B and C.
    pub x_proj: Linear,
    /// r → i, with the Δ bias.
    pub dt_proj: Linear,
    /// `A = −exp(a_log)`, `[i, n]`.
    pub a_log: Param<Tensor<2>>,
    /// Skip connection D, `[i]`.
    pub d: Param<Tensor<1>>,
    /// i → d.
    pub out_proj: Linear,
    /// State size n.
    pub d_state: usize,
    /// Δ rank r.
    pub dt_rank: usize,
    /// Scan evaluation (not a parameter: not saved in records).
    #[module(skip)]
    pub scan: ScanKind,
    /// Training runs the mixer as one op ([`MambaConfig::fused_mixer`]; not saved in records).
    #[module(skip)]
    pub fused_mixer: bool,
}

/// Recurrent state of a [`MambaBlock`] between calls: what `step` needs to continue a sequence.
#[derive(Debug, Clone)]
pub struct MambaState {
    /// The last k − 1 conv inputs, oldest first, `[b, i, k − 1]`.
    pub conv_bik: Tensor<3>,
    /// SSM state `[b, i, n]`.
    pub ssm_bin: Tensor<3>,
}

impl MambaBlock {
    /// Inner width i.
    pub fn d_inner(&self) -> usize {
        self.d.dims()[0]
    }

    /// Conv width k.
    pub fn d_conv(&self) -> usize {
        self.conv1d.kernel_size
    }

    /// The state before any token: zeros.
    pub fn zero_state(&self, batch: usize, device: &Device) -> MambaState {
        let (i, k, n) = (self.d_inner(), self.d_conv(), self.d_state);
        MambaState {
            conv_bik: Tensor::zeros([batch, i, k - 1], (device, self.proj_dtype())),
            ssm_bin: Tensor::zeros([batch, i, n], (device, self.scan_dtype())),
        }
    }

    /// Type of the projections (f16 in a mixed-precision working copy, see
    /// [`crate::precision`]; otherwise the model's type).
    pub fn proj_dtype(&self) -> DType {
        self.in_proj.weight.val().dtype()
    }

    /// Type of the scan: that of `A_log`, which mixed precision keeps in f32.
    pub fn scan_dtype(&self) -> DType {
        self.a_log.val().dtype()
    }

    /// The mixer over a whole sequence from the zero state.
    ///
    /// # Shapes
    /// - `x`: `[b, l, d]`
    /// - output: `[b, l, d]`
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        self.mix(x, None, false).0
    }

    /// The conv state after `x`: the last k − 1 steps of `[history ; x]` (history: zeros when
    /// `None`), `[b, i, k−1]`.
    fn next_conv_state(&self, x_bli: &Tensor<3>, history_bik: Option<&Tensor<3>>) -> Tensor<3> {
        let [b, l, i] = x_bli.dims();
        let k = self.d_conv();
        if l >= k - 1 {
            return x_bli.clone().narrow(1, l - (k - 1), k - 1).swap_dims(1, 2);
        }
        let history = history_bik
            .cloned()
            .unwrap_or_else(|| Tensor::zeros([b, i, k - 1], (&x_bli.device(), x_bli.dtype())));
        Tensor::cat(vec![history, x_bli.clone().swap_dims(1, 2)], 2).narrow(2, l, k - 1)
    }

    /// The causal depthwise conv and SiLU, u `[b, l, i]`. Fused ([`causal_conv_silu`], reading
    /// `x` in its `[b, l, i]` layout) or on Burn's ops: `x` transposed to `[b, i, l]` for
    /// `Conv1d`, which pads k − 1 zeros on the left (a carried `history` `[b, i, k−1]` replaces
    /// them), and back.
    fn conv_silu(
        &self,
        x_bli: Tensor<3>,
        history_bik: Option<Tensor<3>>,
        fused: bool,
    ) -> Tensor<3> {
        if fused {
            return causal_conv_silu(
                x_bli,
                self.conv1d.weight.val(),
                self.conv1d.bias.as_ref().map(|p| p.val()),
                history_bik.map(|h| h.swap_dims(1, 2)),
            );
        }
        let l = x_bli.dims()[1];
        let x_bil = x_bli.swap_dims(1, 2);
        let conv_bil = match history_bik {
            None => self.conv1d.forward(x_bil),
            Some(h) => {
                let full = self.conv1d.forward(Tensor::cat(vec![h, x_bil], 2)); // [b, i, k−1+l]
                full.narrow(2, self.d_conv() - 1, l)
            }
        };
        silu(conv_bil.swap_dims(1, 2))
    }

    /// The mixer over a sequence that continues `state` (zeros when `None`), returning the
    /// state after its last token so that [`step`](Self::step) can go on from there.
    ///
    /// # Shapes
    /// - `x`: `[b, l, d]`
    /// - output: `[b, l, d]` and the state (`[b, i, k−1]`, `[b, i, n]`)
    pub fn forward_with_state(
        &self,
        x: Tensor<3>,
        state: Option<MambaState>,
    ) -> (Tensor<3>, MambaState) {
        let (y, state) = self.mix(x, state, true);
        (y, state.expect("the state was asked for"))
    }

    /// [`forward_with_state`](Self::forward_with_state), the state after the sequence only
    /// when `want_state`: without it (and without a state to continue), the fused scan runs
    /// stateless and no conv state is cut.
    fn mix(
        &self,
        x: Tensor<3>,
        state: Option<MambaState>,
        want_state: bool,
    ) -> (Tensor<3>, Option<MambaState>) {
        if state.is_none() && !want_state && self.host_route(&x) {
            return (self.forward_host(x, None), None);
        }
        let io = x.dtype();
        let (x_bli, z_bli) = self.project_in(x);
        let (y_bli, state) = self.scan_gated(x_bli, z_bli, state, want_state);
        (self.out_proj.forward(y_bli).cast(io), state)
    }

    /// Whether a forward of `x` from the zero state runs as one host op
    /// ([`HostMixer`](crate::kernels::host_mixer::HostMixer)): with the fused scan, in f32, on a plain
    /// (non-autodiff) CPU backend with the host kernels, or under autodiff over one with
    /// [`fused_mixer`](Self::fused_mixer) ([`crate::kernels::train_mixer`]).
    pub(crate) fn host_route(&self, x: &Tensor<3>) -> bool {
        let device = x.device();
        self.scan == ScanKind::Fused
            && (host_inference_available(&device)
                || (self.fused_mixer && host_training_available(&device)))
            && [x.dtype(), self.proj_dtype(), self.scan_dtype()] == [DType::F32; 3]
    }

    /// The host pass over `x` `[b, l, d]` (see [`host_route`](Self::host_route)).
    fn forward_host(&self, x: Tensor<3>, theta: Option<Tensor<1>>) -> Tensor<3> {
        let device = x.device();
        let zeros = || Tensor::<1>::zeros([self.d_inner()], &device);
        let val = |b: &Option<Param<Tensor<1>>>| b.as_ref().map(|p| p.val());
        let (in_b, out_b) = (val(&self.in_proj.bias), val(&self.out_proj.bias));
        let proj_bias = in_b.is_some() && out_b.is_some();
        assert!(
            proj_bias || (in_b.is_none() && out_b.is_none()),
            "host mixer: in_proj and out_proj have a bias each or neither (MambaConfig::bias)"
        );
        let cycle = theta.is_some();
        let theta = theta.unwrap_or_else(zeros);
        let y = <Dispatch as HostMixerOps>::host_mixer_forward(
            x.into_dispatch(),
            self.in_proj.weight.val().into_dispatch(),
            in_b.unwrap_or_else(zeros).into_dispatch(),
            self.conv1d.weight.val().into_dispatch(),
            val(&self.conv1d.bias).unwrap_or_else(zeros).into_dispatch(),
            self.x_proj.weight.val().into_dispatch(),
            self.dt_proj.weight.val().into_dispatch(),
            val(&self.dt_proj.bias)
                .unwrap_or_else(zeros)
                .into_dispatch(),
            self.a_log.val().into_dispatch(),
            self.d.val().into_dispatch(),
            self.out_proj.weight.val().into_dispatch(),
            out_b.unwrap_or_else(zeros).into_dispatch(),
            theta.into_dispatch(),
            proj_bias,
            cycle,
        );
        Tensor::from_dispatch(y)
    }

    /// The mixer over the cycle sequence `[flip(x), x]` (Cycle Mamba, Eq. 10), its two halves
    /// combined by Eq. 10 with the layer's θ ([`combine_halves`]) before `out_proj`. The same
    /// function as `combine_halves(forward([flip(x), x]), θ)`, with fewer FLOPs: `in_proj` is per token, so it runs once over the l tokens of `x` and
    /// its outputs are flipped and joined, and `out_proj` is linear, so a linear combination
    /// of its outputs is `out_proj` of that combination of its inputs (with a bias, too, when
    /// the combination's weights sum to one, as Eq. 10's do). The conv and the scan still run
    /// over the 2l-step cycle.
    ///
    /// # Shapes
    /// - `x`: `[b, l, d]`
    /// - output: `[b, l, d]`
    pub fn forward_cycle(&self, x: Tensor<3>, theta: Tensor<1>) -> Tensor<3> {
        let [b, l, d] = x.dims();
        if self.host_route(&x) {
            let y = self.forward_host(x, Some(theta));
            assert_shape!(y, [b, l, d]);
            return y;
        }
        let io = x.dtype();
        let (x_bli, z_bli) = self.project_in(x);
        let cycle = |t: Tensor<3>| Tensor::cat(vec![t.clone().flip([1]), t], 1);
        let (y_cycle, _) = self.scan_gated(cycle(x_bli), cycle(z_bli), None, false);
        let y_bli = combine_halves(y_cycle, theta);
        assert_shape!(y_bli, [b, l, self.d_inner()]);
        let y = self.out_proj.forward(y_bli).cast(io);
        assert_shape!(y, [b, l, d]);
        y
    }

    /// `in_proj` as its two column halves, the scanned branch and the gate `[b, l, i]` each
    /// (in the projections' type): the same values as narrowing its output, while the
    /// backward of a narrow of the activation builds a zero tensor of the whole `[b, l, 2i]`
    /// output per half (the weight's narrow builds one of `[d, 2i]`).
    fn project_in(&self, x: Tensor<3>) -> (Tensor<3>, Tensor<3>) {
        let i = self.d_inner();
        let x = x.cast(self.proj_dtype());
        let x_bli = linear_columns(&self.in_proj, x.clone(), 0, i);
        let z_bli = linear_columns(&self.in_proj, x, i, i);
        (x_bli, z_bli)
    }

    /// The conv, `x_proj`, `dt_proj`, the scan and the SiLU(z) gate: the in-projected branch
    /// and gate `[b, l, i]` in, the gated scan output `[b, l, i]` (in the projections' type)
    /// out, and the state after the sequence when `want_state`.
    fn scan_gated(
        &self,
        x_bli: Tensor<3>,
        z_bli: Tensor<3>,
        state: Option<MambaState>,
        want_state: bool,
    ) -> (Tensor<3>, Option<MambaState>) {
        let [b, l, _] = x_bli.dims();
        let (i, n, r) = (self.d_inner(), self.d_state, self.dt_rank);
        // Mixed precision (crate::precision): projections in their type, the scan in A's.
        let (proj, sd) = (self.proj_dtype(), self.scan_dtype());

        // The fused scan runs on the CPU backends and on CubeCL (wgpu); the fused conv, a
        // host kernel, on the CPU backends only.
        let device = x_bli.device();
        let fused = self.scan == ScanKind::Fused && fused_scan_available(&device);
        let fused_conv = self.scan == ScanKind::Fused && host_kernels_available(&device);
        let history_bik = state.as_ref().map(|s| s.conv_bik.clone().cast(proj));
        let conv_state = want_state.then(|| self.next_conv_state(&x_bli, history_bik.as_ref()));
        let u_bli = self.conv_silu(x_bli, history_bik, fused_conv);
        assert_shape!(u_bli, [b, l, i]);

        let dbc = self.x_proj.forward(u_bli.clone()); // [b, l, r + 2n]
        let dt_blr = dbc.clone().narrow(2, 0, r);
        let b_bln = dbc.clone().narrow(2, r, n);
        let c_bln = dbc.narrow(2, r + n, n);
        let dt_raw_bli = self.dt_proj.forward(dt_blr);

        let stateless = !want_state && state.is_none();
        let input = |delta_bli: Tensor<3>| ScanInput {
            x_bli: u_bli.cast(sd),
            delta_bli: delta_bli.cast(sd),
            a_in: self.a_log.val().exp().neg(),
            b_bln: b_bln.cast(sd),
            c_bln: c_bln.cast(sd),
            d_i: self.d.val(),
            h0_bin: state.map(|s| s.ssm_bin.cast(sd)),
        };
        let (y_bli, h_bin) = if fused && stateless {
            // softplus(Δ), the scan and the SiLU(z) gate in one op, from the zero state and
            // keeping no last state.
            let y = selective_scan_fused_gated_stateless(input(dt_raw_bli), z_bli.cast(sd));
            (y.cast(proj), None)
        } else if fused {
            let out = selective_scan_fused_gated(input(dt_raw_bli), z_bli.cast(sd));
            (out.y_bli.cast(proj), Some(out.h_bin))
        } else {
            let input = input(softplus(dt_raw_bli, 1.0));
            let out = match self.scan {
                ScanKind::Prefix => selective_scan(input),
                _ => selective_scan_naive(input),
            };
            (out.y_bli.cast(proj) * silu(z_bli), Some(out.h_bin))
        };
        let state = match (conv_state, h_bin) {
            (Some(conv_bik), Some(ssm_bin)) => Some(MambaState { conv_bik, ssm_bin }),
            _ => None,
        };
        (y_bli, state)
    }

    /// One token: the recurrent form of [`forward`](Self::forward).
    ///
    /// # Shapes
    /// - `x`: `[b, d]`
    /// - output: `[b, d]` and the updated state
    pub fn step(&self, x: Tensor<2>, state: MambaState) -> (Tensor<2>, MambaState) {
        let [b, _] = x.dims();
        let (i, k, n, r) = (self.d_inner(), self.d_conv(), self.d_state, self.dt_rank);
        let (io, proj, sd) = (x.dtype(), self.proj_dtype(), self.scan_dtype());
        let xz_b2i = self.in_proj.forward(x.cast(proj));
        let x_bi = xz_b2i.clone().narrow(1, 0, i);
        let z_bi = xz_b2i.narrow(1, i, i);

        let window_bik = Tensor::cat(
            vec![state.conv_bik.cast(proj), x_bi.unsqueeze_dim::<3>(2)],
            2,
        );
        let weight_ik = self.conv1d.weight.val().reshape([1, i, k]);
        let mut conv_bi = (window_bik.clone() * weight_ik).sum_dim(2).reshape([b, i]);
        if let Some(bias) = &self.conv1d.bias {
            conv_bi = conv_bi + bias.val().reshape([1, i]);
        }
        let u_bi = silu(conv_bi);

        let dbc = self.x_proj.forward(u_bi.clone());
        let dt_br = dbc.clone().narrow(1, 0, r);
        let b_bn = dbc.clone().narrow(1, r, n).cast(sd);
        let c_bn = dbc.narrow(1, r + n, n).cast(sd);
        let delta_bi1 = softplus(self.dt_proj.forward(dt_br), 1.0)
            .cast(sd)
            .unsqueeze_dim::<3>(2);
        let u_bi = u_bi.cast(sd);
        let a_1in = self.a_log.val().exp().neg().unsqueeze_dim::<3>(0);
        let decay = (delta_bi1.clone() * a_1in).exp();
        let input = delta_bi1 * u_bi.clone().unsqueeze_dim::<3>(2) * b_bn.unsqueeze_dim::<3>(1);
        let h_bin = decay * state.ssm_bin.cast(sd) + input;
        let y_bi = (h_bin.clone() * c_bn.unsqueeze_dim::<3>(1))
            .sum_dim(2)
            .reshape([b, i])
            + u_bi * self.d.val().reshape([1, i]);
        let y = self.out_proj.forward(y_bi.cast(proj) * silu(z_bi)).cast(io);
        let state = MambaState {
            conv_bik: window_bik.narrow(2, 1, k - 1),
            ssm_bin: h_bin,
        };
        (y, state)
    }
}

/// Pre-norm residual Mamba layer: `x + Mixer(RMSNorm(x))` (design §5).
#[derive(Module, Debug)]
pub struct MambaLayer {
    /// RMSNorm before the mixer.
    pub norm: RmsNorm,
    /// The mixer.
    pub mixer: MambaBlock,
}

impl MambaConfig {
    /// Builds the residual layer around this mixer.
    pub fn init_layer(&self, device: &Device) -> MambaLayer {
        MambaLayer {
            norm: RmsNormConfig::new(self.d_model)
                .with_epsilon(1e-5)
                .init(device),
            mixer: self.init(device),
        }
    }
}

impl MambaLayer {
    /// # Shapes
    /// - `x`: `[b, l, d]`
    /// - output: `[b, l, d]`
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        x.clone() + self.mixer.forward(self.norm.forward(x))
    }
}

/// Output columns `start..start + len` of `layer` on `x`: `layer.forward(x)` narrowed to them,
/// computed from the weight's (and bias's) columns.
///
/// # Shapes
/// - `x`: `[.., d_in]` → `[.., len]`
fn linear_columns<const D: usize>(
    layer: &Linear,
    x: Tensor<D>,
    start: usize,
    len: usize,
) -> Tensor<D> {
    let weight = layer.weight.val().narrow(1, start, len);
    let bias = layer.bias.as_ref().map(|b| b.val().narrow(0, start, len));
    burn::tensor::module::linear(x, weight, bias)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mamba::scan::tests::device;
    use burn::tensor::Tolerance;

    fn small() -> MambaConfig {
        MambaConfig::new(8).with_d_state(4).with_d_conv(3)
    }

    /// The device seeded with `seed`, and a [`small`] block drawn from it.
    fn small_block(seed: u64) -> (Device, MambaBlock) {
        let device = device();
        device.seed(seed);
        let block = small().init(&device);
        (device, block)
    }

    /// The host pass ([`HostMixer`](crate::kernels::host_mixer::HostMixer)) on a plain device
    /// (ndarray, and flex where it is built) equals the tensor route (the same parameters
    /// under autodiff with `fused_mixer` off), for a plain forward and a cycle, with
    /// and without the projections' and the conv's biases, across block splits.
    #[test]
    fn the_host_pass_equals_the_tensor_route() {
        #[allow(unused_mut)]
        let mut devices = vec![device()];
        #[cfg(feature = "flex")]
        devices.push(Device::flex());
        for device in devices {
            host_pass_case(device);
        }
    }

    fn host_pass_case(device: Device) {
        for (bias, conv_bias, b, l) in [
            (false, true, 5, 7),
            (true, false, 1, 3),
            (true, true, 40, 9),
        ] {
            device.seed(5);
            let cfg = MambaConfig::new(16)
                .with_d_state(4)
                .with_bias(bias)
                .with_conv_bias(conv_bias);
            let mut tensors = cfg.init(&device.clone().autodiff());
            tensors.fused_mixer = false;
            let host = tensors.valid();
            let x = Tensor::<3>::random([b, l, 16], Distribution::Normal(0.0, 1.0), &device);
            let x_ad = Tensor::<3>::from_data(x.to_data(), &device.clone().autodiff());
            assert!(host.host_route(&x) && !tensors.host_route(&x_ad));
            let theta = Tensor::<1>::from_floats([0.3], &device);
            let theta_ad = Tensor::<1>::from_floats([0.3], &x_ad.device());
            for (got, want) in [
                (host.forward(x.clone()), tensors.forward(x_ad.clone())),
                (
                    host.forward_cycle(x.clone(), theta),
                    tensors.forward_cycle(x_ad.clone(), theta_ad),
                ),
            ] {
                assert_eq!(got.dims(), [b, l, 16]);
                got.into_data()
                    .assert_approx_eq::<f32>(&want.into_data(), Tolerance::rel_abs(1e-5, 1e-6));
            }
        }
    }

    #[test]
    fn reference_init() {
        let device = device();
        device.seed(1);
        let block = MambaConfig::new(32).init(&device);
        assert_eq!(block.dt_rank, 2);
        assert_eq!(block.a_log.dims(), [64, 16]);
        let a: Vec<f32> = block.a_log.val().into_data().try_to_vec::<f32>().unwrap();
        assert!((a[15] - 16f32.ln()).abs() < 1e-6 && a[16].abs() < 1e-6);
        // softplus(bias) lands in [dt_min, dt_max].
        let dt: Vec<f32> = softplus(block.dt_proj.bias.as_ref().unwrap().val(), 1.0)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        assert!(
            dt.iter().all(|&v| (0.00099..=0.1001).contains(&v)),
            "{dt:?}"
        );
        assert_eq!(block.conv1d.weight.dims(), [64, 1, 4]);
    }

    #[test]
    fn linear_columns_equal_a_narrow_of_the_whole_output_with_its_gradients() {
        let device = device().autodiff();
        device.seed(12);
        let layer = LinearConfig::new(6, 10).with_bias(true).init(&device);
        let x = Tensor::<3>::random([2, 3, 6], Distribution::Normal(0.0, 1.0), &device);
        let w = Tensor::<3>::random([2, 3, 4], Distribution::Normal(0.0, 1.0), &device);
        let run = |split: bool| {
            let x = x.clone().require_grad();
            let y = if split {
                linear_columns(&layer, x.clone(), 5, 4)
            } else {
                layer.forward(x.clone()).narrow(2, 5, 4)
            };
            let grads = (y.clone() * w.clone()).sum().backward();
            let gw = layer.weight.grad(&grads).unwrap();
            let gb = layer.bias.as_ref().unwrap().grad(&grads).unwrap();
            (y.inner(), x.grad(&grads).unwrap(), gw, gb)
        };
        let (a, b) = (run(true), run(false));
        let tol = burn::tensor::Tolerance::<f32>::rel_abs(1e-6, 1e-6);
        a.0.into_data()
            .assert_approx_eq::<f32>(&b.0.into_data(), tol);
        a.1.into_data()
            .assert_approx_eq::<f32>(&b.1.into_data(), tol);
        a.2.into_data()
            .assert_approx_eq::<f32>(&b.2.into_data(), tol);
        a.3.into_data()
            .assert_approx_eq::<f32>(&b.3.into_data(), tol);
    }

    #[test]
    fn forward_flops_by_hand() {
        // d 4, i 8, n 2, r ⌈4/16⌉ = 1, k 4; one token:
        // projections 2·(4·16 + 8·5 + 1·8 + 8·4) = 288, conv 2·8·4 = 64, scan 7·8·2 = 112,
        // gate 8.
        let cfg = MambaConfig::new(4).with_d_state(2);
        assert_eq!(cfg.forward_flops(1, 1), 288 + 64 + 112 + 8);
        assert_eq!(cfg.forward_flops(3, 5), 15 * cfg.forward_flops(1, 1));
    }

    #[test]
    fn forward_equals_repeated_step() {
        let device = device();
        for (scan, l) in [
            (ScanKind::Prefix, 7),
            (ScanKind::Sequential, 5),
            (ScanKind::Prefix, 1),
        ] {
            device.seed(3);
            let block = small().with_scan(scan).init(&device);
            let x = Tensor::<3>::random([2, l, 8], Distribution::Normal(0.0, 1.0), &device);
            let (y, state) = block.forward_with_state(x.clone(), None);
            let mut s = block.zero_state(2, &device);
            let mut ys = Vec::new();
            for t in 0..l {
                let (y_t, next) = block.step(x.clone().narrow(1, t, 1).reshape([2, 8]), s);
                ys.push(y_t);
                s = next;
            }
            let tol = Tolerance::rel_abs(1e-4, 1e-5);
            y.into_data()
                .assert_approx_eq::<f32>(&Tensor::stack::<3>(ys, 1).into_data(), tol);
            state
                .ssm_bin
                .into_data()
                .assert_approx_eq::<f32>(&s.ssm_bin.into_data(), tol);
            state
                .conv_bik
                .into_data()
                .assert_approx_eq::<f32>(&s.conv_bik.into_data(), tol);
        }
    }

    #[test]
    fn forward_continues_from_a_state() {
        // forward(x[..5]) then forward_with_state(x[5..]) = forward(x).
        let (device, block) = small_block(4);
        let x = Tensor::<3>::random([1, 9, 8], Distribution::Normal(0.0, 1.0), &device);
        let whole = block.forward(x.clone());
        let (head, state) = block.forward_with_state(x.clone().narrow(1, 0, 5), None);
        let (tail, _) = block.forward_with_state(x.narrow(1, 5, 4), Some(state));
        Tensor::cat(vec![head, tail], 1)
            .into_data()
            .assert_approx_eq::<f32>(&whole.into_data(), Tolerance::rel_abs(1e-4, 1e-5));
    }

    #[test]
    fn conv_and_block_are_causal() {
        // Changing inputs after t leaves outputs up to t untouched.
        let (device, block) = small_block(5);
        let x = Tensor::<3>::random([1, 6, 8], Distribution::Normal(0.0, 1.0), &device);
        let noise = Tensor::<3>::random([1, 3, 8], Distribution::Normal(0.0, 5.0), &device);
        let x2 = Tensor::cat(vec![x.clone().narrow(1, 0, 3), noise], 1);
        let conv = |x: Tensor<3>| {
            block
                .conv1d
                .forward(block.in_proj.forward(x).narrow(2, 0, 16).swap_dims(1, 2))
        };
        conv(x.clone())
            .narrow(2, 0, 3)
            .into_data()
            .assert_eq(&conv(x2.clone()).narrow(2, 0, 3).into_data(), true);
        let (y1, y2) = (block.forward(x), block.forward(x2));
        y1.clone()
            .narrow(1, 0, 3)
            .into_data()
            .assert_eq(&y2.clone().narrow(1, 0, 3).into_data(), true);
        // ... and the later outputs do depend on the later inputs.
        let diff = (y1.narrow(1, 3, 3) - y2.narrow(1, 3, 3))
            .abs()
            .max()
            .into_scalar::<f32>();
        assert!(diff > 1e-3);
    }

    #[test]
    fn residual_layer_shapes_and_gradient() {
        let device = device().autodiff();
        device.seed(6);
        let layer = small().init_layer(&device);
        let x = Tensor::<3>::random([3, 4, 8], Distribution::Normal(0.0, 1.0), &device);
        let y = layer.forward(x);
        assert_eq!(y.dims(), [3, 4, 8]);
        let grads = y.powi_scalar(2).sum().backward();
        let g = layer
            .mixer
            .a_log
            .grad(&grads)
            .expect("a_log gets a gradient");
        assert!(g.abs().sum().into_scalar::<f32>() > 0.0);
    }

    /// Golden values from an independent float64 numpy transcription of the Mamba-1 math,
    /// on PyTorch-layout weights. Regenerate with `python3 scripts/mamba_reference.py`.
    #[test]
    fn matches_numpy_reference() {
        #[derive(serde::Deserialize)]
        struct Array {
            shape: Vec<usize>,
            data: Vec<f64>,
        }
        #[derive(serde::Deserialize)]
        struct Golden {
            weights: std::collections::BTreeMap<String, Array>,
            x: Array,
            y: Array,
        }
        let golden: Golden =
            serde_json::from_str(include_str!("../../../tests/fixtures/mamba_golden.json"))
                .unwrap();
        let device = device();
        let tensor = |a: &Array| {
            let data: Vec<f32> = a.data.iter().map(|&v| v as f32).collect();
            TensorData::new(data, a.shape.clone())
        };
        let w = |name: &str| tensor(&golden.weights[name]);
        let t1 = |name: &str| Param::from_tensor(Tensor::<1>::from_data(w(name), &device));
        // PyTorch Linear weights are [out, in]; Burn's are [in, out].
        let linear =
            |name: &str| Param::from_tensor(Tensor::<2>::from_data(w(name), &device).transpose());
        let mut block = MambaConfig::new(4)
            .with_d_state(3)
            .with_dt_rank(Some(2))
            .init(&device);
        block.in_proj.weight = linear("in_proj.weight");
        block.conv1d.weight =
            Param::from_tensor(Tensor::<3>::from_data(w("conv1d.weight"), &device));
        block.conv1d.bias = Some(t1("conv1d.bias"));
        block.x_proj.weight = linear("x_proj.weight");
        block.dt_proj.weight = linear("dt_proj.weight");
        block.dt_proj.bias = Some(t1("dt_proj.bias"));
        block.a_log = Param::from_tensor(Tensor::<2>::from_data(w("A_log"), &device));
        block.d = t1("D");
        block.out_proj.weight = linear("out_proj.weight");
        let x = Tensor::<3>::from_data(tensor(&golden.x), &device);
        let expected = tensor(&golden.y);
        for scan in [ScanKind::Prefix, ScanKind::Sequential, ScanKind::Fused] {
            block.scan = scan;
            block
                .forward(x.clone())
                .into_data()
                .assert_approx_eq::<f32>(&expected, Tolerance::rel_abs(1e-4, 1e-5));
        }
    }
}
