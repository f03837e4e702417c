//! Anchors fitted on a split's windows, and the "CV + anchors" baseline: the model at its
//! initialisation (design §13, crate `sgm_model::anchors`).
//!
//! ```text
//! train windows → batches (model units) → r = local(Y) − CV per agent → k-means (K, seed)
//! CV + anchors = SgmConfig (the cpu preset, the data's T_obs / T' / dt, K) initialised with
//!                those anchors: every mode is CV + a_k with probability w_k, whatever the
//!                encoder says, since the residual and probability heads start at zero
//! ```
//!
//! A trained run fits its anchors with [`fit_on_windows`] before its first step, with the same
//! seed, so `--baseline cv-anchors` scores exactly the model that training started from.

use anyhow::{Context, Result};
use burn::prelude::*;
use sgm_data::{SceneBatch, Window};
use sgm_model::{Anchors, SgmConfig, fit_anchors, plausible_residuals};

use crate::forecast::ModelForecaster;

/// The k-means seed of every fit (the trainer's and the baseline's): anchors are fitted to
/// data, not drawn, so a run's seed does not change them.
pub const SEED: u64 = 0;

/// Windows per batch while collecting residuals.
const BATCH: usize = 256;

/// Fits `config.decoder.modes` anchors on `windows` (model units, the frame `config` decodes in),
/// seeded by `seed`, on the agents within `config.decoder.anchor_max_speed` of constant velocity; also
/// returns how many agents were left out.
pub fn fit_on_windows(
    config: &SgmConfig,
    windows: &[Window],
    seed: u64,
    device: &Device,
) -> Result<(Anchors, usize)> {
    let mut residuals = Vec::new();
    for chunk in windows.chunks(BATCH) {
        let batch = SceneBatch::from_windows(chunk, device).context("batching windows")?;
        residuals.extend(config.future_residuals(batch.positions, batch.mask));
    }
    anyhow::ensure!(
        !residuals.is_empty(),
        "no agent to fit the anchors on ({} windows)",
        windows.len()
    );
    anyhow::ensure!(
        residuals.iter().all(|r| r.is_finite()),
        "a non-finite future residual (positions too large for f32 in model units?)"
    );
    let (kept, dropped) = plausible_residuals(
        &residuals,
        config.t_pred,
        config.dt,
        config.decoder.anchor_max_speed,
    );
    anyhow::ensure!(
        !kept.is_empty(),
        "every one of the {dropped} training agents leaves constant velocity faster than \
         model.decoder.anchor_max_speed = {} (units per second): are the positions in metres?",
        config.decoder.anchor_max_speed
    );
    Ok((
        fit_anchors(&kept, config.modes(), config.t_pred, seed),
        dropped,
    ))
}

/// The CV + anchors baseline for windows like `train` (same T_obs, T', dt): anchors fitted on
/// `train` with `seed`, `k` modes, as a [`ModelForecaster`] named "CV + anchors (K=k)".
pub fn cv_anchors(
    train: &[Window],
    k: usize,
    seed: u64,
    device: &Device,
) -> Result<ModelForecaster> {
    let first = train.first().context("the training split has no window")?;
    let config = SgmConfig::cpu()
        .edited(|c| c.decoder.modes = k.max(1))
        .with_t_obs(first.t_obs)
        .with_t_pred(first.t_pred)
        .with_dt(first.dt as f64);
    let (anchors, _) = fit_on_windows(&config, train, seed, device)?;
    device.seed(seed);
    let mut model = config.init(device);
    model.set_anchors(&anchors);
    Ok(ModelForecaster {
        model,
        device: device.clone(),
        label: format!("CV + anchors (K={})", k.max(1)),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::baselines::constant_velocity;
    use crate::forecast::Forecaster;
    use sgm_data::AgentInfo;

    /// `n` agents walking straight lines at different velocities.
    fn straight_window(n: usize, t_obs: usize, t_pred: usize) -> Window {
        let t = t_obs + t_pred;
        let positions = (0..n)
            .flat_map(|i| {
                (0..t).map(move |s| {
                    [
                        i as f32 + 0.5 * s as f32,
                        2.0 * i as f32 - 0.1 * (i * s) as f32,
                    ]
                })
            })
            .collect();
        let agents = (0..n as i64).map(AgentInfo::pedestrian).collect();
        Window::synthetic("toy", t_obs, t_pred, 0.4, agents, positions)
    }

    #[test]
    fn on_straight_walkers_the_anchors_are_zero_and_every_mode_is_constant_velocity() {
        #[allow(deprecated)]
        let device = Device::ndarray();
        let train: Vec<Window> = (0..4).map(|i| straight_window(3 + i, 8, 12)).collect();
        let mut f = cv_anchors(&train, 5, 0, &device).unwrap();
        assert_eq!(f.name(), "CV + anchors (K=5)");
        let test = straight_window(4, 8, 12);
        let out = f.forecast(std::slice::from_ref(&test)).unwrap();
        for i in 0..test.num_agents() {
            let cv = constant_velocity(&test.track(i)[..8], 12, 0.0);
            for mode in &out[0].modes[i] {
                for (p, q) in mode.iter().zip(&cv) {
                    assert!((p[0] - q[0]).abs() < 1e-4 && (p[1] - q[1]).abs() < 1e-4);
                }
            }
            let total: f32 = out[0].probs[i].iter().sum();
            assert!((total - 1.0).abs() < 1e-5);
        }
    }
}
