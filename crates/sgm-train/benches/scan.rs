//! The fused selective scan's host kernels (`sgm_model::kernels::kernel`) on the shapes the
//! paper preset's mixers run, one thread: the inference forward (softplus, gate, no states
//! kept) and the training pair (forward, then the backward with its recompute).
//!
//! ```text
//! cargo bench -p sgm-train --bench scan
//! cargo bench -p sgm-train --bench scan -- --agents 200 --repeats 50
//! ```
//!
//! Shapes as the host mixer blocks them on two threads (at most 256 tokens a block, see the
//! `gemm` bench): a triplet layer's block holds ⌈N / 2⌉ cycles of 2·(T_obs + 1) = 18 steps, the
//! global scan's block half of its 8 sequences of N agents; i 512, n 16. The time is the best
//! of `--repeats` calls (each after one untimed call) over the block's b·l·i·n state elements.

mod common;

use anyhow::Result;
use clap::Parser;
use common::{Args, best, block_rows, cpu_name, one_thread, values};
use sgm_model::kernels::kernel::{ScanDims, ScanSlices, scan_backward, scan_forward};

fn main() -> Result<()> {
    let args = Args::parse();
    let (i, n) = (512, 16);
    let shapes = [
        ("triplet cycle", block_rows(args.agents, 9), 18),
        ("global scan", block_rows(8, args.agents), args.agents),
    ];
    one_thread();
    let cpu = cpu_name();
    println!(
        "Fused scan, one thread, best of {} calls, paper preset blocks at N = {}; {cpu}",
        args.repeats, args.agents
    );
    println!("| scan | b × l × i × n | forward ns/element | forward + backward ns/element |");
    println!("|---|---|---|---|");
    for (name, b, l) in shapes {
        let s = ScanDims { b, l, i, n };
        let (x, raw, z) = (
            values(b * l * i, 1, -1.0, 1.0),
            // dt_proj's output at init: softplus of it is Δ ∈ [10⁻³, 10⁻¹].
            values(b * l * i, 2, -7.0, -2.3),
            values(b * l * i, 3, -2.0, 2.0),
        );
        // A = −exp(A_log) at Mamba's init, A_log = ln(1 … n) per channel.
        let a: Vec<f32> = (0..i * n).map(|v| -((v % n) as f32 + 1.0)).collect();
        let (bs, cs, d) = (
            values(b * l * n, 4, -1.0, 1.0),
            values(b * l * n, 5, -1.0, 1.0),
            values(i, 6, 0.5, 1.5),
        );
        let inp = ScanSlices {
            x: &x,
            delta: &raw,
            a: &a,
            b: &bs,
            c: &cs,
            d: &d,
            h0: None,
            z: Some(&z),
            softplus: true,
        };
        let mut y = vec![0.0f32; b * l * i];
        let forward = best(args.repeats, || scan_forward(s, inp, &mut y, None));
        let dy = values(b * l * i, 7, -1.0, 1.0);
        let train = best(args.repeats, || {
            scan_forward(s, inp, &mut y, None);
            std::hint::black_box(scan_backward(s, inp, &dy, None));
        });
        let elements = (b * l * i * n) as f64;
        println!(
            "| {name} | {b} × {l} × {i} × {n} | {:.3} | {:.3} |",
            forward * 1e9 / elements,
            train * 1e9 / elements
        );
    }
    Ok(())
}
