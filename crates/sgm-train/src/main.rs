//! `sgm-train --config configs/eth.toml [--data-dir DIR] [--device cpu|ndarray|flex|wgpu|cuda]
//! [--out DIR] [--precision f32|mixed_f16] [--epochs N] [--seed S] [--resume]`

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::Result;
use clap::Parser;
use sgm_train::train_loop::default_run_dir;
use sgm_train::{TrainFile, TrainOptions, train};
use signal_hook::consts::{SIGINT, SIGTERM};
use signal_hook::flag;

/// Train Social Graph Mamba from a TOML config.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Args {
    /// The config file ([data], [model], [train]).
    #[arg(long)]
    config: PathBuf,
    /// Data directory (default: $SGM_DATA_DIR, else datasets/).
    #[arg(long)]
    data_dir: Option<PathBuf>,
    /// Backend: cpu, ndarray, flex, wgpu or cuda (overrides train.device).
    #[arg(long)]
    device: Option<String>,
    /// Arithmetic: f32 or mixed_f16 (overrides train.precision; mixed_f16 needs wgpu/f16).
    #[arg(long, value_enum)]
    precision: Option<sgm_train::Precision>,
    /// Run directory (default: runs/<scene>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Override train.epochs.
    #[arg(long)]
    epochs: Option<usize>,
    /// Override train.seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Continue the run in the run directory from its last checkpoint (a run that never wrote
    /// one starts from the beginning).
    #[arg(long)]
    resume: bool,
    /// No progress output.
    #[arg(long)]
    quiet: bool,
}

/// Errors are one `error: a: b: c` line and a failure status ([`sgm_data::cli::exit_code`]).
fn main() -> std::process::ExitCode {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    keep_freed_memory();
    sgm_data::cli::exit_code(run())
}

/// glibc's malloc serves each allocation above its mmap threshold with fresh pages and returns
/// them to the system when freed, so a training step's large tensors are faulted in anew every
/// step (a sixth of a paper-sized step's time on a 2-core EPYC). A 32 MB threshold, no trimming
/// and 256 MB of top pad keep them for the next step: 8 % faster over 10 batches of
/// `configs/eth.toml`, for 0.1 GB more peak memory (docs/results/performance.md). Where
/// `GLIBC_TUNABLES` is set, it decides.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn keep_freed_memory() {
    if std::env::var_os("GLIBC_TUNABLES").is_some() {
        return;
    }
    // SAFETY: mallopt only sets malloc's parameters, and this runs before any other thread
    // starts; a value it refuses leaves that parameter as it was.
    #[allow(unsafe_code)]
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
        libc::mallopt(libc::M_TOP_PAD, 256 << 20);
    }
}

fn run() -> Result<()> {
    let args = Args::parse();
    let mut config = TrainFile::load(&args.config)?;
    if let Some(e) = args.epochs {
        config.train.epochs = e;
    }
    if let Some(s) = args.seed {
        config.train.seed = s;
    }
    if let Some(d) = args.device {
        config.train.device = d;
    }
    if let Some(p) = args.precision {
        config.train.precision = p;
    }
    let out = args.out.unwrap_or_else(|| default_run_dir(&config));
    let data_dir = sgm_data::data_dir(args.data_dir.as_deref());
    let evaluate_test = config.train.evaluate_test;
    let device_name = config.train.device.clone();
    // SIGINT/SIGTERM: the first finishes the current step, writes last/ and stops (the error
    // says how to resume); a second one exits at once.
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [SIGINT, SIGTERM] {
        flag::register_conditional_shutdown(signal, 130, Arc::clone(&stop))?;
        flag::register(signal, Arc::clone(&stop))?;
    }
    let summary = train(TrainOptions {
        config,
        data_dir: data_dir.clone(),
        out,
        resume: args.resume,
        quiet: args.quiet,
        stop_after_steps: None,
        stop: Some(stop),
    })?;
    match summary.best {
        Some((ade, epoch)) => println!(
            "done: {} epochs in {:.1}s ({} in all); best val score {:.3} at epoch {} (last: minADE {:.3}, minFDE {:.3}, ADE {:.3}); run in {}",
            summary.epochs_run,
            summary.seconds,
            summary.epochs_done,
            ade,
            epoch,
            summary.last_val.min_ade,
            summary.last_val.min_fde,
            summary.last_val.ade,
            summary.run_dir.display()
        ),
        None => println!(
            "done: nothing to train; run in {}",
            summary.run_dir.display()
        ),
    }
    if evaluate_test && summary.best.is_some() {
        let device = sgm_core::device(&device_name)?;
        let options = sgm_core::ScoreOptions {
            k: Some(20),
            compare: true,
            ..Default::default()
        };
        let report = sgm_core::score_run(&summary.run_dir, &data_dir, &device, &options)?.report;
        println!("\nbest/ on the test split (train.evaluate_test):");
        print!("{}", report.text());
    }
    Ok(())
}
