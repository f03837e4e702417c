//! `sgm-sim generate`: scenarios → the simulated dataset on disk, in the format sgm-data reads
//! ([`sgm_data::sim`]).
//!
//! ```text
//! <out>/{train,val,test}/scenario_<index>.txt + .agents.csv     70 / 10 / 20 % of the indices
//! <out>/meta.json                                                written last: its presence
//!                                                                marks a complete dataset
//! ```
//!
//! Scenario `i` depends only on (seed, i), so the same seed gives the same files, bit for bit,
//! and a dataset of 100 scenarios is the first 100 of one of 1000.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use serde::Serialize;
use sgm_data::sim::{AGENTS_SUFFIX, META_FILE, agents_path, write_agents};
use sgm_data::windowing::Row;
use sgm_data::{Split, ethucy::write_text};

use crate::scenario::{Layout, ScenarioConfig, record};

/// What was generated.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GenerateReport {
    /// Generator name and version.
    pub generator: String,
    /// Seed.
    pub seed: u64,
    /// Scenarios per split: train, val, test.
    pub splits: [usize; 3],
    /// Frames and rows written, summed.
    pub frames: usize,
    #[allow(missing_docs)]
    pub rows: usize,
    /// Layout of each scenario, by index.
    pub layouts: Vec<Layout>,
    /// The settings, for provenance.
    pub config: ScenarioConfig,
}

/// Scenarios per split for `n` in all: 70 / 10 / 20 %, at least one in each.
pub fn split_counts(n: usize) -> Result<[usize; 3]> {
    if n < 3 {
        bail!("--scenarios {n}: need at least 3 (one per split)");
    }
    let val = ((n as f64 * 0.1).round() as usize).max(1);
    let test = ((n as f64 * 0.2).round() as usize).max(1);
    Ok([n - val - test, val, test])
}

/// The split of scenario `index` among `counts`.
pub fn split_of(index: usize, counts: [usize; 3]) -> Split {
    if index < counts[0] {
        Split::Train
    } else if index < counts[0] + counts[1] {
        Split::Val
    } else {
        Split::Test
    }
}

/// Generates `scenarios` scenarios into `out`. Refuses a folder that already holds a dataset
/// unless `force`.
pub fn generate(
    out: &Path,
    scenarios: usize,
    seed: u64,
    cfg: &ScenarioConfig,
    force: bool,
) -> Result<GenerateReport> {
    cfg.validate().map_err(anyhow::Error::msg)?;
    let counts = split_counts(scenarios)?;
    let meta = out.join(META_FILE);
    if meta.exists() && !force {
        bail!(
            "{}: a simulated dataset is already there; pass --force to replace it",
            out.display()
        );
    }
    if force && meta.exists() {
        std::fs::remove_file(&meta).with_context(|| format!("removing {}", meta.display()))?;
    }
    for split in [Split::Train, Split::Val, Split::Test] {
        let dir = out.join(split.name());
        if dir.exists() {
            // Stale scenarios of a larger dataset would otherwise be read with the new ones.
            for e in std::fs::read_dir(&dir)? {
                let p = e?.path();
                let name = p.file_name().map(|n| n.to_string_lossy().into_owned());
                if name.is_some_and(|n| {
                    n.starts_with("scenario_")
                        && (n.ends_with(".txt") || n.ends_with(AGENTS_SUFFIX))
                }) {
                    std::fs::remove_file(&p)?;
                }
            }
        }
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let mut report = GenerateReport {
        generator: format!("sgm-sim {}", env!("CARGO_PKG_VERSION")),
        seed,
        splits: counts,
        frames: 0,
        rows: 0,
        layouts: Vec::with_capacity(scenarios),
        config: cfg.clone(),
    };
    for index in 0..scenarios {
        let rec = record(cfg, seed, index);
        let dir = out.join(split_of(index, counts).name());
        let track_file: PathBuf = dir.join(format!("scenario_{index:04}.txt"));
        let rows: Vec<Row> = rec
            .rows
            .iter()
            .map(|&(frame, agent, x, y)| Row {
                frame,
                agent,
                pos: [round4(x), round4(y)],
                group: None,
                line: 0,
            })
            .collect();
        write_text(&track_file, &rows)?;
        write_agents(&agents_path(&track_file), &rec.agents)?;
        report.frames += rec.frames;
        report.rows += rows.len();
        report.layouts.push(rec.layout);
    }
    let json = serde_json::to_vec_pretty(&report)?;
    sgm_data::io::write_atomic(&meta, &json)?;
    Ok(report)
}

fn round4(v: f64) -> f32 {
    ((v * 1e4).round() / 1e4) as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use sgm_data::SimConfig;

    fn small() -> ScenarioConfig {
        ScenarioConfig {
            max_seconds: 8.0,
            ..Default::default()
        }
    }

    fn bytes(dir: &Path) -> Vec<(String, Vec<u8>)> {
        let mut out = Vec::new();
        for split in ["train", "val", "test"] {
            let mut files: Vec<_> = std::fs::read_dir(dir.join(split))
                .unwrap()
                .map(|e| e.unwrap().path())
                .collect();
            files.sort();
            for f in files {
                out.push((
                    f.strip_prefix(dir).unwrap().display().to_string(),
                    std::fs::read(&f).unwrap(),
                ));
            }
        }
        out.push(("meta".into(), std::fs::read(dir.join(META_FILE)).unwrap()));
        out
    }

    #[test]
    fn the_same_seed_gives_the_same_bytes_and_another_seed_does_not() {
        let tmp = tempfile::tempdir().unwrap();
        let (a, b, c) = (
            tmp.path().join("a"),
            tmp.path().join("b"),
            tmp.path().join("c"),
        );
        generate(&a, 4, 9, &small(), false).unwrap();
        generate(&b, 4, 9, &small(), false).unwrap();
        generate(&c, 4, 10, &small(), false).unwrap();
        assert_eq!(bytes(&a), bytes(&b));
        assert_ne!(bytes(&a), bytes(&c));
        // Refuses to overwrite; --force replaces.
        let e = generate(&a, 4, 9, &small(), false).unwrap_err().to_string();
        assert!(e.contains("--force"), "{e}");
        generate(&a, 3, 9, &small(), true).unwrap();
        assert_eq!(
            std::fs::read_dir(a.join("train")).unwrap().count(),
            2,
            "one train scenario (txt + agents) after regenerating 3"
        );
    }

    #[test]
    fn generated_files_load_through_sgm_data_with_robot_groups_and_the_papers_steps() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("sim");
        let report = generate(&out, 5, 2, &small(), false).unwrap();
        assert_eq!(report.splits, [3, 1, 1]);
        let cfg = SimConfig::default();
        assert!(cfg.exists(tmp.path()));
        let train = cfg.load(tmp.path(), Split::Train).unwrap();
        assert_eq!(train.files.len(), 3);
        assert!(!train.windows.is_empty());
        for w in &train.windows {
            assert_eq!((w.t_obs, w.t_pred, w.dt), (10, 20, 0.1));
            // Every pedestrian has a group; the robot, when in the window, has none.
            for a in &w.agents {
                assert_eq!(a.group.is_none(), a.is_robot, "{a:?}");
            }
        }
        assert!(
            train.windows.iter().any(|w| w.robot_index().is_some()),
            "the robot appears in some window"
        );
        // Groups of several members survive into windows.
        let grouped = train.windows.iter().any(|w| {
            let mut g: Vec<i64> = w.agents.iter().filter_map(|a| a.group).collect();
            let n = g.len();
            g.sort_unstable();
            g.dedup();
            g.len() < n
        });
        assert!(grouped, "no window holds two members of one group");
        for split in [Split::Val, Split::Test] {
            assert!(!cfg.load(tmp.path(), split).unwrap().windows.is_empty());
        }
    }

    #[test]
    fn split_counts_are_70_10_20_with_one_each_at_least() {
        assert_eq!(split_counts(100).unwrap(), [70, 10, 20]);
        assert_eq!(split_counts(3).unwrap(), [1, 1, 1]);
        assert!(split_counts(2).is_err());
        assert_eq!(split_of(69, [70, 10, 20]), Split::Train);
        assert_eq!(split_of(70, [70, 10, 20]), Split::Val);
        assert_eq!(split_of(80, [70, 10, 20]), Split::Test);
    }
}
