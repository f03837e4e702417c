//! Collision rates of a crowd's forecasts, with TrajNet++'s definitions (Kothari, Kreiss and
//! Alahi, "Human Trajectory Forecasting in Crowds: A Deep Learning Perspective", 2021).
//!
//! ```text
//! collide(a, b) ⇔ ∃ step t → t+1, ∃ f ∈ {0, 1/P, …, 1}:
//!                 |(a_t + f (a_{t+1} − a_t)) − (b_t + f (b_{t+1} − b_t))| ≤ 2 r
//! Col-I   of agent i: collide(ŷ_i, ŷ_j) for some other agent j of the window
//! Col-II  of agent i: collide(ŷ_i, y_j)  for some other agent j
//! truth   of agent i: collide(y_i, y_j)  for some other agent j
//! rate = (agents that collide) / (agents with at least one other agent in their window)
//! Col-I within groups: Col-I counting only the others of agent i's own true group
//! ```
//!
//! ŷ is an agent's most probable mode, y its ground truth, both over the T' predicted steps;
//! r = [`PERSON_RADIUS`] = 0.1 m and P = [`INTER_PARTS`] = 2 (each step is checked at its two
//! ends and its middle), TrajNet++'s values. TrajNet++ scores the one primary agent of each
//! scene; every agent of a window is scored here, so the rate is over agent-windows, like the
//! ADE. The truth's own rate is the floor: people do pass within 20 cm of each other (couples
//! walking hand in hand), so a model's Col-I near the truth's is the aim, not zero.
//!
//! Positions are in meters: the caller passes model coordinates, which every loader's
//! defaults make meters (ETH/UCY and the simulator natively, SDD through each scene's meters
//! per pixel).

use serde::{Deserialize, Serialize};

/// A person's radius, meters: two people collide within twice this.
pub const PERSON_RADIUS: f32 = 0.1;

/// Sub-segments per step: each step t → t+1 is checked at `INTER_PARTS + 1` evenly spaced
/// points, both ends included.
pub const INTER_PARTS: usize = 2;

/// Whether two paths of the same length come within `2 · radius` at one of the `parts + 1`
/// matching points of some step (both ends included). A path of one point has no step and
/// collides with nothing, as in TrajNet++.
///
/// # Panics
/// When the paths' lengths differ or `parts` is 0 (programming errors).
pub fn paths_collide(a: &[[f32; 2]], b: &[[f32; 2]], radius: f32, parts: usize) -> bool {
    assert_eq!(a.len(), b.len(), "two paths over the same steps");
    assert!(parts > 0, "at least one part per step");
    let reach = (2.0 * radius) * (2.0 * radius);
    a.windows(2).zip(b.windows(2)).any(|(sa, sb)| {
        // The gap between the two agents moves linearly along a step.
        let start = [sa[0][0] - sb[0][0], sa[0][1] - sb[0][1]];
        let end = [sa[1][0] - sb[1][0], sa[1][1] - sb[1][1]];
        (0..=parts).any(|j| {
            let f = j as f32 / parts as f32;
            let dx = start[0] + f * (end[0] - start[0]);
            let dy = start[1] + f * (end[1] - start[1]);
            dx * dx + dy * dy <= reach
        })
    })
}

/// One window's collision counts: how many of its agents collide under each definition, out
/// of how many could (every agent when the window has two or more, none otherwise).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CollisionCounts {
    /// Agents with at least one other agent in their window.
    pub agents: usize,
    /// Col-I: most probable mode against the others' most probable modes.
    pub predicted: usize,
    /// Col-I against the members of the agent's own true group only (where the data has
    /// groups: the simulated crowd).
    pub predicted_groupmates: usize,
    /// Whether some agent counted had a true group id.
    pub grouped: bool,
    /// Col-II: most probable mode against the others' ground truth.
    pub against_truth: usize,
    /// Ground truth against ground truth.
    pub truth: usize,
}

impl CollisionCounts {
    /// The counts of one window: `top[i]` is agent i's most probable mode and `truth[i]` its
    /// ground truth, T' points each, meters; `groups[i]` its true group id, where known.
    ///
    /// # Panics
    /// When `top`, `truth` and `groups` name different numbers of agents.
    pub fn of_window<P: AsRef<[[f32; 2]]>>(top: &[P], truth: &[P], groups: &[Option<i64>]) -> Self {
        assert_eq!(top.len(), truth.len(), "one forecast per agent");
        assert_eq!(top.len(), groups.len(), "one group id (or none) per agent");
        let n = top.len();
        if n < 2 {
            return Self::default();
        }
        let pair_collides = |i: usize, j: usize, mine: &[P], theirs: &[P]| {
            paths_collide(
                mine[i].as_ref(),
                theirs[j].as_ref(),
                PERSON_RADIUS,
                INTER_PARTS,
            )
        };
        let anyone = |_: usize, _: usize| true;
        let groupmates = |i: usize, j: usize| groups[i].is_some() && groups[i] == groups[j];
        // Agents whose `mine` path collides with the `theirs` path of another agent `among`.
        let count = |mine: &[P], theirs: &[P], among: &dyn Fn(usize, usize) -> bool| {
            (0..n)
                .filter(|&i| {
                    (0..n).any(|j| j != i && among(i, j) && pair_collides(i, j, mine, theirs))
                })
                .count()
        };
        Self {
            agents: n,
            predicted: count(top, top, &anyone),
            predicted_groupmates: count(top, top, &groupmates),
            grouped: groups.iter().any(Option::is_some),
            against_truth: count(top, truth, &anyone),
            truth: count(truth, truth, &anyone),
        }
    }

    /// Adds another window's counts.
    pub fn add(&mut self, other: CollisionCounts) {
        self.agents += other.agents;
        self.predicted += other.predicted;
        self.predicted_groupmates += other.predicted_groupmates;
        self.grouped |= other.grouped;
        self.against_truth += other.against_truth;
        self.truth += other.truth;
    }

    /// The rates, or `None` when no agent had another agent to collide with.
    pub fn rates(&self) -> Option<CollisionRates> {
        (self.agents > 0).then(|| {
            let n = self.agents as f64;
            CollisionRates {
                col_i: self.predicted as f64 / n,
                col_i_groupmates: self.grouped.then(|| self.predicted_groupmates as f64 / n),
                col_ii: self.against_truth as f64 / n,
                truth: self.truth as f64 / n,
                agents: self.agents,
            }
        })
    }
}

/// Collision rates of a split, fractions of [`CollisionRates::agents`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CollisionRates {
    /// Col-I: most probable mode against the others' most probable modes.
    pub col_i: f64,
    /// The part of Col-I within true groups: agents whose most probable mode collides with a
    /// group-mate's (`None` where the data has no groups, and in files written before it).
    #[serde(default)]
    pub col_i_groupmates: Option<f64>,
    /// Col-II: most probable mode against the others' ground truth.
    pub col_ii: f64,
    /// The ground truth's own rate.
    pub truth: f64,
    /// Agent-windows scored (those with at least one other agent).
    pub agents: usize,
}

impl CollisionRates {
    /// The unweighted mean of several splits' rates (the ETH/UCY "Average"), agents summed;
    /// `None` when any split has none, so an average never silently leaves a scene out.
    pub fn average(all: &[Option<CollisionRates>]) -> Option<CollisionRates> {
        let all: Vec<CollisionRates> = all.iter().copied().collect::<Option<_>>()?;
        if all.is_empty() {
            return None;
        }
        let n = all.len() as f64;
        let mean = |f: fn(&CollisionRates) -> f64| all.iter().map(f).sum::<f64>() / n;
        let groupmates: Option<Vec<f64>> = all.iter().map(|c| c.col_i_groupmates).collect();
        Some(CollisionRates {
            col_i: mean(|c| c.col_i),
            col_i_groupmates: groupmates.map(|g| g.iter().sum::<f64>() / n),
            col_ii: mean(|c| c.col_ii),
            truth: mean(|c| c.truth),
            agents: all.iter().map(|c| c.agents).sum(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A straight walk from `from` by `step` per step, `len` points.
    fn walk(from: [f32; 2], step: [f32; 2], len: usize) -> Vec<[f32; 2]> {
        (0..len)
            .map(|t| [from[0] + t as f32 * step[0], from[1] + t as f32 * step[1]])
            .collect()
    }

    #[test]
    fn head_on_walkers_collide_and_parallel_ones_do_not() {
        // Two walkers 4 m apart on one line, 0.5 m per step towards each other: they meet at
        // x = 2 after four steps.
        let a = walk([0.0, 0.0], [0.5, 0.0], 12);
        let b = walk([4.0, 0.0], [-0.5, 0.0], 12);
        assert!(paths_collide(&a, &b, PERSON_RADIUS, INTER_PARTS));
        // The same walk side by side, 0.5 m apart: never within 0.2 m.
        let c = walk([0.0, 0.5], [0.5, 0.0], 12);
        assert!(!paths_collide(&a, &c, PERSON_RADIUS, INTER_PARTS));
    }

    #[test]
    fn the_threshold_is_twice_the_radius_inclusive() {
        let a = walk([0.0, 0.0], [1.0, 0.0], 3);
        // Side by side `gap` apart: the gap is the same at every checked point.
        let at = |gap: f32| walk([0.0, gap], [1.0, 0.0], 3);
        assert!(paths_collide(&a, &at(0.2), 0.1, 2));
        assert!(!paths_collide(&a, &at(0.2001), 0.1, 2));
        // A larger radius reaches farther.
        assert!(paths_collide(&a, &at(0.21), 0.11, 2));
    }

    #[test]
    fn a_crossing_between_two_steps_is_caught_at_the_middle_of_the_step() {
        // They swap places in one step: 2 m apart at both ends (no collision there), on top of
        // each other half-way.
        let a = vec![[0.0, 0.0], [2.0, 0.0]];
        let b = vec![[2.0, 0.0], [0.0, 0.0]];
        assert!(paths_collide(&a, &b, PERSON_RADIUS, 2));
        // With one part per step only the ends are checked, and the crossing is missed:
        assert!(!paths_collide(&a, &b, PERSON_RADIUS, 1));
    }

    #[test]
    fn crossing_paths_at_different_times_do_not_collide() {
        // a crosses the origin at step 2, b crosses it at step 8.
        let a = walk([-1.0, 0.0], [0.5, 0.0], 12);
        let b = walk([0.0, -4.0], [0.0, 0.5], 12);
        assert!(!paths_collide(&a, &b, PERSON_RADIUS, INTER_PARTS));
        // The same crossing with b at the origin at step 2 too.
        let b_now = walk([0.0, -1.0], [0.0, 0.5], 12);
        assert!(paths_collide(&a, &b_now, PERSON_RADIUS, INTER_PARTS));
    }

    #[test]
    fn a_single_point_has_no_step_to_collide_on() {
        assert!(!paths_collide(&[[0.0, 0.0]], &[[0.0, 0.0]], 0.1, 2));
    }

    #[test]
    fn counts_of_a_hand_made_window() {
        // Three agents walking east. Truth: 0 and 1 side by side 1 m apart, 2 far away.
        // Forecast: 0's top mode drifts into 1's true lane (into 1's forecast too, which stays
        // on its lane); 2 is alone.
        let truth = [
            walk([0.0, 0.0], [0.5, 0.0], 12),
            walk([0.0, 1.0], [0.5, 0.0], 12),
            walk([0.0, 10.0], [0.5, 0.0], 12),
        ];
        let top = [
            walk([0.0, 0.0], [0.5, 0.1], 12),
            walk([0.0, 1.0], [0.5, 0.0], 12),
            walk([0.0, 10.0], [0.5, 0.0], 12),
        ];
        let c = CollisionCounts::of_window(&top, &truth, &[None; 3]);
        // Col-I: 0 hits 1's forecast and 1 is hit by 0's (the relation is symmetric).
        // Col-II: 0's forecast hits 1's truth; 1's forecast (its truth) meets 0's truth only
        // 1 m away; 2 is alone. The truth: no one.
        assert_eq!(
            c,
            CollisionCounts {
                agents: 3,
                predicted: 2,
                predicted_groupmates: 0,
                grouped: false,
                against_truth: 1,
                truth: 0,
            }
        );
        let r = c.rates().expect("agents");
        assert_eq!((r.col_i, r.col_ii, r.truth), (2.0 / 3.0, 1.0 / 3.0, 0.0));
        assert_eq!(r.col_i_groupmates, None, "no groups in the data");
        // With groups: 0 and 1 in one group, their collision is within it; with 0 and 2 in a
        // group instead, it is not.
        let within = CollisionCounts::of_window(&top, &truth, &[Some(7), Some(7), Some(8)]);
        assert_eq!((within.predicted, within.predicted_groupmates), (2, 2));
        let across = CollisionCounts::of_window(&top, &truth, &[Some(7), Some(8), Some(7)]);
        assert_eq!((across.predicted, across.predicted_groupmates), (2, 0));
        assert_eq!(across.rates().expect("agents").col_i_groupmates, Some(0.0));
        // One agent alone cannot collide and is not counted.
        let alone = CollisionCounts::of_window(&top[..1], &truth[..1], &[Some(7)]);
        assert_eq!(alone, CollisionCounts::default());
        assert_eq!(alone.rates(), None);
        let mut sum = c;
        sum.add(alone);
        assert_eq!(sum, c);
    }

    #[test]
    fn the_average_is_unweighted_and_refuses_a_scene_without_rates() {
        let r = |v: f64, agents| CollisionRates {
            col_i: v,
            col_i_groupmates: None,
            col_ii: 2.0 * v,
            truth: 0.0,
            agents,
        };
        let avg = CollisionRates::average(&[Some(r(0.1, 10)), Some(r(0.3, 1000))]).expect("two");
        assert!((avg.col_i - 0.2).abs() < 1e-12 && (avg.col_ii - 0.4).abs() < 1e-12);
        assert_eq!(avg.agents, 1010);
        assert_eq!(CollisionRates::average(&[Some(r(0.1, 10)), None]), None);
        assert_eq!(CollisionRates::average(&[]), None);
    }
}
