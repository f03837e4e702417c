//! The host mixer's GEMM candidates on the shapes it runs: the `gemm` crate (through
//! `sgm_model::kernels::gemm::gemm_rows`, what the mixer calls), `matrixmultiply` (NdArray's
//! GEMM) and Burn's own `matmul` on each CPU backend, each single-threaded on one block of rows.
//!
//! ```text
//! cargo bench -p sgm-train --bench gemm
//! cargo bench -p sgm-train --bench gemm -- --agents 200 --repeats 50
//! ```
//!
//! Shapes: the four projections of one block of the paper preset (d 256, i 512, n 16, rank 16)
//! at N agents, as the mixer splits its rows on two threads (at most 256 tokens a block): a
//! triplet layer's block holds ⌈N / 2⌉ sequences of T_obs + 1 = 9 tokens (its cycle 18), the
//! global scan's half of its 8 sequences (one per observed step) of N agents. GFLOP/s is
//! 2·m·k·n over the best of `--repeats` calls (each after one untimed call) on the same inputs:
//! a rate in cache, an upper bound of what the mixer sees. Burn's matmul includes reading the
//! product back to the host.

mod common;

use anyhow::Result;
use burn::prelude::*;
use clap::Parser;
use common::{Args, best, block_rows, cpu_name, one_thread, values};
use sgm_model::kernels::gemm::gemm_rows;

fn main() -> Result<()> {
    let args = Args::parse();
    let (d, i, n, q) = (256, 512, 16, 16);
    let p = q + 2 * n;
    let rows = |seqs: usize, len: usize| block_rows(seqs, len) * len;
    let (tokens, cycle) = (rows(args.agents, 9), 2 * rows(args.agents, 9));
    let global = rows(8, args.agents);
    let shapes = [
        ("triplet in_proj", tokens, d, 2 * i),
        ("triplet x_proj", cycle, i, p),
        ("triplet dt_proj", cycle, q, i),
        ("triplet out_proj", tokens, i, d),
        ("global in_proj", global, d, 2 * i),
        ("global out_proj", global, i, d),
    ];
    // One thread for every candidate.
    one_thread();
    let cpu = cpu_name();
    println!(
        "GEMM GFLOP/s, one thread, best of {} calls, paper preset shapes at N = {}; {cpu}",
        args.repeats, args.agents
    );
    println!(
        "| projection | m × k × n | gemm (kept) | matrixmultiply | burn ndarray | burn flex |"
    );
    println!("|---|---|---|---|---|---|");
    #[allow(deprecated)]
    let devices = [Device::ndarray(), Device::flex()];
    for (name, m, k, nn) in shapes {
        let (a, w) = (values(m * k, 1, -0.5, 0.5), values(k * nn, 2, -0.5, 0.5));
        let mut out = vec![0.0f32; m * nn];
        let flops = 2.0 * (m * k * nn) as f64 / 1e9;
        let ours = best(args.repeats, || {
            gemm_rows(m, k, nn, &a, k, &w, None, &mut out);
        });
        let mm = best(args.repeats, || {
            // SAFETY: a, w and out are m·k, k·n and m·n floats, row-major with the strides
            // given, and out is borrowed mutably (no alias).
            #[allow(unsafe_code)]
            unsafe {
                matrixmultiply::sgemm(
                    m,
                    k,
                    nn,
                    1.0,
                    a.as_ptr(),
                    k as isize,
                    1,
                    w.as_ptr(),
                    nn as isize,
                    1,
                    0.0,
                    out.as_mut_ptr(),
                    nn as isize,
                    1,
                )
            }
        });
        let burn: Vec<f64> = devices
            .iter()
            .map(|device| {
                let at = Tensor::<2>::from_data(TensorData::new(a.clone(), [m, k]), device);
                let wt = Tensor::<2>::from_data(TensorData::new(w.clone(), [k, nn]), device);
                best(args.repeats, || {
                    let _ = at.clone().matmul(wt.clone()).into_data();
                })
            })
            .collect();
        println!(
            "| {name} | {m} × {k} × {nn} | {:.1} | {:.1} | {:.1} | {:.1} |",
            flops / ours,
            flops / mm,
            flops / burn[0],
            flops / burn[1]
        );
    }
    Ok(())
}
