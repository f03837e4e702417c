//! Reading the stream's rows: a CSV header and its lines (RFC 4180 quoting), JSON-lines rows
//! whose keys play the header's part, and whole-frame objects; every error names its line and
//! field.
//!
//! ```text
//! CSV         time,id,x,y  or  frame,agent,x,y (time = frame / fps)   ──► Row {line, time, id, x, y}
//! JSON lines  {"time", "id", "x", "y"}                                 ──► Row
//! frame       {"time": t, "people": [{"id", "x", "y"}, ...]}           ──► (t, [Row])
//! ```

use anyhow::{Context, Result, bail};

use crate::ids::TrackId;

/// One observation row and the line it came from.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Row {
    pub(crate) line: usize,
    pub(crate) time: f64,
    pub(crate) id: TrackId,
    pub(crate) x: f64,
    pub(crate) y: f64,
}

/// Which columns (CSV) or keys (JSON) hold the time, id and position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Columns {
    /// Index of `time` or `frame`; `frame` when `by_frame`.
    time: usize,
    id: usize,
    x: usize,
    y: usize,
    by_frame: bool,
}

impl Columns {
    pub(crate) fn from_header(names: &[&str], fps: Option<f64>) -> Result<Self> {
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
pub(crate) fn parse_row(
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
pub(crate) fn frame_rows(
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

/// The row of one JSON line's object (its keys play the CSV header's part).
pub(crate) fn json_row(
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
pub(crate) fn csv_fields(line: &str) -> std::result::Result<Vec<String>, String> {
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
