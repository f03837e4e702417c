//! Group-affinity graph for community discovery (design §13, "Communities"): a
//! reading of the paper's unnamed "adjacency matrix A" of Sec. III-F as a graph of who walks
//! *together*, where the interaction graph ([`crate::graph`], Eqs. 3-4) says who *affects*
//! whom. Per observed step t and pair (i, j):
//!
//! ```text
//! a_ij(t) = exp(−|p_j − p_i|² / σ_d²)        close
//!         · h_ij                             heading: max(0, cos(v_i, v_j)) when both move
//!                                            faster than v_min, else 1
//!         · exp(−|v_j − v_i|² / σ_v²)        same velocity (a walker beside a stander: small)
//! A_ij = max(0, mean_t a_ij(t) − θ),  A_ii = 0,  padded agents have no edges
//! ```
//!
//! The floor θ drops the weak edges between strangers who happen to walk near each other in
//! the same direction: there are many of them, and summed they outweigh a group's few strong
//! edges, so that the modularity optimum merges groups (on the simulated test split, a greedy
//! modularity optimum of the graph with θ = 0 has ARI 0.53 against the true groups, 3.7
//! communities per window for 6.9 true; with θ = 0.2, 0.70 and 6.4; docs/results/communities.md,
//! `cargo run --release -p sgm-eval --example group_graph`).
//!
//! Unlike the interaction graph there is no time-to-collision term (two strangers walking at
//! each other get a zero heading factor, where the TTC term gives them the strongest edge) and
//! the alignment term decays with distance (a whole flow walking the same way is not one
//! block). The graph is data: inputs are detached, nothing is learned. Values lie in [0, 1 − θ].
//!
//! Dimension legend: B scenes, N agents, T observed steps.

use burn::prelude::*;
use burn::tensor::activation::relu;

use crate::graph::real_pairs;

/// Bandwidths of the group-affinity kernel.
#[derive(Config, Debug)]
pub struct GroupAffinityConfig {
    /// σ_d, distance bandwidth (m): pairs a metre or so apart, as walking groups keep
    /// (Moussaïd et al. 2010: 0.6-1.2 m between neighbours), keep most of their weight.
    #[config(default = 1.5)]
    pub sigma_d: f64,
    /// σ_v, velocity-difference bandwidth (m/s).
    #[config(default = 0.5)]
    pub sigma_v: f64,
    /// v_min (m/s): below it an agent counts as standing and its heading is not compared.
    #[config(default = 0.2)]
    pub moving_speed: f64,
    /// θ, the floor subtracted from the time-averaged kernel (edges below it are dropped); 0.2
    /// is the best of 0-0.3 for a greedy modularity optimum on the simulated validation split
    /// (ARI 0.74 at 0.15 and 0.2, 0.60 at 0).
    #[config(default = 0.2)]
    pub floor: f64,
}

/// The parameter-free affinity builder (the config's constants).
#[derive(Module, Debug)]
pub struct GroupAffinity {
    /// σ_d (m).
    pub sigma_d: f64,
    /// σ_v (m/s).
    pub sigma_v: f64,
    /// v_min (m/s).
    pub moving_speed: f64,
    /// θ, the edge floor.
    pub floor: f64,
}

impl GroupAffinityConfig {
    /// The builder.
    pub fn init(&self) -> GroupAffinity {
        GroupAffinity {
            sigma_d: self.sigma_d,
            sigma_v: self.sigma_v,
            moving_speed: self.moving_speed,
            floor: self.floor,
        }
    }

    /// Checks the bandwidths (> 0), the speed (≥ 0) and the floor (in [0, 1)); the message
    /// names the key under `prefix`.
    pub fn validate(&self, prefix: &str) -> Result<(), String> {
        use crate::config::{non_negative_f32, positive_f32};
        positive_f32(&format!("{prefix}.sigma_d"), self.sigma_d)?;
        positive_f32(&format!("{prefix}.sigma_v"), self.sigma_v)?;
        non_negative_f32(&format!("{prefix}.moving_speed"), self.moving_speed)?;
        let floor = self.floor;
        if !(0.0..1.0).contains(&floor) {
            return Err(format!(
                "{prefix}.floor must be in [0, 1) (the kernel's values lie in [0, 1]), got {floor}"
            ));
        }
        Ok(())
    }
}

impl GroupAffinity {
    /// The affinity graph of each scene, averaged over the observed steps.
    ///
    /// # Shapes
    /// - `positions`, `velocities`: `[B, N, T, 2]` (m, m/s)
    /// - `mask`: `[B, N]` real agents
    /// - output: `[B, N, N]`, symmetric, zero diagonal, zero rows and columns for padding
    pub fn forward(
        &self,
        positions: Tensor<4>,
        velocities: Tensor<4>,
        mask: Tensor<2, Bool>,
    ) -> Tensor<3> {
        let [b, n, t, _] = positions.dims();
        assert_shape!(velocities, [b, n, t, 2]);
        assert_shape!(mask, [b, n]);
        let device = positions.device();
        let p = positions.detach().swap_dims(1, 2); // [b, t, n, 2]
        let v = velocities.detach().swap_dims(1, 2);
        let pair_sq = |x: Tensor<4>| {
            let d = x.clone().unsqueeze_dim::<5>(2) - x.unsqueeze_dim::<5>(3); // [b,t,n,n,2]
            d.powi_scalar(2).sum_dim(4).reshape([b, t, n, n])
        };
        let close = (pair_sq(p) / -(self.sigma_d * self.sigma_d)).exp();
        let same_velocity = (pair_sq(v.clone()) / -(self.sigma_v * self.sigma_v)).exp();
        let speed = v.clone().powi_scalar(2).sum_dim(3).sqrt(); // [b, t, n, 1]
        let speed_i = speed.clone().reshape([b, t, n, 1]);
        let speed_j = speed.reshape([b, t, 1, n]);
        let dot = v.clone().matmul(v.swap_dims(2, 3)); // [b, t, n, n]
        let cos = dot / (speed_i.clone() * speed_j.clone()).clamp_min(1e-12);
        let moving = speed_i
            .greater_equal_elem(self.moving_speed)
            .expand([b, t, n, n])
            .bool_and(
                speed_j
                    .greater_equal_elem(self.moving_speed)
                    .expand([b, t, n, n]),
            );
        let heading = Tensor::<4>::ones([b, t, n, n], &device).mask_where(moving, relu(cos));
        let a = (close * heading * same_velocity)
            .mean_dim(1)
            .reshape([b, n, n]);
        let a = if self.floor > 0.0 {
            (a - self.floor).clamp_min(0.0)
        } else {
            a
        };

        a.mask_fill(real_pairs(mask).bool_not(), 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::graph::InteractionGraphConfig;
    use crate::mamba::scan::tests::device;

    /// A scene of agents moving at constant velocity: `[1, N, T, 2]` positions and velocities,
    /// all real but `padded`.
    fn scene(
        agents: &[([f32; 2], [f32; 2])],
        t: usize,
        padded: &[usize],
        device: &Device,
    ) -> (Tensor<4>, Tensor<4>, Tensor<2, Bool>) {
        let n = agents.len();
        let (mut p, mut v) = (Vec::<f32>::new(), Vec::<f32>::new());
        for (start, vel) in agents {
            for k in 0..t {
                let dt = 0.4 * k as f32;
                p.extend([start[0] + vel[0] * dt, start[1] + vel[1] * dt]);
                v.extend(vel);
            }
        }
        let real: Vec<bool> = (0..n).map(|i| !padded.contains(&i)).collect();
        (
            Tensor::from_data(TensorData::new(p, [1, n, t, 2]), device),
            Tensor::from_data(TensorData::new(v, [1, n, t, 2]), device),
            Tensor::from_data(TensorData::new(real, [1, n]), device),
        )
    }

    fn values(a: Tensor<3>) -> Vec<f32> {
        a.into_data().try_to_vec::<f32>().unwrap()
    }

    /// Two walkers side by side (0.8 m apart, the same velocity), two strangers on a head-on
    /// course, two people standing 0.5 m apart, and a walker passing a stander: by hand.
    #[test]
    fn kernel_by_hand_on_groups_strangers_and_standers() {
        let device = device();
        let cfg = GroupAffinityConfig::new().with_floor(0.0);
        let sd2 = (cfg.sigma_d * cfg.sigma_d) as f32;
        let sv2 = (cfg.sigma_v * cfg.sigma_v) as f32;
        let (p, v, m) = scene(
            &[
                ([0.0, 0.0], [1.2, 0.0]),   // 0, walks with 1
                ([0.0, 0.8], [1.2, 0.0]),   // 1
                ([20.0, 0.0], [1.0, 0.0]),  // 2, head-on with 3
                ([23.0, 0.0], [-1.0, 0.0]), // 3
                ([40.0, 0.0], [0.0, 0.0]),  // 4, stands with 5
                ([40.0, 0.5], [0.0, 0.0]),  // 5
            ],
            1,
            &[],
            &device,
        );
        let a = values(cfg.init().forward(p, v, m));
        let at = |i: usize, j: usize| a[i * 6 + j];
        assert!(
            (at(0, 1) - (-0.64 / sd2).exp()).abs() < 1e-6,
            "{}",
            at(0, 1)
        );
        assert_eq!(at(2, 3), 0.0, "opposite headings");
        assert!(
            (at(4, 5) - (-0.25 / sd2).exp()).abs() < 1e-6,
            "{}",
            at(4, 5)
        );
        // Walker 0 and stander 4 are 40 m apart: nothing; a stander's heading is not compared,
        // the velocity kernel decides (checked at T = 1 with 4 moved next to 0 below).
        assert!(at(0, 4) < 1e-30);
        let (p, v, m) = scene(
            &[([0.0, 0.0], [1.2, 0.0]), ([0.0, 0.8], [0.0, 0.0])],
            1,
            &[],
            &device,
        );
        let a = values(cfg.init().forward(p.clone(), v.clone(), m.clone()));
        let want = (-0.64 / sd2).exp() * (-1.44 / sv2).exp();
        assert!((a[1] - want).abs() < 1e-6, "{} vs {want}", a[1]);
        // The floor: the walker beside the stander (0.0024 by hand) falls below 0.2 and loses
        // the edge; an edge above it is lowered by θ.
        let floored = values(GroupAffinityConfig::new().init().forward(p, v, m));
        assert_eq!(floored[1], 0.0, "{want} is under the floor");
        let (p, v, m) = scene(
            &[([0.0, 0.0], [1.2, 0.0]), ([0.0, 0.8], [1.2, 0.0])],
            1,
            &[],
            &device,
        );
        let floored = values(GroupAffinityConfig::new().init().forward(p, v, m));
        let want = (-0.64 / sd2).exp() - 0.2;
        assert!((floored[1] - want).abs() < 1e-6, "{} vs {want}", floored[1]);
    }

    /// The issue's point, on one scene: the interaction graph gives the strangers on a
    /// collision course a stronger edge than the pair walking together; the affinity graph
    /// the reverse. Also: symmetric, zero diagonal, padding, values in [0, 1], averaged over
    /// time (the pair drifting apart loses weight as it goes).
    #[test]
    fn groups_outrank_strangers_and_the_graph_is_well_formed() {
        let device = device();
        let (p, v, m) = scene(
            &[
                ([0.0, 0.0], [1.2, 0.0]),
                ([0.0, 0.8], [1.2, 0.0]),
                ([3.0, 0.4], [-1.2, 0.0]),
                ([1.0, 3.0], [0.0, -1.0]), // padded
                ([0.0, -1.0], [1.2, -0.5]),
            ],
            8,
            &[3],
            &device,
        );
        let graph = InteractionGraphConfig::new()
            .init()
            .forward(p.clone(), v.clone(), m.clone());
        let w = values(graph.weights.narrow(1, 0, 1).reshape([1, 5, 5]));
        assert!(
            w[2] > w[1],
            "interaction graph: stranger {} vs group {}",
            w[2],
            w[1]
        );
        let a = values(
            GroupAffinityConfig::new()
                .with_floor(0.0)
                .init()
                .forward(p, v, m),
        );
        assert!(
            a[1] > 0.5 && a[2] == 0.0,
            "affinity: group {} stranger {}",
            a[1],
            a[2]
        );
        for i in 0..5 {
            assert_eq!(a[i * 5 + i], 0.0);
            assert_eq!((a[3 * 5 + i], a[i * 5 + 3]), (0.0, 0.0), "padded agent 3");
            for j in 0..5 {
                assert!((a[i * 5 + j] - a[j * 5 + i]).abs() < 1e-7);
                assert!((0.0..=1.0).contains(&a[i * 5 + j]));
            }
        }
        // Agent 4 drifts away from 0 at 0.5 m/s across: less than the steady pair.
        assert!(a[4] > 0.0 && a[4] < a[1], "{} {}", a[4], a[1]);
    }
}
