//! Forward latency against the number of agents: the `paper` preset (the paper as written),
//! the `sgm` preset (this project's model at the paper's sizes), the `cpu` preset, and `sgm`
//! with attention over the agents in place of the global scan.
//!
//! ```text
//! cargo bench -p sgm-train --bench latency                          # cpu (ndarray), all N
//! cargo bench -p sgm-train --bench latency -- --agents 1,10,50 --repeats 9
//! cargo bench -p sgm-train --bench latency -- --device flex
//! ```
//!
//! Batch 1, K 20, T_obs 8, T_pred 12, eval mode (no autodiff), random straight walkers; each
//! timing includes reading the trajectories back to the host (so GPU work is finished). One
//! untimed warm-up call per (preset, N). Prints median and p95 per N, the analytic FLOPs of the
//! Mamba mixers in that forward (`SgmConfig::mixer_flops`, the bulk of the arithmetic) and the
//! rate they imply, the log-log slope between N = 50 and the largest N, and a matmul rate
//! measured in the same run. Then training throughput per preset (`--train-presets`): full
//! steps (forward, loss, backward, global-norm clip, AdamW) of `configs/eth.toml`'s optimiser
//! and batch of 64 scenes for the paper-sized presets (`sgm`, the file's own, and `paper`), and
//! of `configs/quick/eth.toml`'s (32 scenes) for `cpu`, on synthetic scenes of
//! `--train-agents` walkers, in agent-windows per second (one agent-window = one agent's
//! observed-plus-future window in a batch), with each Mamba mixer as one training op and, with
//! `--train-reference`, beside Burn's autodiff over its ops (`fused_mixer = false`).

use std::time::Instant;

use anyhow::Result;
use burn::prelude::*;
use burn::tensor::Distribution;
use clap::Parser;
use sgm_data::SceneBatch;
use sgm_model::{GlobalInteraction, Sgm, SgmConfig, SgmInput};
use sgm_train::step::shard_sizes;
use sgm_train::{LossScale, StepConfig, TrainFile, train_step};

#[derive(Debug, Parser)]
struct Args {
    /// Backend: cpu (ndarray in the default build; SGM_CPU_BACKEND picks), ndarray, flex, wgpu
    /// or cuda (built with its feature).
    #[arg(long, default_value = sgm_core::DEFAULT_DEVICE)]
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
    /// Presets: paper, sgm, cpu, attention (the sgm preset with attention over the agents).
    #[arg(long, value_delimiter = ',', default_value = "paper,sgm,cpu,attention")]
    presets: Vec<String>,
    /// Agents per synthetic training scene (ETH/UCY training windows hold about 8).
    #[arg(long, default_value_t = 8)]
    train_agents: usize,
    /// Timed training steps (after one untimed); 0 skips the training rows.
    #[arg(long, default_value_t = 5)]
    train_steps: usize,
    /// Presets of the training rows: paper, sgm (configs/eth.toml), cpu (configs/quick/eth.toml).
    #[arg(long, value_delimiter = ',', default_value = "paper,sgm,cpu")]
    train_presets: Vec<String>,
    /// Also time each training row with autodiff over the mixers' ops (`fused_mixer = false`).
    #[arg(long)]
    train_reference: bool,
    /// Data-parallel shards of the training batch (default: the config's `train.shards`).
    #[arg(long)]
    train_shards: Option<usize>,
    /// Passed by `cargo bench`.
    #[arg(long, hide = true)]
    bench: bool,
}

fn preset(name: &str) -> Result<SgmConfig> {
    if name == "attention" {
        return Ok(
            SgmConfig::new().edited(|c| c.global_scan.interaction = GlobalInteraction::Attention)
        );
    }
    let preset: sgm_model::Preset = name
        .parse()
        .map_err(|e| anyhow::anyhow!("--presets: {e}, or \"attention\""))?;
    Ok(preset.config())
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

/// A training batch of `scenes` synthetic scenes with `n` straight walkers each (observed and
/// future steps), on `device`.
fn synthetic_batch(
    scenes: usize,
    n: usize,
    t_obs: usize,
    t_pred: usize,
    device: &Device,
) -> SceneBatch {
    let t = t_obs + t_pred;
    let positions = Tensor::cat((0..scenes).map(|_| walkers(n, t, device)).collect(), 0);
    SceneBatch {
        positions,
        mask: Tensor::<2>::ones([scenes, n], device).equal_elem(1.0),
        ego: Tensor::<1, Int>::full([scenes], -1, device),
        groups: Tensor::<2, Int>::full([scenes, n], -1, device),
        dt: Tensor::<1>::full([scenes], 0.4, device),
        coord_scale: vec![1.0; scenes],
        num_agents: vec![n; scenes],
        t_obs,
        t_pred,
    }
}

/// One training row: (agent-windows per second, ms per step, scenes per batch, shards).
struct TrainRow {
    rate: f64,
    ms: f64,
    scenes: usize,
    shards: usize,
    params: usize,
}

/// Training throughput of `preset` with the optimiser and batch of its config file
/// (`configs/eth.toml` for the paper-sized presets, `configs/quick/eth.toml` for `cpu`), each
/// mixer as one training op when `fused_mixer`.
fn train_throughput(
    args: &Args,
    preset: &str,
    fused_mixer: bool,
    device: &Device,
) -> Result<TrainRow> {
    let (path, file) = train_file(preset)?;
    let sgm_data::dataset::DatasetConfig::EthUcy(data) = &file.data else {
        anyhow::bail!("{path}: expected an eth_ucy config");
    };
    let spec = data.window_spec();
    let (t_obs, t_pred) = (spec.t_obs, spec.t_pred);
    let mut model_file = file.model.clone();
    model_file.preset = preset.parse().map_err(|e| anyhow::anyhow!("{e}"))?;
    let cfg = model_file
        .resolve(t_obs, t_pred, data.dt as f64)?
        .edited(|c| c.mamba.fused_mixer = fused_mixer);
    let device = device.clone().autodiff();
    device.seed(0);
    let mut model = cfg.init(&device);
    let params = model.num_params();
    let mut optim = sgm_train::train_loop::optimizer(&file.train)?;
    let step_cfg = StepConfig {
        loss: file.train.loss(),
        lr: file.train.lr,
        clip_norm: file.train.clip_norm,
        precision: file.train.precision,
        seed: file.train.seed,
    };
    let scenes = file.train.batch_size;
    // Split as the trainer's `shard_batches` splits.
    let sizes = shard_sizes(scenes, args.train_shards.unwrap_or(file.train.shards));
    let shards = sizes.len();
    let batches: Vec<SceneBatch> = sizes
        .into_iter()
        .map(|len| synthetic_batch(len, args.train_agents, t_obs, t_pred, &device))
        .collect();
    let mut scale = LossScale::default();
    let mut step = |model: Sgm| -> Result<Sgm> {
        let (model, _) = train_step(model, &mut optim, &batches, &step_cfg, &mut scale)
            .map_err(|e| anyhow::anyhow!("training step: {e}"))?;
        Ok(model)
    };
    model = step(model)?; // warm-up
    let start = Instant::now();
    for _ in 0..args.train_steps {
        model = step(model)?;
    }
    let secs = start.elapsed().as_secs_f64();
    drop(model);
    let windows = (scenes * args.train_agents * args.train_steps) as f64;
    Ok(TrainRow {
        rate: windows / secs,
        ms: secs * 1000.0 / args.train_steps as f64,
        scenes,
        shards,
        params,
    })
}

/// The config file a preset's training row takes its optimiser and batch from, and its path
/// relative to the repository.
fn train_file(preset: &str) -> Result<(&'static str, TrainFile)> {
    let rel = match preset {
        "cpu" => "configs/quick/eth.toml",
        "sgm" | "paper" => "configs/eth.toml",
        other => anyhow::bail!("--train-presets: unknown preset {other:?} (paper, sgm, cpu)"),
    };
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(rel);
    Ok((rel, TrainFile::load(&path)?))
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
    let device = sgm_core::device(&args.device)?;
    device.seed(0);
    let label = sgm_core::device_label(&args.device)?;
    println!(
        "device {}, batch 1, K 20, T_obs 8, {} timed calls per N; matmul [400x256]x[256x1024]: {:.1} GFLOP/s",
        label,
        args.repeats,
        matmul_rate(&device)?
    );
    println!("| preset | params | N | median ms | p95 ms | mixer GFLOP | mixer GFLOP/s |");
    println!("|---|---|---|---|---|---|---|");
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
            let gflop = cfg.mixer_flops(n) as f64 / 1e9;
            println!(
                "| {name} | {params} | {n} | {median:.2} | {p95:.2} | {gflop:.3} | {:.1} |",
                gflop / (median / 1000.0)
            );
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
    if args.train_steps > 0 && !args.train_presets.is_empty() {
        println!(
            "\ntraining steps (forward, loss, backward, clip, AdamW), {} agents per scene, {} timed steps after one untimed",
            args.train_agents, args.train_steps
        );
        println!(
            "| preset | config | params | mixer | scenes | shards | ms per step | agent-windows/s |"
        );
        println!("|---|---|---|---|---|---|---|---|");
        let routes: &[bool] = if args.train_reference {
            &[true, false]
        } else {
            &[true]
        };
        for preset in &args.train_presets {
            for &fused in routes {
                let row = train_throughput(&args, preset, fused, &device)?;
                println!(
                    "| {preset} | {} | {} | {} | {} | {} | {:.0} | {:.0} |",
                    train_file(preset)?.0,
                    row.params,
                    if fused { "one op" } else { "autodiff ops" },
                    row.scenes,
                    row.shards,
                    row.ms,
                    row.rate
                );
            }
        }
    }
    Ok(())
}
