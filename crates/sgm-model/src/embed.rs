//! Node features (paper Sec. III-C, last paragraph, and Sec. III-D): the 3-layer MLP on
//! `[p̄, v] ∈ R⁴` giving `Z⁽⁰⁾` (d_e), then the input projection d_e → d giving `Z⁽¹⁾`.
//!
//! Positions are relative to the ego's last observed position (DECISIONS 1), velocities in m/s.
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
    /// The 3-layer MLP 4 → d_e.
    pub mlp: Mlp,
    /// Input projection d_e → d.
    pub proj: Linear,
}

impl EmbeddingConfig {
    /// Builds the embedding.
    pub fn init(&self, device: &Device) -> Embedding {
        Embedding {
            mlp: MlpConfig::new(4, self.d_embed, self.d_embed)
                .with_layers(self.layers)
                .init(device),
            proj: LinearConfig::new(self.d_embed, self.d_model).init(device),
        }
    }
}

impl Embedding {
    /// # Shapes
    /// - `rel_positions`, `velocities`: `[B, N, T, 2]`
    /// - output: `[B, N, T, d]`
    pub fn forward(&self, rel_positions: Tensor<4>, velocities: Tensor<4>) -> Tensor<4> {
        let [b, n, t, _] = rel_positions.dims();
        let x = Tensor::cat(vec![rel_positions, velocities], 3); // [b, n, t, 4]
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
        let z = e.forward(
            Tensor::zeros([2, 3, 8, 2], &device),
            Tensor::ones([2, 3, 8, 2], &device),
        );
        assert_eq!(z.dims(), [2, 3, 8, 32]);
    }
}
