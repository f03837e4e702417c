//! Community assignments by differentiable soft k-means (design §13; not the paper's, whose S is
//! a per-agent MLP softmax, Alg. 2 line 3): ClusterNet's k-means layer on graph-smoothed
//! embeddings (Wilder et al., NeurIPS 2019), with DP-means' rule for the number of clusters
//! (Kulis & Jordan, ICML 2012), so that each scene gets as many communities as it has groups
//! (at most C) without being told how many.
//!
//! ```text
//! g_i = [p_i ; w_v · v_i]                                  last observed position (m) and
//!                                                          velocity × w_v (s → m)   [B, N, 4]
//! h⁰_i = [g_i ; γ ⊙ e_i]                                   e = the assignment MLP's output,
//!                                                          γ learned, γ₀ at init    [B, N, 4+E]
//! h^{k+1} = (D + I)⁻¹ (A + I) hᵏ                          `smoothing` steps on the community
//!                                                          graph (a weighted mean: metres stay)
//! seeds:  μ_1 = h of the highest-degree agent (ties: the farthest from the mean); μ_c = h of
//!         the agent farthest from μ_1..μ_{c−1}, a slot only while that distance is ≥ r
//!         (DP-means); at most C, slots ≥ n never; each comparison on a 1e-4 grid, equal
//!         values by index
//! repeat `iterations` times:  S_ic = softmax_c(−‖h_i − μ_c‖² / 2σ²),  μ_c = Σ_i S_ic h_i / Σ_i S_ic
//! S = softmax_c(−‖h_i − μ_c‖² / 2σ²) over the open slots   [B, N, C]  (closed slots 0)
//! ```
//!
//! The seeds are a discrete choice on detached embeddings; every assignment and centre update
//! after them is differentiable, so L_comm and the trajectory loss train γ and the MLP, which
//! can pull apart agents that the geometry alone puts together. γ starts small, not at 0: at
//! γ = 0 every embedding and centre is 0 along the learned dimensions, where the gradient of a
//! distance is then 0 too, and γ would never move. At initialisation S is close to the
//! geometric clustering: on the simulated validation split its hard version scores ARI /
//! NMI 0.755 / 0.907 against the true groups (`cargo run --release -p sgm-eval --example
//! group_graph -- <data> val`, r = 1.5 m, w_v = 2 s, two smoothing steps; the tuned
//! distance-and-heading baseline 0.744 / 0.911).
//!
//! Positions are compared as distances only, so S is invariant to the world frame's translation
//! and rotation (the degree that picks the first seed is too).
//!
//! Dimension legend: B scenes, N agents, C community slots, E learned embedding dimensions.

use burn::module::Param;
use burn::prelude::*;
use burn::tensor::activation::softmax;

use crate::prioritize::{first_set, largest_on_grid};

/// Configuration of [`SoftKMeans`].
#[derive(Config, Debug)]
pub struct SoftKMeansConfig {
    /// Learned embedding dimensions E appended to the geometry (the assignment MLP's output).
    #[config(default = 4)]
    pub learned_dims: usize,
    /// r (m): a new community opens only for an agent at least this far from every open
    /// community's seed. 1.5 m is the best of 1-1.5 m on the simulated validation split.
    #[config(default = 1.5)]
    pub radius: f64,
    /// w_v (s): velocity weight, so that walking 1 m/s apart counts as w_v metres apart.
    #[config(default = 2.0)]
    pub velocity_weight: f64,
    /// σ (m) of the soft assignments; well below r, so S is near hard between groups.
    #[config(default = 0.5)]
    pub bandwidth: f64,
    /// Graph smoothing steps before clustering.
    #[config(default = 2)]
    pub smoothing: usize,
    /// Centre updates after seeding.
    #[config(default = 3)]
    pub iterations: usize,
    /// γ₀ (m per unit of the MLP's output), the learned embedding's gain at initialisation;
    /// small, so that S starts near the geometric clustering, and not 0 (see the module docs).
    #[config(default = 0.1)]
    pub initial_gain: f64,
}

/// Soft k-means community assignment (the learned part is the gain γ; the MLP lives in the
/// [`crate::community::CommunityEncoder`]).
#[derive(Module, Debug)]
pub struct SoftKMeans {
    /// γ `[E]`, the learned embedding's gain.
    pub gain: Param<Tensor<1>>,
    /// r (m).
    pub radius: f64,
    /// w_v (s).
    pub velocity_weight: f64,
    /// σ (m).
    pub bandwidth: f64,
    /// Smoothing steps.
    pub smoothing: usize,
    /// Centre updates.
    pub iterations: usize,
}

impl SoftKMeansConfig {
    /// Builds the layer, γ = γ₀.
    pub fn init(&self, device: &Device) -> SoftKMeans {
        SoftKMeans {
            gain: Param::from_tensor(Tensor::full([self.learned_dims], self.initial_gain, device)),
            radius: self.radius,
            velocity_weight: self.velocity_weight,
            bandwidth: self.bandwidth,
            smoothing: self.smoothing,
            iterations: self.iterations,
        }
    }

    /// Checks the values; the message names the field under `prefix`.
    pub fn validate(&self, prefix: &str) -> Result<(), String> {
        for (name, v) in [
            ("radius", self.radius),
            ("bandwidth", self.bandwidth),
            ("velocity_weight", self.velocity_weight),
        ] {
            if !(v > 0.0 && (v as f32).is_finite()) {
                return Err(format!("{prefix}.{name} must be > 0, got {v}"));
            }
        }
        if !(self.initial_gain >= 0.0 && (self.initial_gain as f32).is_finite()) {
            return Err(format!(
                "{prefix}.initial_gain must be ≥ 0, got {}",
                self.initial_gain
            ));
        }
        if self.learned_dims == 0 {
            return Err(format!("{prefix}.learned_dims must be at least 1"));
        }
        Ok(())
    }
}

/// Squared distances between rows: `[B, N, E]` × `[B, C, E]` → `[B, N, C]`.
fn pairwise_sq(h: Tensor<3>, mu: Tensor<3>) -> Tensor<3> {
    let hh = h.clone().powi_scalar(2).sum_dim(2); // [b, n, 1]
    let mm = mu.clone().powi_scalar(2).sum_dim(2).swap_dims(1, 2); // [b, 1, c]
    (hh + mm - h.matmul(mu.swap_dims(1, 2)) * 2.0).clamp_min(0.0)
}

/// [`pairwise_sq`] as differences, `Σ (h_i − μ_c)²`: what the seeding's discrete choices
/// compare. The expanded form cancels `|h|²` against `2 h·μ`, an error of about 1e-7 · |h|²,
/// which with positions tens of metres from the origin (SDD) is above the tie grid and differs
/// between backends' matmuls; a difference has the rounding of the distance itself.
fn pairwise_sq_exact(h: Tensor<3>, mu: Tensor<3>) -> Tensor<3> {
    let [b, n, w] = h.dims();
    let c = mu.dims()[1];
    let d = h.reshape([b, n, 1, w]).expand([b, n, c, w])
        - mu.reshape([b, 1, c, w]).expand([b, n, c, w]);
    d.powi_scalar(2).sum_dim(3).reshape([b, n, c])
}

impl SoftKMeans {
    /// The geometry g = [p ; w_v · v] of each agent at the last observed step.
    ///
    /// # Shapes
    /// - `positions`, `velocities`: `[B, N, T, 2]` (model units, per second)
    /// - output: `[B, N, 4]`
    pub fn geometry(&self, positions: Tensor<4>, velocities: Tensor<4>) -> Tensor<3> {
        let [b, n, t, _] = positions.dims();
        let p = positions.narrow(2, t - 1, 1).reshape([b, n, 2]);
        let v = velocities.narrow(2, t - 1, 1).reshape([b, n, 2]) * self.velocity_weight;
        Tensor::cat(vec![p, v], 2).detach()
    }

    /// Soft assignments S.
    ///
    /// # Shapes
    /// - `geometry`: `[B, N, 4]` from [`Self::geometry`]
    /// - `learned`: `[B, N, E]` the assignment MLP's output
    /// - `adjacency`: `[B, N, N]` the community graph, `mask`: `[B, N]`
    /// - output: `[B, N, C]`, rows of padded agents and closed slots 0, real rows sum to 1
    pub fn forward(
        &self,
        geometry: Tensor<3>,
        learned: Tensor<3>,
        adjacency: Tensor<3>,
        mask: Tensor<2, Bool>,
        slots: usize,
    ) -> Tensor<3> {
        let [b, n, _] = geometry.dims();
        let e = self.gain.dims()[0];
        assert_shape!(learned, [b, n, e]);
        assert_shape!(adjacency, [b, n, n]);
        assert_shape!(mask, [b, n]);
        let device = geometry.device();
        let mask_f = mask.clone().float().reshape([b, n, 1]);
        let gain = self.gain.val().reshape([1, 1, e]);
        let mut h = Tensor::cat(vec![geometry, learned * gain], 2) * mask_f.clone(); // [b, n, 4+e]
        let [_, _, width] = h.dims();

        // (D + I)⁻¹ (A + I) h: each agent's weighted mean with its neighbours.
        let eye = Tensor::<2>::eye(n, &device).reshape([1, n, n]);
        let walk = adjacency.clone() + eye;
        let walk = walk.clone() / walk.sum_dim(2);
        for _ in 0..self.smoothing {
            h = walk.clone().matmul(h) * mask_f.clone();
        }

        // DP-means seeds on the detached embedding. Every choice is made on the prioritizer's
        // tie grid, equal values by index (crate::prioritize::TIE): a scene of two has equal
        // degrees and equal spreads in exact arithmetic, and rounding, which differs between
        // backends, must not pick which agent seeds slot 0.
        let hd = h.clone().detach();
        // The first seed: the highest degree, ties (isolated agents, degree 0; a scene of two)
        // broken by the distance from the scene's mean embedding: an order-free choice where
        // there is one, so that S follows a permutation of the agents (slot identity feeds the
        // prototypes), and the lowest index where there is none.
        let count = mask_f.clone().sum_dim(1).clamp_min(1.0); // [b, 1, 1]
        let centroid = hd.clone().sum_dim(1) / count; // [b, 1, width]
        let spread = pairwise_sq_exact(hd.clone(), centroid).reshape([b, n]);
        let degree = adjacency.detach().sum_dim(2).reshape([b, n]);
        let central = largest_on_grid(degree, mask.clone());
        let first = first_set(largest_on_grid(spread, central));
        let pick = |index: Tensor<1, Int>| {
            h.clone()
                .gather(1, index.reshape([b, 1, 1]).expand([b, 1, width]))
        };
        let mut centres = vec![pick(first)]; // [b, 1, width] each
        let mut open = vec![mask.clone().any_dim(1).reshape([b, 1])]; // [b, 1] each
        let far = |centre: &Tensor<3>| {
            pairwise_sq_exact(hd.clone(), centre.clone().detach())
                .reshape([b, n])
                .mask_fill(mask.clone().bool_not(), -1.0)
        };
        let mut nearest = far(&centres[0]); // [b, n]
        let r2 = self.radius * self.radius;
        for _ in 1..slots.min(n) {
            let dist = nearest.clone().max_dim(1); // [b, 1]
            let index = first_set(largest_on_grid(nearest.clone(), mask.clone()));
            let previous = open.last().expect("one slot").clone();
            open.push(previous.bool_and(dist.greater_equal_elem(r2)));
            let centre = pick(index);
            nearest = nearest.min_pair(far(&centre));
            centres.push(centre);
        }
        let opened = open.len();
        let open = Tensor::cat(open, 1).reshape([b, 1, opened]); // [b, 1, c']
        let mut mu = Tensor::cat(centres, 1); // [b, c', width]

        let scale = -1.0 / (2.0 * self.bandwidth * self.bandwidth);
        let assign = |mu: Tensor<3>| {
            let logits = (pairwise_sq(h.clone(), mu) * scale)
                .mask_fill(open.clone().bool_not().expand([b, n, opened]), -1e9);
            softmax(logits, 2) * mask_f.clone()
        };
        for _ in 0..self.iterations {
            let s = assign(mu.clone()); // [b, n, c']
            let sizes = s.clone().sum_dim(1).swap_dims(1, 2); // [b, c', 1]
            mu = s.swap_dims(1, 2).matmul(h.clone()) / (sizes + 1e-6);
        }
        let s = assign(mu) * open.float();
        if opened < slots {
            Tensor::cat(vec![s, Tensor::zeros([b, n, slots - opened], &device)], 2)
        } else {
            s
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mamba::scan::tests::device;

    /// `[1, N, 2, 2]` positions (two steps) and velocities of walkers at constant velocity.
    fn scene(agents: &[([f32; 2], [f32; 2])], device: &Device) -> (Tensor<4>, Tensor<4>) {
        let n = agents.len();
        let (mut p, mut v) = (Vec::<f32>::new(), Vec::<f32>::new());
        for (start, vel) in agents {
            for k in 0..2 {
                p.extend([start[0] + vel[0] * k as f32, start[1] + vel[1] * k as f32]);
                v.extend(vel);
            }
        }
        (
            Tensor::from_data(TensorData::new(p, [1, n, 2, 2]), device),
            Tensor::from_data(TensorData::new(v, [1, n, 2, 2]), device),
        )
    }

    fn argmax_rows(s: Tensor<3>) -> Vec<usize> {
        let [_, n, c] = s.dims();
        let v = s.into_data().try_to_vec::<f32>().unwrap();
        (0..n)
            .map(|i| {
                (0..c)
                    .max_by(|&a, &b| v[i * c + a].total_cmp(&v[i * c + b]))
                    .unwrap()
            })
            .collect()
    }

    /// Three groups (a pair, a triple and a walker alone, two of them 6 m apart walking the
    /// same way, one walking the other way beside the triple) and a padded agent: three open
    /// slots, one per group, closed slots and the padded row zero, rows summing to 1; the
    /// same partition after a rotation and translation of the world.
    #[test]
    fn finds_as_many_communities_as_groups_and_ignores_the_frame() {
        let device = device();
        let agents = [
            ([0.0, 0.0], [1.2, 0.0]),
            ([0.0, 0.7], [1.2, 0.0]),
            ([6.0, 0.0], [1.2, 0.0]),
            ([6.0, 0.7], [1.2, 0.0]),
            ([6.5, 0.35], [1.2, 0.0]),
            ([6.0, 3.0], [-1.2, 0.0]),
            ([0.0, 0.0], [0.0, 0.0]), // padded
        ];
        let mask = Tensor::<2, Bool>::from_data(
            TensorData::new(vec![true, true, true, true, true, true, false], [1, 7]),
            &device,
        );
        let km = SoftKMeansConfig::new().init(&device);
        // A graph with the group edges only (the clustering must not need the truth's count).
        let mut a = vec![0.0f32; 49];
        for (i, j) in [(0, 1), (2, 3), (2, 4), (3, 4)] {
            a[i * 7 + j] = 0.8;
            a[j * 7 + i] = 0.8;
        }
        let adjacency = Tensor::<3>::from_data(TensorData::new(a, [1, 7, 7]), &device);
        let run = |rot: f32, shift: [f32; 2]| {
            let (c, s) = (rot.cos(), rot.sin());
            let moved: Vec<([f32; 2], [f32; 2])> = agents
                .iter()
                .map(|(p, v)| {
                    (
                        [
                            c * p[0] - s * p[1] + shift[0],
                            s * p[0] + c * p[1] + shift[1],
                        ],
                        [c * v[0] - s * v[1], s * v[0] + c * v[1]],
                    )
                })
                .collect();
            let (p, v) = scene(&moved, &device);
            let learned = Tensor::<3>::ones([1, 7, 4], &device);
            km.forward(
                km.geometry(p, v),
                learned,
                adjacency.clone(),
                mask.clone(),
                8,
            )
        };
        let s = run(0.0, [0.0, 0.0]);
        assert_eq!(s.dims(), [1, 7, 8]);
        let labels = argmax_rows(s.clone());
        assert_eq!(labels[0], labels[1]);
        assert_eq!(labels[2], labels[3]);
        assert_eq!(labels[3], labels[4]);
        let distinct: std::collections::BTreeSet<_> = labels[..6].iter().collect();
        assert_eq!(distinct.len(), 3, "{labels:?}");
        let v = s.clone().into_data().try_to_vec::<f32>().unwrap();
        for i in 0..6 {
            let row: f32 = v[i * 8..i * 8 + 8].iter().sum();
            assert!((row - 1.0).abs() < 1e-5, "row {i} sums to {row}");
        }
        assert!(v[6 * 8..].iter().all(|&x| x == 0.0), "padded row");
        let used: std::collections::BTreeSet<usize> = labels[..6].iter().copied().collect();
        for c in 0..8 {
            if !used.contains(&c) {
                assert!((0..7).all(|i| v[i * 8 + c] == 0.0), "closed slot {c}");
            }
        }
        let turned = argmax_rows(run(1.1, [40.0, -13.0]));
        assert_eq!(turned, labels, "the partition follows the frame");
    }

    /// γ = γ₀ at initialisation, and the loss reaches it and the learned embedding through S;
    /// at γ₀ = 0 it would not (the stationary point the module docs describe).
    #[test]
    fn the_gain_starts_small_and_gets_a_gradient() {
        let device = device().autodiff();
        let km = SoftKMeansConfig::new().init(&device);
        assert_eq!(
            km.gain.val().into_data().try_to_vec::<f32>().unwrap(),
            vec![0.1; 4]
        );
        let (p, v) = scene(
            &[
                ([0.0, 0.0], [1.0, 0.0]),
                ([2.0, 0.0], [1.0, 0.0]), // opens a second community
                ([1.0, 0.1], [1.0, 0.0]), // between the two: a soft row
            ],
            &device,
        );
        let mask = Tensor::<2, Bool>::from_data(TensorData::new(vec![true; 3], [1, 3]), &device);
        let learned = Tensor::<3>::from_data(
            TensorData::new(
                (0..12).map(|k| k as f32 * 0.3).collect::<Vec<_>>(),
                [1, 3, 4],
            ),
            &device,
        )
        .require_grad();
        let adjacency = Tensor::<3>::zeros([1, 3, 3], &device);
        let target = Tensor::<3>::from_data(
            TensorData::new([1.0f32, 0.0, 0.0, 0.0].repeat(3), [1, 3, 4]),
            &device,
        );
        let grads_at = |km: &SoftKMeans| {
            let learned = learned.clone().detach().require_grad();
            let s = km.forward(
                km.geometry(p.clone(), v.clone()),
                learned.clone(),
                adjacency.clone(),
                mask.clone(),
                4,
            );
            let grads = (s - target.clone()).powi_scalar(2).sum().backward();
            let norm = |g: Option<Tensor<1>>| {
                g.map_or(0.0, |g| g.powi_scalar(2).sum().into_scalar::<f32>())
            };
            (
                norm(km.gain.grad(&grads)),
                norm(learned.grad(&grads).map(|g| g.reshape([12]))),
            )
        };
        let (gain, embedding) = grads_at(&km);
        assert!(gain > 1e-10 && embedding > 1e-10, "{gain} {embedding}");
        let dead = SoftKMeansConfig::new().with_initial_gain(0.0).init(&device);
        assert_eq!(grads_at(&dead), (0.0, 0.0), "γ₀ = 0 is a stationary point");
    }

    /// With no edges every degree ties at 0: S of the agents in reverse order is S reversed,
    /// slot for slot (the seeds do not depend on the agents' order).
    #[test]
    fn a_permutation_of_the_agents_permutes_s() {
        let device = device();
        let km = SoftKMeansConfig::new().init(&device);
        let agents: Vec<([f32; 2], [f32; 2])> = (0..6)
            .map(|i| {
                (
                    [(i * i) as f32 * 0.7, (i % 3) as f32],
                    [1.0, 0.1 * i as f32],
                )
            })
            .collect();
        let reversed: Vec<_> = agents.iter().rev().copied().collect();
        let mask = Tensor::<2, Bool>::from_data(TensorData::new(vec![true; 6], [1, 6]), &device);
        let s_of = |agents: &[([f32; 2], [f32; 2])]| {
            let (p, v) = scene(agents, &device);
            let learned = Tensor::<3>::zeros([1, 6, 4], &device);
            let zero = Tensor::<3>::zeros([1, 6, 6], &device);
            let s = km.forward(km.geometry(p, v), learned, zero, mask.clone(), 8);
            s.into_data().try_to_vec::<f32>().unwrap()
        };
        let (s, r) = (s_of(&agents), s_of(&reversed));
        for i in 0..6 {
            for c in 0..8 {
                let (a, b) = (s[i * 8 + c], r[(5 - i) * 8 + c]);
                assert!((a - b).abs() < 1e-6, "agent {i} slot {c}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn a_bad_value_names_its_field() {
        let e = SoftKMeansConfig::new()
            .with_radius(0.0)
            .validate("model.community.kmeans")
            .unwrap_err();
        assert!(e.contains("model.community.kmeans.radius"), "{e}");
    }
}
