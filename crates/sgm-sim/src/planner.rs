//! The robot's sampling planner (design §12): instead of summing forces, it tries a fan of
//! velocities, rolls each out against every forecast mode, and drives towards the one whose
//! expected risk and lost progress are least. This is where K modes with probabilities can do
//! what one constant-velocity path cannot: a velocity that passes close to an unlikely mode costs
//! a little, one that meets a likely mode costs a lot.
//!
//! ```text
//! candidates  v_c = s v0 (cos(θ_g + δ), sin(θ_g + δ)),  s ∈ S, δ ∈ Δ;  plus v_r and 0
//! rollout     x_c(t) = x_r + v_c tΔ + (v_r − v_c) τ (1 − e^(−tΔ/τ)),   t = 1..H
//! risk        R_c = Σ_j Σ_k π_jk max_t γ^(t−1) exp((r_r + r_j + m − ‖x_c(t) − x̂_jk(t)‖) / B_p)
//! progress    P_c = max(0, ‖x_c(H) − g‖ − ‖x_r − g‖ + v0 HΔ) / (v0 HΔ)   0 straight at v0, 2 back
//! choice      c* = argmin_c  P_c + w R_c       (ties: the first candidate, slowest speed first)
//! command     a_r = clip((v_c* − v_r) / τ + ρ Σ_j f(x_r, x_j), a_max)
//! ```
//!
//! Legend: x_r, v_r, r_r the robot's position, velocity and radius; g its goal, θ_g the goal's
//! bearing, v0 its preferred speed; x̂_jk(t) pedestrian j's mode k at predicted step t (Δ s
//! apart) with probability π_jk (a pedestrian without modes is taken to stand still); r_j its
//! radius; m a safety margin; H the horizon; τ the controller's relaxation time, so that x_c is
//! the path the robot actually drives while its velocity relaxes towards v_c; f and ρ the
//! force controller's repulsion from current positions and its weight here, a short-range
//! reflex for what the forecasts miss. S, Δ, w, B_p, m, γ and ρ are ours; they were tuned for
//! constant velocity's forecasts, not SGM's (see [`PlannerParams`]).

use glam::DVec2;
use serde::{Deserialize, Serialize};

use crate::controller::{ControllerParams, Perceived, RobotState};

/// Planner parameters (ours; see the module docs). The weights were tuned for constant
/// velocity's forecasts, not SGM's: on 100 trials of navigation seed 1 (the tables use seeds 0
/// and 2), over w ∈ {10, 30, 100}, B_p ∈ {0.3, 0.6, 1.0} m, m ∈ {0.3, 0.5} m and
/// ρ ∈ {0.25, 0.5, 1.0}, the best was w 30, B_p 0.6, m 0.5, ρ 0.25 (96 % success, 4
/// collisions); its neighbours scored 93-95 %.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerParams {
    /// S, candidate speeds as fractions of the preferred speed v0.
    pub speeds: Vec<f64>,
    /// Δ, candidate headings relative to the goal's bearing, degrees.
    pub headings_deg: Vec<f64>,
    /// w, weight of the risk against the lost progress.
    pub risk_weight: f64,
    /// B_p, range of the risk's exponential, m.
    pub risk_range: f64,
    /// m, safety margin added to the bodies' radii, m.
    pub margin: f64,
    /// γ, per-step discount of later predicted steps.
    pub discount: f64,
    /// H, predicted steps rolled out (at most the forecaster's T_pred).
    pub horizon: usize,
    /// ρ, weight of the force controller's repulsion from current positions.
    pub reflex_weight: f64,
}

impl Default for PlannerParams {
    fn default() -> Self {
        Self {
            speeds: vec![0.25, 0.5, 0.75, 1.0, 1.25],
            headings_deg: (-6..=6).map(|i| 15.0 * f64::from(i)).collect(),
            risk_weight: 30.0,
            risk_range: 0.6,
            margin: 0.5,
            discount: 0.95,
            horizon: 20,
            reflex_weight: 0.25,
        }
    }
}

/// One planning step's outcome, for tests and plots.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plan {
    /// The chosen velocity v_c*, m/s.
    pub velocity: DVec2,
    /// Its risk R_c*.
    pub risk: f64,
    /// Its lost progress P_c*.
    pub progress: f64,
}

impl PlannerParams {
    /// The candidate velocities for `robot`: the fan around the goal's bearing, the current
    /// velocity and standing still.
    pub fn candidates(&self, robot: &RobotState) -> Vec<DVec2> {
        let to_goal = robot.goal - robot.pos;
        let bearing = to_goal.y.atan2(to_goal.x);
        let mut out = Vec::with_capacity(self.speeds.len() * self.headings_deg.len() + 2);
        for &s in &self.speeds {
            for &d in &self.headings_deg {
                out.push(s * robot.speed * DVec2::from_angle(bearing + d.to_radians()));
            }
        }
        out.push(robot.vel);
        out.push(DVec2::ZERO);
        out
    }

    /// x_c(t) for t = 1..=h: the robot's path while its velocity relaxes from `robot.vel`
    /// towards `v` with time constant `tau`.
    pub fn rollout(robot: &RobotState, v: DVec2, tau: f64, dt: f64, h: usize) -> Vec<DVec2> {
        (1..=h)
            .map(|t| {
                let s = t as f64 * dt;
                robot.pos + v * s + (robot.vel - v) * tau * (1.0 - (-s / tau).exp())
            })
            .collect()
    }

    /// R_c of the path `path` against the pedestrians' modes.
    pub fn risk(&self, robot: &RobotState, path: &[DVec2], pedestrians: &[Perceived]) -> f64 {
        self.risk_of(robot, path, pedestrians.iter())
    }

    fn risk_of<'a>(
        &self,
        robot: &RobotState,
        path: &[DVec2],
        pedestrians: impl Iterator<Item = &'a Perceived>,
    ) -> f64 {
        let log_discount = self.discount.ln();
        let mut total = 0.0;
        for p in pedestrians {
            let reach = robot.radius + p.radius + self.margin;
            let standing = [(vec![p.pos; path.len()], 1.0)];
            let modes: &[(Vec<DVec2>, f64)] = if p.modes.is_empty() {
                &standing
            } else {
                &p.modes
            };
            let total_p: f64 = modes.iter().map(|(_, w)| w).sum::<f64>().max(1e-12);
            for (mode, w) in modes {
                // max_t of the discounted proximity, in logs: one exp per mode.
                let best = path
                    .iter()
                    .zip(mode)
                    .enumerate()
                    .map(|(t, (x, y))| {
                        t as f64 * log_discount + (reach - (*x - *y).length()) / self.risk_range
                    })
                    .fold(f64::NEG_INFINITY, f64::max);
                if best.is_finite() {
                    total += w / total_p * best.exp();
                }
            }
        }
        total
    }

    /// The best candidate for `robot` among `pedestrians` (forecast steps `dt` s apart).
    pub fn plan(
        &self,
        robot: &RobotState,
        pedestrians: &[Perceived],
        force: &ControllerParams,
        dt: f64,
    ) -> Plan {
        let steps = pedestrians
            .iter()
            .filter(|p| !p.modes.is_empty())
            .flat_map(|p| p.modes.iter().map(|(m, _)| m.len()))
            .min()
            .unwrap_or(self.horizon);
        let h = self.horizon.min(steps).max(1);
        let near: Vec<&Perceived> = pedestrians
            .iter()
            .filter(|p| (p.pos - robot.pos).length() <= force.cutoff)
            .collect();
        let span = robot.speed * h as f64 * dt;
        let start = (robot.goal - robot.pos).length();
        let mut best: Option<(f64, Plan)> = None;
        for v in self.candidates(robot) {
            let path = Self::rollout(robot, v, force.tau, dt, h);
            // Lost progress, never negative: driving faster than v0 buys nothing by itself,
            // only where it lowers the risk.
            let progress =
                (((path[h - 1] - robot.goal).length() - start + span) / span.max(1e-9)).max(0.0);
            let risk = self.risk_of(robot, &path, near.iter().copied());
            let cost = progress + self.risk_weight * risk;
            if best.is_none_or(|(c, _)| cost < c) {
                best = Some((
                    cost,
                    Plan {
                        velocity: v,
                        risk,
                        progress,
                    },
                ));
            }
        }
        best.map(|(_, p)| p).expect("the fan is never empty")
    }

    /// The commanded acceleration: towards the planned velocity, plus the reflex.
    pub fn command(
        &self,
        robot: &RobotState,
        pedestrians: &[Perceived],
        force: &ControllerParams,
        dt: f64,
    ) -> DVec2 {
        let plan = self.plan(robot, pedestrians, force, dt);
        let mut a = (plan.velocity - robot.vel) / force.tau;
        for p in pedestrians {
            a += self.reflex_weight * force.repulsion(robot.pos, p.pos, robot.radius + p.radius);
        }
        a.clamp_length_max(force.max_accel)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::cruising_robot as robot;

    fn walker(from: DVec2, vel: DVec2, p: f64) -> (Vec<DVec2>, f64) {
        ((1..=20).map(|t| from + vel * 0.1 * t as f64).collect(), p)
    }

    #[test]
    fn the_rollout_relaxes_from_the_current_velocity_towards_the_candidate() {
        let r = RobotState {
            vel: DVec2::ZERO,
            ..robot()
        };
        let path = PlannerParams::rollout(&r, DVec2::new(1.0, 0.0), 0.5, 0.1, 20);
        // x(s) = s − τ (1 − e^(−s/τ)): at 2 s, 2 − 0.5 (1 − e^−4).
        let want = 2.0 - 0.5 * (1.0 - (-4.0f64).exp());
        assert!((path[19].x - want).abs() < 1e-12, "{}", path[19]);
        // Already at the candidate: a straight line at that speed.
        let same = PlannerParams::rollout(&robot(), DVec2::new(1.0, 0.0), 0.5, 0.1, 20);
        assert!((same[9] - DVec2::new(1.0, 0.0)).length() < 1e-12);
    }

    #[test]
    fn risk_by_hand() {
        let p = PlannerParams {
            risk_range: 0.5,
            margin: 0.0,
            discount: 0.5,
            ..Default::default()
        };
        let path = vec![DVec2::new(0.0, 0.0), DVec2::new(1.0, 0.0)];
        // One mode touching at step 2 (gap 0): γ^1 e^0 = 0.5; its other step is 3 m off.
        let ped = Perceived {
            pos: DVec2::new(5.0, 0.0),
            radius: 0.3,
            modes: vec![(vec![DVec2::new(3.65, 0.0), DVec2::new(1.65, 0.0)], 1.0)],
        };
        let r = p.risk(&robot(), &path, std::slice::from_ref(&ped));
        assert!((r - 0.5).abs() < 1e-12, "{r}");
        // A second mode that stays 1 m clear at step 1 (e^(−2)), with a third of the mass.
        let two = Perceived {
            modes: vec![
                (ped.modes[0].0.clone(), 2.0),
                (vec![DVec2::new(0.0, 1.65), DVec2::new(9.0, 9.0)], 1.0),
            ],
            ..ped.clone()
        };
        let r2 = p.risk(&robot(), &path, &[two]);
        let want = 2.0 / 3.0 * 0.5 + 1.0 / 3.0 * (-2.0f64).exp();
        assert!((r2 - want).abs() < 1e-12, "{r2} {want}");
        // Without modes, the pedestrian stands where it is: 5 − 0.65 − 1 = 3.35 m at step 2.
        let still = Perceived {
            modes: vec![],
            ..ped
        };
        let r3 = p.risk(&robot(), &path, &[still]);
        let want = f64::max((-4.35f64 / 0.5).exp(), 0.5 * (-3.35f64 / 0.5).exp());
        assert!((r3 - want).abs() < 1e-15, "{r3} {want}");
    }

    #[test]
    fn alone_it_drives_straight_at_the_preferred_speed() {
        let p = PlannerParams::default();
        let force = ControllerParams::default();
        let plan = p.plan(&robot(), &[], &force, 0.1);
        assert_eq!(plan.velocity, DVec2::new(1.0, 0.0));
        assert_eq!(plan.risk, 0.0);
        assert!(plan.progress.abs() < 1e-12, "{plan:?}");
        assert!(p.command(&robot(), &[], &force, 0.1).length() < 1e-12);
    }

    #[test]
    fn it_gives_way_to_a_likely_crossing_more_than_to_an_unlikely_one() {
        // A pedestrian 2 m ahead and 2 m to the left, forecast to cross the robot's line at
        // 1 m/s (it would meet a robot driving straight at (2, 0) after 2 s), or to stand.
        let p = PlannerParams::default();
        let force = ControllerParams::default();
        let start = DVec2::new(2.0, 2.0);
        let crossing = walker(start, DVec2::new(0.0, -1.0), 1.0).0;
        let standing = walker(start, DVec2::ZERO, 1.0).0;
        let ped = |modes| Perceived {
            pos: start,
            radius: 0.3,
            modes,
        };
        let plan = |modes| p.plan(&robot(), &[ped(modes)], &force, 0.1);
        let straight = PlannerParams::rollout(&robot(), DVec2::new(1.0, 0.0), force.tau, 0.1, 20);
        // Standing: it keeps going forward, bearing away from the pedestrian's side.
        let stand = plan(vec![(standing.clone(), 1.0)]);
        assert!(
            stand.velocity.x > 0.7 && stand.velocity.y <= 0.0,
            "{stand:?}"
        );
        // A sure crossing: it gives way, far safer than driving on.
        let sure = plan(vec![(crossing.clone(), 1.0)]);
        let driving_on = p.risk(&robot(), &straight, &[ped(vec![(crossing.clone(), 1.0)])]);
        assert!(sure.risk < driving_on / 2.0, "{sure:?} {driving_on}");
        assert!(sure.progress > stand.progress, "{sure:?} {stand:?}");
        // The same crossing at 5 % beside 95 % standing: it gives up less progress than for
        // the sure crossing.
        let unlikely = plan(vec![(crossing, 0.05), (standing, 0.95)]);
        assert!(unlikely.progress < sure.progress, "{unlikely:?} {sure:?}");
    }
}
