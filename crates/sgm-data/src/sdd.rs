//! Stanford Drone Dataset, TrajNet split (`sdd/train.csv`, `sdd/test.csv`, pixels).
//!
//! Rows `frame,track_id,x,y,scene` come in blocks of T = 20 rows, one block per (scene, track),
//! frames f0, f0 + 12, …, f0 + 228 (0.4 s steps of a 30 FPS video). Agents whose blocks cover the
//! same frames in the same scene form one window (design §10). PECNet and Y-net score every
//! trajectory, so `min_agents` defaults to 1 here.
//!
//! There is no validation split: `val_fraction` of each training scene's windows, the latest by
//! start frame, are held out as val (a cut in time, as ETH/UCY's `_val` pieces are made), or
//! `val_scenes` names whole scenes to hold out instead. Windows on either side of the cut can
//! share frames; they never share a trajectory.
//!
//! Coordinates are pixels. The model sees `pixels × coord_scale`: by default the scene's meters
//! per pixel (column A of `sdd/meters_per_pixel.csv`, as SocialVAE), so that its metric physics
//! constants hold; set `coord_scale` to use one factor for every scene. Metrics are in pixels.
//!
//! The counts of a split (`frames`, `rows`) are those of the windows it keeps, since train and
//! val are cut from one file.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::budget::{FileUsage, WindowBudget, window_bytes};
use crate::dataset::SplitData;
use crate::error::{DataError, Result};
use crate::ethucy::{parse_coord, parse_id};
use crate::split::Split;
use crate::window::{AgentInfo, CoordScale, Unit, Window};
use crate::windowing::{FrameIndexing, Row, WindowSpec, check_duplicates};

/// Settings of the SDD loader.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SddConfig {
    /// Observed steps. Default 8.
    #[serde(default = "defaults::t_obs")]
    pub t_obs: usize,
    /// Predicted steps. Default 12.
    #[serde(default = "defaults::t_pred")]
    pub t_pred: usize,
    /// Minimum agents per window. Default 1: every trajectory is scored, as in PECNet/Y-net.
    #[serde(default = "defaults::min_agents")]
    pub min_agents: usize,
    /// Video frames per step. Default 12.
    #[serde(default = "defaults::frame_step")]
    pub frame_step: i64,
    /// Seconds per step. Default 0.4.
    #[serde(default = "defaults::dt")]
    pub dt: f32,
    /// One native → model factor for all scenes. Default: none, use each scene's meters per
    /// pixel from `sdd/meters_per_pixel.csv`.
    #[serde(default)]
    pub coord_scale: Option<f32>,
    /// Share of each training scene's windows held out as val (the latest ones). Default 0.1.
    #[serde(default = "defaults::val_fraction")]
    pub val_fraction: f32,
    /// Whole training scenes to hold out as val instead of `val_fraction`. Default: none.
    #[serde(default)]
    pub val_scenes: Vec<String>,
}

mod defaults {
    pub fn t_obs() -> usize {
        8
    }
    pub fn t_pred() -> usize {
        12
    }
    pub fn min_agents() -> usize {
        1
    }
    pub fn frame_step() -> i64 {
        12
    }
    pub fn dt() -> f32 {
        0.4
    }
    pub fn val_fraction() -> f32 {
        0.1
    }
}

impl Default for SddConfig {
    fn default() -> Self {
        Self {
            t_obs: defaults::t_obs(),
            t_pred: defaults::t_pred(),
            min_agents: defaults::min_agents(),
            frame_step: defaults::frame_step(),
            dt: defaults::dt(),
            coord_scale: None,
            val_fraction: defaults::val_fraction(),
            val_scenes: Vec::new(),
        }
    }
}

/// One parsed SDD row, with its scene.
struct SddRow {
    scene: String,
    row: Row,
}

impl SddConfig {
    fn spec(&self) -> WindowSpec {
        WindowSpec {
            t_obs: self.t_obs,
            t_pred: self.t_pred,
            skip: 1,
            min_agents: self.min_agents,
            frames: FrameIndexing::Grid {
                frame_step: self.frame_step,
            },
        }
    }

    fn validate(&self) -> Result<()> {
        self.spec().validate()?;
        if !(0.0..1.0).contains(&self.val_fraction) {
            return Err(DataError::config(
                "val_fraction",
                format!("must be in [0, 1), got {}", self.val_fraction),
            ));
        }
        if let Some(s) = self.coord_scale
            && !(s.is_finite() && s > 0.0)
        {
            return Err(DataError::config(
                "coord_scale",
                format!("must be positive, got {s}"),
            ));
        }
        crate::windowing::check_dt(self.dt)?;
        Ok(())
    }

    /// Loads a split: train and val from `sdd/train.csv`, test from `sdd/test.csv`.
    pub fn load(&self, data_dir: &Path, split: Split) -> Result<SplitData> {
        self.validate()?;
        let dir = data_dir.join("sdd");
        let file = dir.join(match split {
            Split::Test => "test.csv",
            Split::Train | Split::Val => "train.csv",
        });
        if !file.is_file() {
            return Err(DataError::missing_benchmark(
                "SDD TrajNet file",
                file,
                "sdd",
            ));
        }
        let scales = match self.coord_scale {
            Some(_) => HashMap::new(),
            None => read_scales(&dir.join("meters_per_pixel.csv"))?,
        };
        let rows = read_csv(&file)?;
        let mut by_scene: BTreeMap<String, Vec<Row>> = BTreeMap::new();
        for r in rows {
            by_scene.entry(r.scene).or_default().push(r.row);
        }
        for name in &self.val_scenes {
            if split != Split::Test && !by_scene.contains_key(name) {
                return Err(DataError::config(
                    "val_scenes",
                    format!(
                        "`{name}` is not a scene of {}; scenes: {}",
                        file.display(),
                        by_scene.keys().cloned().collect::<Vec<_>>().join(", ")
                    ),
                ));
            }
        }

        let spec = self.spec();
        let mut data = SplitData::new(format!("sdd {split}"), split)?;
        data.files.push(file.clone());
        for (scene, rows) in &by_scene {
            check_duplicates(&file, rows)?;
            let scale = match self.coord_scale {
                Some(s) => s,
                None => *scales.get(scene).ok_or_else(|| DataError::Missing {
                    what: "meters-per-pixel entry",
                    path: dir.join("meters_per_pixel.csv"),
                    hint: format!("no row for scene `{scene}`; or set coord_scale"),
                })?,
            };
            let mut windows =
                self.scene_windows(&file, scene, rows, CoordScale(scale), &mut data.budget)?;
            windows = match split {
                Split::Test => windows,
                _ => self.hold_out(scene, windows, split),
            };
            // Count what this split uses: train and val share one file.
            let frames: HashSet<i64> = windows
                .iter()
                .flat_map(|w| w.frames.iter().copied())
                .collect();
            data.frames += frames.len();
            data.rows += windows.iter().map(|w| w.positions.len()).sum::<usize>();
            data.windows.extend(windows);
        }
        data.ensure_windows(&spec)?;
        Ok(data)
    }

    /// Groups one scene's track blocks into windows of identical frames, charging each window to
    /// `budget` before it is allocated.
    fn scene_windows(
        &self,
        file: &Path,
        scene: &str,
        rows: &[Row],
        scale: CoordScale,
        budget: &mut WindowBudget,
    ) -> Result<Vec<Window>> {
        let t = self.t_obs + self.t_pred;
        // track -> row indices, in file order.
        let mut tracks: BTreeMap<i64, Vec<usize>> = BTreeMap::new();
        for (k, r) in rows.iter().enumerate() {
            tracks.entry(r.agent).or_default().push(k);
        }
        // start frame -> tracks starting there (sorted by id, as BTreeMap iterates).
        let mut by_start: BTreeMap<i64, Vec<i64>> = BTreeMap::new();
        for (&track, idx) in &tracks {
            let first = &rows[idx[0]];
            if idx.len() != t {
                return Err(DataError::parse(
                    file,
                    first.line,
                    "track_id",
                    format!(
                        "track {track} of scene {scene} has {} rows; TrajNet blocks have {t}",
                        idx.len()
                    ),
                ));
            }
            for (k, w) in idx.windows(2).enumerate() {
                let (a, b) = (&rows[w[0]], &rows[w[1]]);
                if b.frame - a.frame != self.frame_step {
                    return Err(DataError::parse(
                        file,
                        b.line,
                        "frame",
                        format!(
                            "track {track} of scene {scene}: step {} of its block goes from \
                             frame {} to {}, expected a step of {}",
                            k + 1,
                            a.frame,
                            b.frame,
                            self.frame_step
                        ),
                    ));
                }
            }
            by_start.entry(first.frame).or_default().push(track);
        }
        let source = file.display().to_string();
        let mut usage = FileUsage {
            starts: by_start.len(),
            ..FileUsage::default()
        };
        let mut windows = Vec::new();
        for (&f0, ids) in &by_start {
            usage.tried += 1;
            if ids.len() < self.min_agents {
                continue;
            }
            let bytes = window_bytes(ids.len(), t, scene, &source);
            budget.charge_window(file, &mut usage, ids.len(), bytes, || {
                format!("T = {t} steps, scene {scene}")
            })?;
            let mut positions = Vec::with_capacity(ids.len() * t);
            for id in ids {
                positions.extend(tracks[id].iter().map(|&k| rows[k].pos));
            }
            windows.push(Window {
                scene: scene.to_string(),
                source: source.clone(),
                frames: (0..t as i64).map(|k| f0 + k * self.frame_step).collect(),
                t_obs: self.t_obs,
                t_pred: self.t_pred,
                dt: self.dt,
                unit: Unit::Pixels,
                coord_scale: scale,
                agents: ids.iter().map(|&id| AgentInfo::pedestrian(id)).collect(),
                positions,
            });
        }
        Ok(windows)
    }

    /// Keeps the train or the val part of one training scene's windows (sorted by start).
    fn hold_out(&self, scene: &str, windows: Vec<Window>, split: Split) -> Vec<Window> {
        let n_val = if self.val_scenes.is_empty() {
            (self.val_fraction * windows.len() as f32).round() as usize
        } else if self.val_scenes.iter().any(|s| s == scene) {
            windows.len()
        } else {
            0
        };
        let cut = windows.len() - n_val;
        match split {
            Split::Val => windows.into_iter().skip(cut).collect(),
            _ => windows.into_iter().take(cut).collect(),
        }
    }
}

/// Reads `frame,track_id,x,y,scene` rows (header required, columns in any order).
fn read_csv(path: &Path) -> Result<Vec<SddRow>> {
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(true)
        .from_path(path)
        .map_err(|e| csv_error(path, e))?;
    let headers = reader.headers().map_err(|e| csv_error(path, e))?.clone();
    let col =
        |name: &str| -> Result<usize> {
            headers.iter().position(|h| h.trim() == name).ok_or_else(|| {
            DataError::parse(
                path,
                1,
                name,
                format!("missing column; the header must name frame,track_id,x,y,scene, found `{}`",
                    headers.iter().collect::<Vec<_>>().join(",")),
            )
        })
        };
    let (cf, ct, cx, cy, cs) = (
        col("frame")?,
        col("track_id")?,
        col("x")?,
        col("y")?,
        col("scene")?,
    );
    let mut out = Vec::new();
    for rec in reader.records() {
        let rec = rec.map_err(|e| csv_error(path, e))?;
        let line = rec.position().map_or(0, |p| p.line() as usize);
        let field = |c: usize| rec.get(c).unwrap_or("");
        let scene = field(cs).trim();
        if scene.is_empty() {
            return Err(DataError::parse(path, line, "scene", "empty scene name"));
        }
        out.push(SddRow {
            scene: scene.to_string(),
            row: Row {
                frame: parse_id(path, line, "frame", field(cf).trim())?,
                agent: parse_id(path, line, "track_id", field(ct).trim())?,
                pos: [
                    parse_coord(path, line, "x", field(cx))? as f32,
                    parse_coord(path, line, "y", field(cy))? as f32,
                ],
                group: None,
                line,
            },
        });
    }
    Ok(out)
}

/// Reads `scene,meters_per_pixel_A,meters_per_pixel_B` into scene → A.
fn read_scales(path: &Path) -> Result<HashMap<String, f32>> {
    if !path.is_file() {
        return Err(DataError::Missing {
            what: "SDD scale table",
            path: path.to_path_buf(),
            hint: "needed for per-scene meters per pixel; or set coord_scale".into(),
        });
    }
    let mut reader = csv::Reader::from_path(path).map_err(|e| csv_error(path, e))?;
    let mut out = HashMap::new();
    for rec in reader.records() {
        let rec = rec.map_err(|e| csv_error(path, e))?;
        let line = rec.position().map_or(0, |p| p.line() as usize);
        let scene = rec.get(0).unwrap_or("").trim().to_string();
        let a = parse_coord(path, line, "meters_per_pixel_A", rec.get(1).unwrap_or(""))?;
        if a <= 0.0 {
            return Err(DataError::parse(
                path,
                line,
                "meters_per_pixel_A",
                format!("must be positive, got {a}"),
            ));
        }
        out.insert(scene, a as f32);
    }
    Ok(out)
}

/// A csv crate error, with its line when it has one.
pub(crate) fn csv_error(path: &Path, e: csv::Error) -> DataError {
    let line = e.position().map_or(0, |p| p.line() as usize);
    match e.into_kind() {
        csv::ErrorKind::Io(io) => DataError::io(path, io),
        csv::ErrorKind::UnequalLengths {
            expected_len, len, ..
        } => DataError::parse(
            path,
            line,
            "line",
            format!("expected {expected_len} fields, found {len}"),
        ),
        csv::ErrorKind::Utf8 { err, .. } => DataError::parse(
            path,
            line,
            "line",
            format!(
                "field {} is not UTF-8 text (bad byte after {} good ones)",
                err.field() + 1,
                err.valid_up_to()
            ),
        ),
        kind => DataError::parse(path, line, "line", format!("{kind:?}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Writes an SDD folder with the given train/test CSV bodies (header added).
    fn sdd_tree(train: &str, test: &str) -> tempfile::TempDir {
        let tmp = tempfile::tempdir().unwrap();
        let d = tmp.path().join("sdd");
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(
            d.join("train.csv"),
            format!("frame,track_id,x,y,scene\n{train}"),
        )
        .unwrap();
        std::fs::write(
            d.join("test.csv"),
            format!("frame,track_id,x,y,scene\n{test}"),
        )
        .unwrap();
        std::fs::write(
            d.join("meters_per_pixel.csv"),
            "scene,meters_per_pixel_A,meters_per_pixel_B\na_0,0.05,0.06\nb_0,0.02,0.02\n",
        )
        .unwrap();
        tmp
    }

    /// A block of `t` rows for `track` in `scene` starting at `f0`, x = 100 + step.
    fn block(scene: &str, track: i64, f0: i64, t: usize) -> String {
        (0..t as i64)
            .map(|k| format!("{},{track},{}.5,200.0,{scene}\n", f0 + 12 * k, 100 + k))
            .collect()
    }

    fn small() -> SddConfig {
        SddConfig {
            t_obs: 2,
            t_pred: 1,
            ..SddConfig::default()
        }
    }

    #[test]
    fn tracks_sharing_frames_form_one_window() {
        let train = [
            block("a_0", 5, 0, 3),
            block("a_0", 3, 0, 3),
            block("a_0", 9, 12, 3),
            block("b_0", 1, 0, 3),
        ]
        .concat();
        let tmp = sdd_tree(&train, &block("a_0", 1, 24, 3));
        let cfg = SddConfig {
            val_fraction: 0.0,
            ..small()
        };
        let d = cfg.load(tmp.path(), Split::Train).unwrap();
        assert_eq!(d.windows.len(), 3);
        let w = &d.windows[0];
        assert_eq!(
            (w.scene.as_str(), w.frames.clone()),
            ("a_0", vec![0, 12, 24])
        );
        assert_eq!(
            w.agents.iter().map(|a| a.id).collect::<Vec<_>>(),
            vec![3, 5]
        );
        assert_eq!(w.pos(1, 2), [102.5, 200.0]);
        assert_eq!(w.unit, Unit::Pixels);
        assert_eq!(w.coord_scale, CoordScale(0.05));
        assert_eq!(d.windows[2].coord_scale, CoordScale(0.02));
        assert_eq!(d.stats().agents, 4);
        let test = cfg.load(tmp.path(), Split::Test).unwrap();
        assert_eq!(test.windows.len(), 1);
        let uniform = SddConfig {
            coord_scale: Some(1.86),
            ..cfg
        };
        let d = uniform.load(tmp.path(), Split::Train).unwrap();
        assert!(d.windows.iter().all(|w| w.coord_scale == CoordScale(1.86)));
    }

    #[test]
    fn val_holds_out_the_latest_windows_of_each_scene() {
        let train: String = (0..10).map(|k| block("a_0", k, 12 * k, 3)).collect();
        let tmp = sdd_tree(&train, &block("a_0", 1, 0, 3));
        let cfg = SddConfig {
            val_fraction: 0.2,
            ..small()
        };
        let tr = cfg.load(tmp.path(), Split::Train).unwrap();
        let va = cfg.load(tmp.path(), Split::Val).unwrap();
        assert_eq!((tr.windows.len(), va.windows.len()), (8, 2));
        let last_train = tr.windows.iter().map(Window::start_frame).max().unwrap();
        let first_val = va.windows.iter().map(Window::start_frame).min().unwrap();
        assert!(last_train < first_val, "val is later in time than train");

        let by_scene = SddConfig {
            val_scenes: vec!["a_0".into()],
            ..small()
        };
        assert_eq!(
            by_scene.load(tmp.path(), Split::Val).unwrap().windows.len(),
            10
        );
        assert!(matches!(
            by_scene.load(tmp.path(), Split::Train),
            Err(DataError::NoWindows { .. })
        ));
        let unknown = SddConfig {
            val_scenes: vec!["zz_9".into()],
            ..small()
        };
        let err = unknown.load(tmp.path(), Split::Val).unwrap_err();
        assert!(err.to_string().contains("zz_9"), "{err}");
    }

    #[test]
    fn malformed_blocks_and_rows_are_errors_with_lines() {
        let short = [block("a_0", 1, 0, 2), block("a_0", 2, 0, 3)].concat();
        let tmp = sdd_tree(&short, "");
        let err = small().load(tmp.path(), Split::Train).unwrap_err();
        assert!(
            err.to_string()
                .contains("train.csv:2: track_id: track 1 of scene a_0 has 2 rows"),
            "{err}"
        );

        let gap = "0,1,1,1,a_0\n12,1,1,1,a_0\n36,1,1,1,a_0\n";
        let tmp = sdd_tree(gap, "");
        let err = small().load(tmp.path(), Split::Train).unwrap_err();
        assert!(err.to_string().contains("train.csv:4: frame:"), "{err}");

        let nan = "0,1,1,NaN,a_0\n";
        let tmp = sdd_tree(nan, "");
        let err = small().load(tmp.path(), Split::Train).unwrap_err();
        assert_eq!(
            err.to_string(),
            format!(
                "{}:2: y: non-finite coordinate `NaN`",
                tmp.path().join("sdd/train.csv").display()
            )
        );

        let fields = "0,1,1,a_0\n";
        let tmp = sdd_tree(fields, "");
        let err = small().load(tmp.path(), Split::Train).unwrap_err();
        assert!(
            err.to_string()
                .contains("train.csv:2: line: expected 5 fields, found 4"),
            "{err}"
        );

        let dup = [block("a_0", 1, 0, 3), "24,1,9,9,a_0\n".into()].concat();
        let tmp = sdd_tree(&dup, "");
        let err = small().load(tmp.path(), Split::Train).unwrap_err();
        assert!(
            matches!(
                err,
                DataError::Duplicate {
                    line: 5,
                    first_line: 4,
                    ..
                }
            ),
            "{err}"
        );

        let tmp = sdd_tree(&block("c_9", 1, 0, 3), "");
        let err = small().load(tmp.path(), Split::Train).unwrap_err();
        assert!(err.to_string().contains("no row for scene `c_9`"), "{err}");
    }

    #[test]
    fn missing_files_and_bad_settings_are_errors() {
        let tmp = tempfile::tempdir().unwrap();
        let err = small().load(tmp.path(), Split::Test).unwrap_err();
        assert!(err.to_string().contains("sdd/test.csv"), "{err}");
        let bad = SddConfig {
            val_fraction: 1.0,
            ..small()
        };
        assert!(matches!(
            bad.load(tmp.path(), Split::Val),
            Err(DataError::Config { .. })
        ));
    }
}
