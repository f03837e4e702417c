//! Host kernels of the fused selective scan (paper Eqs. 1-2; Gu & Dao 2023 Alg. 2): the forward
//! recurrence and its hand-written reverse-time backward, on plain `f32` slices.
//!
//! ```text
//! forward, per batch row and channel c, state h ∈ ℝⁿ kept in cache:
//!   e_t = exp(Δ_t a_c)                 h_t = e_t ⊙ h_{t−1} + Δ_t x_t B_t
//!   y_t = ⟨h_t, C_t⟩ + D_c x_t
//! backward, t = l−1 … 0, g = ∂L/∂h_t (starts at ∂L/∂h_{l−1}, the final-state gradient):
//!   g += ∂y_t C_t                      ∂C_t += ∂y_t h_t          ∂D_c += ∂y_t x_t
//!   q = g ⊙ e_t ⊙ h_{t−1}  (= ∂L/∂(Δ_t a_c))
//!   ∂Δ_t = ⟨q, a_c⟩ + x_t ⟨g, B_t⟩     ∂a_c += Δ_t q
//!   ∂x_t = ∂y_t D_c + Δ_t ⟨g, B_t⟩     ∂B_t += Δ_t x_t g
//!   g ← g ⊙ e_t                        (∂L/∂h_{t−1}; after t = 0 it is ∂L/∂h₀)
//! ```
//!
//! Two optional stages of the Mamba mixer run inside the same pass (the model's default):
//! - `softplus`: the Δ input is the raw `dt_proj` output and `Δ = softplus(raw)` is taken per row
//!   on entry; the backward returns `∂raw = ∂Δ · σ(raw)`.
//! - `z`: the output is gated, `y ← y ⊙ SiLU(z)`; the backward takes the pre-gate `y` from its
//!   recompute, `∂y_pre = ∂y ⊙ SiLU(z)` and `∂z = ∂y ⊙ y_pre ⊙ σ(z)(1 + z(1 − σ(z)))`.
//!
//! One pass over Δ, x, B, C per batch row, the row's state in a state-major `[n, i]` buffer that
//! stays in cache, so that the inner loops run over the channels (long and vectorised, with B_t
//! and C_t broadcast and no horizontal sums but ∂B_t and ∂C_t) rather than over the n = 16
//! states of one channel; batch rows run in parallel (rayon). The op's tensors keep their
//! layout (h₀, h_last, A and their gradients `[…, i, n]`; each row transposes its own). The
//! backward recomputes the forward states of its row first (`[l+1, n, i]`, a few hundred kB)
//! rather than keeping them from the forward, so a training step holds no `[b, l, i, n]`
//! tensor at all. `exp` is a branch-free polynomial ([`exp_fast`], relative error < 2·10⁻⁷)
//! so that those loops vectorise; the decays are `2^(Δ · a log₂e)` ([`exp2_poly`]), which
//! needs no ln 2 reduction.
//!
//! Dimension legend: b batch, l length, i channels (d_inner), n state size.

use rayon::prelude::*;

/// Calls `$body::<true>(args…)` compiled for AVX-512 (16 lanes) where the CPU has it, else for
/// AVX2 + FMA where it has those, else `$body::<false>(args…)` for the portable x86-64 baseline
/// (4-wide SSE, no FMA): `$body` is an `#[inline(always)]` function generic over `FMA`, and
/// each build is a `#[target_feature]` wrapper that inlines it. [`simd_level`] picks the build
/// (`SGM_SIMD` caps it). Returns from the caller.
macro_rules! simd_dispatch {
    ($body:ident($($arg:ident: $ty:ty),* $(,)?)) => {{
        #[cfg(target_arch = "x86_64")]
        {
            $crate::kernels::kernel::simd_dispatch!(
                @build avx512, Avx512, "avx512f,avx2,fma", $body($($arg: $ty),*)
            );
            $crate::kernels::kernel::simd_dispatch!(
                @build avx2, Avx2, "avx2,fma", $body($($arg: $ty),*)
            );
        }
        $body::<false>($($arg),*)
    }};
    // The build `$name` of `$body` for the instructions `$features`, called when
    // `simd_level()` is `$level`.
    (@build $name:ident, $level:ident, $features:literal, $body:ident($($arg:ident: $ty:ty),*)) => {
        if $crate::kernels::kernel::simd_level() == $crate::kernels::kernel::SimdLevel::$level {
            #[target_feature(enable = $features)]
            #[allow(clippy::too_many_arguments)]
            fn $name($($arg: $ty),*) {
                $body::<true>($($arg),*)
            }
            // SAFETY: `$name` needs only the instructions `$features`, which `simd_level`
            // detected for `$level`.
            #[allow(unsafe_code)]
            return unsafe { $name($($arg),*) };
        }
    };
}
pub(crate) use simd_dispatch;

/// `fn $name(args…)`, a host kernel's entry point, and the generic body it dispatches to with
/// [`simd_dispatch`], `fn $body<const FMA: bool>(args…)` (inlined into each build), with the
/// arguments written once for both.
macro_rules! simd_fn {
    (
        $(#[$meta:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?)
        $(#[$body_meta:meta])* => fn $body:ident<const $fma:ident: bool> $block:block
    ) => {
        $(#[$meta])*
        $vis fn $name($($arg: $ty),*) {
            $crate::kernels::kernel::simd_dispatch!($body($($arg: $ty),*))
        }

        $(#[$body_meta])*
        #[inline(always)]
        fn $body<const $fma: bool>($($arg: $ty),*) $block
    };
}
pub(crate) use simd_fn;

/// Sizes of one scan.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ScanDims {
    /// Batch rows b.
    pub b: usize,
    /// Length l.
    pub l: usize,
    /// Channels i.
    pub i: usize,
    /// State size n.
    pub n: usize,
}

impl ScanDims {
    /// Floating-point operations of one forward: per state element `exp` (counted as 1), the
    /// decay product, the drive product and the readout product-sum.
    pub fn forward_flops(&self) -> u64 {
        (self.b * self.l * self.i * self.n) as u64 * 7
    }
}

/// The inputs of a scan as row-major slices; lengths must match [`ScanDims`].
#[derive(Debug, Clone, Copy)]
pub struct ScanSlices<'a> {
    /// `x` `[b, l, i]`.
    pub x: &'a [f32],
    /// Δ `[b, l, i]`.
    pub delta: &'a [f32],
    /// A `[i, n]`.
    pub a: &'a [f32],
    /// B `[b, l, n]`.
    pub b: &'a [f32],
    /// C `[b, l, n]`.
    pub c: &'a [f32],
    /// D `[i]`.
    pub d: &'a [f32],
    /// h₀ `[b, i, n]`; `None`: zeros, and no last state or ∂h₀ is made.
    pub h0: Option<&'a [f32]>,
    /// The gate z `[b, l, i]`: when given, the output is `y ⊙ SiLU(z)`.
    pub z: Option<&'a [f32]>,
    /// Whether `delta` is the raw pre-activation and Δ = softplus(delta).
    pub softplus: bool,
}

impl ScanSlices<'_> {
    fn check(&self, s: ScanDims) {
        let ScanDims { b, l, i, n } = s;
        for (name, len, want) in [
            ("x", self.x.len(), b * l * i),
            ("delta", self.delta.len(), b * l * i),
            ("a", self.a.len(), i * n),
            ("b", self.b.len(), b * l * n),
            ("c", self.c.len(), b * l * n),
            ("d", self.d.len(), i),
            ("h0", self.h0.map_or(b * i * n, <[f32]>::len), b * i * n),
            ("z", self.z.map_or(b * l * i, <[f32]>::len), b * l * i),
        ] {
            assert_eq!(
                len, want,
                "fused scan: `{name}` has {len} elements, {s:?} needs {want}"
            );
        }
    }

    /// This row's Δ `[l, i]` into `out`: the input's slice, or softplus of it.
    fn row_delta_into(&self, s: ScanDims, row: usize, out: &mut [f32]) {
        let raw = &self.delta[rows_of(s, row)];
        if self.softplus {
            softplus_into(raw, out);
        } else {
            out.copy_from_slice(raw);
        }
    }
}

/// Gradients of every scan input, laid out as [`ScanSlices`].
#[derive(Debug, Clone, PartialEq)]
pub struct ScanGrads {
    /// ∂x `[b, l, i]`.
    pub x: Vec<f32>,
    /// ∂Δ `[b, l, i]` (with respect to the raw input when [`ScanSlices::softplus`]).
    pub delta: Vec<f32>,
    /// ∂A `[i, n]`.
    pub a: Vec<f32>,
    /// ∂B `[b, l, n]`.
    pub b: Vec<f32>,
    /// ∂C `[b, l, n]`.
    pub c: Vec<f32>,
    /// ∂D `[i]`.
    pub d: Vec<f32>,
    /// ∂h₀ `[b, i, n]`; empty without h₀.
    pub h0: Vec<f32>,
    /// ∂z `[b, l, i]`; empty without a gate.
    pub z: Vec<f32>,
}

/// `eˣ` without branches or table lookups, so that loops over it vectorise: `x = k ln 2 + r`
/// with `|r| ≤ ln 2 / 2`, a degree-7 Taylor polynomial for `eʳ` (truncation < 2·10⁻⁸
/// relative) and `2ᵏ` assembled in the exponent bits. Inputs are clamped to [−87, 88], so the
/// result never is a subnormal or infinite (`e⁻⁸⁷ ≈ 1.6·10⁻³⁸`, where the reference gives ≤ that).
pub fn exp_fast(x: f32) -> f32 {
    exp_poly::<false>(x)
}

/// `σ(x)` on [`exp_poly`], for callers compiled with FMA (`FMA`) or without.
#[inline(always)]
pub(crate) fn sigmoid_poly<const FMA: bool>(x: f32) -> f32 {
    1.0 / (1.0 + exp_poly::<FMA>(-x))
}

/// `y ← y ⊙ SiLU(z)` element-wise (the mixer's gate), compiled for the widest of AVX-512 and
/// AVX2 + FMA the CPU has.
pub(crate) fn gate_in_place(y: &mut [f32], z: &[f32]) {
    #[inline(always)]
    fn body<const FMA: bool>(y: &mut [f32], z: &[f32]) {
        for (y, &z) in y.iter_mut().zip(z) {
            *y *= z * sigmoid_poly::<FMA>(z);
        }
    }
    simd_dispatch!(body(y: &mut [f32], z: &[f32]))
}

/// `σ(x) = 1 / (1 + e⁻ˣ)` on [`exp_fast`].
#[inline(always)]
pub(crate) fn sigmoid_fast(x: f32) -> f32 {
    1.0 / (1.0 + exp_fast(-x))
}

/// `out = softplus(raw) = ln(1 + e^raw)` element-wise, stable for any value: `max(x, 0) +
/// ln(1 + u)` with `u = e^{−|x|} ∈ (0, 1]` (equal to Burn's `softplus`, which switches to the
/// identity above 20, to within f32 rounding). Branch-free ([`ln_1p_unit`]), and compiled for
/// AVX2 + FMA where the CPU has them, so that it runs 8 lanes wide; the forward and the
/// backward's recompute call it alike.
fn softplus_into(raw: &[f32], out: &mut [f32]) {
    #[inline(always)]
    fn body<const FMA: bool>(raw: &[f32], out: &mut [f32]) {
        for (o, &v) in out.iter_mut().zip(raw) {
            *o = v.max(0.0) + ln_1p_unit(exp_poly::<FMA>(-v.abs()));
        }
    }
    simd_dispatch!(body(raw: &[f32], out: &mut [f32]))
}

/// `ln(1 + u)` for `u ∈ [0, 1]` without a libm call: `2 atanh(s)` with `s = u / (2 + u) ≤ 1/3`
/// (exact in `u`, no `1 + u` rounding), as its odd series to `s¹³`; the first dropped term is
/// `2 s¹⁵ / 15 < 10⁻⁸`, and for small `u` the error shrinks with `s¹⁵`.
#[inline(always)]
fn ln_1p_unit(u: f32) -> f32 {
    let s = u / (2.0 + u);
    let s2 = s * s;
    let mut p: f32 = 2.0 / 13.0;
    for coef in [2.0 / 11.0, 2.0 / 9.0, 2.0 / 7.0, 2.0 / 5.0, 2.0 / 3.0, 2.0] {
        p = p * s2 + coef;
    }
    s * p
}

/// `a·b + c`, fused (one rounding, one instruction) where the caller is compiled for FMA.
#[inline(always)]
fn madd<const FMA: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FMA { a.mul_add(b, c) } else { a * b + c }
}

/// [`exp_fast`]'s body; `FMA` only where the code is compiled with the `fma` target feature
/// (elsewhere `mul_add` would be a libm call).
#[inline(always)]
fn exp_poly<const FMA: bool>(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    // ln 2 split so that k·LN2_HI is exact for |k| < 2⁹.
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    // 1.5·2²³: adding it rounds to an integer and leaves that integer in the low mantissa bits.
    const SHIFTER: f32 = 12_582_912.0;
    let x = x.clamp(-87.0, 88.0);
    let shifted = madd::<FMA>(x, LOG2E, SHIFTER);
    let k = shifted - SHIFTER;
    let r = madd::<FMA>(k, -LN2_LO, madd::<FMA>(k, -LN2_HI, x));
    let mut p: f32 = 1.0 / 5040.0;
    for coef in [
        1.0 / 720.0,
        1.0 / 120.0,
        1.0 / 24.0,
        1.0 / 6.0,
        0.5,
        1.0,
        1.0,
    ] {
        p = madd::<FMA>(p, r, coef);
    }
    // shifted's bits are SHIFTER's plus k (two's complement in the low mantissa bits).
    let k_bits = shifted.to_bits().wrapping_sub(SHIFTER.to_bits());
    let scale = f32::from_bits(k_bits.wrapping_add(127) << 23);
    p * scale
}

/// `2ˣ` as [`exp_poly`] takes `eˣ`, for the scan's decays, whose rates carry the `log₂e`
/// ([`decay_rates`]): `x = k + r` with `|r| ≤ 1/2` is exact (no ln 2 to split), a degree-6
/// minimax polynomial for `2ʳ` (its own error < 2·10⁻⁹ relative; the result is within f32
/// rounding, < 2·10⁻⁷), `2ᵏ` in the exponent bits: 6 multiply-adds per state element where
/// `exp_poly` takes 10. Inputs are clamped to [−125, 127], so the result never is a subnormal
/// or infinite.
#[inline(always)]
fn exp2_poly<const FMA: bool>(x: f32) -> f32 {
    // 1.5·2²³: adding it rounds to an integer and leaves that integer in the low mantissa bits.
    const SHIFTER: f32 = 12_582_912.0;
    let x = x.clamp(-125.0, 127.0);
    let shifted = x + SHIFTER;
    let k = shifted - SHIFTER;
    let r = x - k;
    let mut p: f32 = EXP2_MINIMAX[0];
    for &coef in &EXP2_MINIMAX[1..] {
        p = madd::<FMA>(p, r, coef);
    }
    // shifted's bits are SHIFTER's plus k; SHIFTER's shifted by 23 vanish (mod 2³²), leaving k
    // in the exponent field.
    let scale = f32::from_bits((shifted.to_bits() << 23).wrapping_add(127 << 23));
    p * scale
}

/// `2ʳ ≈ Σ cⱼ rʲ` on `[−1/2, 1/2]`, highest degree first: the minimax (Remez) polynomial of
/// degree 6 for the relative error (its linear coefficient, 0.693 147 206, rounds to ln 2 in
/// f32).
const EXP2_MINIMAX: [f32; 7] = [
    1.534_581_2e-4,
    1.339_993_1e-3,
    9.618_489e-3,
    5.550_328_8e-2,
    0.240_226_47,
    std::f32::consts::LN_2,
    1.0,
];

/// Forward scan: writes `y` `[b, l, i]` and, when given, the last states `h_last`
/// `[b, i, n]`.
pub fn scan_forward(s: ScanDims, inp: ScanSlices<'_>, y: &mut [f32], h_last: Option<&mut [f32]>) {
    inp.check(s);
    let ScanDims { b, l, i, n } = s;
    assert_eq!(y.len(), b * l * i, "fused scan: y");
    let h_rows: Vec<Option<&mut [f32]>> = match h_last {
        Some(h) => {
            assert_eq!(h.len(), b * i * n, "fused scan: h_last");
            h.chunks_mut(i * n).map(Some).collect()
        }
        None => (0..b).map(|_| None).collect(),
    };
    let a2_ni = decay_rates(inp.a, i, n);
    y.par_chunks_mut(l * i)
        .zip(h_rows)
        .enumerate()
        .for_each_init(
            // Δ and the state of a row, reused by the rows one rayon job runs.
            || (vec![0.0; l * i], vec![0.0; n * i]),
            |(delta, h_ni), (row, (y, h))| {
                inp.row_delta_into(s, row, delta);
                match inp.h0 {
                    Some(h0) => state_major_into(&h0[row * i * n..(row + 1) * i * n], i, n, h_ni),
                    None => h_ni.fill(0.0),
                }
                forward_row(s, &inp, &a2_ni, delta, row, h_ni, y, None);
                if let Some(h) = h {
                    transpose_into(h_ni, n, i, h);
                }
                if let Some(z) = inp.z {
                    gate_in_place(y, &z[rows_of(s, row)]);
                }
            },
        );
}

/// The builds of the host kernels (scan, conv, mixer stages), narrowest first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum SimdLevel {
    /// The portable build: x86-64 v1 (4-wide SSE, no FMA), and every other architecture.
    Portable,
    /// AVX2 + FMA (8 lanes).
    Avx2,
    /// AVX-512F (16 lanes).
    Avx512,
}

crate::config_enum!(SimdLevel { Portable => "portable", Avx2 => "avx2", Avx512 => "avx512" });

impl SimdLevel {
    /// The environment variable that caps the build: `portable`, `avx2` or `avx512`, so that
    /// one machine can run (and CI can test) every build narrower than its widest.
    pub const ENV: &str = "SGM_SIMD";

    /// The level a [`Self::ENV`] value names.
    pub fn parse(value: &str) -> Result<Self, String> {
        [Self::Portable, Self::Avx2, Self::Avx512]
            .into_iter()
            .find(|l| l.name() == value.trim().to_ascii_lowercase())
            .ok_or_else(|| format!("{}={value:?}: expected portable, avx2 or avx512", Self::ENV))
    }

    /// The widest build this CPU can run (std caches the detection).
    pub fn detected() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::is_x86_feature_detected as has;
            if has!("avx2") && has!("fma") {
                return if has!("avx512f") {
                    Self::Avx512
                } else {
                    Self::Avx2
                };
            }
        }
        Self::Portable
    }

    /// The cap the environment asks for: [`Self::ENV`], else `avx2` when `SGM_NO_AVX512` is
    /// set (its older spelling), else none.
    pub fn from_env() -> Result<Option<Self>, String> {
        match std::env::var(Self::ENV) {
            Ok(v) => Self::parse(&v).map(Some),
            Err(std::env::VarError::NotPresent) => {
                Ok(std::env::var_os("SGM_NO_AVX512").map(|_| Self::Avx2))
            }
            Err(e) => Err(format!("{}: {e}", Self::ENV)),
        }
    }
}

/// The build every host kernel runs: the widest this CPU has, capped by [`SimdLevel::ENV`].
/// Read once per process. A value it cannot read is reported once on stderr and ignored (the
/// kernels have no caller to return an error to); `tests::the_build_is_the_one_sgm_simd_asks_for`
/// fails on it, so a CI step that asks for a build cannot run another.
pub fn simd_level() -> SimdLevel {
    static LEVEL: std::sync::OnceLock<SimdLevel> = std::sync::OnceLock::new();
    *LEVEL.get_or_init(|| {
        let detected = SimdLevel::detected();
        match SimdLevel::from_env() {
            Ok(cap) => cap.map_or(detected, |c| c.min(detected)),
            Err(e) => {
                eprintln!(
                    "warning: {e}; the kernels run their {} build",
                    detected.name()
                );
                detected
            }
        }
    })
}

/// States and decays of one row for the backward, state-major: `[l+1, n, i]` and `[l, n, i]`.
type RowStates<'a> = Option<(&'a mut [f32], &'a mut [f32])>;

simd_fn! {
    /// One batch row of the forward, compiled for AVX2 + FMA when the CPU has them (the portable
    /// build targets x86-64 v1, where the state loops get 4-wide SSE and no FMA).
    #[allow(clippy::too_many_arguments)]
    fn forward_row(
        s: ScanDims,
        inp: &ScanSlices<'_>,
        a2_ni: &[f32],
        delta: &[f32],
        row: usize,
        h: &mut [f32],
        y: &mut [f32],
        states: RowStates<'_>,
    )
    /// One batch row, state-major: the loops run over the i channels (long, vectorised, no
    /// horizontal sums) with B_t and C_t broadcast, rather than over the n = 16 states of each
    /// channel. Δ is the row's `[l, i]` (after softplus where that applies), `a2_ni` is Aᵀ·log₂e
    /// `[n, i]` ([`decay_rates`]), the output is the one before the gate: `h` `[n, i]` holds h₀
    /// on entry and h_{l−1} on exit; when `states` is given it receives `[h₀, h₁, …, h_{l−1}]`
    /// `[l+1, n, i]` and the decays `[l, n, i]` for the backward.
    #[allow(clippy::too_many_arguments)]
    => fn forward_row_impl<const FMA: bool> {
        let mut states = states;
        let ScanDims { b: _, l, i, n } = s;
        if let Some((hs, _)) = states.as_mut() {
            hs[..n * i].copy_from_slice(h);
        }
        let mut drive = vec![0.0f32; i];
        for t in 0..l {
            let at = (row * l + t) * i;
            let x_t = &inp.x[at..at + i];
            let dt_t = &delta[t * i..(t + 1) * i];
            let bn = (row * l + t) * n;
            let y_t = &mut y[t * i..(t + 1) * i];
            for (((dr, yv), &dt), (&xv, &d)) in drive
                .iter_mut()
                .zip(y_t.iter_mut())
                .zip(dt_t)
                .zip(x_t.iter().zip(inp.d))
            {
                *dr = dt * xv;
                *yv = d * xv;
            }
            for k in 0..n {
                let (bk, ck) = (inp.b[bn + k], inp.c[bn + k]);
                let a_k = &a2_ni[k * i..(k + 1) * i];
                let h_k = &mut h[k * i..(k + 1) * i];
                match states.as_mut() {
                    None => {
                        for ((((h, yv), &a), &dt), &dr) in h_k
                            .iter_mut()
                            .zip(y_t.iter_mut())
                            .zip(a_k)
                            .zip(dt_t)
                            .zip(&drive)
                        {
                            *h = madd::<FMA>(exp2_poly::<FMA>(dt * a), *h, dr * bk);
                            *yv = madd::<FMA>(*h, ck, *yv);
                        }
                    }
                    Some((hs, es)) => {
                        // The same update, keeping each decay and the new state for the backward.
                        let e_k = &mut es[(t * n + k) * i..(t * n + k + 1) * i];
                        for (((((h, e), yv), &a), &dt), &dr) in h_k
                            .iter_mut()
                            .zip(e_k.iter_mut())
                            .zip(y_t.iter_mut())
                            .zip(a_k)
                            .zip(dt_t)
                            .zip(&drive)
                        {
                            *e = exp2_poly::<FMA>(dt * a);
                            *h = madd::<FMA>(*e, *h, dr * bk);
                            *yv = madd::<FMA>(*h, ck, *yv);
                        }
                        hs[((t + 1) * n + k) * i..((t + 1) * n + k + 1) * i].copy_from_slice(h_k);
                    }
                }
            }
        }
    }
}

/// Aᵀ·log₂e `[n, i]` from A `[i, n]`: the forward scan takes `e = exp(Δ a) = 2^(Δ · a log₂e)`
/// ([`exp2_poly`]), with the `log₂e` paid once per rate rather than once per state element.
fn decay_rates(a: &[f32], i: usize, n: usize) -> Vec<f32> {
    let mut a2 = transpose(a, i, n);
    for v in &mut a2 {
        *v = (*v as f64 * std::f64::consts::LOG2_E) as f32;
    }
    a2
}

/// `v` `[rows, cols]` row-major as `[cols, rows]`.
pub(crate) fn transpose(v: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut out = vec![0.0; v.len()];
    transpose_into(v, rows, cols, &mut out);
    out
}

/// `v` `[rows, cols]` row-major written as `[cols, rows]` into `out`.
fn transpose_into(v: &[f32], rows: usize, cols: usize, out: &mut [f32]) {
    debug_assert_eq!(v.len(), rows * cols);
    debug_assert_eq!(out.len(), rows * cols);
    for r in 0..rows {
        for c in 0..cols {
            out[c * rows + r] = v[r * cols + c];
        }
    }
}

/// A row's state `[i, n]` as `[n, i]` into `out`; an all-zero state (the usual h₀, and ∂h_last
/// when the final state is unused) is a fill rather than a transpose.
fn state_major_into(v: &[f32], i: usize, n: usize, out: &mut [f32]) {
    if v.iter().all(|&x| x == 0.0) {
        out.fill(0.0);
    } else {
        transpose_into(v, i, n, out);
    }
}

/// Rows per block of the backward: at most 64 blocks, each summing its rows' ∂A and ∂D in one
/// partial, and the partials summed in block order, so that the result does not depend on the
/// thread count.
fn rows_per_block(b: usize) -> usize {
    b.div_ceil(64).max(1)
}

/// A, state-major `[n, i]`, for the backward's ∂Δ and ∂A, and its [`decay_rates`] for the
/// recompute.
#[derive(Clone, Copy)]
struct Rates<'a> {
    a: &'a [f32],
    a2: &'a [f32],
}

/// One row's part of the backward's outputs.
struct RowOut<'a> {
    x: &'a mut [f32],
    delta: &'a mut [f32],
    b: &'a mut [f32],
    c: &'a mut [f32],
    h0: Option<&'a mut [f32]>,
    z: Option<&'a mut [f32]>,
}

/// The gradients flowing into the scan: ∂y `[b, l, i]` and ∂h_last `[b, i, n]` (`None`:
/// zeros).
#[derive(Clone, Copy)]
struct Upstream<'a> {
    dy: &'a [f32],
    dh_last: Option<&'a [f32]>,
}

/// A block's scratch, reused by its rows, and its partial sums of ∂A (state-major) and ∂D.
#[derive(Default)]
struct BlockState {
    /// States `[l+1, n, i]` and decays `[l, n, i]` of the row's recompute.
    hs: Vec<f32>,
    es: Vec<f32>,
    /// The state `[n, i]` and ∂L/∂h `[n, i]`.
    h: Vec<f32>,
    g: Vec<f32>,
    /// Δ, the pre-gate output and ∂y_pre, `[l, i]`.
    delta: Vec<f32>,
    y: Vec<f32>,
    dy_pre: Vec<f32>,
    /// Per-channel temporaries `[i]`.
    dtx: Vec<f32>,
    qa: Vec<f32>,
    gb: Vec<f32>,
    /// ∂A `[n, i]` and ∂D `[i]` of the block's rows.
    da_ni: Vec<f32>,
    dd: Vec<f32>,
}

impl BlockState {
    /// This thread's block buffers sized for `s`, with ∂A and ∂D zeroed: the large ones (the
    /// recompute's states and decays, `[l+1, n, i]` and `[l, n, i]`, over 600 kB at the paper
    /// preset's cycle) are kept per thread between calls rather than allocated and zeroed per
    /// block, since every element of them is written before it is read.
    fn take(s: ScanDims) -> Self {
        let ScanDims { l, i, n, .. } = s;
        let mut st = BLOCK_STATE.take().unwrap_or_default();
        for (buf, len) in [
            (&mut st.hs, (l + 1) * n * i),
            (&mut st.es, l * n * i),
            (&mut st.h, n * i),
            (&mut st.g, n * i),
            (&mut st.delta, l * i),
            (&mut st.y, l * i),
            (&mut st.dy_pre, l * i),
            (&mut st.dtx, i),
            (&mut st.qa, i),
            (&mut st.gb, i),
        ] {
            buf.resize(len, 0.0);
        }
        st.da_ni = vec![0.0; n * i];
        st.dd = vec![0.0; i];
        st
    }

    /// Hands the buffers back to this thread, less the partial sums (moved out).
    fn give_back(self) {
        BLOCK_STATE.set(Some(self));
    }
}

thread_local! {
    static BLOCK_STATE: std::cell::Cell<Option<BlockState>> = const { std::cell::Cell::new(None) };
}

/// Backward scan: the gradients of every input given `dy` `[b, l, i]` and `dh_last` `[b, i, n]`
/// (the gradient of the final state output; `None` when it is unused). ∂h₀ is computed when
/// the scan has an h₀. Rows run in parallel in blocks ([`rows_per_block`]), each row writing
/// its part of the outputs in place.
pub fn scan_backward(
    s: ScanDims,
    inp: ScanSlices<'_>,
    dy: &[f32],
    dh_last: Option<&[f32]>,
) -> ScanGrads {
    inp.check(s);
    let ScanDims { b, l, i, n } = s;
    assert_eq!(dy.len(), b * l * i, "fused scan: dy");
    if let Some(dh) = dh_last {
        assert_eq!(dh.len(), b * i * n, "fused scan: dh_last");
    }
    let a_ni = transpose(inp.a, i, n);
    let a2_ni = decay_rates(inp.a, i, n);
    let rates = Rates {
        a: &a_ni,
        a2: &a2_ni,
    };
    let up = Upstream { dy, dh_last };
    let mut grads = ScanGrads {
        x: vec![0.0; b * l * i],
        delta: vec![0.0; b * l * i],
        a: Vec::new(),
        b: vec![0.0; b * l * n],
        c: vec![0.0; b * l * n],
        d: Vec::new(),
        h0: vec![0.0; if inp.h0.is_some() { b * i * n } else { 0 }],
        z: vec![0.0; if inp.z.is_some() { b * l * i } else { 0 }],
    };
    let per = rows_per_block(b);
    let mut blocks: Vec<Vec<RowOut<'_>>> = Vec::with_capacity(b.div_ceil(per));
    {
        let mut xs = grads.x.chunks_mut(l * i);
        let mut ds = grads.delta.chunks_mut(l * i);
        let mut bs = grads.b.chunks_mut(l * n);
        let mut cs = grads.c.chunks_mut(l * n);
        let mut hs = grads.h0.chunks_mut(i * n);
        let mut zs = grads.z.chunks_mut(l * i);
        for row in 0..b {
            if row % per == 0 {
                blocks.push(Vec::with_capacity(per));
            }
            let out = RowOut {
                x: xs.next().expect("x rows"),
                delta: ds.next().expect("delta rows"),
                b: bs.next().expect("b rows"),
                c: cs.next().expect("c rows"),
                h0: hs.next(),
                z: zs.next(),
            };
            blocks.last_mut().expect("a block").push(out);
        }
    }
    let partials: Vec<(Vec<f32>, Vec<f32>)> = blocks
        .into_par_iter()
        .enumerate()
        .map(|(block, rows)| {
            let mut st = BlockState::take(s);
            for (k, out) in rows.into_iter().enumerate() {
                backward_row(s, &inp, rates, block * per + k, up, out, &mut st);
            }
            let partial = (std::mem::take(&mut st.da_ni), std::mem::take(&mut st.dd));
            st.give_back();
            partial
        })
        .collect();
    let mut da_ni = vec![0.0; n * i];
    let mut dd = vec![0.0; i];
    for (pa, pd) in partials {
        for (acc, v) in da_ni.iter_mut().zip(&pa) {
            *acc += v;
        }
        for (acc, v) in dd.iter_mut().zip(&pd) {
            *acc += v;
        }
    }
    grads.a = transpose(&da_ni, n, i);
    grads.d = dd;
    grads
}

simd_fn! {
    /// One batch row of the backward, dispatched like [`forward_row`].
    fn backward_row(
        s: ScanDims,
        inp: &ScanSlices<'_>,
        rates: Rates<'_>,
        row: usize,
        up: Upstream<'_>,
        out: RowOut<'_>,
        st: &mut BlockState,
    )
    /// One batch row of the backward, state-major as [`forward_row_impl`]: per step t and state
    /// k one vectorised pass over the channels, in groups of [`LANES`], that also takes the two
    /// sums over channels (∂B_t, ∂C_t) in as many partial sums and carries g back through the
    /// decay (one pass where there were four, each reading g again). Writes the row's ∂x, ∂Δ,
    /// ∂B, ∂C, ∂h₀ (and ∂z) into `out` and adds its ∂A, ∂D to the block's.
    => fn backward_row_impl<const FMA: bool> {
        let ScanDims { b: _, l, i, n } = s;
        let BlockState {
            hs,
            es,
            h,
            g,
            delta,
            y,
            dy_pre,
            dtx,
            qa,
            gb,
            da_ni,
            dd,
        } = st;
        // Recompute this row's Δ, states h₀ … h_{l−1}, decays and pre-gate output.
        inp.row_delta_into(s, row, delta);
        match inp.h0 {
            Some(h0) => state_major_into(&h0[row * i * n..(row + 1) * i * n], i, n, h),
            None => h.fill(0.0),
        }
        forward_row_impl::<FMA>(s, inp, rates.a2, delta, row, h, y, Some((hs, es)));
        let a_ni = rates.a;
        // Through the gate: ∂y_pre and ∂z.
        let rows = rows_of(s, row);
        let dy: &[f32] = match (inp.z, out.z) {
            (Some(z), Some(dz)) => {
                for (((p, dz), (&gv, &zv)), &yv) in dy_pre
                    .iter_mut()
                    .zip(dz.iter_mut())
                    .zip(up.dy[rows.clone()].iter().zip(&z[rows]))
                    .zip(y.iter())
                {
                    let sig = sigmoid_fast(zv);
                    *p = gv * zv * sig;
                    *dz = gv * yv * sig * (1.0 + zv * (1.0 - sig));
                }
                dy_pre
            }
            _ => &up.dy[rows],
        };

        // g = ∂L/∂h, state-major [n, i]; ∂A accumulated as [n, i].
        match up.dh_last {
            Some(dh) => state_major_into(&dh[row * i * n..(row + 1) * i * n], i, n, g),
            None => g.fill(0.0),
        }
        for t in (0..l).rev() {
            let at = t * i;
            let x_t = &inp.x[row * l * i + at..row * l * i + at + i];
            let dt_t = &delta[at..at + i];
            let dy_t = &dy[at..at + i];
            let bn = (row * l + t) * n;
            for ((d, &x), &dt) in dtx.iter_mut().zip(x_t).zip(dt_t) {
                *d = dt * x;
            }
            qa.fill(0.0);
            gb.fill(0.0);
            for k in 0..n {
                let (bk, ck) = (inp.b[bn + k], inp.c[bn + k]);
                let off = (t * n + k) * i;
                let e_k = &es[off..off + i];
                let h_prev = &hs[off..off + i];
                let h_t = &hs[off + n * i..off + n * i + i];
                let a_k = &a_ni[k * i..(k + 1) * i];
                let g_k = &mut g[k * i..(k + 1) * i];
                let da_k = &mut da_ni[k * i..(k + 1) * i];
                // One pass over the channels: g ← ∂L/∂h_t; q = g ⊙ e_t ⊙ h_{t−1}; the per-channel
                // accumulations; the two sums over channels, ∂B_t = ⟨Δx, g⟩ and ∂C_t = ⟨∂y, h_t⟩,
                // in [`LANES`] partial sums; and g ← g ⊙ e_t (∂L/∂h_{t−1}).
                let mut sum_b = [0.0f32; LANES];
                let mut sum_c = [0.0f32; LANES];
                let groups = i / LANES;
                for group in 0..groups {
                    let at = group * LANES..(group + 1) * LANES;
                    // The written streams as local arrays, so that the compiler sees no aliasing
                    // and vectorises the group.
                    let mut g = lanes(&g_k[at.clone()]);
                    let mut da = lanes(&da_k[at.clone()]);
                    let mut q_a = lanes(&qa[at.clone()]);
                    let mut g_b = lanes(&gb[at.clone()]);
                    let (dyv, e, hp, ht) = (
                        lanes(&dy_t[at.clone()]),
                        lanes(&e_k[at.clone()]),
                        lanes(&h_prev[at.clone()]),
                        lanes(&h_t[at.clone()]),
                    );
                    let (a, dt, dx) = (
                        lanes(&a_k[at.clone()]),
                        lanes(&dt_t[at.clone()]),
                        lanes(&dtx[at.clone()]),
                    );
                    for j in 0..LANES {
                        let gv = madd::<FMA>(dyv[j], ck, g[j]);
                        let q = gv * e[j] * hp[j];
                        da[j] = madd::<FMA>(dt[j], q, da[j]);
                        q_a[j] = madd::<FMA>(q, a[j], q_a[j]);
                        g_b[j] = madd::<FMA>(gv, bk, g_b[j]);
                        sum_b[j] = madd::<FMA>(dx[j], gv, sum_b[j]);
                        sum_c[j] = madd::<FMA>(dyv[j], ht[j], sum_c[j]);
                        g[j] = gv * e[j];
                    }
                    g_k[at.clone()].copy_from_slice(&g);
                    da_k[at.clone()].copy_from_slice(&da);
                    qa[at.clone()].copy_from_slice(&q_a);
                    gb[at].copy_from_slice(&g_b);
                }
                let (mut tail_b, mut tail_c) = (0.0f32, 0.0f32);
                for c in groups * LANES..i {
                    let gv = madd::<FMA>(dy_t[c], ck, g_k[c]);
                    let q = gv * e_k[c] * h_prev[c];
                    da_k[c] = madd::<FMA>(dt_t[c], q, da_k[c]);
                    qa[c] = madd::<FMA>(q, a_k[c], qa[c]);
                    gb[c] = madd::<FMA>(gv, bk, gb[c]);
                    tail_b = madd::<FMA>(dtx[c], gv, tail_b);
                    tail_c = madd::<FMA>(dy_t[c], h_t[c], tail_c);
                    g_k[c] = gv * e_k[c];
                }
                out.b[t * n + k] = sum_b.iter().sum::<f32>() + tail_b;
                out.c[t * n + k] = sum_c.iter().sum::<f32>() + tail_c;
            }
            for c in 0..i {
                out.delta[at + c] = x_t[c] * gb[c] + qa[c];
                out.x[at + c] = dy_t[c] * inp.d[c] + dt_t[c] * gb[c];
                dd[c] += dy_t[c] * x_t[c];
            }
        }
        if inp.softplus {
            // ∂raw = ∂Δ · softplus'(raw) = ∂Δ · σ(raw).
            for (d, &raw) in out.delta.iter_mut().zip(&inp.delta[rows_of(s, row)]) {
                *d *= sigmoid_fast(raw);
            }
        }
        if let Some(dh0) = out.h0 {
            transpose_into(g, n, i, dh0);
        }
    }
}

/// Channels per group of the backward's fused pass: one AVX-512 register, two AVX2 ones; as
/// many partial sums of ∂B_t and ∂C_t.
const LANES: usize = 16;

/// A group of [`LANES`] channels as an array.
#[inline(always)]
fn lanes(v: &[f32]) -> [f32; LANES] {
    let mut out = [0.0; LANES];
    out.copy_from_slice(v);
    out
}

/// The element range of batch row `row` in a `[b, l, i]` tensor.
fn rows_of(s: ScanDims, row: usize) -> std::ops::Range<usize> {
    row * s.l * s.i..(row + 1) * s.l * s.i
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A literal f64 recurrence, independent of the kernels above.
    fn reference(s: ScanDims, inp: &ScanSlices<'_>) -> (Vec<f64>, Vec<f64>) {
        let ScanDims { b, l, i, n } = s;
        let mut y = vec![0.0; b * l * i];
        let mut h: Vec<f64> = match inp.h0 {
            Some(h0) => h0.iter().map(|&v| v as f64).collect(),
            None => vec![0.0; b * i * n],
        };
        for r in 0..b {
            for t in 0..l {
                for c in 0..i {
                    let at = (r * l + t) * i + c;
                    let (raw, xv) = (inp.delta[at] as f64, inp.x[at] as f64);
                    let dt = match inp.softplus {
                        true => raw.exp().ln_1p(),
                        false => raw,
                    };
                    let mut acc = 0.0;
                    for k in 0..n {
                        let hk = &mut h[(r * i + c) * n + k];
                        let bn = (r * l + t) * n + k;
                        *hk =
                            (dt * inp.a[c * n + k] as f64).exp() * *hk + dt * xv * inp.b[bn] as f64;
                        acc += *hk * inp.c[bn] as f64;
                    }
                    y[at] = acc + inp.d[c] as f64 * xv;
                    if let Some(z) = inp.z {
                        let z = z[at] as f64;
                        y[at] *= z / (1.0 + (-z).exp());
                    }
                }
            }
        }
        (y, h)
    }

    /// Deterministic pseudo-random values in [lo, hi) (a small LCG: no RNG dependency).
    fn values(len: usize, seed: u64, lo: f32, hi: f32) -> Vec<f32> {
        let mut state = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
        (0..len)
            .map(|_| {
                state = state
                    .wrapping_mul(6_364_136_223_846_793_005)
                    .wrapping_add(1_442_695_040_888_963_407);
                lo + (hi - lo) * ((state >> 40) as f32 / (1u64 << 24) as f32)
            })
            .collect()
    }

    struct Owned {
        x: Vec<f32>,
        delta: Vec<f32>,
        a: Vec<f32>,
        b: Vec<f32>,
        c: Vec<f32>,
        d: Vec<f32>,
        h0: Vec<f32>,
        z: Option<Vec<f32>>,
        softplus: bool,
    }

    impl Owned {
        fn new(s: ScanDims) -> Self {
            let ScanDims { b, l, i, n } = s;
            Self {
                x: values(b * l * i, 1, -1.0, 1.0),
                delta: values(b * l * i, 2, 0.001, 0.5),
                z: None,
                softplus: false,
                a: values(i * n, 3, -4.0, -0.1),
                b: values(b * l * n, 4, -1.0, 1.0),
                c: values(b * l * n, 5, -1.0, 1.0),
                d: values(i, 6, -1.0, 1.0),
                h0: values(b * i * n, 7, -1.0, 1.0),
            }
        }

        fn slices(&self) -> ScanSlices<'_> {
            ScanSlices {
                x: &self.x,
                delta: &self.delta,
                a: &self.a,
                b: &self.b,
                c: &self.c,
                d: &self.d,
                h0: Some(&self.h0),
                z: self.z.as_deref(),
                softplus: self.softplus,
            }
        }

        /// The mixer's case: a raw Δ around the dt bias (softplus inside) and a gate.
        fn gated(s: ScanDims) -> Self {
            let mut own = Self::new(s);
            own.delta = values(s.b * s.l * s.i, 10, -6.0, 1.0);
            own.z = Some(values(s.b * s.l * s.i, 11, -3.0, 3.0));
            own.softplus = true;
            own
        }
    }

    #[test]
    fn softplus_and_sigmoid_match_std() {
        let xs: Vec<f32> = (0..=4000)
            .map(|k| -100.0 + 200.0 * k as f32 / 4000.0)
            .collect();
        // The row version (AVX2 + FMA where the CPU has them), on a length that is no multiple
        // of 8.
        let mut row = vec![0.0; xs.len()];
        softplus_into(&xs, &mut row);
        for (&x, &from_row) in xs.iter().zip(&row) {
            let xd = x as f64;
            let want = if xd > 30.0 { xd } else { xd.exp().ln_1p() };
            // Relative, since Δ = softplus(raw) is 10⁻³ and below at the model's init; below
            // x = −87 exp_fast stops at e⁻⁸⁷ ≈ 1.6·10⁻³⁸.
            let mut one = [0.0f32];
            softplus_into(&[x], &mut one);
            for (got, what) in [(one[0] as f64, "one"), (from_row as f64, "row")] {
                assert!(
                    (got - want).abs() <= 2e-6 * want + 1e-37,
                    "{what}({x}): {got} vs {want}"
                );
            }
            let sig = 1.0 / (1.0 + (-xd).exp());
            assert!(((sigmoid_fast(x) as f64) - sig).abs() <= 1e-6, "σ({x})");
        }
    }

    #[test]
    fn exp_fast_matches_std() {
        let mut worst = 0.0f64;
        for k in 0..=200_000 {
            let x = -87.0 + 175.0 * k as f32 / 200_000.0;
            let (got, want) = (exp_fast(x) as f64, (x as f64).exp());
            worst = worst.max(((got - want) / want).abs());
        }
        assert!(worst < 2e-7, "worst relative error {worst:e}");
        assert_eq!(exp_fast(0.0), 1.0);
        assert_eq!(exp_fast(-1000.0), exp_fast(-87.0));
        assert!(exp_fast(-87.0) > 0.0 && exp_fast(88.0).is_finite());
    }

    #[test]
    fn exp2_poly_matches_std() {
        let mut worst = 0.0f64;
        for k in 0..=200_000 {
            let x = -125.0 + 252.0 * k as f32 / 200_000.0;
            for got in [exp2_poly::<false>(x), exp2_fma(x)] {
                let want = (x as f64).exp2();
                worst = worst.max(((got as f64 - want) / want).abs());
            }
        }
        assert!(worst < 2e-7, "worst relative error {worst:e}");
        assert_eq!(exp2_poly::<false>(0.0), 1.0);
        assert_eq!(exp2_poly::<false>(-3.0), 0.125);
        assert_eq!(exp2_poly::<false>(-1000.0), exp2_poly::<false>(-125.0));
        assert!(exp2_poly::<false>(-125.0) > 0.0 && exp2_poly::<false>(1000.0).is_finite());
    }

    /// [`exp2_poly`] with FMA where the CPU has it (the build the scan runs), else without.
    fn exp2_fma(x: f32) -> f32 {
        #[inline(always)]
        fn body<const FMA: bool>(x: &mut f32) {
            *x = exp2_poly::<FMA>(*x);
        }
        let mut v = x;
        (|v: &mut f32| simd_dispatch!(body(v: &mut f32)))(&mut v);
        v
    }

    #[test]
    fn forward_matches_an_f64_recurrence() {
        for s in [
            ScanDims {
                b: 1,
                l: 1,
                i: 1,
                n: 1,
            },
            ScanDims {
                b: 3,
                l: 7,
                i: 5,
                n: 3,
            },
            ScanDims {
                b: 2,
                l: 16,
                i: 33,
                n: 16,
            },
        ] {
            for own in [Owned::new(s), Owned::gated(s)] {
                let mut y = vec![0.0; s.b * s.l * s.i];
                let mut h = vec![0.0; s.b * s.i * s.n];
                scan_forward(s, own.slices(), &mut y, Some(&mut h));
                let (y_ref, h_ref) = reference(s, &own.slices());
                for (got, want) in y.iter().zip(&y_ref).chain(h.iter().zip(&h_ref)) {
                    assert!(
                        (*got as f64 - want).abs() <= 1e-5 * (1.0 + want.abs()),
                        "{s:?}: {got} vs {want}"
                    );
                }
            }
        }
    }

    /// Without h₀ and ∂h_last (the mixer's plain forward) the kernels give what they give with
    /// both zero, and make no last state or ∂h₀.
    #[test]
    fn a_stateless_scan_equals_one_from_a_zero_state() {
        let s = ScanDims {
            b: 3,
            l: 6,
            i: 9,
            n: 4,
        };
        for mut own in [Owned::new(s), Owned::gated(s)] {
            own.h0.fill(0.0);
            let zero_dh = vec![0.0; s.b * s.i * s.n];
            let w_y = values(s.b * s.l * s.i, 8, -1.0, 1.0);
            let mut y = vec![0.0; s.b * s.l * s.i];
            let mut h = vec![0.0; s.b * s.i * s.n];
            scan_forward(s, own.slices(), &mut y, Some(&mut h));
            let with = scan_backward(s, own.slices(), &w_y, Some(&zero_dh));
            let stateless = ScanSlices {
                h0: None,
                ..own.slices()
            };
            let mut y0 = vec![0.0; s.b * s.l * s.i];
            scan_forward(s, stateless, &mut y0, None);
            let without = scan_backward(s, stateless, &w_y, None);
            assert_eq!(y0, y);
            assert!(without.h0.is_empty() && with.h0.len() == s.b * s.i * s.n);
            assert_eq!(
                ScanGrads {
                    h0: Vec::new(),
                    ..with
                },
                without
            );
            assert!(y.iter().any(|v| *v != 0.0));
        }
    }

    /// The backward keeps its large buffers per thread between calls: a call that finds them
    /// longer than it needs and full of another call's values gives exactly what a call on a
    /// fresh thread gives.
    #[test]
    fn the_backward_s_reused_buffers_leave_no_trace() {
        let small = ScanDims {
            b: 2,
            l: 5,
            i: 33,
            n: 4,
        };
        let large = ScanDims {
            b: 3,
            l: 9,
            i: 40,
            n: 16,
        };
        let run = |s: ScanDims| {
            let own = Owned::gated(s);
            let dy = values(s.b * s.l * s.i, 9, -1.0, 1.0);
            let dh = values(s.b * s.i * s.n, 10, -1.0, 1.0);
            scan_backward(s, own.slices(), &dy, Some(&dh))
        };
        // One worker per pool, so that every block of a call runs on that pool's one thread.
        let pool = || {
            rayon::ThreadPoolBuilder::new()
                .num_threads(1)
                .build()
                .expect("a rayon pool")
        };
        let fresh = pool().install(|| run(small));
        let reused = pool().install(|| {
            let first = run(large);
            assert!(first.x.iter().any(|v| *v != 0.0));
            run(small)
        });
        assert_eq!(reused, fresh);
        assert!(fresh.delta.iter().any(|v| *v != 0.0));
    }

    /// Every gradient against central differences of the f64 recurrence, for the loss
    /// `Σ w_y ⊙ y + Σ w_h ⊙ h_last` with fixed random weights.
    #[test]
    fn backward_matches_finite_differences() {
        backward_matches_finite_differences_for(Owned::new);
    }

    /// The same with softplus(Δ) and the SiLU(z) gate inside the op, ∂z included.
    #[test]
    fn gated_backward_matches_finite_differences() {
        backward_matches_finite_differences_for(Owned::gated);
    }

    fn backward_matches_finite_differences_for(make: fn(ScanDims) -> Owned) {
        let s = ScanDims {
            b: 2,
            l: 5,
            i: 3,
            n: 4,
        };
        let own = make(s);
        let w_y = values(s.b * s.l * s.i, 8, -1.0, 1.0);
        let w_h = values(s.b * s.i * s.n, 9, -1.0, 1.0);
        let grads = scan_backward(s, own.slices(), &w_y, Some(&w_h));
        let loss = |o: &Owned| {
            let (y, h) = reference(s, &o.slices());
            let dot =
                |v: &[f64], w: &[f32]| v.iter().zip(w).map(|(a, b)| a * *b as f64).sum::<f64>();
            dot(&y, &w_y) + dot(&h, &w_h)
        };
        type Field = fn(&mut Owned) -> &mut Vec<f32>;
        let mut fields: Vec<(&str, Field, &[f32])> = vec![
            ("x", |o| &mut o.x, &grads.x),
            ("delta", |o| &mut o.delta, &grads.delta),
            ("a", |o| &mut o.a, &grads.a),
            ("b", |o| &mut o.b, &grads.b),
            ("c", |o| &mut o.c, &grads.c),
            ("d", |o| &mut o.d, &grads.d),
            ("h0", |o| &mut o.h0, &grads.h0),
        ];
        if own.z.is_some() {
            fields.push(("z", |o| o.z.as_mut().unwrap(), &grads.z));
        } else {
            assert!(grads.z.is_empty());
        }
        for (name, field, grad) in fields {
            assert_eq!(grad.len(), field(&mut make(s)).len(), "∂{name} length");
            let mut probe = make(s);
            for (k, &analytic) in grad.iter().enumerate() {
                let eps = 1e-3f32;
                let base = field(&mut probe)[k];
                field(&mut probe)[k] = base + eps;
                let up = loss(&probe);
                field(&mut probe)[k] = base - eps;
                let down = loss(&probe);
                field(&mut probe)[k] = base;
                let numeric = (up - down) / (2.0 * eps as f64);
                assert!(
                    (analytic as f64 - numeric).abs() <= 2e-3 * (1.0 + numeric.abs()),
                    "∂{name}[{k}]: {analytic} vs {numeric}"
                );
            }
        }
    }

    #[test]
    fn the_build_is_the_one_sgm_simd_asks_for() {
        // CI runs the kernel tests once per build (`SGM_SIMD=portable`, `avx2`); a typo or an
        // ignored cap would run the default build again and test nothing new.
        let detected = SimdLevel::detected();
        let cap = SimdLevel::from_env().expect("SGM_SIMD must name a build");
        let want = cap.map_or(detected, |c| c.min(detected));
        assert_eq!(simd_level(), want, "detected {detected:?}, cap {cap:?}");
        eprintln!("kernels run the {} build", simd_level().name());
        for level in [SimdLevel::Portable, SimdLevel::Avx2, SimdLevel::Avx512] {
            assert_eq!(SimdLevel::parse(level.name()), Ok(level));
        }
        assert_eq!(SimdLevel::parse(" AVX2 "), Ok(SimdLevel::Avx2));
        let e = SimdLevel::parse("sse").unwrap_err();
        assert!(e.contains("SGM_SIMD=\"sse\": expected portable"), "{e}");
    }
}
