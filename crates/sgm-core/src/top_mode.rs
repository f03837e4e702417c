//! The minimum-risk most probable mode: a decoding rule, not in the paper, that chooses which of
//! an agent's K paths is reported as its most probable one so that its expected displacement
//! error, under the model's own mixture and a constant-velocity prior, is the least.
//!
//! ```text
//! risk_k = Σ_j p_j · ADE(y_k, y_j)  +  w · ADE(y_k, y_cv)
//! pick   = argmin_k risk_k            (the most probable mode on ties)
//! the picked path and the path at argmax_k p_k trade places: the pick is the most probable mode
//! ```
//!
//! `y_k` is the agent's mode k, `p_k` its probability, `y_cv` the constant-velocity future of
//! its observed track ([`constant_velocity`]) and `w` the prior's weight
//! ([`TopModeConfig::cv_weight`]). With `w = 0` this is minimum-Bayes-risk decoding for ADE,
//! the medoid that the tables' medoid column scores ([`crate::metrics::medoid_mode`]; here the
//! argmax wins ties): the mode of least expected error when the mixture is right, which is the
//! argmax only when one mode holds most of the mass. The argmax of a mixture whose mass is
//! spread over near-equal modes is a guess among them; the medoid is their centre. The prior
//! draws the pick towards the mode that keeps walking as the agent walked, by as much as `w`
//! says; on the shipped models' val splits every `w > 0` made the pick worse, so the default is
//! 0 (docs/results/collisions.md).
//!
//! The rule reads only the forecasts and the observed tracks (never the ground truth). Each
//! agent keeps its K paths and its probabilities and two of its paths at most trade places, so
//! minADE_K / minFDE_K do not change; what changes is which path is the most probable (its
//! ADE / FDE, Col-I and Col-II). Distances are in the dataset's unit: the argmin does not depend
//! on it. [`crate::decoding::Decoding`] applies the rule to any forecaster's windows
//! ([`apply`]); `sgm-eval --min-risk` scores a model (and CVM-S) with it.
//!
//! Dimension legend: K modes, T' predicted steps.

use sgm_data::Window;

use crate::baselines::constant_velocity;
use crate::forecast::WindowForecast;
use crate::metrics::{argmax, argmin, mode_risks};

/// The rule's parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TopModeConfig {
    /// The constant-velocity prior's weight `w`, against the mixture's total of 1. Default 0:
    /// the mixture alone (minimum-Bayes-risk decoding).
    pub cv_weight: f32,
}

impl Default for TopModeConfig {
    fn default() -> Self {
        Self { cv_weight: 0.0 }
    }
}

impl TopModeConfig {
    /// The rule with prior weight `cv_weight`.
    ///
    /// # Errors
    /// A weight that is negative or not finite, named in the message.
    pub fn new(cv_weight: f32) -> Result<Self, String> {
        if cv_weight.is_finite() && cv_weight >= 0.0 {
            Ok(Self { cv_weight })
        } else {
            Err(format!(
                "the constant-velocity weight must be a finite number >= 0, got {cv_weight}"
            ))
        }
    }

    /// A command line's `--cv-weight` value, checked as [`new`](Self::new) does (clap's
    /// `value_parser`).
    ///
    /// # Errors
    /// Not a number, or a weight [`new`](Self::new) refuses.
    pub fn parse_weight(text: &str) -> Result<f32, String> {
        let w: f32 = text
            .trim()
            .parse()
            .map_err(|_| format!("not a number: {text:?}"))?;
        Self::new(w).map(|c| c.cv_weight)
    }
}

/// The rule's pick among one agent's modes `modes[k]` (T' points each) with probabilities
/// `probs[k]` and constant-velocity future `cv` (T' points): the least risk
/// ([`mode_risks`]), the most probable mode on ties.
///
/// # Panics
/// When `modes`, `probs` and the paths differ in length (programming errors).
pub fn pick_mode(
    modes: &[Vec<[f32; 2]>],
    probs: &[f32],
    cv: &[[f32; 2]],
    cfg: &TopModeConfig,
) -> usize {
    assert_eq!(modes.len(), probs.len(), "one probability per mode");
    let risk = mode_risks(modes, probs, Some((cv, cfg.cv_weight)));
    let (top, least) = (argmax(probs), argmin(&risk));
    if risk[least] < risk[top] { least } else { top }
}

/// Applies the rule to one window's forecast: each agent's picked path trades places with the
/// path of its top probability.
pub fn apply(window: &Window, forecast: &mut WindowForecast, cfg: &TopModeConfig) {
    for (i, (modes, probs)) in forecast.modes.iter_mut().zip(&forecast.probs).enumerate() {
        let t_pred = modes.first().map_or(0, Vec::len);
        let cv = constant_velocity(&window.track(i)[..window.t_obs], t_pred, 0.0);
        let pick = pick_mode(modes, probs, &cv, cfg);
        modes.swap(argmax(probs), pick);
    }
}

/// Applies the rule to the live predictor's forecasts of one frame (paths in meters, each
/// person's modes most probable first), with `history` the observed tracks the predictor
/// forecast them from ([`sgm_model::Predictor::history`]): each person's picked path trades
/// places with its first mode's path, so the first mode is still the one of the top
/// probability. A person without a history of two points keeps its order.
pub fn apply_to_frame(
    people: &mut [sgm_model::predictor::Forecast],
    history: &[(i64, Vec<[f64; 2]>)],
    cfg: &TopModeConfig,
) {
    let f32s = |path: &[[f64; 2]]| -> Vec<[f32; 2]> {
        path.iter().map(|&[x, y]| [x as f32, y as f32]).collect()
    };
    for person in people.iter_mut() {
        let Some((_, observed)) = history
            .iter()
            .find(|(id, h)| *id == person.id && h.len() >= 2)
        else {
            continue;
        };
        let modes: Vec<Vec<[f32; 2]>> = person.modes.iter().map(|m| f32s(&m.path)).collect();
        let probs: Vec<f32> = person.modes.iter().map(|m| m.probability).collect();
        let cv = constant_velocity(&f32s(observed), person.times.len(), 0.0);
        let (top, pick) = (argmax(&probs), pick_mode(&modes, &probs, &cv, cfg));
        if pick != top {
            let path = std::mem::take(&mut person.modes[pick].path);
            person.modes[pick].path = std::mem::replace(&mut person.modes[top].path, path);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A straight path of 4 points from the origin, `step` per point.
    fn line(step: [f32; 2]) -> Vec<[f32; 2]> {
        (1..=4)
            .map(|t| [step[0] * t as f32, step[1] * t as f32])
            .collect()
    }

    /// One mode turning left, and three that agree on going straight.
    fn left_and_three_straight() -> Vec<Vec<[f32; 2]>> {
        vec![
            line([0.0, 1.0]),
            line([1.0, 0.0]),
            line([1.0, 0.0]),
            line([1.0, 0.0]),
        ]
    }

    #[test]
    fn a_negative_or_non_finite_weight_is_refused_by_name() {
        assert_eq!(TopModeConfig::new(0.5).unwrap().cv_weight, 0.5);
        for bad in [-1.0, f32::NAN, f32::INFINITY] {
            let err = TopModeConfig::new(bad).unwrap_err();
            assert!(err.contains("constant-velocity weight"), "{err}");
        }
        assert_eq!(TopModeConfig::parse_weight(" 2 "), Ok(2.0));
        assert!(
            TopModeConfig::parse_weight("x")
                .unwrap_err()
                .contains("\"x\"")
        );
        assert!(TopModeConfig::parse_weight("-0.1").is_err());
    }

    #[test]
    fn modes_that_agree_beat_a_more_probable_one_alone() {
        // ADE(left, straight) = mean over t = 1..4 of t·√2 = 2.5·√2 ≈ 3.54.
        // probs 0.4 / 0.2 × 3: risk(left) = 0.6 · 3.54 = 2.12 > risk(straight) = 0.4 · 3.54.
        let modes = left_and_three_straight();
        let none = TopModeConfig::default();
        let left = line([0.0, 1.0]);
        assert_eq!(pick_mode(&modes, &[0.4, 0.2, 0.2, 0.2], &left, &none), 1);
        // Most of the mass on one mode: it stays the pick (0.3 · 3.54 < 0.7 · 3.54).
        let probs = [0.7, 0.1, 0.1, 0.1];
        let straight = line([1.0, 0.0]);
        assert_eq!(pick_mode(&modes, &probs, &straight, &none), 0);
        // A constant-velocity prior of weight 4 going straight: 1.06 + 4 · 3.54 > 2.48 + 0.
        let prior = TopModeConfig { cv_weight: 4.0 };
        assert_eq!(pick_mode(&modes, &probs, &straight, &prior), 1);
        // The same prior turning left agrees with the argmax.
        assert_eq!(pick_mode(&modes, &probs, &left, &prior), 0);
        // Equal risks (two identical modes): the most probable one.
        let twins = vec![straight.clone(), straight.clone()];
        assert_eq!(pick_mode(&twins, &[0.4, 0.6], &straight, &prior), 1);
    }

    #[test]
    fn applying_the_rule_reads_the_observed_track_and_moves_the_pick_to_the_top() {
        // Observed: 10 points walking along +x, 1 per step, ending at the origin; so the
        // constant-velocity future is line([1, 0]).
        let agents = vec![sgm_data::AgentInfo::pedestrian(0)];
        let track: Vec<[f32; 2]> = (0..14).map(|t| [t as f32 - 9.0, 0.0]).collect();
        let window = Window::synthetic("w", 10, 4, 0.4, agents, track);
        let modes = left_and_three_straight();
        let mut f = WindowForecast {
            modes: vec![modes.clone()],
            probs: vec![vec![0.7, 0.1, 0.1, 0.1]],
            assignments: None,
        };
        apply(&window, &mut f, &TopModeConfig { cv_weight: 4.0 });
        assert_eq!(f.probs, vec![vec![0.7, 0.1, 0.1, 0.1]]);
        assert_eq!(f.modes[0][0], modes[1]);
        assert_eq!(f.modes[0][1], modes[0]);
        assert_eq!(f.modes[0][2..], modes[2..]);
        // Without the prior the argmax holds: nothing moves.
        let mut g = WindowForecast {
            modes: vec![modes.clone()],
            probs: vec![vec![0.7, 0.1, 0.1, 0.1]],
            assignments: None,
        };
        apply(&window, &mut g, &TopModeConfig::default());
        assert_eq!(g.modes[0], modes);
    }

    #[test]
    fn a_live_frame_gets_the_pick_first_with_its_probabilities_in_place() {
        use sgm_model::predictor::{Forecast, Mode};
        let f64s = |path: Vec<[f32; 2]>| -> Vec<[f64; 2]> {
            path.into_iter()
                .map(|[x, y]| [x as f64, y as f64])
                .collect()
        };
        let person = |id| Forecast {
            id,
            times: vec![0.4, 0.8, 1.2, 1.6],
            modes: left_and_three_straight()
                .into_iter()
                .zip([0.7, 0.1, 0.1, 0.1])
                .map(|(path, probability)| Mode {
                    probability,
                    path: f64s(path),
                })
                .collect(),
        };
        // Person 1 walked along +x (its constant-velocity future is the straight mode), person
        // 2 along +y (the left turn), person 3 has no history.
        let walked = |step: [f64; 2]| {
            (0..10)
                .map(|t| [step[0] * (t as f64 - 9.0), step[1] * (t as f64 - 9.0)])
                .collect()
        };
        let history = vec![(1, walked([1.0, 0.0])), (2, walked([0.0, 1.0]))];
        let mut frame = vec![person(1), person(2), person(3)];
        apply_to_frame(&mut frame, &history, &TopModeConfig { cv_weight: 4.0 });
        let straight = f64s(line([1.0, 0.0]));
        let left = f64s(line([0.0, 1.0]));
        assert_eq!(frame[0].modes[0].path, straight);
        assert_eq!(frame[0].modes[1].path, left);
        assert_eq!(frame[1].modes[0].path, left);
        assert_eq!(frame[2], person(3));
        for p in &frame {
            let probs: Vec<f32> = p.modes.iter().map(|m| m.probability).collect();
            assert_eq!(probs, vec![0.7, 0.1, 0.1, 0.1]);
        }
    }
}
