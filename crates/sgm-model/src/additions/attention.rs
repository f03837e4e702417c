//! Attention baseline for the global interaction (not the paper's method): at every
//! observed step, multi-head self-attention over the agents replaces the global interaction scan
//! (Sec. III-G-2), so that the scan's O(N) and attention's O(N²) in the number of agents are
//! measured in one binary, with everything else equal.
//!
//! ```text
//! Z [B, N, T, d] → [B·T, N, d] → Z + MHA(LN(Z), key padding = padded agents) → [B, N, T, d]
//! ```
//!
//! Unlike the causal scan, every agent attends to every real agent, in any order, so the
//! prioritized ordering is not used. Selected by `global_interaction = "attention"`.
//!
//! Dimension legend: B scenes, N agents, T observed steps, d model, h heads.

use burn::nn::attention::{MhaInput, MultiHeadAttention, MultiHeadAttentionConfig};
use burn::nn::{LayerNorm, LayerNormConfig};
use burn::prelude::*;

/// Configuration of the [`AgentAttention`].
#[derive(Config, Debug)]
pub struct AgentAttentionConfig {
    /// Model width d.
    pub d_model: usize,
    /// Heads h (d must be divisible by h).
    #[config(default = 4)]
    pub heads: usize,
}

/// A pre-norm residual multi-head self-attention over the agents of each step.
#[derive(Module, Debug)]
pub struct AgentAttention {
    /// LayerNorm before attention.
    pub norm: LayerNorm,
    /// The attention (query, key, value, output projections).
    pub attention: MultiHeadAttention,
}

impl AgentAttentionConfig {
    /// Builds the layer.
    pub fn init(&self, device: &Device) -> AgentAttention {
        AgentAttention {
            norm: LayerNormConfig::new(self.d_model).init(device),
            attention: MultiHeadAttentionConfig::new(self.d_model, self.heads)
                .with_dropout(0.0)
                .init(device),
        }
    }
}

impl AgentAttention {
    /// # Shapes
    /// - `z`: `[B, N, T, d]`, `mask`: `[B, N]` (true for real agents)
    /// - output: `[B, N, T, d]`
    pub fn forward(&self, z: Tensor<4>, mask: Tensor<2, Bool>) -> Tensor<4> {
        let [b, n, t, d] = z.dims();
        assert_shape!(mask, [b, n]);
        let seq = z.swap_dims(1, 2).reshape([b * t, n, d]);
        let padded = mask
            .bool_not()
            .reshape([b, 1, n])
            .expand([b, t, n])
            .reshape([b * t, n]);
        let context = self
            .attention
            .forward(MhaInput::self_attn(self.norm.forward(seq.clone())).mask_pad(padded))
            .context;
        (seq + context).reshape([b, t, n, d]).swap_dims(1, 2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mamba::scan::tests::device;
    use burn::tensor::Distribution;

    #[test]
    fn every_real_agent_sees_every_other_and_padded_agents_are_invisible() {
        let device = device();
        device.seed(81);
        let attn = AgentAttentionConfig::new(8).with_heads(2).init(&device);
        let z = Tensor::<4>::random([1, 3, 2, 8], Distribution::Normal(0.0, 1.0), &device);
        let mask =
            Tensor::<2, Bool>::from_data(TensorData::new(vec![true, true, false], [1, 3]), &device);
        let y = attn.forward(z.clone(), mask.clone());
        assert_eq!(y.dims(), [1, 3, 2, 8]);
        let delta = |a: Tensor<4>, b: Tensor<4>, j: usize| {
            (a.narrow(1, j, 1) - b.narrow(1, j, 1))
                .abs()
                .max()
                .into_scalar::<f32>()
        };
        // Changing agent 1 moves agent 0 (no order: both directions); changing the padded agent
        // 2 moves neither real agent.
        let ones = Tensor::ones([1, 1, 2, 8], &device);
        let z1 = z
            .clone()
            .slice_assign([0..1, 1..2, 0..2, 0..8], ones.clone());
        assert!(delta(y.clone(), attn.forward(z1, mask.clone()), 0) > 1e-5);
        let z2 = z.slice_assign([0..1, 2..3, 0..2, 0..8], ones);
        let y2 = attn.forward(z2, mask);
        assert_eq!(delta(y.clone(), y2.clone(), 0), 0.0);
        assert_eq!(delta(y, y2, 1), 0.0);
    }
}
