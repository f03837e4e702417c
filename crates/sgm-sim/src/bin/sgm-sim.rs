//! `sgm-sim generate --out DIR --scenarios N --seed S [--force]`

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Result;
use clap::{Parser, Subcommand};
use sgm_sim::{ScenarioConfig, generate};

/// The simulated crowd of Social Graph Mamba.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Simulate scenarios and write train/val/test in the ETH/UCY text format, with each
    /// scenario's robot and ground-truth groups.
    Generate {
        /// Output folder (sgm-data reads it as `<data_dir>/sim` by default).
        #[arg(long)]
        out: PathBuf,
        /// Scenarios in all, split 70/10/20 % into train/val/test.
        #[arg(long, default_value_t = 200)]
        scenarios: usize,
        /// Seed: the same seed gives the same files, bit for bit.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Replace a dataset already in `--out`.
        #[arg(long)]
        force: bool,
    },
}

fn main() -> Result<()> {
    match Args::parse().command {
        Command::Generate {
            out,
            scenarios,
            seed,
            force,
        } => {
            let started = Instant::now();
            let r = generate(&out, scenarios, seed, &ScenarioConfig::default(), force)?;
            println!(
                "{}: {} train / {} val / {} test scenarios, {} frames, {} rows, seed {} ({:.1}s)",
                out.display(),
                r.splits[0],
                r.splits[1],
                r.splits[2],
                r.frames,
                r.rows,
                r.seed,
                started.elapsed().as_secs_f64()
            );
        }
    }
    Ok(())
}
