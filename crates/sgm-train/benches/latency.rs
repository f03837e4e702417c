//! Forward latency against the number of agents (issue 6's table): the paper preset, the CPU
//! preset, and the paper preset with attention over the agents in place of the global scan.
//!
//! ```text
//! cargo bench -p sgm-train --bench latency                          # ndarray, all N
//! cargo bench -p sgm-train --bench latency -- --agents 1,10,50 --repeats 9
//! cargo bench -p sgm-train --features flex --bench latency -- --device flex
//! ```
//!
//! Batch 1, K 20, T_obs 8, T_pred 12, eval mode (no autodiff), random straight walkers; each
//! timing includes reading the trajectories back to the host (so GPU work is finished). One
//! untimed warm-up call per (preset, N). Prints median and p95 per N, the log-log slope between
//! N = 50 and the largest N, and a matmul rate measured in the same run.

use std::time::Instant;

use anyhow::Result;
use burn::prelude::*;
use burn::tensor::Distribution;
use clap::Parser;
use sgm_model::{GlobalInteraction, Sgm, SgmConfig, SgmInput};

#[derive(Debug, Parser)]
struct Args {
    /// Backend: ndarray, flex or wgpu (built with its feature).
    #[arg(long, default_value = "ndarray")]
    device: String,
    /// Agent counts.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "1,5,10,20,50,100,200,500,1000"
    )]
    agents: Vec<usize>,
    /// Timed calls per (preset, N).
    #[arg(long, default_value_t = 5)]
    repeats: usize,
    /// Presets: paper, cpu, attention (the paper preset with attention over the agents).
    #[arg(long, value_delimiter = ',', default_value = "paper,cpu,attention")]
    presets: Vec<String>,
    /// Passed by `cargo bench`.
    #[arg(long, hide = true)]
    bench: bool,
}

fn preset(name: &str) -> Result<SgmConfig> {
    Ok(match name {
        "paper" => SgmConfig::paper(),
        "cpu" => SgmConfig::cpu(),
        "attention" => SgmConfig::paper().with_global_interaction(GlobalInteraction::Attention),
        other => anyhow::bail!("--presets: unknown preset {other:?} (paper, cpu, attention)"),
    })
}

fn walkers(n: usize, t: usize, device: &Device) -> Tensor<4> {
    let start = Tensor::<4>::random([1, n, 1, 2], Distribution::Uniform(-10.0, 10.0), device);
    let vel = Tensor::<4>::random([1, n, 1, 2], Distribution::Uniform(-0.6, 0.6), device);
    let steps = Tensor::<1, Int>::arange(0..t as i64, device)
        .float()
        .reshape([1, 1, t, 1]);
    start + vel * steps
}

fn time_forward(model: &Sgm, n: usize, t: usize, device: &Device) -> Result<f64> {
    let x = walkers(n, t, device);
    let mask = Tensor::<2>::ones([1, n], device).equal_elem(1.0);
    let start = Instant::now();
    let out = model.forward(SgmInput::new(x, mask));
    out.trajectories
        .into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    Ok(start.elapsed().as_secs_f64() * 1000.0)
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    let pos = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

/// GFLOP/s of a [m, k] × [k, n] matmul (the shape of a d-256 in_proj over 50 agents × 8 steps).
fn matmul_rate(device: &Device) -> Result<f64> {
    let (m, k, n) = (400, 256, 1024);
    let a = Tensor::<2>::random([m, k], Distribution::Normal(0.0, 1.0), device);
    let b = Tensor::<2>::random([k, n], Distribution::Normal(0.0, 1.0), device);
    let _ = a.clone().matmul(b.clone()).into_data();
    let reps = 20;
    let start = Instant::now();
    for _ in 0..reps {
        let _ = a.clone().matmul(b.clone()).into_data();
    }
    let s = start.elapsed().as_secs_f64() / reps as f64;
    Ok(2.0 * (m * k * n) as f64 / s / 1e9)
}

fn main() -> Result<()> {
    let args = Args::parse();
    let device = sgm_eval::device(&args.device)?;
    device.seed(0);
    println!(
        "device {}, batch 1, K 20, T_obs 8, {} timed calls per N; matmul [400x256]x[256x1024]: {:.1} GFLOP/s",
        args.device,
        args.repeats,
        matmul_rate(&device)?
    );
    println!("| preset | params | N | median ms | p95 ms |");
    println!("|---|---|---|---|---|");
    let mut slopes = Vec::new();
    for name in &args.presets {
        let cfg = preset(name)?;
        let model = cfg.init(&device).valid();
        let params = model.num_params();
        let mut medians = Vec::new();
        for &n in &args.agents {
            time_forward(&model, n, cfg.t_obs, &device)?; // warm-up
            let mut ms: Vec<f64> = (0..args.repeats.max(1))
                .map(|_| time_forward(&model, n, cfg.t_obs, &device))
                .collect::<Result<_>>()?;
            ms.sort_by(f64::total_cmp);
            let (median, p95) = (quantile(&ms, 0.5), quantile(&ms, 0.95));
            println!("| {name} | {params} | {n} | {median:.2} | {p95:.2} |");
            medians.push((n, median));
        }
        let from = medians.iter().find(|(n, _)| *n == 50);
        let to = medians.last();
        if let (Some(&(n0, t0)), Some(&(n1, t1))) = (from, to)
            && n1 > n0
        {
            slopes.push(format!(
                "{name}: {:.2} (N {n0} → {n1})",
                (t1 / t0).ln() / (n1 as f64 / n0 as f64).ln()
            ));
        }
    }
    if !slopes.is_empty() {
        println!("\nlog-log slope of the median: {}", slopes.join("; "));
    }
    Ok(())
}
