//! [`SgmConfig`]: the model's configuration, nested by module, its presets, the keys a config
//! file lays over a preset (old flat keys included), and its validation.
//!
//! Each module's settings and switch live in that module's own config, which `SgmConfig` holds
//! as a table: `mamba` (every Mamba mixer; its `d_model` is the model width d), `graph`,
//! `prioritizer`, `community`, `triplet`, `neighbourhood`, `global_scan` and `decoder`. The
//! model-wide settings (the embedding width, the horizon, the frames) sit at the top.
//! [`Sgm::init`](crate::Sgm) builds the model from it (model.rs).
//!
//! Presets ([`Preset`]): [`SgmConfig::paper`] is the paper as written, Sec. IV-B's base
//! configuration (d 256, d_state 16, d_conv 4, expand 2, 2 Cycle Mamba layers per branch, K 20)
//! with the literal reading of every ambiguous part; [`SgmConfig::new`] (`"sgm"`) is this
//! project's model at those sizes, with the departures of design §13 and the neighbourhood;
//! [`SgmConfig::cpu`] is that model small enough to train on two CPU cores. The switches
//! `global_scan.enabled`, `community.enabled` and `triplet.enabled` reproduce the paper's module
//! ablation (Table "Module ablation"), and [`SgmConfig::minimal`] is graph + embedding +
//! decoder only.
//!
//! A training config's `[model]` table and a checkpoint's `model_config.json` are laid over a
//! preset key by key, old flat keys included ([`SgmConfig::with_keys`], keys.rs).

use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::community::CommunityEncoderConfig;
use crate::decoder::MultimodalDecoderConfig;
use crate::global_scan::{GlobalInteraction, GlobalInteractionScanConfig};
use crate::graph::InteractionGraphConfig;
use crate::mamba::MambaConfig;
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

/// Configuration of the whole [`Sgm`](crate::Sgm) model, one table per module.
#[derive(Config, Debug)]
pub struct SgmConfig {
    /// Every Mamba mixer of the model (the triplet's Cycle Mamba layers, the neighbourhood scan
    /// and the global scan); its `d_model` is the model width d.
    #[config(default = "MambaConfig::new(256)")]
    pub mamba: MambaConfig,
    /// Embedding width d_e (the paper does not give it).
    #[config(default = 64)]
    pub d_embed: usize,
    /// Observed steps T_obs.
    #[config(default = 8)]
    pub t_obs: usize,
    /// Predicted steps T_pred.
    #[config(default = 12)]
    pub t_pred: usize,
    /// Seconds per step when the input gives none (ETH/UCY: 0.4).
    #[config(default = 0.4)]
    pub dt: f64,
    /// The interaction graph's edge-weight constants.
    #[config(default = "InteractionGraphConfig::new()")]
    pub graph: InteractionGraphConfig,
    /// Node prioritisation: the permutation noise, and the orderings averaged at evaluation.
    #[config(default = "NodePrioritizerConfig::new()")]
    pub prioritizer: NodePrioritizerConfig,
    /// Community-aware encoding, with its switch.
    #[config(default = "CommunityEncoderConfig::new()")]
    pub community: CommunityEncoderConfig,
    /// The social triplet (and its gate), with its switch.
    #[config(default = "SocialTripletConfig::new()")]
    pub triplet: SocialTripletConfig,
    /// Each agent's neighbourhood context from its own graph neighbours, added to the features
    /// before the triplet and read by the decoder ([`crate::neighbourhood`]), with its switch.
    #[config(default = "NeighbourhoodEncoderConfig::new()")]
    pub neighbourhood: NeighbourhoodEncoderConfig,
    /// The global interaction across agents at every step, with its switch.
    #[config(default = "GlobalInteractionScanConfig::new()")]
    pub global_scan: GlobalInteractionScanConfig,
    /// The multimodal decoder: K, its heads, the motion prior and its frame.
    #[config(default = "MultimodalDecoderConfig::new()")]
    pub decoder: MultimodalDecoderConfig,
    /// Ego choice.
    #[config(default = "EgoMode::Robot")]
    pub ego: EgoMode,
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
        let mut c = Self::new().with_d_model(64).with_d_embed(32);
        c.triplet.layers = 1;
        c.decoder.d_hidden = 64;
        c
    }

    /// The CPU model shrunk to d 16 (d_e 8, d_state 4, K 3, head width 8, 3 community slots),
    /// which builds and runs in milliseconds: the model of this workspace's tests and doc
    /// examples, not a model to train.
    pub fn tiny() -> Self {
        let mut c = Self::cpu().with_d_model(16).with_d_embed(8);
        c.mamba.d_state = 4;
        c.decoder.modes = 3;
        c.decoder.d_hidden = 8;
        c.community.max_communities = 3;
        c
    }

    /// The literal reading of the paper's frames, decoder and communities (design §1, §6, §7,
    /// §8): raw meters in world axes, `[p̄, v]` only, cumsum of deltas, the scaled edge token,
    /// S = softmax(MLP([Z; d])) on the interaction graph with L_cut + 0.5·L_conf. Every switch
    /// of design §13 off; the rest of the config is kept.
    pub fn paper_reading(mut self) -> Self {
        self.position_scale = 1.0;
        self.ego_heading = false;
        self.agent_features = false;
        self.decoder = self.decoder.paper_reading();
        self.triplet.edge_token = EdgeToken::Scaled;
        self.community = self.community.paper_reading();
        self.neighbourhood.enabled = false;
        self
    }

    /// The ablation "minimal": graph + embedding + decoder only.
    pub fn minimal(mut self) -> Self {
        self.global_scan.enabled = false;
        self.community.enabled = false;
        self.triplet.enabled = false;
        self.neighbourhood.enabled = false;
        self
    }

    /// This config changed by `edit`, for builder chains over the nested tables:
    /// `SgmConfig::cpu().edited(|c| c.triplet.enabled = false)`.
    pub fn edited(mut self, edit: impl FnOnce(&mut Self)) -> Self {
        edit(&mut self);
        self
    }

    /// Model width d (the mixers' `d_model`).
    pub fn d_model(&self) -> usize {
        self.mamba.d_model
    }

    /// This config with model width `d`.
    pub fn with_d_model(mut self, d: usize) -> Self {
        self.mamba.d_model = d;
        self
    }

    /// Modes K.
    pub fn modes(&self) -> usize {
        self.decoder.modes
    }

    /// Features per agent and step the embedding reads.
    pub fn d_input(&self) -> usize {
        if self.agent_features { 8 } else { 4 }
    }

    /// The residuals the anchors are fitted to (`local_i(Y_i) − CV_i` of every real agent, in
    /// the frame this model decodes in), from full windows `[B, N, T_obs + T', 2]`.
    pub fn future_residuals(&self, positions: Tensor<4>, mask: Tensor<2, Bool>) -> Vec<f32> {
        crate::anchors::future_residuals(
            positions,
            mask,
            self.t_obs,
            self.heading_min_step,
            self.decoder.heading,
        )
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
        let m = &self.mamba;
        let t = self.t_obs;
        let triplet = if self.triplet.enabled {
            self.triplet.layers as u64
                * (m.cycle_forward_flops(n_agents, t) + 2 * m.cycle_forward_flops(n_agents, t + 1))
        } else {
            0
        };
        let global = if self.global_scan.mixes_agents_by(GlobalInteraction::Scan) {
            self.prioritizer.eval_orderings.max(1) as u64 * m.forward_flops(t, n_agents)
        } else {
            0
        };
        let nb = &self.neighbourhood;
        let neighbourhood = if nb.enabled && nb.mixer == NeighbourMixer::Scan && n_agents > 1 {
            m.forward_flops(n_agents, nb.neighbours)
        } else {
            0
        };
        triplet + global + neighbourhood
    }

    /// Checks sizes; the message names the offending key (`model.triplet.layers`).
    pub fn validate(&self) -> Result<(), String> {
        let (m, tr, c, g, nb, dec) = (
            &self.mamba,
            &self.triplet,
            &self.community,
            &self.global_scan,
            &self.neighbourhood,
            &self.decoder,
        );
        // Each size with the largest this project supports: sizes far beyond any model it
        // trains are refused as a damaged or hostile config rather than allocated (d_model
        // 100000 would ask for tens of GiB).
        let sizes = [
            ("mamba.d_model", m.d_model, 8192),
            ("d_embed", self.d_embed, 8192),
            ("mamba.d_state", m.d_state, 1024),
            ("mamba.expand", m.expand, 16),
            ("decoder.modes", dec.modes, 1024),
            ("decoder.d_hidden", dec.d_hidden, 16384),
            ("t_obs", self.t_obs, 4096),
            ("t_pred", self.t_pred, 4096),
            ("community.max_communities", c.max_communities, 1024),
            (
                "prioritizer.eval_orderings",
                self.prioritizer.eval_orderings,
                1024,
            ),
            ("triplet.goal_steps", tr.goal_steps, 4096),
            ("graph.top_k", self.graph.top_k, 1 << 20),
            ("global_scan.attention_heads", g.attention_heads, 256),
            ("neighbourhood.neighbours", nb.neighbours, 1024),
        ];
        if let Some((name, _, _)) = sizes.iter().find(|(_, v, _)| *v == 0) {
            return Err(format!("model.{name} must be at least 1"));
        }
        let limits = sizes.into_iter().chain([
            ("mamba.d_conv", m.d_conv, 64),
            ("triplet.layers", tr.layers, 64),
        ]);
        if let Some((name, v, max)) = limits.into_iter().find(|(_, v, max)| v > max) {
            return Err(format!(
                "model.{name} is {v}, above the largest supported ({max})"
            ));
        }
        if m.d_conv < 2 {
            return Err("model.mamba.d_conv must be at least 2".into());
        }
        if m.d_model * m.expand > 32768 {
            return Err(format!(
                "model.mamba.d_model × model.mamba.expand is {}, above the largest supported \
                 (32768)",
                m.d_model * m.expand
            ));
        }
        if g.interaction == GlobalInteraction::Attention
            && !m.d_model.is_multiple_of(g.attention_heads)
        {
            return Err(format!(
                "model.global_scan.attention_heads ({}) must divide model.mamba.d_model ({})",
                g.attention_heads, m.d_model
            ));
        }
        // The experiment-only settings, where the crate is built without them.
        #[cfg(not(feature = "experiments"))]
        {
            if g.mixes_agents_by(GlobalInteraction::Attention) {
                return Err(
                    "model.global_scan.interaction = \"attention\" is the latency \
                            baseline, built with sgm-model's `experiments` feature only"
                        .into(),
                );
            }
            if self.prioritizer.eval_orderings > 1 {
                return Err(format!(
                    "model.prioritizer.eval_orderings = {}: averaging orderings at evaluation \
                     is built with sgm-model's `experiments` feature only",
                    self.prioritizer.eval_orderings
                ));
            }
        }
        if tr.enabled && tr.layers == 0 {
            return Err("model.triplet.layers must be at least 1 when the triplet is on".into());
        }
        positive_f32("model.dt", self.dt)?;
        positive_f32("model.position_scale", self.position_scale)?;
        c.validate("model.community")?;
        non_negative_f32("model.heading_min_step", self.heading_min_step)?;
        non_negative_f32("model.decoder.anchor_max_speed", dec.anchor_max_speed)?;
        non_negative_f32("model.prioritizer.perm_noise", self.prioritizer.perm_noise)?;
        self.graph.validate()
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
        let mut c = SgmConfig::cpu();
        c.decoder.modes = 0;
        let e = c.validate().unwrap_err();
        assert!(e.contains("model.decoder.modes"), "{e}");
        let e = SgmConfig::cpu().with_dt(-1.0).validate().unwrap_err();
        assert!(e.contains("model.dt"), "{e}");
        let mut c = SgmConfig::cpu();
        c.community.affinity.floor = 1.0;
        let e = c.validate().unwrap_err();
        assert!(e.starts_with("model.community.affinity.floor"), "{e}");
    }

    #[test]
    fn round_trips_through_json() {
        let cfg = SgmConfig::cpu().minimal().with_ego(EgoMode::MostCentral);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("model_config.json");
        cfg.save(&path).unwrap();
        let back = SgmConfig::load(&path).unwrap();
        assert_eq!(back.d_model(), 64);
        assert!(!back.community.enabled && !back.triplet.enabled && !back.global_scan.enabled);
        assert_eq!(back.ego, EgoMode::MostCentral);
        assert_eq!(back.to_keys(), cfg.to_keys());
    }

    #[test]
    fn mixer_flops_count_every_mixer_call() {
        let cfg = SgmConfig::new();
        let m = cfg.mamba.clone();
        let (n, t) = (50, cfg.t_obs);
        // Two layers × (temporal over the 2T cycle + two branches over 2(T + 1), in_proj and
        // out_proj over half of each) + the global scan + the
        // neighbourhood scan over k = 8 neighbours per agent.
        let want = 2 * (m.cycle_forward_flops(n, t) + 2 * m.cycle_forward_flops(n, t + 1))
            + m.forward_flops(t, n)
            + m.forward_flops(n, 8);
        assert_eq!(cfg.mixer_flops(n), want);
        assert_eq!(cfg.clone().minimal().mixer_flops(n), 0);
        let mut attention = cfg;
        attention.global_scan.interaction = GlobalInteraction::Attention;
        assert_eq!(attention.mixer_flops(n), want - m.forward_flops(t, n));
    }
}
