//! ```text
//! sgm-sim generate --out DIR --scenarios N --seed S [--layout crowd|follow] [--force]
//! sgm-sim navigate --checkpoint DIR --trials 100 --seed S [--steering force,planner]
//!                  [--params FILE] [--plot FILE] [--markdown] [--json FILE]
//! ```

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, ensure};
use clap::{Parser, Subcommand};
use sgm_core::RunDir;
use sgm_core::decoding::Decoding;
use sgm_core::scene_modes::SceneModesConfig;
use sgm_core::top_mode::TopModeConfig;
use sgm_model::{Predictor, PredictorSettings};
use sgm_sim::nav_plot::Panel;
use sgm_sim::navigate::{
    NavConfig, NavParams, OnlineConstantVelocity, OnlineForecaster, SgmOnline, Steering, Summary,
    TrialResult, TrialTrace, Variant, run_trial, table, trial_world,
};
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
        /// `crowd` (the paper's simulated crowds) or an interaction probe: `follow` (chains of
        /// walkers, each repeating its predecessor's path one second later).
        #[arg(long, default_value = "crowd")]
        layout: String,
        /// Replace a dataset already in `--out`.
        #[arg(long)]
        force: bool,
    },
    /// Drive the robot across simulated crowds with a social-force controller that reacts to
    /// current positions, to constant-velocity forecasts, and to SGM's forecasts; print the
    /// table of the paper's physical experiment.
    Navigate(NavigateArgs),
}

/// `sgm-sim navigate` options.
#[derive(Debug, clap::Args)]
struct NavigateArgs {
    /// A run or model directory of a model trained on simulated data (sgm-train --config
    /// configs/sim.toml writes runs/sim). Without it only the first two rows are run.
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// Trials per controller (the same crowds for each).
    #[arg(long, default_value_t = 100)]
    trials: usize,
    /// Seed of the crowds (salted: never the same crowds as `generate --seed`).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// How the robot steers: `force` (the social-force controller), `planner` (the sampling
    /// planner), or both (a row per variant and steering, each on the same crowds).
    #[arg(long, value_delimiter = ',', default_value = "force,planner")]
    steering: Vec<SteeringArg>,
    /// The controllers' parameters: a TOML file with `[controller]` and `[planner]` tables
    /// (every key optional; the defaults are the built-in ones).
    #[arg(long)]
    params: Option<PathBuf>,
    /// Backend of the model: cpu (the fastest CPU backend built in), ndarray, flex, wgpu or
    /// cuda.
    #[arg(long, default_value = sgm_core::DEFAULT_DEVICE)]
    device: String,
    /// Draw one trial (every controller side by side) to this PNG.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Which trial --plot draws.
    #[arg(long, default_value_t = 0)]
    plot_trial: usize,
    /// Apply `sgm-eval --min-risk` to SGM's forecast of each frame: each pedestrian's path of
    /// least expected error carries its top probability.
    #[arg(long)]
    min_risk: bool,
    /// Apply `sgm-eval --scene-modes` to SGM's forecast of each frame (after --min-risk): the
    /// pedestrians' most probable paths do not walk through each other.
    #[arg(long)]
    scene_modes: bool,
    /// Print a markdown table.
    #[arg(long)]
    markdown: bool,
    /// Write every trial's metrics and the summaries as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// `--steering` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum SteeringArg {
    Force,
    Planner,
}

impl From<SteeringArg> for Steering {
    fn from(s: SteeringArg) -> Self {
        match s {
            SteeringArg::Force => Steering::Force,
            SteeringArg::Planner => Steering::Planner,
        }
    }
}

fn navigate(a: NavigateArgs) -> Result<()> {
    ensure!(a.trials >= 1, "--trials must be at least 1");
    ensure!(
        a.plot.is_none() || a.plot_trial < a.trials,
        "--plot-trial {} is not among the {} trials",
        a.plot_trial,
        a.trials
    );
    let params = match &a.params {
        Some(path) => NavParams::read(path)?,
        None => NavParams::default(),
    };
    let mut steerings: Vec<Steering> = Vec::new();
    for s in &a.steering {
        let s = Steering::from(*s);
        if !steerings.contains(&s) {
            steerings.push(s);
        }
    }
    let cfg = NavConfig {
        controller: params.controller,
        planner: params.planner,
        ..NavConfig::default()
    };
    let frame_dt = 1.0 / cfg.scenario.fps;
    // Constant velocity forecasts over the model's horizon (the simulator's 20 frames without
    // one).
    let (t_pred, sgm): (usize, Option<Box<dyn OnlineForecaster>>) = match &a.checkpoint {
        Some(dir) => {
            let device = sgm_core::device(&a.device)?;
            let (model_cfg, model) = RunDir::open(dir)?.load(&device)?;
            ensure!(
                (model_cfg.dt - frame_dt).abs() < 1e-6,
                "{}: the model was trained on {} s steps; navigate observes the crowd every {frame_dt} s (train on configs/sim.toml)",
                dir.display(),
                model_cfg.dt
            );
            let predictor = SgmOnline {
                predictor: Predictor::new(model, &model_cfg, &device, PredictorSettings::default()),
                decoding: a.decoding(),
            };
            (model_cfg.t_pred, Some(Box::new(predictor)))
        }
        None => {
            eprintln!("note: no --checkpoint, so no SFM + SGM row");
            (20, None)
        }
    };
    let mut variants: Vec<(Variant, Option<Box<dyn OnlineForecaster>>)> = vec![
        (Variant::Reactive, None),
        (
            Variant::ConstantVelocity,
            Some(Box::new(OnlineConstantVelocity::new(t_pred, frame_dt))),
        ),
    ];
    if let Some(sgm) = sgm {
        variants.push((Variant::Sgm, Some(sgm)));
    }
    let started = Instant::now();
    let mut summaries = Vec::new();
    let mut all: Vec<(String, Vec<TrialResult>)> = Vec::new();
    let mut traces: Vec<TrialTrace> = Vec::new();
    for &steering in &steerings {
        let cfg = NavConfig {
            steering,
            ..cfg.clone()
        };
        for (variant, forecaster) in &mut variants {
            let label = steering.label(*variant);
            let t0 = Instant::now();
            let mut results = Vec::with_capacity(a.trials);
            for trial in 0..a.trials {
                let world = trial_world(&cfg.scenario, a.seed, trial);
                let mut trace = TrialTrace::default();
                let record = (a.plot.is_some() && trial == a.plot_trial).then_some(&mut trace);
                let f = forecaster
                    .as_mut()
                    .map(|f| f.as_mut() as &mut dyn OnlineForecaster);
                let r = run_trial(world, &cfg, f, record)
                    .with_context(|| format!("{label} trial {trial}"))?;
                results.push(r);
                if a.plot.is_some() && trial == a.plot_trial {
                    traces.push(trace);
                }
            }
            eprintln!(
                "{label}: {} trials in {:.1}s",
                a.trials,
                t0.elapsed().as_secs_f64()
            );
            summaries.push(Summary::new(*variant, steering, &results));
            all.push((label, results));
        }
    }
    print!("{}", table(&summaries, a.markdown));
    println!(
        "{} trials per controller, seed {}, {:.1}s in all",
        a.trials,
        a.seed,
        started.elapsed().as_secs_f64()
    );
    let rules = a.decoding();
    if a.checkpoint.is_some() && rules.any() {
        let named = rules.suffix();
        println!(
            "SGM's forecasts reordered by: {}",
            named.trim_start_matches(" + ")
        );
    }
    if let Some(path) = &a.plot {
        let world = trial_world(&cfg.scenario, a.seed, a.plot_trial);
        let goal = world
            .agents
            .iter()
            .find(|x| x.robot)
            .map(|r| r.goal)
            .unwrap_or_default();
        let panels: Vec<Panel> = all
            .iter()
            .zip(&traces)
            .map(|((label, results), trace)| Panel {
                label,
                trace,
                result: &results[a.plot_trial],
            })
            .collect();
        let model = a
            .checkpoint
            .as_ref()
            .map_or("no model (no --checkpoint)".to_string(), |c| {
                format!("SGM: {}", c.display())
            });
        let title = [
            format!("navigate · trial {} of seed {}", a.plot_trial, a.seed),
            format!("{model}; the same crowd for every controller"),
        ];
        sgm_sim::nav_plot::draw_trial(path, &panels, cfg.scenario.arena, goal, frame_dt, &title)?;
        eprintln!("trial {} drawn to {}", a.plot_trial, path.display());
    }
    if let Some(path) = &a.json {
        let trials: serde_json::Map<String, serde_json::Value> = all
            .iter()
            .map(|(label, r)| (label.clone(), serde_json::json!(r)))
            .collect();
        let text = serde_json::to_string_pretty(
            &serde_json::json!({"seed": a.seed, "params": params_used(&cfg), "summaries": summaries, "trials": trials}),
        )?;
        sgm_data::io::write_atomic(path, text.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

impl NavigateArgs {
    /// The decoding rules `--min-risk` and `--scene-modes` ask for (their defaults).
    fn decoding(&self) -> Decoding {
        Decoding {
            top_mode: self.min_risk.then(TopModeConfig::default),
            scene_modes: self.scene_modes.then(SceneModesConfig::default),
        }
    }
}

/// The parameters a run used, for its JSON.
fn params_used(cfg: &NavConfig) -> NavParams {
    NavParams {
        controller: cfg.controller,
        planner: cfg.planner.clone(),
    }
}

/// Errors are one `error: a: b: c` line and a failure status ([`sgm_data::cli::exit_code`]).
fn main() -> std::process::ExitCode {
    sgm_data::cli::exit_code(run())
}

fn run() -> Result<()> {
    match Args::parse().command {
        Command::Generate {
            out,
            scenarios,
            seed,
            layout,
            force,
        } => {
            let started = Instant::now();
            let probe = match layout.as_str() {
                "crowd" => None,
                name => Some(
                    sgm_sim::Probe::parse(name)
                        .map_err(|e| anyhow::anyhow!("--layout: {e} or \"crowd\""))?,
                ),
            };
            let cfg = ScenarioConfig {
                probe,
                ..Default::default()
            };
            let r = generate(&out, scenarios, seed, &cfg, force)?;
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
        Command::Navigate(args) => navigate(args)?,
    }
    Ok(())
}
