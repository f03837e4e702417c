//! The Social Force Model (Helbing & Molnár 1995, with the body force of Helbing, Farkas &
//! Vicsek 2000) that moves every agent of a simulated crowd; design §11.
//!
//! ```text
//! dv_i/dt = (v0_i e_i − v_i) / τ                                   goal force
//!         + Σ_j w(φ_ij) (V0/σ) e^(−b_ij/σ) ∇b_ij                     pedestrian repulsion
//!         + Σ_j k (r_i + r_j − d_ij)⁺ n_ij                           body contact
//!         + f_i^group                                              (crate::groups)
//! 2 b_ij  = √((‖x_ij‖ + ‖x_ij − v_j Δt‖)² − (‖v_j‖ Δt)²)              elliptical, anticipating j
//! w(φ)    = 1 if φ ≤ φ_vis else c                                  field of view
//! ```
//!
//! Legend: x_i, v_i position and velocity (m, m/s); e_i unit vector to the goal; x_ij = x_i −
//! x_j; d_ij = ‖x_ij‖, n_ij = x_ij / d_ij; φ_ij the angle between i's walking direction and the
//! direction to j. Forces are per unit mass (m/s²). Integration is semi-implicit Euler with
//! step [`SfmParams::dt`] ≤ 0.1 s and speeds capped at [`SfmParams::max_speed_factor`]·v0.

use glam::DVec2;
use serde::{Deserialize, Serialize};

use crate::groups::{GroupParams, group_force};

/// Parameters of the pedestrian model; every default cites its source.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SfmParams {
    /// Relaxation time τ of the goal force, s (design §11; Helbing & Molnár 1995: 0.5 s).
    pub tau: f64,
    /// V0, strength of the repulsive potential, m²/s² (Helbing & Molnár 1995: 2.1).
    pub v0: f64,
    /// σ, range of the repulsive potential, m (Helbing & Molnár 1995: 0.3).
    pub sigma: f64,
    /// Δt of the elliptical potential, how far ahead j's motion is anticipated, s (Helbing &
    /// Molnár 1995 use the step; the `socialforce` package uses 0.4 s, as here).
    pub anticipation: f64,
    /// Half-angle of the field of view φ_vis, degrees (Helbing & Molnár 1995: 100°).
    pub view_angle_deg: f64,
    /// Weight c of repulsion from agents outside the field of view (Helbing & Molnár 1995: 0.5).
    pub out_of_view_weight: f64,
    /// Body force constant k per unit mass, s⁻² (Helbing, Farkas & Vicsek 2000:
    /// 1.2·10⁵ kg/s² for 80 kg).
    pub body_k: f64,
    /// Interactions beyond this distance are ignored, m (ours: the force there is < 1e-6 m/s²).
    pub cutoff: f64,
    /// Largest speed as a multiple of the preferred speed (Helbing, Farkas & Vicsek 2000: 1.3).
    pub max_speed_factor: f64,
    /// Integration step, s (design §11: at most 0.1 s; ours 0.02 s keeps the body force,
    /// k dt² = 0.6, stable).
    pub dt: f64,
    /// An agent within this distance of its goal has arrived and leaves the scene, m (ours).
    pub arrival_radius: f64,
}

impl Default for SfmParams {
    fn default() -> Self {
        Self {
            tau: 0.5,
            v0: 2.1,
            sigma: 0.3,
            anticipation: 0.4,
            view_angle_deg: 100.0,
            out_of_view_weight: 0.5,
            body_k: 1.2e5 / 80.0,
            cutoff: 5.0,
            max_speed_factor: 1.3,
            dt: 0.02,
            arrival_radius: 0.5,
        }
    }
}

/// One simulated agent: a pedestrian or the robot.
#[derive(Debug, Clone, PartialEq)]
pub struct Agent {
    /// Id written to the files (the robot is 0).
    pub id: i64,
    /// Position, m.
    pub pos: DVec2,
    /// Velocity, m/s.
    pub vel: DVec2,
    /// Goal, m.
    pub goal: DVec2,
    /// Preferred speed v0, m/s.
    pub speed: f64,
    /// Body radius, m.
    pub radius: f64,
    /// Index of its social group, if it walks with one.
    pub group: Option<usize>,
    /// Whether this is the robot.
    pub robot: bool,
    /// Time it enters the scene, s.
    pub start: f64,
    /// Whether it is in the scene now (entered and not yet arrived).
    pub active: bool,
    /// Whether it has reached its goal (and left).
    pub arrived: bool,
}

impl Agent {
    /// Unit vector to the goal (zero at the goal).
    pub fn desired_direction(&self) -> DVec2 {
        (self.goal - self.pos).normalize_or_zero()
    }

    /// The direction it walks in: its velocity, or its goal direction when standing.
    pub fn heading(&self) -> DVec2 {
        if self.vel.length_squared() > 1e-8 {
            self.vel.normalize()
        } else {
            self.desired_direction()
        }
    }
}

/// Goal force (v0 e − v)/τ.
pub fn goal_force(a: &Agent, p: &SfmParams) -> DVec2 {
    (a.desired_direction() * a.speed - a.vel) / p.tau
}

/// Repulsion of `i` by `j`: the anticipating elliptical potential weighted by the field of
/// view, plus the body force where they overlap.
pub fn repulsion(i: &Agent, j: &Agent, p: &SfmParams) -> DVec2 {
    let r = i.pos - j.pos;
    let d = r.length();
    if d > p.cutoff || d < 1e-9 {
        return DVec2::ZERO;
    }
    let s = j.vel * p.anticipation;
    let r2 = r - s;
    let (n1, n2) = (d, r2.length());
    let b2 = (n1 + n2).powi(2) - s.length_squared();
    let mut f = DVec2::ZERO;
    if b2 > 1e-12 && n2 > 1e-9 {
        let b = 0.5 * b2.sqrt();
        // ∇_r b = (‖r‖ + ‖r − s‖) (r̂ + (r − s)^) / (4 b)
        let grad = (n1 + n2) * (r / n1 + r2 / n2) / (4.0 * b);
        let magnitude = p.v0 / p.sigma * (-b / p.sigma).exp();
        let to_j = -r / d;
        let in_view = i.heading().dot(to_j) >= p.view_angle_deg.to_radians().cos();
        let w = if in_view { 1.0 } else { p.out_of_view_weight };
        f += w * magnitude * grad;
    }
    let overlap = i.radius + j.radius - d;
    if overlap > 0.0 {
        f += p.body_k * overlap * (r / d);
    }
    f
}

/// Accelerations of every active agent (zero for the others).
pub fn accelerations(agents: &[Agent], sfm: &SfmParams, groups: &GroupParams) -> Vec<DVec2> {
    agents
        .iter()
        .enumerate()
        .map(|(i, a)| {
            if !a.active {
                return DVec2::ZERO;
            }
            let mut f = goal_force(a, sfm);
            for (j, b) in agents.iter().enumerate() {
                if j != i && b.active {
                    f += repulsion(a, b, sfm);
                }
            }
            f + group_force(agents, i, groups)
        })
        .collect()
}

/// Advances `agents` by one integration step `sfm.dt` from time `t`: agents whose start time
/// has come enter, forces act (the robot's replaced by `robot_accel` where given), speeds are
/// capped, and agents that reach their goal leave.
pub fn step(
    agents: &mut [Agent],
    t: f64,
    sfm: &SfmParams,
    groups: &GroupParams,
    robot_accel: Option<DVec2>,
) {
    for a in agents.iter_mut() {
        if !a.active && !a.arrived && a.start <= t + 1e-9 {
            a.active = true;
        }
    }
    let acc = accelerations(agents, sfm, groups);
    for (a, mut f) in agents.iter_mut().zip(acc) {
        if !a.active {
            continue;
        }
        if a.robot
            && let Some(r) = robot_accel
        {
            f = r;
        }
        a.vel += f * sfm.dt;
        let cap = a.speed * sfm.max_speed_factor;
        if a.vel.length() > cap {
            a.vel = a.vel.normalize() * cap;
        }
        a.pos += a.vel * sfm.dt;
        if (a.goal - a.pos).length() < sfm.arrival_radius {
            a.active = false;
            a.arrived = true;
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub fn walker(id: i64, pos: [f64; 2], vel: [f64; 2], goal: [f64; 2]) -> Agent {
        Agent {
            id,
            pos: DVec2::from(pos),
            vel: DVec2::from(vel),
            goal: DVec2::from(goal),
            speed: 1.3,
            radius: 0.3,
            group: None,
            robot: false,
            start: 0.0,
            active: true,
            arrived: false,
        }
    }

    #[test]
    fn goal_force_relaxes_to_the_preferred_velocity() {
        let p = SfmParams::default();
        let a = walker(1, [0.0, 0.0], [0.0, 0.0], [10.0, 0.0]);
        // (1.3 · (1, 0) − 0) / 0.5
        assert!((goal_force(&a, &p) - DVec2::new(2.6, 0.0)).length() < 1e-12);
        let moving = walker(1, [0.0, 0.0], [1.3, 0.0], [10.0, 0.0]);
        assert!(goal_force(&moving, &p).length() < 1e-12);
    }

    #[test]
    fn repulsion_of_a_standing_neighbour_is_the_circular_potential() {
        // j stands still: b = d, ∇b = n, f = V0/σ e^(−d/σ) n, in view.
        let p = SfmParams::default();
        let i = walker(1, [0.0, 0.0], [1.0, 0.0], [10.0, 0.0]);
        let j = walker(2, [1.0, 0.0], [0.0, 0.0], [1.0, 0.0]);
        let f = repulsion(&i, &j, &p);
        let want = 2.1 / 0.3 * (-1.0f64 / 0.3).exp();
        assert!((f - DVec2::new(-want, 0.0)).length() < 1e-12, "{f}");
        // Behind i (out of the 100° view) it counts half.
        let k = walker(3, [-1.0, 0.0], [0.0, 0.0], [1.0, 0.0]);
        let f = repulsion(&i, &k, &p);
        assert!((f - DVec2::new(0.5 * want, 0.0)).length() < 1e-12, "{f}");
    }

    #[test]
    fn an_oncoming_agent_repels_more_than_a_standing_one_and_overlap_adds_the_body_force() {
        let p = SfmParams::default();
        let i = walker(1, [0.0, 0.0], [1.0, 0.0], [10.0, 0.0]);
        let standing = walker(2, [2.0, 0.0], [0.0, 0.0], [2.0, 0.0]);
        let oncoming = walker(2, [2.0, 0.0], [-1.3, 0.0], [-10.0, 0.0]);
        let fs = repulsion(&i, &standing, &p).length();
        let fo = repulsion(&i, &oncoming, &p).length();
        assert!(fo > 1.5 * fs, "{fo} vs {fs}");
        let close = walker(2, [0.5, 0.0], [0.0, 0.0], [0.5, 0.0]);
        let f = repulsion(&i, &close, &p);
        let potential = 2.1 / 0.3 * (-0.5f64 / 0.3).exp();
        let body = 1500.0 * 0.1;
        assert!(
            (f.x + potential + body).abs() < 1e-9 && f.y.abs() < 1e-12,
            "{f}"
        );
    }

    #[test]
    fn two_agents_head_on_sidestep_and_pass() {
        let p = SfmParams::default();
        let g = GroupParams::default();
        // A small lateral offset breaks the symmetry, as in any real encounter.
        let mut agents = vec![
            walker(1, [-6.0, 0.0], [1.3, 0.0], [6.0, 0.0]),
            walker(2, [6.0, 0.1], [-1.3, 0.0], [-6.0, 0.1]),
        ];
        let (mut closest, mut sidestep) = (f64::INFINITY, 0.0f64);
        let mut t = 0.0;
        while t < 20.0 && agents.iter().any(|a| a.active) {
            step(&mut agents, t, &p, &g, None);
            if agents.iter().all(|a| a.active) {
                closest = closest.min((agents[0].pos - agents[1].pos).length());
                sidestep = sidestep
                    .max(agents[0].pos.y.abs())
                    .max((agents[1].pos.y - 0.1).abs());
            }
            t += p.dt;
        }
        assert!(agents.iter().all(|a| a.arrived), "both reach their goals");
        // Helbing & Molnár's potential lets bodies (r = 0.3 m) brush, not pass through.
        assert!(closest > 0.5, "they collided: closest {closest}");
        assert!(sidestep > 0.15, "nobody stepped aside: {sidestep}");
        assert!(
            t < 12.0 / 1.3 + 3.0,
            "the encounter cost more than 3 s: {t}"
        );
    }

    #[test]
    fn an_agent_at_its_goal_leaves_and_no_force_acts_on_it() {
        let p = SfmParams::default();
        let g = GroupParams::default();
        let mut agents = vec![
            walker(1, [0.0, 0.0], [0.0, 0.0], [0.3, 0.0]),
            walker(2, [0.8, 0.0], [0.0, 0.0], [5.0, 0.0]),
        ];
        step(&mut agents, 0.0, &p, &g, None);
        assert!(agents[0].arrived && !agents[0].active);
        let acc = accelerations(&agents, &p, &g);
        assert_eq!(acc[0], DVec2::ZERO);
        // The remaining agent feels only its goal force now.
        assert!((acc[1] - goal_force(&agents[1], &p)).length() < 1e-12);
    }

    #[test]
    fn speed_is_capped_and_late_agents_wait_for_their_start() {
        let p = SfmParams::default();
        let g = GroupParams::default();
        let mut fast = walker(1, [0.0, 0.0], [5.0, 0.0], [50.0, 0.0]);
        let mut late = walker(2, [0.0, 10.0], [0.0, 0.0], [50.0, 10.0]);
        late.start = 1.0;
        late.active = false;
        fast.speed = 1.0;
        let mut agents = vec![fast, late];
        step(&mut agents, 0.0, &p, &g, None);
        assert!((agents[0].vel.length() - 1.3).abs() < 1e-12);
        assert!(!agents[1].active && agents[1].pos == DVec2::new(0.0, 10.0));
        step(&mut agents, 1.0, &p, &g, None);
        assert!(agents[1].active && agents[1].pos.x > 0.0);
    }
}
