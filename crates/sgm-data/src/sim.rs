//! Simulated crowds written by `sgm-sim generate` (paper Sec. IV-A, design §11).
//!
//! ```text
//! <data_dir>/<dir>/meta.json                       generator, seed, parameters (provenance)
//! <data_dir>/<dir>/{train,val,test}/<scenario>.txt  ETH/UCY text: frame ped x y (meters)
//! <data_dir>/<dir>/{train,val,test}/<scenario>.agents.csv
//!     agent,role,group          role: robot | pedestrian; group: ground-truth id, empty for none
//! ```
//!
//! Frames are consecutive integers at 10 FPS (0.1 s per step); a window is T_obs = 10 observed
//! and T_pred = 20 predicted steps. Each window carries the robot flag (the ego of design §1)
//! and every agent's ground-truth group, which community discovery is scored against. Agents
//! walking alone have a group of their own.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::dataset::SplitData;
use crate::error::{DataError, Result};
use crate::ethucy::read_file;
use crate::split::Split;
use crate::window::{CoordScale, Unit};
use crate::windowing::{FrameIndexing, SourceInfo, WindowSpec};

/// Suffix of a scenario's agent table, beside its `.txt`.
pub const AGENTS_SUFFIX: &str = ".agents.csv";
/// The header of an agent table.
pub const AGENTS_HEADER: &str = "agent,role,group";
/// File of the generator's description, at the dataset root.
pub const META_FILE: &str = "meta.json";

/// Settings of the simulated-crowd loader; the defaults are the paper's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    /// Dataset folder, relative to the data directory. Default `sim`.
    #[serde(default = "defaults::dir")]
    pub dir: PathBuf,
    /// Observed steps. Default 10.
    #[serde(default = "defaults::t_obs")]
    pub t_obs: usize,
    /// Predicted steps. Default 20.
    #[serde(default = "defaults::t_pred")]
    pub t_pred: usize,
    /// Frames between window starts. Default 10 (one second; consecutive windows at 10 FPS
    /// would be near copies).
    #[serde(default = "defaults::skip")]
    pub skip: usize,
    /// Minimum agents present in all frames of a window. Default 2.
    #[serde(default = "defaults::min_agents")]
    pub min_agents: usize,
    /// Seconds per frame. Default 0.1.
    #[serde(default = "defaults::dt")]
    pub dt: f32,
    /// What `sgm-train` generates when the folder has no data yet; ignored by the loader.
    #[serde(default)]
    pub generate: Option<GenerateSpec>,
}

/// How much simulated data to generate, for configs that make their own (`configs/sim.toml`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GenerateSpec {
    /// Scenarios in all (split 70 / 10 / 20 % into train / val / test).
    pub scenarios: usize,
    /// Seed of the generator.
    #[serde(default)]
    pub seed: u64,
    /// An interaction probe instead of the crowd (`"follow"`; `sgm-sim generate --layout`).
    #[serde(default)]
    pub probe: Option<String>,
}

mod defaults {
    use std::path::PathBuf;
    pub fn dir() -> PathBuf {
        "sim".into()
    }
    pub fn t_obs() -> usize {
        10
    }
    pub fn t_pred() -> usize {
        20
    }
    pub fn skip() -> usize {
        10
    }
    pub fn min_agents() -> usize {
        2
    }
    pub fn dt() -> f32 {
        0.1
    }
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            dir: defaults::dir(),
            t_obs: defaults::t_obs(),
            t_pred: defaults::t_pred(),
            skip: defaults::skip(),
            min_agents: defaults::min_agents(),
            dt: defaults::dt(),
            generate: None,
        }
    }
}

/// One row of an agent table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SimAgent {
    /// Agent id, as in the scenario's `.txt`.
    pub id: i64,
    /// Whether this agent is the robot.
    pub robot: bool,
    /// Ground-truth group (`None`: the robot, which belongs to no group).
    pub group: Option<i64>,
}

impl SimConfig {
    /// The window settings.
    pub fn window_spec(&self) -> WindowSpec {
        WindowSpec {
            t_obs: self.t_obs,
            t_pred: self.t_pred,
            skip: self.skip,
            min_agents: self.min_agents,
            frames: FrameIndexing::Grid { frame_step: 1 },
        }
    }

    /// The dataset folder under `data_dir`.
    pub fn root(&self, data_dir: &Path) -> PathBuf {
        data_dir.join(&self.dir)
    }

    /// Whether generated data is present (its `meta.json`).
    pub fn exists(&self, data_dir: &Path) -> bool {
        self.root(data_dir).join(META_FILE).is_file()
    }

    /// The scenario files of one split, sorted by name.
    pub fn split_files(&self, data_dir: &Path, split: Split) -> Result<Vec<PathBuf>> {
        let dir = self.root(data_dir).join(split.name());
        let entries = std::fs::read_dir(&dir).map_err(|_| DataError::Missing {
            what: "simulated split folder",
            path: dir.clone(),
            hint: "generate it with `sgm-sim generate --out <data_dir>/sim`, or let \
                   `sgm-train --config configs/sim.toml` do it"
                .into(),
        })?;
        let mut files: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "txt"))
            .collect();
        files.sort();
        if files.is_empty() {
            return Err(DataError::Missing {
                what: "scenario .txt files",
                path: dir,
                hint: "the folder is empty; regenerate the dataset".into(),
            });
        }
        Ok(files)
    }

    /// Loads one split: every scenario's track file and agent table, cut into windows.
    pub fn load(&self, data_dir: &Path, split: Split) -> Result<SplitData> {
        let spec = self.window_spec();
        spec.validate()?;
        crate::windowing::check_dt(self.dt)?;
        let mut data = SplitData::new(format!("sim {}/{split}", self.dir.display()), split)?;
        for path in self.split_files(data_dir, split)? {
            let mut rows = read_file(&path, None)?;
            let agents_path = agents_path(&path);
            let agents = read_agents(&agents_path)?;
            let by_id: HashMap<i64, SimAgent> = agents.iter().map(|a| (a.id, *a)).collect();
            for r in &mut rows {
                let a = by_id.get(&r.agent).ok_or_else(|| {
                    DataError::parse(
                        &path,
                        r.line,
                        "ped",
                        format!("agent {} is not in {}", r.agent, agents_path.display()),
                    )
                })?;
                r.group = a.group;
            }
            let src = SourceInfo {
                scene: crate::split::recording_name(&path),
                path: path.clone(),
                dt: self.dt,
                unit: Unit::Meters,
                coord_scale: CoordScale::IDENTITY,
                robot: agents.iter().find(|a| a.robot).map(|a| a.id),
            };
            data.add_file(path, &rows, &spec, &src)?;
        }
        data.ensure_windows(&spec)?;
        Ok(data)
    }
}

/// `<scenario>.agents.csv` beside `<scenario>.txt`.
pub fn agents_path(track_file: &Path) -> PathBuf {
    let stem = track_file
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    track_file.with_file_name(format!("{stem}{AGENTS_SUFFIX}"))
}

/// Reads an agent table; errors name the file, line and field. At most one robot.
pub fn read_agents(path: &Path) -> Result<Vec<SimAgent>> {
    let text = crate::io::read_text(path)?;
    let mut lines = text.lines().enumerate();
    match lines.next() {
        Some((_, h)) if h.trim() == AGENTS_HEADER => {}
        other => {
            return Err(DataError::parse(
                path,
                1,
                "header",
                format!(
                    "expected `{AGENTS_HEADER}`, found `{}`",
                    other.map_or("", |(_, h)| h)
                ),
            ));
        }
    }
    let mut agents: Vec<SimAgent> = Vec::new();
    let mut seen: HashMap<i64, usize> = HashMap::new();
    for (k, raw) in lines {
        let line = k + 1;
        if raw.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = raw.split(',').map(str::trim).collect();
        if f.len() != 3 {
            return Err(DataError::parse(
                path,
                line,
                "line",
                format!("expected 3 fields (agent, role, group), found {}", f.len()),
            ));
        }
        let id = crate::ethucy::parse_id(path, line, "agent", f[0])?;
        let robot = match f[1] {
            "robot" => true,
            "pedestrian" => false,
            other => {
                return Err(DataError::parse(
                    path,
                    line,
                    "role",
                    format!("expected `robot` or `pedestrian`, found `{other}`"),
                ));
            }
        };
        let group = if f[2].is_empty() {
            None
        } else {
            Some(crate::ethucy::parse_id(path, line, "group", f[2])?)
        };
        if let Some(first) = seen.insert(id, line) {
            return Err(DataError::parse(
                path,
                line,
                "agent",
                format!("agent {id} is listed twice (first on line {first})"),
            ));
        }
        if robot && agents.iter().any(|a| a.robot) {
            return Err(DataError::parse(
                path,
                line,
                "role",
                "a second robot; a scenario has at most one",
            ));
        }
        agents.push(SimAgent { id, robot, group });
    }
    Ok(agents)
}

/// Writes an agent table (atomically).
pub fn write_agents(path: &Path, agents: &[SimAgent]) -> Result<()> {
    let mut out = String::from(AGENTS_HEADER);
    out.push('\n');
    for a in agents {
        let role = if a.robot { "robot" } else { "pedestrian" };
        let group = a.group.map(|g| g.to_string()).unwrap_or_default();
        out.push_str(&format!("{},{role},{group}\n", a.id));
    }
    crate::io::write_atomic(path, out.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ethucy::write_text;
    use crate::windowing::Row;

    /// A robot and three walkers (two in group 7) over 40 frames, in `<tmp>/sim/<split>/`.
    fn write_scenario(root: &Path, split: &str, name: &str) {
        let dir = root.join("sim").join(split);
        std::fs::create_dir_all(&dir).unwrap();
        let mut rows = Vec::new();
        for f in 0..40 {
            for a in 0..4i64 {
                rows.push(Row {
                    frame: f,
                    agent: a,
                    pos: [f as f32 * 0.12 + a as f32, a as f32 * 0.8],
                    group: None,
                    line: 0,
                });
            }
        }
        write_text(&dir.join(format!("{name}.txt")), &rows).unwrap();
        write_agents(
            &dir.join(format!("{name}{AGENTS_SUFFIX}")),
            &[
                SimAgent {
                    id: 0,
                    robot: true,
                    group: None,
                },
                SimAgent {
                    id: 1,
                    robot: false,
                    group: Some(7),
                },
                SimAgent {
                    id: 2,
                    robot: false,
                    group: Some(7),
                },
                SimAgent {
                    id: 3,
                    robot: false,
                    group: Some(8),
                },
            ],
        )
        .unwrap();
    }

    #[test]
    fn windows_carry_the_robot_flag_groups_and_the_papers_lengths() {
        let tmp = tempfile::tempdir().unwrap();
        write_scenario(tmp.path(), "train", "scenario_0000");
        let data = SimConfig::default().load(tmp.path(), Split::Train).unwrap();
        // 40 frames, windows of 30 every 10 frames: starts 0 and 10.
        assert_eq!(data.windows.len(), 2);
        let w = &data.windows[1];
        assert_eq!((w.t_obs, w.t_pred, w.dt), (10, 20, 0.1));
        assert_eq!(w.frames[0], 10);
        assert_eq!(w.robot_index(), Some(0));
        let groups: Vec<Option<i64>> = w.agents.iter().map(|a| a.group).collect();
        assert_eq!(groups, vec![None, Some(7), Some(7), Some(8)]);
        assert_eq!(w.scene, "scenario_0000");
    }

    #[test]
    fn bad_agent_tables_name_file_line_and_field() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("a.agents.csv");
        let cases = [
            ("agent,role\n", "a.agents.csv:1: header"),
            (
                "agent,role,group\n1,pedestrian\n",
                "a.agents.csv:2: line: expected 3 fields",
            ),
            (
                "agent,role,group\n1,cyclist,2\n",
                "a.agents.csv:2: role: expected `robot` or `pedestrian`, found `cyclist`",
            ),
            (
                "agent,role,group\n1,pedestrian,x\n",
                "a.agents.csv:2: group: expected a number, found `x`",
            ),
            (
                "agent,role,group\n1,robot,\n2,robot,\n",
                "a.agents.csv:3: role: a second robot",
            ),
            (
                "agent,role,group\n1,pedestrian,1\n1,pedestrian,1\n",
                "a.agents.csv:3: agent: agent 1 is listed twice (first on line 2)",
            ),
        ];
        for (text, want) in cases {
            std::fs::write(&p, text).unwrap();
            let e = read_agents(&p).unwrap_err().to_string();
            assert!(e.contains(want), "{text:?}: {e}");
        }
    }

    #[test]
    fn an_agent_missing_from_the_table_and_a_missing_split_are_clear_errors() {
        let tmp = tempfile::tempdir().unwrap();
        write_scenario(tmp.path(), "train", "s");
        let agents = tmp.path().join("sim/train/s.agents.csv");
        std::fs::write(&agents, "agent,role,group\n0,robot,\n1,pedestrian,1\n").unwrap();
        for (split, wants) in [
            (Split::Train, ["s.txt:", "ped: agent 2 is not in"]),
            (Split::Val, ["simulated split folder", "sgm-sim generate"]),
        ] {
            let e = SimConfig::default().load(tmp.path(), split).unwrap_err();
            let e = e.to_string();
            assert!(wants.iter().all(|w| e.contains(w)), "{split:?}: {e}");
        }
    }
}
