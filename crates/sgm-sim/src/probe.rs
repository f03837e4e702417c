//! Interaction probes: scenarios in which an agent's future is decided by a neighbour's
//! observed motion, so that a model which cannot see its neighbours cannot predict them
//! (docs/design.md, "Each agent's neighbourhood"). They test the social path; they are not the
//! paper's benchmark and are reported beside it.
//!
//! `follow` (kinematic, no social forces):
//!
//! ```text
//! chains of 3-4 walkers; the head walks straight for U(1, 3) s, then turns by ±U(40°, 100°)
//! over 1 s (towards the arena's centre with p = 0.7), and again, at a speed of U(1.0, 1.6) m/s;
//! walker m of a chain is where the head was m·τ earlier (τ = 1 s, about 1.3 m behind its
//! predecessor), plus N(0, σ) position noise
//! ```
//!
//! A follower's next second is its predecessor's last observed second (T_obs = 1 s at 10 FPS),
//! so its turns are visible in the predecessor's observed track and nowhere in its own. A robot
//! walks a straight line along the arena's edge, so the files have the crowd's format (robot
//! flag, a group per chain).
//!
//! Dimension legend: none (plain positions in metres, frames at `fps`).

use glam::DVec2;
use rand::RngExt;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};
use sgm_data::SimAgent;

use crate::scenario::{Layout, Recording, ScenarioConfig, scenario_rng};

/// Which probe a dataset holds (`None` in [`ScenarioConfig::probe`]: the crowd).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Probe {
    /// Chains of walkers, each repeating its predecessor's path one second later.
    Follow,
}

impl Probe {
    /// The probe called `name` (`follow`), or an error listing the names.
    pub fn parse(name: &str) -> Result<Self, String> {
        match name {
            "follow" => Ok(Self::Follow),
            other => Err(format!("unknown probe {other:?}: expected \"follow\"")),
        }
    }
}

/// Settings of the `follow` probe.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FollowParams {
    /// Chains per scenario, inclusive.
    pub chains: [usize; 2],
    /// Walkers per chain, inclusive.
    pub chain_len: [usize; 2],
    /// Delay between a walker and its successor, s.
    pub delay: f64,
    /// Straight stretches, s.
    pub straight: [f64; 2],
    /// Turn angles, degrees (either sign).
    pub turn_deg: [f64; 2],
    /// Time a turn takes, s.
    pub turn_time: f64,
    /// Head speed, m/s.
    pub speed: [f64; 2],
    /// Std of the position noise, m.
    pub noise: f64,
}

impl Default for FollowParams {
    fn default() -> Self {
        Self {
            chains: [4, 6],
            chain_len: [3, 4],
            delay: 1.0,
            straight: [1.0, 3.0],
            turn_deg: [40.0, 100.0],
            turn_time: 1.0,
            speed: [1.0, 1.6],
            noise: 0.01,
        }
    }
}

/// The head's path of one chain, sampled at every frame from `-lead` frames (before the
/// recording, straight) to `frames`.
fn head_path(
    rng: &mut impl RngExt,
    p: &FollowParams,
    start: DVec2,
    heading: f64,
    dt: f64,
    lead: usize,
    frames: usize,
) -> Vec<DVec2> {
    let speed = rng.random_range(p.speed[0]..p.speed[1]);
    let mut pos = start - DVec2::from_angle(heading) * speed * dt * lead as f64;
    let mut heading = heading;
    let mut path = Vec::with_capacity(lead + frames);
    // Straight before the recording starts; then alternate straight stretches and turns.
    let mut straight_left = lead as f64 * dt + rng.random_range(p.straight[0]..p.straight[1]);
    let mut turn_left = 0.0;
    let mut turn_rate = 0.0;
    for _ in 0..lead + frames {
        path.push(pos);
        if turn_left > 0.0 {
            heading += turn_rate * dt;
            turn_left -= dt;
            if turn_left <= 1e-9 {
                straight_left = rng.random_range(p.straight[0]..p.straight[1]);
            }
        } else {
            straight_left -= dt;
            if straight_left <= 1e-9 {
                let angle = rng.random_range(p.turn_deg[0]..p.turn_deg[1]).to_radians();
                // Towards the centre (the origin) with p = 0.7.
                let dir = DVec2::from_angle(heading);
                let to_centre = -pos;
                let left_is_in = dir.perp_dot(to_centre) > 0.0;
                let left = if rng.random_bool(0.7) {
                    left_is_in
                } else {
                    !left_is_in
                };
                let sign = if left { 1.0 } else { -1.0 };
                turn_rate = sign * angle / p.turn_time;
                turn_left = p.turn_time;
            }
        }
        pos += DVec2::from_angle(heading) * speed * dt;
    }
    path
}

/// Scenario `index` of the `follow` probe for `seed`, recorded at `cfg.fps` for
/// `cfg.max_seconds`.
pub fn follow(cfg: &ScenarioConfig, p: &FollowParams, seed: u64, index: usize) -> Recording {
    let mut rng = scenario_rng(seed, index);
    let dt = 1.0 / cfg.fps;
    let frames = (cfg.max_seconds * cfg.fps).round() as usize;
    let delay = (p.delay / dt).round() as usize;
    let h = cfg.arena / 2.0;
    let chains = rng.random_range(p.chains[0]..=p.chains[1]);
    let noise = Normal::new(0.0, p.noise).expect("a finite, non-negative std");
    let mut rows = Vec::new();
    let mut agents = vec![SimAgent {
        id: 0,
        robot: true,
        group: None,
    }];
    // The robot: a straight line along the arena's lower edge at 1 m/s.
    let robot_y = -h - 2.0;
    for frame in 0..frames {
        let x = -h + cfg.robot_speed * dt * frame as f64;
        rows.push((frame as i64, 0, x, robot_y));
    }
    let mut next_id = 1i64;
    for chain in 0..chains {
        let members = rng.random_range(p.chain_len[0]..=p.chain_len[1]);
        let lead = (members - 1) * delay;
        let start = DVec2::new(rng.random_range(-h..h), rng.random_range(-h..h));
        let heading = rng.random_range(0.0..std::f64::consts::TAU);
        let path = head_path(&mut rng, p, start, heading, dt, lead, frames);
        for m in 0..members {
            let id = next_id;
            next_id += 1;
            agents.push(SimAgent {
                id,
                robot: false,
                group: Some(chain as i64),
            });
            for frame in 0..frames {
                let at = path[lead + frame - m * delay];
                let (nx, ny) = (noise.sample(&mut rng), noise.sample(&mut rng));
                rows.push((frame as i64, id, at.x + nx, at.y + ny));
            }
        }
    }
    rows.sort_by_key(|&(frame, id, _, _)| (frame, id));
    Recording {
        layout: Layout::Follow,
        rows,
        agents,
        frames,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn track(rec: &Recording, id: i64) -> Vec<DVec2> {
        rec.rows
            .iter()
            .filter(|r| r.1 == id)
            .map(|r| DVec2::new(r.2, r.3))
            .collect()
    }

    #[test]
    fn a_follower_is_where_its_predecessor_was_one_second_earlier() {
        let cfg = ScenarioConfig {
            max_seconds: 12.0,
            ..Default::default()
        };
        let p = FollowParams {
            noise: 0.0,
            ..Default::default()
        };
        let rec = follow(&cfg, &p, 3, 0);
        assert_eq!(rec.frames, 120);
        assert_eq!(rec.layout, Layout::Follow);
        let (head, next) = (track(&rec, 1), track(&rec, 2));
        assert_eq!(head.len(), 120);
        for f in 10..120 {
            assert!((next[f] - head[f - 10]).length() < 1e-9, "frame {f}");
        }
        // The head turns: its heading changes by more than 30° somewhere.
        let turned = (11..120).any(|f| {
            let a = head[f] - head[f - 1];
            let b = head[f - 10] - head[f - 11];
            a.angle_to(b).abs() > 30f64.to_radians()
        });
        assert!(turned);
        // Chains share a group, the robot has none; the same seed gives the same rows.
        assert!(rec.agents[0].robot && rec.agents[0].group.is_none());
        assert_eq!(rec.agents[1].group, rec.agents[2].group);
        assert_eq!(follow(&cfg, &p, 3, 0), rec);
        assert_ne!(follow(&cfg, &p, 3, 1), rec);
    }

    #[test]
    fn probe_names_parse() {
        assert_eq!(Probe::parse("follow"), Ok(Probe::Follow));
        assert!(Probe::parse("yield").unwrap_err().contains("follow"));
    }
}
