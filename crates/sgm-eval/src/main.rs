//! `sgm-eval`: score a trained run, or a baseline, on the test split and print the table.
//!
//! ```text
//! sgm-eval --scene hotel                      # runs/hotel on eth_ucy hotel/test, CVM and CVM-S beside
//! sgm-eval --scene all --compare cvm,cvm-s,cv-anchors  # and the model's initialisation
//! sgm-eval --scene all --markdown             # the five scenes and the Average
//! sgm-eval --dataset sdd                      # runs/sdd
//! sgm-eval --dataset sim                      # runs/sim on the simulated test split
//! sgm-eval --scene all --baseline cvm-s       # no checkpoint
//! sgm-eval --scene all --baseline cv-anchors  # anchors fitted on each scene's train split
//! sgm-eval --scene all --scene-modes         # most probable modes that do not collide
//! sgm-eval --checkpoint runs/x --json r.json --export-predictions p.csv
//! sgm-eval --ablation runs/ablation --markdown  # the two ablation tables (scripts/ablation.sh)
//! sgm-eval --flow runs/a,runs/b               # how far neighbours move each forecast
//! ```

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::{Parser, ValueEnum};
use sgm_core::decoding::Decoding;
use sgm_core::scene_modes::SceneModesConfig;
use sgm_core::top_mode::TopModeConfig;
use sgm_core::{ConstantVelocity, Forecaster, ReportBuilder, RunDir, device};
use sgm_data::{
    DatasetConfig, EthUcyConfig, EthUcyScene, SddConfig, SimConfig, Split, Window, data_dir,
};
use sgm_model::SgmConfig;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Baseline {
    /// Constant velocity: the last displacement repeated (one mode).
    Cvm,
    /// Constant velocity with headings rotated by N(0, 25°), K samples.
    CvmS,
    /// Constant velocity + K anchors fitted on the train split (k-means in each agent's
    /// heading frame), weighted by their cluster shares: the model at its initialisation.
    CvAnchors,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum DatasetName {
    /// ETH/UCY, leave-one-out (`eth_ucy` as the configs spell it also works).
    #[value(alias = "eth_ucy")]
    EthUcy,
    Sdd,
    /// Simulated crowds (`sgm-sim generate`, `<data_dir>/sim`).
    Sim,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum SplitName {
    Val,
    Test,
}

/// Score a Social Graph Mamba run, or a baseline, the way published tables are.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Args {
    /// ETH/UCY scene (eth, hotel, univ, zara1, zara2) or `all` [default: all]. With
    /// `--checkpoint`, the run's own data unless `--scene` or `--dataset` is given.
    #[arg(long)]
    scene: Option<String>,
    /// Dataset [default: eth-ucy].
    #[arg(long, value_enum)]
    dataset: Option<DatasetName>,
    /// Data directory (default: $SGM_DATA_DIR, else datasets/).
    #[arg(long)]
    data_dir: Option<PathBuf>,
    /// Where runs live: the model of scene S is <runs>/S (where runs/S does not exist, the
    /// shipped checkpoint models/S).
    #[arg(long, default_value = DEFAULT_RUNS)]
    runs: PathBuf,
    /// A run or model directory to evaluate instead of <runs>/<scene>.
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// Score a baseline instead of a model.
    #[arg(long, value_enum)]
    baseline: Option<Baseline>,
    /// Baselines scored on the same windows and printed beside a model's table, comma-separated
    /// (`cv-anchors`, the model's own initialisation, fits k-means on each scene's train split:
    /// seconds to a minute per scene on a CPU).
    #[arg(long, value_enum, value_delimiter = ',', default_value = "cvm,cvm-s")]
    compare: Vec<Baseline>,
    /// Print a model's table without the baselines beside it.
    #[arg(long, conflicts_with = "compare")]
    no_compare: bool,
    /// Modes K (the model's most probable K; CVM-S draws K).
    #[arg(long, default_value_t = 20)]
    k: usize,
    /// Split to score (val only for diagnostics: published numbers are on test).
    #[arg(long, value_enum, default_value = "test")]
    split: SplitName,
    /// Backend: cpu (the fastest CPU backend built in: flex, else ndarray), ndarray, flex,
    /// wgpu or cuda (the last two are cargo features).
    #[arg(long, default_value = sgm_core::DEFAULT_DEVICE)]
    device: String,
    /// Windows per forward pass.
    #[arg(long, default_value_t = 64)]
    batch_size: usize,
    /// Pick each agent's most probable mode so that the scene's most probable modes do not
    /// walk through each other (a decoding rule, not in the paper), for the model and for an
    /// extra CVM-S row; the K modes and minADE / minFDE stay as they are.
    #[arg(long)]
    scene_modes: bool,
    /// With --scene-modes: the least probability a mode may have, as a share of the agent's
    /// top one, to be picked in its place.
    #[arg(long, default_value_t = SceneModesConfig::default().min_ratio, requires = "scene_modes")]
    scene_min_ratio: f32,
    /// Report as each agent's most probable mode its mode of least expected ADE under its own
    /// mixture and a constant-velocity prior (a decoding rule, not in the paper), for the model
    /// and for an extra CVM-S row; applied before --scene-modes. The K modes and minADE /
    /// minFDE stay as they are.
    #[arg(long)]
    min_risk: bool,
    /// With --min-risk: the constant-velocity prior's weight, against the mixture's 1.
    #[arg(long, default_value_t = TopModeConfig::default().cv_weight, requires = "min_risk", value_parser = sgm_core::top_mode::TopModeConfig::parse_weight)]
    cv_weight: f32,
    /// Seed of CVM-S.
    #[arg(long, default_value_t = sgm_core::baselines::CVM_S_SEED)]
    seed: u64,
    /// Write the JSON report here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Print a markdown table instead of the plain one.
    #[arg(long)]
    markdown: bool,
    /// Write every prediction with its ground truth to this CSV.
    #[arg(long)]
    export_predictions: Option<PathBuf>,
    /// Draw PNG figures (observed, ground truth, K modes) into this directory.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Windows per kind to draw with --plot: this many best, worst and random ones.
    #[arg(long, default_value_t = 3)]
    plot_count: usize,
    /// Score every run under this directory and print the module-ablation and number-of-modes
    /// tables (each run on its own data's test split, with all its modes).
    #[arg(long, conflicts_with_all = ["checkpoint", "baseline", "plot", "export_predictions", "json"])]
    ablation: Option<PathBuf>,
    /// Runs (comma-separated) whose information flow to print: how far each agent's expected
    /// forecast moves per metre a neighbour's observed track moves, at initialisation and
    /// trained, on the first --flow-windows windows of each run's test split.
    #[arg(long, value_delimiter = ',', conflicts_with_all = ["checkpoint", "baseline", "plot", "export_predictions", "json", "ablation"])]
    flow: Vec<PathBuf>,
    /// Windows per run for --flow.
    #[arg(long, default_value_t = 40)]
    flow_windows: usize,
}

impl Args {
    /// The decoding rules `--min-risk` and `--scene-modes` ask for.
    fn decoding(&self) -> Decoding {
        Decoding {
            top_mode: self.min_risk.then_some(TopModeConfig {
                cv_weight: self.cv_weight,
            }),
            scene_modes: self.scene_modes.then_some(SceneModesConfig {
                min_ratio: self.scene_min_ratio,
                ..SceneModesConfig::default()
            }),
        }
    }

    /// The dataset asked for, or ETH/UCY.
    fn dataset_name(&self) -> DatasetName {
        self.dataset.unwrap_or(DatasetName::EthUcy)
    }

    /// Whether the data was named on the command line (and so overrides a run's own).
    fn data_given(&self) -> bool {
        self.scene.is_some() || self.dataset.is_some()
    }
}

/// The scenes to score: `None` is a `--checkpoint` run on its own data.
fn scenes(args: &Args) -> Result<Vec<Option<String>>> {
    if args.checkpoint.is_some() && !args.data_given() {
        // One run: its own config says which data it belongs to.
        return Ok(vec![None]);
    }
    let scene = args.scene.as_deref().unwrap_or("all");
    Ok(match args.dataset_name() {
        DatasetName::Sdd => vec![Some("sdd".into())],
        DatasetName::Sim => vec![Some("sim".into())],
        DatasetName::EthUcy if scene == "all" => EthUcyScene::ALL
            .iter()
            .map(|s| Some(s.name().to_string()))
            .collect(),
        DatasetName::EthUcy => {
            scene.parse::<EthUcyScene>()?;
            vec![Some(scene.to_string())]
        }
    })
}

fn default_dataset(args: &Args, scene: &str) -> Result<DatasetConfig> {
    Ok(match args.dataset_name() {
        DatasetName::Sdd => DatasetConfig::Sdd(SddConfig::default()),
        DatasetName::Sim => DatasetConfig::Sim(SimConfig::default()),
        DatasetName::EthUcy => {
            DatasetConfig::EthUcy(EthUcyConfig::new(scene.parse::<EthUcyScene>()?))
        }
    })
}

fn forecaster(
    args: &Args,
    scene: Option<&str>,
    data: &Path,
) -> Result<(Box<dyn Forecaster>, DatasetConfig, Option<SgmConfig>)> {
    if let Some(b) = args.baseline {
        let dataset = default_dataset(args, scene.unwrap_or("all"))?;
        let f = baseline(b, args, &dataset, data)?;
        return Ok((f, dataset, None));
    }
    let dir = match &args.checkpoint {
        Some(c) => c.clone(),
        // scenes() names a scene whenever there is no --checkpoint.
        None => run_or_shipped(&args.runs, scene.unwrap_or("all")),
    };
    let run = RunDir::open(&dir)?;
    // <runs>/<scene> and a bare --checkpoint score on the run's own [data]; --checkpoint with
    // --scene or --dataset scores on the data named.
    let dataset = match (scene, args.checkpoint.is_some()) {
        (Some(scene), true) => default_dataset(args, scene)?,
        (scene, _) => match (run.dataset()?, scene) {
            (Some(d), _) => d,
            (None, Some(scene)) => default_dataset(args, scene)?,
            (None, None) => anyhow::bail!(
                "{}: no config.toml, so the dataset is unknown: pass --dataset (and --scene)",
                dir.display()
            ),
        },
    };
    let (cfg, f) = run.forecaster(&device(&args.device)?, Some(args.k))?;
    if args.k > cfg.modes() {
        eprintln!(
            "note: the model predicts K = {} modes; scoring all of them (asked for {})",
            cfg.modes(),
            args.k
        );
    }
    Ok((Box::new(f), dataset, Some(cfg)))
}

/// The forecaster of a baseline on `dataset` (`cv-anchors` fits on its train split).
fn baseline(
    b: Baseline,
    args: &Args,
    dataset: &DatasetConfig,
    data: &Path,
) -> Result<Box<dyn Forecaster>> {
    Ok(match b {
        Baseline::Cvm => Box::new(ConstantVelocity::new()),
        Baseline::CvmS => Box::new(ConstantVelocity::cvm_s(args.k, args.seed)),
        Baseline::CvAnchors => {
            let train = load_windows(dataset, data, Split::Train)?;
            Box::new(sgm_core::anchors::cv_anchors(
                &train,
                args.k,
                sgm_core::anchors::SEED,
                &device(&args.device)?,
            )?)
        }
    })
}

/// `<runs>/<scene>`, or the checkpoint shipped in `models/<scene>` when there is no such run
/// and `--runs` was left at its default (a fresh clone scores the pretrained models).
fn run_or_shipped(runs: &Path, scene: &str) -> PathBuf {
    let run = runs.join(scene);
    let shipped = Path::new(SHIPPED).join(scene);
    if !run.exists() && runs == Path::new(DEFAULT_RUNS) && shipped.is_dir() {
        eprintln!(
            "{}: no such run; scoring the shipped checkpoint {}",
            run.display(),
            shipped.display()
        );
        return shipped;
    }
    run
}

/// The default `--runs`.
const DEFAULT_RUNS: &str = "runs";
/// Where the repository's pretrained checkpoints live.
const SHIPPED: &str = "models";

fn load_windows(dataset: &DatasetConfig, dir: &Path, split: Split) -> Result<Vec<Window>> {
    Ok(dataset
        .load(dir, split)
        .with_context(|| format!("loading {} {}", dataset.scene_label(), split.name()))?
        .windows)
}

/// Errors are one `error: a: b: c` line and a failure status ([`sgm_data::cli::exit_code`]).
fn main() -> std::process::ExitCode {
    sgm_data::cli::exit_code(run())
}

fn run() -> Result<()> {
    let args = Args::parse();
    let data = data_dir(args.data_dir.as_deref());
    if let Some(root) = &args.ablation {
        let device = device(&args.device)?;
        let runs = sgm_eval::ablation::score_runs(root, &data, &device, args.batch_size)?;
        print!(
            "{}",
            sgm_eval::ablation::AblationTables::new(&runs).render(args.markdown)
        );
        return Ok(());
    }
    if !args.flow.is_empty() {
        let device = device(&args.device)?;
        let rows = sgm_eval::flow::flow_rows(&args.flow, &data, &device, args.flow_windows, 2)?;
        print!("{}", sgm_eval::flow::render(&rows, args.markdown));
        return Ok(());
    }
    let split = match args.split {
        SplitName::Val => Split::Val,
        SplitName::Test => Split::Test,
    };
    let mut export = match &args.export_predictions {
        Some(p) => {
            let mut w =
                csv::Writer::from_path(p).with_context(|| format!("creating {}", p.display()))?;
            w.write_record(sgm_eval::export::HEADER)?;
            Some(w)
        }
        None => None,
    };
    // A model's table gets the baselines beside it, scored on the same windows.
    let compare: &[Baseline] = if args.no_compare || args.baseline.is_some() {
        &[]
    } else {
        &args.compare
    };
    let mut table = ReportBuilder::new(args.k);
    for scene in scenes(&args)? {
        let (f, dataset, model_cfg) = forecaster(&args, scene.as_deref(), &data)?;
        let mut f = args.decoding().wrap(f);
        let method = f.name();
        let windows = load_windows(&dataset, &data, split)?;
        if let Some(cfg) = &model_cfg {
            sgm_core::run::check_windowing(
                cfg,
                &method,
                &windows,
                &format!("{} {}", dataset.scene_label(), split.name()),
            )?;
        }
        let scene = scene.unwrap_or_else(|| dataset.scene_label());
        let mut baselines = compare
            .iter()
            .map(|&b| baseline(b, &args, &dataset, &data))
            .collect::<Result<Vec<_>>>()?;
        if compare.contains(&Baseline::CvmS) {
            baselines.extend(args.decoding().cvm_s(args.k, args.seed));
        }
        let mut kept = std::collections::BTreeMap::new();
        let eval = table.scene(
            &scene,
            f.as_mut(),
            &mut baselines,
            &windows,
            args.batch_size,
            |i, w, fc, _| {
                if let Some(out) = export.as_mut() {
                    sgm_eval::export::write_window(out, i, w, fc)?;
                }
                if args.plot.is_some() {
                    kept.insert(i, fc.clone());
                }
                Ok(())
            },
        )?;
        if let Some(dir) = &args.plot {
            let chosen = sgm_eval::plot::choose(&eval.windows, args.plot_count, args.seed);
            let caption = sgm_eval::plot::Caption {
                scene: &scene,
                split: split.name(),
                method: &method,
            };
            let files =
                sgm_eval::plot::draw_chosen(dir, caption, &chosen, &windows, &kept, &eval.windows)?;
            eprintln!("{scene}: {} figures in {}", files.len(), dir.display());
        }
    }
    if let Some(mut out) = export {
        out.flush()?;
    }
    let report = table.finish();
    if args.markdown {
        print!("{}", report.markdown());
    } else {
        print!("{}", report.text());
    }
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&report.json())?;
        sgm_model::checkpoint::write_atomic(path, text.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
