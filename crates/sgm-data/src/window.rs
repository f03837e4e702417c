//! [`Window`]: one scene over T_obs + T_pred steps, in plain Rust.
//!
//! A window is what every loader produces and what the batcher turns into tensors: the positions
//! of the N agents present in all T = T_obs + T_pred frames, in the dataset's native unit
//! (meters for ETH/UCY and simulated data, pixels for SDD), with the metadata a source may carry
//! (robot flag, ground-truth group).
//!
//! Coordinates enter the model as `native × coord_scale` (design §1) so that the interaction
//! graph's physics constants, which assume meters, make sense; [`CoordScale`] is that map and its
//! inverse, used to bring predictions back to the native unit before any metric is computed.

use serde::{Deserialize, Serialize};

/// Unit of a dataset's native coordinates, the unit its metrics are reported in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Unit {
    /// World coordinates in meters (ETH/UCY, simulated crowds, homography-mapped tracks).
    Meters,
    /// Image coordinates in pixels (Stanford Drone Dataset).
    Pixels,
}

impl Unit {
    /// Short suffix for tables: `m` or `px`.
    pub fn suffix(self) -> &'static str {
        match self {
            Unit::Meters => "m",
            Unit::Pixels => "px",
        }
    }
}

/// The map from native coordinates to model coordinates: `model = native × scale`.
///
/// For meters the scale is 1; for SDD pixels it is the scene's meters per pixel (or a uniform
/// factor), so that the model always sees roughly metric coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CoordScale(pub f32);

impl CoordScale {
    /// The identity map (native unit already meters).
    pub const IDENTITY: CoordScale = CoordScale(1.0);

    /// Native → model coordinates.
    pub fn to_model(self, p: [f32; 2]) -> [f32; 2] {
        [p[0] * self.0, p[1] * self.0]
    }

    /// Model → native coordinates: the inverse of [`CoordScale::to_model`].
    pub fn to_native(self, p: [f32; 2]) -> [f32; 2] {
        [p[0] / self.0, p[1] / self.0]
    }

    /// A model-unit length (an error, a distance) in native units.
    pub fn length_to_native(self, l: f32) -> f32 {
        l / self.0
    }
}

/// One agent of a window.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentInfo {
    /// The agent's id in its source file (only meaningful within that file).
    pub id: i64,
    /// Whether this agent is the robot (simulated data; the ego of design §1).
    pub is_robot: bool,
    /// Ground-truth group id where the source has one; agents walking alone have their own id or
    /// `None` when the source carries no group information.
    pub group: Option<i64>,
}

impl AgentInfo {
    /// A plain pedestrian with no metadata.
    pub fn pedestrian(id: i64) -> Self {
        Self {
            id,
            is_robot: false,
            group: None,
        }
    }
}

/// One scene window: N agents over T = T_obs + T_pred consecutive steps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Window {
    /// Scene (recording) name, e.g. `biwi_hotel` or `bookstore_0`.
    pub scene: String,
    /// The file the window was cut from.
    pub source: String,
    /// Frame id of each of the T steps.
    pub frames: Vec<i64>,
    /// Number of observed steps (T_obs).
    pub t_obs: usize,
    /// Number of predicted steps (T_pred).
    pub t_pred: usize,
    /// Seconds per step (0.4 for ETH/UCY and SDD, 0.1 for the simulator).
    pub dt: f32,
    /// Unit of [`Window::positions`].
    pub unit: Unit,
    /// Native → model coordinate map.
    pub coord_scale: CoordScale,
    /// The N agents, in the order of their ids.
    pub agents: Vec<AgentInfo>,
    /// Positions in native units, agent-major: `positions[i * T + t]` is agent i at step t.
    pub positions: Vec<[f32; 2]>,
}

impl Window {
    /// A synthetic window in metres at scale 1 (simulated or hand-made scenes, tests): frames
    /// 0..T' + T, scene and source `name`, `positions` agent-major (`T_obs + T_pred` per agent).
    ///
    /// # Panics
    /// When `positions` does not hold `T_obs + T_pred` points per agent.
    pub fn synthetic(
        name: &str,
        t_obs: usize,
        t_pred: usize,
        dt: f32,
        agents: Vec<AgentInfo>,
        positions: Vec<[f32; 2]>,
    ) -> Self {
        let t = t_obs + t_pred;
        assert_eq!(
            positions.len(),
            agents.len() * t,
            "T_obs + T_pred points per agent"
        );
        Self {
            scene: name.into(),
            source: name.into(),
            frames: (0..t as i64).collect(),
            t_obs,
            t_pred,
            dt,
            unit: Unit::Meters,
            coord_scale: CoordScale::IDENTITY,
            agents,
            positions,
        }
    }

    /// Number of agents N.
    pub fn num_agents(&self) -> usize {
        self.agents.len()
    }

    /// Number of steps T = T_obs + T_pred.
    pub fn seq_len(&self) -> usize {
        self.t_obs + self.t_pred
    }

    /// Position of agent `i` at step `t`, native units.
    pub fn pos(&self, i: usize, t: usize) -> [f32; 2] {
        self.positions[i * self.seq_len() + t]
    }

    /// The T positions of agent `i`, native units.
    pub fn track(&self, i: usize) -> &[[f32; 2]] {
        let t = self.seq_len();
        &self.positions[i * t..(i + 1) * t]
    }

    /// Agent `i`'s mean speed over its observed steps, `|p_t − p_{t−1}| / dt` averaged over
    /// t = 1..T_obs, in native units per second; 0 with fewer than two observed steps.
    pub fn observed_speed(&self, i: usize) -> f64 {
        if self.t_obs < 2 || self.dt <= 0.0 {
            return 0.0;
        }
        let track = &self.track(i)[..self.t_obs];
        let path: f64 = track
            .windows(2)
            .map(|p| f64::from(p[1][0] - p[0][0]).hypot(f64::from(p[1][1] - p[0][1])))
            .sum();
        path / ((self.t_obs - 1) as f64 * f64::from(self.dt))
    }

    /// Index of the robot agent, if the window has one.
    pub fn robot_index(&self) -> Option<usize> {
        self.agents.iter().position(|a| a.is_robot)
    }

    /// Frame id of the first step.
    pub fn start_frame(&self) -> i64 {
        self.frames[0]
    }

    /// Positions in model coordinates (`native × coord_scale`), same layout as `positions`.
    pub fn model_positions(&self) -> Vec<[f32; 2]> {
        self.positions
            .iter()
            .map(|&p| self.coord_scale.to_model(p))
            .collect()
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A small window with `n` agents on straight lines, for tests across the crate.
    pub(crate) fn straight_window(n: usize, t_obs: usize, t_pred: usize) -> Window {
        let t = t_obs + t_pred;
        let mut positions = Vec::with_capacity(n * t);
        for i in 0..n {
            for s in 0..t {
                positions.push([i as f32 + 0.5 * s as f32, 2.0 * i as f32 - 0.25 * s as f32]);
            }
        }
        Window {
            scene: "toy".into(),
            source: "toy.txt".into(),
            frames: (0..t as i64).map(|f| 10 * f).collect(),
            t_obs,
            t_pred,
            dt: 0.4,
            unit: Unit::Meters,
            coord_scale: CoordScale::IDENTITY,
            agents: (0..n as i64).map(AgentInfo::pedestrian).collect(),
            positions,
        }
    }

    #[test]
    fn coord_scale_round_trips() {
        for scale in [1.0_f32, 0.0356, 1.86, 1e-3] {
            let s = CoordScale(scale);
            for p in [[0.0, 0.0], [757.0, 918.5], [-12.25, 3.5e3]] {
                let back = s.to_native(s.to_model(p));
                for k in 0..2 {
                    let tol = 1e-6 * p[k].abs().max(1.0);
                    assert!(
                        (back[k] - p[k]).abs() <= tol,
                        "{p:?} -> {back:?} at {scale}"
                    );
                }
            }
            assert!((s.length_to_native(s.to_model([2.0, 0.0])[0]) - 2.0).abs() < 1e-5);
        }
    }

    #[test]
    fn observed_speed_is_the_mean_step_length_over_dt() {
        // Straight walkers step (0.5, -0.25) m every 0.4 s: 1.3975 m/s.
        let mut w = straight_window(2, 4, 3);
        let want = 0.5f64.hypot(0.25) / 0.4;
        assert!((w.observed_speed(1) - want).abs() < 1e-6);
        // Only observed steps count: a jump in the future changes nothing.
        w.positions[6] = [100.0, 100.0];
        assert!((w.observed_speed(0) - want).abs() < 1e-6);
        // A standing agent, and a window with one observed step.
        let t = w.seq_len();
        for p in &mut w.positions[t..2 * t] {
            *p = [3.0, 3.0];
        }
        assert_eq!(w.observed_speed(1), 0.0);
        assert_eq!(straight_window(1, 1, 3).observed_speed(0), 0.0);
    }

    #[test]
    fn accessors_follow_agent_major_layout() {
        let w = straight_window(3, 2, 3);
        assert_eq!(w.seq_len(), 5);
        assert_eq!(w.num_agents(), 3);
        assert_eq!(w.pos(2, 4), [4.0, 3.0]);
        assert_eq!(w.track(1)[0], [1.0, 2.0]);
        assert_eq!(w.track(1).len(), 5);
        assert_eq!(w.robot_index(), None);
        assert_eq!(w.start_frame(), 0);
    }
}
