//! Scenarios of the simulated crowd dataset (paper Sec. IV-A, design §11): one robot and
//! 15-29 pedestrians, 3-5 groups of 2-4 walking together, in varied crossing layouts, recorded
//! at 10 FPS.
//!
//! ```text
//! seed, index ──► StdRng ──► layout, counts, groups, starts, goals, speeds ──► World
//! World ──(5 SFM steps of 0.02 s per frame)──► Recording: rows (frame, id, x, y) + agent table
//! ```
//!
//! Layouts (ours; the paper says "varied crossing layouts" and cites crowd_sim): `counter_flow`
//! (two opposing streams along x), `crossing` (streams along x and y), `circle` (starts on a
//! circle, goals opposite) and `random` (starts and goals anywhere on the arena's border). The
//! robot always crosses the arena through the crowd. Pedestrians enter over the first seconds,
//! a group together, so windows see the crowd at varied densities.

use glam::DVec2;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};
use sgm_data::SimAgent;

use crate::groups::GroupParams;
use crate::probe::{FollowParams, Probe, follow};
use crate::sfm::{Agent, SfmParams, step};

/// Where agents start and go.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Layout {
    /// Two opposing streams along x.
    CounterFlow,
    /// One stream along x, one along y.
    Crossing,
    /// Starts on a circle, goals at the opposite point.
    Circle,
    /// Starts and goals anywhere on the border.
    Random,
    /// The `follow` interaction probe ([`crate::probe`]), not one of the crowd's layouts.
    Follow,
}

impl Layout {
    /// All layouts, in the order a scenario index cycles through them.
    pub const ALL: [Layout; 4] = [
        Layout::CounterFlow,
        Layout::Crossing,
        Layout::Circle,
        Layout::Random,
    ];
}

/// What a scenario may contain; defaults are the paper's (or design §11's) where they say.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScenarioConfig {
    /// Pedestrians, inclusive range (paper: 15-29).
    pub pedestrians: [usize; 2],
    /// Groups, inclusive range (paper: 3-5).
    pub groups: [usize; 2],
    /// Members of a group, inclusive range (paper: 2-4).
    pub group_size: [usize; 2],
    /// Preferred speed ~ N(mean, std), m/s (design §11: N(1.34, 0.26)), clipped to
    /// [`ScenarioConfig::speed_clip`].
    pub speed_mean: f64,
    #[allow(missing_docs)]
    pub speed_std: f64,
    /// Bounds on a sampled speed, m/s (ours).
    pub speed_clip: [f64; 2],
    /// Body radius, m (design §11: about 0.3).
    pub radius: f64,
    /// Side of the square arena, m (ours).
    pub arena: f64,
    /// Pedestrians enter within this many seconds of the start (ours).
    pub entry_spread: f64,
    /// Robot preferred speed, m/s (ours; a Scout Mini in a crowd).
    pub robot_speed: f64,
    /// Robot radius, m (ours).
    pub robot_radius: f64,
    /// Frames per second of the recording (paper: 10).
    pub fps: f64,
    /// Longest recording, s (ours).
    pub max_seconds: f64,
    /// Pedestrian model.
    pub sfm: SfmParams,
    /// Group model.
    pub group_forces: GroupParams,
    /// An interaction probe instead of the crowd ([`crate::probe`]; ours, not the paper's).
    pub probe: Option<Probe>,
}

impl Default for ScenarioConfig {
    fn default() -> Self {
        Self {
            pedestrians: [15, 29],
            groups: [3, 5],
            group_size: [2, 4],
            speed_mean: 1.34,
            speed_std: 0.26,
            speed_clip: [0.6, 2.0],
            radius: 0.3,
            arena: 14.0,
            entry_spread: 6.0,
            robot_speed: 1.0,
            robot_radius: 0.35,
            fps: 10.0,
            max_seconds: 40.0,
            sfm: SfmParams::default(),
            group_forces: GroupParams::default(),
            probe: None,
        }
    }
}

impl ScenarioConfig {
    /// Checks the ranges; the message names the key.
    pub fn validate(&self) -> Result<(), String> {
        for (name, [lo, hi]) in [
            ("pedestrians", self.pedestrians),
            ("groups", self.groups),
            ("group_size", self.group_size),
        ] {
            if lo > hi {
                return Err(format!("scenario.{name}: [{lo}, {hi}] is empty"));
            }
        }
        if self.group_size[0] < 2 {
            return Err("scenario.group_size: a group has at least 2 members".into());
        }
        if self.groups[1] * self.group_size[0] > self.pedestrians[0] {
            return Err(format!(
                "scenario: {} groups of at least {} do not fit in {} pedestrians",
                self.groups[1], self.group_size[0], self.pedestrians[0]
            ));
        }
        if !(self.sfm.dt > 0.0 && self.sfm.dt <= 0.1) {
            return Err(format!(
                "scenario.sfm.dt must be in (0, 0.1] s, found {}",
                self.sfm.dt
            ));
        }
        let per_frame = 1.0 / (self.fps * self.sfm.dt);
        if (per_frame - per_frame.round()).abs() > 1e-9 {
            return Err(format!(
                "scenario.sfm.dt ({}) must divide a frame (1/{} s)",
                self.sfm.dt, self.fps
            ));
        }
        Ok(())
    }
}

/// A sampled scenario, ready to simulate.
#[derive(Debug, Clone, PartialEq)]
pub struct World {
    /// Layout used.
    pub layout: Layout,
    /// The robot (index 0) and the pedestrians.
    pub agents: Vec<Agent>,
    /// Number of groups.
    pub groups: usize,
}

/// A simulated scenario: what the files hold.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    /// Layout used.
    pub layout: Layout,
    /// `(frame, agent, x, y)` of every active agent at every frame.
    pub rows: Vec<(i64, i64, f64, f64)>,
    /// The agent table: robot flag and ground-truth group.
    pub agents: Vec<SimAgent>,
    /// Frames recorded.
    pub frames: usize,
}

/// The generator of scenario `index` for `seed`: independent of every other scenario.
pub fn scenario_rng(seed: u64, index: usize) -> StdRng {
    StdRng::seed_from_u64(
        seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ (index as u64 + 1).wrapping_mul(0xBF58_476D_1CE4_E5B9),
    )
}

fn range(rng: &mut StdRng, [lo, hi]: [usize; 2]) -> usize {
    rng.random_range(lo..=hi)
}

/// A start and a goal for a walker of stream `stream` in `layout`, on an arena of side `s`
/// centred on the origin.
fn start_goal(rng: &mut StdRng, layout: Layout, stream: usize, s: f64) -> (DVec2, DVec2) {
    let h = s / 2.0;
    let lane = |rng: &mut StdRng| rng.random_range(-0.35 * s..0.35 * s);
    let dir = if stream.is_multiple_of(2) { 1.0 } else { -1.0 };
    match layout {
        Layout::CounterFlow => {
            let (y0, y1) = (lane(rng), lane(rng));
            (DVec2::new(-dir * h, y0), DVec2::new(dir * h, y1))
        }
        Layout::Crossing => {
            let (a, b) = (lane(rng), lane(rng));
            if stream.is_multiple_of(2) {
                (DVec2::new(-h, a), DVec2::new(h, b))
            } else {
                (DVec2::new(a, -h), DVec2::new(b, h))
            }
        }
        Layout::Circle => {
            let phi = rng.random_range(0.0..std::f64::consts::TAU);
            let p = DVec2::from_angle(phi) * h;
            let jitter = DVec2::new(lane(rng), lane(rng)) * 0.1;
            (p, -p + jitter)
        }
        Layout::Random => {
            let border = |rng: &mut StdRng| {
                let t = rng.random_range(-h..h);
                match rng.random_range(0..4) {
                    0 => DVec2::new(-h, t),
                    1 => DVec2::new(h, t),
                    2 => DVec2::new(t, -h),
                    _ => DVec2::new(t, h),
                }
            };
            let a = border(rng);
            let mut b = border(rng);
            while (b - a).length() < h {
                b = border(rng);
            }
            (a, b)
        }
        // `sample` draws from `Layout::ALL`, the crowd's layouts; the probe is `crate::probe`.
        Layout::Follow => unreachable!("the follow probe has no starts and goals"),
    }
}

/// Scenario `index` of `seed`, recorded: the crowd ([`sample`] and [`World::simulate`]) or
/// the probe `cfg.probe` names.
pub fn record(cfg: &ScenarioConfig, seed: u64, index: usize) -> Recording {
    match cfg.probe {
        None => sample(cfg, seed, index).simulate(cfg),
        Some(Probe::Follow) => follow(cfg, &FollowParams::default(), seed, index),
    }
}

/// Samples scenario `index` of `seed`.
pub fn sample(cfg: &ScenarioConfig, seed: u64, index: usize) -> World {
    let mut rng = scenario_rng(seed, index);
    let layout = Layout::ALL[index % Layout::ALL.len()];
    let n = range(&mut rng, cfg.pedestrians);
    let g = range(&mut rng, cfg.groups);
    let mut sizes: Vec<usize> = (0..g).map(|_| range(&mut rng, cfg.group_size)).collect();
    // 5 groups of 4 do not fit in 15: shrink the largest until they do (validate() ensures
    // groups of the smallest size always fit).
    while sizes.iter().sum::<usize>() > n {
        let k = (0..g).max_by_key(|&k| (sizes[k], k)).expect("g ≥ 1");
        sizes[k] -= 1;
    }
    let speed = Normal::new(cfg.speed_mean, cfg.speed_std).expect("a finite, positive std");
    let draw_speed = |rng: &mut StdRng| {
        speed
            .sample(rng)
            .clamp(cfg.speed_clip[0], cfg.speed_clip[1])
    };
    let s = cfg.arena;

    // The robot crosses along x, against the first stream.
    let robot = Agent {
        id: 0,
        pos: DVec2::new(s / 2.0, rng.random_range(-1.0..1.0)),
        vel: DVec2::ZERO,
        goal: DVec2::new(-s / 2.0, rng.random_range(-1.0..1.0)),
        speed: cfg.robot_speed,
        radius: cfg.robot_radius,
        group: None,
        robot: true,
        start: 0.0,
        active: false,
        arrived: false,
    };
    let mut agents = vec![robot];
    // Units that enter together: each group, then each singleton.
    let singles = n - sizes.iter().sum::<usize>();
    let units: Vec<(Option<usize>, usize)> = sizes
        .iter()
        .enumerate()
        .map(|(k, &m)| (Some(k), m))
        .chain((0..singles).map(|_| (None, 1)))
        .collect();
    for (u, (group, members)) in units.into_iter().enumerate() {
        let (start, goal) = start_goal(&mut rng, layout, u, s);
        let entry = rng.random_range(0.0..cfg.entry_spread);
        let unit_speed = draw_speed(&mut rng);
        let towards = (goal - start).normalize_or_zero();
        let side = towards.perp();
        for m in 0..members {
            // Members abreast, 0.7 m apart, then a little jitter; pushed back into the arena
            // behind the start line so nobody spawns on another.
            let offset = (m as f64 - (members as f64 - 1.0) / 2.0) * 0.7;
            let jitter = DVec2::new(rng.random_range(-0.1..0.1), rng.random_range(-0.1..0.1));
            let pos = start + side * offset + jitter - towards * 0.5;
            let speed = if group.is_some() {
                unit_speed * rng.random_range(0.97..1.03)
            } else {
                unit_speed
            };
            agents.push(Agent {
                id: agents.len() as i64,
                pos,
                vel: DVec2::ZERO,
                goal: goal + side * offset,
                speed,
                radius: cfg.radius,
                group,
                robot: false,
                start: entry,
                active: false,
                arrived: false,
            });
        }
    }
    World {
        layout,
        agents,
        groups: g,
    }
}

impl World {
    /// Ground-truth group id per agent: group k is `k`; a pedestrian alone has its own group
    /// `groups + id`; the robot has none.
    pub fn agent_table(&self) -> Vec<SimAgent> {
        self.agents
            .iter()
            .map(|a| SimAgent {
                id: a.id,
                robot: a.robot,
                group: if a.robot {
                    None
                } else {
                    Some(a.group.map_or(self.groups as i64 + a.id, |g| g as i64))
                },
            })
            .collect()
    }

    /// Runs the scenario to the end (everyone arrived, or `cfg.max_seconds`), recording every
    /// active agent at every frame.
    pub fn simulate(mut self, cfg: &ScenarioConfig) -> Recording {
        let per_frame = (1.0 / (cfg.fps * cfg.sfm.dt)).round() as usize;
        let frames = (cfg.max_seconds * cfg.fps).round() as usize;
        let agents = self.agent_table();
        let mut rows = Vec::new();
        let mut t = 0.0;
        let mut recorded = 0;
        for frame in 0..frames {
            for _ in 0..per_frame {
                step(&mut self.agents, t, &cfg.sfm, &cfg.group_forces, None);
                t += cfg.sfm.dt;
            }
            for a in self.agents.iter().filter(|a| a.active) {
                rows.push((frame as i64, a.id, a.pos.x, a.pos.y));
            }
            recorded = frame + 1;
            if self.agents.iter().all(|a| a.arrived) {
                break;
            }
        }
        Recording {
            layout: self.layout,
            rows,
            agents,
            frames: recorded,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scenarios_have_the_papers_counts_and_differ_by_index() {
        let cfg = ScenarioConfig::default();
        for index in 0..12 {
            let w = sample(&cfg, 3, index);
            let peds = w.agents.iter().filter(|a| !a.robot).count();
            assert!((15..=29).contains(&peds), "{peds} pedestrians");
            assert!((3..=5).contains(&w.groups));
            for k in 0..w.groups {
                let m = w.agents.iter().filter(|a| a.group == Some(k)).count();
                assert!((2..=4).contains(&m), "group {k} has {m}");
            }
            assert_eq!(w.agents.iter().filter(|a| a.robot).count(), 1);
            assert_eq!(w.layout, Layout::ALL[index % 4]);
        }
        assert_ne!(sample(&cfg, 3, 0), sample(&cfg, 3, 4));
        assert_eq!(sample(&cfg, 3, 5), sample(&cfg, 3, 5));
    }

    #[test]
    fn a_simulated_scenario_moves_everyone_towards_their_goal_without_overlaps() {
        let cfg = ScenarioConfig::default();
        let w = sample(&cfg, 1, 1);
        let n = w.agents.len();
        let goals: std::collections::HashMap<i64, (f64, f64)> = w
            .agents
            .iter()
            .map(|a| (a.id, (a.goal.x, a.goal.y)))
            .collect();
        let rec = w.simulate(&cfg);
        // Each agent's distance to its goal, at its first and its last recorded frame.
        let mut first_last: std::collections::BTreeMap<i64, (f64, f64)> = Default::default();
        for &(_, id, x, y) in &rec.rows {
            let g = goals[&id];
            let d = (x - g.0).hypot(y - g.1);
            first_last.entry(id).or_insert((d, d)).1 = d;
        }
        // Each ends within a tenth of its starting distance (here 3-5 % is left: the arrival
        // radius), the robot included.
        assert_eq!(first_last.len(), n);
        for (id, (first, last)) in &first_last {
            assert!(
                *last < 0.1 * first,
                "agent {id} ended {last} m from its goal, having started {first} m from it"
            );
        }
        assert!(rec.frames > 100, "{} frames", rec.frames);
        let mut by_frame: std::collections::BTreeMap<i64, Vec<(f64, f64)>> = Default::default();
        for &(f, _, x, y) in &rec.rows {
            by_frame.entry(f).or_default().push((x, y));
        }
        // Bodies may press into each other a little in a dense crossing, never pass through.
        let mut worst: f64 = f64::INFINITY;
        for pts in by_frame.values() {
            for (i, a) in pts.iter().enumerate() {
                for b in &pts[i + 1..] {
                    worst = worst.min(((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt());
                }
            }
        }
        assert!(worst > 0.35, "two agents came within {worst} m");
        let ids: std::collections::HashSet<i64> = rec.rows.iter().map(|r| r.1).collect();
        assert_eq!(ids.len(), n, "every agent appears");
    }

    #[test]
    fn bad_ranges_are_errors_naming_the_key() {
        let cfg = ScenarioConfig {
            group_size: [1, 3],
            ..Default::default()
        };
        assert!(cfg.validate().unwrap_err().contains("group_size"));
        let mut cfg = ScenarioConfig::default();
        cfg.sfm.dt = 0.03;
        assert!(cfg.validate().unwrap_err().contains("divide a frame"));
        assert!(ScenarioConfig::default().validate().is_ok());
    }
}
