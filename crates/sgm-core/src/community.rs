//! How well a partition of a window's agents recovers the true groups: the adjusted Rand index
//! (Hubert & Arabie 1985) and normalised mutual information (arithmetic-mean normalisation, as
//! scikit-learn's default), plus a simple baseline partition by distance and heading.
//!
//! ```text
//! ARI = (Σ_ij C(n_ij, 2) − E) / (½ (Σ_i C(a_i, 2) + Σ_j C(b_j, 2)) − E),
//!       E = Σ_i C(a_i, 2) · Σ_j C(b_j, 2) / C(n, 2)
//! NMI = I(A; B) / ((H(A) + H(B)) / 2)
//! ```
//!
//! n_ij is the contingency table of the two labelings, a_i and b_j its row and column sums.
//! Both are 1 for identical partitions (up to renaming) and about 0 for unrelated ones. Edge
//! cases follow scikit-learn: two labelings that are both one cluster, or both all singletons,
//! score 1.
//!
//! [`CommunitySums`] scores every window whose pedestrians carry true group ids (the simulated
//! crowd; ETH/UCY and SDD have none): the model's partition is the argmax of its assignment
//! matrix S per agent (Eq. 12), the baseline's is [`distance_heading_groups`] with
//! [`GroupingBaseline`]'s thresholds. The robot is left out (it belongs to no group). Scores are
//! means over windows.

use std::collections::BTreeMap;

use serde::Serialize;
use sgm_data::Window;

/// Contingency table of two labelings: cell counts n_ij and the row and column sums. Ordered
/// maps, so ARI and NMI sum their terms in the same order in every process and come out the
/// same to the last bit (a hashed map's order changes from run to run).
struct Contingency {
    cells: BTreeMap<(i64, i64), f64>,
    rows: BTreeMap<i64, f64>,
    cols: BTreeMap<i64, f64>,
}

fn contingency(a: &[i64], b: &[i64]) -> Contingency {
    assert_eq!(a.len(), b.len(), "two labelings of the same agents");
    let mut t = Contingency {
        cells: BTreeMap::new(),
        rows: BTreeMap::new(),
        cols: BTreeMap::new(),
    };
    for (&x, &y) in a.iter().zip(b) {
        *t.cells.entry((x, y)).or_default() += 1.0;
        *t.rows.entry(x).or_default() += 1.0;
        *t.cols.entry(y).or_default() += 1.0;
    }
    t
}

fn pairs(n: f64) -> f64 {
    n * (n - 1.0) / 2.0
}

/// Adjusted Rand index of two labelings of the same agents.
pub fn adjusted_rand_index(a: &[i64], b: &[i64]) -> f64 {
    let n = a.len() as f64;
    let t = contingency(a, b);
    let sum_cells: f64 = t.cells.values().map(|&c| pairs(c)).sum();
    let sum_rows: f64 = t.rows.values().map(|&c| pairs(c)).sum();
    let sum_cols: f64 = t.cols.values().map(|&c| pairs(c)).sum();
    let total = pairs(n);
    if total == 0.0 {
        return 1.0;
    }
    let expected = sum_rows * sum_cols / total;
    let max = 0.5 * (sum_rows + sum_cols);
    if (max - expected).abs() < 1e-12 {
        // Both one cluster, or both all singletons: identical structure.
        return 1.0;
    }
    (sum_cells - expected) / (max - expected)
}

fn entropy(counts: &[f64], n: f64) -> f64 {
    counts
        .iter()
        .filter(|&&c| c > 0.0)
        .map(|&c| -(c / n) * (c / n).ln())
        .sum()
}

/// Normalised mutual information (arithmetic mean of the two entropies).
pub fn normalized_mutual_information(a: &[i64], b: &[i64]) -> f64 {
    let n = a.len() as f64;
    if n == 0.0 {
        return 1.0;
    }
    let t = contingency(a, b);
    let (ha, hb) = (
        entropy(&t.rows.values().copied().collect::<Vec<_>>(), n),
        entropy(&t.cols.values().copied().collect::<Vec<_>>(), n),
    );
    if ha == 0.0 && hb == 0.0 {
        return 1.0;
    }
    let mi: f64 = t
        .cells
        .iter()
        .map(|(&(x, y), &c)| (c / n) * ((c * n) / (t.rows[&x] * t.cols[&y])).ln())
        .sum();
    let denom = 0.5 * (ha + hb);
    (mi / denom).clamp(0.0, 1.0)
}

/// Baseline grouping of a window's agents at its last observed step: agents closer than
/// `max_distance` (m) whose velocities differ in heading by less than `max_heading_deg` and in
/// speed by less than `max_speed_diff` (m/s) are linked, and groups are the connected
/// components. Returns one label per agent (the index of its component's first agent).
pub fn distance_heading_groups(
    window: &Window,
    max_distance: f32,
    max_heading_deg: f32,
    max_speed_diff: f32,
) -> Vec<i64> {
    let n = window.num_agents();
    let t = window.t_obs - 1;
    let pos: Vec<[f32; 2]> = (0..n).map(|i| window.pos(i, t)).collect();
    let vel: Vec<[f32; 2]> = (0..n)
        .map(|i| {
            let (a, b) = (window.pos(i, t.saturating_sub(1)), window.pos(i, t));
            [(b[0] - a[0]) / window.dt, (b[1] - a[1]) / window.dt]
        })
        .collect();
    let cos_max = max_heading_deg.to_radians().cos();
    let mut parent: Vec<usize> = (0..n).collect();
    fn find(p: &mut [usize], i: usize) -> usize {
        let mut r = i;
        while p[r] != r {
            r = p[r];
        }
        let mut k = i;
        while p[k] != r {
            let next = p[k];
            p[k] = r;
            k = next;
        }
        r
    }
    for i in 0..n {
        for j in i + 1..n {
            let d = ((pos[i][0] - pos[j][0]).powi(2) + (pos[i][1] - pos[j][1]).powi(2)).sqrt();
            let (si, sj) = (
                (vel[i][0].powi(2) + vel[i][1].powi(2)).sqrt(),
                (vel[j][0].powi(2) + vel[j][1].powi(2)).sqrt(),
            );
            let aligned = if si < 0.1 && sj < 0.1 {
                true // both standing: heading is meaningless
            } else if si < 0.1 || sj < 0.1 {
                false
            } else {
                (vel[i][0] * vel[j][0] + vel[i][1] * vel[j][1]) / (si * sj) >= cos_max
            };
            if d <= max_distance && aligned && (si - sj).abs() <= max_speed_diff {
                let (ri, rj) = (find(&mut parent, i), find(&mut parent, j));
                parent[ri.max(rj)] = ri.min(rj);
            }
        }
    }
    (0..n).map(|i| find(&mut parent, i) as i64).collect()
}

/// Thresholds of the distance-and-heading baseline. The defaults are the best of a grid
/// (distance 1-3 m, heading 20-45°, speed 0.3-1 m/s) by mean ARI on the simulated validation
/// split (0.744; 2 m / 30° / 0.5 m/s gave 0.70), so the baseline is a tuned one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroupingBaseline {
    /// Link agents closer than this (m).
    pub max_distance: f32,
    /// ... whose headings differ by less than this (degrees) ...
    pub max_heading_deg: f32,
    /// ... and whose speeds differ by less than this (m/s).
    pub max_speed_diff: f32,
}

impl Default for GroupingBaseline {
    fn default() -> Self {
        Self {
            max_distance: 1.5,
            max_heading_deg: 20.0,
            max_speed_diff: 1.0,
        }
    }
}

impl GroupingBaseline {
    /// One label per agent of `window`.
    pub fn labels(&self, window: &Window) -> Vec<i64> {
        distance_heading_groups(
            window,
            self.max_distance,
            self.max_heading_deg,
            self.max_speed_diff,
        )
    }
}

/// The scored agents of a window (pedestrians with a true group id) and their group ids, or
/// `None` when fewer than two have one.
pub fn true_groups(window: &Window) -> Option<(Vec<usize>, Vec<i64>)> {
    let (idx, groups): (Vec<usize>, Vec<i64>) = window
        .agents
        .iter()
        .enumerate()
        .filter(|(_, a)| !a.is_robot)
        .filter_map(|(i, a)| a.group.map(|g| (i, g)))
        .unzip();
    (idx.len() >= 2).then_some((idx, groups))
}

/// `labels` (one per agent of a window) restricted to its scored agents `idx` (the first
/// half of [`true_groups`]), in the same order as their true group ids.
pub fn on_scored(idx: &[usize], labels: &[i64]) -> Vec<i64> {
    idx.iter().map(|&i| labels[i]).collect()
}

/// Hard communities: the argmax of each agent's row of S ([`crate::metrics::argmax`]: the
/// first on ties, NaN last).
pub fn argmax_labels(assignments: &[Vec<f32>]) -> Vec<i64> {
    assignments
        .iter()
        .map(|row| crate::metrics::argmax(row) as i64)
        .collect()
}

/// Mean ARI and NMI of one partition method.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Recovery {
    /// Adjusted Rand index.
    pub ari: f64,
    /// Normalised mutual information.
    pub nmi: f64,
}

impl Recovery {
    /// ARI and NMI of the partition `found` against `truth` (the same agents, in order).
    pub fn between(truth: &[i64], found: &[i64]) -> Self {
        Recovery {
            ari: adjusted_rand_index(truth, found),
            nmi: normalized_mutual_information(truth, found),
        }
    }
}

impl std::ops::AddAssign for Recovery {
    fn add_assign(&mut self, other: Self) {
        self.ari += other.ari;
        self.nmi += other.nmi;
    }
}

/// Community recovery on one split.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CommunityScores {
    /// Windows scored.
    pub windows: usize,
    /// Agents scored (pedestrians with a group id, summed over windows).
    pub agents: usize,
    /// The model's argmax S (absent when it has no community module, or for baselines).
    pub model: Option<Recovery>,
    /// The distance-and-heading baseline.
    pub baseline: Recovery,
    /// Mean number of true groups (singletons included) per window.
    pub true_groups: f64,
    /// Mean number of distinct argmax communities per window (model), when scored.
    pub model_groups: Option<f64>,
}

/// Accumulates [`CommunityScores`] window by window.
#[derive(Debug, Clone, Default)]
pub struct CommunitySums {
    baseline: GroupingBaseline,
    windows: usize,
    agents: usize,
    model_windows: usize,
    model: Recovery,
    base: Recovery,
    true_groups: f64,
    model_groups: f64,
}

fn distinct(labels: &[i64]) -> usize {
    labels
        .iter()
        .collect::<std::collections::BTreeSet<_>>()
        .len()
}

impl CommunitySums {
    /// Sums that score the baseline with `baseline`'s thresholds.
    pub fn new(baseline: GroupingBaseline) -> Self {
        Self {
            baseline,
            ..Self::default()
        }
    }

    /// Scores one window; `assignments` is the forecaster's S for its agents, if any. Windows
    /// without true groups are not counted.
    pub fn add(&mut self, window: &Window, assignments: Option<&[Vec<f32>]>) {
        let Some((idx, truth)) = true_groups(window) else {
            return;
        };
        self.windows += 1;
        self.agents += idx.len();
        self.true_groups += distinct(&truth) as f64;
        let base = on_scored(&idx, &self.baseline.labels(window));
        self.base += Recovery::between(&truth, &base);
        if let Some(s) = assignments {
            let model = on_scored(&idx, &argmax_labels(s));
            self.model_windows += 1;
            self.model += Recovery::between(&truth, &model);
            self.model_groups += distinct(&model) as f64;
        }
    }

    /// The means, or `None` when no window had true groups.
    pub fn finish(&self) -> Option<CommunityScores> {
        if self.windows == 0 {
            return None;
        }
        let mean = |r: Recovery, n: usize| Recovery {
            ari: r.ari / n as f64,
            nmi: r.nmi / n as f64,
        };
        let scored = self.model_windows == self.windows;
        Some(CommunityScores {
            windows: self.windows,
            agents: self.agents,
            model: scored.then(|| mean(self.model, self.windows)),
            baseline: mean(self.base, self.windows),
            true_groups: self.true_groups / self.windows as f64,
            model_groups: scored.then(|| self.model_groups / self.windows as f64),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sgm_data::AgentInfo;

    #[test]
    fn ari_and_nmi_are_one_for_a_renamed_partition_and_match_hand_values() {
        let truth = [0, 0, 1, 1, 2, 2];
        let renamed = [5, 5, 3, 3, 9, 9];
        assert!((adjusted_rand_index(&truth, &renamed) - 1.0).abs() < 1e-12);
        assert!((normalized_mutual_information(&truth, &renamed) - 1.0).abs() < 1e-12);
        // Contingency [[2,0],[1,1],[0,2]] for a = [0,0,1,1,2,2], b = [0,0,0,1,1,1]:
        // Σ C(n_ij,2) = 1 + 1 = 2; rows 3·C(2,2) = 3; cols 2·C(3,2) = 6; C(6,2) = 15;
        // E = 3·6/15 = 1.2; max = 4.5; ARI = 0.8 / 3.3.
        let b = [0, 0, 0, 1, 1, 1];
        assert!((adjusted_rand_index(&truth, &b) - 0.8 / 3.3).abs() < 1e-12);
        // I = (2/6)ln(2·6/(2·3))·2 + (1/6)ln(6/(2·3))·2 = (2/3) ln 2; H(A) = ln 3, H(B) = ln 2.
        let want = (2.0 / 3.0) * 2f64.ln() / (0.5 * (3f64.ln() + 2f64.ln()));
        assert!((normalized_mutual_information(&truth, &b) - want).abs() < 1e-12);
    }

    #[test]
    fn unrelated_partitions_score_near_zero_and_edge_cases_follow_sklearn() {
        // A split orthogonal to the truth: NMI = 0, and ARI below chance. Every cell of the
        // contingency is 1, so Σ C(n_ij,2) = 0; rows and columns 2·C(2,2) = 2 each; C(4,2) = 6;
        // E = 2·2/6 = 2/3; max = 2; ARI = (0 − 2/3) / (2 − 2/3) = −0.5 (sklearn's value).
        let a = [0, 0, 1, 1];
        let b = [0, 1, 0, 1];
        assert!((adjusted_rand_index(&a, &b) + 0.5).abs() < 1e-12);
        assert!(normalized_mutual_information(&a, &b).abs() < 1e-12);
        assert_eq!(adjusted_rand_index(&[1, 1, 1], &[4, 4, 4]), 1.0);
        assert_eq!(adjusted_rand_index(&[1, 2, 3], &[4, 5, 6]), 1.0);
        assert_eq!(normalized_mutual_information(&[1, 1], &[2, 2]), 1.0);
        assert_eq!(adjusted_rand_index(&[7], &[3]), 1.0);
    }

    #[test]
    fn the_baseline_links_close_agents_walking_alike() {
        // Agents 0 and 1 walk side by side along +x; 2 walks the other way next to them; 3 walks
        // along +x but 6 m away.
        let starts = [[0.0, 0.0], [0.0, 0.7], [1.0, 1.4], [0.0, 6.0]];
        let vels = [[1.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [1.0, 0.0]];
        let (t_obs, t_pred, dt) = (3, 1, 0.5f32);
        let mut positions = Vec::new();
        for (s, v) in starts.iter().zip(&vels) {
            for t in 0..t_obs + t_pred {
                positions.push([s[0] + v[0] * dt * t as f32, s[1] + v[1] * dt * t as f32]);
            }
        }
        let agents = (0..4).map(AgentInfo::pedestrian).collect();
        let w = Window::synthetic("toy", t_obs, t_pred, dt, agents, positions);
        let g = distance_heading_groups(&w, 2.0, 30.0, 0.5);
        assert_eq!(g, vec![0, 0, 2, 3]);
    }

    fn grouped_window() -> Window {
        // Same layout as above; truth: {0, 1} walk together, 2 and 3 alone; 4 is the robot.
        let starts = [[0.0, 0.0], [0.0, 0.7], [1.0, 1.4], [0.0, 6.0], [3.0, 3.0]];
        let vels = [[1.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [1.0, 0.0], [0.0, 1.0]];
        let (t_obs, t_pred, dt) = (3, 1, 0.5f32);
        let mut positions = Vec::new();
        for (s, v) in starts.iter().zip(&vels) {
            for t in 0..t_obs + t_pred {
                positions.push([s[0] + v[0] * dt * t as f32, s[1] + v[1] * dt * t as f32]);
            }
        }
        let groups = [Some(10), Some(10), Some(11), Some(12), None];
        let agents = groups
            .iter()
            .enumerate()
            .map(|(i, &g)| AgentInfo {
                group: g,
                is_robot: i == 4,
                ..AgentInfo::pedestrian(i as i64)
            })
            .collect();
        Window::synthetic("toy", t_obs, t_pred, dt, agents, positions)
    }

    #[test]
    fn sums_score_argmax_s_and_the_baseline_on_pedestrians_only() {
        let w = grouped_window();
        let (idx, truth) = true_groups(&w).unwrap();
        assert_eq!(idx, vec![0, 1, 2, 3]);
        assert_eq!(truth, vec![10, 10, 11, 12]);
        // S whose argmax is the truth (the robot's row says "community 0", and is ignored).
        let right = vec![
            vec![0.9, 0.1, 0.0],
            vec![0.6, 0.3, 0.1],
            vec![0.2, 0.7, 0.1],
            vec![0.1, 0.2, 0.7],
            vec![0.9, 0.1, 0.0],
        ];
        // S that puts everyone in one community.
        let lumped = vec![vec![1.0, 0.0, 0.0]; 5];
        let mut sums = CommunitySums::default();
        sums.add(&w, Some(&right));
        sums.add(&w, Some(&lumped));
        let r = sums.finish().unwrap();
        assert_eq!((r.windows, r.agents), (2, 8));
        assert_eq!(r.true_groups, 3.0);
        assert_eq!(r.model_groups, Some(2.0));
        // ARI: 1 for the right S, 0 for one community (its Σ C(a_i, 2) equals E): mean 0.5.
        let m = r.model.unwrap();
        assert!((m.ari - 0.5).abs() < 1e-12, "{m:?}");
        assert!((m.nmi - 0.5).abs() < 1e-12, "{m:?}");
        // The baseline recovers this toy crowd exactly.
        assert!((r.baseline.ari - 1.0).abs() < 1e-12, "{r:?}");
        // A forecaster without S: the model column is absent, the baseline still scored.
        let mut none = CommunitySums::default();
        none.add(&w, None);
        let r = none.finish().unwrap();
        assert!(r.model.is_none() && r.model_groups.is_none());
        // Windows without groups are not counted.
        let mut plain = w.clone();
        plain.agents.iter_mut().for_each(|a| a.group = None);
        let mut sums = CommunitySums::default();
        sums.add(&plain, Some(&right));
        assert!(sums.finish().is_none());
    }
}
