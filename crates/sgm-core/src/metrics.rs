//! Trajectory metrics as pure functions on plain arrays (design §10).
//!
//! Per agent, with K predicted trajectories of T' points and the ground truth:
//!
//! ```text
//! ADE_k = (1/T') Σ_t |ŷ_t^k − y_t|,   FDE_k = |ŷ_T'^k − y_T'|
//! minADE_K = min_k ADE_k,  minFDE_K = min_k FDE_k   (minimised independently)
//! ADE / FDE = ADE_k̂ / FDE_k̂ with k̂ the most probable mode
//! medoid ADE / FDE: the same for k̃ = argmin_k Σ_j π_j · ADE(ŷ^k, ŷ^j), the mode with the least
//!   expected ADE under the model's own mixture (its minimum-Bayes-risk point forecast)
//! joint: one k per window, k_J = argmin_k mean_i ADE_{i,k} (FDE likewise), scored per agent
//! ```
//!
//! Collision rates (Col-I, Col-II and the truth's own) are [`crate::collision`]'s.
//!
//! Split means are over agent-windows; the ETH/UCY "Average" is the unweighted mean of the five
//! scenes. Everything here is in the dataset's native unit (meters or pixels).

use serde::{Deserialize, Serialize};

use crate::collision::{CollisionCounts, CollisionRates};

/// ADE and FDE of one predicted trajectory against the ground truth.
///
/// Both slices have T' points; an empty prediction is a programming error.
pub fn ade_fde(pred: &[[f32; 2]], truth: &[[f32; 2]]) -> (f32, f32) {
    assert_eq!(
        pred.len(),
        truth.len(),
        "prediction and ground truth lengths differ"
    );
    assert!(!pred.is_empty(), "empty trajectory");
    let dist = |a: [f32; 2], b: [f32; 2]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
    let sum: f32 = pred.iter().zip(truth).map(|(&a, &b)| dist(a, b)).sum();
    let last = pred.len() - 1;
    (sum / pred.len() as f32, dist(pred[last], truth[last]))
}

/// Index of the largest value, the first on ties. NaN sorts last: a NaN is never chosen over a
/// number, and a slice of NaN only (or an empty one) gives 0.
pub fn argmax(values: &[f32]) -> usize {
    best_by(values, |v, best| v > best)
}

/// Index of the smallest value, the first on ties. NaN sorts last, as in [`argmax`].
pub fn argmin(values: &[f32]) -> usize {
    best_by(values, |v, best| v < best)
}

/// The first index whose value beats every earlier one under `beats`, a NaN beaten by any
/// number and beating none.
fn best_by(values: &[f32], beats: impl Fn(f32, f32) -> bool) -> usize {
    let mut best = 0;
    for (k, &v) in values.iter().enumerate() {
        let current = values[best];
        if !v.is_nan() && (current.is_nan() || beats(v, current)) {
            best = k;
        }
    }
    best
}

/// The K modes' errors of one agent.
#[derive(Debug, Clone, PartialEq)]
pub struct AgentErrors {
    /// ADE of each mode.
    pub ade: Vec<f32>,
    /// FDE of each mode.
    pub fde: Vec<f32>,
    /// Probability of each mode.
    pub prob: Vec<f32>,
    /// The π-weighted medoid of the modes ([`medoid_mode`]).
    pub medoid: usize,
}

/// Each mode's expected ADE to the others under the probabilities,
/// `risk_k = Σ_j π_j · ADE(modes[k], modes[j])`, plus `w · ADE(modes[k], path)` where `prior`
/// is `Some((path, w))`: a point forecast's risk under the mixture (and a prior path of weight
/// `w`), which [`medoid_mode`] and [`crate::top_mode`] minimise.
pub fn mode_risks(
    modes: &[Vec<[f32; 2]>],
    prob: &[f32],
    prior: Option<(&[[f32; 2]], f32)>,
) -> Vec<f32> {
    modes
        .iter()
        .map(|a| {
            let mixture: f32 = modes
                .iter()
                .zip(prob)
                .map(|(b, &p)| p * ade_fde(a, b).0)
                .sum();
            mixture + prior.map_or(0.0, |(path, w)| w * ade_fde(a, path).0)
        })
        .collect()
}

/// The mode with the least expected ADE to the others under the probabilities,
/// `argmin_k Σ_j π_j · ADE(modes[k], modes[j])` (first on ties): the point forecast that
/// minimises the expected ADE if the mixture were the truth. Where one mode holds most of the
/// probability it is that mode; where the probability is spread over a fan of modes it is the
/// one in the middle of the fan rather than the one edge mode that is a little more likely.
pub fn medoid_mode(modes: &[Vec<[f32; 2]>], prob: &[f32]) -> usize {
    argmin(&mode_risks(modes, prob, None))
}

impl AgentErrors {
    /// Errors of every mode: `modes[k]` is mode k's T' points.
    pub fn new(modes: &[Vec<[f32; 2]>], prob: &[f32], truth: &[[f32; 2]]) -> Self {
        assert_eq!(modes.len(), prob.len(), "one probability per mode");
        let (ade, fde) = modes.iter().map(|m| ade_fde(m, truth)).unzip();
        Self {
            ade,
            fde,
            prob: prob.to_vec(),
            medoid: medoid_mode(modes, prob),
        }
    }

    /// minADE_K.
    pub fn min_ade(&self) -> f32 {
        self.ade.iter().copied().fold(f32::INFINITY, f32::min)
    }

    /// minFDE_K.
    pub fn min_fde(&self) -> f32 {
        self.fde.iter().copied().fold(f32::INFINITY, f32::min)
    }

    /// The most probable mode.
    pub fn top_mode(&self) -> usize {
        argmax(&self.prob)
    }
}

/// The joint (scene-level) variant for one window: the mode minimising the agents' mean ADE,
/// and the one minimising their mean FDE; returns the per-agent errors under those modes,
/// summed over agents: `(Σ_i ADE_{i,k_ADE}, Σ_i FDE_{i,k_FDE})`.
pub fn joint_sums(agents: &[AgentErrors]) -> (f32, f32) {
    let Some(first) = agents.first() else {
        return (0.0, 0.0);
    };
    let k = first.ade.len();
    let total = |f: &dyn Fn(&AgentErrors) -> &Vec<f32>| -> Vec<f32> {
        (0..k)
            .map(|m| agents.iter().map(|a| f(a)[m]).sum())
            .collect()
    };
    let ade = total(&|a| &a.ade);
    let fde = total(&|a| &a.fde);
    (ade[argmin(&ade)], fde[argmin(&fde)])
}

/// Running sums over a split.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MetricSums {
    min_ade: f64,
    min_fde: f64,
    ade: f64,
    fde: f64,
    medoid_ade: f64,
    medoid_fde: f64,
    joint_ade: f64,
    joint_fde: f64,
    agents: usize,
    windows: usize,
    collisions: CollisionCounts,
}

impl MetricSums {
    /// Adds one window's agents.
    pub fn add_window(&mut self, agents: &[AgentErrors]) {
        for a in agents {
            let top = a.top_mode();
            self.min_ade += a.min_ade() as f64;
            self.min_fde += a.min_fde() as f64;
            self.ade += a.ade[top] as f64;
            self.fde += a.fde[top] as f64;
            self.medoid_ade += a.ade[a.medoid] as f64;
            self.medoid_fde += a.fde[a.medoid] as f64;
        }
        let (ja, jf) = joint_sums(agents);
        self.joint_ade += ja as f64;
        self.joint_fde += jf as f64;
        self.agents += agents.len();
        self.windows += 1;
    }

    /// Adds one window's collision counts ([`CollisionCounts::of_window`]).
    pub fn add_collisions(&mut self, counts: CollisionCounts) {
        self.collisions.add(counts);
    }

    /// The means; an error when no agent was scored (a split with no windows, or windows with
    /// no agents), rather than a table of zeros.
    pub fn finish(&self) -> anyhow::Result<Metrics> {
        anyhow::ensure!(
            self.agents > 0,
            "no agent-windows to score ({} windows)",
            self.windows
        );
        let n = self.agents as f64;
        Ok(Metrics {
            min_ade: self.min_ade / n,
            min_fde: self.min_fde / n,
            ade: self.ade / n,
            fde: self.fde / n,
            medoid_ade: self.medoid_ade / n,
            medoid_fde: self.medoid_fde / n,
            joint_min_ade: self.joint_ade / n,
            joint_min_fde: self.joint_fde / n,
            windows: self.windows,
            agents: self.agents,
            collisions: self.collisions.rates(),
        })
    }
}

/// Split-level metrics, in the dataset's unit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// minADE_K.
    pub min_ade: f64,
    /// minFDE_K.
    pub min_fde: f64,
    /// ADE of the most probable mode.
    pub ade: f64,
    /// FDE of the most probable mode.
    pub fde: f64,
    /// ADE of the π-weighted medoid mode (absent in files written before it existed: 0).
    #[serde(default)]
    pub medoid_ade: f64,
    /// FDE of the π-weighted medoid mode.
    #[serde(default)]
    pub medoid_fde: f64,
    /// Joint minADE_K (one mode per window).
    pub joint_min_ade: f64,
    /// Joint minFDE_K.
    pub joint_min_fde: f64,
    /// Windows scored.
    pub windows: usize,
    /// Agent-windows scored.
    pub agents: usize,
    /// Collision rates; `None` where no window had two agents, and in files written before
    /// they existed.
    #[serde(default)]
    pub collisions: Option<CollisionRates>,
}

impl Metrics {
    /// The unweighted mean of several splits (the ETH/UCY "Average"); counts are summed.
    /// `None` for no splits.
    pub fn average(all: &[Metrics]) -> Option<Metrics> {
        if all.is_empty() {
            return None;
        }
        let n = all.len() as f64;
        let mean = |f: fn(&Metrics) -> f64| all.iter().map(f).sum::<f64>() / n;
        Some(Metrics {
            min_ade: mean(|m| m.min_ade),
            min_fde: mean(|m| m.min_fde),
            ade: mean(|m| m.ade),
            fde: mean(|m| m.fde),
            medoid_ade: mean(|m| m.medoid_ade),
            medoid_fde: mean(|m| m.medoid_fde),
            joint_min_ade: mean(|m| m.joint_min_ade),
            joint_min_fde: mean(|m| m.joint_min_fde),
            windows: all.iter().map(|m| m.windows).sum(),
            agents: all.iter().map(|m| m.agents).sum(),
            collisions: CollisionRates::average(
                &all.iter().map(|m| m.collisions).collect::<Vec<_>>(),
            ),
        })
    }
}

#[cfg(test)]
impl Metrics {
    /// Every error `v`, over `windows` windows and `agents` agents (for tests).
    pub(crate) fn filled(v: f64, windows: usize, agents: usize) -> Self {
        Self {
            min_ade: v,
            min_fde: v,
            ade: v,
            fde: v,
            medoid_ade: v,
            medoid_fde: v,
            joint_min_ade: v,
            joint_min_fde: v,
            windows,
            agents,
            collisions: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(dy: f32) -> Vec<[f32; 2]> {
        vec![[1.0, dy], [2.0, dy], [3.0, dy]]
    }

    #[test]
    fn ade_and_fde_by_hand() {
        let truth = line(0.0);
        let pred = vec![[1.0, 0.0], [2.0, 3.0], [7.0, 3.0]];
        // errors 0, 3, 5 → ADE 8/3, FDE 5
        let (ade, fde) = ade_fde(&pred, &truth);
        assert!((ade - 8.0 / 3.0).abs() < 1e-6);
        assert!((fde - 5.0).abs() < 1e-6);
    }

    #[test]
    fn best_of_k_minimises_ade_and_fde_independently() {
        let truth = line(0.0);
        // Mode 0: off by 1 everywhere (ADE 1, FDE 1). Mode 1: exact but the last point off by 2
        // (ADE 2/3, FDE 2). minADE picks mode 1, minFDE picks mode 0.
        let modes = vec![line(1.0), vec![[1.0, 0.0], [2.0, 0.0], [3.0, 2.0]]];
        let a = AgentErrors::new(&modes, &[0.9, 0.1], &truth);
        assert!((a.min_ade() - 2.0 / 3.0).abs() < 1e-6);
        assert!((a.min_fde() - 1.0).abs() < 1e-6);
        assert_eq!(a.top_mode(), 0);
        let mut sums = MetricSums::default();
        sums.add_window(&[a]);
        let m = sums.finish().expect("agents");
        assert!((m.ade - 1.0).abs() < 1e-6 && (m.fde - 1.0).abs() < 1e-6);
    }

    #[test]
    fn the_medoid_is_the_middle_of_a_fan_where_the_arg_max_is_an_edge() {
        // Three parallel modes 1 apart; the edges hold 0.34 each, the middle 0.32. Arg-max:
        // the left edge (first of the tie). Expected ADE to the mixture: middle 0.34 + 0.34 =
        // 0.68, each edge 0.32·1 + 0.34·2 = 1.00 → the middle.
        let truth = line(0.0);
        let modes = vec![line(-1.0), line(0.0), line(1.0)];
        let prob = [0.34, 0.32, 0.34];
        assert_eq!(medoid_mode(&modes, &prob), 1);
        let a = AgentErrors::new(&modes, &prob, &truth);
        assert_eq!((a.top_mode(), a.medoid), (0, 1));
        let mut sums = MetricSums::default();
        sums.add_window(&[a]);
        let m = sums.finish().expect("agents");
        assert!((m.ade - 1.0).abs() < 1e-6 && m.medoid_ade.abs() < 1e-6);
        // One dominant mode is its own medoid, however far the others are.
        let modes = vec![line(0.0), line(5.0), line(-5.0)];
        assert_eq!(medoid_mode(&modes, &[0.8, 0.1, 0.1]), 0);
        assert_eq!(medoid_mode(&modes, &[0.1, 0.8, 0.1]), 1);
    }

    #[test]
    fn joint_variant_uses_one_mode_per_window() {
        let truth = line(0.0);
        // Agent A is perfect in mode 0 (error 0) and off by 4 in mode 1; agent B is off by 1
        // in mode 0 and perfect in mode 1. Independent: 0 + 0. Joint: mode 0 (sum 1) → mean 0.5.
        let a = AgentErrors::new(&[line(0.0), line(4.0)], &[0.5, 0.5], &truth);
        let b = AgentErrors::new(&[line(1.0), line(0.0)], &[0.5, 0.5], &truth);
        let mut sums = MetricSums::default();
        sums.add_window(&[a, b]);
        let m = sums.finish().expect("agents");
        assert!(m.min_ade.abs() < 1e-6);
        assert!((m.joint_min_ade - 0.5).abs() < 1e-6);
        assert!((m.joint_min_fde - 0.5).abs() < 1e-6);
        assert_eq!((m.windows, m.agents), (1, 2));
    }

    #[test]
    fn average_is_unweighted() {
        let m = |v: f64, agents: usize| Metrics::filled(v, 1, agents);
        let avg = Metrics::average(&[m(1.0, 10), m(3.0, 1000)]).expect("two");
        assert_eq!(avg.min_ade, 2.0);
        assert_eq!(avg.agents, 1010);
        assert_eq!(Metrics::average(&[]), None);
    }

    #[test]
    fn nan_sorts_last_in_argmax_and_argmin() {
        let nan = f32::NAN;
        // A NaN in the first place no longer wins (it did: `v > NaN` is false for every v).
        assert_eq!(argmax(&[nan, 0.2, 0.7, 0.1]), 2);
        assert_eq!(argmin(&[nan, 0.2, 0.7, 0.1]), 3);
        // Nor anywhere else; ties keep the first.
        assert_eq!(argmax(&[0.5, nan, 0.5]), 0);
        assert_eq!(argmin(&[0.5, nan, 0.5, nan]), 0);
        // Infinities are numbers.
        assert_eq!(argmax(&[nan, f32::NEG_INFINITY]), 1);
        assert_eq!(argmin(&[nan, f32::INFINITY]), 1);
        // Nothing but NaN, or nothing: 0.
        assert_eq!((argmax(&[nan, nan]), argmin(&[nan, nan])), (0, 0));
        assert_eq!((argmax(&[]), argmin(&[])), (0, 0));
    }

    #[test]
    fn a_split_with_no_agents_is_an_error_not_a_row_of_zeros() {
        let empty = MetricSums::default();
        let err = empty.finish().expect_err("no agents");
        assert!(err.to_string().contains("no agent-windows"), "{err}");
        let mut windows_without_agents = MetricSums::default();
        windows_without_agents.add_window(&[]);
        let err = windows_without_agents.finish().expect_err("no agents");
        assert!(err.to_string().contains("(1 windows)"), "{err}");
    }
}
