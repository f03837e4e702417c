//! Anything that forecasts windows, and the one evaluation loop that scores it.
//!
//! The model and the baselines implement [`Forecaster`]; [`evaluate`] batches windows, times
//! each call, maps predictions to the dataset's native unit and scores them with
//! [`metrics`](crate::metrics), so every row of a table comes out of the same code.

use std::time::Instant;

use anyhow::{Context, Result};
use burn::prelude::*;
use sgm_data::{SceneBatch, Window};
use sgm_model::{Sgm, SgmInput};

use crate::collision::CollisionCounts;
use crate::community::{CommunityScores, CommunitySums};
use crate::metrics::{AgentErrors, MetricSums, Metrics};

/// K futures of every agent of one window, in native units.
#[derive(Debug, Clone, PartialEq)]
pub struct WindowForecast {
    /// `modes[i][k][t]`: agent i, mode k, predicted step t.
    pub modes: Vec<Vec<Vec<[f32; 2]>>>,
    /// `probs[i][k]`: probability of agent i's mode k.
    pub probs: Vec<Vec<f32>>,
    /// `assignments[i][c]`: the model's soft community assignment S of agent i (Eq. 12), when
    /// the forecaster has one (the model with its community module on; not the baselines).
    pub assignments: Option<Vec<Vec<f32>>>,
}

/// A predictor that can be scored.
pub trait Forecaster {
    /// Row label in tables.
    fn name(&self) -> String;
    /// Forecasts a batch of windows (same T_obs / T_pred), one entry per window.
    fn forecast(&mut self, windows: &[Window]) -> Result<Vec<WindowForecast>>;
}

/// The trained model as a [`Forecaster`].
pub struct ModelForecaster {
    /// The model (in eval mode: call `valid()` before).
    pub model: Sgm,
    /// Its device.
    pub device: Device,
    /// Label.
    pub label: String,
}

/// The model's input for a batch: observed positions, mask, robot ego and step length.
pub fn model_input(batch: &SceneBatch) -> SgmInput {
    SgmInput {
        positions: batch.observed(),
        mask: batch.mask.clone(),
        ego: Some(batch.ego.clone()),
        dt: Some(batch.dt.clone()),
        noise_seed: None,
    }
}

/// The model's outputs for a batch as flat host vectors.
#[derive(Debug, Clone)]
pub struct HostOutputs {
    /// Trajectories `[B, N, K, T', 2]`, model units.
    pub trajectories: Vec<f32>,
    /// Probabilities `[B, N, K]`.
    pub probs: Vec<f32>,
    /// Community assignments S `[B, N, C]` and C, when the community module is on.
    pub assignments: Option<(Vec<f32>, usize)>,
    /// `[B, N, K, T', 2]`.
    pub dims: [usize; 5],
}

fn host<const D: usize>(t: Tensor<D>, what: &str) -> Result<Vec<f32>> {
    t.into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .map_err(|e| anyhow::anyhow!("reading {what}: {e:?}"))
}

/// Runs the model on a batch and copies its outputs to the host.
pub fn model_outputs(model: &Sgm, batch: &SceneBatch) -> Result<HostOutputs> {
    let out = model.forward(model_input(batch));
    let dims = out.trajectories.dims();
    let probs = host(out.probabilities(), "probabilities")?;
    let assignments = match out.assignments {
        Some(s) => {
            let c = s.dims()[2];
            Some((host(s, "community assignments")?, c))
        }
        None => None,
    };
    Ok(HostOutputs {
        trajectories: host(out.trajectories, "predictions")?,
        probs,
        assignments,
        dims,
    })
}

impl Forecaster for ModelForecaster {
    fn name(&self) -> String {
        self.label.clone()
    }

    fn forecast(&mut self, windows: &[Window]) -> Result<Vec<WindowForecast>> {
        let batch = SceneBatch::from_windows(windows, &self.device).context("batching windows")?;
        let out = model_outputs(&self.model, &batch)?;
        let [_, n, k, tp, _] = out.dims;
        let (traj, probs) = (&out.trajectories, &out.probs);
        Ok(windows
            .iter()
            .enumerate()
            .map(|(b, w)| {
                let scale = w.coord_scale;
                let modes = (0..w.num_agents())
                    .map(|i| {
                        (0..k)
                            .map(|m| {
                                (0..tp)
                                    .map(|t| {
                                        let at = ((((b * n + i) * k + m) * tp) + t) * 2;
                                        scale.to_native([traj[at], traj[at + 1]])
                                    })
                                    .collect()
                            })
                            .collect()
                    })
                    .collect();
                let probs = (0..w.num_agents())
                    .map(|i| probs[(b * n + i) * k..(b * n + i + 1) * k].to_vec())
                    .collect();
                let assignments = out.assignments.as_ref().map(|(s, c)| {
                    (0..w.num_agents())
                        .map(|i| s[(b * n + i) * c..(b * n + i + 1) * c].to_vec())
                        .collect()
                });
                WindowForecast {
                    modes,
                    probs,
                    assignments,
                }
            })
            .collect())
    }
}

/// Ground truth of agent `i`: its T' future positions, native units.
pub fn future(window: &Window, i: usize) -> &[[f32; 2]] {
    &window.track(i)[window.t_obs..]
}

/// An error naming the forecaster, the window and the agent when a forecast holds a NaN or an
/// infinity, in a position or a probability: such a forecast would otherwise score as some
/// arbitrary mode (or a NaN mean) without a word.
fn check_finite(name: &str, index: usize, w: &Window, f: &WindowForecast) -> Result<()> {
    anyhow::ensure!(
        f.modes.len() == w.num_agents() && f.probs.len() == w.num_agents(),
        "{name}: window {index} ({}, first frame {}) has {} agents but {} forecasts",
        w.source,
        w.frames.first().copied().unwrap_or_default(),
        w.num_agents(),
        f.modes.len()
    );
    for (i, (modes, probs)) in f.modes.iter().zip(&f.probs).enumerate() {
        let bad_mode = modes
            .iter()
            .position(|m| m.iter().flatten().any(|v| !v.is_finite()));
        let bad_prob = probs.iter().position(|p| !p.is_finite());
        if let Some(k) = bad_mode.or(bad_prob) {
            let what = if bad_mode.is_some() {
                "a position"
            } else {
                "the probability"
            };
            anyhow::bail!(
                "{name}: window {index} ({}, first frame {}), agent {} (id {}): mode {k} has {what} \
                 that is not a finite number",
                w.source,
                w.frames.first().copied().unwrap_or_default(),
                i,
                w.agents[i].id
            );
        }
    }
    Ok(())
}

/// The collision counts of one window's most probable modes and ground truth, in model
/// coordinates (meters; [`crate::collision`]).
pub fn window_collisions(
    window: &Window,
    forecast: &WindowForecast,
    errors: &[AgentErrors],
) -> CollisionCounts {
    let meters = |path: &[[f32; 2]]| -> Vec<[f32; 2]> {
        path.iter()
            .map(|&p| window.coord_scale.to_model(p))
            .collect()
    };
    let top: Vec<Vec<[f32; 2]>> = errors
        .iter()
        .enumerate()
        .map(|(i, e)| meters(&forecast.modes[i][e.top_mode()]))
        .collect();
    let truth: Vec<Vec<[f32; 2]>> = (0..window.num_agents())
        .map(|i| meters(future(window, i)))
        .collect();
    let groups: Vec<Option<i64>> = window.agents.iter().map(|a| a.group).collect();
    CollisionCounts::of_window(&top, &truth, &groups)
}

/// Scores of one window, for picking examples to plot.
#[derive(Debug, Clone, PartialEq)]
pub struct WindowScore {
    /// Index of the window in the evaluated list.
    pub index: usize,
    /// Mean minADE over its agents.
    pub min_ade: f32,
}

/// The outcome of [`evaluate`].
#[derive(Debug, Clone)]
pub struct Evaluation {
    /// Split-level metrics.
    pub metrics: Metrics,
    /// Per-window scores, in input order.
    pub windows: Vec<WindowScore>,
    /// Mean forecast time per window (ms), including host↔device transfers.
    pub ms_per_window: f64,
    /// Community recovery, when the windows carry true group ids (simulated data).
    pub community: Option<CommunityScores>,
}

/// Scores `forecaster` on `windows` in batches of `batch_size`, with community recovery where
/// the windows have true groups; `visit` sees every window with its forecast and errors (for
/// export and plots).
pub fn evaluate(
    forecaster: &mut dyn Forecaster,
    windows: &[Window],
    batch_size: usize,
    mut visit: impl FnMut(usize, &Window, &WindowForecast, &[AgentErrors]) -> Result<()>,
) -> Result<Evaluation> {
    let name = forecaster.name();
    let mut sums = MetricSums::default();
    let mut communities = CommunitySums::default();
    let mut scores = Vec::with_capacity(windows.len());
    let mut seconds = 0.0;
    for (c, chunk) in windows.chunks(batch_size.max(1)).enumerate() {
        let start = Instant::now();
        let forecasts = forecaster.forecast(chunk)?;
        seconds += start.elapsed().as_secs_f64();
        anyhow::ensure!(
            forecasts.len() == chunk.len(),
            "forecaster returned {} windows for {}",
            forecasts.len(),
            chunk.len()
        );
        for (j, (w, f)) in chunk.iter().zip(&forecasts).enumerate() {
            let index = c * batch_size.max(1) + j;
            check_finite(&name, index, w, f)?;
            let errors: Vec<AgentErrors> = (0..w.num_agents())
                .map(|i| AgentErrors::new(&f.modes[i], &f.probs[i], future(w, i)))
                .collect();
            sums.add_window(&errors);
            sums.add_collisions(window_collisions(w, f, &errors));
            communities.add(w, f.assignments.as_deref());
            let mean = errors.iter().map(|e| e.min_ade()).sum::<f32>() / errors.len().max(1) as f32;
            scores.push(WindowScore {
                index,
                min_ade: mean,
            });
            visit(index, w, f, &errors)?;
        }
    }
    Ok(Evaluation {
        metrics: sums.finish().with_context(|| format!("scoring {name}"))?,
        windows: scores,
        ms_per_window: seconds * 1000.0 / windows.len().max(1) as f64,
        community: communities.finish(),
    })
}

#[cfg(test)]
mod tests {
    use sgm_data::{AgentInfo, CoordScale, Unit};

    use super::*;
    use crate::baselines::ConstantVelocity;

    /// Two people walking head-on along y = 0, 0.5 per step, who both step aside by `aside`
    /// (one up, one down) as the prediction starts: constant velocity walks them into each
    /// other 8 steps into the prediction, the truth passes `2 · aside` apart.
    fn head_on(aside: f32) -> Window {
        let (t_obs, t_pred) = (2, 12);
        let mut positions = Vec::new();
        for (x0, vx, side) in [(-4.5f32, 0.5f32, 1.0f32), (4.5, -0.5, -1.0)] {
            for t in 0..t_obs + t_pred {
                let y = if t < t_obs { 0.0 } else { side * aside };
                positions.push([x0 + vx * t as f32, y]);
            }
        }
        let agents = (0..2).map(AgentInfo::pedestrian).collect();
        Window::synthetic("head-on", t_obs, t_pred, 0.4, agents, positions)
    }

    fn rates(windows: &[Window]) -> crate::collision::CollisionRates {
        let eval = evaluate(
            &mut ConstantVelocity::new(),
            windows,
            8,
            |_, _, _, _| Ok(()),
        )
        .expect("evaluated");
        eval.metrics.collisions.expect("two agents per window")
    }

    #[test]
    fn constant_velocity_walks_a_head_on_pair_into_each_other() {
        // 1 m apart in truth: the forecasts collide (both agents), the truth does not, and each
        // forecast stays 0.5 m off the other's true path.
        let r = rates(&[head_on(0.5)]);
        assert_eq!((r.col_i, r.col_ii, r.truth, r.agents), (1.0, 0.0, 0.0, 2));
        // 0.1 m apart in truth: the truth collides too, and so does each forecast with the
        // other's true path.
        let r = rates(&[head_on(0.05)]);
        assert_eq!((r.col_i, r.col_ii, r.truth), (1.0, 1.0, 1.0));
        // Averaged over windows by agent: one colliding pair of truths out of two pairs.
        let r = rates(&[head_on(0.5), head_on(0.05)]);
        assert_eq!((r.truth, r.agents), (0.5, 4));
    }

    #[test]
    fn collisions_are_measured_in_meters_whatever_the_native_unit() {
        // In pixels at 0.05 m per pixel, the truths 3 px apart are 0.15 m apart: a collision,
        // which the same numbers read as meters are not.
        let mut pixels = head_on(1.5);
        pixels.unit = Unit::Pixels;
        pixels.coord_scale = CoordScale(0.05);
        assert_eq!(rates(&[pixels]).truth, 1.0);
        assert_eq!(rates(&[head_on(1.5)]).truth, 0.0);
    }

    /// A forecaster that returns constant velocity with one value replaced.
    struct Broken(f32, bool);

    impl Forecaster for Broken {
        fn name(&self) -> String {
            "broken".into()
        }

        fn forecast(&mut self, windows: &[Window]) -> Result<Vec<WindowForecast>> {
            let mut out = ConstantVelocity::new().forecast(windows)?;
            match self.1 {
                true => out[0].modes[1][0][3][1] = self.0,
                false => out[0].probs[1][0] = self.0,
            }
            Ok(out)
        }
    }

    #[test]
    fn a_forecast_that_is_not_finite_is_an_error_naming_window_agent_and_mode() {
        for (value, in_position) in [(f32::NAN, true), (f32::INFINITY, true), (f32::NAN, false)] {
            let err = evaluate(
                &mut Broken(value, in_position),
                &[head_on(0.5)],
                8,
                |_, _, _, _| Ok(()),
            )
            .expect_err("not finite");
            let msg = err.to_string();
            assert!(
                msg.contains("broken: window 0 (head-on, first frame 0), agent 1 (id 1): mode 0"),
                "{msg}"
            );
            let what = if in_position {
                "a position"
            } else {
                "the probability"
            };
            assert!(msg.contains(what), "{msg}");
        }
        // Finite values score.
        assert!(
            evaluate(&mut Broken(1.0, true), &[head_on(0.5)], 8, |_, _, _, _| Ok(
                ()
            ))
            .is_ok()
        );
    }

    #[test]
    fn no_windows_is_an_error() {
        let err = evaluate(&mut ConstantVelocity::new(), &[], 8, |_, _, _, _| Ok(()))
            .expect_err("nothing to score");
        assert!(
            format!("{err:#}").contains("scoring CVM: no agent-windows to score"),
            "{err:#}"
        );
    }

    #[test]
    fn a_window_of_one_agent_has_no_collision_rate() {
        let w = head_on(0.5);
        let one = Window::synthetic(
            "alone",
            w.t_obs,
            w.t_pred,
            w.dt,
            vec![AgentInfo::pedestrian(0)],
            w.track(0).to_vec(),
        );
        let eval = evaluate(&mut ConstantVelocity::new(), &[one], 8, |_, _, _, _| Ok(()))
            .expect("evaluated");
        assert_eq!(eval.metrics.collisions, None);
    }
}
