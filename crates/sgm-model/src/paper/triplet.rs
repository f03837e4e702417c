//! Graph-aware social triplet factorization (paper Sec. III-E, Alg. 1; design §6).
//!
//! ```text
//! temporal:    Z^T = CycleMamba^(L)(Z⁽¹⁾ as [B·N, T, d])
//! egocentric:  z_ego  = MLP(Z_e[last])                        [B, d]
//!              Z^E_j  = CycleMamba^(L)([w_ej·z_ego ; Z_j])[1..]   length T + 1 → T
//! goalcentric: z_goal = f_goal(flatten(Z_e[last g steps]))    [B, d]  (g = 3)
//!              Z^G_j  = CycleMamba^(L)([w_ej·z_goal ; Z_j])[1..]
//! ```
//!
//! With `edge_token = Feature` (the default, design §13) the token is
//! `w_ej·z + φ(log(1 + w_ej))`, φ a learned affine map 1 → d: the first layer's RMSNorm removes
//! any positive scale of `w_ej·z`, so with the paper's `w_ej·z` (`Scaled`) only whether w_ej is
//! zero reaches the scan; the added term carries the weight itself.
//!
//! e is the ego agent, w_ej its last-step edge weight to j with w_ee := 1 (design §2). With
//! fewer than g observed steps the ego's first step is repeated in front. Each branch runs per
//! agent, so the agent order does not matter here.
//!
//! Dimension legend: B scenes, N agents, T observed steps, d model, g goal steps.

use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;

use crate::mamba::{CycleMamba, CycleMambaConfig, MambaConfig};
use crate::mlp::{Mlp, MlpConfig};

/// How the edge weight w_ej enters the ego and goal tokens of agent j's sequence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EdgeToken {
    /// The paper's `w_ej·z` (the scale is lost in the scan's RMSNorm for w_ej > 0).
    Scaled,
    /// `w_ej·z + φ(log(1 + w_ej))` with a learned φ: the weight survives the norm.
    Feature,
}

crate::config_enum!(EdgeToken { Scaled => "scaled", Feature => "feature" });

/// Configuration of the [`SocialTriplet`], the `[model.triplet]` table of a config. Its Cycle
/// Mamba layers use the model's mixer ([`init`](Self::init) takes it).
#[derive(Config, Debug)]
pub struct SocialTripletConfig {
    /// The triplet on (the module ablation's `triplet` switch; off: the fused features are the
    /// projected features, and there is no social gate).
    #[config(default = true)]
    pub enabled: bool,
    /// Cycle Mamba layers per branch (paper: 2).
    #[config(default = 2)]
    pub layers: usize,
    /// Ego steps the goal token reads (paper: k = 3).
    #[config(default = 3)]
    pub goal_steps: usize,
    /// How w_ej enters the tokens.
    #[config(default = "EdgeToken::Feature")]
    pub edge_token: EdgeToken,
}

/// The three branches.
#[derive(Module, Debug)]
pub struct SocialTriplet {
    /// Temporal branch.
    pub temporal: CycleMamba,
    /// Egocentric branch.
    pub egocentric: CycleMamba,
    /// Goalcentric branch.
    pub goalcentric: CycleMamba,
    /// Ego token MLP d → d.
    pub ego_token: Mlp,
    /// Goal token f_goal: g·d → d.
    pub goal_token: Mlp,
    /// φ: log(1 + w) → d, added to the tokens (`EdgeToken::Feature`).
    pub edge: Option<Linear>,
    /// g.
    pub goal_steps: usize,
}

/// The three branch outputs, each `[B, N, T, d]`.
#[derive(Debug, Clone)]
pub struct TripletOutput {
    /// Z^T.
    pub temporal: Tensor<4>,
    /// Z^E.
    pub egocentric: Tensor<4>,
    /// Z^G.
    pub goalcentric: Tensor<4>,
}

impl SocialTripletConfig {
    /// Builds the triplet, every Cycle Mamba layer with the mixer `mamba` (its `d_model` is
    /// the model width d).
    pub fn init(&self, mamba: &MambaConfig, device: &Device) -> SocialTriplet {
        let d = mamba.d_model;
        let branch = || {
            CycleMambaConfig::new(mamba.clone())
                .with_layers(self.layers)
                .init(device)
        };
        SocialTriplet {
            temporal: branch(),
            egocentric: branch(),
            goalcentric: branch(),
            ego_token: MlpConfig::new(d, d, d).init(device),
            goal_token: MlpConfig::new(self.goal_steps * d, d, d).init(device),
            edge: (self.edge_token == EdgeToken::Feature)
                .then(|| LinearConfig::new(1, d).init(device)),
            goal_steps: self.goal_steps,
        }
    }
}

impl SocialTriplet {
    /// # Shapes
    /// - `z`: `[B, N, T, d]`
    /// - `ego`: `[B]` ego index per scene
    /// - `ego_weights`: `[B, N]` w_ej (1 at the ego, 0 for padded agents)
    /// - output: three `[B, N, T, d]`
    pub fn forward(
        &self,
        z: Tensor<4>,
        ego: Tensor<1, Int>,
        ego_weights: Tensor<2>,
    ) -> TripletOutput {
        let [b, n, t, d] = z.dims();
        assert_shape!(ego_weights, [b, n]);
        let flat = |x: Tensor<4>| {
            let l = x.dims()[2];
            x.reshape([b * n, l, d])
        };
        let temporal = self.temporal.forward(flat(z.clone())).reshape([b, n, t, d]);

        // The ego's sequence [B, T, d].
        let index = ego.reshape([b, 1, 1, 1]).expand([b, 1, t, d]);
        let z_e = z.clone().gather(1, index).reshape([b, t, d]);
        let z_ego = self
            .ego_token
            .forward(z_e.clone().narrow(1, t - 1, 1).reshape([b, d]));
        let g = self.goal_steps;
        let recent = if t >= g {
            z_e.narrow(1, t - g, g)
        } else {
            let first = z_e.clone().narrow(1, 0, 1).repeat_dim(1, g - t);
            Tensor::cat(vec![first, z_e], 1)
        };
        let z_goal = self.goal_token.forward(recent.reshape([b, g * d]));

        let w = ego_weights.reshape([b, n, 1, 1]);
        // φ(log(1 + w)) for real agents; padded agents (w = 0 and masked later) get it too,
        // which their rows never pass on: each agent's branch runs on its own sequence.
        let edge = self.edge.as_ref().map(|phi| phi.forward(w.clone().log1p())); // [b, n, 1, d]
        let with_token = |token: Tensor<2>, branch: &CycleMamba| {
            let mut token = token.reshape([b, 1, 1, d]) * w.clone(); // [b, n, 1, d]
            if let Some(e) = &edge {
                token = token + e.clone();
            }
            let seq = Tensor::cat(vec![token, z.clone()], 2); // [b, n, t+1, d]
            branch
                .forward(flat(seq))
                .narrow(1, 1, t)
                .reshape([b, n, t, d])
        };
        TripletOutput {
            egocentric: with_token(z_ego, &self.egocentric),
            goalcentric: with_token(z_goal, &self.goalcentric),
            temporal,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mamba::scan::tests::device;
    use burn::tensor::Distribution;

    #[test]
    fn shapes_and_ego_token_reaches_every_agent() {
        let device = device();
        device.seed(31);
        let triplet = SocialTripletConfig::new()
            .with_layers(1)
            .with_edge_token(EdgeToken::Scaled)
            .init(&MambaConfig::new(8).with_d_state(4), &device);
        let z = Tensor::<4>::random([1, 3, 2, 8], Distribution::Normal(0.0, 1.0), &device);
        let ego = Tensor::<1, Int>::from_data(TensorData::new(vec![0i64], [1]), &device);
        let w = Tensor::<2>::from_data(TensorData::new(vec![1.0f32, 0.5, 0.0], [1, 3]), &device);
        let out = triplet.forward(z.clone(), ego.clone(), w);
        assert_eq!(out.temporal.dims(), [1, 3, 2, 8]);
        assert_eq!(out.goalcentric.dims(), [1, 3, 2, 8]); // T = 2 < g = 3 pads
        // Perturb the ego's features: agent 1 (w = 0.5) changes in the ego branch, agent 2
        // (w = 0) does not, and the temporal branch of agent 1 does not either.
        let z2 = z.clone().slice_assign(
            [0..1, 0..1, 0..2, 0..8],
            Tensor::ones([1, 1, 2, 8], &device),
        );
        let w = Tensor::<2>::from_data(TensorData::new(vec![1.0f32, 0.5, 0.0], [1, 3]), &device);
        let out2 = triplet.forward(z2, ego, w);
        let delta = |a: &Tensor<4>, b: &Tensor<4>, j: usize| {
            (a.clone().narrow(1, j, 1) - b.clone().narrow(1, j, 1))
                .abs()
                .max()
                .into_scalar::<f32>()
        };
        assert!(delta(&out.egocentric, &out2.egocentric, 1) > 1e-5);
        assert_eq!(delta(&out.egocentric, &out2.egocentric, 2), 0.0);
        assert_eq!(delta(&out.temporal, &out2.temporal, 1), 0.0);
    }

    #[test]
    fn the_edge_weight_itself_reaches_the_scan_with_the_feature_token() {
        let device = device();
        device.seed(32);
        let z = Tensor::<4>::random([1, 3, 4, 8], Distribution::Normal(0.0, 1.0), &device);
        let ego = Tensor::<1, Int>::from_data(TensorData::new(vec![0i64], [1]), &device);
        let weights =
            |w: f32| Tensor::<2>::from_data(TensorData::new(vec![1.0f32, w, 0.3], [1, 3]), &device);
        let change = |kind: EdgeToken| {
            let triplet = SocialTripletConfig::new()
                .with_layers(1)
                .with_edge_token(kind)
                .init(&MambaConfig::new(8).with_d_state(4), &device);
            let a = triplet.forward(z.clone(), ego.clone(), weights(0.5));
            let b = triplet.forward(z.clone(), ego.clone(), weights(2.0));
            let diff = |x: Tensor<4>, y: Tensor<4>| {
                (x.narrow(1, 1, 1) - y.narrow(1, 1, 1))
                    .abs()
                    .max()
                    .into_scalar::<f32>()
            };
            (
                diff(a.egocentric, b.egocentric),
                diff(a.goalcentric, b.goalcentric),
            )
        };
        // The paper's w·z: scaling w (0.5 → 2) is undone by the first RMSNorm.
        let (e, g) = change(EdgeToken::Scaled);
        assert!(e < 1e-4 && g < 1e-4, "{e} {g}");
        let (e, g) = change(EdgeToken::Feature);
        assert!(e > 1e-3 && g > 1e-3, "{e} {g}");
    }
}
