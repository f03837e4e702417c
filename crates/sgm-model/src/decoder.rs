//! Multimodal trajectory decoder (paper Sec. III-H-1, Eqs. 17-20; DECISIONS 7-8).
//!
//! ```text
//! f_i = MLP_enc([Z_i^global[last] ; S_i·P])                 [B, N, d]   (S·P only with community)
//! Δ̂_i^(k) = MLP_k(f_i),  k = 1..K   d → d_h → T'·2        K dedicated heads (batched weights)
//! Ŷ_i^(k) = cumsum_t(Δ̂_i^(k)) + p_i^{T_obs}                [B, N, K, T', 2]
//! logits_i = MLP_prob(f_i) (+ S_i·M, M ∈ R^{C×K})           π_i = softmax(logits_i)
//! ```
//!
//! The K heads are stored as stacked weights (`head_w1 [K, d, d_h]`, ...) and applied in one
//! batched matmul: the same K independent MLPs, one kernel. M starts at zero, so the community
//! conditioning begins neutral.
//!
//! Dimension legend: B scenes, N agents, d model, d_h head hidden, K modes, T' predicted steps,
//! C communities.

use burn::module::Param;
use burn::nn::Initializer;
use burn::prelude::*;
use burn::tensor::activation::relu;

use crate::mlp::{Mlp, MlpConfig};

/// Configuration of the [`MultimodalDecoder`].
#[derive(Config, Debug)]
pub struct MultimodalDecoderConfig {
    /// Model width d.
    pub d_model: usize,
    /// Hidden width of each mode head d_h.
    #[config(default = 128)]
    pub d_hidden: usize,
    /// Modes K.
    #[config(default = 20)]
    pub modes: usize,
    /// Predicted steps T'.
    #[config(default = 12)]
    pub t_pred: usize,
    /// Community slots C; `None` disables the conditioning (community module off).
    #[config(default = "Some(8)")]
    pub communities: Option<usize>,
}

/// K trajectory heads and the mode classifier.
#[derive(Module, Debug)]
pub struct MultimodalDecoder {
    /// MLP_enc: d (+ d) → d → d.
    pub encoder: Mlp,
    /// First layer of every head `[K, d, d_h]`.
    pub head_w1: Param<Tensor<3>>,
    /// Its bias `[K, 1, d_h]`.
    pub head_b1: Param<Tensor<3>>,
    /// Second layer `[K, d_h, T'·2]`.
    pub head_w2: Param<Tensor<3>>,
    /// Its bias `[K, 1, T'·2]`.
    pub head_b2: Param<Tensor<3>>,
    /// MLP_prob: d → d → K.
    pub prob: Mlp,
    /// Community mode preferences M `[C, K]`.
    pub mode_bias: Option<Param<Tensor<2>>>,
    /// T'.
    pub t_pred: usize,
}

/// Decoder outputs, positions in the model's (ego-centred) frame.
#[derive(Debug, Clone)]
pub struct DecoderOutput {
    /// `[B, N, K, T', 2]`.
    pub trajectories: Tensor<5>,
    /// Mode logits `[B, N, K]`.
    pub logits: Tensor<3>,
}

fn linear_init(fan_in: usize) -> Initializer {
    let bound = 1.0 / (fan_in as f64).sqrt();
    Initializer::Uniform {
        min: -bound,
        max: bound,
    }
}

impl MultimodalDecoderConfig {
    /// Builds the decoder.
    pub fn init(&self, device: &Device) -> MultimodalDecoder {
        let (d, h, k, out) = (self.d_model, self.d_hidden, self.modes, self.t_pred * 2);
        let d_enc = if self.communities.is_some() { 2 * d } else { d };
        MultimodalDecoder {
            encoder: MlpConfig::new(d_enc, d, d).init(device),
            head_w1: linear_init(d).init([k, d, h], device),
            head_b1: linear_init(d).init([k, 1, h], device),
            head_w2: linear_init(h).init([k, h, out], device),
            head_b2: linear_init(h).init([k, 1, out], device),
            prob: MlpConfig::new(d, d, k).init(device),
            mode_bias: self
                .communities
                .map(|c| Initializer::Zeros.init([c, k], device)),
            t_pred: self.t_pred,
        }
    }
}

impl MultimodalDecoder {
    /// Modes K.
    pub fn modes(&self) -> usize {
        self.head_w1.dims()[0]
    }

    /// # Shapes
    /// - `z_last`: `[B, N, d]` global features at the last observed step
    /// - `last_position`: `[B, N, 2]` p^{T_obs} in the model frame
    /// - `community`: `(S [B, N, C], S·P [B, N, d])` when the community module is on
    /// - output: trajectories `[B, N, K, T', 2]`, logits `[B, N, K]`
    pub fn forward(
        &self,
        z_last: Tensor<3>,
        last_position: Tensor<3>,
        community: Option<(Tensor<3>, Tensor<3>)>,
    ) -> DecoderOutput {
        let [b, n, d] = z_last.dims();
        let (k, tp) = (self.modes(), self.t_pred);
        let enc_in = match &community {
            Some((_, c_proto)) => Tensor::cat(vec![z_last, c_proto.clone()], 2),
            None => z_last,
        };
        let f = self.encoder.forward(enc_in); // [b, n, d]

        let f_k = f.clone().reshape([1, b * n, d]).expand([k, b * n, d]);
        let hidden = relu(f_k.matmul(self.head_w1.val()) + self.head_b1.val()); // [k, bn, h]
        let deltas = hidden.matmul(self.head_w2.val()) + self.head_b2.val(); // [k, bn, T'·2]
        let deltas = deltas.reshape([k, b, n, tp, 2]).permute([1, 2, 0, 3, 4]);
        let trajectories = deltas.cumsum(3) + last_position.reshape([b, n, 1, 1, 2]);
        assert_shape!(trajectories, [b, n, k, tp, 2]);

        let mut logits = self.prob.forward(f); // [b, n, k]
        if let (Some(m), Some((s, _))) = (&self.mode_bias, community) {
            let c = m.dims()[0];
            logits = logits + s.matmul(m.val().reshape([1, c, k]).expand([b, c, k]));
        }
        DecoderOutput {
            trajectories,
            logits,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mamba::scan::tests::device;
    use burn::tensor::{Distribution, Tolerance};

    #[test]
    fn heads_are_independent_mlps_anchored_at_the_last_position() {
        let device = device();
        device.seed(61);
        let dec = MultimodalDecoderConfig::new(6)
            .with_d_hidden(5)
            .with_modes(3)
            .with_t_pred(4)
            .with_communities(None)
            .init(&device);
        let z = Tensor::<3>::random([2, 2, 6], Distribution::Normal(0.0, 1.0), &device);
        let last = Tensor::<3>::random([2, 2, 2], Distribution::Normal(0.0, 1.0), &device);
        let out = dec.forward(z.clone(), last.clone(), None);
        assert_eq!(out.trajectories.dims(), [2, 2, 3, 4, 2]);
        assert_eq!(out.logits.dims(), [2, 2, 3]);
        // Mode 1 by hand: cumsum(W2ᵀ relu(W1ᵀ f + b1) + b2) + p.
        let f = dec.encoder.forward(z).reshape([4, 6]);
        let w1 = dec.head_w1.val().narrow(0, 1, 1).reshape([6, 5]);
        let b1 = dec.head_b1.val().narrow(0, 1, 1).reshape([1, 5]);
        let w2 = dec.head_w2.val().narrow(0, 1, 1).reshape([5, 8]);
        let b2 = dec.head_b2.val().narrow(0, 1, 1).reshape([1, 8]);
        let deltas = (relu(f.matmul(w1) + b1).matmul(w2) + b2).reshape([4, 4, 2]);
        let want = deltas.cumsum(1) + last.reshape([4, 1, 2]);
        let got = out.trajectories.narrow(2, 1, 1).reshape([4, 4, 2]);
        got.into_data()
            .assert_approx_eq::<f32>(&want.into_data(), Tolerance::rel_abs(1e-5, 1e-6));
    }

    #[test]
    fn community_members_share_mode_preferences() {
        let device = device();
        device.seed(62);
        let mut dec = MultimodalDecoderConfig::new(4)
            .with_d_hidden(4)
            .with_modes(2)
            .with_t_pred(1)
            .with_communities(Some(2))
            .init(&device);
        let m = Tensor::<2>::from_data(
            TensorData::new(vec![5.0f32, 0.0, 0.0, 5.0], [2, 2]),
            &device,
        );
        dec.mode_bias = Some(Param::from_tensor(m));
        let z = Tensor::<3>::zeros([1, 2, 4], &device);
        let s = Tensor::<3>::from_data(
            TensorData::new(vec![1.0f32, 0.0, 0.0, 1.0], [1, 2, 2]),
            &device,
        );
        let out = dec.forward(
            z.clone(),
            Tensor::zeros([1, 2, 2], &device),
            Some((s, Tensor::zeros([1, 2, 4], &device))),
        );
        let base = dec.forward(
            z,
            Tensor::zeros([1, 2, 2], &device),
            Some((
                Tensor::zeros([1, 2, 2], &device),
                Tensor::zeros([1, 2, 4], &device),
            )),
        );
        let shift: Vec<f32> = (out.logits - base.logits)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        assert_eq!(shift, vec![5.0, 0.0, 0.0, 5.0]);
    }
}
