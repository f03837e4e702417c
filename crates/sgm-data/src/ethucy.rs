//! ETH/UCY in the Social-GAN text format, and the leave-one-out benchmark built on it.
//!
//! One row per (frame, pedestrian): `frame ped x y`, separated by tabs (or spaces), no header.
//! Ids may be written as floats (`1.0`); positions are meters. 10 frame ids make one step of
//! 0.4 s. Windows are cut per file exactly as the Social-GAN loader does (see
//! [`crate::windowing`]), and coordinates are rounded to 4 decimals as it does
//! (`np.around(.., decimals=4)`), so that window and agent counts, and the ground truth itself,
//! match the published protocol.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::dataset::SplitData;
use crate::error::{DataError, Result};
use crate::split::{EthUcyScene, Split};
use crate::window::{CoordScale, Unit};
use crate::windowing::{FrameIndexing, Row, SourceInfo, WindowSpec, check_duplicates};

/// Settings of the ETH/UCY loader; every default is the Social-GAN protocol.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EthUcyConfig {
    /// Held-out scene: eth, hotel, univ, zara1 or zara2.
    pub scene: EthUcyScene,
    /// Observed steps. Default 8.
    #[serde(default = "defaults::t_obs")]
    pub t_obs: usize,
    /// Predicted steps. Default 12.
    #[serde(default = "defaults::t_pred")]
    pub t_pred: usize,
    /// Stride between window starts, in unique frames. Default 1.
    #[serde(default = "defaults::skip")]
    pub skip: usize,
    /// Minimum agents present in all frames of a window. Default 2 (Social-GAN).
    #[serde(default = "defaults::min_agents")]
    pub min_agents: usize,
    /// Seconds per step. Default 0.4 (2.5 FPS).
    #[serde(default = "defaults::dt")]
    pub dt: f32,
    /// Frame ids per step, used only when `respect_gaps` is on. Default 10.
    #[serde(default = "defaults::frame_step")]
    pub frame_step: i64,
    /// Cut windows on the regular frame grid so that none spans an annotation gap. Default
    /// false: published numbers include windows across gaps (design §10).
    #[serde(default)]
    pub respect_gaps: bool,
    /// Round coordinates to this many decimals, as Social-GAN does. Default 4; `-1` keeps the
    /// file's full precision.
    #[serde(default = "defaults::round_decimals")]
    pub round_decimals: i32,
}

mod defaults {
    pub fn t_obs() -> usize {
        8
    }
    pub fn t_pred() -> usize {
        12
    }
    pub fn skip() -> usize {
        1
    }
    pub fn min_agents() -> usize {
        2
    }
    pub fn dt() -> f32 {
        0.4
    }
    pub fn frame_step() -> i64 {
        10
    }
    pub fn round_decimals() -> i32 {
        4
    }
}

impl EthUcyConfig {
    /// The published protocol for one held-out scene.
    pub fn new(scene: EthUcyScene) -> Self {
        Self {
            scene,
            t_obs: defaults::t_obs(),
            t_pred: defaults::t_pred(),
            skip: defaults::skip(),
            min_agents: defaults::min_agents(),
            dt: defaults::dt(),
            frame_step: defaults::frame_step(),
            respect_gaps: false,
            round_decimals: defaults::round_decimals(),
        }
    }

    /// The window settings these options describe.
    pub fn window_spec(&self) -> WindowSpec {
        WindowSpec {
            t_obs: self.t_obs,
            t_pred: self.t_pred,
            skip: self.skip,
            min_agents: self.min_agents,
            frames: if self.respect_gaps {
                FrameIndexing::Grid {
                    frame_step: self.frame_step,
                }
            } else {
                FrameIndexing::Unique
            },
        }
    }

    fn validate(&self) -> Result<()> {
        self.window_spec().validate()?;
        crate::windowing::check_dt(self.dt)?;
        if !(-1..=12).contains(&self.round_decimals) {
            return Err(DataError::config(
                "round_decimals",
                format!("must be -1 (off) or 0..=12, got {}", self.round_decimals),
            ));
        }
        Ok(())
    }

    /// Loads one split: resolves its files, parses them and cuts their windows.
    pub fn load(&self, data_dir: &Path, split: Split) -> Result<SplitData> {
        self.validate()?;
        let files = self.scene.resolve(data_dir, split)?;
        self.load_files(&format!("eth_ucy {}/{split}", self.scene), files, split)
    }

    /// Parses and windows the given ETH/UCY text files with these settings (the scene field is
    /// only a label here): the path for recordings outside the leave-one-out tree.
    pub fn load_files(&self, name: &str, files: Vec<PathBuf>, split: Split) -> Result<SplitData> {
        self.validate()?;
        let spec = self.window_spec();
        let round = (self.round_decimals >= 0).then_some(self.round_decimals as u32);
        let mut data = SplitData::new(name.to_string(), split)?;
        for path in files {
            let rows = read_file(&path, round)?;
            let src = SourceInfo {
                scene: crate::split::recording_name(&path),
                path: path.clone(),
                dt: self.dt,
                unit: Unit::Meters,
                coord_scale: CoordScale::IDENTITY,
                robot: None,
            };
            data.add_file(path, &rows, &spec, &src)?;
        }
        data.ensure_windows(&spec)?;
        Ok(data)
    }
}

/// Parses one ETH/UCY text file into rows, in file order, rejecting duplicates.
///
/// `round_decimals` rounds coordinates half-to-even at that many decimals, as `np.around`.
pub fn read_file(path: &Path, round_decimals: Option<u32>) -> Result<Vec<Row>> {
    let text = crate::io::read_text(path)?;
    let rows = parse_text(path, &text, round_decimals)?;
    check_duplicates(path, &rows)?;
    Ok(rows)
}

/// Parses ETH/UCY text; `path` names the source in errors.
pub fn parse_text(path: &Path, text: &str, round_decimals: Option<u32>) -> Result<Vec<Row>> {
    let scale = round_decimals.map(|d| 10f64.powi(d as i32));
    let mut rows = Vec::new();
    for (k, raw) in text.lines().enumerate() {
        let line = k + 1;
        let fields: Vec<&str> = raw.split_whitespace().collect();
        if fields.is_empty() {
            continue; // a blank line carries no data
        }
        if fields.len() != 4 {
            return Err(DataError::parse(
                path,
                line,
                "line",
                format!(
                    "expected 4 fields (frame, ped, x, y), found {}",
                    fields.len()
                ),
            ));
        }
        let frame = parse_id(path, line, "frame", fields[0])?;
        let agent = parse_id(path, line, "ped", fields[1])?;
        let x = parse_coord(path, line, "x", fields[2])?;
        let y = parse_coord(path, line, "y", fields[3])?;
        let (x, y) = match scale {
            Some(s) => ((x * s).round_ties_even() / s, (y * s).round_ties_even() / s),
            None => (x, y),
        };
        rows.push(Row {
            frame,
            agent,
            pos: [x as f32, y as f32],
            group: None,
            line,
        });
    }
    Ok(rows)
}

/// An integer id, possibly written as a float (`780`, `1.0`).
pub(crate) fn parse_id(path: &Path, line: usize, field: &str, s: &str) -> Result<i64> {
    if let Ok(v) = s.parse::<i64>() {
        return Ok(v);
    }
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v.fract() == 0.0 && v.abs() < 9.0e15 => Ok(v as i64),
        Ok(_) => Err(DataError::parse(
            path,
            line,
            field,
            format!("expected an integer id, found `{s}`"),
        )),
        Err(_) => Err(DataError::parse(
            path,
            line,
            field,
            format!("expected a number, found `{s}`"),
        )),
    }
}

/// A coordinate, finite in f32.
pub(crate) fn parse_coord(path: &Path, line: usize, field: &'static str, s: &str) -> Result<f64> {
    let v: f64 = s.trim().parse().map_err(|_| {
        DataError::parse(path, line, field, format!("expected a number, found `{s}`"))
    })?;
    if !v.is_finite() {
        return Err(DataError::NonFinite {
            file: path.to_path_buf(),
            line,
            field,
            value: s.into(),
        });
    }
    // The model computes in f32: a value that parses as a finite f64 but overflows f32 (1e39)
    // would become ±inf downstream.
    if !(v as f32).is_finite() {
        return Err(DataError::parse(
            path,
            line,
            field,
            format!("coordinate `{s}` is outside the f32 range (±3.4e38)"),
        ));
    }
    Ok(v)
}

/// Number of distinct frame ids among `rows`.
pub(crate) fn count_frames(rows: &[Row]) -> usize {
    rows.iter().map(|r| r.frame).collect::<HashSet<_>>().len()
}

/// Writes rows in the ETH/UCY text format (`frame\tped\tx\ty`), sorted by frame then agent.
pub fn write_text(path: &Path, rows: &[Row]) -> Result<()> {
    let mut sorted: Vec<&Row> = rows.iter().collect();
    sorted.sort_by_key(|r| (r.frame, r.agent));
    let mut out = String::with_capacity(rows.len() * 32);
    for r in sorted {
        out.push_str(&format!(
            "{}\t{}\t{}\t{}\n",
            r.frame, r.agent, r.pos[0], r.pos[1]
        ));
    }
    crate::io::write_atomic(path, out.as_bytes())
}

/// The paths of a split's files relative to `data_dir`, for display.
pub fn display_paths(data_dir: &Path, files: &[PathBuf]) -> Vec<String> {
    files
        .iter()
        .map(|f| f.strip_prefix(data_dir).unwrap_or(f).display().to_string())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Vec<Row>> {
        parse_text(Path::new("x.txt"), text, Some(4))
    }

    #[test]
    fn parses_tabs_spaces_and_float_ids() {
        let rows = parse("780\t1.0\t8.46\t3.59\n0.0 2.0  11.2388368 3.7469588555\n\n").unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!((rows[0].frame, rows[0].agent), (780, 1));
        assert_eq!(rows[0].pos, [8.46, 3.59]);
        assert_eq!((rows[1].frame, rows[1].agent, rows[1].line), (0, 2, 2));
        // Rounded to 4 decimals as Social-GAN does.
        assert_eq!(rows[1].pos, [11.2388_f32, 3.747_f32]);
        let full = parse_text(Path::new("x"), "0 2 11.2388368 3.7469588555", None).unwrap();
        assert_eq!(
            full[0].pos,
            [11.238_836_8_f64 as f32, 3.746_958_855_5_f64 as f32]
        );
    }

    #[test]
    fn errors_name_file_line_and_field() {
        let cases = [
            (
                "0\t1\t2.0\n",
                "x.txt:1: line: expected 4 fields (frame, ped, x, y), found 3",
            ),
            (
                "0\t1\t2\t3\n1.5\t1\t2\t3\n",
                "x.txt:2: frame: expected an integer id, found `1.5`",
            ),
            (
                "0\tbob\t2\t3\n",
                "x.txt:1: ped: expected a number, found `bob`",
            ),
            (
                "0\t1\t2\tabc\n",
                "x.txt:1: y: expected a number, found `abc`",
            ),
            ("0\t1\tNaN\t3\n", "x.txt:1: x: non-finite coordinate `NaN`"),
            ("0\t1\t2\tinf\n", "x.txt:1: y: non-finite coordinate `inf`"),
        ];
        for (text, msg) in cases {
            assert_eq!(parse(text).unwrap_err().to_string(), msg, "{text:?}");
        }
    }

    #[test]
    fn write_then_read_is_lossless_and_sorted() {
        let tmp = tempfile::tempdir().unwrap();
        let path = tmp.path().join("out.txt");
        let rows = parse("20 2 1.5 -2.25\n10 3 0.125 4\n10 1 7 8\n").unwrap();
        write_text(&path, &rows).unwrap();
        let back = read_file(&path, None).unwrap();
        let key = |r: &Row| (r.frame, r.agent, r.pos);
        assert_eq!(
            back.iter().map(key).collect::<Vec<_>>(),
            vec![
                (10, 1, [7.0, 8.0]),
                (10, 3, [0.125, 4.0]),
                (20, 2, [1.5, -2.25])
            ]
        );
    }
}
