//! Mamba-1 (Gu & Dao 2023) and the paper's Cycle Mamba (Sec. III-E, Eq. 10).
//!
//! - [`scan`]: the selective scan `h_t = exp(Δ_t A) h_{t-1} + Δ_t B_t x_t`, `y_t = C_t h_t + D x_t`
//!   (paper Eqs. 1-2), as a parallel prefix scan and as the naive per-step reference.
//! - [`fused`]: the same scan as one Burn backend-extension op with a hand-written backward,
//!   running the host kernels of [`kernel`] on the CPU backends and two CubeCL kernels
//!   (`cube.rs`, feature `wgpu`) on wgpu.
//! - [`conv`]: the mixer's causal depthwise conv and SiLU as one such op, reading `[b, l, i]`
//!   as it is (no transposes), with its backward.
//! - [`block`]: the Mamba mixer with the reference parameter names, `forward` over a sequence and
//!   `step` for one token with a [`MambaState`]; and the pre-norm residual [`MambaLayer`].
//! - [`host_mixer`]: the whole mixer (and Cycle Mamba's, with Eq. 10) as one host pass for
//!   inference on the CPU backends: GEMMs through the `gemm` crate, the conv and scan kernels,
//!   block by block of rows in each core's cache.
//! - [`train_mixer`]: the same mixer as one training op under autodiff on the CPU backends:
//!   a host forward that keeps its activations and a hand-written backward.
//! - [`gemm`]: the host mixers' strided matrix products (transposes as strides).
//! - [`cycle`]: one scan over `[flip(x), x]` mixed by a learned `σ(θ)` per layer.

pub mod block;
pub mod conv;
#[cfg(feature = "cube")]
mod cube;
pub mod cycle;
pub mod fused;
pub mod gemm;
pub mod host_mixer;
pub mod kernel;
pub mod scan;
pub mod train_mixer;

pub use block::{MambaBlock, MambaConfig, MambaLayer, MambaState, ScanKind};
pub use conv::{CausalConvSiluOps, causal_conv_silu};
pub use cycle::{CycleMamba, CycleMambaConfig, CycleMambaLayer};
pub use fused::{
    SelectiveScanOps, fused_scan_available, host_inference_available, host_kernels_available,
    host_training_available, selective_scan_fused, selective_scan_fused_gated,
    selective_scan_fused_gated_stateless,
};
