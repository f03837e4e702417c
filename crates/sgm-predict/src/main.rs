//! `sgm-predict`: forecasts from a live stream of observations.
//!
//! ```text
//! sgm-predict --checkpoint models/zara1 < tracks.csv > forecasts.jsonl
//! sgm-predict --input examples/streaming/zara1_tracks.csv   # models/zara1, from the name
//! tracker | sgm-predict --scene sim --robot 0 --top 3 --format csv
//! ```
//!
//! Reads `time,id,x,y` CSV (or `frame,agent,x,y` with `--fps`, or JSON lines with those keys)
//! from a file or stdin, writes one JSON line per frame (or CSV rows) with every tracked
//! person's modes, and prints its per-frame latency percentiles to stderr at the end
//! (`sgm_predict`).

use std::io::{BufReader, BufWriter, Write};
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Parser;
use sgm_core::device;
use sgm_core::shipped::choose_checkpoint;
use sgm_model::{Predictor, PredictorSettings};
use sgm_predict::{OutputFormat, StreamOptions, run};

/// Forecast every tracked person's K futures, frame by frame, from a stream of observations.
#[derive(Debug, Parser)]
#[command(
    name = "sgm-predict",
    version,
    after_help = "Input: CSV with a header (time,id,x,y in seconds and metres, or frame,agent,x,y with --fps), \
or JSON lines with those keys. Rows of one time are one frame. A frame is answered (one JSON line, or CSV rows, \
flushed at once) when it ends: at the first row of a later time, or at once at an end marker:\n  \
CSV / JSON lines: a blank line after the frame's rows\n  \
JSON lines: a whole frame as one line, {\"time\": 0.4, \"people\": [{\"id\": 1, \"x\": 0.5, \"y\": 2.0}, ...]}\n\
Ids are integers or any text (UUIDs, names), echoed back as given; an integer id must fit in 64 bits."
)]
struct Args {
    /// Model directory (a run's `best/` or a shipped `models/<scene>`). Default: the shipped
    /// model for `--scene`, else for the scene the input file's name calls its data by
    /// (`zara1_tracks.csv` → `models/zara1`; SDD scene names → `models/sdd`), else
    /// `models/univ`, the ETH/UCY model trained on the other four scenes. Which one and why
    /// goes to stderr.
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// Use the shipped model of this scene type: eth, hotel, univ, zara1, zara2, sdd or sim.
    #[arg(long)]
    scene: Option<String>,
    /// Where the shipped models are.
    #[arg(long, env = "SGM_MODELS_DIR", default_value = "models")]
    models_dir: PathBuf,
    /// Observations file (CSV with a header, or JSON lines); default stdin.
    #[arg(long)]
    input: Option<PathBuf>,
    /// Where the forecasts go; default stdout.
    #[arg(long)]
    output: Option<PathBuf>,
    /// Output format.
    #[arg(long, value_enum, default_value = "json")]
    format: OutputFormat,
    /// Keep each person's most probable N modes (default: all K).
    #[arg(long)]
    top: Option<usize>,
    /// Reorder each frame's paths so that the people's first (most probable) modes do not walk
    /// through each other: each person, most confident first, gets the most probable of its
    /// paths (at least a tenth as likely as its top one) that clears the others' by 0.2 m.
    #[arg(long)]
    scene_modes: bool,
    /// Put first each person's path of least expected error under its own probabilities
    /// (`sgm-eval --min-risk`), before --scene-modes; the probabilities stay in place.
    #[arg(long)]
    min_risk: bool,
    /// With --min-risk: the weight of a constant-velocity prior in that error (0: none, the
    /// value chosen on val).
    #[arg(long, default_value_t = sgm_core::top_mode::TopModeConfig::default().cv_weight, requires = "min_risk", value_parser = sgm_core::top_mode::TopModeConfig::parse_weight)]
    cv_weight: f32,
    /// Frames per second of `frame,agent,x,y` input.
    #[arg(long)]
    fps: Option<f64>,
    /// The robot's id (an integer or text, as the stream writes it): forecast too, and the ego
    /// of the robot-centric frame.
    #[arg(long)]
    robot: Option<String>,
    /// Seconds an id may go unseen before it is dropped.
    #[arg(long, default_value_t = 1.0)]
    max_unseen: f64,
    /// m/s: faster moves between two observations of an id are refused (id switches).
    #[arg(long, default_value_t = 12.0)]
    max_speed: f64,
    /// Model units (metres) per input unit: 1 for metres; for pixel tracks the scene's metres
    /// per pixel (SDD's are in the dataset's `meters_per_pixel.csv`). Forecasts come back in
    /// the input's units.
    #[arg(long, default_value_t = 1.0)]
    scale: f64,
    /// Stop at the first bad row or refused frame (default: report it on stderr, go on).
    #[arg(long)]
    strict: bool,
    /// Backend: cpu (the fastest CPU backend built in: flex, else ndarray), ndarray, flex,
    /// wgpu or cuda (the last two are cargo features).
    #[arg(long, default_value = sgm_core::DEFAULT_DEVICE)]
    device: String,
}

fn main() -> std::process::ExitCode {
    sgm_data::cli::exit_code(run_stream())
}

fn run_stream() -> Result<()> {
    let args = Args::parse();
    let device = device(&args.device)?;
    let (checkpoint, why) = choose_checkpoint(
        args.checkpoint.as_deref(),
        args.scene.as_deref(),
        args.input.as_deref(),
        &args.models_dir,
    )?;
    eprintln!("sgm-predict: model {} ({why})", checkpoint.display());
    let mut predictor = Predictor::load(&checkpoint, &device)
        .with_context(|| format!("loading the model in {}", checkpoint.display()))?
        .with_settings(PredictorSettings {
            max_unseen: args.max_unseen,
            max_speed: args.max_speed,
            robot: None,
        });
    let input: Box<dyn std::io::BufRead> = match &args.input {
        Some(path) => Box::new(BufReader::new(
            std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?,
        )),
        None => Box::new(std::io::stdin().lock()),
    };
    let mut out: Box<dyn Write> = match &args.output {
        Some(path) => Box::new(BufWriter::new(
            std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?,
        )),
        None => Box::new(BufWriter::new(std::io::stdout().lock())),
    };
    let opts = StreamOptions {
        fps: args.fps,
        top: args.top,
        decoding: sgm_core::decoding::Decoding {
            top_mode: args.min_risk.then_some(sgm_core::top_mode::TopModeConfig {
                cv_weight: args.cv_weight,
            }),
            scene_modes: args
                .scene_modes
                .then(sgm_core::scene_modes::SceneModesConfig::default),
        },
        format: args.format,
        strict: args.strict,
        scale: args.scale,
        robot: args.robot.clone(),
    };
    let source = args
        .input
        .as_ref()
        .map_or("stdin".to_string(), |p| p.display().to_string());
    let stats = run(
        &mut predictor,
        input,
        &mut out,
        &mut std::io::stderr(),
        &opts,
    )
    .with_context(|| source.clone())?;
    out.flush()?;
    eprintln!("sgm-predict: {source}: {}", stats.summary());
    Ok(())
}
