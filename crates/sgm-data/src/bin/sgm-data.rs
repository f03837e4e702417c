//! `sgm-data`: dataset statistics, and conversion of a tracker's CSV to the ETH/UCY format.
//!
//! ```text
//! sgm-data stats --dataset eth_ucy --scene all [--data-dir DIR] [--json]
//! sgm-data stats --dataset sdd
//! sgm-data convert --input tracks.csv --out DIR [--homography H.txt] [--every 12]
//! ```

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand, ValueEnum};
use serde_json::{Value, json};
use sgm_data::{
    DatasetConfig, EthUcyConfig, EthUcyScene, SddConfig, SimConfig, Split, SplitStats, data_dir,
};

#[derive(Parser)]
#[command(
    name = "sgm-data",
    version,
    about = "Trajectory datasets for Social Graph Mamba"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Files, windows, agent-windows and frames of each split.
    Stats {
        /// Data directory (default: $SGM_DATA_DIR, else `datasets`).
        #[arg(long)]
        data_dir: Option<PathBuf>,
        /// Which benchmark.
        #[arg(long, value_enum, default_value_t = Dataset::EthUcy)]
        dataset: Dataset,
        /// ETH/UCY held-out scene (eth, hotel, univ, zara1, zara2) or `all`; SDD has one.
        #[arg(long, default_value = "all")]
        scene: String,
        /// Print one JSON object per scene (an array for `--scene all`) instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Convert a tracks CSV (frame,agent,x,y[,scene]) into ETH/UCY text files.
    Convert {
        /// Input CSV with a header naming frame, agent, x, y and optionally scene, group.
        #[arg(long)]
        input: PathBuf,
        /// Output folder; one `<scene>.txt` per scene.
        #[arg(long)]
        out: PathBuf,
        /// 3×3 homography (pixels → meters), as ETH's H.txt.
        #[arg(long)]
        homography: Option<PathBuf>,
        /// Keep only every N-th frame id from each scene's first frame (resample to the model step).
        #[arg(long)]
        every: Option<i64>,
    },
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Dataset {
    /// ETH/UCY, leave-one-out (meters); `eth_ucy`, as the configs spell it, also works.
    #[value(alias = "eth_ucy")]
    EthUcy,
    /// Stanford Drone Dataset, TrajNet split (pixels).
    Sdd,
    /// Simulated crowds from `sgm-sim generate` in `<data_dir>/sim` (meters).
    Sim,
}

/// Errors are one `error: a: b: c` line and a failure status ([`sgm_data::cli::exit_code`]).
fn main() -> ExitCode {
    sgm_data::cli::exit_code(run(Cli::parse()))
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Stats {
            data_dir: dir,
            dataset,
            scene,
            json,
        } => stats(data_dir(dir.as_deref()), dataset, &scene, json),
        Command::Convert {
            input,
            out,
            homography,
            every,
        } => {
            let report = sgm_data::tracks::convert(&input, &out, homography.as_deref(), every)
                .with_context(|| format!("converting {}", input.display()))?;
            for (scene, path, rows) in &report.files {
                println!("{scene}: {rows} rows -> {}", path.display());
            }
            if report.off_grid > 0 {
                println!(
                    "{} rows were off the --every grid and were not written",
                    report.off_grid
                );
            }
            Ok(())
        }
    }
}

fn stats(dir: PathBuf, dataset: Dataset, scene: &str, json: bool) -> Result<()> {
    let configs: Vec<(String, DatasetConfig)> = match dataset {
        Dataset::EthUcy => {
            let scenes = if scene == "all" {
                EthUcyScene::ALL.to_vec()
            } else {
                vec![scene.parse::<EthUcyScene>()?]
            };
            scenes
                .into_iter()
                .map(|s| {
                    (
                        s.name().to_string(),
                        DatasetConfig::EthUcy(EthUcyConfig::new(s)),
                    )
                })
                .collect()
        }
        Dataset::Sdd => {
            if !matches!(scene, "all" | "sdd") {
                bail!("SDD has a single benchmark split; use --scene all (got `{scene}`)");
            }
            vec![("sdd".into(), DatasetConfig::Sdd(SddConfig::default()))]
        }
        Dataset::Sim => {
            if !matches!(scene, "all" | "sim") {
                bail!("the simulated dataset has a single split; use --scene all (got `{scene}`)");
            }
            vec![("sim".into(), DatasetConfig::Sim(SimConfig::default()))]
        }
    };
    let mut objects = Vec::new();
    for (name, cfg) in &configs {
        let mut splits = Vec::new();
        for split in Split::ALL {
            let data = cfg
                .load(&dir, split)
                .with_context(|| format!("loading {} {name}/{split}", cfg.name()))?;
            splits.push((split, data.stats()));
        }
        if json {
            objects.push(to_json(cfg.name(), name, &splits));
        } else {
            print_table(cfg.name(), name, &dir, &splits);
        }
    }
    if json {
        let out = if objects.len() == 1 {
            objects.remove(0)
        } else {
            Value::Array(objects)
        };
        println!("{}", serde_json::to_string_pretty(&out)?);
    }
    Ok(())
}

fn to_json(dataset: &str, scene: &str, splits: &[(Split, SplitStats)]) -> Value {
    let splits: serde_json::Map<String, Value> = splits
        .iter()
        .map(|(s, st)| {
            (
                s.name().to_string(),
                json!({"files": st.files, "windows": st.windows, "agents": st.agents,
                       "frames": st.frames, "rows": st.rows, "max_agents": st.max_agents,
                       "window_bytes": st.window_bytes, "mean_speed": st.mean_speed}),
            )
        })
        .collect();
    json!({"dataset": dataset, "scene": scene, "splits": splits})
}

fn print_table(dataset: &str, scene: &str, dir: &std::path::Path, splits: &[(Split, SplitStats)]) {
    println!("{dataset} {scene}  (data dir: {})", dir.display());
    println!(
        "  {:<6} {:>6} {:>8} {:>8} {:>7} {:>8} {:>6} {:>8} {:>8}",
        "split", "files", "windows", "agents", "frames", "rows", "max N", "MiB", "speed/s"
    );
    for (split, s) in splits {
        println!(
            "  {:<6} {:>6} {:>8} {:>8} {:>7} {:>8} {:>6} {:>8.2} {:>8.3}",
            split.name(),
            s.files,
            s.windows,
            s.agents,
            s.frames,
            s.rows,
            s.max_agents,
            s.window_bytes as f64 / (1u64 << 20) as f64,
            s.mean_speed
        );
    }
    println!();
}
