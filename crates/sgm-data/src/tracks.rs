//! A user's own tracks: a CSV of `frame,agent,x,y` from any tracker.
//!
//! The header names the columns (any order; `track_id`, `ped` or `id` may stand for `agent`).
//! Optional columns: `scene` (several recordings in one file: windows never mix them) and `group`
//! (a ground-truth group id). Other columns are ignored. The user states the frame step (frame ids
//! per model step) and the time step; windows are cut on that frame grid, so a tracker's gaps are
//! never bridged (see [`FrameIndexing::Grid`]), and a file annotated at every video frame gives a
//! window at every frame phase.
//!
//! An optional 3×3 homography maps image pixels to world meters, `[x y w]ᵀ = H [u v 1]ᵀ`, as the
//! ETH `H.txt` files do. [`convert`] writes such tracks in the ETH/UCY text format, so that custom
//! data can also go through the exact ETH/UCY pipeline.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::dataset::SplitData;
use crate::error::{DataError, Result};
use crate::ethucy::{parse_coord, parse_id};
use crate::sdd::csv_error;
use crate::split::Split;
use crate::window::{CoordScale, Unit};
use crate::windowing::{FrameIndexing, Row, SourceInfo, WindowSpec, check_duplicates};

/// Settings for a tracks dataset (`dataset = "tracks"` in a config's `[data]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TracksConfig {
    /// Label for run folders and tables. Default `tracks`.
    #[serde(default = "defaults::name")]
    pub name: String,
    /// Training CSV files (relative paths are under the data directory).
    pub train: Vec<PathBuf>,
    /// Validation CSV files.
    #[serde(default)]
    pub val: Vec<PathBuf>,
    /// Test CSV files.
    #[serde(default)]
    pub test: Vec<PathBuf>,
    /// Frame ids per model step (e.g. 12 for a 30 FPS tracker and 0.4 s steps). Required.
    pub frame_step: i64,
    /// Seconds per model step. Required.
    pub dt: f32,
    /// Observed steps. Default 8.
    #[serde(default = "defaults::t_obs")]
    pub t_obs: usize,
    /// Predicted steps. Default 12.
    #[serde(default = "defaults::t_pred")]
    pub t_pred: usize,
    /// Stride between window starts, in distinct frames. Default 1.
    #[serde(default = "defaults::skip")]
    pub skip: usize,
    /// Minimum agents per window. Default 2.
    #[serde(default = "defaults::min_agents")]
    pub min_agents: usize,
    /// Unit of x, y after the homography (if any). Default meters.
    #[serde(default = "defaults::unit")]
    pub unit: Unit,
    /// Native → model factor. Default 1.
    #[serde(default = "defaults::coord_scale")]
    pub coord_scale: f32,
    /// A 3×3 pixel → meter homography file; when set, the unit is meters.
    #[serde(default)]
    pub homography: Option<PathBuf>,
}

mod defaults {
    use crate::window::Unit;
    pub fn name() -> String {
        "tracks".into()
    }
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
    pub fn unit() -> Unit {
        Unit::Meters
    }
    pub fn coord_scale() -> f32 {
        1.0
    }
}

impl TracksConfig {
    /// A config with every default, for the given training files and frame/time step.
    pub fn new(train: Vec<PathBuf>, frame_step: i64, dt: f32) -> Self {
        Self {
            name: defaults::name(),
            train,
            val: Vec::new(),
            test: Vec::new(),
            frame_step,
            dt,
            t_obs: defaults::t_obs(),
            t_pred: defaults::t_pred(),
            skip: defaults::skip(),
            min_agents: defaults::min_agents(),
            unit: defaults::unit(),
            coord_scale: defaults::coord_scale(),
            homography: None,
        }
    }

    /// Unit of the coordinates the windows carry.
    pub fn unit(&self) -> Unit {
        if self.homography.is_some() {
            Unit::Meters
        } else {
            self.unit
        }
    }

    /// The window settings.
    pub fn window_spec(&self) -> WindowSpec {
        WindowSpec {
            t_obs: self.t_obs,
            t_pred: self.t_pred,
            skip: self.skip,
            min_agents: self.min_agents,
            frames: FrameIndexing::Grid {
                frame_step: self.frame_step,
            },
        }
    }

    /// Loads one split's files.
    pub fn load(&self, data_dir: &Path, split: Split) -> Result<SplitData> {
        let spec = self.window_spec();
        spec.validate()?;
        crate::windowing::check_dt(self.dt)?;
        if !(self.coord_scale.is_finite() && self.coord_scale > 0.0) {
            return Err(DataError::config(
                "coord_scale",
                format!("must be positive, got {}", self.coord_scale),
            ));
        }
        let files = match split {
            Split::Train => &self.train,
            Split::Val => &self.val,
            Split::Test => &self.test,
        };
        if files.is_empty() {
            return Err(DataError::config(
                split.name(),
                format!("no {split} files listed for tracks dataset `{}`", self.name),
            ));
        }
        let h = self
            .homography
            .as_ref()
            .map(|p| Homography::read(&data_dir.join(p)))
            .transpose()?;
        let mut data = SplitData::new(format!("tracks {}/{split}", self.name), split)?;
        for file in files {
            let path = data_dir.join(file);
            let scenes = read_tracks(&path, h.as_ref())?;
            if scenes.is_empty() {
                data.empty_files.push(path.clone());
            }
            for (scene, rows) in scenes {
                let src = SourceInfo {
                    scene,
                    path: path.clone(),
                    dt: self.dt,
                    unit: self.unit(),
                    coord_scale: CoordScale(self.coord_scale),
                    robot: None,
                };
                data.add_recording(&rows, &spec, &src)?;
            }
            data.files.push(path);
        }
        data.ensure_windows(&spec)?;
        Ok(data)
    }
}

/// A 3×3 planar homography, row-major.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Homography(pub [[f64; 3]; 3]);

impl Homography {
    /// Reads 3 lines of 3 numbers (whitespace or comma separated); blank lines are skipped.
    pub fn read(path: &Path) -> Result<Self> {
        let text = crate::io::read_text(path)?;
        let mut rows = Vec::new();
        for (k, line) in text.lines().enumerate() {
            let fields: Vec<&str> = line
                .split(|c: char| c.is_whitespace() || c == ',')
                .filter(|s| !s.is_empty())
                .collect();
            if fields.is_empty() {
                continue;
            }
            if fields.len() != 3 {
                return Err(DataError::parse(
                    path,
                    k + 1,
                    "line",
                    format!("a homography row has 3 numbers, found {}", fields.len()),
                ));
            }
            if rows.len() == 3 {
                return Err(DataError::parse(
                    path,
                    k + 1,
                    "line",
                    "a homography has 3 rows; this is a 4th",
                ));
            }
            let mut row = [0.0; 3];
            for (c, f) in fields.iter().enumerate() {
                row[c] = parse_coord(path, k + 1, ["h0", "h1", "h2"][c], f)?;
            }
            rows.push(row);
        }
        let m: [[f64; 3]; 3] = rows.try_into().map_err(|r: Vec<[f64; 3]>| {
            // Too few rows: the file ends early; name its last line (1 for an empty file).
            DataError::parse(
                path,
                text.lines().count().max(1),
                "line",
                format!("a homography has 3 rows, the file ends after {}", r.len()),
            )
        })?;
        Ok(Homography(m))
    }

    /// Maps image `(u, v)` to world `(x, y)`; `None` on a point at infinity.
    pub fn apply(&self, u: f64, v: f64) -> Option<[f64; 2]> {
        let h = &self.0;
        let x = h[0][0] * u + h[0][1] * v + h[0][2];
        let y = h[1][0] * u + h[1][1] * v + h[1][2];
        let w = h[2][0] * u + h[2][1] * v + h[2][2];
        let p = [x / w, y / w];
        (w.abs() > 1e-12 && p.iter().all(|&c| (c as f32).is_finite())).then_some(p)
    }
}

/// Reads a tracks CSV into rows per scene (the file's stem when there is no `scene` column),
/// mapping pixels through `h` when given. Duplicates within a scene are errors.
pub fn read_tracks(path: &Path, h: Option<&Homography>) -> Result<BTreeMap<String, Vec<Row>>> {
    if !path.is_file() {
        return Err(DataError::Missing {
            what: "tracks CSV",
            path: path.to_path_buf(),
            hint: "relative paths are resolved under the data directory".into(),
        });
    }
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(true)
        .trim(csv::Trim::All)
        .from_path(path)
        .map_err(|e| csv_error(path, e))?;
    let headers = reader.headers().map_err(|e| csv_error(path, e))?.clone();
    let find = |names: &[&str]| headers.iter().position(|h| names.contains(&h));
    let need = |names: &[&str]| {
        find(names).ok_or_else(|| {
            DataError::parse(
                path,
                1,
                names[0],
                format!(
                    "missing column `{}`; the header must name frame,agent,x,y (optional scene, group), found `{}`",
                    names[0],
                    headers.iter().collect::<Vec<_>>().join(",")
                ),
            )
        })
    };
    let (cf, ca, cx, cy) = (
        need(&["frame"])?,
        need(&["agent", "track_id", "ped", "id"])?,
        need(&["x"])?,
        need(&["y"])?,
    );
    let (cs, cg) = (find(&["scene"]), find(&["group"]));
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "tracks".into());

    let mut scenes: BTreeMap<String, Vec<Row>> = BTreeMap::new();
    for rec in reader.records() {
        let rec = rec.map_err(|e| csv_error(path, e))?;
        let line = rec.position().map_or(0, |p| p.line() as usize);
        let get = |c: usize| rec.get(c).unwrap_or("");
        let (u, v) = (
            parse_coord(path, line, "x", get(cx))?,
            parse_coord(path, line, "y", get(cy))?,
        );
        let pos = match h {
            Some(h) => h.apply(u, v).ok_or_else(|| {
                DataError::parse(
                    path,
                    line,
                    "x",
                    format!("homography maps ({u}, {v}) to infinity"),
                )
            })?,
            None => [u, v],
        };
        let scene = match cs {
            Some(c) if !get(c).is_empty() => get(c).to_string(),
            Some(_) => return Err(DataError::parse(path, line, "scene", "empty scene name")),
            None => stem.clone(),
        };
        let group = match cg {
            Some(c) if !get(c).is_empty() => Some(parse_id(path, line, "group", get(c))?),
            _ => None,
        };
        scenes.entry(scene).or_default().push(Row {
            frame: parse_id(path, line, "frame", get(cf))?,
            agent: parse_id(path, line, "agent", get(ca))?,
            pos: [pos[0] as f32, pos[1] as f32],
            group,
            line,
        });
    }
    for rows in scenes.values() {
        check_duplicates(path, rows)?;
    }
    Ok(scenes)
}

/// What [`convert`] wrote.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ConvertReport {
    /// One (scene, output file, rows written) per scene.
    pub files: Vec<(String, PathBuf, usize)>,
    /// Rows left out because they are not on the `every` frame grid of their scene.
    pub off_grid: usize,
}

/// Converts a tracks CSV to ETH/UCY text files, one `<scene>.txt` per scene under `out_dir`.
///
/// With `every = Some(s)`, only frames `f0 + k·s` of each scene (f0 its first frame) are kept,
/// to resample a dense tracker to the model's step; the report counts the rows left out.
pub fn convert(
    input: &Path,
    out_dir: &Path,
    homography: Option<&Path>,
    every: Option<i64>,
) -> Result<ConvertReport> {
    if let Some(s) = every
        && s < 1
    {
        return Err(DataError::config(
            "every",
            format!("must be a positive frame step, got {s}"),
        ));
    }
    let h = homography.map(Homography::read).transpose()?;
    let scenes = read_tracks(input, h.as_ref())?;
    let mut report = ConvertReport {
        files: Vec::new(),
        off_grid: 0,
    };
    for (scene, rows) in scenes {
        let read = rows.len();
        let kept: Vec<Row> = match every {
            Some(s) => {
                let f0 = rows.iter().map(|r| r.frame).min().unwrap_or(0);
                rows.into_iter()
                    .filter(|r| (r.frame - f0) % s == 0)
                    .collect()
            }
            None => rows,
        };
        let out = out_dir.join(format!("{scene}.txt"));
        crate::ethucy::write_text(&out, &kept)?;
        report.off_grid += read - kept.len();
        report.files.push((scene, out, kept.len()));
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn homography_maps_points_and_rejects_bad_files() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("H.txt");
        std::fs::write(&p, "0.5 0 1\n0, 2, 0\n\n0 0 1\n").unwrap();
        let h = Homography::read(&p).unwrap();
        assert_eq!(h.apply(4.0, 3.0), Some([3.0, 6.0]));
        std::fs::write(&p, "1 0 0\n0 1 0\n0 0 0\n").unwrap();
        assert_eq!(Homography::read(&p).unwrap().apply(1.0, 1.0), None);
        std::fs::write(&p, "1 0 0\n0 1\n0 0 1\n").unwrap();
        let err = Homography::read(&p).unwrap_err().to_string();
        assert!(
            err.ends_with("H.txt:2: line: a homography row has 3 numbers, found 2"),
            "{err}"
        );
        std::fs::write(&p, "1 0 0\n0 1 0\n").unwrap();
        let err = Homography::read(&p).unwrap_err().to_string();
        assert!(
            err.ends_with("H.txt:2: line: a homography has 3 rows, the file ends after 2"),
            "{err}"
        );
        std::fs::write(&p, "").unwrap();
        let err = Homography::read(&p).unwrap_err().to_string();
        assert!(err.contains("H.txt:1: line:"), "{err}");
        std::fs::write(&p, "1 0 0\n0 1 0\n0 0 1\n\n1 1 1\n").unwrap();
        let err = Homography::read(&p).unwrap_err().to_string();
        assert!(
            err.ends_with("H.txt:5: line: a homography has 3 rows; this is a 4th"),
            "{err}"
        );
    }
}
