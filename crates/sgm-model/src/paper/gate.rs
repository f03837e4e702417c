//! Social gate (paper Sec. III-G-1, Eqs. 14-15).
//!
//! ```text
//! w = softmax(MLP([Z^T_last ; Z^E_last ; Z^G_last]))   [B, N, 3]  per agent
//! Z^fused = w_T·Z^T + w_E·Z^E + w_G·Z^G                [B, N, T, d]  same w at every step
//! ```
//!
//! Dimension legend: B scenes, N agents, T observed steps, d model.

use burn::prelude::*;
use burn::tensor::activation::softmax;

use crate::mlp::{Mlp, MlpConfig};
use crate::triplet::TripletOutput;

/// Configuration of the [`SocialGate`].
#[derive(Config, Debug)]
pub struct SocialGateConfig {
    /// Model width d.
    pub d_model: usize,
}

/// Dynamic fusion of the three triplet branches.
#[derive(Module, Debug)]
pub struct SocialGate {
    /// 3d → d → 3.
    pub mlp: Mlp,
}

impl SocialGateConfig {
    /// Builds the gate.
    pub fn init(&self, device: &Device) -> SocialGate {
        SocialGate {
            mlp: MlpConfig::new(3 * self.d_model, self.d_model, 3).init(device),
        }
    }
}

impl SocialGate {
    /// # Shapes
    /// - branches: three `[B, N, T, d]`
    /// - output: fused `[B, N, T, d]` and the weights `[B, N, 3]` (T, E, G)
    pub fn forward(&self, branches: TripletOutput) -> (Tensor<4>, Tensor<3>) {
        let [b, n, t, d] = branches.temporal.dims();
        let last = |x: &Tensor<4>| x.clone().narrow(2, t - 1, 1).reshape([b, n, d]);
        let cat = Tensor::cat(
            vec![
                last(&branches.temporal),
                last(&branches.egocentric),
                last(&branches.goalcentric),
            ],
            2,
        );
        let w = softmax(self.mlp.forward(cat), 2); // [b, n, 3]
        let weight = |k: usize| w.clone().narrow(2, k, 1).reshape([b, n, 1, 1]);
        let fused = branches.temporal * weight(0)
            + branches.egocentric * weight(1)
            + branches.goalcentric * weight(2);
        (fused, w)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mamba::scan::tests::device;

    #[test]
    fn fused_is_the_convex_combination_the_weights_of_the_last_step_give() {
        let device = device();
        device.seed(41);
        let gate = SocialGateConfig::new(4).init(&device);
        let (b, n, t, d) = (2, 3, 5, 4);
        let branch = || {
            Tensor::<4>::random(
                [b, n, t, d],
                burn::tensor::Distribution::Normal(0.0, 1.0),
                &device,
            )
        };
        let (temporal, egocentric, goalcentric) = (branch(), branch(), branch());
        let host = |x: &Tensor<4>| x.clone().into_data().try_to_vec::<f32>().unwrap();
        let parts = [host(&temporal), host(&egocentric), host(&goalcentric)];
        let out = |temporal: Tensor<4>| {
            let (fused, w) = gate.forward(TripletOutput {
                temporal,
                egocentric: egocentric.clone(),
                goalcentric: goalcentric.clone(),
            });
            (host(&fused), w.into_data().try_to_vec::<f32>().unwrap())
        };
        let (fused, w) = out(temporal.clone());
        // Each agent's three weights are a distribution, and not the same for every agent (the
        // branches differ, so a gate that ignored them would fail here).
        for agent in w.chunks(3) {
            assert!((agent.iter().sum::<f32>() - 1.0).abs() < 1e-6, "{agent:?}");
            assert!(agent.iter().all(|&v| v > 0.0), "{agent:?}");
        }
        assert!(w.chunks(3).any(|a| (a[0] - w[0]).abs() > 1e-4), "{w:?}");
        // Fused = w_T·Z^T + w_E·Z^E + w_G·Z^G with the agent's weights, at every step.
        for (at, &f) in fused.iter().enumerate() {
            let agent = at / (t * d);
            let want: f32 = (0..3).map(|k| w[agent * 3 + k] * parts[k][at]).sum();
            assert!((f - want).abs() < 1e-5, "element {at}: {f} vs {want}");
        }
        // The weights read the last step only: other steps change the output, not the weights.
        let first = Tensor::<4>::zeros([b, n, 1, d], &device);
        let early = temporal
            .clone()
            .slice_assign([0..b, 0..n, 0..1, 0..d], first.clone());
        let (fused_early, w_early) = out(early);
        assert_eq!(w_early, w);
        assert_ne!(fused_early, fused);
        let late = temporal.slice_assign([0..b, 0..n, t - 1..t, 0..d], first);
        assert_ne!(out(late).1, w);
    }
}
