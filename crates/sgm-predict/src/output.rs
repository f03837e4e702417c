//! Writing each frame's forecasts as soon as the frame is complete: one JSON line per frame,
//! or CSV rows, rounded to what the model resolves.
//!
//! ```text
//! JSON  {"time", "people": [{"id", "times", "modes": [{"probability", "path": [[x, y], ...]}]}]}
//! CSV   time,id,mode,probability,step,t,x,y        (one row per frame, person, mode and step)
//! ```

use std::io::Write;

use anyhow::Result;
use serde_json::json;
use sgm_model::Forecast;

use crate::ids::IdMap;

/// How forecasts are written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum OutputFormat {
    /// One JSON object per frame.
    Json,
    /// One CSV row per (frame, person, mode, step).
    Csv,
}

/// Rounds for output: times to the microsecond, positions to 0.1 mm, probabilities to 1e-6
/// (the model computes in f32; more digits would be its rounding noise).
fn round(v: f64, unit: f64) -> f64 {
    let scale = unit.recip().round(); // 1e6, 1e4: exact, so the quotient is the nearest f64
    (v * scale).round() / scale
}

/// How forecasts are written: the format, the modes kept per person, the unit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Writing {
    /// JSON lines or CSV rows.
    pub(crate) format: OutputFormat,
    /// The most probable `top` modes per person (all K when `None`).
    pub(crate) top: Option<usize>,
    /// Model units per output unit: positions are divided by it.
    pub(crate) scale: f64,
}

/// Writes one frame's forecasts.
pub(crate) fn write_frame(
    out: &mut dyn Write,
    time: f64,
    people: &[Forecast],
    ids: &IdMap,
    opts: &Writing,
    wrote_header: &mut bool,
) -> Result<()> {
    let keep = |f: &Forecast| opts.top.map_or(f.modes.len(), |k| k.min(f.modes.len()));
    match opts.format {
        OutputFormat::Json => {
            let people: Vec<serde_json::Value> = people
                .iter()
                .map(|f| {
                    let times: Vec<f64> = f.times.iter().map(|&t| round(t, 1e-6)).collect();
                    let modes: Vec<serde_json::Value> = f.modes[..keep(f)]
                        .iter()
                        .map(|m| {
                            let path: Vec<[f64; 2]> = m
                                .path
                                .iter()
                                .map(|p| {
                                    [
                                        round(p[0] / opts.scale, 1e-4),
                                        round(p[1] / opts.scale, 1e-4),
                                    ]
                                })
                                .collect();
                            json!({
                                "probability": round(f64::from(m.probability), 1e-6),
                                "path": path,
                            })
                        })
                        .collect();
                    json!({ "id": ids.external(f.id).json(), "times": times, "modes": modes })
                })
                .collect();
            writeln!(
                out,
                "{}",
                json!({ "time": round(time, 1e-6), "people": people })
            )?;
        }
        OutputFormat::Csv => {
            if !*wrote_header {
                writeln!(out, "time,id,mode,probability,step,t,x,y")?;
                *wrote_header = true;
            }
            for f in people {
                for (m, mode) in f.modes[..keep(f)].iter().enumerate() {
                    for (s, (p, t)) in mode.path.iter().zip(&f.times).enumerate() {
                        writeln!(
                            out,
                            "{},{},{m},{},{},{},{},{}",
                            round(time, 1e-6),
                            csv_field(&ids.external(f.id).to_string()),
                            round(f64::from(mode.probability), 1e-6),
                            s + 1,
                            round(*t, 1e-6),
                            round(p[0] / opts.scale, 1e-4),
                            round(p[1] / opts.scale, 1e-4)
                        )?;
                    }
                }
            }
        }
    }
    Ok(())
}

/// `text` as one CSV field: quoted where it holds a comma, a quote or a line break.
fn csv_field(text: &str) -> std::borrow::Cow<'_, str> {
    if text.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", text.replace('"', "\"\"")).into()
    } else {
        text.into()
    }
}
