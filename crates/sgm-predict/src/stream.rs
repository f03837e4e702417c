//! The stream itself: rows gathered into frames, each frame given to the predictor and its
//! forecasts written at once; bad rows and refused frames reported by line and skipped (or,
//! `strict`, the error).
//!
//! ```text
//! line ──► input (Row | a whole frame | a blank line) ──► Pending frame (same time)
//!      ──► a later time, an end marker or the end ──► Predictor::update + forecast
//!      ──► output (written and flushed) ──► ids pruned
//! ```

use std::io::{BufRead, Write};

use anyhow::{Context, Result, bail};
use sgm_core::decoding::Decoding;
use sgm_model::{Observation, Predictor, PredictorSettings};

use crate::ids::{IdMap, TrackId};
use crate::input::{Columns, Row, csv_fields, frame_rows, json_row, parse_row};
use crate::latency::LatencyLog;
use crate::output::{OutputFormat, Writing, write_frame};

/// What [`run`] is asked to do.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamOptions {
    /// Frames per second of `frame,agent,x,y` input (time = frame / fps).
    pub fps: Option<f64>,
    /// Keep each person's most probable `top` modes (all K when `None`).
    pub top: Option<usize>,
    /// The rules that reorder each frame's paths ([`sgm_core::decoding`]): each person's path
    /// of least expected error first, then the people's first modes so that they do not walk
    /// through each other. Default none: as the model gives them.
    pub decoding: Decoding,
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
            decoding: Decoding::default(),
            format: OutputFormat::Json,
            strict: false,
            scale: 1.0,
            robot: None,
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
    /// Per-frame latency, update + forecast (ms), of every frame taken, in bounded memory.
    pub latency: LatencyLog,
}

impl StreamStats {
    /// Nearest-rank percentile `q` (0-100) of the latencies, if any (to within 0.5 %).
    pub fn percentile(&self, q: f64) -> Option<f64> {
        self.latency.percentile(q)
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
            Ok(mut people) => {
                if self.opts.decoding.any() {
                    let history = self.predictor.history();
                    self.opts.decoding.apply_to_frame(&mut people, &history);
                }
                self.stats
                    .latency
                    .record(start.elapsed().as_secs_f64() * 1e3);
                self.stats.frames += 1;
                let writing = Writing {
                    format: self.opts.format,
                    top: self.opts.top,
                    scale: self.opts.scale,
                };
                write_frame(
                    self.out,
                    p.time,
                    &people,
                    &self.ids,
                    &writing,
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
