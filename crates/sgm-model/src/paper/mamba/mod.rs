//! Mamba-1 (Gu & Dao 2023) and the paper's Cycle Mamba (Sec. III-E, Eq. 10), as tensor ops;
//! the backend kernels that run them fast are [`crate::kernels`], behind their op traits.
//!
//! - [`scan`]: the selective scan `h_t = exp(Δ_t A) h_{t-1} + Δ_t B_t x_t`, `y_t = C_t h_t + D x_t`
//!   (paper Eqs. 1-2), as a parallel prefix scan and as the naive per-step reference.
//! - [`block`]: the Mamba mixer with the reference parameter names, `forward` over a sequence and
//!   `step` for one token with a [`MambaState`]; and the pre-norm residual [`MambaLayer`]. It
//!   runs the scan, the conv and the whole mixer through the kernels' ops where a backend has
//!   them, and through the tensor ops otherwise.
//! - [`cycle`]: one scan over `[flip(x), x]` mixed by a learned `σ(θ)` per layer (Eq. 10).

pub mod block;
pub mod cycle;
pub mod scan;

pub use block::{MambaBlock, MambaConfig, MambaLayer, MambaState, ScanKind};
pub use cycle::{CycleMamba, CycleMambaConfig, CycleMambaLayer};
// The kernels' ops and availability checks, where the paper's pieces and the model call them.
pub use crate::kernels::conv::{CausalConvSiluOps, causal_conv_silu};
pub use crate::kernels::fused::{
    SelectiveScanOps, fused_scan_available, host_inference_available, host_kernels_available,
    host_training_available, selective_scan_fused, selective_scan_fused_gated,
    selective_scan_fused_gated_stateless,
};
