//! The robot navigation experiment (paper Table "Physical experiment"; design §12): a robot
//! driven by [`ControllerParams`] crosses a simulated crowd to its goal, in three variants that
//! differ only in what the controller is told about the pedestrians.
//!
//! ```text
//! every frame (0.1 s):  every agent in the scene (id, position) ──► online forecaster (SGM
//!                       through sgm_model::Predictor, CV) ──► K modes + π per pedestrian
//!                       ──► controller ──► robot acceleration, held for the frame's SFM steps
//!                       (0.02 s) while the crowd moves
//! ```
//!
//! - [`Variant::Reactive`]: repulsion from the pedestrians' current positions only (λ = 0).
//! - [`Variant::ConstantVelocity`]: also from their constant-velocity futures.
//! - [`Variant::Sgm`]: also from SGM's K modes, weighted by π, predicted online by the same
//!   [`Predictor`] a robot would run (the robot is in the scene, as the ego).
//!
//! Each variant is steered one of two ways ([`Steering`]): by the social-force controller
//! ([`crate::controller`]), which sums a push from every mode, or by the sampling planner
//! ([`crate::planner`]), which picks the velocity whose expected risk over the modes is least.
//!
//! Both forecasters see the crowd the same way, frame by frame ([`OnlineForecaster`]): the
//! predictor keeps the histories (an agent that entered less than T_obs frames ago gets its
//! first velocity walked back, and is forecast from its second frame on; see
//! [`sgm_model::predictor`]); constant velocity uses each agent's last two frames. Pedestrians
//! react to the robot with the SFM, as to each other.
//!
//! Per trial: success = goal reached, no collision (robot and pedestrian bodies overlapping at
//! any SFM step), within the time limit; time to goal; minimum clearance (the smallest gap
//! between the robot's body and a pedestrian's, m; negative is an overlap); minimum
//! time-to-collision (at every frame, for every pedestrian, the time until the two bodies touch
//! if both kept their velocities, capped at [`NavConfig::ttc_cap`]); prediction time per frame.

use std::time::Instant;

use anyhow::{Context, Result, ensure};
use glam::DVec2;
use serde::{Deserialize, Serialize};
use sgm_core::decoding::Decoding;
use sgm_model::{Observation, Predictor, PredictorSettings};

use crate::controller::{ControllerParams, Modes, Perceived, RobotState};
use crate::planner::PlannerParams;
use crate::scenario::{ScenarioConfig, World, sample};
use crate::sfm::step;

/// Which information the controller gets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Variant {
    /// Current positions only.
    Reactive,
    /// Constant-velocity forecasts.
    ConstantVelocity,
    /// SGM's forecasts.
    Sgm,
}

/// How the robot turns what it is told into an acceleration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Steering {
    /// The social-force controller: a push from every mode ([`ControllerParams::command`]).
    Force,
    /// The sampling planner: the least risky velocity ([`PlannerParams::command`]).
    Planner,
}

impl Steering {
    /// Both, in table order.
    pub const ALL: [Steering; 2] = [Steering::Force, Steering::Planner];

    /// The row label of `variant` steered this way.
    pub fn label(self, variant: Variant) -> String {
        let head = match self {
            Steering::Force => "SFM",
            Steering::Planner => "planner",
        };
        let tail = match variant {
            Variant::Reactive => " (current positions)",
            Variant::ConstantVelocity => " + constant velocity",
            Variant::Sgm => " + SGM",
        };
        format!("{head}{tail}")
    }
}

/// The controllers' parameters, as `sgm-sim navigate --params FILE` reads them (TOML; every key
/// optional, defaulting to the values in [`ControllerParams`] and [`PlannerParams`]).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NavParams {
    /// The social-force controller (also the planner's τ, a_max, cutoff and reflex force).
    pub controller: ControllerParams,
    /// The sampling planner.
    pub planner: PlannerParams,
}

impl NavParams {
    /// Reads a `--params` file.
    ///
    /// # Errors
    /// An unreadable file, or TOML that is not these parameters: the message names the file,
    /// and the line, column and key that are wrong.
    pub fn read(path: &std::path::Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        toml::from_str(&text)
            .map_err(|e| anyhow::anyhow!("{}: not navigate parameters: {e}", path.display()))
    }
}

/// The experiment's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct NavConfig {
    /// The crowd (the dataset's defaults).
    pub scenario: ScenarioConfig,
    /// The robot's social-force controller.
    pub controller: ControllerParams,
    /// The robot's sampling planner.
    pub planner: PlannerParams,
    /// Which of the two steers.
    pub steering: Steering,
    /// Longest trial, s (a 14 m crossing at 1 m/s takes about 14 s).
    pub time_limit: f64,
    /// Time-to-collision above this counts as this, s.
    pub ttc_cap: f64,
}

impl Default for NavConfig {
    fn default() -> Self {
        Self {
            scenario: ScenarioConfig::default(),
            controller: ControllerParams::default(),
            planner: PlannerParams::default(),
            steering: Steering::Force,
            time_limit: 40.0,
            ttc_cap: 10.0,
        }
    }
}

/// Scenario `trial` of the navigation experiment for `seed`. The seed is salted, so the
/// navigation crowds never coincide with `sgm-sim generate`'s for the same seed.
pub fn trial_world(cfg: &ScenarioConfig, seed: u64, trial: usize) -> World {
    sample(cfg, seed ^ 0x6E61_7669_6761_7465, trial)
}

/// What one trial recorded.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrialResult {
    /// Goal reached within the time limit.
    pub reached: bool,
    /// Bodies overlapped at some SFM step.
    pub collided: bool,
    /// Time the robot reached its goal, s.
    pub time_to_goal: Option<f64>,
    /// Smallest body-to-body gap to any pedestrian, m.
    pub min_clearance: f64,
    /// Smallest time-to-collision, s (capped).
    pub min_ttc: f64,
    /// The first body overlap, if any.
    pub first_contact: Option<Contact>,
    /// Mean forecaster time per frame, ms (0 for the reactive baseline).
    pub predict_ms: f64,
    /// Frames simulated.
    pub frames: usize,
}

/// The first overlap of the robot's body with a pedestrian's: when and how they met, to tell
/// a collision the robot drove into from one it could not escape.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Contact {
    /// The pedestrian's id.
    pub pedestrian: i64,
    /// Seconds since the robot entered the scene.
    pub after_entry: f64,
    /// The robot's speed, m/s.
    pub robot_speed: f64,
    /// The pedestrian's speed, m/s.
    pub pedestrian_speed: f64,
    /// Angle between the robot's heading and the direction to the pedestrian, degrees: 0
    /// straight ahead, 180 straight behind (90 where the robot stands still).
    pub bearing_deg: f64,
}

impl Contact {
    /// The contact of `robot` and `pedestrian` at simulation time `t`.
    pub fn between(robot: &crate::sfm::Agent, pedestrian: &crate::sfm::Agent, t: f64) -> Self {
        let to = pedestrian.pos - robot.pos;
        let bearing_deg = if robot.vel.length() < 1e-9 || to.length() < 1e-12 {
            90.0
        } else {
            robot.vel.angle_to(to).abs().to_degrees()
        };
        Self {
            pedestrian: pedestrian.id,
            after_entry: t - robot.start,
            robot_speed: robot.vel.length(),
            pedestrian_speed: pedestrian.vel.length(),
            bearing_deg,
        }
    }
}

impl TrialResult {
    /// Goal reached, no collision, within the time limit.
    pub fn success(&self) -> bool {
        self.reached && !self.collided
    }
}

/// One agent at one frame of a [`TrialTrace`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Traced {
    /// Its id.
    pub id: i64,
    /// Position, m.
    pub pos: DVec2,
    /// Whether it is the robot.
    pub robot: bool,
    /// Its social group, if any.
    pub group: Option<usize>,
}

/// The frame where the robot came closest to a pedestrian, with the forecasts it was given.
#[derive(Debug, Clone, PartialEq)]
pub struct Closest {
    /// Frame index.
    pub frame: usize,
    /// Per pedestrian id, the modes the controller saw (empty for the reactive baseline).
    pub forecasts: Vec<(i64, Modes)>,
}

/// A trial's full record, for plots and tests.
#[derive(Debug, Clone, Default)]
pub struct TrialTrace {
    /// Per frame, every agent in the scene.
    pub frames: Vec<Vec<Traced>>,
    /// The frame with the smallest clearance.
    pub closest: Option<Closest>,
}

/// Time until two discs at relative position `p` (m) with relative velocity `v` (m/s) touch
/// (combined radius `r`); 0 if they overlap, `None` if they never touch.
pub fn time_to_collision(p: DVec2, v: DVec2, r: f64) -> Option<f64> {
    let c = p.length_squared() - r * r;
    if c <= 0.0 {
        return Some(0.0);
    }
    let a = v.length_squared();
    let b = p.dot(v);
    if a < 1e-12 || b >= 0.0 {
        return None; // not approaching
    }
    let disc = b * b - a * c;
    if disc < 0.0 {
        return None;
    }
    Some((-b - disc.sqrt()) / a)
}

/// A forecaster fed the crowd frame by frame, as a robot's would be.
pub trait OnlineForecaster {
    /// Forgets everyone (a new trial); `robot` is the ego's id.
    fn reset(&mut self, robot: Option<i64>);
    /// Takes the frame at `time` and returns the modes of every agent it forecasts.
    ///
    /// # Errors
    /// A frame the forecaster refuses, or a model whose outputs cannot be read.
    fn step(&mut self, time: f64, frame: &[Observation]) -> Result<Vec<(i64, Modes)>>;
}

/// The live predictor with the decoding rules ([`sgm_core::decoding`]) applied to each frame's
/// forecast before the robot reads it: `sgm-sim navigate --min-risk --scene-modes`. With no rule
/// it is the predictor itself.
#[derive(Debug)]
pub struct SgmOnline {
    /// The model, fed the crowd frame by frame.
    pub predictor: Predictor,
    /// The rules.
    pub decoding: Decoding,
}

impl OnlineForecaster for SgmOnline {
    fn reset(&mut self, robot: Option<i64>) {
        let settings = PredictorSettings {
            robot,
            ..self.predictor.settings().clone()
        };
        self.predictor.clear();
        self.predictor.set_settings(settings);
    }

    fn step(&mut self, time: f64, frame: &[Observation]) -> Result<Vec<(i64, Modes)>> {
        self.predictor.update(time, frame)?;
        let mut forecasts = self
            .predictor
            .forecast()
            .map_err(|e| anyhow::anyhow!("reading SGM's forecast: {e:?}"))?;
        if self.decoding.any() {
            let history = self.predictor.history();
            self.decoding.apply_to_frame(&mut forecasts, &history);
        }
        Ok(forecasts
            .into_iter()
            .map(|f| {
                let modes = f
                    .modes
                    .into_iter()
                    .map(|m| {
                        let path = m.path.iter().map(|q| DVec2::new(q[0], q[1])).collect();
                        (path, f64::from(m.probability))
                    })
                    .collect();
                (f.id, modes)
            })
            .collect())
    }
}

/// Constant velocity from each agent's last two frames (standing still after one), `t_pred`
/// steps of `dt`: one mode of probability 1.
#[derive(Debug, Clone, PartialEq)]
pub struct OnlineConstantVelocity {
    /// Steps forecast.
    pub t_pred: usize,
    /// Seconds per step.
    pub dt: f64,
    last: std::collections::HashMap<i64, (f64, DVec2)>,
}

impl OnlineConstantVelocity {
    /// A forecaster of `t_pred` steps of `dt`.
    pub fn new(t_pred: usize, dt: f64) -> Self {
        Self {
            t_pred,
            dt,
            last: Default::default(),
        }
    }
}

impl OnlineForecaster for OnlineConstantVelocity {
    fn reset(&mut self, _robot: Option<i64>) {
        self.last.clear();
    }

    fn step(&mut self, time: f64, frame: &[Observation]) -> Result<Vec<(i64, Modes)>> {
        let mut out = Vec::with_capacity(frame.len());
        for o in frame {
            let p = DVec2::new(o.x, o.y);
            let v = match self.last.get(&o.id) {
                Some(&(t0, p0)) if time > t0 => (p - p0) / (time - t0),
                _ => DVec2::ZERO,
            };
            let path = (1..=self.t_pred)
                .map(|k| p + v * (k as f64 * self.dt))
                .collect();
            out.push((o.id, vec![(path, 1.0)]));
        }
        self.last = frame
            .iter()
            .map(|o| (o.id, (time, DVec2::new(o.x, o.y))))
            .collect();
        Ok(out)
    }
}

/// Runs one trial: `forecaster` is `None` for the reactive baseline.
pub fn run_trial(
    mut world: World,
    cfg: &NavConfig,
    mut forecaster: Option<&mut dyn OnlineForecaster>,
    mut trace: Option<&mut TrialTrace>,
) -> Result<TrialResult> {
    let sc = &cfg.scenario;
    let frame_dt = 1.0 / sc.fps;
    let per_frame = (frame_dt / sc.sfm.dt).round() as usize;
    ensure!(per_frame >= 1, "the SFM step must divide a frame");
    let robot_idx = world
        .agents
        .iter()
        .position(|a| a.robot)
        .ok_or_else(|| anyhow::anyhow!("a navigation world needs a robot"))?;
    let max_frames = (cfg.time_limit * sc.fps).round() as usize;
    if let Some(f) = forecaster.as_deref_mut() {
        f.reset(Some(world.agents[robot_idx].id));
    }
    let (mut min_clear, mut min_ttc) = (f64::INFINITY, cfg.ttc_cap);
    let mut closest_frame = f64::INFINITY;
    let (mut collided, mut time_to_goal) = (false, None);
    let mut first_contact = None;
    let (mut predict_s, mut predictions) = (0.0, 0usize);
    let mut t = 0.0;
    let mut frames = 0;
    for frame in 0..max_frames {
        let robot = &world.agents[robot_idx];
        let in_scene: Vec<usize> = (0..world.agents.len())
            .filter(|&i| world.agents[i].active)
            .collect();
        // Observe and forecast, online.
        let mut forecasts: Vec<Modes> = vec![Vec::new(); world.agents.len()];
        if let Some(f) = forecaster.as_deref_mut()
            && robot.active
        {
            let observed: Vec<Observation> = in_scene
                .iter()
                .map(|&i| {
                    let a = &world.agents[i];
                    Observation {
                        id: a.id,
                        x: a.pos.x,
                        y: a.pos.y,
                    }
                })
                .collect();
            let start = Instant::now();
            let out = f.step(frame as f64 * frame_dt, &observed)?;
            predict_s += start.elapsed().as_secs_f64();
            predictions += 1;
            let mut by_id: std::collections::HashMap<i64, Modes> = out.into_iter().collect();
            for &i in &in_scene {
                if let Some(modes) = by_id.remove(&world.agents[i].id) {
                    forecasts[i] = modes;
                }
            }
        }
        // Control.
        let state = RobotState {
            pos: robot.pos,
            vel: robot.vel,
            goal: robot.goal,
            speed: robot.speed,
            radius: robot.radius,
        };
        let perceived: Vec<Perceived> = in_scene
            .iter()
            .filter(|&&i| i != robot_idx)
            .map(|&i| Perceived {
                pos: world.agents[i].pos,
                radius: world.agents[i].radius,
                modes: std::mem::take(&mut forecasts[i]),
            })
            .collect();
        let command = match cfg.steering {
            Steering::Force => {
                cfg.controller
                    .command(&state, &perceived, forecaster.is_some(), frame_dt)
            }
            Steering::Planner => cfg
                .planner
                .command(&state, &perceived, &cfg.controller, frame_dt),
        };
        // Time-to-collision and the trace at this frame.
        if robot.active {
            for &i in in_scene.iter().filter(|&&i| i != robot_idx) {
                let p = &world.agents[i];
                if let Some(ttc) = time_to_collision(
                    robot.pos - p.pos,
                    robot.vel - p.vel,
                    robot.radius + p.radius,
                ) {
                    min_ttc = min_ttc.min(ttc);
                }
            }
        }
        let frame_clearance = in_scene
            .iter()
            .filter(|&&i| i != robot_idx && robot.active)
            .map(|&i| {
                let p = &world.agents[i];
                (robot.pos - p.pos).length() - robot.radius - p.radius
            })
            .fold(f64::INFINITY, f64::min);
        if let Some(tr) = trace.as_deref_mut() {
            tr.frames.push(
                in_scene
                    .iter()
                    .map(|&i| {
                        let a = &world.agents[i];
                        Traced {
                            id: a.id,
                            pos: a.pos,
                            robot: a.robot,
                            group: a.group,
                        }
                    })
                    .collect(),
            );
            if frame_clearance < closest_frame {
                closest_frame = frame_clearance;
                let forecasts = in_scene
                    .iter()
                    .filter(|&&i| i != robot_idx)
                    .zip(&perceived)
                    .map(|(&i, p)| (world.agents[i].id, p.modes.clone()))
                    .collect();
                tr.closest = Some(Closest { frame, forecasts });
            }
        }
        min_clear = min_clear.min(frame_clearance);
        // Move everyone for one frame.
        for _ in 0..per_frame {
            step(
                &mut world.agents,
                t,
                &sc.sfm,
                &sc.group_forces,
                Some(command),
            );
            t += sc.sfm.dt;
            let r = &world.agents[robot_idx];
            if r.active {
                for p in world.agents.iter().filter(|a| a.active && !a.robot) {
                    let gap = (r.pos - p.pos).length() - r.radius - p.radius;
                    min_clear = min_clear.min(gap);
                    if gap < 0.0 && first_contact.is_none() {
                        first_contact = Some(Contact::between(r, p, t));
                    }
                    collided |= gap < 0.0;
                }
            }
        }
        frames = frame + 1;
        if world.agents[robot_idx].arrived {
            time_to_goal = Some(t);
            break;
        }
    }
    Ok(TrialResult {
        reached: time_to_goal.is_some(),
        collided,
        time_to_goal,
        min_clearance: min_clear,
        min_ttc,
        first_contact,
        predict_ms: if predictions > 0 {
            predict_s * 1000.0 / predictions as f64
        } else {
            0.0
        },
        frames,
    })
}

/// Mean and standard deviation (population) of `v`; `None` when empty.
pub fn mean_std(v: &[f64]) -> Option<(f64, f64)> {
    if v.is_empty() {
        return None;
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    Some((mean, var.sqrt()))
}

/// One variant's row of the table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// Variant.
    pub variant: Variant,
    /// How it was steered.
    pub steering: Steering,
    /// Trials run.
    pub trials: usize,
    /// Fraction of successful trials.
    pub success_rate: f64,
    /// Trials with a collision.
    pub collisions: usize,
    /// Trials that ran out of time.
    pub timeouts: usize,
    /// Time to goal over the trials that reached it, s (mean, std).
    pub time_to_goal: Option<(f64, f64)>,
    /// Minimum clearance over all trials, m (mean, std).
    pub min_clearance: (f64, f64),
    /// Minimum time-to-collision over all trials, s (mean, std).
    pub min_ttc: (f64, f64),
    /// Prediction time per frame, ms (mean over trials).
    pub predict_ms: f64,
}

impl Summary {
    /// Summarises `results` of `variant` steered by `steering`.
    pub fn new(variant: Variant, steering: Steering, results: &[TrialResult]) -> Self {
        let n = results.len();
        let col = |f: &dyn Fn(&TrialResult) -> f64| results.iter().map(f).collect::<Vec<_>>();
        let times: Vec<f64> = results.iter().filter_map(|r| r.time_to_goal).collect();
        Self {
            variant,
            steering,
            trials: n,
            success_rate: results.iter().filter(|r| r.success()).count() as f64 / n.max(1) as f64,
            collisions: results.iter().filter(|r| r.collided).count(),
            timeouts: results.iter().filter(|r| !r.reached).count(),
            time_to_goal: mean_std(&times),
            min_clearance: mean_std(&col(&|r| r.min_clearance)).unwrap_or((f64::NAN, 0.0)),
            min_ttc: mean_std(&col(&|r| r.min_ttc)).unwrap_or((f64::NAN, 0.0)),
            predict_ms: mean_std(&col(&|r| r.predict_ms)).map_or(0.0, |m| m.0),
        }
    }

    fn cells(&self) -> Vec<String> {
        let pm = |(m, s): (f64, f64)| format!("{m:.2} ± {s:.2}");
        vec![
            self.steering.label(self.variant),
            format!("{:.0} %", 100.0 * self.success_rate),
            self.collisions.to_string(),
            self.timeouts.to_string(),
            self.time_to_goal.map_or("-".into(), pm),
            pm(self.min_clearance),
            pm(self.min_ttc),
            format!("{:.3}", self.predict_ms),
        ]
    }
}

/// The table header.
pub fn header() -> Vec<String> {
    [
        "controller",
        "success",
        "collisions",
        "timeouts",
        "time to goal (s)",
        "min clearance (m)",
        "min TTC (s)",
        "predict ms/step",
    ]
    .map(String::from)
    .to_vec()
}

/// The table, markdown or aligned text.
pub fn table(rows: &[Summary], markdown: bool) -> String {
    let cells: Vec<Vec<String>> = rows.iter().map(Summary::cells).collect();
    if markdown {
        sgm_core::report::markdown_table(&header(), &cells)
    } else {
        sgm_core::report::text_table(&header(), &cells)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Layout;
    use crate::sfm::Agent;

    fn agent(id: i64, pos: [f64; 2], goal: [f64; 2], speed: f64, robot: bool) -> Agent {
        Agent {
            id,
            pos: DVec2::from(pos),
            vel: DVec2::ZERO,
            goal: DVec2::from(goal),
            speed,
            radius: if robot { 0.35 } else { 0.3 },
            group: None,
            robot,
            start: 0.0,
            active: false,
            arrived: false,
        }
    }

    #[test]
    fn time_to_collision_by_hand() {
        // 5 m apart, closing at 2 m/s, radii summing to 1 m: touch after 2 s.
        let t = time_to_collision(DVec2::new(5.0, 0.0), DVec2::new(-2.0, 0.0), 1.0).unwrap();
        assert!((t - 2.0).abs() < 1e-12);
        assert_eq!(
            time_to_collision(DVec2::new(0.5, 0.0), DVec2::ZERO, 1.0),
            Some(0.0)
        );
        assert_eq!(
            time_to_collision(DVec2::new(5.0, 0.0), DVec2::new(2.0, 0.0), 1.0),
            None
        );
        // Passing 2 m to the side never touches.
        assert_eq!(
            time_to_collision(DVec2::new(5.0, 2.0), DVec2::new(-2.0, 0.0), 1.0),
            None
        );
    }

    /// Constant velocity from the last two frames, standing still after one; a reset forgets.
    #[test]
    fn online_constant_velocity_by_hand() {
        let mut cv = OnlineConstantVelocity::new(3, 0.1);
        let first = cv
            .step(
                0.0,
                &[Observation {
                    id: 4,
                    x: 1.0,
                    y: 2.0,
                }],
            )
            .unwrap();
        assert_eq!(first[0].1[0].0, vec![DVec2::new(1.0, 2.0); 3]);
        let second = cv
            .step(
                0.1,
                &[Observation {
                    id: 4,
                    x: 1.1,
                    y: 2.0,
                }],
            )
            .unwrap();
        let path = &second[0].1[0].0;
        assert!(
            (path[2] - DVec2::new(1.4, 2.0)).length() < 1e-12,
            "{path:?}"
        );
        assert_eq!(second[0].1[0].1, 1.0);
        cv.reset(None);
        let again = cv
            .step(
                0.2,
                &[Observation {
                    id: 4,
                    x: 1.2,
                    y: 2.0,
                }],
            )
            .unwrap();
        assert_eq!(again[0].1[0].0, vec![DVec2::new(1.2, 2.0); 3]);
    }

    fn scripted() -> World {
        World {
            layout: Layout::CounterFlow,
            agents: vec![
                agent(0, [0.0, 0.0], [8.0, 0.0], 1.0, true),
                agent(1, [4.0, 1.5], [4.0, 100.0], 0.0, false),
            ],
            groups: 0,
        }
    }

    #[test]
    fn a_scripted_crossing_reaches_the_goal_and_its_metrics_match_the_trace() {
        let cfg = NavConfig::default();
        // Alone: 7.5 m (to the 0.5 m arrival radius) at 1 m/s, plus τ = 0.5 s lost to reaching
        // speed from standstill (v = 1 − e^(−t/τ)): 8.0 s, to within an SFM step or two.
        let mut alone = scripted();
        alone.agents.truncate(1);
        let r = run_trial(alone, &cfg, None, None).unwrap();
        let t = r.time_to_goal.unwrap();
        assert!((t - 8.0).abs() < 0.1, "{t}");
        assert_eq!(r.min_clearance, f64::INFINITY);
        // Past the pedestrian: slower (it brakes and swerves), still successful.
        let mut trace = TrialTrace::default();
        let r = run_trial(scripted(), &cfg, None, Some(&mut trace)).unwrap();
        assert!(r.reached && !r.collided && r.success(), "{r:?}");
        assert_eq!(r.first_contact, None);
        let t_ped = r.time_to_goal.unwrap();
        assert!(t_ped > t && t_ped < 14.0, "{t_ped}");
        assert_eq!(r.predict_ms, 0.0);
        // Clearance recomputed from the per-frame trace: the trial's minimum is at most it (the
        // trial also checks between frames) and within a frame's travel of it.
        let from_trace = trace
            .frames
            .iter()
            .filter_map(|f| {
                let robot = f.iter().find(|a| a.robot)?;
                let ped = f.iter().find(|a| !a.robot)?;
                Some((robot.pos - ped.pos).length() - 0.65)
            })
            .fold(f64::INFINITY, f64::min);
        assert!(r.min_clearance <= from_trace + 1e-12, "{r:?} {from_trace}");
        assert!(from_trace - r.min_clearance < 0.11, "{r:?} {from_trace}");
        // The robot swerves away from the pedestrian: the gap exceeds the 0.85 m of a straight
        // line, but not absurdly.
        assert!((0.85..2.5).contains(&r.min_clearance), "{r:?}");
        // Never on a collision course with a standing pedestrian it passes: the TTC stays capped.
        assert_eq!(r.min_ttc, cfg.ttc_cap);
        assert_eq!(trace.frames.len(), r.frames);
    }

    /// Constant velocity that records what the trial asks of it.
    struct Counting {
        inner: OnlineConstantVelocity,
        resets: Vec<Option<i64>>,
        calls: Vec<(f64, Vec<i64>)>,
    }

    impl OnlineForecaster for Counting {
        fn reset(&mut self, robot: Option<i64>) {
            self.resets.push(robot);
            self.inner.reset(robot);
        }
        fn step(&mut self, time: f64, frame: &[Observation]) -> Result<Vec<(i64, Modes)>> {
            self.calls
                .push((time, frame.iter().map(|o| o.id).collect()));
            self.inner.step(time, frame)
        }
    }

    #[test]
    fn a_forecaster_is_reset_once_and_called_every_frame_with_everyone_in_the_scene() {
        // Constant velocity of a standing pedestrian is "stays there": with λ = 0.5 the push
        // is different from the reactive one, but the trial still succeeds. The forecaster is
        // reset once with the robot's id, then asked once for every frame the robot is in the
        // scene (all but the first, before anyone has entered), at the frame's time, with the
        // robot and the pedestrian.
        let cfg = NavConfig::default();
        let mut counting = Counting {
            inner: OnlineConstantVelocity::new(20, 0.1),
            resets: Vec::new(),
            calls: Vec::new(),
        };
        let mut trace = TrialTrace::default();
        let r = run_trial(scripted(), &cfg, Some(&mut counting), Some(&mut trace)).unwrap();
        assert!(r.success(), "{r:?}");
        assert!(r.predict_ms > 0.0);
        assert_eq!(counting.resets, [Some(0)]);
        let with_robot: Vec<usize> = (0..trace.frames.len())
            .filter(|&f| trace.frames[f].iter().any(|a| a.robot))
            .collect();
        assert_eq!(
            with_robot.len(),
            r.frames - 1,
            "the robot enters after frame 0"
        );
        assert_eq!(counting.calls.len(), with_robot.len(), "one call per frame");
        for (&frame, (time, ids)) in with_robot.iter().zip(&counting.calls) {
            assert!(
                (time - frame as f64 / cfg.scenario.fps).abs() < 1e-9,
                "{time}"
            );
            let mut seen: Vec<i64> = trace.frames[frame].iter().map(|a| a.id).collect();
            seen.sort();
            assert_eq!(ids, &seen, "frame {frame}");
            assert_eq!(ids, &[0, 1], "frame {frame}");
        }
    }

    /// A run of `time_limit` seconds whose controller has no repulsion.
    fn unrepelled(time_limit: f64) -> NavConfig {
        NavConfig {
            controller: ControllerParams {
                strength: 0.0,
                ..Default::default()
            },
            time_limit,
            ..Default::default()
        }
    }

    #[test]
    fn head_on_collisions_are_detected() {
        // A controller with no repulsion drives straight into a pedestrian walking at it.
        let cfg = unrepelled(6.0);
        let mut w = scripted();
        w.agents[1] = agent(1, [6.0, 0.0], [-20.0, 0.0], 1.0, false);
        w.agents[1].vel = DVec2::new(-1.0, 0.0);
        let r = run_trial(w, &cfg, None, None).unwrap();
        assert!(r.collided && !r.success(), "{r:?}");
        assert!(r.min_clearance < 0.0);
        assert_eq!(r.min_ttc, 0.0);
        // Met head on: the walker straight ahead, both walking, 5.35 m closed at about
        // 2 m/s after the robot's start-up.
        let c = r.first_contact.expect("a collision has a first contact");
        assert_eq!(c.pedestrian, 1);
        assert!(c.bearing_deg < 5.0, "{c:?}");
        assert!(c.robot_speed > 0.8 && c.pedestrian_speed > 0.5, "{c:?}");
        assert!((2.5..4.0).contains(&c.after_entry), "{c:?}");
    }

    #[test]
    fn the_planner_gives_way_to_a_head_on_walker_that_the_goal_force_alone_meets() {
        // The head-on walker above, with no repulsion at all (so the planner has no reflex
        // either): the goal force alone meets the walker; the planner, told the walker's
        // constant-velocity future, steps aside and still reaches the goal.
        let cfg = NavConfig {
            steering: Steering::Planner,
            ..unrepelled(20.0)
        };
        let mut w = scripted();
        w.agents[1] = agent(1, [6.0, 0.0], [-20.0, 0.0], 1.0, false);
        w.agents[1].vel = DVec2::new(-1.0, 0.0);
        let blind = NavConfig {
            steering: Steering::Force,
            ..cfg.clone()
        };
        let met = run_trial(w.clone(), &blind, None, None).unwrap();
        assert!(met.collided, "{met:?}");
        let mut cv = OnlineConstantVelocity::new(20, 0.1);
        let r = run_trial(w, &cfg, Some(&mut cv), None).unwrap();
        assert!(r.success(), "{r:?}");
        assert!(r.min_clearance > 0.2, "{r:?}");
        assert!(r.min_ttc > 0.5, "{r:?}");
    }

    #[test]
    fn summaries_by_hand() {
        let t = |reached: bool, collided: bool, time: f64, clear: f64| TrialResult {
            reached,
            collided,
            time_to_goal: reached.then_some(time),
            min_clearance: clear,
            min_ttc: 2.0,
            first_contact: None,
            predict_ms: 1.0,
            frames: 10,
        };
        let s = Summary::new(
            Variant::Sgm,
            Steering::Force,
            &[
                t(true, false, 10.0, 0.5),
                t(true, true, 14.0, -0.1),
                t(false, false, 0.0, 0.3),
            ],
        );
        assert!((s.success_rate - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!((s.collisions, s.timeouts), (1, 1));
        assert_eq!(s.time_to_goal, Some((12.0, 2.0)));
        assert!((s.min_clearance.0 - 0.7 / 3.0).abs() < 1e-12);
        assert_eq!(s.min_ttc, (2.0, 0.0));
        let md = table(&[s], true);
        assert!(
            md.contains("| SFM + SGM | 33 % | 1 | 1 | 12.00 ± 2.00 | 0.23 ± 0.25 |"),
            "{md}"
        );
    }

    #[test]
    fn params_files_override_only_what_they_name_and_bad_keys_name_their_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("nav.toml");
        std::fs::write(
            &path,
            "[planner]\nrisk_weight = 3.0\n\n[controller]\nstrength = 4.0\n",
        )
        .unwrap();
        let p = NavParams::read(&path).unwrap();
        assert_eq!(p.planner.risk_weight, 3.0);
        assert_eq!(p.controller.strength, 4.0);
        assert_eq!(
            p.planner,
            PlannerParams {
                risk_weight: 3.0,
                ..Default::default()
            }
        );
        std::fs::write(&path, "[planner]\nrisk_weight = 3.0\nrisk_wieght = 1.0\n").unwrap();
        let e = format!("{:#}", NavParams::read(&path).unwrap_err());
        assert!(
            e.contains("nav.toml") && e.contains("line 3") && e.contains("risk_wieght"),
            "{e}"
        );
        std::fs::write(&path, "[planner]\nspeeds = \"fast\"\n").unwrap();
        let e = format!("{:#}", NavParams::read(&path).unwrap_err());
        assert!(e.contains("line 2") && e.contains("speeds"), "{e}");
    }

    #[test]
    fn trial_worlds_are_seeded_and_differ_from_the_datasets() {
        let cfg = ScenarioConfig::default();
        assert_eq!(trial_world(&cfg, 0, 3), trial_world(&cfg, 0, 3));
        assert_ne!(trial_world(&cfg, 0, 3), sample(&cfg, 0, 3));
    }
}
