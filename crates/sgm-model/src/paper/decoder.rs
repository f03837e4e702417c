//! Multimodal trajectory decoder (paper Sec. III-H-1, Eqs. 17-20; design §7-8, §13).
//!
//! ```text
//! m_i = MLP_motion(own motion of i in its frame)            [B, N, d]   (shallow skip, optional)
//! f_i = MLP_enc([Z_i^global[last] ; S_i·P ; c_i ; m_i])     [B, N, d]   (S·P only with community,
//!                                                                      c_i with the neighbourhood)
//! o_i^(k) = MLP_k(f_i),  k = 1..K   d → d_h → T'·2         K dedicated heads (batched weights)
//! prior (default):  Ŷ_i^(k) = CV_i + a_k + o_i^(k)          in agent i's frame (crate::frame),
//!                   a_k fitted anchors (crate::anchors), last head layer zero at init
//! paper:            Ŷ_i^(k) = cumsum_t(o_i^(k)) + p_i^{T_obs}
//! logits_i = MLP_prob(f_i) (+ S_i·M, M ∈ R^{C×K})           π_i = softmax(logits_i)
//! ```
//!
//! With the prior, the heads' last layer and MLP_prob's last layer start at zero and MLP_prob's
//! bias at log w_k (the anchors' cluster shares): at initialisation every mode is exactly
//! CV + a_k with probability w_k, a data-fitted sampled constant-velocity model. The anchors are
//! a frozen parameter (no gradient), so they travel with the checkpoint.
//!
//! The K heads are stored as stacked weights (`head_w1 [K, d, d_h]`, ...) and applied in one
//! batched matmul: the same K independent MLPs, one kernel. M starts at zero, so the community
//! conditioning begins neutral.
//!
//! Dimension legend: B scenes, N agents, d model, d_h head hidden, K modes, T' predicted steps,
//! C communities, d_m motion features.

use burn::module::Param;
use burn::nn::Initializer;
use burn::prelude::*;
use burn::tensor::activation::relu;

use crate::anchors::Anchors;
use crate::mlp::{Mlp, MlpConfig};

/// Configuration of the [`MultimodalDecoder`], the `[model.decoder]` table of a config. What
/// the rest of the model fixes (its width, horizon and inputs) comes to [`init`](Self::init) as
/// [`DecoderInputs`].
#[derive(Config, Debug)]
pub struct MultimodalDecoderConfig {
    /// Hidden width of each mode head d_h.
    #[config(default = 128)]
    pub d_hidden: usize,
    /// Modes K.
    #[config(default = 20)]
    pub modes: usize,
    /// Modes as constant velocity + fitted anchor + learned residual (off: the paper's cumsum
    /// of predicted deltas). The anchors are fitted by the trainer on the training split.
    #[config(default = true)]
    pub motion_prior: bool,
    /// Decode each agent's future in its own heading frame (off: origin at its last position,
    /// the world's axes, which is what the paper's cumsum onto p^T amounts to; the model turns
    /// the frames, [`crate::frame`]).
    #[config(default = true)]
    pub heading: bool,
    /// The anchors are fitted on the training agents whose future stays within this speed
    /// (model units per second, averaged from the last observation to each step) of their
    /// constant-velocity line, leaving tracking glitches out (crate::anchors); 0 fits on every
    /// agent, as design §13 first did. No ETH/UCY or simulated training agent exceeds 3.
    #[config(default = 3.0)]
    pub anchor_max_speed: f64,
}

impl MultimodalDecoderConfig {
    /// The paper's reading (design §8): the cumsum of predicted deltas in the world's axes; the
    /// sizes are kept.
    pub fn paper_reading(self) -> Self {
        self.with_motion_prior(false).with_heading(false)
    }
}

/// What the rest of the model fixes about the decoder: its width, its horizon and the inputs
/// MLP_enc reads beside Z^global.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DecoderInputs {
    /// Model width d.
    pub d_model: usize,
    /// Predicted steps T'.
    pub t_pred: usize,
    /// Community slots C; `None`: no community conditioning (the module off).
    pub communities: Option<usize>,
    /// MLP_enc also reads each agent's social context c_i `[B, N, d]`
    /// (crate::neighbourhood); off: the paper's inputs.
    pub social: bool,
    /// Features d_m of the shallow motion skip into MLP_enc; 0: no skip (the paper).
    pub d_motion: usize,
}

impl DecoderInputs {
    /// Width `d_model` and horizon `t_pred`, reading Z^global alone (the paper's decoder
    /// without communities).
    pub fn new(d_model: usize, t_pred: usize) -> Self {
        Self {
            d_model,
            t_pred,
            communities: None,
            social: false,
            d_motion: 0,
        }
    }
}

/// K trajectory heads and the mode classifier.
#[derive(Module, Debug)]
pub struct MultimodalDecoder {
    /// MLP_enc: d (+ d) (+ d) (+ d) → d → d.
    pub encoder: Mlp,
    /// MLP_motion: d_m → d → d, the shallow skip from the agent's own motion.
    pub motion: Option<Mlp>,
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
    /// Anchors a_k `[K, T', 2]` (frozen) when the motion prior is on.
    pub anchors: Option<Param<Tensor<3>>>,
    /// T'.
    pub t_pred: usize,
}

/// What the modes are built on (the decoder's output frame).
#[derive(Debug, Clone)]
pub enum DecoderBase {
    /// The paper: cumulative deltas from `[B, N, 2]`, the last observed position.
    Cumsum(Tensor<3>),
    /// The motion prior: CV + a_k + residual, with the constant-velocity future `[B, N, T', 2]`.
    Prior(Tensor<4>),
}

/// Decoder outputs, positions in the frame of its [`DecoderBase`].
#[derive(Debug, Clone)]
pub struct DecoderOutput {
    /// `[B, N, K, T', 2]`.
    pub trajectories: Tensor<5>,
    /// Mode logits `[B, N, K]`.
    pub logits: Tensor<3>,
    /// MLP_enc's input blocks, each `[B, N, d]`, in order: `global` (Z^global's last step),
    /// `community` (S·P), `social` (c_i), `motion` (MLP_motion(m_i)), those present.
    pub encoder_inputs: Vec<(&'static str, Tensor<3>)>,
}

fn linear_init(fan_in: usize) -> Initializer {
    let bound = 1.0 / (fan_in as f64).sqrt();
    Initializer::Uniform {
        min: -bound,
        max: bound,
    }
}

impl MultimodalDecoderConfig {
    /// Builds the decoder for `inputs`.
    pub fn init(&self, inputs: DecoderInputs, device: &Device) -> MultimodalDecoder {
        let DecoderInputs {
            d_model: d,
            t_pred,
            communities,
            social,
            d_motion,
        } = inputs;
        let (h, k, out) = (self.d_hidden, self.modes, t_pred * 2);
        let extra =
            usize::from(communities.is_some()) + usize::from(social) + usize::from(d_motion > 0);
        let d_enc = d * (1 + extra);
        let last = if self.motion_prior {
            Initializer::Zeros
        } else {
            linear_init(h)
        };
        let mut prob = MlpConfig::new(d, d, k).init(device);
        if self.motion_prior {
            let layer = prob.linears.last_mut().expect("MLP_prob has layers");
            layer.weight = Initializer::Zeros.init(layer.weight.dims(), device);
            layer.bias = layer
                .bias
                .take()
                .map(|b| Initializer::Zeros.init(b.dims(), device));
        }
        MultimodalDecoder {
            encoder: MlpConfig::new(d_enc, d, d).init(device),
            motion: (d_motion > 0).then(|| MlpConfig::new(d_motion, d, d).init(device)),
            head_w1: linear_init(d).init([k, d, h], device),
            head_b1: linear_init(d).init([k, 1, h], device),
            head_w2: last.clone().init([k, h, out], device),
            head_b2: last.init([k, 1, out], device),
            prob,
            mode_bias: communities.map(|c| Initializer::Zeros.init([c, k], device)),
            anchors: self.motion_prior.then(|| {
                Param::from_tensor(Tensor::zeros([k, t_pred, 2], device)).set_require_grad(false)
            }),
            t_pred,
        }
    }
}

impl MultimodalDecoder {
    /// Modes K.
    pub fn modes(&self) -> usize {
        self.head_w1.dims()[0]
    }

    /// Installs fitted anchors (frozen) and sets MLP_prob's output bias to their log shares, so
    /// that the untrained decoder's mode probabilities are the shares. A decoder without the
    /// motion prior is left as it is (returns `false`).
    ///
    /// # Panics
    /// If `anchors` has another K or T' than the decoder.
    pub fn set_anchors(&mut self, anchors: &Anchors) -> bool {
        let Some(current) = &self.anchors else {
            return false;
        };
        let (k, tp) = (self.modes(), self.t_pred);
        assert_eq!(
            (anchors.modes, anchors.t_pred),
            (k, tp),
            "anchors for K = {}, T' = {} do not fit a decoder with K = {k}, T' = {tp}",
            anchors.modes,
            anchors.t_pred
        );
        let device = current.val().device();
        let offsets = Tensor::<3>::from_data(
            TensorData::new(anchors.offsets.clone(), [k, tp, 2]),
            &device,
        );
        self.anchors = Some(Param::from_tensor(offsets).set_require_grad(false));
        let log_w: Vec<f32> = anchors.weights.iter().map(|w| w.max(1e-12).ln()).collect();
        let layer = self.prob.linears.last_mut().expect("MLP_prob has layers");
        layer.bias = Some(Param::from_tensor(Tensor::from_data(
            TensorData::new(log_w, [k]),
            &device,
        )));
        true
    }

    /// # Shapes
    /// - `z_last`: `[B, N, d]` global features at the last observed step
    /// - `base`: see [`DecoderBase`]
    /// - `community`: `(S [B, N, C], S·P [B, N, d])` when the community module is on
    /// - `social`: `[B, N, d]` the agents' social contexts, when the decoder reads them
    /// - `motion`: `[B, N, d_m]` the agent's own motion features, when the skip is on
    /// - output: trajectories `[B, N, K, T', 2]`, logits `[B, N, K]`
    pub fn forward(
        &self,
        z_last: Tensor<3>,
        base: DecoderBase,
        community: Option<(Tensor<3>, Tensor<3>)>,
        social: Option<Tensor<3>>,
        motion: Option<Tensor<3>>,
    ) -> DecoderOutput {
        let [b, n, d] = z_last.dims();
        let (k, tp) = (self.modes(), self.t_pred);
        let mut blocks = vec![("global", z_last)];
        if let Some((_, c_proto)) = &community {
            blocks.push(("community", c_proto.clone()));
        }
        if let Some(c) = social {
            assert_shape!(c, [b, n, d]);
            blocks.push(("social", c));
        }
        if let (Some(mlp), Some(m)) = (&self.motion, motion) {
            blocks.push(("motion", mlp.forward(m)));
        }
        let enc_in = blocks.iter().map(|(_, x)| x.clone()).collect();
        let f = self.encoder.forward(Tensor::cat(enc_in, 2)); // [b, n, d]

        let f_k = f.clone().reshape([1, b * n, d]).expand([k, b * n, d]);
        let hidden = relu(f_k.matmul(self.head_w1.val()) + self.head_b1.val()); // [k, bn, h]
        let out = hidden.matmul(self.head_w2.val()) + self.head_b2.val(); // [k, bn, T'·2]
        let out = out.reshape([k, b, n, tp, 2]).permute([1, 2, 0, 3, 4]); // [b, n, k, T', 2]
        let trajectories = match base {
            DecoderBase::Cumsum(last_position) => {
                out.cumsum(3) + last_position.reshape([b, n, 1, 1, 2])
            }
            DecoderBase::Prior(cv) => {
                let anchors = self
                    .anchors
                    .as_ref()
                    .map(|a| a.val().reshape([1, 1, k, tp, 2]))
                    .unwrap_or_else(|| Tensor::zeros([1, 1, k, tp, 2], &out.device()));
                out + anchors + cv.reshape([b, n, 1, tp, 2])
            }
        };
        assert_shape!(trajectories, [b, n, k, tp, 2]);

        let mut logits = self.prob.forward(f); // [b, n, k]
        if let (Some(m), Some((s, _))) = (&self.mode_bias, community) {
            let c = m.dims()[0];
            logits = logits + s.matmul(m.val().reshape([1, c, k]).expand([b, c, k]));
        }
        DecoderOutput {
            trajectories,
            logits,
            encoder_inputs: blocks,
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
        let dec = MultimodalDecoderConfig::new()
            .with_d_hidden(5)
            .with_modes(3)
            .with_motion_prior(false)
            .init(DecoderInputs::new(6, 4), &device);
        let z = Tensor::<3>::random([2, 2, 6], Distribution::Normal(0.0, 1.0), &device);
        let last = Tensor::<3>::random([2, 2, 2], Distribution::Normal(0.0, 1.0), &device);
        let out = dec.forward(
            z.clone(),
            DecoderBase::Cumsum(last.clone()),
            None,
            None,
            None,
        );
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
        let inputs = DecoderInputs {
            communities: Some(2),
            ..DecoderInputs::new(4, 1)
        };
        let mut dec = MultimodalDecoderConfig::new()
            .with_d_hidden(4)
            .with_modes(2)
            .init(inputs, &device);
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
            DecoderBase::Cumsum(Tensor::zeros([1, 2, 2], &device)),
            Some((s, Tensor::zeros([1, 2, 4], &device))),
            None,
            None,
        );
        let base = dec.forward(
            z,
            DecoderBase::Cumsum(Tensor::zeros([1, 2, 2], &device)),
            Some((
                Tensor::zeros([1, 2, 2], &device),
                Tensor::zeros([1, 2, 4], &device),
            )),
            None,
            None,
        );
        let shift: Vec<f32> = (out.logits - base.logits)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        assert_eq!(shift, vec![5.0, 0.0, 0.0, 5.0]);
    }

    #[test]
    fn at_initialisation_every_mode_is_constant_velocity_plus_its_anchor() {
        let device = device();
        device.seed(63);
        let (k, tp) = (3, 2);
        let inputs = DecoderInputs {
            communities: Some(2),
            d_motion: 4,
            ..DecoderInputs::new(6, tp)
        };
        let mut dec = MultimodalDecoderConfig::new()
            .with_d_hidden(5)
            .with_modes(k)
            .init(inputs, &device);
        let anchors = Anchors {
            modes: k,
            t_pred: tp,
            offsets: (0..k * tp * 2).map(|v| v as f32 * 0.1).collect(),
            weights: vec![0.5, 0.3, 0.2],
        };
        assert!(dec.set_anchors(&anchors));
        let z = Tensor::<3>::random([2, 3, 6], Distribution::Normal(0.0, 1.0), &device);
        let cv = Tensor::<4>::random([2, 3, tp, 2], Distribution::Normal(0.0, 1.0), &device);
        let s = Tensor::<3>::random([2, 3, 2], Distribution::Uniform(0.0, 1.0), &device);
        let motion = Tensor::<3>::random([2, 3, 4], Distribution::Normal(0.0, 1.0), &device);
        let out = dec.forward(
            z,
            DecoderBase::Prior(cv.clone()),
            Some((s, Tensor::zeros([2, 3, 6], &device))),
            None,
            Some(motion),
        );
        let a = Tensor::<3>::from_data(TensorData::new(anchors.offsets, [k, tp, 2]), &device);
        let want = cv.reshape([2, 3, 1, tp, 2]) + a.reshape([1, 1, k, tp, 2]);
        out.trajectories
            .into_data()
            .assert_approx_eq::<f32>(&want.into_data(), Tolerance::rel_abs(1e-6, 1e-6));
        let probs: Vec<f32> = burn::tensor::activation::softmax(out.logits, 2)
            .into_data()
            .try_to_vec()
            .unwrap();
        for p in probs.chunks(3) {
            for (a, b) in p.iter().zip([0.5, 0.3, 0.2]) {
                assert!((a - b).abs() < 1e-6, "{p:?}");
            }
        }
        // The anchors are frozen: no gradient on an autodiff device.
        let ad = device.autodiff();
        let dec = MultimodalDecoderConfig::new()
            .with_modes(k)
            .init(DecoderInputs::new(6, tp), &ad);
        assert!(!dec.anchors.as_ref().unwrap().is_require_grad());
        assert!(dec.head_w1.is_require_grad());
    }
}
