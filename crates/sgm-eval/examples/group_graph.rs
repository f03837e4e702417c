//! Diagnostic: what the group-affinity graph allows. For each window of a simulated
//! split it builds the affinity graph on the host, then scores against the true groups:
//! modularity Q of the true partition, a greedy modularity optimum (Louvain's first level),
//! thresholded connected components, and the distance-and-heading baseline.
//!
//! These bound what a clustering objective on that graph can reach, independent of training:
//! the finding that the modularity optimum of the unfloored graph merges groups comes from here
//! (docs/results/communities.md).
//!
//! `cargo run --release -p sgm-eval --features experiments --example group_graph -- <data-dir> [train|val|test]`
//! (the data directory holds `sim/` from `sgm-sim generate`; default `datasets`).

use std::path::PathBuf;

use burn::prelude::*;
use sgm_core::community::{
    GroupingBaseline, adjusted_rand_index, normalized_mutual_information, on_scored, true_groups,
};
use sgm_data::SceneBatch;
use sgm_data::dataset::DatasetConfig;
use sgm_data::split::Split;
use sgm_data::window::Window;
use sgm_model::GroupAffinityConfig;
use sgm_model::graph::velocities;

/// Resolutions γ of Q_γ = (1/2m) Σ_ij [A_ij − γ d_i d_j / 2m] δ(c_i, c_j) tried without a floor.
const GAMMAS: [f64; 2] = [0.5, 2.0];
/// Edge thresholds of the connected-components partition.
const THRESHOLDS: [f32; 3] = [0.2, 0.3, 0.4];
/// The model's default number of community slots C.
const SLOTS: usize = 8;
/// DP-means settings (smoothing steps, radius r in m, velocity weight w_v in s) on the floored
/// graph (θ = 0.2): the first is soft k-means' default (`sgm_model::clustering`), chosen on the
/// val split among the rest.
const DP: [(usize, f32, f32); 8] = [
    (2, 1.5, 2.0),
    (2, 1.0, 2.0),
    (2, 1.25, 2.0),
    (2, 1.5, 1.0),
    (2, 1.5, 3.0),
    (0, 1.5, 2.0),
    (1, 1.5, 2.0),
    (4, 1.5, 2.0),
];
/// Affinity floors θ tried.
const FLOORS: [f32; 5] = [0.0, 0.1, 0.15, 0.2, 0.3];

/// The model's group-affinity graph of one window with no floor (`[N][N]`, m and m/s: the
/// simulator's coordinates are metres).
fn affinity(w: &Window, device: &Device) -> anyhow::Result<Vec<Vec<f32>>> {
    let batch = SceneBatch::from_windows(std::slice::from_ref(w), device)?;
    let positions = batch.observed();
    let vel = velocities(positions.clone(), batch.dt.clone());
    let a = GroupAffinityConfig::new().with_floor(0.0).init().forward(
        positions,
        vel,
        batch.mask.clone(),
    );
    let n = w.num_agents();
    let flat = a
        .into_data()
        .try_to_vec::<f32>()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    Ok(flat.chunks(n).map(<[f32]>::to_vec).collect())
}

/// Modularity Q (γ = 1) of a partition of a weighted graph.
fn modularity(a: &[Vec<f32>], labels: &[i64]) -> f64 {
    modularity_at(a, labels, 1.0)
}

/// Q_γ, the modularity at resolution γ.
fn modularity_at(a: &[Vec<f32>], labels: &[i64], gamma: f64) -> f64 {
    let n = a.len();
    let deg: Vec<f64> = a
        .iter()
        .map(|r| r.iter().map(|&x| x as f64).sum())
        .collect();
    let m2: f64 = deg.iter().sum();
    if m2 <= 0.0 {
        return 0.0;
    }
    let mut q = 0.0;
    for i in 0..n {
        for j in 0..n {
            if labels[i] == labels[j] {
                q += a[i][j] as f64 - gamma * deg[i] * deg[j] / m2;
            }
        }
    }
    q / m2
}

/// Louvain's first level: local moves from singletons until no move raises Q.
fn greedy_modularity(a: &[Vec<f32>], gamma: f64) -> Vec<i64> {
    let n = a.len();
    let mut labels: Vec<i64> = (0..n as i64).collect();
    let mut best = modularity_at(a, &labels, gamma);
    loop {
        let mut moved = false;
        for i in 0..n {
            let keep = labels[i];
            let mut choice = keep;
            let mut cands: Vec<i64> = labels.clone();
            cands.push(n as i64 + i as i64);
            cands.sort();
            cands.dedup();
            for &c in &cands {
                labels[i] = c;
                let q = modularity_at(a, &labels, gamma);
                if q > best + 1e-9 {
                    best = q;
                    choice = c;
                    moved = true;
                }
            }
            labels[i] = choice;
        }
        if !moved {
            return labels;
        }
    }
}

/// Connected components of the graph of edges ≥ `threshold`.
fn components(a: &[Vec<f32>], threshold: f32) -> Vec<i64> {
    let n = a.len();
    let mut label = vec![-1i64; n];
    for s in 0..n {
        if label[s] >= 0 {
            continue;
        }
        let mut stack = vec![s];
        label[s] = s as i64;
        while let Some(i) = stack.pop() {
            for j in 0..n {
                if label[j] < 0 && a[i][j] >= threshold {
                    label[j] = s as i64;
                    stack.push(j);
                }
            }
        }
    }
    label
}

/// Number of distinct labels.
fn distinct(l: &[i64]) -> usize {
    l.iter().collect::<std::collections::BTreeSet<_>>().len()
}

/// One partition method's sums over windows.
#[derive(Default)]
struct Row {
    name: String,
    ari: f64,
    nmi: f64,
    communities: f64,
    over_slots: usize,
}

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let dir = PathBuf::from(args.next().unwrap_or_else(|| "datasets".into()));
    let split = match args.next().as_deref() {
        None | Some("test") => Split::Test,
        Some("val") => Split::Val,
        Some("train") => Split::Train,
        Some(other) => anyhow::bail!("split: expected train, val or test, found {other:?}"),
    };
    #[allow(deprecated)] // the CI backend (ndarray), as the rest of sgm-eval
    let device = Device::ndarray();
    let cfg: DatasetConfig = toml::from_str("dataset = \"sim\"")?;
    let data = cfg.load(&dir, split)?;
    let baseline = GroupingBaseline::default();
    let mut rows: Vec<Row> = std::iter::once("true groups".to_string())
        .chain(std::iter::once("distance-heading".to_string()))
        .chain(THRESHOLDS.iter().map(|t| format!("components, A >= {t}")))
        .chain(FLOORS.iter().map(|f| format!("greedy Q, floor {f}")))
        .chain(
            GAMMAS
                .iter()
                .map(|g| format!("greedy Q_gamma={g}, floor 0")),
        )
        .chain(
            DP.iter()
                .map(|(st, r, w)| format!("dp-means, {st} steps, r {r}, v x {w}")),
        )
        .map(|name| Row {
            name,
            ..Row::default()
        })
        .collect();
    let (mut windows, mut agents) = (0usize, 0usize);
    let mut q_true = vec![0.0; FLOORS.len()];
    let mut q_greedy = vec![0.0; FLOORS.len()];
    for w in &data.windows {
        let Some((idx, truth)) = true_groups(w) else {
            continue;
        };
        windows += 1;
        agents += idx.len();
        let a = affinity(w, &device)?;
        // The graph over the scored agents (the robot dropped).
        let sub: Vec<Vec<f32>> = idx
            .iter()
            .map(|&i| idx.iter().map(|&j| a[i][j]).collect())
            .collect();
        let base_all = baseline.labels(w);
        let mut parts = vec![truth.clone(), on_scored(&idx, &base_all)];
        parts.extend(THRESHOLDS.iter().map(|&th| components(&sub, th)));
        // The graph with each floor, A = max(0, a − θ).
        let floored: Vec<Vec<Vec<f32>>> = FLOORS
            .iter()
            .map(|&floor| {
                sub.iter()
                    .map(|r| r.iter().map(|&x| (x - floor).max(0.0)).collect())
                    .collect()
            })
            .collect();
        for (k, graph) in floored.iter().enumerate() {
            let greedy = greedy_modularity(graph, 1.0);
            q_true[k] += modularity(graph, &truth);
            q_greedy[k] += modularity(graph, &greedy);
            parts.push(greedy);
        }
        parts.extend(GAMMAS.iter().map(|&g| greedy_modularity(&sub, g)));
        // DP-means runs on the graph at the model's floor, θ = 0.2.
        let floored = &floored[FLOORS
            .iter()
            .position(|&f| f == 0.2)
            .expect("0.2 is a floor")];
        let steps = w.seq_len();
        for &(st, r, vw) in &DP {
            let feats: Vec<Vec<f32>> = idx
                .iter()
                .map(|&i| {
                    let (p0, p1) = (
                        w.positions[i * steps + w.t_obs - 2],
                        w.positions[i * steps + w.t_obs - 1],
                    );
                    let v = [(p1[0] - p0[0]) / w.dt * vw, (p1[1] - p0[1]) / w.dt * vw];
                    vec![p1[0], p1[1], v[0], v[1]]
                })
                .collect();
            parts.push(dp_means(floored, &feats, st, r, 5));
        }
        for (row, p) in rows.iter_mut().zip(&parts) {
            row.ari += adjusted_rand_index(&truth, p);
            row.nmi += normalized_mutual_information(&truth, p);
            row.communities += distinct(p) as f64;
            row.over_slots += usize::from(distinct(p) > SLOTS);
        }
    }
    anyhow::ensure!(windows > 0, "no window of {} has true groups", data.name);
    let nw = windows as f64;
    println!(
        "{}: {windows} windows with true groups, {:.1} scored agents per window",
        data.name,
        agents as f64 / nw
    );
    for (k, floor) in FLOORS.iter().enumerate() {
        println!(
            "floor {floor}: modularity Q of the true groups {:.3}, of the greedy optimum {:.3}",
            q_true[k] / nw,
            q_greedy[k] / nw
        );
    }
    println!(
        "\n| partition | ARI | NMI | communities per window | windows with > {SLOTS} |\n|---|---|---|---|---|"
    );
    for r in &rows {
        println!(
            "| {} | {:.3} | {:.3} | {:.2} | {:.0} % |",
            r.name,
            r.ari / nw,
            r.nmi / nw,
            r.communities / nw,
            100.0 * r.over_slots as f64 / nw
        );
    }
    Ok(())
}

/// The hard version of soft k-means' seeds and updates: `steps` smoothing steps of
/// (D + I)⁻¹(A + I) on `feats`, a seed at the highest degree, then farthest points while at
/// least `r` from every seed (at most [`SLOTS`]), `iters` rounds of nearest-centre labels and
/// centre means.
fn dp_means(a: &[Vec<f32>], feats: &[Vec<f32>], steps: usize, r: f32, iters: usize) -> Vec<i64> {
    let n = a.len();
    let mut h: Vec<Vec<f32>> = feats.to_vec();
    for _ in 0..steps {
        let deg: Vec<f32> = a.iter().map(|r| r.iter().sum::<f32>() + 1.0).collect();
        let mut next = vec![vec![0.0; h[0].len()]; n];
        for i in 0..n {
            for j in 0..n {
                let w = if i == j { 1.0 } else { a[i][j] } / (deg[i] * deg[j]).sqrt();
                for (k, v) in next[i].iter_mut().enumerate() {
                    *v += w * h[j][k];
                }
            }
        }
        // Row-normalise back to a weighted mean so the scale stays metres.
        for i in 0..n {
            let s: f32 = (0..n)
                .map(|j| if i == j { 1.0 } else { a[i][j] } / (deg[i] * deg[j]).sqrt())
                .sum();
            next[i].iter_mut().for_each(|v| *v /= s);
        }
        h = next;
    }
    let d2 = |x: &[f32], y: &[f32]| x.iter().zip(y).map(|(a, b)| (a - b).powi(2)).sum::<f32>();
    // Seed: the node of largest degree, then farthest points while farther than r.
    let deg: Vec<f32> = a.iter().map(|r| r.iter().sum()).collect();
    let first = (0..n).max_by(|&i, &j| deg[i].total_cmp(&deg[j])).unwrap();
    let mut centres = vec![h[first].clone()];
    while centres.len() < SLOTS {
        let (far, dist) = (0..n)
            .map(|i| {
                (
                    i,
                    centres
                        .iter()
                        .map(|c| d2(&h[i], c))
                        .fold(f32::MAX, f32::min),
                )
            })
            .max_by(|x, y| x.1.total_cmp(&y.1))
            .unwrap();
        if dist < r * r {
            break;
        }
        centres.push(h[far].clone());
    }
    let mut labels = vec![0i64; n];
    for _ in 0..iters.max(1) {
        for i in 0..n {
            labels[i] = (0..centres.len())
                .min_by(|&x, &y| d2(&h[i], &centres[x]).total_cmp(&d2(&h[i], &centres[y])))
                .unwrap() as i64;
        }
        for (c, centre) in centres.iter_mut().enumerate() {
            let members: Vec<usize> = (0..n).filter(|&i| labels[i] == c as i64).collect();
            if members.is_empty() {
                continue;
            }
            for (k, v) in centre.iter_mut().enumerate() {
                *v = members.iter().map(|&i| h[i][k]).sum::<f32>() / members.len() as f32;
            }
        }
    }
    labels
}
