//! Dynamic interaction graph (paper Sec. III-C, Eqs. 3-4; design §2).
//!
//! Per observed step t and ordered pair (i, j), with Δp = p_j − p_i and Δv = v_j − v_i:
//!
//! ```text
//! w_ij = α·exp(−|Δp|²/σ_p)                         distance
//!      + β·max(0, cos(v_i, v_j))                   velocity alignment (0 for a zero velocity)
//!      + min(γ / (TTC + ε), cap)  if Δp·Δv < 0     time to collision, TTC = |Δp| / |Δv|
//! E = {(i, j) : |Δp| < d_max, j ∈ top-k(w_i·)},  w_ii = 0,  padded agents have no edges
//! H_i = Σ_j w_ij                                   weighted-degree centrality (Sec. III-D)
//! ```
//!
//! The graph is data, not a learned quantity: inputs are detached and nothing here has
//! parameters. Top-k keeps every j whose weight reaches the k-th largest of row i, so exact
//! ties at the threshold may keep a few more than k (continuous weights make that rare).
//!
//! Dimension legend: B scenes, N agents, T observed steps.

use burn::prelude::*;
use burn::tensor::activation::relu;

/// Constants of the edge weights; defaults are the paper's (Sec. III-C).
#[derive(Config, Debug)]
pub struct InteractionGraphConfig {
    /// α, weight of the distance kernel.
    #[config(default = 1.0)]
    pub alpha: f64,
    /// σ_p, bandwidth of the distance kernel (m²).
    #[config(default = 2.0)]
    pub sigma_p: f64,
    /// β, weight of the velocity alignment.
    #[config(default = 0.5)]
    pub beta: f64,
    /// γ, numerator of the inverse TTC.
    #[config(default = 2.0)]
    pub gamma: f64,
    /// ε added to TTC (s).
    #[config(default = 1e-3)]
    pub ttc_eps: f64,
    /// Cap on the TTC term.
    #[config(default = 10.0)]
    pub ttc_cap: f64,
    /// Edges only between agents closer than this (m).
    #[config(default = 10.0)]
    pub d_max: f64,
    /// Neighbours kept per agent.
    #[config(default = 20)]
    pub top_k: usize,
    /// Speeds (m/s) below this count as zero velocity.
    #[config(default = 1e-6)]
    pub speed_eps: f64,
}

/// The parameter-free graph builder.
#[derive(Module, Debug)]
pub struct InteractionGraph {
    /// α.
    pub alpha: f64,
    /// σ_p.
    pub sigma_p: f64,
    /// β.
    pub beta: f64,
    /// γ.
    pub gamma: f64,
    /// ε of TTC.
    pub ttc_eps: f64,
    /// TTC cap.
    pub ttc_cap: f64,
    /// d_max.
    pub d_max: f64,
    /// top-k.
    pub top_k: usize,
    /// Zero-speed threshold.
    pub speed_eps: f64,
}

impl InteractionGraphConfig {
    /// Checks the constants (the weights ≥ 0, the bandwidth, ε's, cap and radius > 0, all in
    /// f32 range); the message names the key.
    pub fn validate(&self) -> Result<(), String> {
        use crate::config::{non_negative_f32, positive_f32};
        non_negative_f32("model.graph.alpha", self.alpha)?;
        non_negative_f32("model.graph.beta", self.beta)?;
        non_negative_f32("model.graph.gamma", self.gamma)?;
        positive_f32("model.graph.sigma_p", self.sigma_p)?;
        positive_f32("model.graph.ttc_eps", self.ttc_eps)?;
        positive_f32("model.graph.ttc_cap", self.ttc_cap)?;
        positive_f32("model.graph.d_max", self.d_max)?;
        positive_f32("model.graph.speed_eps", self.speed_eps)
    }

    /// Builds the graph builder.
    pub fn init(&self) -> InteractionGraph {
        InteractionGraph {
            alpha: self.alpha,
            sigma_p: self.sigma_p,
            beta: self.beta,
            gamma: self.gamma,
            ttc_eps: self.ttc_eps,
            ttc_cap: self.ttc_cap,
            d_max: self.d_max,
            top_k: self.top_k,
            speed_eps: self.speed_eps,
        }
    }
}

/// The graph of every observed step.
#[derive(Debug, Clone)]
pub struct GraphOutput {
    /// Pruned edge weights `[B, T, N, N]` (row i: agent i's neighbours).
    pub weights: Tensor<4>,
    /// Weighted-degree centrality `[B, T, N]`.
    pub degree: Tensor<3>,
}

impl GraphOutput {
    /// Weights of the last observed step `[B, N, N]`.
    pub fn last_weights(&self) -> Tensor<3> {
        let [b, t, n, _] = self.weights.dims();
        self.weights.clone().narrow(1, t - 1, 1).reshape([b, n, n])
    }

    /// The symmetrised adjacency A = (W + Wᵀ)/2 of the last step `[B, N, N]` (design §2).
    pub fn last_adjacency(&self) -> Tensor<3> {
        let w = self.last_weights();
        (w.clone() + w.swap_dims(1, 2)) * 0.5
    }

    /// Degree centrality at the last observed step `[B, N]`.
    pub fn last_degree(&self) -> Tensor<2> {
        let [b, t, n] = self.degree.dims();
        self.degree.clone().narrow(1, t - 1, 1).reshape([b, n])
    }
}

/// The pairs (i, j) that may carry an edge: both agents real and i ≠ j.
///
/// # Shapes
/// - `mask`: `[B, N]` → `[B, N, N]`
pub(crate) fn real_pairs(mask: Tensor<2, Bool>) -> Tensor<3, Bool> {
    let [b, n] = mask.dims();
    let off_diagonal = Tensor::<2>::eye(n, &mask.device())
        .equal_elem(0.0)
        .reshape([1, n, n])
        .expand([b, n, n]);
    mask.clone()
        .reshape([b, n, 1])
        .bool_and(mask.reshape([b, 1, n]))
        .bool_and(off_diagonal)
}

/// `[B, N, T]` of the graph's inputs (`positions` and `velocities` `[B, N, T, 2]`, `mask`
/// `[B, N]`), checked against each other.
fn input_dims(positions: &Tensor<4>, velocities: &Tensor<4>, mask: &Tensor<2, Bool>) -> [usize; 3] {
    let [b, n, t, _] = positions.dims();
    assert_shape!(velocities, [b, n, t, 2]);
    assert_shape!(mask, [b, n]);
    [b, n, t]
}

/// Finite-difference velocities (design §1): `v_t = (p_t − p_{t−1}) / dt`, and `v_1 = v_2`.
///
/// # Shapes
/// - `positions`: `[B, N, T, 2]`
/// - `dt`: `[B]` seconds per step
/// - output: `[B, N, T, 2]` (zeros when T = 1)
pub fn velocities(positions: Tensor<4>, dt: Tensor<1>) -> Tensor<4> {
    let [b, n, t, _] = positions.dims();
    if t < 2 {
        return positions.zeros_like();
    }
    let diff = positions.clone().narrow(2, 1, t - 1) - positions.narrow(2, 0, t - 1);
    let v = diff / dt.reshape([b, 1, 1, 1]);
    let v = Tensor::cat(vec![v.clone().narrow(2, 0, 1), v], 2);
    assert_shape!(v, [b, n, t, 2]);
    v
}

impl InteractionGraph {
    /// Unpruned weights `w_ij` of Eq. 3 for every ordered pair, without masking.
    ///
    /// # Shapes
    /// - `p`, `v`: `[B, T, N, 2]`
    /// - output: weights `[B, T, N, N]` and distances `[B, T, N, N]`
    pub fn pair_weights(&self, p: Tensor<4>, v: Tensor<4>) -> (Tensor<4>, Tensor<4>) {
        let [b, t, n, _] = p.dims();
        let shape = [b, t, n, n];
        let dp = p.clone().unsqueeze_dim::<5>(2) - p.unsqueeze_dim::<5>(3); // [b,t,i,j,2] = p_j − p_i
        let dv = v.clone().unsqueeze_dim::<5>(2) - v.clone().unsqueeze_dim::<5>(3);
        let dist2 = dp.clone().powi_scalar(2).sum_dim(4).reshape(shape);
        let dist = dist2.clone().sqrt();
        let w_dist = (dist2 / (-self.sigma_p)).exp() * self.alpha;

        let speed = v.clone().powi_scalar(2).sum_dim(3).sqrt(); // [b,t,n,1]
        let speed_i = speed.clone().reshape([b, t, n, 1]);
        let speed_j = speed.reshape([b, t, 1, n]);
        let dot = (v.clone().unsqueeze_dim::<5>(3) * v.unsqueeze_dim::<5>(2))
            .sum_dim(4)
            .reshape(shape);
        let moving = speed_i
            .clone()
            .greater_elem(self.speed_eps)
            .bool_and(speed_j.clone().greater_elem(self.speed_eps));
        let cos = dot / (speed_i * speed_j).clamp_min(self.speed_eps * self.speed_eps);
        let w_vel = relu(cos).mask_fill(moving.bool_not(), 0.0) * self.beta;

        let rel_speed = dv.clone().powi_scalar(2).sum_dim(4).reshape(shape).sqrt();
        let closing_rate = (dp * dv).sum_dim(4).reshape(shape);
        let w_ttc = self.ttc_weight(dist.clone(), rel_speed, closing_rate);
        (w_dist + w_vel + w_ttc, dist)
    }

    /// The time-to-collision term of Eq. 3: `min(γ / (TTC + ε), cap)` with TTC = |Δp| / |Δv|
    /// where the pair approaches (Δp·Δv < 0), else 0.
    ///
    /// # Shapes
    /// - `dist` |Δp|, `rel_speed` |Δv|, `closing_rate` Δp·Δv: the same shape → that shape
    pub fn ttc_weight<const D: usize>(
        &self,
        dist: Tensor<D>,
        rel_speed: Tensor<D>,
        closing_rate: Tensor<D>,
    ) -> Tensor<D> {
        let ttc = dist / rel_speed.clamp_min(self.speed_eps);
        ((ttc + self.ttc_eps).recip() * self.gamma)
            .clamp_max(self.ttc_cap)
            .mask_fill(closing_rate.lower_elem(0.0).bool_not(), 0.0)
    }

    /// The pruned graph of every observed step.
    ///
    /// On the CPU backends ([`host_kernels_available`](crate::mamba::host_kernels_available)) this is one pass over the pairs
    /// on the host ([`Self::forward_host`]): the graph is data, so nothing is differentiated,
    /// and the ≈ 40 tensor ops over `[B, T, N, N]` and the sort of Burn's `topk` become one loop
    /// and a selection per row. Other backends (wgpu) run the tensor ops
    /// ([`Self::forward_tensor`]), the reference the host pass is tested against.
    ///
    /// # Shapes
    /// - `positions`: `[B, N, T, 2]` (model units ≈ m)
    /// - `velocities`: `[B, N, T, 2]` (m/s)
    /// - `mask`: `[B, N]` real agents
    /// - output: weights `[B, T, N, N]`, degree `[B, T, N]`
    pub fn forward(
        &self,
        positions: Tensor<4>,
        velocities: Tensor<4>,
        mask: Tensor<2, Bool>,
    ) -> GraphOutput {
        if crate::mamba::host_kernels_available(&positions.device()) {
            self.forward_host(positions, velocities, mask)
        } else {
            self.forward_tensor(positions, velocities, mask)
        }
    }

    /// [`Self::forward`] as one host pass over the pairs, with the tensor ops' arithmetic in
    /// the same order (so the weights agree to the last bit or so).
    ///
    /// # Shapes
    /// As [`Self::forward`].
    pub fn forward_host(
        &self,
        positions: Tensor<4>,
        velocities: Tensor<4>,
        mask: Tensor<2, Bool>,
    ) -> GraphOutput {
        let [b, n, t] = input_dims(&positions, &velocities, &mask);
        let device = positions.device();
        let host = |x: Tensor<4>| -> Vec<f32> {
            x.detach()
                .into_data()
                .convert::<f32>()
                .try_into_vec::<f32>()
                .expect("graph: f32 positions")
        };
        let (p, v) = (host(positions), host(velocities));
        let real: Vec<bool> = mask
            .into_data()
            .try_into_vec::<bool>()
            .expect("graph: bool mask");
        let (alpha, sigma, beta) = (self.alpha as f32, self.sigma_p as f32, self.beta as f32);
        let (gamma, ttc_eps, cap) = (self.gamma as f32, self.ttc_eps as f32, self.ttc_cap as f32);
        let (d_max, eps) = (self.d_max as f32, self.speed_eps as f32);
        let prune = self.top_k < n.saturating_sub(1);
        let mut w = vec![0.0f32; b * t * n * n];
        let mut degree = vec![0.0f32; b * t * n];
        let mut sorted = vec![0.0f32; n];
        let mut speed = vec![0.0f32; n];
        for s in 0..b {
            for step in 0..t {
                // Agent a's position and velocity at this step ([B, N, T, 2] layout).
                let at = |a: usize| ((s * n + a) * t + step) * 2;
                for (a, sp) in speed.iter_mut().enumerate() {
                    let k = at(a);
                    *sp = (v[k] * v[k] + v[k + 1] * v[k + 1]).sqrt();
                }
                let base = (s * t + step) * n * n;
                for i in 0..n {
                    let row = &mut w[base + i * n..base + (i + 1) * n];
                    if !real[s * n + i] {
                        continue;
                    }
                    let ki = at(i);
                    let speed_i = speed[i];
                    for (j, wij) in row.iter_mut().enumerate() {
                        if j == i || !real[s * n + j] {
                            continue;
                        }
                        let kj = at(j);
                        let (dpx, dpy) = (p[kj] - p[ki], p[kj + 1] - p[ki + 1]);
                        let (dvx, dvy) = (v[kj] - v[ki], v[kj + 1] - v[ki + 1]);
                        let dist2 = dpx * dpx + dpy * dpy;
                        let dist = dist2.sqrt();
                        if dist.is_nan() || dist >= d_max {
                            continue;
                        }
                        let w_dist = (dist2 / -sigma).exp() * alpha;
                        let speed_j = speed[j];
                        let dot = v[ki] * v[kj] + v[ki + 1] * v[kj + 1];
                        let cos = dot / (speed_i * speed_j).max(eps * eps);
                        let w_vel = if speed_i > eps && speed_j > eps {
                            cos.max(0.0) * beta
                        } else {
                            0.0
                        };
                        let rel_speed = (dvx * dvx + dvy * dvy).sqrt();
                        let w_ttc = if dpx * dvx + dpy * dvy < 0.0 {
                            let ttc = dist / rel_speed.max(eps);
                            ((ttc + ttc_eps).recip() * gamma).min(cap)
                        } else {
                            0.0
                        };
                        *wij = w_dist + w_vel + w_ttc;
                    }
                    if prune {
                        // The k-th largest of the row (zeros included, as `topk` sees it);
                        // everything below it goes.
                        sorted.copy_from_slice(row);
                        let k = self.top_k - 1;
                        let (_, kth, _) = sorted.select_nth_unstable_by(k, |a, c| c.total_cmp(a));
                        let kth = *kth;
                        for wij in row.iter_mut() {
                            if *wij < kth {
                                *wij = 0.0;
                            }
                        }
                    }
                    degree[(s * t + step) * n + i] = row.iter().sum();
                }
            }
        }
        GraphOutput {
            weights: Tensor::from_data(TensorData::new(w, [b, t, n, n]), &device),
            degree: Tensor::from_data(TensorData::new(degree, [b, t, n]), &device),
        }
    }

    /// [`Self::forward`] as tensor ops (any backend; the reference of the host pass).
    ///
    /// # Shapes
    /// As [`Self::forward`].
    pub fn forward_tensor(
        &self,
        positions: Tensor<4>,
        velocities: Tensor<4>,
        mask: Tensor<2, Bool>,
    ) -> GraphOutput {
        let [b, n, t] = input_dims(&positions, &velocities, &mask);
        let p = positions.detach().swap_dims(1, 2); // [b, t, n, 2]
        let v = velocities.detach().swap_dims(1, 2);
        let (w, dist) = self.pair_weights(p, v);

        let keep = real_pairs(mask)
            .reshape([b, 1, n, n])
            .expand([b, t, n, n])
            .bool_and(dist.lower_elem(self.d_max));
        let mut w = w.mask_fill(keep.bool_not(), 0.0);
        if self.top_k < n.saturating_sub(1) {
            let kth = w.clone().topk(self.top_k, 3).narrow(3, self.top_k - 1, 1); // [b,t,n,1]
            let below = w.clone().lower(kth.expand([b, t, n, n]));
            w = w.mask_fill(below, 0.0);
        }
        let degree = w.clone().sum_dim(3).reshape([b, t, n]);
        GraphOutput { weights: w, degree }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mamba::scan::tests::device;
    use burn::tensor::Distribution;

    /// The host pass against the tensor ops: random scenes with padded agents, standing
    /// agents (zero velocity), pairs beyond d_max, and top-k pruning on and off.
    #[test]
    fn the_host_pass_equals_the_tensor_ops() {
        let device = device();
        device.seed(21);
        let (b, n, t) = (3, 9, 4);
        let mut positions =
            Tensor::<4>::random([b, n, t, 2], Distribution::Uniform(-6.0, 6.0), &device);
        // Agent 2 of scene 0 stands still (the same position at every step).
        let still = positions.clone().slice([0..1, 2..3, 0..1, 0..2]);
        positions = positions.slice_assign([0..1, 2..3, 0..t, 0..2], still.expand([1, 1, t, 2]));
        let dt = Tensor::<1>::from_floats([0.4, 0.4, 0.4], &device);
        let velocities = velocities(positions.clone(), dt);
        let real: Vec<bool> = (0..b * n).map(|k| k % n < [9, 6, 1][k / n]).collect();
        let mask = Tensor::<2, Bool>::from_data(TensorData::new(real, [b, n]), &device);
        for top_k in [3, 20] {
            let graph = InteractionGraphConfig::new()
                .with_top_k(top_k)
                .with_d_max(8.0)
                .init();
            let host = graph.forward_host(positions.clone(), velocities.clone(), mask.clone());
            let tensor = graph.forward_tensor(positions.clone(), velocities.clone(), mask.clone());
            let tol = burn::tensor::Tolerance::<f32>::rel_abs(1e-6, 1e-6);
            let (wh, wt) = (host.weights.into_data(), tensor.weights.into_data());
            let nonzero = wt.iter::<f32>().filter(|v| *v != 0.0).count();
            assert!(nonzero > 20, "top_k {top_k}: only {nonzero} edges");
            wh.assert_approx_eq::<f32>(&wt, tol);
            host.degree
                .into_data()
                .assert_approx_eq::<f32>(&tensor.degree.into_data(), tol);
        }
    }

    /// One step, agents given as (x, y, vx, vy).
    fn graph_of(agents: &[[f32; 4]], top_k: usize) -> Vec<f32> {
        let device = device();
        let n = agents.len();
        let pos: Vec<f32> = agents.iter().flat_map(|a| [a[0], a[1]]).collect();
        let vel: Vec<f32> = agents.iter().flat_map(|a| [a[2], a[3]]).collect();
        let p = Tensor::<4>::from_data(TensorData::new(pos, [1, n, 1, 2]), &device);
        let v = Tensor::<4>::from_data(TensorData::new(vel, [1, n, 1, 2]), &device);
        let mask = Tensor::<2, Bool>::from_data(TensorData::new(vec![true; n], [1, n]), &device);
        let g = InteractionGraphConfig::new().with_top_k(top_k).init();
        g.forward(p, v, mask)
            .weights
            .into_data()
            .try_to_vec::<f32>()
            .unwrap()
    }

    fn close(a: f32, b: f32) {
        assert!((a - b).abs() < 1e-4, "{a} vs {b}");
    }

    #[test]
    fn approaching_pair_gets_the_ttc_term() {
        // 2 m apart, walking at each other at 1 m/s each: TTC = 2 / 2 = 1 s, cos = −1.
        let w = graph_of(&[[0.0, 0.0, 1.0, 0.0], [2.0, 0.0, -1.0, 0.0]], 20);
        let expected = (-4.0f32 / 2.0).exp() + 2.0 / (1.0 + 1e-3);
        close(w[1], expected);
        close(w[2], expected);
        close(w[0], 0.0); // no self loop
    }

    #[test]
    fn receding_pair_has_no_ttc_and_aligned_pair_has_velocity_term() {
        let receding = graph_of(&[[0.0, 0.0, -1.0, 0.0], [2.0, 0.0, 1.0, 0.0]], 20);
        close(receding[1], (-2.0f32).exp());
        // Side by side, same velocity: cos = 1, relative velocity 0 → no TTC.
        let aligned = graph_of(&[[0.0, 0.0, 1.0, 0.0], [0.0, 1.0, 1.0, 0.0]], 20);
        close(aligned[1], (-0.5f32).exp() + 0.5);
    }

    #[test]
    fn ttc_is_capped_and_zero_velocity_has_no_alignment() {
        // 0.01 m apart closing at 2 m/s: γ/(0.005 + ε) = 333 → capped at 10.
        let w = graph_of(&[[0.0, 0.0, 1.0, 0.0], [0.01, 0.0, -1.0, 0.0]], 20);
        close(w[1], (-0.0001f32 / 2.0).exp() + 10.0);
        // One agent standing: cos is 0; the walker approaches it, so TTC = 2 / 1.
        let w = graph_of(&[[0.0, 0.0, 0.0, 0.0], [2.0, 0.0, -1.0, 0.0]], 20);
        close(w[1], (-2.0f32).exp() + 2.0 / (2.0 + 1e-3));
    }

    #[test]
    fn d_max_and_top_k_prune_edges() {
        // Agent 2 is 12 m away: no edge either way.
        let w = graph_of(
            &[
                [0.0, 0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0, 0.0],
                [12.0, 0.0, 0.0, 0.0],
            ],
            20,
        );
        close(w[2], 0.0);
        close(w[6], 0.0);
        assert!(w[1] > 0.0);
        // top-1: agent 0 keeps only its nearest neighbour (1 at 1 m, not 2 at 2 m).
        let w = graph_of(
            &[
                [0.0, 0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0, 0.0],
                [-2.0, 0.0, 0.0, 0.0],
            ],
            1,
        );
        close(w[1], (-0.5f32).exp());
        close(w[2], 0.0);
        // Pruning is per row: agent 2's nearest is 0 (2 m) rather than 1 (3 m).
        close(w[6], (-2.0f32).exp());
        close(w[7], 0.0);
    }

    #[test]
    fn padded_agents_have_no_edges_and_velocity_copies_first_step() {
        let device = device();
        let p = Tensor::<4>::from_data(
            TensorData::new(
                vec![0.0f32, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0],
                [1, 2, 2, 2],
            ),
            &device,
        );
        let dt = Tensor::<1>::from_data(TensorData::new(vec![0.5f32], [1]), &device);
        let v: Vec<f32> = velocities(p.clone(), dt.clone())
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        assert_eq!(v, vec![2.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let mask =
            Tensor::<2, Bool>::from_data(TensorData::new(vec![true, false], [1, 2]), &device);
        let g = InteractionGraphConfig::new()
            .init()
            .forward(p.clone(), velocities(p, dt), mask);
        assert_eq!(g.weights.abs().sum().into_scalar::<f32>(), 0.0);
    }
}
