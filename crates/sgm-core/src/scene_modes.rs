//! Scene-consistent most probable modes: a decoding rule, not in the paper, that picks each
//! agent's most probable mode so that the scene's most probable modes do not walk through each
//! other.
//!
//! ```text
//! order the agents by their top probability, most confident first
//! for agent i in that order:
//!     candidates = i's modes k with p_ik ≥ min_ratio · max_k p_ik, most probable first
//!     pick the first candidate that collides with no agent picked before it
//!          (collide: paths_collide with radius `radius`, INTER_PARTS, over the T' steps)
//!     none free: the candidate that collides with the fewest, the most probable on ties
//! the picked path and the path at argmax_k p_ik trade places: the pick is i's most probable mode
//! ```
//!
//! The rule reads only the forecasts (never the ground truth), so it is a test-time choice
//! any multi-modal forecaster can make. Each agent keeps its K paths and its probabilities, and
//! two of its paths at most trade places, so minADE_K / minFDE_K do not change; what changes is
//! which path is the most probable (its ADE / FDE, Col-I and Col-II), and the joint rows, which
//! pair mode k of every agent, can move a little. Positions
//! are compared in meters (model coordinates) as [`crate::collision`] does.
//! [`crate::decoding::Decoding`] applies the rule to any forecaster's windows ([`apply`]);
//! `sgm-eval --scene-modes` scores a model (and CVM-S) with it, and `sgm-predict
//! --scene-modes` applies it to each frame of a live stream ([`apply_to_frame`]).
//!
//! Dimension legend: N agents of a window, K modes, T' predicted steps.

use sgm_data::Window;

use crate::collision::{INTER_PARTS, PERSON_RADIUS, paths_collide};
use crate::forecast::WindowForecast;
use crate::metrics::argmax;

/// The rule's parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneModesConfig {
    /// A person's radius, meters: two picks collide within twice this. Default
    /// [`PERSON_RADIUS`] (0.1 m), Col-I's own.
    pub radius: f32,
    /// The least probability a mode may have, as a share of the agent's top one, to be picked
    /// in its place. Default 0.1: an agent's forecast bends to avoid a collision only to a mode
    /// the model itself found at least a tenth as likely.
    pub min_ratio: f32,
}

impl Default for SceneModesConfig {
    fn default() -> Self {
        Self {
            radius: PERSON_RADIUS,
            min_ratio: 0.1,
        }
    }
}

/// The modes the rule picks for one window's agents, in model coordinates: `modes[i][k]` is
/// agent i's mode k (T' points, meters), `probs[i][k]` its probability. Returns `pick[i]`, a
/// mode index per agent.
///
/// # Panics
/// When `modes` and `probs` name different numbers of agents or modes (programming errors).
pub fn pick_modes(
    modes: &[Vec<Vec<[f32; 2]>>],
    probs: &[Vec<f32>],
    cfg: &SceneModesConfig,
) -> Vec<usize> {
    assert_eq!(modes.len(), probs.len(), "one probability row per agent");
    let n = modes.len();
    let top: Vec<usize> = probs.iter().map(|p| argmax(p)).collect();
    if n < 2 {
        return top;
    }
    // Most confident first; the lower index first on ties (a stable sort).
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| probs[b][top[b]].total_cmp(&probs[a][top[a]]));
    let mut pick: Vec<Option<usize>> = vec![None; n];
    for &i in &order {
        assert_eq!(modes[i].len(), probs[i].len(), "one probability per mode");
        let p_max = probs[i][top[i]];
        let mut candidates: Vec<usize> = (0..probs[i].len())
            .filter(|&k| k == top[i] || probs[i][k] >= cfg.min_ratio * p_max)
            .collect();
        candidates.sort_by(|&a, &b| probs[i][b].total_cmp(&probs[i][a]));
        let collisions = |k: usize| {
            pick.iter()
                .enumerate()
                .filter_map(|(j, p)| p.map(|m| (j, m)))
                .filter(|&(j, m)| {
                    paths_collide(&modes[i][k], &modes[j][m], cfg.radius, INTER_PARTS)
                })
                .count()
        };
        // The first free candidate, else the fewest collisions (the most probable on ties).
        let mut best: Option<(usize, usize)> = None;
        for &k in &candidates {
            let c = collisions(k);
            if best.is_none_or(|(_, fewest)| c < fewest) {
                best = Some((k, c));
            }
            if c == 0 {
                break;
            }
        }
        pick[i] = Some(best.map_or(top[i], |(k, _)| k));
    }
    pick.into_iter()
        .zip(top)
        .map(|(p, t)| p.unwrap_or(t))
        .collect()
}

/// Applies the rule to one window's forecast (native units; compared in meters through the
/// window's coordinate scale): each agent's picked path trades places with the path of its top
/// probability, so that it is the most probable mode even where probabilities tie (CVM-S).
pub fn apply(window: &Window, forecast: &mut WindowForecast, cfg: &SceneModesConfig) {
    let meters: Vec<Vec<Vec<[f32; 2]>>> = forecast
        .modes
        .iter()
        .map(|agent| {
            agent
                .iter()
                .map(|mode| {
                    mode.iter()
                        .map(|&p| window.coord_scale.to_model(p))
                        .collect()
                })
                .collect()
        })
        .collect();
    let picks = pick_modes(&meters, &forecast.probs, cfg);
    for ((modes, p), pick) in forecast.modes.iter_mut().zip(&forecast.probs).zip(picks) {
        modes.swap(argmax(p), pick);
    }
}

/// Applies the rule to the live predictor's forecasts of one frame (paths in meters, each
/// person's modes most probable first): each person's picked path trades places with its first
/// mode's path, so the first mode is still the one of the top probability.
pub fn apply_to_frame(people: &mut [sgm_model::predictor::Forecast], cfg: &SceneModesConfig) {
    let meters: Vec<Vec<Vec<[f32; 2]>>> = people
        .iter()
        .map(|p| {
            p.modes
                .iter()
                .map(|m| m.path.iter().map(|&[x, y]| [x as f32, y as f32]).collect())
                .collect()
        })
        .collect();
    let probs: Vec<Vec<f32>> = people
        .iter()
        .map(|p| p.modes.iter().map(|m| m.probability).collect())
        .collect();
    for ((person, p), pick) in people
        .iter_mut()
        .zip(&probs)
        .zip(pick_modes(&meters, &probs, cfg))
    {
        let top = argmax(p);
        if pick != top {
            let path = std::mem::take(&mut person.modes[pick].path);
            person.modes[pick].path = std::mem::replace(&mut person.modes[top].path, path);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A straight path of 4 points from `from`, `step` per point.
    fn line(from: [f32; 2], step: [f32; 2]) -> Vec<[f32; 2]> {
        (0..4)
            .map(|t| [from[0] + step[0] * t as f32, from[1] + step[1] * t as f32])
            .collect()
    }

    #[test]
    fn the_less_confident_agent_steps_to_a_free_mode() {
        // Both agents' top modes meet head on at x = 1.5. Agent 0 is more confident (0.9), so
        // it keeps its mode; agent 1 takes its second mode (0.3), which passes 1 m aside.
        let modes = vec![
            vec![line([0.0, 0.0], [1.0, 0.0]), line([0.0, 0.0], [0.0, 1.0])],
            vec![line([3.0, 0.0], [-1.0, 0.0]), line([3.0, 1.0], [-1.0, 0.0])],
        ];
        let probs = vec![vec![0.9, 0.1], vec![0.7, 0.3]];
        let cfg = SceneModesConfig::default();
        assert_eq!(pick_modes(&modes, &probs, &cfg), vec![0, 1]);
        // Agent 1 more confident: agent 0 steps aside instead.
        let probs = vec![vec![0.6, 0.4], vec![0.95, 0.05]];
        assert_eq!(pick_modes(&modes, &probs, &cfg), vec![1, 0]);
    }

    #[test]
    fn an_unlikely_mode_is_not_picked_and_the_fewest_collisions_win() {
        let modes = vec![
            vec![line([0.0, 0.0], [1.0, 0.0])],
            vec![line([3.0, 0.0], [-1.0, 0.0]), line([3.0, 1.0], [-1.0, 0.0])],
        ];
        // Agent 1's free mode has 0.05 < 0.1 · 0.95: it keeps the colliding top mode.
        let probs = vec![vec![1.0], vec![0.95, 0.05]];
        let cfg = SceneModesConfig::default();
        assert_eq!(pick_modes(&modes, &probs, &cfg), vec![0, 0]);
        // With no floor it takes it.
        let free = SceneModesConfig {
            min_ratio: 0.0,
            ..cfg
        };
        assert_eq!(pick_modes(&modes, &probs, &free), vec![0, 1]);
        // Three agents: agent 2's top mode meets agent 0 at the first point and agent 1 at the
        // second; its other mode meets only agent 0: it takes the fewer collisions.
        let modes = vec![
            vec![line([0.0, 0.0], [1.0, 0.0])],
            vec![line([0.0, 2.0], [1.0, 0.0])],
            vec![
                vec![[0.0, 0.05], [1.0, 2.05], [2.0, 5.0], [3.0, 5.0]],
                vec![[0.0, 0.05], [1.0, -5.0], [2.0, -5.0], [3.0, -5.0]],
            ],
        ];
        let probs = vec![vec![1.0], vec![1.0], vec![0.6, 0.4]];
        assert_eq!(pick_modes(&modes, &probs, &cfg), vec![0, 0, 1]);
    }

    #[test]
    fn a_live_frame_keeps_its_probabilities_and_gets_the_free_path_first() {
        use sgm_model::predictor::{Forecast, Mode};
        let path = |from: [f64; 2], step: [f64; 2]| -> Vec<[f64; 2]> {
            (0..4)
                .map(|t| [from[0] + step[0] * t as f64, from[1] + step[1] * t as f64])
                .collect()
        };
        let person = |id, modes: Vec<(f32, Vec<[f64; 2]>)>| Forecast {
            id,
            times: vec![0.4, 0.8, 1.2, 1.6],
            modes: modes
                .into_iter()
                .map(|(probability, path)| Mode { probability, path })
                .collect(),
        };
        let mut frame = vec![
            person(7, vec![(0.9, path([0.0, 0.0], [1.0, 0.0]))]),
            person(
                8,
                vec![
                    (0.7, path([3.0, 0.0], [-1.0, 0.0])),
                    (0.3, path([3.0, 1.0], [-1.0, 0.0])),
                ],
            ),
        ];
        apply_to_frame(&mut frame, &SceneModesConfig::default());
        assert_eq!(frame[0].modes[0].path, path([0.0, 0.0], [1.0, 0.0]));
        let second: Vec<(f32, Vec<[f64; 2]>)> = frame[1]
            .modes
            .iter()
            .map(|m| (m.probability, m.path.clone()))
            .collect();
        assert_eq!(
            second,
            vec![
                (0.7, path([3.0, 1.0], [-1.0, 0.0])),
                (0.3, path([3.0, 0.0], [-1.0, 0.0])),
            ]
        );
    }

    #[test]
    fn applying_the_rule_moves_the_picked_path_to_the_top_probability() {
        let agents = (0..2).map(sgm_data::AgentInfo::pedestrian).collect();
        let window = Window::synthetic("w", 1, 4, 0.4, agents, vec![[0.0, 0.0]; 10]);
        let modes = vec![
            vec![line([0.0, 0.0], [1.0, 0.0]), line([0.0, 0.0], [0.0, 1.0])],
            vec![line([3.0, 0.0], [-1.0, 0.0]), line([3.0, 1.0], [-1.0, 0.0])],
        ];
        let mut f = WindowForecast {
            modes: modes.clone(),
            probs: vec![vec![0.9, 0.1], vec![0.7, 0.3]],
            assignments: None,
        };
        apply(&window, &mut f, &SceneModesConfig::default());
        assert_eq!(f.probs, vec![vec![0.9, 0.1], vec![0.7, 0.3]]);
        assert_eq!(f.modes[0], modes[0]);
        assert_eq!(f.modes[1], vec![modes[1][1].clone(), modes[1][0].clone()]);
        // Equal probabilities (CVM-S): the free path still becomes the first, the most probable.
        let mut tied = WindowForecast {
            modes: modes.clone(),
            probs: vec![vec![0.5, 0.5], vec![0.5, 0.5]],
            assignments: None,
        };
        apply(&window, &mut tied, &SceneModesConfig::default());
        assert_eq!(tied.modes[0], modes[0]);
        assert_eq!(tied.modes[1][0], modes[1][1]);
    }
}
