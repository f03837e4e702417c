//! Windows → tensors: [`SceneBatch`] and the Burn [`SceneBatcher`].
//!
//! Scenes have different agent counts; a batch pads every scene to the largest N in it and
//! marks real agents in `mask`. Padding is zeros and comes after the real agents, so a scene's
//! slice of the batch is bit-for-bit the tensor it would have alone: the model must (and its
//! tests check that it does) give padded agents no influence.
//!
//! Dimension legend: B scenes, N agents (batch maximum), T = T_obs + T_pred steps.

use burn::data::dataloader::batcher::Batcher;
use burn::prelude::*;

use crate::error::{DataError, Result};
use crate::window::Window;

/// A batch of scenes on a device, positions in model units (`native × coord_scale`).
#[derive(Debug, Clone)]
pub struct SceneBatch {
    /// Positions `[B, N, T, 2]`, observed then future steps; zeros where padded.
    pub positions: Tensor<4>,
    /// Real agents `[B, N]`.
    pub mask: Tensor<2, Bool>,
    /// Ego (robot) index per scene `[B]`, −1 where the scene has no robot.
    pub ego: Tensor<1, Int>,
    /// Ground-truth group id `[B, N]`, −1 where unknown or padded.
    pub groups: Tensor<2, Int>,
    /// Seconds per step, per scene `[B]`.
    pub dt: Tensor<1>,
    /// Native → model factor of each scene (host copy, to map predictions back).
    pub coord_scale: Vec<f32>,
    /// Real agent count of each scene (host copy).
    pub num_agents: Vec<usize>,
    /// Observed steps T_obs.
    pub t_obs: usize,
    /// Predicted steps T_pred.
    pub t_pred: usize,
}

impl SceneBatch {
    /// Observed positions `[B, N, T_obs, 2]`.
    pub fn observed(&self) -> Tensor<4> {
        self.positions.clone().narrow(2, 0, self.t_obs)
    }

    /// Future positions `[B, N, T_pred, 2]`, the prediction target.
    pub fn future(&self) -> Tensor<4> {
        self.positions.clone().narrow(2, self.t_obs, self.t_pred)
    }

    /// Batches windows that share T_obs and T_pred.
    ///
    /// Errors on an empty list or on windows of different lengths (which no single dataset
    /// config produces).
    pub fn from_windows(windows: &[Window], device: &Device) -> Result<Self> {
        let first = windows
            .first()
            .ok_or_else(|| DataError::config("batch_size", "cannot batch zero windows"))?;
        let (t_obs, t_pred) = (first.t_obs, first.t_pred);
        if let Some(w) = windows
            .iter()
            .find(|w| (w.t_obs, w.t_pred) != (t_obs, t_pred))
        {
            return Err(DataError::config(
                "t_obs/t_pred",
                format!(
                    "cannot batch a {}+{} window ({} at frame {}) with {t_obs}+{t_pred} windows",
                    w.t_obs,
                    w.t_pred,
                    w.scene,
                    w.start_frame()
                ),
            ));
        }
        let (b, t) = (windows.len(), t_obs + t_pred);
        let n = windows
            .iter()
            .map(Window::num_agents)
            .max()
            .unwrap_or(0)
            .max(1);

        let mut pos = vec![0.0f32; b * n * t * 2];
        let mut mask = vec![false; b * n];
        let mut groups = vec![-1i64; b * n];
        let mut ego = vec![-1i64; b];
        for (s, w) in windows.iter().enumerate() {
            for (i, agent) in w.agents.iter().enumerate() {
                mask[s * n + i] = true;
                groups[s * n + i] = agent.group.unwrap_or(-1);
                for (k, p) in w.track(i).iter().enumerate() {
                    let q = w.coord_scale.to_model(*p);
                    let at = ((s * n + i) * t + k) * 2;
                    pos[at] = q[0];
                    pos[at + 1] = q[1];
                }
            }
            ego[s] = w.robot_index().map_or(-1, |i| i as i64);
        }
        Ok(Self {
            positions: Tensor::from_data(TensorData::new(pos, [b, n, t, 2]), device),
            mask: Tensor::from_data(TensorData::new(mask, [b, n]), device),
            ego: Tensor::from_data(TensorData::new(ego, [b]), device),
            groups: Tensor::from_data(TensorData::new(groups, [b, n]), device),
            dt: Tensor::from_data(
                TensorData::new(windows.iter().map(|w| w.dt).collect::<Vec<_>>(), [b]),
                device,
            ),
            coord_scale: windows.iter().map(|w| w.coord_scale.0).collect(),
            num_agents: windows.iter().map(Window::num_agents).collect(),
            t_obs,
            t_pred,
        })
    }
}

/// The Burn batcher for [`Window`]s (for `DataLoaderBuilder`).
#[derive(Debug, Clone, Copy, Default)]
pub struct SceneBatcher;

impl Batcher<Window, SceneBatch> for SceneBatcher {
    /// # Panics
    /// On an empty item list or windows of different lengths: a data loader built on one
    /// [`crate::DatasetConfig`] yields neither. Use [`SceneBatch::from_windows`] for a `Result`.
    fn batch(&self, items: Vec<Window>, device: &Device) -> SceneBatch {
        SceneBatch::from_windows(&items, device).unwrap_or_else(|e| panic!("SceneBatcher: {e}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::window::tests::straight_window;
    use crate::window::{AgentInfo, CoordScale};

    fn device() -> Device {
        #[allow(deprecated)]
        Device::ndarray()
    }

    #[test]
    fn a_scene_is_identical_alone_and_padded_in_a_batch() {
        let dev = device();
        let mut small = straight_window(2, 3, 2);
        small.agents[1].group = Some(4);
        small.coord_scale = CoordScale(0.5);
        let big = straight_window(5, 3, 2);
        let alone = SceneBatch::from_windows(std::slice::from_ref(&small), &dev).unwrap();
        let batch = SceneBatcher.batch(vec![big.clone(), small.clone(), big], &dev);

        assert_eq!(batch.positions.dims(), [3, 5, 5, 2]);
        let slice = batch.positions.clone().slice([1..2, 0..2]);
        assert_eq!(slice.into_data(), alone.positions.clone().into_data());
        let pad = batch.positions.clone().slice([1..2, 2..5]);
        assert_eq!(
            pad.abs().sum().into_scalar::<f32>(),
            0.0,
            "padding is zeros"
        );
        // The second scene's row.
        let mask = batch.mask.clone().slice([1..2, 0..5]).into_data();
        assert_eq!(
            mask.try_to_vec::<bool>().unwrap(),
            [true, true, false, false, false]
        );
        let groups = batch.groups.clone().slice([1..2, 0..5]).into_data();
        assert_eq!(groups.try_to_vec::<i64>().unwrap(), [-1, 4, -1, -1, -1]);
        assert_eq!(
            alone.mask.into_data().try_to_vec::<bool>().unwrap(),
            vec![true, true]
        );
        assert_eq!(batch.num_agents, vec![5, 2, 5]);
        assert_eq!(batch.coord_scale, vec![1.0, 0.5, 1.0]);
    }

    #[test]
    fn positions_are_scaled_and_split_into_observed_and_future() {
        let dev = device();
        let mut w = straight_window(1, 3, 2);
        w.coord_scale = CoordScale(2.0);
        w.agents[0] = AgentInfo {
            is_robot: true,
            ..w.agents[0].clone()
        };
        let b = SceneBatch::from_windows(&[w.clone()], &dev).unwrap();
        let obs = b.observed().into_data().try_to_vec::<f32>().unwrap();
        let fut = b.future().into_data().try_to_vec::<f32>().unwrap();
        assert_eq!(obs.len(), 6);
        assert_eq!(fut.len(), 4);
        let p = w.pos(0, 4);
        assert_eq!(&fut[2..], &[2.0 * p[0], 2.0 * p[1]]);
        assert_eq!(b.ego.into_data().try_to_vec::<i64>().unwrap(), vec![0]);
        assert_eq!(b.dt.into_data().try_to_vec::<f32>().unwrap(), vec![0.4]);
    }

    #[test]
    fn mismatched_lengths_and_empty_lists_are_errors() {
        let dev = device();
        assert!(SceneBatch::from_windows(&[], &dev).is_err());
        let err =
            SceneBatch::from_windows(&[straight_window(2, 3, 2), straight_window(2, 8, 12)], &dev)
                .unwrap_err();
        assert!(err.to_string().contains("8+12"), "{err}");
    }
}
