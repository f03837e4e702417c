//! The backend kernels that run the paper's Mamba fast (design §5), apart from the paper's
//! pieces in [`crate::mamba`]. Each is a Burn backend extension behind an op trait, with routes
//! for NdArray, Flex, Autodiff over either and, with the `cube` feature, CubeCL (wgpu, cuda);
//! every op equals the tensor-op reference in [`crate::mamba`] to the tolerances its tests state.
//!
//! ```text
//! MambaBlock::forward ──► HostMixerOps (inference, CPU)  ──► gemm + conv + scan kernels, Eq. 10
//!                     ──► train mixer (autodiff, CPU)    ──► the same, and a hand-written backward
//!                     ──► SelectiveScanOps + CausalConvSiluOps (any backend with a route)
//!                     ──► tensor ops (the reference, and every other backend)
//! ```
//!
//! - [`fused`]: the selective scan (Eqs. 1-2) as one op, `SelectiveScanOps`, with a hand-written
//!   backward, running the host kernels of [`kernel`] on the CPU backends and two CubeCL kernels
//!   (`cube.rs`, feature `cube`) on wgpu and cuda.
//! - [`kernel`]: the scan's host kernels on `f32` slices, with portable, AVX2 and AVX-512 builds
//!   (`SGM_SIMD` caps the build).
//! - [`conv`]: the mixer's causal depthwise conv and SiLU as one op, `CausalConvSiluOps`, reading
//!   `[b, l, i]` as it is (no transposes), with its backward.
//! - [`host_mixer`]: the whole mixer (and Cycle Mamba's, with Eq. 10) as one host pass for
//!   inference on the CPU backends, `HostMixerOps`: GEMMs through the `gemm` crate, the conv and
//!   scan kernels, block by block of rows in each core's cache.
//! - [`train_mixer`]: the same mixer as one training op under autodiff on the CPU backends: a
//!   host forward that keeps its activations and a hand-written backward.
//! - [`gemm`]: the host mixers' strided matrix products (transposes as strides).
//!
//! Dimension legend: b batch rows, l length, i inner channels, n state size, r dt rank, k conv
//! width.

pub mod conv;
#[cfg(feature = "cube")]
mod cube;
pub mod fused;
pub mod gemm;
pub mod host_mixer;
pub mod kernel;
pub mod train_mixer;
