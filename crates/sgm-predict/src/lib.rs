//! `sgm-predict`'s stream: observation rows in, one forecast record per frame out,
//! through [`sgm_model::Predictor`].
//!
//! ```text
//! input   CSV with a header, `time,id,x,y` (seconds) or `frame,agent,x,y` (the tracks format
//!         `sgm-data convert` reads; time = frame / fps), or JSON lines with the same keys;
//!         the format is told by the first character ('{': JSON lines)
//! frames  consecutive rows with the same time are one frame
//! output  per frame: a JSON line {"time", "people": [{"id", "times", "modes": [{"probability",
//!         "path"}]}]}, or CSV rows time,id,mode,probability,step,t,x,y
//! ```
//!
//! A row that does not parse is reported with its line number and skipped; a frame the
//! predictor refuses (out of order, a NaN, a duplicate id, a jump) is reported with the line of
//! its first row and skipped; `strict` stops at the first of either.

use std::io::{BufRead, Write};

use anyhow::{Context, Result, bail};
use serde_json::json;
use sgm_model::{Forecast, Observation, Predictor};

/// How forecasts are written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum OutputFormat {
    /// One JSON object per frame.
    Json,
    /// One CSV row per (frame, person, mode, step).
    Csv,
}

/// What [`run`] is asked to do.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamOptions {
    /// Frames per second of `frame,agent,x,y` input (time = frame / fps).
    pub fps: Option<f64>,
    /// Keep each person's most probable `top` modes (all K when `None`).
    pub top: Option<usize>,
    /// Output format.
    pub format: OutputFormat,
    /// Stop at the first bad row or refused frame.
    pub strict: bool,
    /// Model units (metres) per input unit: positions are multiplied by it on the way in and
    /// forecasts divided by it on the way out (1 for metres; an SDD scene's metres per pixel
    /// for pixel tracks).
    pub scale: f64,
}

impl Default for StreamOptions {
    fn default() -> Self {
        StreamOptions {
            fps: None,
            top: None,
            format: OutputFormat::Json,
            strict: false,
            scale: 1.0,
        }
    }
}

/// What a stream did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StreamStats {
    /// Rows read (good ones).
    pub rows: usize,
    /// Frames taken by the predictor.
    pub frames: usize,
    /// Rows reported and skipped.
    pub bad_rows: usize,
    /// Frames the predictor refused.
    pub refused_frames: usize,
    /// Per-frame latency, update + forecast (ms), of every frame taken.
    pub latencies_ms: Vec<f64>,
}

impl StreamStats {
    /// Nearest-rank percentile `q` (0-100) of the latencies, if any.
    pub fn percentile(&self, q: f64) -> Option<f64> {
        let mut v = self.latencies_ms.clone();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        let rank = ((q / 100.0) * v.len() as f64).ceil().max(1.0) as usize;
        Some(v[rank.min(v.len()) - 1])
    }

    /// One line for stderr: frames, rows, skips and latency percentiles.
    pub fn summary(&self) -> String {
        let p = |q| self.percentile(q).map_or("-".into(), |v| format!("{v:.2}"));
        format!(
            "{} frames from {} rows ({} rows skipped, {} frames refused); per-frame latency (update + forecast) ms: p50 {} p90 {} p99 {} max {}",
            self.frames,
            self.rows,
            self.bad_rows,
            self.refused_frames,
            p(50.0),
            p(90.0),
            p(99.0),
            p(100.0)
        )
    }
}

/// One observation row and the line it came from.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Row {
    line: usize,
    time: f64,
    obs: Observation,
}

/// Which columns (CSV) or keys (JSON) hold the time, id and position.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Columns {
    /// Index of `time` or `frame`; `frame` when `by_frame`.
    time: usize,
    id: usize,
    x: usize,
    y: usize,
    by_frame: bool,
}

impl Columns {
    fn from_header(names: &[&str], fps: Option<f64>) -> Result<Self> {
        let find = |want: &[&str]| names.iter().position(|n| want.contains(&n.trim()));
        let (time, by_frame) = match (find(&["time"]), find(&["frame"])) {
            (Some(t), _) => (t, false),
            (None, Some(f)) => (f, true),
            (None, None) => bail!(
                "line 1: the header {:?} has no `time` (seconds) or `frame` column",
                names.join(",")
            ),
        };
        if by_frame && fps.is_none() {
            bail!("line 1: `frame` columns need --fps to turn frames into seconds");
        }
        let need = |want: &[&str], name: &str| {
            find(want).with_context(|| {
                format!(
                    "line 1: the header {:?} has no `{name}` column",
                    names.join(",")
                )
            })
        };
        Ok(Self {
            time,
            id: need(&["id", "agent"], "id")?,
            x: need(&["x"], "x")?,
            y: need(&["y"], "y")?,
            by_frame,
        })
    }
}

/// A row's fields by column, with the line's number in every error.
fn parse_row(
    line: usize,
    field: impl Fn(usize) -> Option<String>,
    cols: &Columns,
    fps: Option<f64>,
) -> std::result::Result<Row, String> {
    let get = |i: usize, name: &str| {
        field(i).ok_or_else(|| format!("line {line}: field `{name}` is missing"))
    };
    let number = |i: usize, name: &str| -> std::result::Result<f64, String> {
        let text = get(i, name)?;
        text.trim()
            .parse::<f64>()
            .map_err(|_| format!("line {line}: field `{name}`: expected a number, found {text:?}"))
    };
    let time_name = if cols.by_frame { "frame" } else { "time" };
    let t = number(cols.time, time_name)?;
    let time = match (cols.by_frame, fps) {
        (true, Some(fps)) => t / fps,
        _ => t,
    };
    let id_text = get(cols.id, "id")?;
    let id = id_text
        .trim()
        .parse::<f64>()
        .ok()
        .filter(|v| v.fract() == 0.0 && v.is_finite())
        .map(|v| v as i64)
        .ok_or_else(|| {
            format!("line {line}: field `id`: expected an integer, found {id_text:?}")
        })?;
    Ok(Row {
        line,
        time,
        obs: Observation {
            id,
            x: number(cols.x, "x")?,
            y: number(cols.y, "y")?,
        },
    })
}

/// Rounds for output: times to the microsecond, positions to 0.1 mm, probabilities to 1e-6
/// (the model computes in f32; more digits would be its rounding noise).
fn round(v: f64, unit: f64) -> f64 {
    let scale = unit.recip().round(); // 1e6, 1e4: exact, so the quotient is the nearest f64
    (v * scale).round() / scale
}

/// Writes one frame's forecasts.
fn write_frame(
    out: &mut dyn Write,
    time: f64,
    people: &[Forecast],
    opts: &StreamOptions,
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
                    json!({ "id": f.id, "times": times, "modes": modes })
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
                            f.id,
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

/// The frame being gathered: its time, first line and rows.
struct Pending {
    time: f64,
    line: usize,
    rows: Vec<Observation>,
}

/// A stream in progress.
struct Stream<'a> {
    predictor: &'a mut Predictor,
    out: &'a mut dyn Write,
    err: &'a mut dyn Write,
    opts: &'a StreamOptions,
    stats: StreamStats,
    pending: Option<Pending>,
    wrote_header: bool,
}

impl Stream<'_> {
    /// Gives the predictor the gathered frame and writes its forecasts.
    fn flush(&mut self) -> Result<()> {
        let Some(p) = self.pending.take() else {
            return Ok(());
        };
        let start = std::time::Instant::now();
        let taken = self
            .predictor
            .update(p.time, &p.rows)
            .map_err(|e| format!("line {}: {e}", p.line))
            .and_then(|()| {
                self.predictor
                    .forecast()
                    .map_err(|e| format!("line {}: reading the forecast: {e:?}", p.line))
            });
        match taken {
            Ok(people) => {
                self.stats
                    .latencies_ms
                    .push(start.elapsed().as_secs_f64() * 1e3);
                self.stats.frames += 1;
                write_frame(self.out, p.time, &people, self.opts, &mut self.wrote_header)
            }
            Err(message) => {
                self.stats.refused_frames += 1;
                if self.opts.strict {
                    bail!("{message}");
                }
                writeln!(self.err, "{message}; frame skipped")?;
                Ok(())
            }
        }
    }

    /// One parsed (or failed) row.
    fn take(&mut self, row: std::result::Result<Row, String>) -> Result<()> {
        let mut row = match row {
            Ok(row) => row,
            Err(message) => {
                self.stats.bad_rows += 1;
                if self.opts.strict {
                    bail!("{message}");
                }
                writeln!(self.err, "{message}; row skipped")?;
                return Ok(());
            }
        };
        self.stats.rows += 1;
        row.obs.x *= self.opts.scale;
        row.obs.y *= self.opts.scale;
        match &mut self.pending {
            Some(p) if p.time == row.time => p.rows.push(row.obs),
            _ => {
                self.flush()?;
                self.pending = Some(Pending {
                    time: row.time,
                    line: row.line,
                    rows: vec![row.obs],
                });
            }
        }
        Ok(())
    }
}

/// The shipped models (`models/<name>`), each with the words a file or folder name may call
/// its kind of data by (ETH/UCY's file names, SDD's scenes).
pub const SHIPPED: &[(&str, &[&str])] = &[
    ("eth", &["eth"]),
    ("hotel", &["hotel"]),
    ("univ", &["univ", "uni", "students001", "students003"]),
    ("zara1", &["zara1", "zara01"]),
    ("zara2", &["zara2", "zara02"]),
    (
        "sdd",
        &[
            "sdd",
            "stanford",
            "bookstore",
            "coupa",
            "deathcircle",
            "gates",
            "hyang",
            "little",
            "nexus",
            "quad",
        ],
    ),
    ("sim", &["sim", "simulated"]),
];

/// The model used when nothing names one: the ETH/UCY model trained on the other four scenes.
pub const FALLBACK: &str = "univ";

/// The shipped model a path names by its words (split at anything not a letter or digit,
/// case-folded): the file name first, then its folders from the nearest up. A name that calls
/// two kinds of data (or `eth_ucy`, all five scenes) says nothing.
pub fn scene_of_path(path: &std::path::Path) -> Option<&'static str> {
    let parts: Vec<String> = path
        .iter()
        .rev()
        .enumerate()
        .map(|(i, part)| {
            let part = part.to_string_lossy().to_lowercase();
            // The file name without its extension.
            if i == 0 {
                part.rsplit_once('.')
                    .map_or(part.clone(), |(stem, _)| stem.to_string())
            } else {
                part
            }
        })
        .collect();
    for part in parts {
        if matches!(part.as_str(), "eth_ucy" | "ethucy" | "eth-ucy") {
            continue;
        }
        let words: Vec<&str> = part.split(|c: char| !c.is_ascii_alphanumeric()).collect();
        let named: std::collections::BTreeSet<&'static str> = SHIPPED
            .iter()
            .filter(|(_, aliases)| words.iter().any(|w| aliases.contains(w)))
            .map(|(name, _)| *name)
            .collect();
        if named.len() == 1 {
            return named.into_iter().next();
        }
    }
    None
}

/// Which model `sgm-predict` loads, and why: `checkpoint` when given; else `models/<scene>`
/// for `scene`; else the shipped model for the scene type the input file's name calls its data
/// by ([`scene_of_path`]); else `models/univ` ([`FALLBACK`]).
///
/// # Errors
/// A `scene` that is not a shipped model's name, or a chosen `models/<name>` that is not there.
pub fn choose_checkpoint(
    checkpoint: Option<&std::path::Path>,
    scene: Option<&str>,
    input: Option<&std::path::Path>,
    models: &std::path::Path,
) -> Result<(std::path::PathBuf, String)> {
    if let Some(dir) = checkpoint {
        return Ok((dir.to_path_buf(), "--checkpoint".into()));
    }
    let names = || {
        SHIPPED
            .iter()
            .map(|(n, _)| *n)
            .collect::<Vec<_>>()
            .join(", ")
    };
    let (name, why) = match (scene, input.and_then(scene_of_path)) {
        (Some(scene), _) => {
            let Some((name, _)) = SHIPPED.iter().find(|(n, _)| *n == scene) else {
                bail!("--scene {scene}: not a shipped model (one of {})", names());
            };
            (*name, format!("--scene {name}"))
        }
        (None, Some(name)) => {
            let file = input.map(|p| p.display().to_string()).unwrap_or_default();
            (name, format!("{file} names {name}'s data"))
        }
        (None, None) => (
            FALLBACK,
            "the default: no --checkpoint or --scene, and the input's name calls no scene"
                .to_string(),
        ),
    };
    let dir = models.join(name);
    if !dir.join("model_config.json").is_file() {
        bail!(
            "{}: no shipped model there ({why}); run from the repository root, set \
             --models-dir (SGM_MODELS_DIR), or pass --checkpoint",
            dir.display()
        );
    }
    Ok((dir, why))
}

/// The row of one JSON line (its keys play the CSV header's part).
fn json_row(line_no: usize, line: &str, fps: Option<f64>) -> std::result::Result<Row, String> {
    let obj = serde_json::from_str::<serde_json::Map<String, serde_json::Value>>(line)
        .map_err(|e| format!("line {line_no}: not a JSON object: {e}"))?;
    let keys: Vec<&str> = obj.keys().map(String::as_str).collect();
    let cols = Columns::from_header(&keys, fps)
        .map_err(|e| format!("{e:#}").replacen("line 1", &format!("line {line_no}"), 1))?;
    let values: Vec<Option<String>> = obj
        .values()
        .map(|v| match v {
            serde_json::Value::String(s) => Some(s.clone()),
            serde_json::Value::Number(n) => Some(n.to_string()),
            _ => None,
        })
        .collect();
    parse_row(line_no, |i| values.get(i).cloned().flatten(), &cols, fps)
}

/// Reads `input` to its end, feeding `predictor` frame by frame and writing forecasts to
/// `out`; reports skipped rows and refused frames on `err`.
///
/// # Errors
/// Unreadable input, a CSV header without the needed columns, a failed write, a scale that is
/// not a positive number, or (with `strict`) the first bad row or refused frame.
pub fn run(
    predictor: &mut Predictor,
    mut input: impl BufRead,
    out: &mut dyn Write,
    err: &mut dyn Write,
    opts: &StreamOptions,
) -> Result<StreamStats> {
    if !(opts.scale.is_finite() && opts.scale > 0.0) {
        bail!(
            "the scale must be a positive number of model units per input unit, not {}",
            opts.scale
        );
    }
    let json_lines = input
        .fill_buf()
        .context("reading the input")?
        .iter()
        .find(|b| !b.is_ascii_whitespace())
        == Some(&b'{');
    let mut stream = Stream {
        predictor,
        out,
        err,
        opts,
        stats: StreamStats::default(),
        pending: None,
        wrote_header: false,
    };
    if json_lines {
        for (k, line) in input.lines().enumerate() {
            let line = line.with_context(|| format!("reading line {}", k + 1))?;
            if !line.trim().is_empty() {
                stream.take(json_row(k + 1, &line, opts.fps))?;
            }
        }
    } else {
        let mut reader = csv::ReaderBuilder::new()
            .flexible(true)
            .trim(csv::Trim::All)
            .from_reader(input);
        let header = reader
            .headers()
            .context("line 1: reading the CSV header")?
            .clone();
        let names: Vec<&str> = header.iter().collect();
        let cols = Columns::from_header(&names, opts.fps)?;
        for record in reader.records() {
            let row = match record {
                Ok(r) => {
                    let line = r.position().map_or(0, |p| p.line() as usize);
                    parse_row(line, |i| r.get(i).map(str::to_string), &cols, opts.fps)
                }
                Err(e) => {
                    let line = e.position().map_or(0, |p| p.line() as usize);
                    Err(format!("line {line}: {e}"))
                }
            };
            stream.take(row)?;
        }
    }
    stream.flush()?;
    Ok(stream.stats)
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::prelude::*;
    use sgm_model::{PredictorSettings, SgmConfig};

    fn predictor() -> Predictor {
        #[allow(deprecated)]
        let device = Device::ndarray();
        device.seed(3);
        let config = SgmConfig::cpu()
            .with_d_model(16)
            .with_d_embed(8)
            .with_d_state(4)
            .with_modes(3)
            .with_t_obs(4)
            .with_t_pred(2)
            .with_decoder_hidden(8)
            .with_dt(0.4);
        Predictor::new(
            config.init(&device),
            &config,
            &device,
            PredictorSettings::default(),
        )
    }

    fn opts(format: OutputFormat) -> StreamOptions {
        StreamOptions {
            format,
            ..StreamOptions::default()
        }
    }

    fn go(input: &str, opts: &StreamOptions) -> (Result<StreamStats>, String, String) {
        let (mut out, mut err) = (Vec::new(), Vec::new());
        let r = run(&mut predictor(), input.as_bytes(), &mut out, &mut err, opts);
        (
            r,
            String::from_utf8(out).unwrap(),
            String::from_utf8(err).unwrap(),
        )
    }

    #[test]
    fn input_names_pick_the_shipped_model_for_their_data() {
        use std::path::Path;
        let of = |p: &str| scene_of_path(Path::new(p));
        assert_eq!(of("examples/streaming/zara1_tracks.csv"), Some("zara1"));
        assert_eq!(of("/data/eth_ucy/hotel/test/biwi_hotel.txt"), Some("hotel"));
        assert_eq!(of("/data/eth_ucy/univ/test/students003.txt"), Some("univ"));
        assert_eq!(of("crowds_zara02.txt"), Some("zara2"));
        assert_eq!(of("/data/eth_ucy/tracks.csv"), None, "eth_ucy is all five");
        assert_eq!(of("runs/SDD/DeathCircle-video1.csv"), Some("sdd"));
        assert_eq!(of("sim/test/scene_004.txt"), Some("sim"));
        assert_eq!(of("hotel_vs_zara1.csv"), None, "two kinds: no word");
        assert_eq!(
            of("my/hotel/hotel_vs_zara1.csv"),
            Some("hotel"),
            "then its folder"
        );
        assert_eq!(of("lab/tracker.csv"), None);
        assert_eq!(of("gatesville.csv"), None, "whole words only");

        let root = tempfile::tempdir().unwrap();
        let models = root.path();
        for name in ["univ", "zara1"] {
            std::fs::create_dir_all(models.join(name)).unwrap();
            std::fs::write(models.join(name).join("model_config.json"), "{}").unwrap();
        }
        let choose = |c: Option<&str>, s: Option<&str>, i: Option<&str>| {
            choose_checkpoint(c.map(Path::new), s, i.map(Path::new), models)
        };
        let (dir, why) = choose(Some("runs/x/best"), Some("zara1"), None).unwrap();
        assert_eq!(
            (dir.as_path(), why.as_str()),
            (Path::new("runs/x/best"), "--checkpoint")
        );
        let (dir, why) = choose(None, Some("zara1"), Some("hotel.csv")).unwrap();
        assert_eq!(dir, models.join("zara1"));
        assert_eq!(why, "--scene zara1");
        let (dir, why) = choose(None, None, Some("examples/zara1_tracks.csv")).unwrap();
        assert_eq!(dir, models.join("zara1"));
        assert!(why.contains("zara1_tracks.csv names zara1"), "{why}");
        let (dir, why) = choose(None, None, None).unwrap();
        assert_eq!(dir, models.join("univ"));
        assert!(why.contains("default"), "{why}");
        let e = choose(None, Some("atlantis"), None)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("--scene atlantis") && e.contains("zara1, zara2"),
            "{e}"
        );
        let e = choose(None, None, Some("biwi_hotel.txt"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("hotel: no shipped model there") && e.contains("--checkpoint"),
            "{e}"
        );
    }

    /// Pixel tracks with a scale give the metre tracks' forecasts, in pixels.
    #[test]
    fn a_scale_maps_input_units_to_the_models_and_back() {
        let metres = "time,id,x,y\n0.0,1,0.0,0.0\n0.0,2,5.0,1.0\n0.4,1,0.5,0.0\n0.4,2,4.5,1.0\n";
        let pixels =
            "time,id,x,y\n0.0,1,0.0,0.0\n0.0,2,250.0,50.0\n0.4,1,25.0,0.0\n0.4,2,225.0,50.0\n";
        let (_, m, _) = go(metres, &opts(OutputFormat::Json));
        let scaled = StreamOptions {
            scale: 0.02,
            ..opts(OutputFormat::Json)
        };
        let (r, px, err) = go(pixels, &scaled);
        r.unwrap();
        assert!(err.is_empty(), "{err}");
        let last = |s: &str| -> serde_json::Value {
            serde_json::from_str(s.lines().last().unwrap()).unwrap()
        };
        let (m, px) = (last(&m), last(&px));
        let path = |v: &serde_json::Value| -> Vec<f64> {
            v["people"][1]["modes"][0]["path"]
                .as_array()
                .unwrap()
                .iter()
                .flat_map(|p| [p[0].as_f64().unwrap(), p[1].as_f64().unwrap()])
                .collect()
        };
        let (a, b) = (path(&m), path(&px));
        assert!(!a.is_empty());
        for (a, b) in a.iter().zip(&b) {
            assert!((a * 50.0 - b).abs() < 1e-2, "{a} m against {b} px");
        }
        assert!(
            a.iter().any(|v| v.abs() > 1.0),
            "the forecast is not at the origin"
        );
        // A scale that is no scale.
        for bad in [0.0, -1.0, f64::NAN] {
            let o = StreamOptions {
                scale: bad,
                ..opts(OutputFormat::Json)
            };
            assert!(go(metres, &o).0.is_err());
        }
    }

    /// Two walkers over three frames: a JSON line per frame, people once seen twice, K modes
    /// or `top` of them, times after the frame's.
    #[test]
    fn csv_rows_become_one_json_line_per_frame() {
        let input = "time,id,x,y\n0.0,1,0.0,0.0\n0.0,2,5.0,0.0\n0.4,1,0.5,0.0\n0.4,2,4.5,0.0\n0.8,1,1.0,0.0\n";
        let (r, out, err) = go(input, &opts(OutputFormat::Json));
        let stats = r.unwrap();
        assert_eq!((stats.rows, stats.frames, stats.bad_rows), (5, 3, 0));
        assert!(err.is_empty(), "{err}");
        let lines: Vec<serde_json::Value> = out
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines.len(), 3);
        assert_eq!(lines[0]["people"].as_array().unwrap().len(), 0, "seen once");
        let people = lines[2]["people"].as_array().unwrap();
        assert_eq!(people.len(), 2, "id 2 unseen at 0.8 but tracked");
        assert_eq!(people[0]["modes"].as_array().unwrap().len(), 3);
        assert_eq!(
            people[0]["times"][0].as_f64().unwrap(),
            1.2,
            "rounded to the µs"
        );
        let mut top = opts(OutputFormat::Json);
        top.top = Some(1);
        let (_, out, _) = go(input, &top);
        let last: serde_json::Value = serde_json::from_str(out.lines().last().unwrap()).unwrap();
        assert_eq!(last["people"][0]["modes"].as_array().unwrap().len(), 1);
        let p = last["people"][0]["modes"][0]["probability"]
            .as_f64()
            .unwrap();
        let all: serde_json::Value = serde_json::from_str(
            go(input, &opts(OutputFormat::Json))
                .1
                .lines()
                .last()
                .unwrap(),
        )
        .unwrap();
        let max = all["people"][0]["modes"]
            .as_array()
            .unwrap()
            .iter()
            .map(|m| m["probability"].as_f64().unwrap())
            .fold(0.0, f64::max);
        assert_eq!(p, max, "top 1 is the most probable");
        assert!(stats.percentile(50.0).unwrap() > 0.0);
        assert!(stats.summary().contains("3 frames from 5 rows"));
    }

    #[test]
    fn frame_columns_json_lines_and_csv_output() {
        let input = "frame,agent,x,y\n0,1,0.0,0.0\n4,1,0.5,0.0\n";
        let mut o = opts(OutputFormat::Csv);
        assert!(go(input, &o).0.unwrap_err().to_string().contains("--fps"));
        o.fps = Some(10.0);
        let (r, out, _) = go(input, &o);
        assert_eq!(r.unwrap().frames, 2);
        let rows: Vec<&str> = out.lines().collect();
        assert_eq!(rows[0], "time,id,mode,probability,step,t,x,y");
        assert_eq!(rows.len(), 1 + 3 * 2, "K 3 × T' 2 for the one person");
        assert!(rows[1].starts_with("0.4,1,0,"), "{}", rows[1]);
        let json = "{\"time\": 0.0, \"id\": 3, \"x\": 1.0, \"y\": 2.0}\n{\"time\": 0.4, \"id\": 3, \"x\": 1.2, \"y\": 2.0}\n";
        let (r, out, _) = go(json, &opts(OutputFormat::Json));
        assert_eq!(r.unwrap().frames, 2);
        assert!(out.lines().last().unwrap().contains("\"id\":3"));
    }

    /// A bad row is reported with its line and skipped; a refused frame with its first line;
    /// the stream goes on; `strict` stops at the first.
    #[test]
    fn bad_rows_and_refused_frames_are_reported_by_line() {
        let input = "time,id,x,y\n0.0,1,0.0,0.0\n0.4,1,abc,0.0\n0.4,1,0.5,0.0\n0.2,1,0.7,0.0\n0.8,1,1.0,0.0\n0.8,2,nan,0.0\n1.2,1,1.5,0.0\n";
        let (r, out, err) = go(input, &opts(OutputFormat::Json));
        let stats = r.unwrap();
        assert!(
            err.contains("line 3: field `x`: expected a number, found \"abc\"; row skipped"),
            "{err}"
        );
        assert!(
            err.contains("line 5: frame at time 0.2 s is not after"),
            "{err}"
        );
        assert!(
            err.contains("line 6: id 2 at time 0.8 s: position (NaN, 0)"),
            "{err}"
        );
        assert_eq!(
            (stats.bad_rows, stats.refused_frames, stats.frames),
            (1, 2, 3)
        );
        assert_eq!(out.lines().count(), 3);
        let mut strict = opts(OutputFormat::Json);
        strict.strict = true;
        let e = go(input, &strict).0.unwrap_err().to_string();
        assert!(e.starts_with("line 3: field `x`"), "{e}");
        let e = go("time,id,y\n", &strict).0.unwrap_err().to_string();
        assert!(e.contains("no `x` column"), "{e}");
    }
}
