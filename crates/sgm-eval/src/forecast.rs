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

use crate::metrics::{AgentErrors, MetricSums, Metrics};

/// K futures of every agent of one window, in native units.
#[derive(Debug, Clone, PartialEq)]
pub struct WindowForecast {
    /// `modes[i][k][t]`: agent i, mode k, predicted step t.
    pub modes: Vec<Vec<Vec<[f32; 2]>>>,
    /// `probs[i][k]`: probability of agent i's mode k.
    pub probs: Vec<Vec<f32>>,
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
    }
}

/// Runs the model on a batch and returns trajectories `[B, N, K, T', 2]` (model units) and
/// probabilities `[B, N, K]` as flat host vectors with their dims.
pub fn model_outputs(model: &Sgm, batch: &SceneBatch) -> Result<(Vec<f32>, Vec<f32>, [usize; 5])> {
    let out = model.forward(model_input(batch));
    let dims = out.trajectories.dims();
    let probs = out.probabilities();
    let traj = out
        .trajectories
        .into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .map_err(|e| anyhow::anyhow!("reading predictions: {e:?}"))?;
    let probs = probs
        .into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .map_err(|e| anyhow::anyhow!("reading probabilities: {e:?}"))?;
    Ok((traj, probs, dims))
}

impl Forecaster for ModelForecaster {
    fn name(&self) -> String {
        self.label.clone()
    }

    fn forecast(&mut self, windows: &[Window]) -> Result<Vec<WindowForecast>> {
        let batch = SceneBatch::from_windows(windows, &self.device).context("batching windows")?;
        let (traj, probs, [_, n, k, tp, _]) = model_outputs(&self.model, &batch)?;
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
                WindowForecast { modes, probs }
            })
            .collect())
    }
}

/// Ground truth of agent `i`: its T' future positions, native units.
pub fn future(window: &Window, i: usize) -> &[[f32; 2]] {
    &window.track(i)[window.t_obs..]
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
}

/// Scores `forecaster` on `windows` in batches of `batch_size`; `visit` sees every window with
/// its forecast and errors (for export and plots).
pub fn evaluate(
    forecaster: &mut dyn Forecaster,
    windows: &[Window],
    batch_size: usize,
    mut visit: impl FnMut(usize, &Window, &WindowForecast, &[AgentErrors]) -> Result<()>,
) -> Result<Evaluation> {
    let mut sums = MetricSums::default();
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
            let errors: Vec<AgentErrors> = (0..w.num_agents())
                .map(|i| AgentErrors::new(&f.modes[i], &f.probs[i], future(w, i)))
                .collect();
            sums.add_window(&errors);
            let mean = errors.iter().map(|e| e.min_ade()).sum::<f32>() / errors.len().max(1) as f32;
            scores.push(WindowScore {
                index,
                min_ade: mean,
            });
            visit(index, w, f, &errors)?;
        }
    }
    Ok(Evaluation {
        metrics: sums.finish(),
        windows: scores,
        ms_per_window: seconds * 1000.0 / windows.len().max(1) as f64,
    })
}
