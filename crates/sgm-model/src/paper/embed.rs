//! Node features (paper Sec. III-C, last paragraph, and Sec. III-D): the 3-layer MLP on
//! `[p̄, v] ∈ R⁴` giving `Z⁽⁰⁾` (d_e), then the input projection d_e → d giving `Z⁽¹⁾`.
//!
//! ```text
//! x_i(t) = [p̄_i(t)/s, v̄_i(t)]                                      paper (d_input 4)
//!        | [p̄_i(t)/s, v̄_i(t), R_i(p_i(t) − p_i^T)/s, R_i v_i(t)]    + own motion (d_input 8)
//! ```
//!
//! p̄, v̄ are in the robot-centric frame (design §1 and §13: origin the ego's last observed
//! position, axes the world's or the ego's heading), s the model's `position_scale` (so that
//! inputs are O(1)), velocities in m/s; R_i is agent i's own heading frame (crate::frame).
//! The projection is applied before node prioritization: the order of agents does not change a
//! per-agent linear map, so this equals the paper's "after sorting".
//!
//! Dimension legend: B scenes, N agents, T observed steps, d_e embedding, d model.

use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;

use crate::mlp::{Mlp, MlpConfig};

/// Configuration of the [`Embedding`].
#[derive(Config, Debug)]
pub struct EmbeddingConfig {
    /// Input features per agent and step: 4 (`[p̄, v]`, the paper) or more.
    #[config(default = 4)]
    pub d_input: usize,
    /// Embedding width d_e.
    pub d_embed: usize,
    /// Model width d.
    pub d_model: usize,
    /// MLP depth (paper: 3).
    #[config(default = 3)]
    pub layers: usize,
}

/// `[p̄, v]` → d_e → d.
#[derive(Module, Debug)]
pub struct Embedding {
    /// The 3-layer MLP d_input → d_e.
    pub mlp: Mlp,
    /// Input projection d_e → d.
    pub proj: Linear,
}

impl EmbeddingConfig {
    /// Builds the embedding.
    pub fn init(&self, device: &Device) -> Embedding {
        Embedding {
            mlp: MlpConfig::new(self.d_input, self.d_embed, self.d_embed)
                .with_layers(self.layers)
                .init(device),
            proj: LinearConfig::new(self.d_embed, self.d_model).init(device),
        }
    }
}

impl Embedding {
    /// # Shapes
    /// - `features`: `[B, N, T, d_input]`
    /// - output: `[B, N, T, d]`
    pub fn forward(&self, features: Tensor<4>) -> Tensor<4> {
        let [b, n, t, _] = features.dims();
        let x = features;
        let z0 = self.mlp.forward(x); // [b, n, t, d_e]
        let z1 = self.proj.forward(z0);
        assert_shape!(z1, [b, n, t, _]);
        z1
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mamba::scan::tests::device;

    #[test]
    fn shapes() {
        let device = device();
        let e = EmbeddingConfig::new(16, 32).init(&device);
        assert_eq!(e.mlp.linears.len(), 3);
        let z = e.forward(Tensor::ones([2, 3, 8, 4], &device));
        assert_eq!(z.dims(), [2, 3, 8, 32]);
        let e = EmbeddingConfig::new(16, 32).with_d_input(8).init(&device);
        assert_eq!(
            e.forward(Tensor::ones([1, 2, 3, 8], &device)).dims(),
            [1, 2, 3, 32]
        );
    }
}
