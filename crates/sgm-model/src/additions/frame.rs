//! Coordinate frames: the robot-centric frame of the interaction modules (paper Sec. III-A) and
//! each agent's own heading frame (design §13, "Frames").
//!
//! ```text
//! heading u_i = unit(p_i^T − p_i^{T−1})         the last observed displacement (what CVM uses)
//!             | unit(p_i^T − p_i^1)             when that step is shorter than `min_step`
//!             | (1, 0)                          when the agent did not move at all
//! R_i = [[u_x, u_y], [−u_y, u_x]]               world → agent i's frame (x along its heading)
//! local_i(p) = R_i (p − p_i^T),   world_i(q) = R_iᵀ q + p_i^T   (exact inverses)
//! ```
//!
//! Distances, the interaction graph and constant velocity do not depend on the world's
//! orientation, so a model that reads its inputs and writes its outputs in these frames is
//! rotation- and translation-equivariant by construction (the model's tests check it to 1e-5),
//! except for agents that did not move at all, whose frame falls back to the world's axes.
//!
//! Dimension legend: B scenes, N agents, T steps, `..` any axes between N and the last.

use burn::prelude::*;

/// Unit headings `[B, N, 2]` from observed positions `[B, N, T, 2]`: the last displacement,
/// the whole observed displacement where the last step is shorter than `min_step` (model
/// units), and +x where that is shorter too.
///
/// # Shapes
/// - `positions`: `[B, N, T, 2]` → `[B, N, 2]`
pub fn headings(positions: Tensor<4>, min_step: f64) -> Tensor<3> {
    let [b, n, t, _] = positions.dims();
    let last = positions.clone().narrow(2, t - 1, 1).reshape([b, n, 2]);
    let prev = positions
        .clone()
        .narrow(2, t.saturating_sub(2), 1)
        .reshape([b, n, 2]);
    let first = positions.narrow(2, 0, 1).reshape([b, n, 2]);
    let step = last.clone() - prev;
    let whole = last - first;
    let norm = |x: &Tensor<3>| x.clone().powi_scalar(2).sum_dim(2).sqrt(); // [b, n, 1]
    let (step_len, whole_len) = (norm(&step), norm(&whole));
    let x_axis = Tensor::<3>::from_data(
        TensorData::new(vec![1.0f32, 0.0], [1, 1, 2]),
        &step.device(),
    )
    .expand([b, n, 2]);
    let unit_step = step / step_len.clone().clamp_min(1e-12);
    let unit_whole = whole / whole_len.clone().clamp_min(1e-12);
    let fallback = x_axis.mask_where(
        whole_len.greater_elem(min_step).expand([b, n, 2]),
        unit_whole,
    );
    let u = fallback.mask_where(step_len.greater_elem(min_step).expand([b, n, 2]), unit_step);
    assert_shape!(u, [b, n, 2]);
    u.detach()
}

/// Rotates the last axis of `x` by the angle whose (cos, sin) are `c`, `s`:
/// `[c·x₀ − s·x₁, s·x₀ + c·x₁]`; `c` and `s` broadcast against `x` with a last axis of 1.
pub fn rotate<const D: usize>(x: Tensor<D>, c: Tensor<D>, s: Tensor<D>) -> Tensor<D> {
    let x0 = x.clone().narrow(D - 1, 0, 1);
    let x1 = x.narrow(D - 1, 1, 1);
    Tensor::cat(
        vec![
            x0.clone() * c.clone() - x1.clone() * s.clone(),
            x0 * s + x1 * c,
        ],
        D - 1,
    )
}

/// Per-agent frames of a batch: origins and unit headings, both `[B, N, 2]`.
#[derive(Debug, Clone)]
pub struct AgentFrames {
    /// p_i^T, the last observed position of every agent, `[B, N, 2]`.
    pub origin: Tensor<3>,
    /// u_i, the unit heading of every agent, `[B, N, 2]`.
    pub heading: Tensor<3>,
}

impl AgentFrames {
    /// The frames of every agent from its observed positions `[B, N, T, 2]`.
    pub fn new(positions: Tensor<4>, min_step: f64) -> Self {
        let [b, n, t, _] = positions.dims();
        let origin = positions
            .clone()
            .narrow(2, t - 1, 1)
            .reshape([b, n, 2])
            .detach();
        Self {
            heading: headings(positions, min_step),
            origin,
        }
    }

    /// The same origins with the world's axes (no rotation): the paper's decoder frame.
    pub fn axis_aligned(&self) -> Self {
        let [b, n, _] = self.heading.dims();
        let x_axis = Tensor::<3>::from_data(
            TensorData::new(vec![1.0f32, 0.0], [1, 1, 2]),
            &self.heading.device(),
        );
        Self {
            origin: self.origin.clone(),
            heading: x_axis.expand([b, n, 2]),
        }
    }

    /// The frame of one agent per scene (`index` `[B]`), as `[B, 1, 2]` frames.
    pub fn select(&self, index: Tensor<1, Int>) -> Self {
        let [b, _, _] = self.origin.dims();
        let index = index.reshape([b, 1, 1]).expand([b, 1, 2]);
        Self {
            origin: self.origin.clone().gather(1, index.clone()),
            heading: self.heading.clone().gather(1, index),
        }
    }

    /// (cos, sin) of the heading reshaped to `[B, N', 1, .., 1]` for a rank-`D` tensor whose
    /// first two axes are B and N' (N' = N, or 1 for a selected frame).
    fn cos_sin<const D: usize>(&self) -> (Tensor<D>, Tensor<D>) {
        let [b, n, _] = self.heading.dims();
        let mut shape = [1usize; D];
        shape[0] = b;
        shape[1] = n;
        let c = self.heading.clone().narrow(2, 0, 1).reshape(shape);
        let s = self.heading.clone().narrow(2, 1, 1).reshape(shape);
        (c, s)
    }

    fn origin_as<const D: usize>(&self) -> Tensor<D> {
        let [b, n, _] = self.origin.dims();
        let mut shape = [1usize; D];
        shape[0] = b;
        shape[1] = n;
        shape[D - 1] = 2;
        self.origin.clone().reshape(shape)
    }

    /// A direction (velocity, displacement) in the agent's frame: R_i v.
    ///
    /// # Shapes
    /// - `v`: `[B, N, .., 2]` (N may be the frames' N or broadcast against a selected frame)
    pub fn rotate_in<const D: usize>(&self, v: Tensor<D>) -> Tensor<D> {
        let (c, s) = self.cos_sin::<D>();
        rotate(v, c, s.neg())
    }

    /// A direction in the agent's frame back to the world: R_iᵀ v.
    pub fn rotate_out<const D: usize>(&self, v: Tensor<D>) -> Tensor<D> {
        let (c, s) = self.cos_sin::<D>();
        rotate(v, c, s)
    }

    /// Positions in the agent's frame: R_i (p − p_i^T).
    pub fn to_local<const D: usize>(&self, p: Tensor<D>) -> Tensor<D> {
        self.rotate_in(p - self.origin_as::<D>())
    }

    /// Positions in the agent's frame back to the world: R_iᵀ q + p_i^T.
    pub fn to_world<const D: usize>(&self, q: Tensor<D>) -> Tensor<D> {
        self.rotate_out(q) + self.origin_as::<D>()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mamba::scan::tests::device;
    use burn::tensor::{Distribution, Tolerance};

    fn tensor4(values: Vec<f32>, shape: [usize; 4]) -> Tensor<4> {
        Tensor::from_data(TensorData::new(values, shape), &device())
    }

    /// Random tracks `[2, 3, 4, 2]` drawn from `seed`, and their frames.
    fn random_frames(seed: u64) -> (Tensor<4>, AgentFrames) {
        let device = device();
        device.seed(seed);
        let obs = Tensor::<4>::random([2, 3, 4, 2], Distribution::Uniform(-3.0, 3.0), &device);
        let frames = AgentFrames::new(obs.clone(), 1e-4);
        (obs, frames)
    }

    #[test]
    fn headings_follow_the_last_step_then_the_whole_track_then_x() {
        // Agent 0 walks +y; agent 1 stands still at the last step after walking −x; agent 2
        // never moves.
        let p = tensor4(
            vec![
                0.0, 0.0, 0.0, 1.0, 0.0, 2.0, //
                2.0, 0.0, 1.0, 0.0, 1.0, 0.0, //
                5.0, 5.0, 5.0, 5.0, 5.0, 5.0,
            ],
            [1, 3, 3, 2],
        );
        let u: Vec<f32> = headings(p, 1e-3).into_data().try_to_vec().unwrap();
        assert_eq!(u, vec![0.0, 1.0, -1.0, 0.0, 1.0, 0.0]);
    }

    #[test]
    fn local_and_world_are_inverses_and_the_heading_becomes_x() {
        let (obs, frames) = random_frames(5);
        let device = device();
        let q = Tensor::<5>::random([2, 3, 5, 6, 2], Distribution::Normal(0.0, 2.0), &device);
        frames
            .to_world(frames.to_local(q.clone()))
            .into_data()
            .assert_approx_eq::<f32>(&q.into_data(), Tolerance::rel_abs(1e-5, 1e-5));
        // The last displacement in the agent's frame is (|d|, 0), and its last position is 0.
        let local = frames.to_local(obs.clone());
        let d: Vec<f32> = (local.clone().narrow(2, 3, 1) - local.clone().narrow(2, 2, 1))
            .into_data()
            .try_to_vec()
            .unwrap();
        for pair in d.chunks(2) {
            assert!(pair[0] > 0.0 && pair[1].abs() < 1e-5, "{pair:?}");
        }
        let last = local.narrow(2, 3, 1).abs().max().into_scalar::<f32>();
        assert!(last < 1e-6);
    }

    #[test]
    fn a_selected_frame_broadcasts_over_agents() {
        let (obs, frames) = random_frames(6);
        let device = device();
        let index = Tensor::<1, Int>::from_data(TensorData::new(vec![2i64, 0], [2]), &device);
        let ego = frames.select(index);
        assert_eq!(ego.origin.dims(), [2, 1, 2]);
        let local = ego.to_local(obs.clone()); // [2, 3, 4, 2]
        // Scene 0's ego is agent 2: its own last position maps to the origin.
        let at = local
            .narrow(0, 0, 1)
            .narrow(1, 2, 1)
            .narrow(2, 3, 1)
            .abs()
            .max()
            .into_scalar::<f32>();
        assert!(at < 1e-6);
        // Rotations keep lengths.
        let len = |x: Tensor<4>| x.powi_scalar(2).sum_dim(3);
        let v = obs.clone() - obs.narrow(2, 0, 1);
        len(ego.rotate_in(v.clone()))
            .into_data()
            .assert_approx_eq::<f32>(&len(v).into_data(), Tolerance::rel_abs(1e-5, 1e-5));
    }
}
