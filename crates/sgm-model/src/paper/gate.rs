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
    fn fused_is_a_convex_combination() {
        let device = device();
        device.seed(41);
        let gate = SocialGateConfig::new(4).init(&device);
        let branch = |v: f32| Tensor::<4>::full([2, 3, 5, 4], v, &device);
        let (fused, w) = gate.forward(TripletOutput {
            temporal: branch(1.0),
            egocentric: branch(1.0),
            goalcentric: branch(1.0),
        });
        // Equal branches: the fusion returns them whatever the weights.
        fused.into_data().assert_approx_eq::<f32>(
            &branch(1.0).into_data(),
            burn::tensor::Tolerance::absolute(1e-6),
        );
        let sums: Vec<f32> = w.sum_dim(2).into_data().try_to_vec::<f32>().unwrap();
        assert!(sums.iter().all(|s| (s - 1.0).abs() < 1e-6));
    }
}
