//! Tables: plain text for a terminal, markdown for a README, JSON for tools; with the paper's
//! published SGM and MART rows beside ours.

use serde_json::{Map, Value, json};

use crate::collision::CollisionRates;
use crate::community::CommunityScores;
use crate::metrics::Metrics;

/// Published minADE_20 / minFDE_20 (paper Tables I and II), one row per scene ("average" is
/// the ETH/UCY mean, "sdd" is SDD in pixels): SGM's (minADE, minFDE), then MART's.
const PAPER_TABLE: [(&str, [(f64, f64); 2]); 7] = [
    ("eth", [(0.37, 0.52), (0.35, 0.47)]),
    ("hotel", [(0.13, 0.21), (0.14, 0.22)]),
    ("univ", [(0.25, 0.47), (0.25, 0.45)]),
    ("zara1", [(0.22, 0.35), (0.17, 0.29)]),
    ("zara2", [(0.20, 0.32), (0.13, 0.22)]),
    ("average", [(0.23, 0.37), (0.21, 0.33)]),
    ("sdd", [(5.98, 10.05), (7.43, 11.82)]),
];

/// One method's column of the paper's tables.
pub struct Published {
    /// Row label.
    pub method: &'static str,
    /// Its column in [`PAPER_TABLE`].
    column: usize,
}

/// The paper's SGM row ("Ours").
pub const PAPER_SGM: Published = Published {
    method: "SGM (paper)",
    column: 0,
};

/// MART, the strongest peer in the paper's tables.
pub const PAPER_MART: Published = Published {
    method: "MART (paper)",
    column: 1,
};

impl Published {
    /// The published (minADE, minFDE) of a scene, if the paper has one.
    pub fn get(&self, scene: &str) -> Option<(f64, f64)> {
        PAPER_TABLE
            .iter()
            .find(|(s, _)| *s == scene)
            .map(|(_, columns)| columns[self.column])
    }
}

/// A table row: scene (or `average`), its metrics, ms per window.
type Row = (String, Metrics, f64);

/// One evaluated scene.
#[derive(Debug, Clone)]
pub struct SceneResult {
    /// Scene name (`hotel`, `sdd`, ...).
    pub scene: String,
    /// Its metrics.
    pub metrics: Metrics,
    /// Forecast time per window (ms).
    pub ms_per_window: f64,
    /// Community recovery (simulated data only).
    pub community: Option<CommunityScores>,
}

/// A full report: what was evaluated, on which scenes.
#[derive(Debug, Clone)]
pub struct Report {
    /// Forecaster label.
    pub method: String,
    /// Unit suffix (`m` or `px`).
    pub unit: String,
    /// K.
    pub k: usize,
    /// Scenes in order.
    pub scenes: Vec<SceneResult>,
    /// Baselines scored on the same windows, printed beside this report (`sgm-eval --compare`;
    /// empty for a baseline's own report).
    pub baselines: Vec<Report>,
}

impl Report {
    /// The unweighted mean over scenes, when there are several.
    pub fn average(&self) -> Option<(Metrics, f64)> {
        if self.scenes.len() < 2 {
            return None;
        }
        let m: Vec<Metrics> = self.scenes.iter().map(|s| s.metrics).collect();
        let ms =
            self.scenes.iter().map(|s| s.ms_per_window).sum::<f64>() / self.scenes.len() as f64;
        Metrics::average(&m).map(|avg| (avg, ms))
    }

    fn rows(&self) -> Vec<Row> {
        let mut rows: Vec<_> = self
            .scenes
            .iter()
            .map(|s| (s.scene.clone(), s.metrics, s.ms_per_window))
            .collect();
        if let Some((m, ms)) = self.average() {
            rows.push(("average".into(), m, ms));
        }
        rows
    }

    fn header(&self) -> Vec<String> {
        let k = self.k;
        let u = &self.unit;
        vec![
            "scene".into(),
            format!("minADE_{k} ({u})"),
            format!("minFDE_{k} ({u})"),
            format!("ADE ({u})"),
            format!("FDE ({u})"),
            format!("medoid ADE ({u})"),
            format!("medoid FDE ({u})"),
            format!("joint minADE_{k}"),
            format!("joint minFDE_{k}"),
            "Col-I %".into(),
            "Col-II %".into(),
            "truth col %".into(),
            "windows".into(),
            "agents".into(),
            "ms/window".into(),
            "SGM paper".into(),
            "MART paper".into(),
        ]
    }

    fn cells(&self) -> Vec<Vec<String>> {
        let published = |p: &Published, scene: &str| {
            p.get(scene)
                .map(|(a, f)| format!("{a:.2}/{f:.2}"))
                .unwrap_or_else(|| "-".into())
        };
        self.rows()
            .into_iter()
            .map(|(scene, m, ms)| {
                let mut row = vec![scene.clone()];
                row.extend(fixed3([
                    m.min_ade,
                    m.min_fde,
                    m.ade,
                    m.fde,
                    m.medoid_ade,
                    m.medoid_fde,
                    m.joint_min_ade,
                    m.joint_min_fde,
                ]));
                row.extend([
                    percent(m.collisions, |c| c.col_i),
                    percent(m.collisions, |c| c.col_ii),
                    percent(m.collisions, |c| c.truth),
                    m.windows.to_string(),
                    m.agents.to_string(),
                    format!("{ms:.2}"),
                    published(&PAPER_SGM, &scene),
                    published(&PAPER_MART, &scene),
                ]);
                row
            })
            .collect()
    }

    fn community_header() -> Vec<String> {
        [
            "scene",
            "windows",
            "agents",
            "true groups",
            "SGM ARI",
            "SGM NMI",
            "SGM communities",
            "dist+heading ARI",
            "dist+heading NMI",
        ]
        .map(String::from)
        .to_vec()
    }

    fn community_cells(&self) -> Vec<Vec<String>> {
        let opt = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.3}"));
        self.scenes
            .iter()
            .filter_map(|s| s.community.map(|c| (s, c)))
            .map(|(s, c)| {
                vec![
                    s.scene.clone(),
                    c.windows.to_string(),
                    c.agents.to_string(),
                    format!("{:.2}", c.true_groups),
                    opt(c.model.map(|m| m.ari)),
                    opt(c.model.map(|m| m.nmi)),
                    c.model_groups.map_or("-".into(), |g| format!("{g:.2}")),
                    format!("{:.3}", c.baseline.ari),
                    format!("{:.3}", c.baseline.nmi),
                ]
            })
            .collect()
    }

    fn comparison_header(&self) -> Vec<String> {
        let u = &self.unit;
        vec![
            "scene".into(),
            "method".into(),
            "K".into(),
            format!("minADE_K ({u})"),
            format!("minFDE_K ({u})"),
            format!("ADE ({u})"),
            format!("FDE ({u})"),
            "Col-I %".into(),
            "Col-II %".into(),
        ]
    }

    /// Per scene (and the average), this report's row and then each baseline's, on the same
    /// windows; empty without baselines.
    fn comparison_cells(&self) -> Vec<Vec<String>> {
        if self.baselines.is_empty() {
            return Vec::new();
        }
        let methods: Vec<(&Report, Vec<Row>)> = std::iter::once(self)
            .chain(&self.baselines)
            .map(|r| (r, r.rows()))
            .collect();
        let mut cells = Vec::new();
        for (scene, _, _) in &methods[0].1 {
            for (report, rows) in &methods {
                if let Some((_, m, _)) = rows.iter().find(|(s, _, _)| s == scene) {
                    let mut row = vec![scene.clone(), report.method.clone(), report.k.to_string()];
                    row.extend(fixed3([m.min_ade, m.min_fde, m.ade, m.fde]));
                    row.push(percent(m.collisions, |c| c.col_i));
                    row.push(percent(m.collisions, |c| c.col_ii));
                    cells.push(row);
                }
            }
        }
        cells
    }

    /// An aligned plain-text table, the baselines beside it and the community-recovery table
    /// where there are some.
    pub fn text(&self) -> String {
        let mut out = format!("{} (K = {}, {})\n", self.method, self.k, self.unit);
        out += &text_table(&self.header(), &self.cells());
        let comparison = self.comparison_cells();
        if !comparison.is_empty() {
            out +=
                "\nbeside the baselines, on the same windows (ADE/FDE: the most probable mode)\n";
            out += &text_table(&self.comparison_header(), &comparison);
        }
        let community = self.community_cells();
        if !community.is_empty() {
            out += "\ncommunity recovery vs true groups (argmax S; mean over windows)\n";
            out += &text_table(&Self::community_header(), &community);
        }
        out
    }

    /// A markdown table, the baselines beside it and the community-recovery table where there
    /// are some.
    pub fn markdown(&self) -> String {
        let mut out = markdown_table(&self.header(), &self.cells());
        let comparison = self.comparison_cells();
        if !comparison.is_empty() {
            out.push('\n');
            out += &markdown_table(&self.comparison_header(), &comparison);
        }
        let community = self.community_cells();
        if !community.is_empty() {
            out.push('\n');
            out += &markdown_table(&Self::community_header(), &community);
        }
        out
    }

    /// `{"method":..,"unit":..,"k":..,"scenes":{"hotel":{..}},"average":{..},"baselines":[..]}`,
    /// each baseline a report of the same shape (with no baselines of its own).
    pub fn json(&self) -> Value {
        let entry = |m: &Metrics, ms: f64| {
            json!({
                "min_ade": m.min_ade, "min_fde": m.min_fde, "ade": m.ade, "fde": m.fde,
                "medoid_ade": m.medoid_ade, "medoid_fde": m.medoid_fde,
                "joint_min_ade": m.joint_min_ade, "joint_min_fde": m.joint_min_fde,
                "collisions": m.collisions,
                "windows": m.windows, "agents": m.agents, "ms_per_window": ms,
            })
        };
        let mut scenes = Map::new();
        for s in &self.scenes {
            let mut e = entry(&s.metrics, s.ms_per_window);
            if let Some(c) = &s.community {
                e["community"] = json!(c);
            }
            scenes.insert(s.scene.clone(), e);
        }
        let average = match self.average() {
            Some((m, ms)) => entry(&m, ms),
            None => self
                .scenes
                .first()
                .map(|s| entry(&s.metrics, s.ms_per_window))
                .unwrap_or(Value::Null),
        };
        let baselines: Vec<Value> = self.baselines.iter().map(Report::json).collect();
        json!({
            "method": self.method, "unit": self.unit, "k": self.k,
            "scenes": scenes, "average": average, "baselines": baselines,
        })
    }
}

/// Each value with three decimals.
fn fixed3<const N: usize>(values: [f64; N]) -> [String; N] {
    values.map(|v| format!("{v:.3}"))
}

/// A collision rate as a percentage with one decimal, `-` where there is none.
fn percent(c: Option<CollisionRates>, rate: fn(&CollisionRates) -> f64) -> String {
    c.map_or("-".into(), |c| format!("{:.1}", 100.0 * rate(&c)))
}

/// [`markdown_table`] or [`text_table`] of the same cells.
pub fn table(header: &[String], cells: &[Vec<String>], markdown: bool) -> String {
    if markdown {
        markdown_table(header, cells)
    } else {
        text_table(header, cells)
    }
}

/// Columns padded to their widest cell; the first left-aligned, the rest right-aligned.
pub fn text_table(header: &[String], cells: &[Vec<String>]) -> String {
    let widths: Vec<usize> = (0..header.len())
        .map(|c| {
            cells
                .iter()
                .map(|r| r[c].len())
                .chain([header[c].len()])
                .max()
                .unwrap_or(0)
        })
        .collect();
    let line = |row: &[String]| {
        row.iter()
            .zip(&widths)
            .enumerate()
            .map(|(c, (v, w))| {
                if c == 0 {
                    format!("{v:<w$}")
                } else {
                    format!("{v:>w$}")
                }
            })
            .collect::<Vec<_>>()
            .join("  ")
    };
    let mut out = line(header);
    out.push('\n');
    for row in cells {
        out += &line(row);
        out.push('\n');
    }
    out
}

/// A markdown table.
pub fn markdown_table(header: &[String], cells: &[Vec<String>]) -> String {
    let mut out = format!(
        "| {} |\n|{}|\n",
        header.join(" | "),
        vec!["---"; header.len()].join("|")
    );
    for row in cells {
        out += &format!("| {} |\n", row.join(" | "));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report() -> Report {
        let m = |v: f64| Metrics {
            min_fde: 2.0 * v,
            ..Metrics::filled(v, 3, 7)
        };
        Report {
            method: "CVM".into(),
            unit: "m".into(),
            k: 20,
            baselines: Vec::new(),
            scenes: vec![
                SceneResult {
                    scene: "eth".into(),
                    metrics: m(1.0),
                    ms_per_window: 1.0,
                    community: None,
                },
                SceneResult {
                    scene: "hotel".into(),
                    metrics: m(3.0),
                    ms_per_window: 3.0,
                    community: Some(CommunityScores {
                        windows: 3,
                        agents: 40,
                        model: Some(crate::community::Recovery {
                            ari: 0.5,
                            nmi: 0.75,
                        }),
                        baseline: crate::community::Recovery {
                            ari: 0.25,
                            nmi: 0.5,
                        },
                        true_groups: 9.0,
                        model_groups: Some(4.0),
                    }),
                },
            ],
        }
    }

    #[test]
    fn json_has_the_documented_shape() {
        let v = report().json();
        assert_eq!(v["scenes"]["hotel"]["min_ade"], 3.0);
        assert_eq!(v["scenes"]["eth"]["agents"], 7);
        assert_eq!(v["average"]["min_fde"], 4.0);
        assert_eq!(v["average"]["windows"], 6);
        assert_eq!(v["scenes"]["hotel"]["community"]["model"]["nmi"], 0.75);
        assert_eq!(v["scenes"]["hotel"]["community"]["baseline"]["ari"], 0.25);
        assert!(v["scenes"]["eth"].get("community").is_none());
    }

    #[test]
    fn collision_rates_are_percentages_in_the_tables_and_fractions_in_json() {
        let mut r = report();
        let rates = |col_i: f64| CollisionRates {
            col_i,
            col_i_groupmates: None,
            col_ii: 0.25,
            truth: 0.0,
            agents: 8,
        };
        r.scenes[0].metrics.collisions = Some(rates(0.125));
        r.scenes[1].metrics.collisions = Some(rates(0.375));
        let mut cvm = report();
        cvm.method = "base".into();
        r.baselines.push(cvm);
        let md = r.markdown();
        // Col-I, Col-II and the truth's rate after the joint columns; the average of 12.5 % and
        // 37.5 % is 25.0 %.
        assert!(md.contains("| Col-I % | Col-II % | truth col % |"), "{md}");
        assert!(
            md.contains("| 3.000 | 3.000 | 37.5 | 25.0 | 0.0 | 3 | 7 |"),
            "{md}"
        );
        assert!(md.contains("| 25.0 | 25.0 | 0.0 | 6 | 14 |"), "{md}");
        // The baseline has none: a dash, in its row beside the model's too.
        assert!(md.contains("| eth | CVM | 20 | 1.000 | 2.000 | 1.000 | 1.000 | 12.5 | 25.0 |"));
        assert!(md.contains("| eth | base | 20 | 1.000 | 2.000 | 1.000 | 1.000 | - | - |"));
        let v = r.json();
        assert_eq!(v["scenes"]["eth"]["collisions"]["col_i"], 0.125);
        assert_eq!(v["average"]["collisions"]["col_i"], 0.25);
        assert_eq!(v["average"]["collisions"]["agents"], 16);
        assert_eq!(
            v["baselines"][0]["scenes"]["eth"]["collisions"],
            Value::Null
        );
    }

    #[test]
    fn baselines_sit_beside_the_model_per_scene_and_in_the_average() {
        let mut r = report();
        let mut cvm = report();
        cvm.method = "base".into();
        cvm.k = 1;
        for s in &mut cvm.scenes {
            s.metrics.min_ade *= 2.0;
        }
        r.baselines.push(cvm);
        let md = r.markdown();
        // Model row, then the baseline's, scene by scene and for the average.
        let eth = md.find("| eth | CVM | 20 | 1.000 | 2.000 |").expect(&md);
        let eth_base = md.find("| eth | base | 1 | 2.000 | 2.000 |").expect(&md);
        let avg_base = md
            .find("| average | base | 1 | 4.000 | 4.000 |")
            .expect(&md);
        assert!(eth < eth_base && eth_base < avg_base, "{md}");
        assert!(r.text().contains("beside the baselines"));
        let v = r.json();
        assert_eq!(v["baselines"][0]["method"], "base");
        assert_eq!(v["baselines"][0]["scenes"]["hotel"]["min_ade"], 6.0);
        assert_eq!(v["baselines"][0]["baselines"], json!([]));
        // No baselines: no comparison table.
        assert!(!report().markdown().contains("| method |"));
    }

    #[test]
    fn tables_carry_published_rows() {
        let md = report().markdown();
        assert!(md.contains("| eth | 1.000 | 2.000 |"), "{md}");
        assert!(md.contains("0.37/0.52") && md.contains("0.35/0.47"), "{md}");
        assert!(report().text().contains("average"));
        // Only the scene with true groups gets a community row.
        assert!(
            md.contains("| hotel | 3 | 40 | 9.00 | 0.500 | 0.750 | 4.00 | 0.250 | 0.500 |"),
            "{md}"
        );
        assert!(!md.contains("| eth | 3 | 7 |"), "{md}");
        assert!(report().text().contains("community recovery"));
    }
}
