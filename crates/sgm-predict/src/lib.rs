//! `sgm-predict`'s stream: observation rows in, one forecast record per frame out,
//! through [`sgm_model::Predictor`].
//!
//! ```text
//! input   CSV with a header, `time,id,x,y` (seconds) or `frame,agent,x,y` (the tracks format
//!         `sgm-data convert` reads; time = frame / fps), or JSON lines with the same keys;
//!         the format is told by the first character ('{': JSON lines)
//! frames  consecutive rows with the same time are one frame; a frame ends at the first row of
//!         a later time, at an end marker, or at the end of the input. End markers, so that a
//!         frame is answered as soon as it is complete: a blank line (CSV or JSON lines), or a
//!         whole frame as one JSON line, {"time": t, "people": [{"id", "x", "y"}, ...]}
//! ids     integers (any that fits in 64 bits) or any other text, a UUID or a name (CSV); a
//!         number or a string (JSON); each is echoed back as it came
//! output  per frame: a JSON line {"time", "people": [{"id", "times", "modes": [{"probability",
//!         "path"}]}]}, or CSV rows time,id,mode,probability,step,t,x,y; written and flushed
//!         as soon as the frame is complete
//! ```
//!
//! A row that does not parse is reported with its line number and skipped; a frame the
//! predictor refuses (out of order, a NaN, a duplicate id, a jump) is reported with the line of
//! its first row and skipped, leaving the predictor as it was; `strict` stops at the first of
//! either.

use std::io::{BufRead, Write};

use anyhow::{Context, Result, bail};
use serde_json::json;
use sgm_model::{Forecast, Observation, Predictor, PredictorSettings};
use std::collections::HashMap;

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
    /// The robot's id as the stream writes it (an integer or text): the ego of the
    /// robot-centric frame. `None`: the predictor's own setting.
    pub robot: Option<String>,
}

impl Default for StreamOptions {
    fn default() -> Self {
        StreamOptions {
            fps: None,
            top: None,
            format: OutputFormat::Json,
            strict: false,
            scale: 1.0,
            robot: None,
        }
    }
}

/// A tracker's id as the stream wrote it.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum TrackId {
    /// An integer.
    Int(i64),
    /// Any other text (CSV) or a JSON string: a UUID, a name.
    Text(String),
}

impl TrackId {
    /// The id of a CSV field: an integer where the text is one (`42`, `-3`, or `42.0` below
    /// 2^53, as trackers that write floats do), else the text itself.
    ///
    /// # Errors
    /// An empty field, or an integer that does not fit in 64 bits.
    pub fn parse(text: &str) -> std::result::Result<Self, String> {
        let text = text.trim();
        if text.is_empty() {
            return Err("expected an id, found an empty field".into());
        }
        let digits = text.strip_prefix(['-', '+']).unwrap_or(text);
        if !digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit()) {
            return text.parse::<i64>().map(TrackId::Int).map_err(|_| {
                format!("the integer id {text} does not fit in 64 bits (−2^63 … 2^63 − 1)")
            });
        }
        match text.parse::<f64>() {
            Ok(v) if v.is_finite() && v.fract() == 0.0 && v.abs() < 2f64.powi(53) => {
                Ok(TrackId::Int(v as i64))
            }
            Ok(v) if v.is_finite() && v.fract() == 0.0 => Err(format!(
                "the id {text} is a float beyond 2^53, where it no longer names one integer"
            )),
            _ => Ok(TrackId::Text(text.to_string())),
        }
    }

    /// The id of a JSON value: an integer number, or a string (kept as text).
    ///
    /// # Errors
    /// A number that is not an integer in 64 bits, or any other JSON type.
    pub fn from_json(v: &serde_json::Value) -> std::result::Result<Self, String> {
        match v {
            serde_json::Value::String(s) if s.is_empty() => {
                Err("expected an id, found an empty string".into())
            }
            serde_json::Value::String(s) => Ok(TrackId::Text(s.clone())),
            serde_json::Value::Number(n) => match (n.as_i64(), n.as_f64()) {
                (Some(i), _) => Ok(TrackId::Int(i)),
                (None, Some(f)) if f.fract() == 0.0 && f.abs() < 2f64.powi(53) => {
                    Ok(TrackId::Int(f as i64))
                }
                _ => Err(format!("the id {n} is not an integer that fits in 64 bits")),
            },
            other => Err(format!("expected a number or a string, found {other}")),
        }
    }

    /// As the output writes it.
    fn json(&self) -> serde_json::Value {
        match self {
            TrackId::Int(i) => serde_json::Value::from(*i),
            TrackId::Text(s) => serde_json::Value::from(s.as_str()),
        }
    }
}

impl std::fmt::Display for TrackId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            TrackId::Int(i) => write!(f, "{i}"),
            TrackId::Text(s) => f.write_str(s),
        }
    }
}

/// The predictor's int64 id of each stream id: an integer id keeps its value where no other id
/// holds it, and any other id takes the lowest free value from −2^63 up, so two ids never
/// share one. Ids the predictor has dropped are forgotten.
#[derive(Debug, Default)]
struct IdMap {
    internal: HashMap<TrackId, i64>,
    external: HashMap<i64, TrackId>,
    next: i64,
    /// The robot's id, kept while the stream lasts.
    pinned: Option<i64>,
}

impl IdMap {
    fn new() -> Self {
        Self {
            next: i64::MIN,
            ..Self::default()
        }
    }

    /// The internal id of `id`, given one on first sight.
    fn intern(&mut self, id: &TrackId) -> i64 {
        if let Some(&v) = self.internal.get(id) {
            return v;
        }
        let own = match id {
            TrackId::Int(v) if !self.external.contains_key(v) => Some(*v),
            _ => None,
        };
        let v = own.unwrap_or_else(|| {
            while self.external.contains_key(&self.next) {
                self.next += 1;
            }
            self.next
        });
        self.internal.insert(id.clone(), v);
        self.external.insert(v, id.clone());
        v
    }

    /// The stream id of an internal one.
    fn external(&self, v: i64) -> TrackId {
        self.external.get(&v).cloned().unwrap_or(TrackId::Int(v))
    }

    /// `message` (a predictor error, which names its id first: `id 7 at ...`) with the
    /// stream's id in place of the internal one.
    fn rename(&self, message: &str) -> String {
        let Some(rest) = message.strip_prefix("id ") else {
            return message.to_string();
        };
        let end = rest.find(' ').unwrap_or(rest.len());
        match rest[..end].parse::<i64>() {
            Ok(v) => format!("id {}{}", self.external(v), &rest[end..]),
            Err(_) => message.to_string(),
        }
    }

    /// Forgets the ids the predictor no longer tracks, once they outnumber the tracked ones.
    fn prune(&mut self, tracked: &[i64]) {
        if self.internal.len() <= 2 * tracked.len() + 1024 {
            return;
        }
        let keep: std::collections::HashSet<i64> =
            tracked.iter().copied().chain(self.pinned).collect();
        self.external.retain(|v, _| keep.contains(v));
        self.internal.retain(|_, v| keep.contains(v));
        self.next = i64::MIN;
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
#[derive(Debug, Clone, PartialEq)]
struct Row {
    line: usize,
    time: f64,
    id: TrackId,
    x: f64,
    y: f64,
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
    id: impl Fn(usize) -> std::result::Result<TrackId, String>,
    cols: &Columns,
    fps: Option<f64>,
) -> std::result::Result<Row, String> {
    let id = |i: usize| id(i).map_err(|e| format!("line {line}: field `id`: {e}"));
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
    let id = id(cols.id)?;
    Ok(Row {
        line,
        time,
        id,
        x: number(cols.x, "x")?,
        y: number(cols.y, "y")?,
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
    ids: &IdMap,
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
    ids: IdMap,
}

impl Stream<'_> {
    /// Gives the predictor the gathered frame, writes its forecasts and flushes them.
    fn flush(&mut self) -> Result<()> {
        let Some(p) = self.pending.take() else {
            return Ok(());
        };
        let start = std::time::Instant::now();
        let taken = self
            .predictor
            .update(p.time, &p.rows)
            .map_err(|e| format!("line {}: {}", p.line, self.ids.rename(&e.to_string())))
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
                write_frame(
                    self.out,
                    p.time,
                    &people,
                    &self.ids,
                    self.opts,
                    &mut self.wrote_header,
                )?;
                self.out.flush().context("writing the forecasts")?;
                self.ids.prune(&self.predictor.tracked());
                Ok(())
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

    /// A row that did not parse: reported and skipped, or (strict) the error.
    fn bad_row(&mut self, message: String) -> Result<()> {
        self.stats.bad_rows += 1;
        if self.opts.strict {
            bail!("{message}");
        }
        writeln!(self.err, "{message}; row skipped")?;
        Ok(())
    }

    /// One parsed (or failed) row.
    fn take(&mut self, row: std::result::Result<Row, String>) -> Result<()> {
        let row = match row {
            Ok(row) => row,
            Err(message) => return self.bad_row(message),
        };
        self.stats.rows += 1;
        let obs = Observation {
            id: self.ids.intern(&row.id),
            x: row.x * self.opts.scale,
            y: row.y * self.opts.scale,
        };
        match &mut self.pending {
            Some(p) if p.time == row.time => p.rows.push(obs),
            _ => {
                self.flush()?;
                self.pending = Some(Pending {
                    time: row.time,
                    line: row.line,
                    rows: vec![obs],
                });
            }
        }
        Ok(())
    }

    /// A whole frame, `{"time": t, "people": [{"id", "x", "y"}, ...]}` on line `line`: taken
    /// at once (after the frame before it), or reported as one bad row when any of it is bad.
    fn take_frame(
        &mut self,
        line: usize,
        obj: &serde_json::Map<String, serde_json::Value>,
    ) -> Result<()> {
        self.flush()?;
        match frame_rows(line, obj, self.opts.fps) {
            Ok((time, rows)) => {
                for row in rows {
                    self.take(Ok(row))?;
                }
                if self.pending.is_none() {
                    // An empty frame still moves the clock: the people are all unseen in it.
                    self.pending = Some(Pending {
                        time,
                        line,
                        rows: Vec::new(),
                    });
                }
                self.flush()
            }
            Err(message) => self.bad_row(message),
        }
    }
}

/// The time of a frame object (`time`, or `frame` / fps).
fn frame_time(
    line: usize,
    obj: &serde_json::Map<String, serde_json::Value>,
    fps: Option<f64>,
) -> std::result::Result<f64, String> {
    let (key, scale) = match (obj.get("time"), obj.get("frame"), fps) {
        (Some(_), _, _) => ("time", 1.0),
        (None, Some(_), Some(fps)) => ("frame", 1.0 / fps),
        (None, Some(_), None) => {
            return Err(format!(
                "line {line}: `frame` keys need --fps to turn frames into seconds"
            ));
        }
        (None, None, _) => return Err(format!("line {line}: the frame has no `time` key")),
    };
    obj[key].as_f64().map(|t| t * scale).ok_or_else(|| {
        format!(
            "line {line}: field `{key}`: expected a number, found {}",
            obj[key]
        )
    })
}

/// The time and rows of a frame object, every person checked.
fn frame_rows(
    line: usize,
    obj: &serde_json::Map<String, serde_json::Value>,
    fps: Option<f64>,
) -> std::result::Result<(f64, Vec<Row>), String> {
    if let Some(key) = obj
        .keys()
        .find(|k| !["time", "frame", "people"].contains(&k.as_str()))
    {
        return Err(format!(
            "line {line}: unknown key `{key}` in a frame (expected `time` or `frame`, and `people`)"
        ));
    }
    let time = frame_time(line, obj, fps)?;
    let people = obj["people"].as_array().ok_or_else(|| {
        format!("line {line}: field `people`: expected an array of {{\"id\", \"x\", \"y\"}}")
    })?;
    let rows = people
        .iter()
        .enumerate()
        .map(|(i, person)| {
            let at = |e: String| format!("line {line}: people[{i}]: {e}");
            let p = person
                .as_object()
                .ok_or_else(|| at(format!("expected an object, found {person}")))?;
            if let Some(key) = p.keys().find(|k| !["id", "x", "y"].contains(&k.as_str())) {
                return Err(at(format!("unknown key `{key}` (expected `id`, `x`, `y`)")));
            }
            let get = |k: &str| {
                p.get(k)
                    .ok_or_else(|| at(format!("field `{k}` is missing")))
            };
            let number = |k: &str| {
                get(k)?
                    .as_f64()
                    .ok_or_else(|| at(format!("field `{k}`: expected a number, found {}", p[k])))
            };
            Ok(Row {
                line,
                time,
                id: TrackId::from_json(get("id")?).map_err(|e| at(format!("field `id`: {e}")))?,
                x: number("x")?,
                y: number("y")?,
            })
        })
        .collect::<std::result::Result<Vec<Row>, String>>()?;
    Ok((time, rows))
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

/// The row of one JSON line's object (its keys play the CSV header's part).
fn json_row(
    line_no: usize,
    obj: &serde_json::Map<String, serde_json::Value>,
    fps: Option<f64>,
) -> std::result::Result<Row, String> {
    let keys: Vec<&str> = obj.keys().map(String::as_str).collect();
    let cols = Columns::from_header(&keys, fps)
        .map_err(|e| format!("{e:#}").replacen("line 1", &format!("line {line_no}"), 1))?;
    let values: Vec<&serde_json::Value> = obj.values().collect();
    let text = |i: usize| match values.get(i) {
        Some(serde_json::Value::String(s)) => Some(s.clone()),
        Some(serde_json::Value::Number(n)) => Some(n.to_string()),
        _ => None,
    };
    let id = |i: usize| match values.get(i) {
        Some(v) => TrackId::from_json(v),
        None => Err("expected an id, found nothing".to_string()),
    };
    parse_row(line_no, text, id, &cols, fps)
}

/// The fields of one CSV line (quotes as RFC 4180), or why it does not parse.
fn csv_fields(line: &str) -> std::result::Result<Vec<String>, String> {
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(line.as_bytes());
    match reader.records().next() {
        Some(Ok(record)) => Ok(record.iter().map(str::to_string).collect()),
        Some(Err(e)) => Err(e.to_string()),
        None => Ok(Vec::new()),
    }
}

/// Reads `input` to its end, feeding `predictor` frame by frame and writing (and flushing)
/// each frame's forecasts to `out` as soon as the frame is complete; reports skipped rows and
/// refused frames on `err`. A blank line, or a whole-frame JSON object, ends a frame at once
/// (the module docs).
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
    let mut ids = IdMap::new();
    if let Some(robot) = &opts.robot {
        let id = TrackId::parse(robot).map_err(|e| anyhow::anyhow!("--robot {robot:?}: {e}"))?;
        let internal = ids.intern(&id);
        ids.pinned = Some(internal);
        predictor.set_settings(PredictorSettings {
            robot: Some(internal),
            ..predictor.settings().clone()
        });
    }
    let mut stream = Stream {
        predictor,
        out,
        err,
        opts,
        stats: StreamStats::default(),
        pending: None,
        wrote_header: false,
        ids,
    };
    let mut json_lines = None;
    let mut cols: Option<Columns> = None;
    let mut bytes = Vec::new();
    for line_no in 1.. {
        bytes.clear();
        let n = input
            .read_until(b'\n', &mut bytes)
            .with_context(|| format!("reading line {line_no}"))?;
        if n == 0 {
            break;
        }
        let Ok(line) = std::str::from_utf8(&bytes) else {
            stream.bad_row(format!("line {line_no}: not UTF-8 text"))?;
            continue;
        };
        let line = line.trim();
        if line.is_empty() {
            // The end of a frame.
            stream.flush()?;
            continue;
        }
        let json = *json_lines.get_or_insert(line.starts_with('{'));
        if json {
            match serde_json::from_str::<serde_json::Map<String, serde_json::Value>>(line) {
                Ok(obj) if obj.contains_key("people") => stream.take_frame(line_no, &obj)?,
                Ok(obj) => stream.take(json_row(line_no, &obj, opts.fps))?,
                Err(e) => stream.bad_row(format!("line {line_no}: not a JSON object: {e}"))?,
            }
            continue;
        }
        let fields = match csv_fields(line) {
            Ok(fields) => fields,
            Err(e) if cols.is_none() => bail!("line {line_no}: reading the CSV header: {e}"),
            Err(e) => {
                stream.bad_row(format!("line {line_no}: {e}"))?;
                continue;
            }
        };
        let Some(columns) = &cols else {
            let names: Vec<&str> = fields.iter().map(String::as_str).collect();
            cols = Some(Columns::from_header(&names, opts.fps).map_err(|e| {
                anyhow::anyhow!(
                    "{}",
                    format!("{e:#}").replacen("line 1", &format!("line {line_no}"), 1)
                )
            })?);
            continue;
        };
        let text = |i: usize| fields.get(i).cloned();
        let id = |i: usize| match fields.get(i) {
            Some(f) => TrackId::parse(f),
            None => Err("expected an id, found nothing".to_string()),
        };
        let row = parse_row(line_no, text, id, columns, opts.fps);
        stream.take(row)?;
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

    /// The ids of the last frame's people.
    fn last_ids(out: &str) -> Vec<serde_json::Value> {
        let last: serde_json::Value = serde_json::from_str(out.lines().last().unwrap()).unwrap();
        let people = last["people"].as_array().unwrap();
        people.iter().map(|p| p["id"].clone()).collect()
    }

    /// String ids (CSV text, JSON strings) come back as they were written, integer ids as
    /// integers; an integer that does not fit is an error naming its line; the predictor's
    /// errors name the stream's id.
    #[test]
    fn ids_are_echoed_as_written_and_an_oversized_integer_names_its_line() {
        let input = "time,id,x,y\n0.0,walker-a,0.0,0.0\n0.0,42,5.0,0.0\n0.0,3f2b-11ee,2.0,2.0\n\
                     0.4,walker-a,0.5,0.0\n0.4,42,4.5,0.0\n0.4,3f2b-11ee,2.0,2.4\n\
                     0.8,99999999999999999999,1.0,0.0\n0.8,walker-a,1.0,0.0\n0.8,walker-a,1.1,0.0\n";
        let (r, out, err) = go(input, &opts(OutputFormat::Json));
        let stats = r.unwrap();
        assert_eq!(
            (stats.frames, stats.bad_rows, stats.refused_frames),
            (2, 1, 1)
        );
        assert!(
            err.contains(
                "line 8: field `id`: the integer id 99999999999999999999 does not fit in 64 bits"
            ),
            "{err}"
        );
        assert!(
            err.contains("line 9: id walker-a appears more than once"),
            "{err}"
        );
        let ids = last_ids(&out);
        assert!(
            ids.contains(&json!("walker-a")) && ids.contains(&json!(42)),
            "{ids:?}"
        );
        assert!(ids.contains(&json!("3f2b-11ee")), "{ids:?}");
        // JSON: a string stays a string even when it looks like a number.
        let json = "{\"time\": 0.0, \"id\": \"42\", \"x\": 1.0, \"y\": 2.0}\n{\"time\": 0.0, \"id\": 42, \"x\": 4.0, \"y\": 2.0}\n\
                    {\"time\": 0.4, \"id\": \"42\", \"x\": 1.2, \"y\": 2.0}\n{\"time\": 0.4, \"id\": 42, \"x\": 4.2, \"y\": 2.0}\n\
                    {\"time\": 0.8, \"id\": 1.5, \"x\": 1.2, \"y\": 2.0}\n";
        let (r, out, err) = go(json, &opts(OutputFormat::Json));
        assert_eq!(r.unwrap().bad_rows, 1);
        assert!(
            err.contains("line 5: field `id`: the id 1.5 is not an integer"),
            "{err}"
        );
        let ids = last_ids(&out);
        assert_eq!(ids.len(), 2, "\"42\" and 42 are two people");
        assert!(ids.contains(&json!("42")) && ids.contains(&json!(42)));
        // CSV output quotes a text id that holds a comma.
        let (_, out, _) = go(
            "time,id,x,y\n0.0,\"a,b\",0.0,0.0\n0.4,\"a,b\",0.5,0.0\n",
            &opts(OutputFormat::Csv),
        );
        assert!(
            out.lines().nth(1).unwrap().starts_with("0.4,\"a,b\",0,"),
            "{out}"
        );
    }

    /// Integer ids keep their value unless a text id holds it; no two ids share one.
    #[test]
    fn the_id_map_never_merges_two_ids() {
        let mut m = IdMap::new();
        let text = m.intern(&TrackId::Text("a".into()));
        assert_eq!(text, i64::MIN);
        let int = m.intern(&TrackId::Int(i64::MIN));
        assert_ne!(int, text, "the integer −2^63 after a text id that took it");
        assert_eq!(m.intern(&TrackId::Int(7)), 7);
        assert_eq!(m.external(int), TrackId::Int(i64::MIN));
        assert_eq!(m.external(text), TrackId::Text("a".into()));
        assert_eq!(m.rename("id 7 at time 1 s: x"), "id 7 at time 1 s: x");
        assert_eq!(
            m.rename(&format!("id {text} appears more than once")),
            "id a appears more than once"
        );
        for (text, want) in [
            ("12", Ok(TrackId::Int(12))),
            ("-3", Ok(TrackId::Int(-3))),
            ("12.0", Ok(TrackId::Int(12))),
            ("1e3", Ok(TrackId::Int(1000))),
            ("ped_7", Ok(TrackId::Text("ped_7".into()))),
            ("nan", Ok(TrackId::Text("nan".into()))),
        ] {
            assert_eq!(TrackId::parse(text), want, "{text}");
        }
        assert!(TrackId::parse("").is_err());
        assert!(TrackId::parse("9223372036854775808").is_err());
        assert!(TrackId::parse("1e300").is_err());
        assert_eq!(
            TrackId::parse("9223372036854775807"),
            Ok(TrackId::Int(i64::MAX))
        );
    }

    /// A whole frame as one JSON object is answered at once, and a blank line ends a frame of
    /// rows; an empty frame moves the clock.
    #[test]
    fn frame_objects_and_blank_lines_end_frames() {
        let json = "{\"time\": 0.0, \"people\": [{\"id\": \"a\", \"x\": 0.0, \"y\": 0.0}, {\"id\": 2, \"x\": 5.0, \"y\": 0.0}]}\n\
                    {\"time\": 0.4, \"people\": [{\"id\": \"a\", \"x\": 0.5, \"y\": 0.0}, {\"id\": 2, \"x\": 4.5, \"y\": 0.0}]}\n\
                    {\"time\": 0.8, \"people\": []}\n\
                    {\"time\": 1.2, \"people\": [{\"id\": \"a\", \"x\": 1.5}]}\n\
                    {\"time\": 1.2, \"people\": [{\"id\": \"a\", \"x\": 1.5, \"y\": 0.0, \"z\": 1}]}\n";
        let (r, out, err) = go(json, &opts(OutputFormat::Json));
        let stats = r.unwrap();
        assert_eq!((stats.frames, stats.rows, stats.bad_rows), (3, 4, 2));
        assert!(
            err.contains("line 4: people[0]: field `y` is missing"),
            "{err}"
        );
        assert!(err.contains("line 5: people[0]: unknown key `z`"), "{err}");
        let lines: Vec<serde_json::Value> = out
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines[1]["people"][0]["id"], json!("a"));
        assert_eq!(lines[2]["time"], json!(0.8));
        let csv = "time,id,x,y\n0.0,1,0.0,0.0\n\n\n0.4,1,0.5,0.0\n\n";
        let (r, out, _) = go(csv, &opts(OutputFormat::Json));
        assert_eq!(r.unwrap().frames, 2);
        assert_eq!(out.lines().count(), 2);
    }
}
