//! The multi-layer perceptron every SGM component uses (embedding, ego/goal tokens, gate,
//! community assignment and fusion, decoder heads).
//!
//! `Linear → ReLU → … → Linear`: `layers` linear maps, ReLU between them, none after the last,
//! so the output is unconstrained (logits, residual updates, deltas). The paper says "MLP"
//! without depth or activation; two layers with ReLU is our reading, three for the input
//! embedding where the paper says so (Sec. III-C).
//!
//! Dimension legend: `..` any leading axes, `d_in`, `d_hidden`, `d_out` feature sizes.

use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::relu;

/// Configuration of an [`Mlp`].
#[derive(Config, Debug)]
pub struct MlpConfig {
    /// Input features.
    pub d_input: usize,
    /// Hidden features of every inner layer.
    pub d_hidden: usize,
    /// Output features.
    pub d_output: usize,
    /// Number of linear layers (≥ 1).
    #[config(default = 2)]
    pub layers: usize,
}

/// `layers` linear maps with ReLU between them.
#[derive(Module, Debug)]
pub struct Mlp {
    /// The linear maps, first to last.
    pub linears: Vec<Linear>,
}

impl MlpConfig {
    /// Builds the MLP with PyTorch's default (Kaiming-uniform) initialisation.
    pub fn init(&self, device: &Device) -> Mlp {
        let layers = self.layers.max(1);
        let linears = (0..layers)
            .map(|l| {
                let d_in = if l == 0 { self.d_input } else { self.d_hidden };
                let d_out = if l + 1 == layers {
                    self.d_output
                } else {
                    self.d_hidden
                };
                LinearConfig::new(d_in, d_out).init(device)
            })
            .collect();
        Mlp { linears }
    }
}

impl Mlp {
    /// # Shapes
    /// - `x`: `[.., d_in]`
    /// - output: `[.., d_out]`
    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        let last = self.linears.len() - 1;
        let mut x = x;
        for (l, linear) in self.linears.iter().enumerate() {
            x = linear.forward(x);
            if l < last {
                x = relu(x);
            }
        }
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes_and_depth() {
        #[allow(deprecated)]
        let device = Device::ndarray();
        let mlp = MlpConfig::new(4, 8, 3).with_layers(3).init(&device);
        assert_eq!(mlp.linears.len(), 3);
        let y = mlp.forward(Tensor::<3>::ones([2, 5, 4], &device));
        assert_eq!(y.dims(), [2, 5, 3]);
        // 4·8+8 + 8·8+8 + 8·3+3
        assert_eq!(mlp.num_params(), 40 + 72 + 27);
    }
}
