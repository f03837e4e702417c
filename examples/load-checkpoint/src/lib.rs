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
use sgm_model::SgmInput;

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
    // The Burn guide's pattern: config first, then the record. `load_config` rather than
    // `SgmConfig::load`: Burn's derived deserializer needs every key, and a checkpoint written
    // before a key was added (every shipped one lacks `fused_mixer`) lacks it; `load_config`
    // fills such keys with the values the checkpoint was trained with.
    let config = sgm_model::checkpoint::load_config(dir).context("reading model_config.json")?;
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
    fn a_shipped_model_loaded_with_plain_burn_forecasts_what_sgms_loader_gives() {
        // models/hotel, trained: its modes differ in probability, so each agent's most probable
        // mode is a real choice, and it must be the one `sgm_model::load_model` (which checks
        // SHA256SUMS) and the model's own forward give.
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/hotel");
        let got = forecast(&dir, &demo_tracks()).unwrap();
        #[allow(deprecated)]
        let device = Device::ndarray();
        let (config, model) = sgm_model::load_model(&dir, &device).unwrap();
        let flat: Vec<f32> = demo_tracks().iter().flatten().flatten().copied().collect();
        let positions = Tensor::<4>::from_data(TensorData::new(flat, [1, 3, 8, 2]), &device);
        let mask = Tensor::<2>::ones([1, 3], &device).equal_elem(1.0);
        let out = model.valid().forward(SgmInput::new(positions, mask));
        let probs = out.probabilities().into_data().try_to_vec::<f32>().unwrap();
        let traj = out.trajectories.into_data().try_to_vec::<f32>().unwrap();
        let (k, tp) = (config.modes(), config.t_pred);
        for (i, f) in got.iter().enumerate() {
            let p = &probs[i * k..(i + 1) * k];
            let best = (0..k).fold(0, |b, m| if p[m] > p[b] { m } else { b });
            assert!(p.iter().any(|&q| q < p[best]), "agent {i}: {p:?}");
            assert_eq!(f.prob, p[best], "agent {i}");
            for (s, q) in f.path.iter().enumerate() {
                let at = ((i * k + best) * tp + s) * 2;
                assert_eq!(*q, [traj[at], traj[at + 1]], "agent {i} step {s}");
            }
        }
    }
}
