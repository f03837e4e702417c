//! How another Burn project uses an sgm checkpoint: rebuild the model from
//! `model_config.json`, load `model.bpk` with plain Burn calls, and predict.
//!
//! ```text
//! cargo run -p load-checkpoint -- runs/hotel/best
//! ```

use std::path::Path;

use anyhow::{Context, Result};
use burn::prelude::*;
use burn::store::ModuleRecord;
use sgm_model::{SgmConfig, SgmInput};

/// The most probable future of one agent.
#[derive(Debug, Clone, PartialEq)]
pub struct Forecast {
    /// Probability of the mode.
    pub prob: f32,
    /// Its T' positions (same frame and unit as the input).
    pub path: Vec<[f32; 2]>,
}

/// Loads the model in `dir` and forecasts the agents whose last `t_obs` positions are `tracks`
/// (`tracks[i][t]`, meters). Returns each agent's most probable future.
pub fn forecast(dir: &Path, tracks: &[Vec<[f32; 2]>]) -> Result<Vec<Forecast>> {
    #[allow(deprecated)]
    let device = Device::ndarray();
    // The Burn guide's pattern: config first, then the record.
    let config =
        SgmConfig::load(dir.join("model_config.json")).context("reading model_config.json")?;
    let record = ModuleRecord::load(dir.join("model.bpk")).context("reading model.bpk")?;
    let model = config.init(&device).load_record(record).valid();

    let (n, t) = (tracks.len(), config.t_obs);
    let flat: Vec<f32> = tracks
        .iter()
        .flat_map(|track| track.iter().flat_map(|p| *p))
        .collect();
    anyhow::ensure!(flat.len() == n * t * 2, "every track needs {t} positions");
    let positions = Tensor::<4>::from_data(TensorData::new(flat, [1, n, t, 2]), &device);
    let mask = Tensor::<2>::ones([1, n], &device).equal_elem(1.0);
    let out = model.forward(SgmInput::new(positions, mask));

    let [_, _, k, tp, _] = out.trajectories.dims();
    let probs: Vec<f32> = out
        .probabilities()
        .into_data()
        .try_to_vec::<f32>()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let traj: Vec<f32> = out
        .trajectories
        .into_data()
        .try_to_vec::<f32>()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    Ok((0..n)
        .map(|i| {
            let p = &probs[i * k..(i + 1) * k];
            let best = (0..k).max_by(|&a, &b| p[a].total_cmp(&p[b])).unwrap_or(0);
            let path = (0..tp)
                .map(|s| {
                    let at = ((i * k + best) * tp + s) * 2;
                    [traj[at], traj[at + 1]]
                })
                .collect();
            Forecast {
                prob: p[best],
                path,
            }
        })
        .collect())
}

/// Three pedestrians walking past each other, 8 observed steps of 0.4 s.
pub fn demo_tracks() -> Vec<Vec<[f32; 2]>> {
    let walk = |x0: f32, y0: f32, vx: f32, vy: f32| {
        (0..8)
            .map(|t| [x0 + vx * t as f32 * 0.4, y0 + vy * t as f32 * 0.4])
            .collect()
    };
    vec![
        walk(0.0, 0.0, 1.2, 0.0),
        walk(8.0, 0.5, -1.1, 0.0),
        walk(3.0, -4.0, 0.1, 1.3),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loads_a_saved_model_and_predicts() {
        #[allow(deprecated)]
        let device = Device::ndarray();
        let dir = tempfile::tempdir().unwrap();
        let config = SgmConfig::cpu()
            .with_d_model(16)
            .with_d_embed(8)
            .with_d_state(4)
            .with_modes(5);
        sgm_model::save_model(dir.path(), &config, &config.init(&device)).unwrap();
        let out = forecast(dir.path(), &demo_tracks()).unwrap();
        assert_eq!(out.len(), 3);
        assert!(
            out.iter()
                .all(|f| f.path.len() == 12 && f.prob > 0.0 && f.prob <= 1.0)
        );
        assert!(
            out.iter()
                .flat_map(|f| &f.path)
                .all(|p| p[0].is_finite() && p[1].is_finite())
        );
    }
}
