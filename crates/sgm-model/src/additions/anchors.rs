//! Mode anchors: K data-fitted offsets from constant velocity, in each agent's own frame
//! (design §13, "Decoder"; in the spirit of MultiPath's anchors and MTR's intention points).
//!
//! ```text
//! r_i = local_i(Y_i) − CV_i                        [T'·2] per real training agent
//!       local_i: agent i's heading frame (crate::frame), CV_i = t·R_i(p_i^T − p_i^{T−1})
//! kept: max_k |r_i,k| / (k·dt) ≤ v_max             (anchor_max_speed, 3 m/s; 0: keep all)
//! anchors a_k, k = 1..K = k-means(kept r) (k-means++ seeding, Lloyd iterations, seeded)
//! weights w_k = |cluster k| / Σ|cluster|           (the decoder's initial mode probabilities)
//! ```
//!
//! So that at initialisation the decoder's K modes CV + a_k, weighted by w_k, are a data-fitted
//! sampled constant-velocity model, which training refines.
//!
//! The speed bound leaves tracking glitches out of the fit: an agent whose future leaves its
//! constant-velocity line faster than `v_max` on average up to some step (a id switch or a
//! coordinate jump, not a walk). k-means++ seeds favour such far points and an emptied cluster
//! is reseeded at the farthest one, so without the bound 6 of SDD's 20 anchors sat 17-108 m
//! from constant velocity after 4.8 s on the 0.7 % of its training agents that break 3 m/s. No
//! ETH/UCY or simulated training agent breaks it, so their anchors are the same with or
//! without it. The fit runs on host vectors; the
//! residuals come from the same frame code the model predicts in.
//!
//! Dimension legend: B scenes, N agents, T = T_obs + T' steps, K modes.

use burn::prelude::*;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

use crate::frame::AgentFrames;

/// Fitted anchors: `offsets` `[K, T', 2]` (row-major, model units) and cluster `weights` `[K]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Anchors {
    /// Modes K.
    pub modes: usize,
    /// Predicted steps T'.
    pub t_pred: usize,
    /// a_k, `K · T' · 2` values.
    pub offsets: Vec<f32>,
    /// w_k, summing to 1.
    pub weights: Vec<f32>,
}

impl Anchors {
    /// K zero anchors with equal weights: every mode starts as constant velocity.
    pub fn zeros(modes: usize, t_pred: usize) -> Self {
        Self {
            modes,
            t_pred,
            offsets: vec![0.0; modes * t_pred * 2],
            weights: vec![1.0 / modes as f32; modes],
        }
    }
}

/// The constant-velocity future of every agent in its own frame, `[B, N, T', 2]`:
/// `t · R_i (p_i^T − p_i^{T−1})` for t = 1..T'.
///
/// # Shapes
/// - `observed`: `[B, N, T_obs, 2]` → `[B, N, T', 2]`
pub fn local_constant_velocity(
    frames: &AgentFrames,
    observed: Tensor<4>,
    t_pred: usize,
) -> Tensor<4> {
    let [b, n, t, _] = observed.dims();
    let step = if t >= 2 {
        observed.clone().narrow(2, t - 1, 1) - observed.narrow(2, t - 2, 1)
    } else {
        observed.zeros_like()
    }; // [b, n, 1, 2]
    let step = frames.rotate_in(step);
    let times = Tensor::<1, Int>::arange(1..t_pred as i64 + 1, &step.device())
        .float()
        .reshape([1, 1, t_pred, 1]);
    let cv = step * times;
    assert_shape!(cv, [b, n, t_pred, 2]);
    cv
}

/// Residuals `local_i(Y_i) − CV_i` of every real agent, `T' · 2` values each, in batch order,
/// in each agent's heading frame (`heading`, the default decoder) or its axis-aligned frame.
///
/// # Shapes
/// - `positions`: `[B, N, T_obs + T', 2]` (model units), `mask`: `[B, N]`
pub fn future_residuals(
    positions: Tensor<4>,
    mask: Tensor<2, Bool>,
    t_obs: usize,
    min_step: f64,
    heading: bool,
) -> Vec<f32> {
    let [b, n, t, _] = positions.dims();
    let t_pred = t - t_obs;
    let observed = positions.clone().narrow(2, 0, t_obs);
    let mut frames = AgentFrames::new(observed.clone(), min_step);
    if !heading {
        frames = frames.axis_aligned();
    }
    let future = frames.to_local(positions.narrow(2, t_obs, t_pred));
    let residual = future - local_constant_velocity(&frames, observed, t_pred);
    let values: Vec<f32> = residual
        .into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .expect("f32 residuals");
    // As floats: backends store bools differently (wgpu as u32).
    let mask: Vec<bool> = mask
        .float()
        .into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .expect("f32 mask")
        .into_iter()
        .map(|m| m > 0.5)
        .collect();
    let row = t_pred * 2;
    (0..b * n)
        .filter(|&i| mask[i])
        .flat_map(|i| values[i * row..(i + 1) * row].iter().copied())
        .collect()
}

fn dist2(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// k-means of `samples` (rows of `dim` values) into `k` clusters: k-means++ seeding, then
/// `iters` Lloyd iterations; an emptied cluster restarts at the sample farthest from its centre.
/// Returns the centres (`k · dim`) and the share of samples in each. Deterministic in `seed`.
/// With fewer distinct samples than `k`, some centres coincide.
pub fn kmeans(
    samples: &[f32],
    dim: usize,
    k: usize,
    iters: usize,
    seed: u64,
) -> (Vec<f32>, Vec<f32>) {
    assert!(dim > 0 && k > 0, "kmeans: dim and k must be positive");
    let m = samples.len() / dim;
    if m == 0 {
        return (vec![0.0; k * dim], vec![1.0 / k as f32; k]);
    }
    let row = |i: usize| &samples[i * dim..(i + 1) * dim];
    let mut rng = StdRng::seed_from_u64(seed);
    // k-means++: each next centre drawn with probability ∝ squared distance to the nearest.
    let mut centres: Vec<f32> = row(rng.random_range(0..m)).to_vec();
    let mut nearest: Vec<f32> = (0..m).map(|i| dist2(row(i), &centres[..dim])).collect();
    while centres.len() < k * dim {
        let total: f64 = nearest.iter().map(|&d| d as f64).sum();
        let pick = if total <= 0.0 {
            rng.random_range(0..m)
        } else {
            let mut target = rng.random_range(0.0..total);
            let mut pick = m - 1;
            for (i, &d) in nearest.iter().enumerate() {
                target -= d as f64;
                if target <= 0.0 {
                    pick = i;
                    break;
                }
            }
            pick
        };
        let c = row(pick).to_vec();
        for (i, d) in nearest.iter_mut().enumerate() {
            *d = d.min(dist2(row(i), &c));
        }
        centres.extend(c);
    }
    let mut assign = vec![0usize; m];
    for _ in 0..iters {
        let mut changed = false;
        for (i, a) in assign.iter_mut().enumerate() {
            // Each distance once (a comparator over two indices would compute each twice).
            let best = (0..k)
                .map(|c| (c, dist2(row(i), &centres[c * dim..(c + 1) * dim])))
                .min_by(|x, y| x.1.total_cmp(&y.1))
                .map_or(0, |(c, _)| c);
            changed |= best != *a;
            *a = best;
        }
        let mut sums = vec![0.0f64; k * dim];
        let mut counts = vec![0usize; k];
        for (i, &a) in assign.iter().enumerate() {
            counts[a] += 1;
            for (s, v) in sums[a * dim..(a + 1) * dim].iter_mut().zip(row(i)) {
                *s += *v as f64;
            }
        }
        for c in 0..k {
            if counts[c] == 0 {
                // Restart an empty cluster at the sample farthest from its own centre.
                let far = (0..m)
                    .max_by(|&x, &y| {
                        let dx = dist2(row(x), &centres[assign[x] * dim..(assign[x] + 1) * dim]);
                        let dy = dist2(row(y), &centres[assign[y] * dim..(assign[y] + 1) * dim]);
                        dx.total_cmp(&dy)
                    })
                    .unwrap_or(0);
                centres[c * dim..(c + 1) * dim].copy_from_slice(row(far));
                changed = true;
                continue;
            }
            for (dst, s) in centres[c * dim..(c + 1) * dim]
                .iter_mut()
                .zip(&sums[c * dim..(c + 1) * dim])
            {
                *dst = (*s / counts[c] as f64) as f32;
            }
        }
        if !changed {
            break;
        }
    }
    let mut counts = vec![0usize; k];
    for &a in &assign {
        counts[a] += 1;
    }
    let shares = counts.iter().map(|&c| c as f32 / m as f32).collect();
    (centres, shares)
}

/// The residuals (`T' · 2` values per agent, from [`future_residuals`]) of the agents whose
/// distance from their constant-velocity line at every step k = 1..T' is at most
/// `max_speed · k · dt` (model units and seconds), and how many were left out. `max_speed`
/// 0 keeps every agent.
pub fn plausible_residuals(
    residuals: &[f32],
    t_pred: usize,
    dt: f64,
    max_speed: f64,
) -> (Vec<f32>, usize) {
    let dim = t_pred * 2;
    if max_speed <= 0.0 || dim == 0 {
        return (residuals.to_vec(), 0);
    }
    let mut kept = Vec::with_capacity(residuals.len());
    let mut dropped = 0;
    for agent in residuals.chunks_exact(dim) {
        let plausible = agent.chunks_exact(2).enumerate().all(|(k, r)| {
            let bound = max_speed * (k + 1) as f64 * dt;
            f64::from(r[0]).hypot(f64::from(r[1])) <= bound
        });
        if plausible {
            kept.extend_from_slice(agent);
        } else {
            dropped += 1;
        }
    }
    (kept, dropped)
}

/// Fits K anchors to residuals from [`future_residuals`] (`T' · 2` values per agent).
/// At most `max_samples` agents are used, evenly spaced (k-means is O(samples · K) per pass).
pub fn fit_anchors(residuals: &[f32], modes: usize, t_pred: usize, seed: u64) -> Anchors {
    const MAX_SAMPLES: usize = 60_000;
    let dim = t_pred * 2;
    let m = residuals.len() / dim;
    let picked: Vec<f32> = if m > MAX_SAMPLES {
        (0..MAX_SAMPLES)
            .flat_map(|i| {
                let r = i * m / MAX_SAMPLES;
                residuals[r * dim..(r + 1) * dim].iter().copied()
            })
            .collect()
    } else {
        residuals[..m * dim].to_vec()
    };
    let (offsets, shares) = kmeans(&picked, dim, modes, 100, seed);
    // A cluster with no member keeps a small weight, so its log-probability stays finite.
    let floor = 1e-4f32;
    let total: f32 = shares.iter().map(|s| s.max(floor)).sum();
    Anchors {
        modes,
        t_pred,
        offsets,
        weights: shares.iter().map(|s| s.max(floor) / total).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mamba::scan::tests::device;

    #[test]
    fn implausible_residuals_are_left_out_of_the_fit() {
        // T' = 3, dt 0.4, bound 3 m/s: 1.2, 2.4, 3.6 m at steps 1, 2, 3.
        let walk = [0.1f32, 0.0, 0.5, 0.2, 1.0, 0.5]; // a turn
        let edge = [1.19f32, 0.0, 0.0, 2.39, 3.59, 0.0]; // just inside the bound at every step
        let glitch = [0.0f32, 0.0, 0.0, 0.0, 30.0, 40.0]; // 50 m at the end
        let early = [1.3f32, 0.0, 0.0, 0.0, 0.0, 0.0]; // too far at the first step only
        let all: Vec<f32> = [walk, edge, glitch, early].concat();
        let (kept, dropped) = plausible_residuals(&all, 3, 0.4, 3.0);
        assert_eq!(dropped, 2);
        assert_eq!(kept, [walk, edge].concat());
        // 0: every agent.
        assert_eq!(plausible_residuals(&all, 3, 0.4, 0.0), (all.clone(), 0));
        // Outliers pull anchors out without the bound, not with it: 50 agents near zero and
        // one glitch, two anchors.
        let mut many: Vec<f32> = (0..50)
            .flat_map(|i| {
                let e = i as f32 * 0.001;
                [e, 0.0, 2.0 * e, 0.0, 3.0 * e, 0.0]
            })
            .collect();
        many.extend_from_slice(&glitch);
        let far = |a: &Anchors| {
            a.offsets
                .chunks(6)
                .map(|c| c[4].hypot(c[5]))
                .fold(0.0f32, f32::max)
        };
        assert!(far(&fit_anchors(&many, 2, 3, 0)) > 40.0);
        let (kept, _) = plausible_residuals(&many, 3, 0.4, 3.0);
        assert!(far(&fit_anchors(&kept, 2, 3, 0)) < 0.5);
    }

    #[test]
    fn kmeans_finds_separated_clusters_and_their_shares() {
        // 30 points near (0, 0), 10 near (5, 5), 20 near (−4, 2).
        let mut rng = StdRng::seed_from_u64(3);
        let mut samples = Vec::new();
        for (centre, count) in [([0.0f32, 0.0], 30), ([5.0, 5.0], 10), ([-4.0, 2.0], 20)] {
            for _ in 0..count {
                samples.push(centre[0] + rng.random_range(-0.1..0.1));
                samples.push(centre[1] + rng.random_range(-0.1..0.1));
            }
        }
        let (centres, shares) = kmeans(&samples, 2, 3, 50, 1);
        let mut found: Vec<(i32, i32, i32)> = centres
            .chunks(2)
            .zip(&shares)
            .map(|(c, s)| {
                (
                    c[0].round() as i32,
                    c[1].round() as i32,
                    (s * 60.0).round() as i32,
                )
            })
            .collect();
        found.sort();
        assert_eq!(found, vec![(-4, 2, 20), (0, 0, 30), (5, 5, 10)]);
        // Seeded: the same call gives the same answer.
        assert_eq!(kmeans(&samples, 2, 3, 50, 1).0, centres);
    }

    #[test]
    fn kmeans_with_fewer_points_than_clusters_is_finite() {
        let (centres, shares) = kmeans(&[1.0, 2.0], 2, 4, 10, 0);
        assert_eq!(centres.len(), 8);
        assert!(centres.iter().all(|v| v.is_finite()));
        assert!((shares.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        let a = fit_anchors(&[], 3, 2, 0);
        assert_eq!(a.offsets, vec![0.0; 12]);
    }

    #[test]
    fn residuals_of_a_turn_are_in_the_agents_frame() {
        // One agent walks +y at 1 per step, then turns to +x for its future: in its frame
        // (x = +y world), CV is (t, 0) and the future is (1, −t) + ... : residual by hand.
        let obs = [[0.0f32, 0.0], [0.0, 1.0], [0.0, 2.0]];
        let fut = [[1.0f32, 2.0], [2.0, 2.0]];
        let values: Vec<f32> = obs.iter().chain(&fut).flat_map(|p| *p).collect();
        let device = device();
        let positions = Tensor::<4>::from_data(TensorData::new(values, [1, 1, 5, 2]), &device);
        let mask = Tensor::<2, Bool>::from_data(TensorData::new(vec![true], [1, 1]), &device);
        let r = future_residuals(positions.clone(), mask.clone(), 3, 1e-4, true);
        // World (1, 2) − origin (0, 2) = (1, 0) → local (0, −1); CV step 1 → (1, 0): r = (−1, −1).
        // World (2, 2) → local (0, −2); CV (2, 0): r = (−2, −2).
        let want = [-1.0f32, -1.0, -2.0, -2.0];
        for (a, b) in r.iter().zip(want) {
            assert!((a - b).abs() < 1e-5, "{r:?}");
        }
        // Axis-aligned: CV (0, t) in world axes; future − origin = (1, 0), (2, 0).
        let r = future_residuals(positions, mask, 3, 1e-4, false);
        for (a, b) in r.iter().zip([1.0f32, -1.0, 2.0, -2.0]) {
            assert!((a - b).abs() < 1e-5, "{r:?}");
        }
    }
}
