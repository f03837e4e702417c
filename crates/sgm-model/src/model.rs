//! [`Sgm`]: the whole Social Graph Mamba model (paper Sec. III, Fig. 2; design §1 and §3).
//!
//! ```text
//! positions [B,N,T,2] (world × coord_scale), mask [B,N], ego? [B], dt? [B]
//!  → velocities (finite differences / dt) → graph W [B,T,N,N], degree H [B,T,N]
//!  → ego (given robot, else most central) → robot-centric frame: origin the ego's last
//!    position, axes along its heading (`ego_heading`), positions / `position_scale`
//!  → embed [p̄, v̄ (, own motion in own heading frame)] → Z [B,N,T,d]
//!  → community (Z', S, H^comm, L_comm)
//!  → neighbourhood: each agent's top-k graph neighbours in its heading frame → c_i [B,N,d];
//!    Z += Linear(c_i) at every step
//!  → scores H + H^comm → order per step (noise in training; chunked by community)
//!  → triplet (T, E, G) → gate → global scan along agents (order restored)
//!  → decoder on the last step (and c_i), in each agent's frame (CV + anchor + residual, with
//!    a skip from the agent's own motion) → mapped back exactly → K trajectories and mode
//!    logits
//! ```
//!
//! The model owns its frames: outputs are in the caller's frame. It is translation invariant by
//! construction, and with the default frames (design §13) rotation-equivariant too: the graph
//! reads distances and angles only, and every other input and output goes through a heading
//! frame (agents that did not move at all fall back to the world's axes, crate::frame). Padded agents get no edges, sort after every real agent in the global
//! scan, and are zeroed in the outputs; a scene's outputs do not depend on what it is batched
//! with.
//!
//! Dimension legend: B scenes, N agents, T observed steps, T' predicted steps, d model,
//! K modes, C communities.

use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::softmax;

use crate::anchors::local_constant_velocity;
#[cfg(feature = "experiments")]
use crate::attention::AgentAttention;
#[cfg(feature = "experiments")]
use crate::attention::AgentAttentionConfig;
use crate::community::{CommunityEncoder, CommunityOutput};
use crate::config::{EgoMode, SgmConfig};
use crate::decoder::{DecoderBase, DecoderInputs, MultimodalDecoder};
use crate::embed::{Embedding, EmbeddingConfig};
use crate::frame::AgentFrames;
use crate::gate::{SocialGate, SocialGateConfig};
use crate::global_scan::{GlobalInteraction, GlobalInteractionScan};
use crate::graph::{InteractionGraph, velocities};
use crate::neighbourhood::NeighbourhoodEncoder;
use crate::prioritize::NodePrioritizer;
use crate::triplet::SocialTriplet;

/// Social Graph Mamba; build it with [`SgmConfig::init`].
#[derive(Module, Debug)]
pub struct Sgm {
    /// Dynamic interaction graph (no parameters).
    pub graph: InteractionGraph,
    /// `[p̄, v]` embedding and input projection.
    pub embed: Embedding,
    /// Community-aware encoding (switch `community.enabled`).
    pub community: Option<CommunityEncoder>,
    /// Node prioritization.
    pub prioritizer: NodePrioritizer,
    /// Social triplet (switch `triplet.enabled`).
    pub triplet: Option<SocialTriplet>,
    /// Social gate (with the triplet).
    pub gate: Option<SocialGate>,
    /// Each agent's neighbourhood context (switch `neighbourhood.enabled`).
    pub neighbourhood: Option<NeighbourhoodEncoder>,
    /// The context's projection added to every step's features (with the neighbourhood).
    pub social_in: Option<Linear>,
    /// Global interaction scan (switch `global_scan.enabled`).
    pub global_scan: Option<GlobalInteractionScan>,
    /// The attention baseline in its place (`global_scan.interaction = Attention`; the
    /// `experiments` feature).
    #[cfg(feature = "experiments")]
    pub global_attention: Option<AgentAttention>,
    /// Multimodal decoder.
    pub decoder: MultimodalDecoder,
    /// Default seconds per step.
    pub dt: f64,
    /// Ego choice.
    #[module(skip)]
    pub ego_mode: EgoMode,
    /// Noisy orderings averaged at evaluation (more than one: the `experiments` feature).
    pub eval_orderings: usize,
    /// Positions are divided by this before the embedding.
    pub position_scale: f64,
    /// Robot-centric axes along the ego's heading.
    pub ego_heading: bool,
    /// Own-motion features and the decoder's skip.
    pub agent_features: bool,
    /// Decoding in each agent's heading frame.
    pub decoder_heading: bool,
    /// Shortest step that defines a heading (model units).
    pub heading_min_step: f64,
}

impl SgmConfig {
    /// Builds the model (panics only on a config that [`validate`](SgmConfig::validate)
    /// rejects).
    pub fn init(&self, device: &Device) -> Sgm {
        if let Err(e) = self.validate() {
            panic!("invalid SgmConfig: {e}");
        }
        let (d, mamba) = (self.d_model(), &self.mamba);
        let (community, triplet) = (&self.community, &self.triplet);
        let (neighbourhood, global) = (&self.neighbourhood, &self.global_scan);
        Sgm {
            graph: self.graph.init(),
            embed: EmbeddingConfig::new(self.d_embed, d)
                .with_d_input(self.d_input())
                .init(device),
            community: community.enabled.then(|| community.init(d, device)),
            prioritizer: self.prioritizer.init(),
            triplet: triplet.enabled.then(|| triplet.init(mamba, device)),
            gate: triplet
                .enabled
                .then(|| SocialGateConfig::new(d).init(device)),
            neighbourhood: neighbourhood
                .enabled
                .then(|| neighbourhood.init(mamba, self.position_scale, device)),
            social_in: neighbourhood
                .enabled
                .then(|| LinearConfig::new(d, d).init(device)),
            global_scan: global
                .mixes_agents_by(GlobalInteraction::Scan)
                .then(|| global.init(mamba, device)),
            #[cfg(feature = "experiments")]
            global_attention: global
                .mixes_agents_by(GlobalInteraction::Attention)
                .then(|| {
                    AgentAttentionConfig::new(d)
                        .with_heads(global.attention_heads)
                        .init(device)
                }),
            decoder: self.decoder.init(
                DecoderInputs {
                    d_model: d,
                    t_pred: self.t_pred,
                    communities: community.enabled.then_some(community.max_communities),
                    social: neighbourhood.enabled,
                    d_motion: if self.agent_features {
                        4 * self.t_obs
                    } else {
                        0
                    },
                },
                device,
            ),
            dt: self.dt,
            position_scale: self.position_scale,
            ego_heading: self.ego_heading,
            agent_features: self.agent_features,
            decoder_heading: self.decoder.heading,
            heading_min_step: self.heading_min_step,
            ego_mode: self.ego,
            eval_orderings: self.prioritizer.eval_orderings,
        }
    }
}

/// What the model reads.
#[derive(Debug, Clone)]
pub struct SgmInput {
    /// Observed positions `[B, N, T_obs, 2]`, world × coord_scale (≈ meters).
    pub positions: Tensor<4>,
    /// Real agents `[B, N]`; padded agents must come after the real ones.
    pub mask: Tensor<2, Bool>,
    /// Ego (robot) index per scene `[B]`, −1 for none; `None` for no robot anywhere.
    pub ego: Option<Tensor<1, Int>>,
    /// Seconds per step per scene `[B]`; `None` uses the config's `dt`.
    pub dt: Option<Tensor<1>>,
    /// Seed of this forward's permutation noise (training, or averaged eval orderings); `None`
    /// draws it from the device's generator. A data-parallel trainer gives each thread's shard
    /// its own seed: the device's generator is shared, and threads drawing from it would take
    /// their numbers in whatever order they ran.
    pub noise_seed: Option<u64>,
}

impl SgmInput {
    /// Input with positions and mask only (no robot, the config's time step).
    pub fn new(positions: Tensor<4>, mask: Tensor<2, Bool>) -> Self {
        Self {
            positions,
            mask,
            ego: None,
            dt: None,
            noise_seed: None,
        }
    }
}

/// What the model predicts, in the caller's frame.
#[derive(Debug, Clone)]
pub struct SgmOutput {
    /// K future trajectories `[B, N, K, T', 2]` (zeros for padded agents).
    pub trajectories: Tensor<5>,
    /// Mode logits `[B, N, K]` (zeros for padded agents); see [`probabilities`](Self::probabilities).
    pub logits: Tensor<3>,
    /// Soft community assignments S `[B, N, C]` when the community module is on.
    pub assignments: Option<Tensor<3>>,
    /// L_comm `[1]` (zero when the community module is off).
    pub community_loss: Tensor<1>,
    /// The ego index each scene was centred on `[B]`.
    pub ego: Tensor<1, Int>,
    /// Social gate weights (T, E, G) `[B, N, 3]` when the triplet is on.
    pub gate_weights: Option<Tensor<3>>,
}

/// Intermediate tensors of one forward, for diagnostics ([`Sgm::forward_traced`]).
#[derive(Debug, Clone)]
pub struct SgmTrace {
    /// The decoder's MLP_enc input blocks by name, each `[B, N, d]` (see
    /// [`DecoderOutput::encoder_inputs`](crate::decoder::DecoderOutput::encoder_inputs)).
    pub decoder_inputs: Vec<(&'static str, Tensor<3>)>,
    /// The pruned graph of the last observed step `[B, N, N]`.
    pub last_weights: Tensor<3>,
}

impl SgmOutput {
    /// Mode probabilities π `[B, N, K]`.
    pub fn probabilities(&self) -> Tensor<3> {
        softmax(self.logits.clone(), 2)
    }
}

impl Sgm {
    /// The agents' features where the global scan is off: as they are.
    #[cfg(not(feature = "experiments"))]
    fn without_global_scan(&self, fused: Tensor<4>, _mask: Tensor<2, Bool>) -> Tensor<4> {
        fused
    }

    /// The agents' features where the global scan is off: as they are, or mixed by the
    /// attention baseline where the config asks for it.
    #[cfg(feature = "experiments")]
    fn without_global_scan(&self, fused: Tensor<4>, mask: Tensor<2, Bool>) -> Tensor<4> {
        match &self.global_attention {
            Some(attention) => attention.forward(fused, mask),
            None => fused,
        }
    }

    /// The global scan along the agents' ordering; with the `experiments` feature and at eval
    /// with `eval_orderings` > 1, the mean over that many noisy orderings.
    fn scan_agents(
        &self,
        scan_in_order: impl Fn(Option<u64>, bool) -> Tensor<4>,
        noise_seed: Option<u64>,
        #[cfg_attr(not(feature = "experiments"), allow(unused_variables))] device: &Device,
    ) -> Tensor<4> {
        #[cfg(feature = "experiments")]
        {
            let runs = self.eval_orderings;
            if runs > 1 && !self.prioritizer.is_training(device) {
                return (0..runs)
                    .map(|run| scan_in_order(noise_seed.map(|s| s.wrapping_add(run as u64)), true))
                    .reduce(|acc, y| acc + y)
                    .expect("at least two orderings")
                    / runs as f64;
            }
        }
        scan_in_order(noise_seed, false)
    }

    /// Installs anchors fitted on the training split (see [`crate::anchors`] and
    /// [`SgmConfig::future_residuals`](crate::SgmConfig::future_residuals)); `false` when the
    /// model has no motion prior.
    pub fn set_anchors(&mut self, anchors: &crate::anchors::Anchors) -> bool {
        self.decoder.set_anchors(anchors)
    }

    /// Predicts every agent's K futures.
    ///
    /// # Shapes
    /// - `input.positions`: `[B, N, T_obs, 2]`, `input.mask`: `[B, N]`
    /// - output: see [`SgmOutput`]
    pub fn forward(&self, input: SgmInput) -> SgmOutput {
        self.forward_traced(input).0
    }

    /// [`forward`](Self::forward), also returning what the diagnostics read.
    ///
    /// # Shapes
    /// As [`forward`](Self::forward); see [`SgmTrace`].
    pub fn forward_traced(&self, input: SgmInput) -> (SgmOutput, SgmTrace) {
        let SgmInput {
            positions,
            mask,
            ego,
            dt,
            noise_seed,
        } = input;
        let [b, n, t, _] = positions.dims();
        assert_shape!(mask, [b, n]);
        let device = positions.device();
        let mask_f = mask.clone().float();
        let mask4 = mask_f.clone().reshape([b, n, 1, 1]);

        let dt = dt.unwrap_or_else(|| Tensor::full([b], self.dt, &device));
        let vel = velocities(positions.clone(), dt) * mask4.clone();
        let graph = self
            .graph
            .forward(positions.clone(), vel.clone(), mask.clone());
        let ego = self.resolve_ego(ego, graph.last_degree(), mask.clone());
        let last_weights = graph.last_weights(); // [b, n, n]

        // design §1 and §13: the robot-centric frame (origin the ego's last observed position,
        // axes the world's or the ego's heading) for the interaction modules, each agent's own
        // heading frame for its own motion and its forecast.
        let frames = AgentFrames::new(positions.clone(), self.heading_min_step);
        let ego_frame = frames.select(ego.clone());
        let ego_frame = if self.ego_heading {
            ego_frame
        } else {
            ego_frame.axis_aligned()
        };
        let scale = 1.0 / self.position_scale;
        let rel = ego_frame.to_local(positions.clone()) * mask4.clone() * scale;
        let mut features = vec![rel, ego_frame.rotate_in(vel.clone())];
        let own_motion = self.agent_features.then(|| {
            let p = frames.to_local(positions.clone()) * scale;
            Tensor::cat(vec![p, frames.rotate_in(vel.clone())], 3) * mask4.clone() // [b, n, t, 4]
        });
        if let Some(m) = &own_motion {
            features.push(m.clone());
        }

        let mut z = self.embed.forward(Tensor::cat(features, 3)); // [b, n, t, d]
        let [_, _, _, d] = z.dims();
        let community: Option<CommunityOutput> = self.community.as_ref().map(|c| {
            let adjacency = c.adjacency(&graph, positions.clone(), vel.clone(), mask.clone());
            let geometry = c.geometry(positions.clone(), vel.clone());
            c.forward(z.clone(), adjacency, geometry, mask.clone())
        });
        let mut scores = graph.degree.clone(); // [b, t, n]
        if let Some(c) = &community {
            z = c.features.clone();
            scores = scores + c.centrality.clone().reshape([b, 1, n]);
        }

        // Each agent's own neighbourhood (crate::neighbourhood), before the triplet.
        let social = self.neighbourhood.as_ref().map(|nb| {
            let z_last = z.clone().narrow(2, t - 1, 1).reshape([b, n, d]);
            nb.forward(
                &self.graph,
                z_last,
                positions.clone(),
                vel.clone(),
                &frames,
                last_weights.clone(),
            ) * mask_f.clone().reshape([b, n, 1])
        });
        if let (Some(c), Some(proj)) = (&social, &self.social_in) {
            z = z + proj.forward(c.clone()).reshape([b, n, 1, d]) * mask4.clone();
        }

        let (fused, gate_weights) = match (&self.triplet, &self.gate) {
            (Some(triplet), Some(gate)) => {
                let w_e = ego_weights(last_weights.clone(), ego.clone(), mask.clone());
                let (fused, w) = gate.forward(triplet.forward(z, ego.clone(), w_e));
                (fused, Some(w))
            }
            _ => (z, None),
        };

        let z_global = match &self.global_scan {
            None => self.without_global_scan(fused, mask.clone()),
            Some(scan) => {
                let assignments = community.as_ref().map(|c| c.assignments.clone());
                // The scan along one ordering of the agents: the noiseless one at eval, a noisy
                // one in training, or (`noisy`) a noisy one at eval.
                let scan_in_order = |seed: Option<u64>, noisy: bool| {
                    let s = self
                        .prioritizer
                        .perturb(scores.clone(), mask.clone(), noisy, seed);
                    let ordering = self.prioritizer.order(s, mask.clone(), assignments.clone());
                    scan.forward(fused.clone(), &ordering)
                };
                self.scan_agents(scan_in_order, noise_seed, &device)
            }
        };

        let z_last = z_global.narrow(2, t - 1, 1).reshape([b, n, d]);
        let conditioning = community
            .as_ref()
            .map(|c| (c.assignments.clone(), c.prototype_context.clone()));
        let decoder_frames = if self.decoder_heading {
            frames
        } else {
            frames.axis_aligned()
        };
        let base = if self.decoder.anchors.is_some() {
            DecoderBase::Prior(local_constant_velocity(
                &decoder_frames,
                positions,
                self.decoder.t_pred,
            ))
        } else {
            DecoderBase::Cumsum(Tensor::zeros([b, n, 2], &device))
        };
        let motion = own_motion.map(|m| m.reshape([b, n, t * 4]));
        let decoded = self
            .decoder
            .forward(z_last, base, conditioning, social, motion);
        let trace = SgmTrace {
            decoder_inputs: decoded.encoder_inputs,
            last_weights,
        };
        let mask5 = mask_f.clone().reshape([b, n, 1, 1, 1]);
        let trajectories = decoder_frames.to_world(decoded.trajectories) * mask5;
        let logits = decoded.logits * mask_f.reshape([b, n, 1]);
        let output = SgmOutput {
            trajectories,
            logits,
            community_loss: community
                .as_ref()
                .map(|c| c.loss())
                .unwrap_or_else(|| Tensor::zeros([1], &device)),
            assignments: community.map(|c| c.assignments),
            ego,
            gate_weights,
        };
        (output, trace)
    }

    /// The given robot index where the mode allows it, else the most central real agent: the
    /// lowest index among those whose degree is the largest on the prioritizer's tie grid
    /// ([`crate::prioritize::TIE`]; a two-person scene's degrees are equal in exact arithmetic,
    /// and rounding alone must not pick its ego).
    fn resolve_ego(
        &self,
        given: Option<Tensor<1, Int>>,
        degree: Tensor<2>,
        mask: Tensor<2, Bool>,
    ) -> Tensor<1, Int> {
        use crate::prioritize::{first_set, largest_on_grid};
        let most_central = first_set(largest_on_grid(degree.detach(), mask));
        match (self.ego_mode, given) {
            (EgoMode::Robot, Some(given)) => {
                most_central.mask_where(given.clone().greater_equal_elem(0), given)
            }
            _ => most_central,
        }
    }
}

/// w_ej at the last step for every j, with w_ee := 1 and 0 for padded agents (design §2).
///
/// # Shapes
/// - `weights`: `[B, N, N]`, `ego`: `[B]`, `mask`: `[B, N]` → `[B, N]`
pub fn ego_weights(weights: Tensor<3>, ego: Tensor<1, Int>, mask: Tensor<2, Bool>) -> Tensor<2> {
    let [b, n, _] = weights.dims();
    let row = weights
        .gather(1, ego.clone().reshape([b, 1, 1]).expand([b, 1, n]))
        .reshape([b, n]);
    // arange == ego rather than one_hot, which refuses fewer than two classes (a scene of one).
    let is_ego = Tensor::<1, Int>::arange(0..n as i64, &row.device())
        .reshape([1, n])
        .expand([b, n])
        .equal(ego.reshape([b, 1]).expand([b, n]));
    row.mask_fill(is_ego, 1.0) * mask.float()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::config::SgmConfig;
    use crate::loss::{LossConfig, total_loss};
    use crate::mamba::ScanKind;
    use crate::mamba::scan::tests::device;
    use burn::module::{ModuleVisitor, Param};
    use burn::tensor::{Distribution, Tolerance};

    pub(crate) fn tiny() -> SgmConfig {
        SgmConfig::tiny().with_t_obs(4).with_t_pred(3)
    }

    /// Walkers with random starts and velocities: positions `[b, n, t, 2]`.
    pub(crate) fn walkers(b: usize, n: usize, t: usize, seed: u64, device: &Device) -> Tensor<4> {
        device.seed(seed);
        let start = Tensor::<4>::random([b, n, 1, 2], Distribution::Uniform(-4.0, 4.0), device);
        let vel = Tensor::<4>::random([b, n, 1, 2], Distribution::Uniform(-0.6, 0.6), device);
        let steps = Tensor::<1, Int>::arange(0..t as i64, device)
            .float()
            .reshape([1, 1, t, 1]);
        let jitter = Tensor::<4>::random([b, n, t, 2], Distribution::Normal(0.0, 0.02), device);
        start + vel * steps + jitter
    }

    pub(crate) fn all_real(b: usize, n: usize, device: &Device) -> Tensor<2, Bool> {
        Tensor::<2>::ones([b, n], device).equal_elem(1.0)
    }

    fn assert_close<const D: usize>(a: Tensor<D>, b: Tensor<D>, tol: f32) {
        a.into_data()
            .assert_approx_eq::<f32>(&b.into_data(), Tolerance::rel_abs(tol, tol));
    }

    #[test]
    fn output_shapes_and_probabilities() {
        let device = device();
        device.seed(70);
        let model = tiny().init(&device);
        let out = model.forward(SgmInput::new(
            walkers(2, 5, 4, 1, &device),
            all_real(2, 5, &device),
        ));
        assert_eq!(out.trajectories.dims(), [2, 5, 3, 3, 2]);
        assert_eq!(out.logits.dims(), [2, 5, 3]);
        assert_eq!(out.assignments.as_ref().unwrap().dims(), [2, 5, 3]);
        assert_eq!(out.gate_weights.as_ref().unwrap().dims(), [2, 5, 3]);
        let sums: Vec<f32> = out
            .probabilities()
            .sum_dim(2)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        assert!(sums.iter().all(|s| (s - 1.0).abs() < 1e-5));
        assert!(out.community_loss.into_scalar::<f32>().is_finite());
    }

    #[test]
    fn a_scene_of_one_agent_and_a_single_community_slot_are_valid_inputs() {
        // A robot alone in its scene (sgm-sim navigate asks for such forecasts), and C = 1.
        let device = device();
        device.seed(72);
        for cfg in [tiny(), tiny().edited(|c| c.community.max_communities = 1)] {
            let model = cfg.init(&device);
            let out = model.forward(SgmInput::new(
                walkers(1, 1, 4, 3, &device),
                all_real(1, 1, &device),
            ));
            assert_eq!(out.trajectories.dims(), [1, 1, 3, 3, 2]);
            let traj: Vec<f32> = out.trajectories.into_data().try_to_vec().unwrap();
            assert!(traj.iter().all(|v| v.is_finite()));
            assert!(out.community_loss.into_scalar::<f32>().is_finite());
        }
    }

    #[cfg(feature = "experiments")]
    #[test]
    fn the_attention_baseline_replaces_the_scan_and_ignores_agent_order() {
        let device = device();
        device.seed(73);
        let cfg = tiny().edited(|c| {
            c.global_scan.interaction = GlobalInteraction::Attention;
            c.global_scan.attention_heads = 2;
            c.community.enabled = false;
            c.triplet.enabled = false;
        });
        let model = cfg.init(&device);
        assert!(model.global_scan.is_none() && model.global_attention.is_some());
        let x = walkers(1, 4, 4, 5, &device);
        let out = model.forward(SgmInput::new(x.clone(), all_real(1, 4, &device)));
        assert_eq!(out.trajectories.dims(), [1, 4, 3, 3, 2]);
        // Swapping two agents swaps their predictions: attention has no agent order (the
        // ego, the most central agent, is the same agent either way).
        let perm = Tensor::<1, Int>::from_data(TensorData::new(vec![0i64, 2, 1, 3], [4]), &device);
        let swapped = model.forward(SgmInput::new(
            x.select(1, perm.clone()),
            all_real(1, 4, &device),
        ));
        assert_close(out.trajectories.select(1, perm), swapped.trajectories, 1e-4);
        // The scan variant's model has no attention; heads must divide d.
        assert!(tiny().init(&device).global_attention.is_none());
        let bad = tiny().edited(|c| {
            c.global_scan.interaction = GlobalInteraction::Attention;
            c.global_scan.attention_heads = 3;
        });
        assert!(bad.validate().unwrap_err().contains("attention_heads"));
    }

    #[test]
    fn translation_invariant() {
        let device = device();
        device.seed(71);
        let model = tiny().paper_reading().init(&device);
        let x = walkers(2, 4, 4, 2, &device);
        let shift =
            Tensor::<4>::from_data(TensorData::new(vec![7.5f32, -3.25], [1, 1, 1, 2]), &device);
        let a = model.forward(SgmInput::new(x.clone(), all_real(2, 4, &device)));
        let b = model.forward(SgmInput::new(x + shift.clone(), all_real(2, 4, &device)));
        assert_close(
            a.trajectories + shift.reshape([1, 1, 1, 1, 2]),
            b.trajectories,
            1e-4,
        );
        assert_close(a.logits, b.logits, 1e-4);
    }

    #[test]
    fn padding_invariant() {
        // Scene A (3 agents) alone, then batched after scene B (5 agents): A is padded to 5.
        let device = device();
        // Moved off its initialisation, where the motion prior's zero layers would make every
        // output a function of the agent's own track alone.
        let model = trained_tiny(72);
        let a = walkers(1, 3, 4, 3, &device);
        let bscene = walkers(1, 5, 4, 4, &device);
        let alone = model.forward(SgmInput::new(a.clone(), all_real(1, 3, &device)));
        let padded_a = Tensor::cat(vec![a, Tensor::<4>::full([1, 2, 4, 2], 123.0, &device)], 1);
        let positions = Tensor::cat(vec![bscene, padded_a], 0);
        let mask = Tensor::<2, Bool>::from_data(
            TensorData::new(
                vec![true, true, true, true, true, true, true, true, false, false],
                [2, 5],
            ),
            &device,
        );
        let batched = model.forward(SgmInput::new(positions, mask));
        let slice_t = batched.trajectories.narrow(0, 1, 1).narrow(1, 0, 3);
        assert_close(alone.trajectories, slice_t, 1e-5);
        assert_close(
            alone.logits,
            batched.logits.clone().narrow(0, 1, 1).narrow(1, 0, 3),
            1e-5,
        );
        // Padded agents' outputs are zeros.
        let pad = batched
            .logits
            .narrow(0, 1, 1)
            .narrow(1, 3, 2)
            .abs()
            .sum()
            .into_scalar::<f32>();
        assert_eq!(pad, 0.0);
        let s_alone = alone.assignments.unwrap();
        let s_batched = batched.assignments.unwrap().narrow(0, 1, 1).narrow(1, 0, 3);
        assert_close(s_alone, s_batched, 1e-5);
    }

    #[test]
    fn permutation_equivariant_at_eval() {
        let device = device();
        let model = trained_tiny(73);
        let x = walkers(1, 5, 4, 5, &device);
        let perm = [3i64, 0, 4, 1, 2];
        let index = Tensor::<1, Int>::from_data(TensorData::new(perm.to_vec(), [5]), &device);
        let a = model.forward(SgmInput::new(x.clone(), all_real(1, 5, &device)));
        let b = model.forward(SgmInput::new(
            x.select(1, index.clone()),
            all_real(1, 5, &device),
        ));
        assert_close(
            a.trajectories.select(1, index.clone()),
            b.trajectories,
            1e-4,
        );
        assert_close(a.logits.select(1, index), b.logits, 1e-4);
    }

    #[test]
    fn robot_ego_is_used_and_most_central_otherwise() {
        let device = device();
        device.seed(74);
        let model = tiny().init(&device);
        let x = walkers(2, 4, 4, 6, &device);
        let ego = Tensor::<1, Int>::from_data(TensorData::new(vec![2i64, -1], [2]), &device);
        let out = model.forward(SgmInput {
            positions: x.clone(),
            mask: all_real(2, 4, &device),
            ego: Some(ego),
            dt: None,
            noise_seed: None,
        });
        let used = ints(out.ego);
        assert_eq!(used[0], 2);
        let vel = velocities(x.clone(), Tensor::full([2], 0.4, &device));
        let degree = model
            .graph
            .forward(x, vel, all_real(2, 4, &device))
            .last_degree();
        assert_eq!(used[1], ints(degree.argmax(1).flatten::<1>(0, 1))[1]);
    }

    #[test]
    fn ablation_switches_and_ordering_average_run() {
        let device = device();
        let x = walkers(1, 4, 4, 7, &device);
        for cfg in [
            tiny().minimal(),
            tiny().edited(|c| c.global_scan.enabled = false),
            tiny().edited(|c| c.community.enabled = false),
            tiny().edited(|c| c.triplet.enabled = false),
            #[cfg(feature = "experiments")]
            tiny().edited(|c| c.prioritizer.eval_orderings = 3),
        ] {
            device.seed(75);
            let model = cfg.init(&device);
            let out = model.forward(SgmInput::new(x.clone(), all_real(1, 4, &device)));
            assert_eq!(out.trajectories.dims(), [1, 4, 3, 3, 2]);
            assert_eq!(out.assignments.is_some(), cfg.community.enabled);
            let v = out.trajectories.abs().sum().into_scalar::<f32>();
            assert!(v.is_finite() && v > 0.0);
        }
        // Minimal: graph + embedding + decoder only.
        let m = tiny().minimal().init(&device);
        assert!(m.community.is_none() && m.triplet.is_none() && m.global_scan.is_none());
    }

    #[test]
    fn the_most_central_ego_is_the_first_of_the_degrees_tied_below_the_grid() {
        let device = device();
        let model = tiny().with_ego(EgoMode::MostCentral).init(&device);
        let ego = |degrees: Vec<f32>, real: Vec<bool>| {
            let n = degrees.len();
            let degree = Tensor::<2>::from_data(TensorData::new(degrees, [1, n]), &device);
            let mask = Tensor::<2, Bool>::from_data(TensorData::new(real, [1, n]), &device);
            let e = model.resolve_ego(None, degree, mask);
            e.into_data().convert::<i64>().try_to_vec::<i64>().unwrap()[0]
        };
        // Equal in exact arithmetic, apart by rounding either way: agent 0 both times.
        assert_eq!(ego(vec![1.3, 1.300_000_1, 0.2], vec![true; 3]), 0);
        assert_eq!(ego(vec![1.300_000_1, 1.3, 0.2], vec![true; 3]), 0);
        // A real difference wins, and a padded agent never does.
        assert_eq!(ego(vec![1.3, 1.302, 0.2], vec![true; 3]), 1);
        assert_eq!(ego(vec![0.5, 0.1, 9.0], vec![true, true, false]), 0);
    }

    #[cfg(feature = "experiments")]
    #[test]
    fn eval_orderings_is_the_mean_of_that_many_noisy_orderings_with_successive_seeds() {
        // The scan stands in as a function of its (seed, noisy) arguments, so the mean is known:
        // seeds 7, 8, 9 → (7 + 8 + 9) / 3 = 8, each ordering noisy.
        let device = device();
        let model = tiny()
            .edited(|c| c.prioritizer.eval_orderings = 3)
            .init(&device);
        let calls = std::cell::RefCell::new(Vec::new());
        let scan = |seed: Option<u64>, noisy: bool| {
            calls.borrow_mut().push((seed, noisy));
            Tensor::<4>::full([1, 2, 3, 4], seed.unwrap() as f32, &device)
        };
        let mean = model.scan_agents(scan, Some(7), &device);
        assert_eq!(
            *calls.borrow(),
            [(Some(7), true), (Some(8), true), (Some(9), true)]
        );
        let values = mean.into_data().try_to_vec::<f32>().unwrap();
        assert!(values.iter().all(|&v| (v - 8.0).abs() < 1e-6), "{values:?}");
        // One ordering: the noiseless scan, once.
        calls.borrow_mut().clear();
        let one = tiny()
            .edited(|c| c.prioritizer.eval_orderings = 1)
            .init(&device);
        one.scan_agents(scan, Some(7), &device);
        assert_eq!(*calls.borrow(), [(Some(7), false)]);
    }

    struct GradCheck<'a> {
        grads: &'a burn::tensor::Gradients,
        path: Vec<String>,
        missing: Vec<String>,
        checked: usize,
    }

    impl ModuleVisitor for GradCheck<'_> {
        fn enter_module(&mut self, name: &str, _: &str) {
            self.path.push(name.to_string());
        }
        fn exit_module(&mut self, _: &str, _: &str) {
            self.path.pop();
        }
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            if !param.is_require_grad() {
                return; // the frozen anchors
            }
            self.checked += 1;
            let ok = param
                .grad(self.grads)
                .map(|g| {
                    let g = g.into_data().try_to_vec::<f32>().unwrap();
                    g.iter().all(|v| v.is_finite()) && g.iter().any(|v| *v != 0.0)
                })
                .unwrap_or(false);
            if !ok {
                self.missing.push(self.path.join("."));
            }
        }
    }

    fn batch(device: &Device) -> (SgmInput, Tensor<4>, Tensor<2, Bool>) {
        let full = walkers(2, 4, 7, 8, device);
        let mask = Tensor::<2, Bool>::from_data(
            TensorData::new(
                vec![true, true, true, true, true, true, true, false],
                [2, 4],
            ),
            device,
        );
        let input = SgmInput::new(full.clone().narrow(2, 0, 4), mask.clone());
        (input, full.narrow(2, 4, 3), mask)
    }

    /// The default training loss of `out` against [`batch`]'s target.
    fn loss_on(out: SgmOutput, target: &Tensor<4>, mask: &Tensor<2, Bool>) -> crate::LossTerms {
        total_loss(
            out.trajectories,
            out.logits,
            out.community_loss,
            target.clone(),
            mask.clone(),
            &LossConfig::new(),
        )
    }

    /// Collects every parameter's gradient, in visiting order.
    struct GradCollect<'a> {
        grads: &'a burn::tensor::Gradients,
        values: Vec<TensorData>,
    }

    impl ModuleVisitor for GradCollect<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            if let Some(g) = param.grad(self.grads) {
                self.values.push(g.into_data());
            }
        }
    }

    /// A padded batch through the whole model (global scan, Cycle Mamba triplet, community
    /// chunks) with the fused scan and with the reference: same outputs, same gradients.
    #[test]
    fn fused_scan_equals_the_reference_scan_on_a_padded_batch() {
        let device = device().autodiff();
        // One draw of weights and batch (the seeded RNG is shared with concurrent tests) and no
        // ordering noise; the scan kind is not part of a record, so loading keeps each model's own.
        device.seed(76);
        let weights = tiny()
            .edited(|c| c.prioritizer.perm_noise = 0.0)
            .init(&device)
            .into_record();
        let (input, target, mask) = batch(&device);
        let run = |scan: ScanKind| {
            let model = tiny()
                .edited(|c| {
                    c.prioritizer.perm_noise = 0.0;
                    c.mamba.scan = scan;
                })
                .init(&device)
                .load_record(weights.clone());
            let out = model.forward(input.clone());
            let values = [
                out.trajectories.clone().into_data(),
                out.logits.clone().into_data(),
            ];
            let loss = loss_on(out, &target, &mask);
            let grads = loss.total.backward();
            let mut collect = GradCollect {
                grads: &grads,
                values: values.to_vec(),
            };
            model.visit(&mut collect);
            collect.values
        };
        let (fused, reference) = (run(ScanKind::Fused), run(ScanKind::Sequential));
        assert_eq!(fused.len(), reference.len());
        assert!(fused.len() > 50, "{} tensors compared", fused.len());
        for (f, r) in fused.iter().zip(&reference) {
            f.assert_approx_eq::<f32>(r, Tolerance::rel_abs(1e-4, 1e-5));
        }
    }

    /// `model` after `steps` AdamW steps on [`batch`] (the motion prior's zero-initialised
    /// layers block some gradients until the first step moves them).
    pub(crate) fn trained(mut model: Sgm, steps: usize, device: &Device) -> Sgm {
        use burn::optim::{AdamWConfig, GradientsParams};
        let mut optim = AdamWConfig::new().init();
        let (input, target, mask) = batch(device);
        for _ in 0..steps {
            let out = model.forward(input.clone());
            let loss = loss_on(out, &target, &mask);
            let grads = GradientsParams::from_grads(loss.total.backward(), &model);
            model = optim.step(1e-2, model, grads);
        }
        model
    }

    /// The tiny model from seed `seed` after two AdamW steps, as its inference copy.
    fn trained_tiny(seed: u64) -> Sgm {
        let ad = device().autodiff();
        ad.seed(seed);
        trained(tiny().init(&ad), 2, &ad).valid()
    }

    /// The values of an integer vector.
    fn ints(t: Tensor<1, Int>) -> Vec<i64> {
        t.into_data().convert::<i64>().try_to_vec().unwrap()
    }

    #[test]
    fn every_parameter_gets_a_finite_gradient() {
        let device = device().autodiff();
        for cfg in [tiny(), tiny().paper_reading()] {
            device.seed(76);
            let model = trained(cfg.init(&device), 1, &device);
            let (input, target, mask) = batch(&device);
            let out = model.forward(input);
            let loss = loss_on(out, &target, &mask);
            let grads = loss.total.backward();
            let mut check = GradCheck {
                grads: &grads,
                path: Vec::new(),
                missing: Vec::new(),
                checked: 0,
            };
            model.visit(&mut check);
            assert!(check.checked > 50, "visited {} parameters", check.checked);
            assert!(
                check.missing.is_empty(),
                "no finite non-zero gradient: {:?}",
                check.missing
            );
        }
    }

    /// Rotates the last axis of `x` by `angle` and shifts it by `shift`.
    fn moved<const D: usize>(x: Tensor<D>, angle: f32, shift: [f32; 2]) -> Tensor<D> {
        let device = x.device();
        let mut shape = [1usize; D];
        shape[D - 1] = 2;
        let (sin, cos) = angle.sin_cos();
        let c = Tensor::<D>::full(shape.map(|_| 1), cos, &device);
        let s = Tensor::<D>::full(shape.map(|_| 1), sin, &device);
        let shift = Tensor::<D>::from_data(TensorData::new(shift.to_vec(), shape), &device);
        crate::frame::rotate(x, c, s) + shift
    }

    #[test]
    fn a_rotated_and_translated_scene_gets_the_rotated_and_translated_forecast() {
        // The default frames make the model rotation-equivariant (design §13); a model moved
        // off its initialisation, so that every part of it contributes.
        let ad = device().autodiff();
        ad.seed(78);
        let model = trained(
            tiny().edited(|c| c.prioritizer.perm_noise = 0.0).init(&ad),
            3,
            &ad,
        )
        .valid();
        let device = device();
        let x = walkers(2, 5, 4, 9, &device);
        let mask = all_real(2, 5, &device);
        let a = model.forward(SgmInput::new(x.clone(), mask.clone()));
        for (angle, shift) in [
            (0.0f32, [7.5f32, -3.25]),
            (1.1, [0.0, 0.0]),
            (-2.4, [-4.0, 6.0]),
        ] {
            let b = model.forward(SgmInput::new(moved(x.clone(), angle, shift), mask.clone()));
            let want = moved(a.trajectories.clone(), angle, shift);
            want.into_data().assert_approx_eq::<f32>(
                &b.trajectories.into_data(),
                Tolerance::rel_abs(1e-5, 1e-5),
            );
            assert_close(a.logits.clone(), b.logits, 1e-5);
        }
        // The paper's reading (world axes) is translation-invariant only.
        let paper = tiny().paper_reading().init(&device);
        let a = paper.forward(SgmInput::new(x.clone(), mask.clone()));
        let b = paper.forward(SgmInput::new(moved(x, 1.1, [0.0, 0.0]), mask));
        let gap = (moved(a.trajectories, 1.1, [0.0, 0.0]) - b.trajectories)
            .abs()
            .max()
            .into_scalar::<f32>();
        assert!(gap > 1e-3, "{gap}");
    }

    #[test]
    fn an_untrained_model_forecasts_constant_velocity_plus_its_anchors() {
        let device = device();
        device.seed(79);
        let cfg = tiny();
        let mut model = cfg.init(&device);
        let (k, tp) = (cfg.modes(), cfg.t_pred);
        let anchors = crate::anchors::Anchors {
            modes: k,
            t_pred: tp,
            offsets: (0..k * tp * 2).map(|v| (v as f32 * 0.37).sin()).collect(),
            weights: vec![0.5, 0.25, 0.25],
        };
        assert!(model.set_anchors(&anchors));
        let x = walkers(1, 3, 4, 10, &device);
        let out = model.forward(SgmInput::new(x.clone(), all_real(1, 3, &device)));
        let probs: Vec<f32> = out.probabilities().into_data().try_to_vec().unwrap();
        let traj: Vec<f32> = out.trajectories.into_data().try_to_vec().unwrap();
        let obs: Vec<f32> = x.into_data().try_to_vec().unwrap();
        for i in 0..3 {
            let p = |t: usize| [obs[(i * 4 + t) * 2], obs[(i * 4 + t) * 2 + 1]];
            let (last, prev) = (p(3), p(2));
            let d = [last[0] - prev[0], last[1] - prev[1]];
            let len = (d[0] * d[0] + d[1] * d[1]).sqrt();
            let (c, s) = (d[0] / len, d[1] / len);
            for m in 0..k {
                for t in 0..tp {
                    let a = &anchors.offsets[(m * tp + t) * 2..];
                    // World = R_iᵀ (CV + a) + p^T, CV = ((t + 1)|d|, 0) in the agent's frame.
                    let (lx, ly) = ((t + 1) as f32 * len + a[0], a[1]);
                    let want = [last[0] + c * lx - s * ly, last[1] + s * lx + c * ly];
                    let at = ((i * k + m) * tp + t) * 2;
                    for j in 0..2 {
                        assert!(
                            (traj[at + j] - want[j]).abs() < 1e-5,
                            "{:?} {want:?}",
                            &traj[at..at + 2]
                        );
                    }
                }
                assert!((probs[i * k + m] - anchors.weights[m]).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn a_few_adamw_steps_reduce_the_loss() {
        use burn::optim::{AdamWConfig, GradientsParams};
        let device = device().autodiff();
        let seed: u64 = std::env::var("SGM_TEST_SEED")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(77);
        device.seed(seed);
        let mut model = tiny().init(&device);
        let mut optim = AdamWConfig::new().init();
        let (input, target, mask) = batch(&device);
        let mut losses = Vec::new();
        for _ in 0..10 {
            let out = model.forward(input.clone());
            let loss = loss_on(out, &target, &mask);
            losses.push(loss.total.clone().into_scalar::<f32>());
            let grads = GradientsParams::from_grads(loss.total.backward(), &model);
            model = optim.step(3e-3, model, grads);
        }
        // Burn's generator is shared by parallel tests, so the init is not fixed here. Run alone
        // (SGM_TEST_SEED = 0..9) ten steps end at 0.806 of the first loss; the bound leaves margin.
        assert!(losses[9] < 0.9 * losses[0], "{losses:?}");
        assert!(losses[7..].iter().all(|&l| l < losses[0]), "{losses:?}");
    }
}
