//! The fused selective scan's host kernels (`sgm_model::mamba::kernel`) on the shapes the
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

use std::time::Instant;

use anyhow::Result;
use clap::Parser;
use sgm_model::mamba::kernel::{ScanDims, ScanSlices, scan_backward, scan_forward};

#[derive(Debug, Parser)]
struct Args {
    /// Agents in the scene the shapes come from.
    #[arg(long, default_value_t = 50)]
    agents: usize,
    /// Timed calls per shape (the best counts).
    #[arg(long, default_value_t = 20)]
    repeats: usize,
    /// Passed by `cargo bench`.
    #[arg(long, hide = true)]
    bench: bool,
}

/// Best seconds of `repeats` calls of `f`, after one untimed call.
fn best(repeats: usize, mut f: impl FnMut()) -> f64 {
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
fn values(len: usize, salt: usize, lo: f32, hi: f32) -> Vec<f32> {
    (0..len)
        .map(|v| lo + (hi - lo) * ((v * 7 + salt * 13) % 97) as f32 / 97.0)
        .collect()
}

fn main() -> Result<()> {
    let args = Args::parse();
    let (i, n) = (512, 16);
    let half = |seqs: usize, len: usize| seqs.div_ceil(2).min(256usize.div_ceil(len)).max(1);
    let shapes = [
        ("triplet cycle", half(args.agents, 9), 18),
        ("global scan", half(8, args.agents), args.agents),
    ];
    rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build_global()
        .ok();
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|c| {
            c.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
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
