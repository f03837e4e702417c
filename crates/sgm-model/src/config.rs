//! [`SgmConfig`]: every size and switch of the model, its presets, the keys a config file lays
//! over a preset, and its validation.
//!
//! Presets ([`Preset`]): [`SgmConfig::paper`] is the paper as written, Sec. IV-B's base
//! configuration (d 256, d_state 16, d_conv 4, expand 2, 2 Cycle Mamba layers per branch, K 20)
//! with the literal reading of every ambiguous part; [`SgmConfig::new`] (`"sgm"`) is this
//! project's model at those sizes, with the departures of design §13 and the neighbourhood;
//! [`SgmConfig::cpu`] is that model small enough to train on two CPU cores. Switches reproduce
//! the paper's module ablation (Table "Module ablation"): `global_scan`, `community`,
//! `triplet`, and [`SgmConfig::minimal`] (graph + embedding + decoder only).
//!
//! [`SgmConfig::with_keys`] lays a table of keys over a config, nested where the config nests
//! (`community_kmeans = { radius = 2.0 }`): a training config's `[model]` table and a
//! checkpoint's `model_config.json` are both read through it.

use burn::nn::LinearConfig;
use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::affinity::GroupAffinityConfig;
#[cfg(feature = "experiments")]
use crate::attention::AgentAttentionConfig;
use crate::clustering::SoftKMeansConfig;
use crate::community::{
    CommunityAssignment, CommunityEncoderConfig, CommunityGraph, CommunityLoss,
};
use crate::decoder::MultimodalDecoderConfig;
use crate::embed::EmbeddingConfig;
use crate::gate::SocialGateConfig;
use crate::global_scan::GlobalInteractionScanConfig;
use crate::graph::InteractionGraphConfig;
use crate::mamba::{MambaConfig, ScanKind};
use crate::model::Sgm;
use crate::neighbourhood::{NeighbourMixer, NeighbourhoodEncoderConfig};
use crate::prioritize::NodePrioritizerConfig;
use crate::triplet::{EdgeToken, SocialTripletConfig};

/// Which agent the model's frame is centred on (design §1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EgoMode {
    /// The caller's ego index (the robot) where given (≥ 0), else the most central agent.
    Robot,
    /// Always the agent with the largest weighted degree at the last observed step.
    MostCentral,
}

crate::config_enum!(EgoMode { Robot => "robot", MostCentral => "most_central" });

/// What mixes information across agents at every step (the `global_scan` switch turns it off).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GlobalInteraction {
    /// The paper's global interaction scan: a Mamba layer along the prioritized agents, O(N).
    Scan,
    /// Multi-head self-attention over the agents, O(N²): the baseline of the latency table
    /// (not the paper's method; `crate::attention`, built with the `experiments` feature).
    Attention,
}

crate::config_enum!(GlobalInteraction { Scan => "scan", Attention => "attention" });

/// Configuration of the whole [`Sgm`] model.
#[derive(Config, Debug)]
pub struct SgmConfig {
    /// Model width d.
    #[config(default = 256)]
    pub d_model: usize,
    /// Embedding width d_e (the paper does not give it).
    #[config(default = 64)]
    pub d_embed: usize,
    /// Mamba state size.
    #[config(default = 16)]
    pub d_state: usize,
    /// Mamba conv width.
    #[config(default = 4)]
    pub d_conv: usize,
    /// Mamba expansion.
    #[config(default = 2)]
    pub expand: usize,
    /// Cycle Mamba layers per triplet branch.
    #[config(default = 2)]
    pub triplet_layers: usize,
    /// Ego steps read by the goal token.
    #[config(default = 3)]
    pub goal_steps: usize,
    /// Modes K.
    #[config(default = 20)]
    pub modes: usize,
    /// Hidden width of each decoder head.
    #[config(default = 128)]
    pub decoder_hidden: usize,
    /// Observed steps T_obs.
    #[config(default = 8)]
    pub t_obs: usize,
    /// Predicted steps T_pred.
    #[config(default = 12)]
    pub t_pred: usize,
    /// Seconds per step when the input gives none (ETH/UCY: 0.4).
    #[config(default = 0.4)]
    pub dt: f64,
    /// Maximum communities C.
    #[config(default = 8)]
    pub max_communities: usize,
    /// Weight of MinCutPool's orthogonality loss in L_comm (0: the paper's loss, which lets
    /// every agent fall into one community; see [`crate::community`]).
    #[config(default = 0.0)]
    pub community_orthogonality: f64,
    /// The clustering objective L_comm (the paper's, or DMoN's modularity with its collapse
    /// regulariser; design §13).
    #[config(default = "CommunityLoss::Dmon")]
    pub community_loss: CommunityLoss,
    /// Weight of DMoN's collapse regulariser (with `community_loss = Dmon`).
    #[config(default = 0.1)]
    pub community_collapse: f64,
    /// The graph communities are found on: the interaction graph (the paper's reading) or the
    /// group-affinity graph ([`crate::affinity`]).
    #[config(default = "CommunityGraph::Affinity")]
    pub community_graph: CommunityGraph,
    /// Bandwidths of the group-affinity graph.
    #[config(default = "GroupAffinityConfig::new()")]
    pub community_affinity: GroupAffinityConfig,
    /// log(1 + degree) as the assignment MLP's degree feature (the paper's: the raw degree).
    #[config(default = true)]
    pub community_log_degree: bool,
    /// One normalised message-passing step in the assignment MLP's input.
    #[config(default = true)]
    pub community_message_passing: bool,
    /// Scale of the assignment MLP's last layer at initialisation (1: the default init).
    #[config(default = 1.0)]
    pub community_init_scale: f64,
    /// Softmax temperature of the assignments (1: the paper's).
    #[config(default = 1.0)]
    pub community_temperature: f64,
    /// How S is computed: per-slot logits (the paper's) or soft k-means on graph-smoothed
    /// geometry ([`crate::clustering`]; design §13).
    #[config(default = "CommunityAssignment::KMeans")]
    pub community_assignment: CommunityAssignment,
    /// The soft k-means layer's settings.
    #[config(default = "SoftKMeansConfig::new()")]
    pub community_kmeans: SoftKMeansConfig,
    /// Ego choice.
    #[config(default = "EgoMode::Robot")]
    pub ego: EgoMode,
    /// Training noise on centrality scores (fraction of their std).
    #[config(default = 0.1)]
    pub perm_noise: f64,
    /// Noisy orderings averaged at evaluation (1: the noiseless order only; more needs the
    /// `experiments` feature).
    #[config(default = 1)]
    pub eval_orderings: usize,
    /// Global interaction scan on.
    #[config(default = true)]
    pub global_scan: bool,
    /// The global interaction's mixer when `global_scan` is on.
    #[config(default = "GlobalInteraction::Scan")]
    pub global_interaction: GlobalInteraction,
    /// Heads of the attention baseline (`global_interaction = Attention`).
    #[config(default = 4)]
    pub attention_heads: usize,
    /// Community-aware encoding on.
    #[config(default = true)]
    pub community: bool,
    /// Social triplet on (off: fused features are the projected features).
    #[config(default = true)]
    pub triplet: bool,
    /// Each agent's neighbourhood context from its own graph neighbours, added to the features
    /// before the triplet and read by the decoder ([`crate::neighbourhood`]; off: the paper's
    /// channels only, the ego token and the global scan).
    #[config(default = true)]
    pub neighbourhood: bool,
    /// Neighbours each agent reads: the strongest edges of its graph row (at most the graph's
    /// top-k).
    #[config(default = 8)]
    pub neighbourhood_k: usize,
    /// How the neighbour tokens are mixed: a Mamba scan in ascending w_ij, or pooling.
    #[config(default = "NeighbourMixer::Scan")]
    pub neighbourhood_mixer: NeighbourMixer,
    /// Scan evaluation inside every Mamba block.
    #[config(default = "ScanKind::Fused")]
    pub scan: ScanKind,
    /// Training on the CPU backends runs each Mamba mixer as one op with its own backward
    /// (`MambaConfig::fused_mixer`); false: autodiff over the mixer's ops, the reference path.
    /// Changes no value beyond float rounding.
    #[config(default = true)]
    pub fused_mixer: bool,
    /// Edge-weight constants.
    #[config(default = "InteractionGraphConfig::new()")]
    pub graph: InteractionGraphConfig,
    /// Positions (model units) are divided by this before the embedding, so that inputs are
    /// O(1) like the velocities; 1: the paper's raw meters.
    #[config(default = 4.0)]
    pub position_scale: f64,
    /// Axes of the robot-centric frame along the ego's heading (off: the world's axes, the
    /// paper). Its origin is the ego's last position either way (Sec. III-A).
    #[config(default = true)]
    pub ego_heading: bool,
    /// Each agent's own motion in its own heading frame as 4 more embedding features per step
    /// and as a shallow skip into the decoder (off: `[p̄, v]` only, the paper).
    #[config(default = true)]
    pub agent_features: bool,
    /// Decode each agent's future in its own heading frame (off: origin at its last position,
    /// the world's axes, which is what the paper's cumsum onto p^T amounts to).
    #[config(default = true)]
    pub decoder_heading: bool,
    /// Modes as constant velocity + fitted anchor + learned residual (off: the paper's cumsum
    /// of predicted deltas). The anchors are fitted by the trainer on the training split.
    #[config(default = true)]
    pub motion_prior: bool,
    /// The anchors are fitted on the training agents whose future stays within this speed
    /// (model units per second, averaged from the last observation to each step) of their
    /// constant-velocity line, leaving tracking glitches out (crate::anchors); 0 fits on every
    /// agent, as design §13 first did. No ETH/UCY or simulated training agent exceeds 3.
    #[config(default = 3.0)]
    pub anchor_max_speed: f64,
    /// How w_ej enters the ego and goal tokens (`Scaled` is the paper's w_ej·z).
    #[config(default = "EdgeToken::Feature")]
    pub edge_token: EdgeToken,
    /// A last step shorter than this (model units) does not define a heading (crate::frame).
    #[config(default = 0.01)]
    pub heading_min_step: f64,
}

impl SgmConfig {
    /// The paper as written: Sec. IV-B's base configuration with the literal reading of its
    /// frames, decoder and communities ([`paper_reading`](Self::paper_reading)), no
    /// neighbourhood. [`SgmConfig::new`] is this project's model at the same sizes.
    pub fn paper() -> Self {
        Self::new().paper_reading()
    }

    /// This project's model at CPU size: d 64, one Cycle Mamba layer per branch, smaller heads.
    pub fn cpu() -> Self {
        Self::new()
            .with_d_model(64)
            .with_d_embed(32)
            .with_triplet_layers(1)
            .with_decoder_hidden(64)
    }

    /// The literal reading of the paper's frames, decoder and communities (design §1, §6, §7,
    /// §8): raw meters in world axes, `[p̄, v]` only, cumsum of deltas, the scaled edge token,
    /// S = softmax(MLP([Z; d])) on the interaction graph with L_cut + 0.5·L_conf. Every switch
    /// of design §13 off; the rest of the config is kept.
    pub fn paper_reading(self) -> Self {
        self.with_position_scale(1.0)
            .with_ego_heading(false)
            .with_agent_features(false)
            .with_decoder_heading(false)
            .with_motion_prior(false)
            .with_edge_token(EdgeToken::Scaled)
            .with_community_loss(CommunityLoss::Paper)
            .with_community_graph(CommunityGraph::Interaction)
            .with_community_log_degree(false)
            .with_community_message_passing(false)
            .with_community_assignment(CommunityAssignment::Mlp)
            .with_neighbourhood(false)
    }

    /// The residuals the anchors are fitted to (`local_i(Y_i) − CV_i` of every real agent, in
    /// the frame this model decodes in), from full windows `[B, N, T_obs + T', 2]`.
    pub fn future_residuals(&self, positions: Tensor<4>, mask: Tensor<2, Bool>) -> Vec<f32> {
        crate::anchors::future_residuals(
            positions,
            mask,
            self.t_obs,
            self.heading_min_step,
            self.decoder_heading,
        )
    }

    /// Features per agent and step the embedding reads.
    pub fn d_input(&self) -> usize {
        if self.agent_features { 8 } else { 4 }
    }

    /// The ablation "minimal": graph + embedding + decoder only.
    pub fn minimal(self) -> Self {
        self.with_global_scan(false)
            .with_community(false)
            .with_triplet(false)
            .with_neighbourhood(false)
    }

    /// The mixer configuration every Mamba block uses.
    pub fn mamba(&self) -> MambaConfig {
        MambaConfig::new(self.d_model)
            .with_d_state(self.d_state)
            .with_d_conv(self.d_conv)
            .with_expand(self.expand)
            .with_scan(self.scan)
            .with_fused_mixer(self.fused_mixer)
    }

    /// Whether the model mixes agents at every step with `g` (`global_scan` on and
    /// `global_interaction` set to `g`).
    pub fn mixes_agents_by(&self, g: GlobalInteraction) -> bool {
        self.global_scan && self.global_interaction == g
    }

    /// Analytic floating-point operations of the Mamba mixers in one forward over a batch of one
    /// scene with `n_agents` agents ([`MambaConfig::forward_flops`] per call,
    /// [`MambaConfig::cycle_forward_flops`] per Cycle Mamba layer): each triplet branch's Cycle
    /// Mamba layers (temporal over the 2T cycle, egocentric and goal-centric over 2(T + 1)),
    /// the global scan over the agents at each step (`eval_orderings` times at
    /// eval) and the neighbourhood scan over each agent's k neighbours. These are the bulk of
    /// the model's arithmetic; the embedding, graph, community encoder, gate, attention
    /// baseline and decoder are not counted.
    pub fn mixer_flops(&self, n_agents: usize) -> u64 {
        let m = self.mamba();
        let t = self.t_obs;
        let triplet = if self.triplet {
            self.triplet_layers as u64
                * (m.cycle_forward_flops(n_agents, t) + 2 * m.cycle_forward_flops(n_agents, t + 1))
        } else {
            0
        };
        let global = if self.mixes_agents_by(GlobalInteraction::Scan) {
            self.eval_orderings.max(1) as u64 * m.forward_flops(t, n_agents)
        } else {
            0
        };
        let scans_neighbours =
            self.neighbourhood && self.neighbourhood_mixer == NeighbourMixer::Scan;
        let neighbourhood = if scans_neighbours && n_agents > 1 {
            m.forward_flops(n_agents, self.neighbourhood_k)
        } else {
            0
        };
        triplet + global + neighbourhood
    }

    /// Checks sizes; the message names the offending field.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            ("d_model", self.d_model),
            ("d_embed", self.d_embed),
            ("d_state", self.d_state),
            ("expand", self.expand),
            ("modes", self.modes),
            ("decoder_hidden", self.decoder_hidden),
            ("t_obs", self.t_obs),
            ("t_pred", self.t_pred),
            ("max_communities", self.max_communities),
            ("eval_orderings", self.eval_orderings),
            ("goal_steps", self.goal_steps),
            ("graph.top_k", self.graph.top_k),
            ("attention_heads", self.attention_heads),
            ("neighbourhood_k", self.neighbourhood_k),
        ];
        if let Some((name, _)) = positive.iter().find(|(_, v)| *v == 0) {
            return Err(format!("model.{name} must be at least 1"));
        }
        if self.d_conv < 2 {
            return Err("model.d_conv must be at least 2".into());
        }
        if self.global_interaction == GlobalInteraction::Attention
            && !self.d_model.is_multiple_of(self.attention_heads)
        {
            return Err(format!(
                "model.attention_heads ({}) must divide model.d_model ({})",
                self.attention_heads, self.d_model
            ));
        }
        // The experiment-only settings, where the crate is built without them.
        #[cfg(not(feature = "experiments"))]
        {
            if self.mixes_agents_by(GlobalInteraction::Attention) {
                return Err("model.global_interaction = \"attention\" is the latency \
                            baseline, built with sgm-model's `experiments` feature only"
                    .into());
            }
            if self.eval_orderings > 1 {
                return Err(format!(
                    "model.eval_orderings = {}: averaging orderings at evaluation is built \
                     with sgm-model's `experiments` feature only",
                    self.eval_orderings
                ));
            }
        }
        if self.triplet && self.triplet_layers == 0 {
            return Err("model.triplet_layers must be at least 1 when the triplet is on".into());
        }
        // Sizes far beyond any model this project trains are refused as a damaged or hostile
        // config rather than allocated (d_model 100000 would ask for tens of GiB).
        let limits = [
            ("d_model", self.d_model, 8192),
            ("d_embed", self.d_embed, 8192),
            ("d_state", self.d_state, 1024),
            ("d_conv", self.d_conv, 64),
            ("expand", self.expand, 16),
            ("modes", self.modes, 1024),
            ("decoder_hidden", self.decoder_hidden, 16384),
            ("t_obs", self.t_obs, 4096),
            ("t_pred", self.t_pred, 4096),
            ("max_communities", self.max_communities, 1024),
            ("eval_orderings", self.eval_orderings, 1024),
            ("goal_steps", self.goal_steps, 4096),
            ("triplet_layers", self.triplet_layers, 64),
            ("attention_heads", self.attention_heads, 256),
            ("graph.top_k", self.graph.top_k, 1 << 20),
            ("neighbourhood_k", self.neighbourhood_k, 1024),
        ];
        if let Some((name, v, max)) = limits.iter().find(|(_, v, max)| v > max) {
            return Err(format!(
                "model.{name} is {v}, above the largest supported ({max})"
            ));
        }
        if self.d_model * self.expand > 32768 {
            return Err(format!(
                "model.d_model × model.expand is {}, above the largest supported (32768)",
                self.d_model * self.expand
            ));
        }
        positive_f32("model.dt", self.dt)?;
        positive_f32("model.position_scale", self.position_scale)?;
        non_negative_f32(
            "model.community_orthogonality",
            self.community_orthogonality,
        )?;
        non_negative_f32("model.community_collapse", self.community_collapse)?;
        positive_f32("model.community_init_scale", self.community_init_scale)?;
        positive_f32("model.community_temperature", self.community_temperature)?;
        positive_f32(
            "model.community_affinity.sigma_d",
            self.community_affinity.sigma_d,
        )?;
        positive_f32(
            "model.community_affinity.sigma_v",
            self.community_affinity.sigma_v,
        )?;
        non_negative_f32(
            "model.community_affinity.moving_speed",
            self.community_affinity.moving_speed,
        )?;
        let floor = self.community_affinity.floor;
        if !(0.0..1.0).contains(&floor) {
            return Err(format!(
                "model.community_affinity.floor must be in [0, 1) (the kernel's values lie in \
                 [0, 1]), got {floor}"
            ));
        }
        self.community_kmeans.validate("model.community_kmeans")?;
        non_negative_f32("model.heading_min_step", self.heading_min_step)?;
        non_negative_f32("model.anchor_max_speed", self.anchor_max_speed)?;
        non_negative_f32("model.perm_noise", self.perm_noise)?;
        self.graph.validate()
    }

    /// Builds the model (panics only on a config that [`validate`](Self::validate) rejects).
    pub fn init(&self, device: &Device) -> Sgm {
        if let Err(e) = self.validate() {
            panic!("invalid SgmConfig: {e}");
        }
        let d = self.d_model;
        let mamba = self.mamba();
        Sgm {
            graph: self.graph.init(),
            embed: EmbeddingConfig::new(self.d_embed, d)
                .with_d_input(self.d_input())
                .init(device),
            community: self.community.then(|| {
                CommunityEncoderConfig::new(d)
                    .with_max_communities(self.max_communities)
                    .with_orthogonality(self.community_orthogonality)
                    .with_loss(self.community_loss)
                    .with_collapse(self.community_collapse)
                    .with_graph(self.community_graph)
                    .with_affinity(self.community_affinity.clone())
                    .with_log_degree(self.community_log_degree)
                    .with_message_passing(self.community_message_passing)
                    .with_init_scale(self.community_init_scale)
                    .with_temperature(self.community_temperature)
                    .with_assignment(self.community_assignment)
                    .with_kmeans(self.community_kmeans.clone())
                    .init(device)
            }),
            prioritizer: NodePrioritizerConfig::new()
                .with_perm_noise(self.perm_noise)
                .init(),
            triplet: self.triplet.then(|| {
                SocialTripletConfig::new(mamba.clone())
                    .with_layers(self.triplet_layers)
                    .with_goal_steps(self.goal_steps)
                    .with_edge_token(self.edge_token)
                    .init(device)
            }),
            gate: self.triplet.then(|| SocialGateConfig::new(d).init(device)),
            neighbourhood: self.neighbourhood.then(|| {
                NeighbourhoodEncoderConfig::new(mamba.clone())
                    .with_neighbours(self.neighbourhood_k)
                    .with_mixer(self.neighbourhood_mixer)
                    .with_position_scale(self.position_scale)
                    .init(device)
            }),
            social_in: self
                .neighbourhood
                .then(|| LinearConfig::new(d, d).init(device)),
            global_scan: self
                .mixes_agents_by(GlobalInteraction::Scan)
                .then(|| GlobalInteractionScanConfig::new(mamba.clone()).init(device)),
            #[cfg(feature = "experiments")]
            global_attention: self.mixes_agents_by(GlobalInteraction::Attention).then(|| {
                AgentAttentionConfig::new(d)
                    .with_heads(self.attention_heads)
                    .init(device)
            }),
            decoder: MultimodalDecoderConfig::new(d)
                .with_d_hidden(self.decoder_hidden)
                .with_modes(self.modes)
                .with_t_pred(self.t_pred)
                .with_communities(self.community.then_some(self.max_communities))
                .with_motion_prior(self.motion_prior)
                .with_social(self.neighbourhood)
                .with_d_motion(if self.agent_features {
                    4 * self.t_obs
                } else {
                    0
                })
                .init(device),
            dt: self.dt,
            position_scale: self.position_scale,
            ego_heading: self.ego_heading,
            agent_features: self.agent_features,
            decoder_heading: self.decoder_heading,
            heading_min_step: self.heading_min_step,
            ego_mode: self.ego,
            eval_orderings: self.eval_orderings,
        }
    }
}

/// A named starting point of [`SgmConfig`] (`preset = "..."` in a training config's
/// `[model]` table).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    /// The paper as written ([`SgmConfig::paper`]).
    Paper,
    /// This project's model at the paper's sizes ([`SgmConfig::new`]); the default.
    #[default]
    Sgm,
    /// This project's model at CPU size ([`SgmConfig::cpu`]).
    Cpu,
}

impl Preset {
    /// Every preset, in the order the docs list them.
    pub const ALL: [Preset; 3] = [Preset::Paper, Preset::Sgm, Preset::Cpu];

    /// The name a config file gives it.
    pub fn name(self) -> &'static str {
        match self {
            Preset::Paper => "paper",
            Preset::Sgm => "sgm",
            Preset::Cpu => "cpu",
        }
    }

    /// Its configuration (T_obs, T_pred and dt at their defaults: the data sets them).
    pub fn config(self) -> SgmConfig {
        match self {
            Preset::Paper => SgmConfig::paper(),
            Preset::Sgm => SgmConfig::new(),
            Preset::Cpu => SgmConfig::cpu(),
        }
    }
}

impl std::str::FromStr for Preset {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| format!("unknown preset {s:?}: expected \"paper\", \"sgm\" or \"cpu\""))
    }
}

/// A key laid over an [`SgmConfig`] that it does not have, or a value the key cannot take.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct KeyError {
    /// The key's path, dotted where the config nests (`community_kmeans.radius`).
    pub path: String,
    /// What is wrong with it.
    pub message: String,
}

impl std::fmt::Display for KeyError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "model.{}: {}", self.path, self.message)
    }
}

impl std::error::Error for KeyError {}

/// Key tables: a TOML or JSON object of field names to values.
pub type Keys = serde_json::Map<String, serde_json::Value>;

impl SgmConfig {
    /// This config with `keys` laid over it, one field per key and a nested table for a nested
    /// config (`community_kmeans = { radius = 2.0 }` sets one field of it and keeps the rest).
    /// A key the config does not have is an error naming it and the nearest key it has; a
    /// value of the wrong type is an error naming its path. The result is not validated
    /// ([`validate`](Self::validate) is).
    pub fn with_keys(&self, keys: &Keys) -> Result<Self, KeyError> {
        let mut base = self.to_keys();
        overlay(&mut base, keys, "")?;
        serde_path_to_error::deserialize(serde_json::Value::Object(base)).map_err(|e| KeyError {
            path: e.path().to_string(),
            message: e.inner().to_string(),
        })
    }

    /// The config as a key table (what [`with_keys`](Self::with_keys) reads).
    pub fn to_keys(&self) -> Keys {
        match serde_json::to_value(self).expect("an SgmConfig serialises to JSON") {
            serde_json::Value::Object(map) => map,
            _ => unreachable!("an SgmConfig serialises to a JSON object"),
        }
    }
}

/// Lays `keys` over `base` key by key, recursing into nested tables; `prefix` is the path of
/// `base` (empty at the top).
fn overlay(base: &mut Keys, keys: &Keys, prefix: &str) -> Result<(), KeyError> {
    for (key, value) in keys {
        let path = if prefix.is_empty() {
            key.clone()
        } else {
            format!("{prefix}.{key}")
        };
        let Some(slot) = base.get_mut(key) else {
            let nearest = base
                .keys()
                .map(|k| (strsim::jaro_winkler(k, key), k))
                .max_by(|a, b| a.0.total_cmp(&b.0))
                .filter(|(score, _)| *score > 0.8);
            let message = match nearest {
                Some((_, k)) => format!("unknown key (did you mean `{k}`?)"),
                None => "unknown key".to_string(),
            };
            return Err(KeyError { path, message });
        };
        match (slot, value) {
            (serde_json::Value::Object(inner), serde_json::Value::Object(value)) => {
                overlay(inner, value, &path)?
            }
            (serde_json::Value::Object(_), _) => {
                return Err(KeyError {
                    path,
                    message: "expected a table of its keys".into(),
                });
            }
            (slot, value) => *slot = value.clone(),
        }
    }
    Ok(())
}

/// `v` is a positive number that stays positive and finite in the f32 the tensors use (1e-300
/// is positive as f64 and 0 as f32, 1e39 is finite as f64 and inf as f32).
pub(crate) fn positive_f32(name: &str, v: f64) -> Result<(), String> {
    if v.is_finite() && v > 0.0 && (v as f32).is_finite() && (v as f32) >= f32::MIN_POSITIVE {
        Ok(())
    } else {
        Err(format!(
            "{name} must be a positive number (in f32 range), got {v}"
        ))
    }
}

/// `v` is ≥ 0 and finite in f32.
pub(crate) fn non_negative_f32(name: &str, v: f64) -> Result<(), String> {
    if v >= 0.0 && (v as f32).is_finite() {
        Ok(())
    } else {
        Err(format!("{name} must be ≥ 0 (in f32 range), got {v}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validation_names_the_field() {
        assert!(SgmConfig::paper().validate().is_ok());
        let e = SgmConfig::cpu().with_modes(0).validate().unwrap_err();
        assert!(e.contains("model.modes"), "{e}");
        let e = SgmConfig::cpu().with_dt(-1.0).validate().unwrap_err();
        assert!(e.contains("model.dt"), "{e}");
    }

    #[test]
    fn round_trips_through_json() {
        let cfg = SgmConfig::cpu().minimal().with_ego(EgoMode::MostCentral);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("model_config.json");
        cfg.save(&path).unwrap();
        let back = SgmConfig::load(&path).unwrap();
        assert_eq!(back.d_model, 64);
        assert!(!back.community && !back.triplet && !back.global_scan);
        assert_eq!(back.ego, EgoMode::MostCentral);
    }

    #[test]
    fn mixer_flops_count_every_mixer_call() {
        let cfg = SgmConfig::new();
        let m = cfg.mamba();
        let (n, t) = (50, cfg.t_obs);
        // Two layers × (temporal over the 2T cycle + two branches over 2(T + 1), in_proj and
        // out_proj over half of each) + the global scan + the
        // neighbourhood scan over k = 8 neighbours per agent.
        let want = 2 * (m.cycle_forward_flops(n, t) + 2 * m.cycle_forward_flops(n, t + 1))
            + m.forward_flops(t, n)
            + m.forward_flops(n, 8);
        assert_eq!(cfg.mixer_flops(n), want);
        assert_eq!(cfg.clone().minimal().mixer_flops(n), 0);
        let attention = cfg.with_global_interaction(GlobalInteraction::Attention);
        assert_eq!(attention.mixer_flops(n), want - m.forward_flops(t, n));
    }
}
