//! Each agent's neighbourhood: an SSM over its own interaction-graph neighbours (paper Sec.
//! III-C's top-k edges, read as "SSMs operating on dynamically constructed interaction graphs";
//! docs/design.md, "Each agent's neighbourhood").
//!
//! ```text
//! N_i = the k largest w_ij(T) of row i with w_ij > 0    (top-k edges of the last step;
//!       always k slots, masked filler where the row has fewer edges)
//! order: ascending w_ij, so the strongest neighbour is the last token (as Sec. III-D orders)
//! token_ij = valid_ij · MLP_tok([g_ij ; Z_j[T]])         [B, N, k, d]
//!   g_ij, in agent i's heading frame R_i (crate::frame), positions / s:
//!     R_i(p_j^T − p_i^T)/s, R_i(p_j^1 − p_i^1)/s, R_i(v_j^T − v_i^T), R_i v_j^T,
//!     |p_j^T − p_i^T|/s, w_ij, min(γ/(TTC+ε), cap)/cap (approaching pairs, else 0),
//!     the distance of closest approach within τ_max at constant velocities / s
//! scan (default):  c_i = MambaLayer(token_i1..token_ik)[last]       one causal pass per agent
//! pool:            c_i = Linear([mean_j token_ij ; max_j token_ij])  (masked)
//! c_i ← has_neighbour_i · c_i                            [B, N, d]   zero for the isolated
//! ```
//!
//! `c_i` is the agent's social context. The model adds a projection of it to every step of Z
//! before the social triplet (so the triplet, the gate and the global scan read it) and hands it
//! to the decoder's MLP_enc beside the global features. Cost: O(N·k) tokens, linear in N for a
//! fixed k, as the rest of the model.
//!
//! Padded agents have no edges, so they are never a neighbour; an agent's tokens depend only on
//! the agents its graph row keeps. The graph is data (no gradient flows through w_ij or the
//! choice of neighbours); the tokens' geometry and Z_j carry the gradient.
//!
//! Dimension legend: B scenes, N agents, T observed steps, k neighbours, F geometric features
//! (12), d model.

use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;

use crate::frame::AgentFrames;
use crate::graph::InteractionGraph;
use crate::mamba::{MambaConfig, MambaLayer};
use crate::mlp::{Mlp, MlpConfig};

/// Geometric features per (agent, neighbour) token.
pub const GEOMETRY_FEATURES: usize = 12;

/// How an agent's neighbour tokens become its social context.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NeighbourMixer {
    /// A causal Mamba pass over the neighbours in ascending w_ij; the last output.
    Scan,
    /// Masked mean and max over the neighbour tokens (message passing, one step).
    Pool,
}

crate::config_enum!(NeighbourMixer { Scan => "scan", Pool => "pool" });

/// Configuration of the [`NeighbourhoodEncoder`], the `[model.neighbourhood]` table of a
/// config. Its scan uses the model's mixer and its positions the model's scale
/// ([`init`](Self::init) takes both).
#[derive(Config, Debug)]
pub struct NeighbourhoodEncoderConfig {
    /// The encoder on (off: the paper's channels only, the ego token and the global scan).
    #[config(default = true)]
    pub enabled: bool,
    /// Neighbours read per agent, the strongest edges of its graph row (at most the graph's
    /// top-k; fewer where the row has fewer edges).
    #[config(default = 8)]
    pub neighbours: usize,
    /// The mixer over the neighbour tokens.
    #[config(default = "NeighbourMixer::Scan")]
    pub mixer: NeighbourMixer,
    /// Horizon (s) of the closest-approach feature.
    #[config(default = 4.0)]
    pub approach_horizon: f64,
}

/// Every agent's social context from its graph neighbours.
#[derive(Module, Debug)]
pub struct NeighbourhoodEncoder {
    /// MLP_tok: F + d → d → d.
    pub token: Mlp,
    /// The scan over the tokens (`NeighbourMixer::Scan`).
    pub scan: Option<MambaLayer>,
    /// 2d → d after the pooling (`NeighbourMixer::Pool`).
    pub pool: Option<Linear>,
    /// k.
    pub neighbours: usize,
    /// s.
    pub position_scale: f64,
    /// τ_max.
    pub approach_horizon: f64,
}

impl NeighbourhoodEncoderConfig {
    /// Builds the encoder: its scan with the mixer `mamba` (whose `d_model` is the model width
    /// d), positions divided by `position_scale` (the model's).
    pub fn init(
        &self,
        mamba: &MambaConfig,
        position_scale: f64,
        device: &Device,
    ) -> NeighbourhoodEncoder {
        let d = mamba.d_model;
        NeighbourhoodEncoder {
            token: MlpConfig::new(GEOMETRY_FEATURES + d, d, d).init(device),
            scan: (self.mixer == NeighbourMixer::Scan).then(|| mamba.init_layer(device)),
            pool: (self.mixer == NeighbourMixer::Pool)
                .then(|| LinearConfig::new(2 * d, d).init(device)),
            neighbours: self.neighbours,
            position_scale,
            approach_horizon: self.approach_horizon,
        }
    }
}

/// Each agent's neighbours: indices `[B, N, k]` into the agent axis, strongest last, and
/// whether each is a real edge `[B, N, k]` (1.0) or filler (0.0).
#[derive(Debug, Clone)]
pub struct Neighbours {
    /// Neighbour indices, ascending w_ij.
    pub index: Tensor<3, Int>,
    /// Their edge weights w_ij (0 for filler).
    pub weight: Tensor<3>,
    /// 1.0 where the edge exists.
    pub valid: Tensor<3>,
}

impl Neighbours {
    /// The `k` strongest edges of every row of `weights` `[B, N, N]` (pruned graph weights,
    /// 0 where there is no edge), in ascending order, filler first; `None` when `k` is 0 or
    /// N is 1. Always `k` slots, however many agents the batch is padded to, so that an
    /// agent's tokens (filler included, which the scan reads too) do not depend on what its
    /// scene is batched with. Filler points at agent 0 and is masked.
    ///
    /// # Shapes
    /// - `weights`: `[B, N, N]` → `[B, N, k]`
    pub fn strongest(weights: Tensor<3>, k: usize) -> Option<Self> {
        let [b, n, _] = weights.dims();
        if k == 0 || n < 2 {
            return None;
        }
        let weights = weights.detach();
        // Fewer columns than k: zero columns (no edge) make up the difference.
        let weights = if n < k {
            let zeros = Tensor::<3>::zeros([b, n, k - n], &weights.device());
            Tensor::cat(vec![weights, zeros], 2)
        } else {
            weights
        };
        let (weight, index) = weights.topk_with_indices(k, 2); // descending
        let (weight, index) = (weight.flip([2]), index.flip([2]));
        let missing = weight.clone().lower_equal_elem(0.0);
        let index = index.mask_fill(missing.clone(), 0);
        let valid = missing.bool_not().float();
        assert_shape!(valid, [b, n, k]);
        Some(Self {
            index,
            weight,
            valid,
        })
    }

    /// `x` of each neighbour: `[B, N, F]` → `[B, N, k, F]`.
    pub fn gather(&self, x: Tensor<3>) -> Tensor<4> {
        let [b, n, f] = x.dims();
        let [_, _, k] = self.index.dims();
        let index = self
            .index
            .clone()
            .reshape([b, n * k, 1])
            .expand([b, n * k, f]);
        x.gather(1, index).reshape([b, n, k, f])
    }
}

impl NeighbourhoodEncoder {
    /// The geometric features g_ij `[B, N, k, F]` of every agent's neighbours, in the agent's
    /// heading frame; the inverse-TTC feature is `graph`'s term of Eq. 3.
    ///
    /// # Shapes
    /// - `positions`, `velocities`: `[B, N, T, 2]` (model units, per second)
    /// - output: `[B, N, k, F]`
    pub fn geometry(
        &self,
        graph: &InteractionGraph,
        positions: Tensor<4>,
        velocities: Tensor<4>,
        frames: &AgentFrames,
        nb: &Neighbours,
    ) -> Tensor<4> {
        let [b, n, t, _] = positions.dims();
        let [_, _, k] = nb.index.dims();
        let step = |x: &Tensor<4>, s: usize| x.clone().narrow(2, s, 1).reshape([b, n, 2]);
        let relative = |x: Tensor<3>| nb.gather(x.clone()) - x.reshape([b, n, 1, 2]); // [b,n,k,2]
        let scale = 1.0 / self.position_scale;
        let dp = relative(step(&positions, t - 1));
        let dp_first = relative(step(&positions, 0));
        let v_last = step(&velocities, t - 1);
        let dv = relative(v_last.clone());
        let v_j = nb.gather(v_last);

        let dist2 = dp.clone().powi_scalar(2).sum_dim(3); // [b, n, k, 1]
        let dist = dist2.sqrt();
        let dv2 = dv.clone().powi_scalar(2).sum_dim(3);
        let closing_rate = (dp.clone() * dv.clone()).sum_dim(3); // Δp·Δv
        let inv_ttc = graph.ttc_weight(dist.clone(), dv2.clone().sqrt(), closing_rate.clone())
            / graph.ttc_cap;
        // Closest approach at constant velocities within [0, τ_max].
        let tau = (closing_rate.neg() / dv2.clamp_min(1e-6)).clamp(0.0, self.approach_horizon);
        let approach = (dp.clone() + dv.clone() * tau)
            .powi_scalar(2)
            .sum_dim(3)
            .sqrt();

        let g = Tensor::cat(
            vec![
                frames.rotate_in(dp) * scale,
                frames.rotate_in(dp_first) * scale,
                frames.rotate_in(dv),
                frames.rotate_in(v_j),
                dist * scale,
                nb.weight.clone().reshape([b, n, k, 1]),
                inv_ttc,
                approach * scale,
            ],
            3,
        );
        assert_shape!(g, [b, n, k, GEOMETRY_FEATURES]);
        g.detach()
    }

    /// The social context of every agent; zeros where an agent has no neighbour (and where
    /// the scene has one agent). `graph` built `weights`.
    ///
    /// # Shapes
    /// - `z_last`: `[B, N, d]` node features at the last observed step
    /// - `positions`, `velocities`: `[B, N, T, 2]`
    /// - `weights`: `[B, N, N]` the pruned graph of the last step
    /// - output: `[B, N, d]`
    pub fn forward(
        &self,
        graph: &InteractionGraph,
        z_last: Tensor<3>,
        positions: Tensor<4>,
        velocities: Tensor<4>,
        frames: &AgentFrames,
        weights: Tensor<3>,
    ) -> Tensor<3> {
        let [b, n, d] = z_last.dims();
        let Some(nb) = Neighbours::strongest(weights, self.neighbours) else {
            return z_last.zeros_like();
        };
        let [_, _, k] = nb.index.dims();
        let g = self.geometry(graph, positions, velocities, frames, &nb);
        let valid = nb.valid.clone().reshape([b, n, k, 1]);
        let tokens = self
            .token
            .forward(Tensor::cat(vec![g, nb.gather(z_last)], 3))
            * valid.clone();
        let context = match (&self.scan, &self.pool) {
            (Some(scan), _) => scan
                .forward(tokens.reshape([b * n, k, d]))
                .narrow(1, k - 1, 1)
                .reshape([b, n, d]),
            (None, Some(pool)) => {
                let count = valid.clone().sum_dim(2).clamp_min(1.0); // [b, n, 1, 1]
                let mean = tokens.clone().sum_dim(2) / count;
                let max = tokens
                    .mask_fill(valid.clone().equal_elem(0.0).expand([b, n, k, d]), -1e4)
                    .max_dim(2);
                pool.forward(Tensor::cat(vec![mean, max], 3).reshape([b, n, 2 * d]))
            }
            (None, None) => unreachable!("a neighbourhood encoder has a mixer"),
        };
        let has_neighbour = valid.max_dim(2).reshape([b, n, 1]);
        let context = context * has_neighbour;
        assert_shape!(context, [b, n, d]);
        context
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mamba::scan::tests::device;
    use burn::tensor::Distribution;

    fn graph() -> InteractionGraph {
        crate::graph::InteractionGraphConfig::new().init()
    }

    fn tensor<const D: usize>(values: Vec<f32>, shape: [usize; D]) -> Tensor<D> {
        Tensor::from_data(TensorData::new(values, shape), &device())
    }

    #[test]
    fn the_strongest_edges_come_last_and_missing_edges_are_filler() {
        // Agent 0's row: edges to 2 (0.5) and 3 (2.0), none to 1; agent 1 has no edge at all.
        let w = tensor(
            vec![
                0.0, 0.0, 0.5, 2.0, //
                0.0, 0.0, 0.0, 0.0, //
                0.3, 0.0, 0.0, 0.1, //
                1.0, 0.0, 0.2, 0.0,
            ],
            [1, 4, 4],
        );
        let nb = Neighbours::strongest(w.clone(), 2).unwrap();
        let index: Vec<i64> = nb.index.into_data().convert::<i64>().try_to_vec().unwrap();
        let valid: Vec<f32> = nb.valid.into_data().try_to_vec().unwrap();
        assert_eq!(&index[0..2], &[2, 3]);
        assert_eq!(&valid[0..2], &[1.0, 1.0]);
        assert_eq!(&valid[2..4], &[0.0, 0.0]);
        assert_eq!(&index[4..6], &[3, 0]);
        assert!(Neighbours::strongest(tensor(vec![0.0], [1, 1, 1]), 8).is_none());
        // More slots than agents: k slots all the same, filler first and pointing at agent 0.
        let nb = Neighbours::strongest(w, 6).unwrap();
        assert_eq!(nb.index.dims(), [1, 4, 6]);
        let index: Vec<i64> = nb.index.into_data().convert::<i64>().try_to_vec().unwrap();
        let valid: Vec<f32> = nb.valid.into_data().try_to_vec().unwrap();
        assert_eq!(&valid[0..6], &[0.0, 0.0, 0.0, 0.0, 1.0, 1.0]);
        assert_eq!(&index[0..6], &[0, 0, 0, 0, 2, 3]);
    }

    #[test]
    fn geometry_is_in_the_agents_heading_frame() {
        // Agent 0 walks +y at 1 m/s; agent 1 stands 2 m to its left (−x in the world), still.
        let device = device();
        let p = tensor(
            vec![0.0, -1.0, 0.0, 0.0, -2.0, 0.0, -2.0, 0.0],
            [1, 2, 2, 2],
        );
        let v = tensor(vec![0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0], [1, 2, 2, 2]);
        let frames = AgentFrames::new(p.clone(), 0.01);
        let enc = NeighbourhoodEncoderConfig::new().init(
            &MambaConfig::new(8).with_d_state(4),
            1.0,
            &device,
        );
        let w = tensor(vec![0.0, 1.0, 1.0, 0.0], [1, 2, 2]);
        let nb = Neighbours::strongest(w, 1).unwrap();
        let g: Vec<f32> = enc
            .geometry(&graph(), p, v, &frames, &nb)
            .into_data()
            .try_to_vec()
            .unwrap();
        // Agent 0's frame has x along +y: the neighbour at world (−2, 0) is at local (0, 2).
        assert!(
            (g[0] - 0.0).abs() < 1e-6 && (g[1] - 2.0).abs() < 1e-6,
            "{g:?}"
        );
        // Relative velocity −1 along its heading; distance 2; not approaching (Δp·Δv = 0).
        assert!((g[4] + 1.0).abs() < 1e-6 && g[5].abs() < 1e-6, "{g:?}");
        assert!((g[8] - 2.0).abs() < 1e-6 && g[10] == 0.0, "{g:?}");
        // Closest approach stays 2 m (the pair passes side by side).
        assert!((g[11] - 2.0).abs() < 1e-5, "{g:?}");
    }

    #[test]
    fn context_depends_on_the_neighbours_only() {
        let device = device();
        for mixer in [NeighbourMixer::Scan, NeighbourMixer::Pool] {
            device.seed(91);
            let enc = NeighbourhoodEncoderConfig::new().with_mixer(mixer).init(
                &MambaConfig::new(8).with_d_state(4),
                4.0,
                &device,
            );
            let p = Tensor::<4>::random([1, 4, 3, 2], Distribution::Uniform(-3.0, 3.0), &device);
            let v = Tensor::<4>::random([1, 4, 3, 2], Distribution::Uniform(-1.0, 1.0), &device);
            let z = Tensor::<3>::random([1, 4, 8], Distribution::Normal(0.0, 1.0), &device);
            // Agent 0 reads 1 and 2; agent 3 is isolated.
            let w = tensor(
                vec![
                    0.0, 1.0, 0.5, 0.0, //
                    1.0, 0.0, 0.0, 0.0, //
                    0.5, 0.0, 0.0, 0.0, //
                    0.0, 0.0, 0.0, 0.0,
                ],
                [1, 4, 4],
            );
            let frames = AgentFrames::new(p.clone(), 0.01);
            let c = enc.forward(
                &graph(),
                z.clone(),
                p.clone(),
                v.clone(),
                &frames,
                w.clone(),
            );
            assert_eq!(c.dims(), [1, 4, 8]);
            let row = |x: &Tensor<3>, i: usize| x.clone().narrow(1, i, 1);
            assert_eq!(row(&c, 3).abs().max().into_scalar::<f32>(), 0.0);
            // Moving agent 2's features changes agent 0 and not agent 1.
            let z2 = z
                .clone()
                .slice_assign([0..1, 2..3, 0..8], Tensor::ones([1, 1, 8], &device));
            let c2 = enc.forward(&graph(), z2, p, v, &frames, w);
            let moved = |i: usize| (row(&c, i) - row(&c2, i)).abs().max().into_scalar::<f32>();
            assert!(moved(0) > 1e-5, "{mixer:?}");
            assert_eq!(moved(1), 0.0, "{mixer:?}");
        }
    }
}
