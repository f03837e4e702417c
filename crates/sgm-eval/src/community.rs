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

use std::collections::HashMap;

use sgm_data::Window;

/// Contingency table of two labelings: cell counts n_ij and the row and column sums.
struct Contingency {
    cells: HashMap<(i64, i64), f64>,
    rows: HashMap<i64, f64>,
    cols: HashMap<i64, f64>,
}

fn contingency(a: &[i64], b: &[i64]) -> Contingency {
    assert_eq!(a.len(), b.len(), "two labelings of the same agents");
    let mut t = Contingency {
        cells: HashMap::new(),
        rows: HashMap::new(),
        cols: HashMap::new(),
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

#[cfg(test)]
mod tests {
    use super::*;
    use sgm_data::{AgentInfo, CoordScale, Unit};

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
        // A split orthogonal to the truth: ARI ≤ 0, NMI = 0.
        let a = [0, 0, 1, 1];
        let b = [0, 1, 0, 1];
        assert!(adjusted_rand_index(&a, &b) <= 0.0);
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
        let w = Window {
            scene: "toy".into(),
            source: "toy".into(),
            frames: (0..4).collect(),
            t_obs,
            t_pred,
            dt,
            unit: Unit::Meters,
            coord_scale: CoordScale::IDENTITY,
            agents: (0..4).map(AgentInfo::pedestrian).collect(),
            positions,
        };
        let g = distance_heading_groups(&w, 2.0, 30.0, 0.5);
        assert_eq!(g, vec![0, 0, 2, 3]);
    }
}
