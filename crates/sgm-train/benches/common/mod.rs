//! What the kernel benches (`gemm`, `scan`) share: their arguments, the timing, the inputs,
//! the CPU's name, one thread, and the block the host mixer hands it.

use std::time::Instant;

use clap::Parser;

/// The kernel benches' arguments.
#[derive(Debug, Parser)]
pub struct Args {
    /// Agents in the scene the shapes come from.
    #[arg(long, default_value_t = 50)]
    pub agents: usize,
    /// Timed calls per shape and candidate (the best counts).
    #[arg(long, default_value_t = 20)]
    pub repeats: usize,
    /// Passed by `cargo bench`.
    #[arg(long, hide = true)]
    pub bench: bool,
}

/// Best seconds of `repeats` calls of `f`, after one untimed call.
pub fn best(repeats: usize, mut f: impl FnMut()) -> f64 {
    f();
    (0..repeats.max(1))
        .map(|_| {
            let start = Instant::now();
            f();
            start.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

/// `len` values in `[lo, hi)`, deterministic.
pub fn values(len: usize, salt: usize, lo: f32, hi: f32) -> Vec<f32> {
    (0..len)
        .map(|v| lo + (hi - lo) * ((v * 7 + salt * 13) % 97) as f32 / 97.0)
        .collect()
}

/// The CPU's model name, from `/proc/cpuinfo`.
pub fn cpu_name() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|c| {
            c.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into())
}

/// Runs every kernel on the calling thread, as one block of the host mixer runs: rayon's
/// global pool (Burn's CPU backends) gets one thread, and matrixmultiply (NdArray's GEMM), which
/// reads `MATMUL_NUM_THREADS` at its first call, is told one. Call it first in `main`.
pub fn one_thread() {
    // SAFETY: called before any other thread exists to read the environment concurrently.
    #[allow(unsafe_code)]
    unsafe {
        std::env::set_var("MATMUL_NUM_THREADS", "1")
    };
    rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build_global()
        .ok();
}

/// Sequences per block when the host mixer splits `seqs` sequences of `len` tokens on the
/// two threads these benches model.
pub fn block_rows(seqs: usize, len: usize) -> usize {
    sgm_model::kernels::host_mixer::rows_per_block(seqs, len, 2)
}
