//! Global interaction scan (paper Sec. III-G-2, Eq. 16).
//!
//! ```text
//! Z^fused [B, N, T, d] → [B, T, N, d] → prioritized (or community-chunked) order
//!   → [B·T, N, d] → MambaLayer along agents → restore order → [B, N, T, d]
//! ```
//!
//! Every step is an independent sequence of agents. Padded agents come last in every order, so
//! the causal scan never lets them reach a real agent.
//!
//! Dimension legend: B scenes, N agents, T observed steps, d model.

use burn::prelude::*;

use crate::mamba::{MambaConfig, MambaLayer};
use crate::prioritize::Ordering;

/// What mixes information across agents at every step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GlobalInteraction {
    /// The paper's global interaction scan: a Mamba layer along the prioritized agents, O(N).
    Scan,
    /// Multi-head self-attention over the agents, O(N²): the baseline of the latency table
    /// (not the paper's method; `crate::attention`, built with the `experiments` feature).
    Attention,
}

crate::config_enum!(GlobalInteraction { Scan => "scan", Attention => "attention" });

/// Configuration of the global interaction, the `[model.global_scan]` table of a config. The
/// scan uses the model's mixer ([`init`](Self::init) takes it).
#[derive(Config, Debug)]
pub struct GlobalInteractionScanConfig {
    /// The global interaction on (the module ablation's `global_scan` switch).
    #[config(default = true)]
    pub enabled: bool,
    /// What mixes the agents when it is on.
    #[config(default = "GlobalInteraction::Scan")]
    pub interaction: GlobalInteraction,
    /// Heads of the attention baseline (`interaction = Attention`; must divide d).
    #[config(default = 4)]
    pub attention_heads: usize,
}

impl GlobalInteractionScanConfig {
    /// Whether the model mixes agents at every step with `g` (on, and `interaction` is `g`).
    pub fn mixes_agents_by(&self, g: GlobalInteraction) -> bool {
        self.enabled && self.interaction == g
    }
}

/// A pre-norm residual Mamba layer run along the agent axis.
#[derive(Module, Debug)]
pub struct GlobalInteractionScan {
    /// The layer.
    pub layer: MambaLayer,
}

impl GlobalInteractionScanConfig {
    /// Builds the scan with the mixer `mamba` (its `d_model` is d).
    pub fn init(&self, mamba: &MambaConfig, device: &Device) -> GlobalInteractionScan {
        GlobalInteractionScan {
            layer: mamba.init_layer(device),
        }
    }
}

impl GlobalInteractionScan {
    /// # Shapes
    /// - `z`: `[B, N, T, d]`, `ordering`: `[B, T, N]`
    /// - output: `[B, N, T, d]`
    pub fn forward(&self, z: Tensor<4>, ordering: &Ordering) -> Tensor<4> {
        let [b, n, t, d] = z.dims();
        let seq = ordering.apply(z.swap_dims(1, 2)).reshape([b * t, n, d]);
        let out = self.layer.forward(seq).reshape([b, t, n, d]);
        ordering.restore(out).swap_dims(1, 2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mamba::scan::tests::device;
    use crate::prioritize::NodePrioritizerConfig;
    use burn::tensor::Distribution;

    #[test]
    fn the_most_central_agent_sees_everyone_and_the_least_sees_only_itself() {
        let device = device();
        device.seed(51);
        let scan =
            GlobalInteractionScanConfig::new().init(&MambaConfig::new(8).with_d_state(4), &device);
        let z = Tensor::<4>::random([1, 3, 1, 8], Distribution::Normal(0.0, 1.0), &device);
        let scores =
            Tensor::<3>::from_data(TensorData::new(vec![2.0f32, 0.0, 1.0], [1, 1, 3]), &device);
        let mask = Tensor::<2, Bool>::from_data(TensorData::new(vec![true; 3], [1, 3]), &device);
        let ordering = NodePrioritizerConfig::new()
            .init()
            .order(scores, mask, None);
        let y = scan.forward(z.clone(), &ordering);
        // Order is [1, 2, 0]. Changing agent 2 moves agent 0 (after it) but not agent 1.
        let z2 = z.clone().slice_assign(
            [0..1, 2..3, 0..1, 0..8],
            Tensor::ones([1, 1, 1, 8], &device),
        );
        let y2 = scan.forward(z2, &ordering);
        let delta = |j: usize| {
            (y.clone().narrow(1, j, 1) - y2.clone().narrow(1, j, 1))
                .abs()
                .max()
                .into_scalar::<f32>()
        };
        assert_eq!(delta(1), 0.0);
        assert!(delta(0) > 1e-5);
    }
}
