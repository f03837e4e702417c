//! The robot's social-force controller (paper Sec. IV-D "Physical experiment"; design §12):
//! a goal force plus repulsion from pedestrians, either from where they are now (the baseline)
//! or also from where a forecaster says they will be (the predictive variants).
//!
//! ```text
//! a_r  = clip((v_r0 e_r − v_r) / τ_r + Σ_j F_j, a_max)
//! F_j  = (1 − λ) f(x_r, x_j)                                         reactive part
//!      + λ Σ_{t=1..H} ω_t Σ_k π_jk f(x_r + v_r t Δ, x̂_jk(t))           predictive part
//! f(x, y) = A exp((r_r + r_j − ‖x − y‖) / B) (x − y) / ‖x − y‖
//! ω_t = γ^(t−1) / Σ_s γ^(s−1)
//! ```
//!
//! Legend: x_r, v_r, r_r the robot's position, velocity and radius; x_j, r_j pedestrian j's
//! position and radius; x̂_jk(t) its mode k at predicted step t (Δ s apart) with probability
//! π_jk; H the horizon (steps). The baseline has λ = 0. The robot's own future is its constant
//! velocity, as in predictive social-force planners. The repulsion is the circular form of
//! Helbing, Farkas & Vicsek (2000) with a longer range B, as robots keep more distance than
//! pedestrians; A, B, λ, γ are ours.

use glam::DVec2;
use serde::{Deserialize, Serialize};

/// Controller parameters (ours; see the module docs). A and B were tuned for the reactive
/// baseline, not for the predictive variants: on 40 trials of navigation seed 1 (the tables use
/// seed 0), over A ∈ {3, 6, 10, 15} m/s² and B ∈ {0.4, 0.6, 0.9, 1.2, 1.5} m, the baseline's best
/// success was 93 % (A 15, B 0.9; 24.6 s to goal); A 10, B 0.9 is the fastest within one trial
/// of it (90 %, 23.7 s). Weaker repulsion collides more (A 3, B 0.4: 28 %).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerParams {
    /// τ_r, relaxation time of the goal force, s.
    pub tau: f64,
    /// A, repulsion strength at contact, m/s².
    pub strength: f64,
    /// B, repulsion range, m.
    pub range: f64,
    /// λ, weight of the predicted futures (0 for the reactive baseline).
    pub predictive_weight: f64,
    /// γ, per-step discount of later predicted steps.
    pub discount: f64,
    /// H, predicted steps used (at most the forecaster's T_pred).
    pub horizon: usize,
    /// a_max, largest commanded acceleration, m/s².
    pub max_accel: f64,
    /// Pedestrians farther than this are ignored, m.
    pub cutoff: f64,
}

impl Default for ControllerParams {
    fn default() -> Self {
        Self {
            tau: 0.5,
            strength: 10.0,
            range: 0.9,
            predictive_weight: 0.5,
            discount: 0.9,
            horizon: 20,
            max_accel: 3.0,
            cutoff: 6.0,
        }
    }
}

/// Forecast modes of one agent: positions at steps 1.. with the mode's probability.
pub type Modes = Vec<(Vec<DVec2>, f64)>;

/// A pedestrian as the controller sees it: where it is and, for the predictive variants, its
/// forecast modes (positions at steps 1..) with their probabilities.
#[derive(Debug, Clone, PartialEq)]
pub struct Perceived {
    /// Position now, m.
    pub pos: DVec2,
    /// Body radius, m.
    pub radius: f64,
    /// `(mode, probability)`; empty for the reactive baseline.
    pub modes: Modes,
}

/// The robot's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotState {
    /// Position, m.
    pub pos: DVec2,
    /// Velocity, m/s.
    pub vel: DVec2,
    /// Goal, m.
    pub goal: DVec2,
    /// Preferred speed, m/s.
    pub speed: f64,
    /// Radius, m.
    pub radius: f64,
}

impl ControllerParams {
    /// f(x, y) for combined radius `r`.
    pub fn repulsion(&self, x: DVec2, y: DVec2, r: f64) -> DVec2 {
        let d = x - y;
        let dist = d.length();
        if dist < 1e-9 || dist > self.cutoff {
            return DVec2::ZERO;
        }
        self.strength * ((r - dist) / self.range).exp() * d / dist
    }

    /// The force of pedestrian `p` on the robot: reactive, plus predictive where `p` has modes
    /// and `predictive` is on. `dt` is the forecast's step, s.
    pub fn pedestrian_force(
        &self,
        robot: &RobotState,
        p: &Perceived,
        predictive: bool,
        dt: f64,
    ) -> DVec2 {
        let r = robot.radius + p.radius;
        let now = self.repulsion(robot.pos, p.pos, r);
        let steps = p.modes.iter().map(|(m, _)| m.len()).min().unwrap_or(0);
        let h = self.horizon.min(steps);
        if !predictive || h == 0 {
            return now;
        }
        let total_p: f64 = p.modes.iter().map(|(_, w)| w).sum::<f64>().max(1e-12);
        let norm: f64 = (0..h).map(|t| self.discount.powi(t as i32)).sum();
        let mut future = DVec2::ZERO;
        for t in 0..h {
            let w_t = self.discount.powi(t as i32) / norm;
            let x = robot.pos + robot.vel * dt * (t + 1) as f64;
            for (mode, w) in &p.modes {
                future += w_t * (w / total_p) * self.repulsion(x, mode[t], r);
            }
        }
        (1.0 - self.predictive_weight) * now + self.predictive_weight * future
    }

    /// The commanded acceleration.
    pub fn command(
        &self,
        robot: &RobotState,
        pedestrians: &[Perceived],
        predictive: bool,
        dt: f64,
    ) -> DVec2 {
        let e = (robot.goal - robot.pos).normalize_or_zero();
        let mut a = (e * robot.speed - robot.vel) / self.tau;
        for p in pedestrians {
            a += self.pedestrian_force(robot, p, predictive, dt);
        }
        a.clamp_length_max(self.max_accel)
    }
}

/// The robot of the controllers' tests: at the origin, cruising at 1 m/s towards (10, 0).
#[cfg(test)]
pub(crate) fn cruising_robot() -> RobotState {
    RobotState {
        pos: DVec2::ZERO,
        vel: DVec2::new(1.0, 0.0),
        goal: DVec2::new(10.0, 0.0),
        speed: 1.0,
        radius: 0.35,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use super::cruising_robot as robot;

    /// A repulsion of 3 m/s² at contact that falls off over 0.4 m.
    fn short_range() -> ControllerParams {
        let mut c = ControllerParams::default();
        (c.strength, c.range) = (3.0, 0.4);
        c
    }

    #[test]
    fn repulsion_is_a_at_contact_and_decays_with_range() {
        let c = short_range();
        let f = c.repulsion(DVec2::ZERO, DVec2::new(0.65, 0.0), 0.65);
        assert!((f - DVec2::new(-3.0, 0.0)).length() < 1e-12, "{f}");
        let g = c.repulsion(DVec2::ZERO, DVec2::new(1.05, 0.0), 0.65);
        assert!((g.x + 3.0 * (-1.0f64).exp()).abs() < 1e-12, "{g}");
        assert_eq!(
            c.repulsion(DVec2::ZERO, DVec2::new(7.0, 0.0), 0.65),
            DVec2::ZERO
        );
    }

    #[test]
    fn at_cruise_speed_alone_the_robot_is_not_pushed() {
        let c = ControllerParams::default();
        assert_eq!(c.command(&robot(), &[], true, 0.1), DVec2::ZERO);
        // Standing still, it accelerates towards the goal at speed / τ = 2 m/s².
        let still = RobotState {
            vel: DVec2::ZERO,
            ..robot()
        };
        assert!((c.command(&still, &[], false, 0.1) - DVec2::new(2.0, 0.0)).length() < 1e-12);
    }

    #[test]
    fn a_forecast_into_the_robots_path_pushes_earlier_than_the_present_position() {
        // A pedestrian 3 m to the side, forecast to walk into the robot's path 1 m ahead.
        let c = short_range();
        let p = Perceived {
            pos: DVec2::new(1.0, 3.0),
            radius: 0.3,
            modes: vec![(
                (1..=20)
                    .map(|t| DVec2::new(1.0, 3.0 - 0.15 * t as f64))
                    .collect(),
                1.0,
            )],
        };
        let reactive = c.pedestrian_force(&robot(), &p, false, 0.1);
        let predictive = c.pedestrian_force(&robot(), &p, true, 0.1);
        assert!(
            predictive.length() > 5.0 * reactive.length(),
            "{reactive} {predictive}"
        );
        // Both push away from the pedestrian's side (−y).
        assert!(reactive.y < 0.0 && predictive.y < 0.0);
        // Two equally likely modes, one of them this one: half the predictive part.
        let far = (1..=20).map(|_| DVec2::new(50.0, 50.0)).collect();
        let split = Perceived {
            modes: vec![(p.modes[0].0.clone(), 0.5), (far, 0.5)],
            ..p.clone()
        };
        let half = c.pedestrian_force(&robot(), &split, true, 0.1);
        let want = 0.5 * reactive + 0.5 * (0.5 * (predictive - 0.5 * reactive) / 0.5);
        assert!((half - want).length() < 1e-9, "{half} {want}");
    }

    #[test]
    fn commands_are_capped() {
        let c = ControllerParams::default();
        let crowd: Vec<Perceived> = (0..5)
            .map(|_| Perceived {
                pos: DVec2::new(0.5, 0.0),
                radius: 0.3,
                modes: vec![],
            })
            .collect();
        assert!((c.command(&robot(), &crowd, false, 0.1).length() - 3.0).abs() < 1e-12);
    }
}
