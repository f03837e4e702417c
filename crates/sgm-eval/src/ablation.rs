//! `sgm-eval --ablation DIR`: the paper's two ablation tables (Sec. IV-A) from a directory of
//! runs, as `scripts/ablation.sh` trains them (`runs/ablation/<name>`, one per
//! `configs/ablation/*.toml`).
//!
//! Every run's best checkpoint is scored on the test split of the data it was trained on, with
//! all of its K modes. A run's row is placed by its model config, not its name:
//! - "Module ablation": the runs with the largest K, one row per module combination (global
//!   scan, community, triplet, neighbourhood), most modules first, with the most probable
//!   mode's ADE / FDE beside the best of K; with community recovery (ARI / NMI of
//!   argmax S against the true groups) where the data has groups and the model has S.
//! - "Number of modes": the runs with all four modules on, one row per K, ascending.
//! - "Accuracy ablation" (design §13): the runs with the paper's three modules on (the
//!   neighbourhood either way: the paper's reading switches it off) and the largest K,
//!   one row per run with the switches of the frames, the decoder's motion prior, the edge
//!   token and the probability target, full first, then by how many are off
//!   (`configs/ablation_accuracy/*.toml`, `scripts/ablation.sh accuracy`).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use burn::prelude::*;
use sgm_model::SgmConfig;

use sgm_core::report::{Report, table};
use sgm_core::score::{ScoreOptions, ScoredRun, score_run};

/// One scored run.
#[derive(Debug, Clone)]
pub struct AblationRun {
    /// Directory name (`full`, `no_triplet`, ...).
    pub name: String,
    /// Its directory.
    pub dir: PathBuf,
    /// Its model config.
    pub config: SgmConfig,
    /// Trainable parameters.
    pub params: usize,
    /// Training time: the sum of metrics.csv's `seconds` (train + validation per epoch).
    pub train_seconds: Option<f64>,
    /// Its test report (one scene).
    pub report: Report,
    /// `train.prob_target` of its config.toml (`hard` where the key is absent: runs written
    /// before it trained with the paper's target).
    pub prob_target: String,
}

impl AblationRun {
    /// The design §13 switches: ego heading, own-motion features, agent-frame decoding,
    /// motion prior, edge-weight feature, scaled positions, soft probability target.
    fn accuracy_switches(&self) -> [bool; 7] {
        let c = &self.config;
        [
            c.ego_heading,
            c.agent_features,
            c.decoder.heading,
            c.decoder.motion_prior,
            c.triplet.edge_token == sgm_model::EdgeToken::Feature,
            c.position_scale != 1.0,
            self.prob_target == "soft",
        ]
    }

    /// Global scan, community, triplet, neighbourhood.
    fn modules(&self) -> [bool; 4] {
        let c = &self.config;
        [
            c.global_scan.enabled,
            c.community.enabled,
            c.triplet.enabled,
            c.neighbourhood.enabled,
        ]
    }
}

/// Sum of the `seconds` column of a run's metrics.csv, if it has one.
fn train_seconds(dir: &Path) -> Result<Option<f64>> {
    let path = sgm_core::run::RunPaths::new(dir).metrics();
    if !path.exists() {
        return Ok(None);
    }
    let rows = sgm_core::epoch_log::read(&path)?;
    Ok(Some(rows.iter().map(|r| r.seconds).sum()))
}

/// `train.prob_target` of a run's config.toml.
fn prob_target(dir: &Path) -> Result<String> {
    let path = sgm_core::run::RunPaths::new(dir).config();
    if !path.exists() {
        return Ok("hard".into());
    }
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let value: toml::Value =
        toml::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    Ok(value
        .get("train")
        .and_then(|t| t.get("prob_target"))
        .and_then(|v| v.as_str())
        .unwrap_or("hard")
        .to_string())
}

/// Scores every run directory under `root` (in name order).
pub fn score_runs(
    root: &Path,
    data_dir: &Path,
    device: &Device,
    batch_size: usize,
) -> Result<Vec<AblationRun>> {
    let entries =
        std::fs::read_dir(root).with_context(|| format!("{}: no run directory", root.display()))?;
    let mut dirs: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            sgm_core::run::RunPaths::new(p.as_path())
                .best()
                .join(sgm_model::checkpoint::CONFIG_FILE)
                .exists()
        })
        .collect();
    dirs.sort();
    if dirs.is_empty() {
        bail!(
            "{}: no finished runs (directories with best/{}); run scripts/ablation.sh",
            root.display(),
            sgm_model::checkpoint::CONFIG_FILE
        );
    }
    // Every mode of each run's model (K is what the modes table compares), on its test split.
    let options = ScoreOptions {
        batch_size,
        ..Default::default()
    };
    dirs.into_iter()
        .map(|dir| {
            let ScoredRun {
                config,
                params,
                report,
            } = score_run(&dir, data_dir, device, &options)
                .with_context(|| format!("scoring {}", dir.display()))?;
            Ok(AblationRun {
                name: dir
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default(),
                train_seconds: train_seconds(&dir)?,
                prob_target: prob_target(&dir)?,
                dir,
                config,
                params,
                report,
            })
        })
        .collect()
}

/// The two tables, as header and rows each.
pub struct AblationTables {
    /// Module ablation.
    pub modules: (Vec<String>, Vec<Vec<String>>),
    /// Number of modes.
    pub modes: (Vec<String>, Vec<Vec<String>>),
    /// Accuracy ablation (design §13).
    pub accuracy: (Vec<String>, Vec<Vec<String>>),
}

fn tick(on: bool) -> String {
    if on { "✓".into() } else { "✗".into() }
}

/// A run's name without the `_seed<N>` suffix that `SEEDS=... scripts/ablation.sh` gives each
/// seed's run: the name of its row.
pub fn base_name(name: &str) -> &str {
    match name.rsplit_once("_seed") {
        Some((base, seed))
            if !base.is_empty() && !seed.is_empty() && seed.bytes().all(|b| b.is_ascii_digit()) =>
        {
            base
        }
        _ => name,
    }
}

/// The runs of one row: every seed of one config.
struct Row<'a> {
    name: String,
    runs: Vec<&'a AblationRun>,
}

impl Row<'_> {
    fn first(&self) -> &AblationRun {
        self.runs[0]
    }

    /// Mean ± sample std over the seeds of a value each run has ("-" where one lacks it); one
    /// seed prints three decimals, several four and their spread.
    fn stat(&self, value: impl Fn(&AblationRun) -> Option<f64>) -> String {
        let values: Option<Vec<f64>> = self.runs.iter().map(|r| value(r)).collect();
        match values.as_deref() {
            None | Some([]) => "-".into(),
            Some([v]) => format!("{v:.3}"),
            Some(vs) => {
                let (mean, std) = mean_std(vs);
                format!("{mean:.4} ± {std:.4}")
            }
        }
    }

    /// Mean training seconds over the seeds that have them.
    fn seconds(&self) -> String {
        let s: Vec<f64> = self.runs.iter().filter_map(|r| r.train_seconds).collect();
        seconds((!s.is_empty()).then(|| s.iter().sum::<f64>() / s.len() as f64))
    }
}

/// Mean and sample standard deviation (n − 1; 0 for one value).
pub fn mean_std(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    if values.len() < 2 {
        return (mean, 0.0);
    }
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, var.sqrt())
}

/// Runs grouped by [`base_name`], in the order their first run comes.
fn rows<'a>(runs: impl IntoIterator<Item = &'a AblationRun>) -> Vec<Row<'a>> {
    let mut rows: Vec<Row<'a>> = Vec::new();
    for run in runs {
        let name = base_name(&run.name);
        match rows.iter_mut().find(|r| r.name == name) {
            Some(row) => row.runs.push(run),
            None => rows.push(Row {
                name: name.to_string(),
                runs: vec![run],
            }),
        }
    }
    rows
}

fn seconds(s: Option<f64>) -> String {
    s.map_or("-".into(), |s| format!("{s:.0}"))
}

impl AblationTables {
    /// Builds the tables from scored runs; the seeds of one config (`<name>_seed<N>`) share a
    /// row, with mean ± std over them and their count.
    pub fn new(runs: &[AblationRun]) -> Self {
        let unit = runs
            .first()
            .map_or("m".to_string(), |r| r.report.unit.clone());
        let max_k = runs.iter().map(|r| r.config.modes()).max().unwrap_or(0);
        let metrics = |r: &AblationRun| r.report.scenes[0].metrics;
        let recovery = |r: &AblationRun| r.report.scenes[0].community.and_then(|c| c.model);
        let mut module_rows = rows(runs.iter().filter(|r| r.config.modes() == max_k));
        module_rows.sort_by_key(|r| {
            let m = r.first().modules();
            (
                std::cmp::Reverse(m.iter().filter(|&&b| b).count()),
                std::cmp::Reverse(m),
            )
        });
        let modules = (
            [
                "run".to_string(),
                "seeds".into(),
                "global scan".into(),
                "community".into(),
                "triplet".into(),
                "neighbourhood".into(),
                format!("minADE_{max_k} ({unit})"),
                format!("minFDE_{max_k} ({unit})"),
                format!("ADE ({unit})"),
                format!("FDE ({unit})"),
                "Col-I %".into(),
                "community ARI".into(),
                "community NMI".into(),
                "communities".into(),
                "params".into(),
                "train s".into(),
            ]
            .to_vec(),
            module_rows
                .iter()
                .map(|row| {
                    let [g, c, t, nb] = row.first().modules();
                    vec![
                        row.name.clone(),
                        row.runs.len().to_string(),
                        tick(g),
                        tick(c),
                        tick(t),
                        tick(nb),
                        row.stat(|r| Some(metrics(r).min_ade)),
                        row.stat(|r| Some(metrics(r).min_fde)),
                        row.stat(|r| Some(metrics(r).ade)),
                        row.stat(|r| Some(metrics(r).fde)),
                        row.stat(|r| metrics(r).collisions.map(|c| 100.0 * c.col_i)),
                        row.stat(|r| recovery(r).map(|m| m.ari)),
                        row.stat(|r| recovery(r).map(|m| m.nmi)),
                        row.stat(|r| r.report.scenes[0].community.and_then(|c| c.model_groups)),
                        row.first().params.to_string(),
                        row.seconds(),
                    ]
                })
                .collect(),
        );
        let mut mode_rows = rows(runs.iter().filter(|r| r.modules() == [true; 4]));
        mode_rows.sort_by_key(|r| r.first().config.modes());
        let modes = (
            [
                "run".to_string(),
                "seeds".into(),
                "K".into(),
                format!("minADE_K ({unit})"),
                format!("minFDE_K ({unit})"),
                format!("ADE ({unit})"),
                format!("FDE ({unit})"),
                "train s".into(),
            ]
            .to_vec(),
            mode_rows
                .iter()
                .map(|row| {
                    vec![
                        row.name.clone(),
                        row.runs.len().to_string(),
                        row.first().config.modes().to_string(),
                        row.stat(|r| Some(metrics(r).min_ade)),
                        row.stat(|r| Some(metrics(r).min_fde)),
                        row.stat(|r| Some(metrics(r).ade)),
                        row.stat(|r| Some(metrics(r).fde)),
                        row.seconds(),
                    ]
                })
                .collect(),
        );
        let mut accuracy_rows = rows(
            runs.iter()
                .filter(|r| r.modules()[..3] == [true; 3] && r.config.modes() == max_k),
        );
        accuracy_rows.sort_by_key(|r| {
            r.first()
                .accuracy_switches()
                .iter()
                .filter(|&&b| !b)
                .count()
        });
        let accuracy = (
            [
                "run".to_string(),
                "seeds".into(),
                "ego heading".into(),
                "own motion".into(),
                "agent frame".into(),
                "CV + anchors".into(),
                "edge feature".into(),
                "scaled".into(),
                "soft π".into(),
                format!("minADE_{max_k} ({unit})"),
                format!("minFDE_{max_k} ({unit})"),
                format!("ADE ({unit})"),
                format!("FDE ({unit})"),
                "train s".into(),
            ]
            .to_vec(),
            accuracy_rows
                .iter()
                .map(|row| {
                    let mut cells = vec![row.name.clone(), row.runs.len().to_string()];
                    cells.extend(row.first().accuracy_switches().map(tick));
                    cells.extend([
                        row.stat(|r| Some(metrics(r).min_ade)),
                        row.stat(|r| Some(metrics(r).min_fde)),
                        row.stat(|r| Some(metrics(r).ade)),
                        row.stat(|r| Some(metrics(r).fde)),
                    ]);
                    cells.push(row.seconds());
                    cells
                })
                .collect(),
        );
        Self {
            modules,
            modes,
            accuracy,
        }
    }

    /// Both tables as markdown (or aligned text), with their titles.
    pub fn render(&self, markdown: bool) -> String {
        let table = |(h, c): &(Vec<String>, Vec<Vec<String>>)| table(h, c, markdown);
        let title = |t: &str| {
            if markdown {
                format!("**{t}**\n\n")
            } else {
                format!("{t}\n")
            }
        };
        format!(
            "{}{}\n{}{}\n{}{}",
            title(
                "Module ablation (test split; minADE/minFDE over the best of K modes, ADE/FDE of the most probable mode)"
            ),
            table(&self.modules),
            title("Number of modes (all modules on; ADE/FDE: the most probable mode)"),
            table(&self.modes),
            title("Accuracy ablation (design §13; ADE/FDE: the most probable mode)"),
            table(&self.accuracy)
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sgm_core::metrics::Metrics;
    use sgm_core::report::SceneResult;

    fn run(name: &str, cfg: SgmConfig, ade: f64) -> AblationRun {
        AblationRun {
            name: name.into(),
            dir: PathBuf::from(name),
            config: cfg,
            params: 10,
            train_seconds: Some(12.4),
            prob_target: "soft".into(),
            report: Report {
                method: name.into(),
                unit: "m".into(),
                k: 20,
                baselines: Vec::new(),
                scenes: vec![SceneResult {
                    scene: "sim".into(),
                    metrics: Metrics {
                        min_ade: ade,
                        min_fde: 2.0 * ade,
                        ade,
                        fde: ade,
                        medoid_ade: ade,
                        medoid_fde: ade,
                        joint_min_ade: ade,
                        joint_min_fde: ade,
                        windows: 1,
                        agents: 1,
                        collisions: Some(sgm_core::CollisionRates {
                            col_i: ade / 2.0,
                            col_i_groupmates: None,
                            col_ii: ade,
                            truth: 0.0,
                            agents: 1,
                        }),
                    },
                    ms_per_window: 1.0,
                    community: None,
                }],
            },
        }
    }

    #[test]
    fn rows_are_placed_by_config_not_name() {
        let c = SgmConfig::cpu;
        let runs = vec![
            run("a_minimal", c().minimal(), 0.5),
            run("b_k5", c().edited(|c| c.decoder.modes = 5), 0.4),
            run("c_full", c(), 0.2),
            run(
                "d_no_triplet",
                c().edited(|c| c.triplet.enabled = false),
                0.3,
            ),
            run("e_k1", c().edited(|c| c.decoder.modes = 1), 0.9),
        ];
        let t = AblationTables::new(&runs);
        let names: Vec<&str> = t.modules.1.iter().map(|r| r[0].as_str()).collect();
        assert_eq!(names, ["c_full", "d_no_triplet", "a_minimal"]);
        assert_eq!(&t.modules.1[1][2..5], ["✓", "✓", "✗"]);
        assert_eq!(t.modules.1[0][6], "0.200");
        assert_eq!(t.modules.1[0][10], "10.000", "Col-I, percent");
        assert_eq!(t.modules.1[0][15], "12");
        let ks: Vec<&str> = t.modes.1.iter().map(|r| r[2].as_str()).collect();
        assert_eq!(ks, ["1", "5", "20"]);
        let md = t.render(true);
        assert!(
            md.contains(
                "| c_full | 1 | ✓ | ✓ | ✓ | ✓ | 0.200 | 0.400 | 0.200 | 0.200 | 10.000 | - | - | - | 10 | 12 |"
            ),
            "{md}"
        );
        assert!(md.contains("| e_k1 | 1 | 1 | 0.900 | 1.800 |"), "{md}");
    }

    #[test]
    fn the_accuracy_table_ticks_each_switch_full_first() {
        let c = SgmConfig::cpu;
        let mut hard = run("b_hard", c(), 0.3);
        hard.prob_target = "hard".into();
        let runs = vec![
            run("a_paper", c().paper_reading(), 0.5),
            hard,
            run("c_full", c(), 0.2),
            run(
                "d_no_prior",
                c().edited(|c| c.decoder.motion_prior = false),
                0.4,
            ),
            run("e_minimal", c().minimal(), 0.9),
        ];
        let t = AblationTables::new(&runs);
        let names: Vec<&str> = t.accuracy.1.iter().map(|r| r[0].as_str()).collect();
        assert_eq!(names, ["c_full", "b_hard", "d_no_prior", "a_paper"]);
        assert_eq!(&t.accuracy.1[0][2..9], ["✓"; 7]);
        assert_eq!(&t.accuracy.1[1][2..9], ["✓", "✓", "✓", "✓", "✓", "✓", "✗"]);
        assert_eq!(&t.accuracy.1[2][5], "✗");
        assert_eq!(&t.accuracy.1[3][2..8], ["✗"; 6]);
        assert!(t.render(false).contains("Accuracy ablation"));
    }

    /// Three seeds of a config share one row: mean ± sample std by hand, the seed count, the
    /// mean training time; a name that only looks like a seed suffix is its own row.
    #[test]
    fn seeds_of_one_config_share_a_row_with_mean_and_std() {
        let c = SgmConfig::cpu;
        let mut runs = vec![
            run("full_seed42", c(), 0.10),
            run("full_seed43", c(), 0.12),
            run("full_seed44", c(), 0.14),
            run(
                "no_community_seed42",
                c().edited(|c| c.community.enabled = false),
                0.2,
            ),
            run(
                "no_community_seed43",
                c().edited(|c| c.community.enabled = false),
                0.2,
            ),
            run("x_seed", c().edited(|c| c.triplet.enabled = false), 0.3),
        ];
        runs[2].train_seconds = Some(15.4);
        let t = AblationTables::new(&runs);
        let names: Vec<&str> = t.modules.1.iter().map(|r| r[0].as_str()).collect();
        assert_eq!(names, ["full", "x_seed", "no_community"]);
        // mean 0.12, std sqrt((0.02² + 0 + 0.02²) / 2) = 0.02; minFDE twice that.
        assert_eq!(t.modules.1[0][1], "3");
        assert_eq!(t.modules.1[0][6], "0.1200 ± 0.0200");
        assert_eq!(t.modules.1[0][7], "0.2400 ± 0.0400");
        assert_eq!(t.modules.1[0][15], "13", "mean of 12.4, 12.4, 15.4");
        assert_eq!(t.modules.1[2][6], "0.2000 ± 0.0000");
        assert_eq!(t.modules.1[1][6], "0.300");
        assert_eq!(base_name("full_seed42"), "full");
        assert_eq!(base_name("full_seedling"), "full_seedling");
        assert_eq!(base_name("_seed1"), "_seed1");
        let (m, s) = mean_std(&[1.0, 2.0, 3.0, 4.0]);
        assert!((m - 2.5).abs() < 1e-12 && (s - 1.290_994_448_7).abs() < 1e-9);
    }
}
