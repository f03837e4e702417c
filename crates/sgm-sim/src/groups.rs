//! Group forces of Moussaïd, Perozo, Garnier, Helbing & Theraulaz (2010), "The walking
//! behaviour of pedestrian social groups and its impact on crowd dynamics", PLoS ONE 5(4);
//! design §11.
//!
//! ```text
//! f_i^group = −β₁ α_i v_i                      gaze: turn less, slow down when the group's
//!                                               centre is out of view
//!           + q_A β₂ U_i                        coherence: towards the centre of mass
//!           + Σ_k q_R β₃ W_ik                   repulsion between members that come too close
//! α_i  = max(0, ∠(v_i, c_i − x_i) − φ_gaze)     head rotation needed to see the centre c_i
//! q_A  = 1 if ‖c_i − x_i‖ > (n − 1)/2 else 0    n members
//! q_R  = 1 if ‖x_i − x_k‖ < r_i + r_k + d₀ else 0
//! ```
//!
//! U_i is the unit vector from x_i to the centre of mass c_i of the other members; W_ik the unit
//! vector from x_k to x_i. Only active members count.

use glam::DVec2;
use serde::{Deserialize, Serialize};

use crate::sfm::Agent;

/// Parameters of the group forces (Moussaïd et al. 2010 unless marked).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GroupParams {
    /// β₁, gaze, s⁻¹·rad⁻¹ (4).
    pub beta_gaze: f64,
    /// β₂, coherence, m/s² (3).
    pub beta_coherence: f64,
    /// β₃, repulsion between members, m/s² (1).
    pub beta_repulsion: f64,
    /// Half-angle within which the centre needs no head turn, degrees (90).
    pub gaze_angle_deg: f64,
    /// d₀ added to the two radii for the member repulsion, m (ours: 0.3, a comfortable gap;
    /// the paper only requires members not to overlap).
    pub repulsion_gap: f64,
}

impl Default for GroupParams {
    fn default() -> Self {
        Self {
            beta_gaze: 4.0,
            beta_coherence: 3.0,
            beta_repulsion: 1.0,
            gaze_angle_deg: 90.0,
            repulsion_gap: 0.3,
        }
    }
}

/// The group force on agent `i` (zero for an agent alone or whose group has no other active
/// member).
pub fn group_force(agents: &[Agent], i: usize, p: &GroupParams) -> DVec2 {
    let a = &agents[i];
    let Some(g) = a.group else {
        return DVec2::ZERO;
    };
    let members: Vec<&Agent> = agents
        .iter()
        .enumerate()
        .filter(|(k, b)| *k != i && b.active && b.group == Some(g))
        .map(|(_, b)| b)
        .collect();
    if members.is_empty() {
        return DVec2::ZERO;
    }
    let n = members.len() + 1;
    let centre = members.iter().map(|b| b.pos).sum::<DVec2>() / members.len() as f64;
    let to_centre = centre - a.pos;
    let mut f = DVec2::ZERO;

    // Gaze.
    if a.vel.length_squared() > 1e-8 && to_centre.length_squared() > 1e-12 {
        let angle = a.vel.angle_to(to_centre).abs();
        let alpha = (angle - p.gaze_angle_deg.to_radians()).max(0.0);
        f -= p.beta_gaze * alpha * a.vel;
    }
    // Coherence.
    let threshold = (n as f64 - 1.0) / 2.0;
    if to_centre.length() > threshold {
        f += p.beta_coherence * to_centre.normalize();
    }
    // Repulsion between members.
    for b in &members {
        let r = a.pos - b.pos;
        let d = r.length();
        if d > 1e-9 && d < a.radius + b.radius + p.repulsion_gap {
            f += p.beta_repulsion * r / d;
        }
    }
    f
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sfm::tests::walker;

    fn member(id: i64, pos: [f64; 2], vel: [f64; 2]) -> Agent {
        let mut a = walker(id, pos, vel, [20.0, 0.0]);
        a.group = Some(0);
        a
    }

    #[test]
    fn a_group_of_three_pulls_a_straggler_back_and_pushes_a_crowding_member_away() {
        let p = GroupParams::default();
        // Two members side by side at x = 0, the third 3 m behind, all walking +x.
        let agents = vec![
            member(1, [0.0, 0.5], [1.0, 0.0]),
            member(2, [0.0, -0.5], [1.0, 0.0]),
            member(3, [-3.0, 0.0], [1.0, 0.0]),
        ];
        // The straggler: centre (0, 0) is 3 m ahead, beyond (3 − 1)/2 = 1 m, straight ahead
        // (no gaze term): f = β₂ (1, 0). The 1 m between it and the others is beyond the gap.
        let f = group_force(&agents, 2, &p);
        assert!((f - DVec2::new(3.0, 0.0)).length() < 1e-12, "{f}");
        // Member 1: the centre of the others is (−1.5, −0.25), behind it by more than 90°:
        // gaze slows it (−β₁ α v) and coherence pulls it back.
        let f = group_force(&agents, 0, &p);
        let to_c = DVec2::new(-1.5, -0.75);
        let alpha = DVec2::new(1.0, 0.0).angle_to(to_c).abs() - std::f64::consts::FRAC_PI_2;
        let want = -4.0 * alpha * DVec2::new(1.0, 0.0) + 3.0 * to_c.normalize();
        assert!((f - want).length() < 1e-12, "{f} vs {want}");
        // Two members 0.5 m apart (closer than 0.3 + 0.3 + 0.3): repulsion β₃ along the line.
        let close = vec![
            member(1, [0.0, 0.25], [1.0, 0.0]),
            member(2, [0.0, -0.25], [1.0, 0.0]),
        ];
        let f = group_force(&close, 0, &p);
        // Centre 0.5 m away, within (2 − 1)/2: no coherence; 90° exactly: no gaze.
        assert!((f - DVec2::new(0.0, 1.0)).length() < 1e-9, "{f}");
    }

    #[test]
    fn agents_alone_or_whose_members_left_feel_nothing() {
        let p = GroupParams::default();
        let alone = vec![walker(1, [0.0, 0.0], [1.0, 0.0], [5.0, 0.0])];
        assert_eq!(group_force(&alone, 0, &p), DVec2::ZERO);
        let mut gone = member(2, [-5.0, 0.0], [1.0, 0.0]);
        gone.active = false;
        let agents = vec![member(1, [0.0, 0.0], [1.0, 0.0]), gone];
        assert_eq!(group_force(&agents, 0, &p), DVec2::ZERO);
    }
}
