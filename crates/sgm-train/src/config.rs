//! The training config file: `[data]` (sgm-data's [`DatasetConfig`]), `[model]` (a preset plus
//! overrides of any [`SgmConfig`] size or switch) and `[train]` (optimisation). Unknown keys and
//! bad values are errors that name the key (`configs/README.md` lists every key).
//!
//! ```toml
//! [data]
//! dataset = "eth_ucy"
//! scene = "hotel"
//!
//! [model]
//! preset = "paper"        # or "cpu"
//! # d_model = 128 ...     any override
//!
//! [train]
//! epochs = 100
//! ```

use std::path::Path;

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};
use sgm_data::DatasetConfig;
use sgm_model::{
    CommunityAssignment, CommunityGraph, CommunityLoss, EdgeToken, EgoMode, GlobalInteraction,
    LossConfig, NeighbourMixer, ProbTarget, ScanKind, SgmConfig,
};

/// A whole config file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainFile {
    /// Data source.
    pub data: DatasetConfig,
    /// Model preset and overrides.
    #[serde(default)]
    pub model: ModelSection,
    /// Optimisation.
    #[serde(default)]
    pub train: TrainConfig,
}

/// Named model presets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    /// `SgmConfig::paper()`: d 256, 2 Cycle Mamba layers per branch, K 20.
    #[default]
    Paper,
    /// `SgmConfig::cpu()`: d 64, 1 layer per branch.
    Cpu,
}

/// `[model]`: a preset and optional overrides (each an [`SgmConfig`] field).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(missing_docs)]
pub struct ModelSection {
    #[serde(default)]
    pub preset: Preset,
    pub d_model: Option<usize>,
    pub d_embed: Option<usize>,
    pub d_state: Option<usize>,
    pub d_conv: Option<usize>,
    pub expand: Option<usize>,
    pub triplet_layers: Option<usize>,
    pub goal_steps: Option<usize>,
    pub modes: Option<usize>,
    pub decoder_hidden: Option<usize>,
    pub max_communities: Option<usize>,
    pub community_orthogonality: Option<f64>,
    /// `paper` (L_cut + 0.5 L_conf) or `dmon` (modularity + collapse regulariser).
    pub community_loss: Option<String>,
    pub community_collapse: Option<f64>,
    /// `interaction` (the paper's reading) or `affinity` (the group-affinity graph).
    pub community_graph: Option<String>,
    /// σ_d (m) of the group-affinity graph.
    pub community_sigma_d: Option<f64>,
    /// σ_v (m/s) of the group-affinity graph.
    pub community_sigma_v: Option<f64>,
    /// θ, the edge floor of the group-affinity graph (edges below it dropped).
    pub community_affinity_floor: Option<f64>,
    /// `mlp` (per-slot logits, the paper's) or `kmeans` (soft k-means; design §13).
    pub community_assignment: Option<String>,
    /// r (m): soft k-means opens a community only this far from every other's seed.
    pub community_kmeans_radius: Option<f64>,
    /// σ (m) of the soft k-means assignments.
    pub community_kmeans_bandwidth: Option<f64>,
    /// w_v (s): soft k-means' velocity weight.
    pub community_kmeans_velocity_weight: Option<f64>,
    pub community_log_degree: Option<bool>,
    pub community_message_passing: Option<bool>,
    pub community_init_scale: Option<f64>,
    pub community_temperature: Option<f64>,
    /// `robot` or `most_central`.
    pub ego: Option<String>,
    pub perm_noise: Option<f64>,
    pub eval_orderings: Option<usize>,
    pub global_scan: Option<bool>,
    pub community: Option<bool>,
    pub triplet: Option<bool>,
    /// Each agent's neighbourhood context (off: the paper's channels only).
    pub neighbourhood: Option<bool>,
    /// Neighbours each agent reads (default 8).
    pub neighbourhood_k: Option<usize>,
    /// `scan` (default: a Mamba pass over the neighbours) or `pool` (mean and max).
    pub neighbourhood_mixer: Option<String>,
    /// `fused` (default), `sequential` or `prefix`.
    pub scan: Option<String>,
    /// `scan` (the paper) or `attention` (the latency baseline).
    pub global_interaction: Option<String>,
    pub attention_heads: Option<usize>,
    /// Ablation "minimal": graph + embedding + decoder only.
    pub minimal: Option<bool>,
    /// Every switch of design §13 off (`SgmConfig::paper_reading`), before the keys below.
    pub paper_reading: Option<bool>,
    pub position_scale: Option<f64>,
    pub ego_heading: Option<bool>,
    pub agent_features: Option<bool>,
    pub decoder_heading: Option<bool>,
    pub motion_prior: Option<bool>,
    /// m/s: the anchors are fitted on the agents within it of constant velocity (0: all).
    pub anchor_max_speed: Option<f64>,
    /// `feature` (default) or `scaled` (the paper's w·z).
    pub edge_token: Option<String>,
    pub heading_min_step: Option<f64>,
}

impl ModelSection {
    /// The model config for windows of `t_obs` + `t_pred` steps of `dt` seconds.
    pub fn resolve(&self, t_obs: usize, t_pred: usize, dt: f64) -> Result<SgmConfig> {
        let mut c = match self.preset {
            Preset::Paper => SgmConfig::paper(),
            Preset::Cpu => SgmConfig::cpu(),
        };
        c.t_obs = t_obs;
        c.t_pred = t_pred;
        c.dt = dt;
        if self.paper_reading == Some(true) {
            c = c.paper_reading();
        }
        // `set!(key, ...)` for keys named as their field, `set!(key => field.path, ...)` for
        // keys that set a nested field.
        macro_rules! set {
            ($($f:ident),*) => { $( if let Some(v) = self.$f { c.$f = v; } )* };
            ($($f:ident => $($path:ident).+),*) => {
                $( if let Some(v) = self.$f { c.$($path).+ = v; } )*
            };
        }
        set!(
            d_model,
            d_embed,
            d_state,
            d_conv,
            expand,
            triplet_layers,
            goal_steps,
            modes
        );
        set!(
            decoder_hidden,
            attention_heads,
            max_communities,
            community_orthogonality,
            community_collapse,
            community_log_degree,
            community_message_passing,
            community_init_scale,
            community_temperature,
            perm_noise,
            eval_orderings,
            global_scan,
            community,
            triplet,
            neighbourhood,
            neighbourhood_k,
            position_scale,
            ego_heading,
            agent_features,
            decoder_heading,
            motion_prior,
            anchor_max_speed,
            heading_min_step
        );
        use CommunityGraph::{Affinity, Interaction};
        use CommunityLoss::{Dmon, Paper};
        use EdgeToken::{Feature, Scaled};
        use GlobalInteraction::{Attention, Scan};
        use ScanKind::{Fused, Prefix, Sequential};
        let edge_token = [("feature", Feature), ("scaled", Scaled)];
        choose(
            &mut c.edge_token,
            "edge_token",
            &self.edge_token,
            &edge_token,
        )?;
        let loss = [("paper", Paper), ("dmon", Dmon)];
        choose(
            &mut c.community_loss,
            "community_loss",
            &self.community_loss,
            &loss,
        )?;
        let graph = [("interaction", Interaction), ("affinity", Affinity)];
        choose(
            &mut c.community_graph,
            "community_graph",
            &self.community_graph,
            &graph,
        )?;
        set!(
            community_sigma_d => community_affinity.sigma_d,
            community_sigma_v => community_affinity.sigma_v,
            community_affinity_floor => community_affinity.floor,
            community_kmeans_radius => community_kmeans.radius,
            community_kmeans_bandwidth => community_kmeans.bandwidth,
            community_kmeans_velocity_weight => community_kmeans.velocity_weight
        );
        let assignment = [
            ("mlp", CommunityAssignment::Mlp),
            ("kmeans", CommunityAssignment::KMeans),
        ];
        choose(
            &mut c.community_assignment,
            "community_assignment",
            &self.community_assignment,
            &assignment,
        )?;
        let ego = [
            ("robot", EgoMode::Robot),
            ("most_central", EgoMode::MostCentral),
        ];
        choose(&mut c.ego, "ego", &self.ego, &ego)?;
        let scan = [
            ("fused", Fused),
            ("sequential", Sequential),
            ("prefix", Prefix),
        ];
        choose(&mut c.scan, "scan", &self.scan, &scan)?;
        let neighbour_mixer = [
            ("scan", NeighbourMixer::Scan),
            ("pool", NeighbourMixer::Pool),
        ];
        choose(
            &mut c.neighbourhood_mixer,
            "neighbourhood_mixer",
            &self.neighbourhood_mixer,
            &neighbour_mixer,
        )?;
        let mixer = [("scan", Scan), ("attention", Attention)];
        choose(
            &mut c.global_interaction,
            "global_interaction",
            &self.global_interaction,
            &mixer,
        )?;
        if self.minimal == Some(true) {
            c = c.minimal();
        }
        c.validate().map_err(anyhow::Error::msg)?;
        Ok(c)
    }
}

/// Sets `target` to the option named by `value`, when given, or fails naming `model.<key>` and
/// the accepted names (`expected "a", "b" or "c", found "x"`).
fn choose<T: Copy>(
    target: &mut T,
    key: &str,
    value: &Option<String>,
    options: &[(&str, T)],
) -> Result<()> {
    let Some(value) = value else { return Ok(()) };
    if let Some((_, v)) = options.iter().find(|(name, _)| name == value) {
        *target = *v;
        return Ok(());
    }
    let names: Vec<String> = options
        .iter()
        .map(|(name, _)| format!("{name:?}"))
        .collect();
    let (last, rest) = names.split_last().expect("at least one option");
    let expected = match rest {
        [] => last.clone(),
        _ => format!("{} or {last}", rest.join(", ")),
    };
    bail!("model.{key}: expected {expected}, found {value:?}")
}

/// `[train]`; defaults are the paper's (Sec. III-H-3, IV-B).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Epochs (paper: 100).
    pub epochs: usize,
    /// Scenes per batch (paper: 64).
    pub batch_size: usize,
    /// Peak learning rate (paper: 1e-4).
    pub lr: f64,
    /// Floor of the cosine (paper: 1e-6).
    pub min_lr: f64,
    /// Linear warmup, in epochs (paper: 5).
    pub warmup_epochs: f64,
    /// AdamW weight decay, none on `a_log` and `d` (paper: 1e-4).
    pub weight_decay: f64,
    /// AdamW β₁, β₂.
    pub betas: [f64; 2],
    /// Global gradient-norm clip (paper: 0.75).
    pub clip_norm: f64,
    /// Random rotation of training scenes about the origin.
    pub rotate: bool,
    /// Largest rotation, degrees each side (180: any orientation).
    pub max_angle_deg: f64,
    /// Random speed of training scenes: each is stretched about its centroid by a factor drawn
    /// log-uniformly in [min, max], which multiplies every velocity and distance (sgm-data's
    /// `augment`). Default [1, 1]: off. Not in the paper.
    pub speed_scale: [f64; 2],
    /// Seed of initialisation, shuffling, augmentation and permutation noise.
    pub seed: u64,
    /// Loss weights λ_ADE, λ_FDE, λ_prob, λ_comm.
    pub lambda_ade: f64,
    #[allow(missing_docs)]
    pub lambda_fde: f64,
    #[allow(missing_docs)]
    pub lambda_prob: f64,
    #[allow(missing_docs)]
    pub lambda_comm: f64,
    /// Target of the mode classifier: `soft` (softmax of −error/τ, default) or `hard` (the
    /// paper's one-hot on the best mode).
    pub prob_target: ProbTargetName,
    /// τ of the soft target, in model units (≈ m) of λ_ADE·ADE + λ_FDE·FDE.
    pub prob_temperature: f64,
    /// λ_top: weight of the most probable mode's own regression (λ_ADE·ADE + λ_FDE·FDE of the
    /// arg-max-π mode), which trains the forecast a robot takes as a point forecast. 0 (the
    /// paper, and the default): only the best-of-K winner is regressed.
    pub lambda_top: f64,
    /// Checkpoint selection on val: `best/` is the epoch with the lowest
    /// (minADE + minFDE)/2 + w·(ADE + FDE)/2, w this weight on the most probable mode
    /// (0: minADE/minFDE only).
    pub select_top1_weight: f64,
    /// Training windows per epoch, a fresh seeded draw each epoch (0: all of them). Short
    /// epochs validate more often, so `best/` is picked among more checkpoints.
    pub epoch_windows: usize,
    /// Batch scenes of similar agent counts (less padding, several times faster on CPU); off:
    /// uniformly random batches. Not in the paper, which does not say how it batches.
    pub bucket_by_agents: bool,
    /// Use at most this many training windows (a quick config's budget); `0`: all.
    pub max_train_windows: usize,
    /// Validate on at most this many val windows; `0`: all.
    pub max_val_windows: usize,
    /// Backend, unless `--device` says otherwise.
    pub device: String,
    /// Data-parallel shards on the CPU backends (ndarray, flex): each batch's scenes are split
    /// into this many parts whose losses and gradients run in parallel threads and are summed
    /// with each part's exact share of the loss's means, so the step is the whole batch's up to
    /// float rounding (default 2, this project's two-core machines; set it to the core count).
    /// A GPU device always runs one.
    pub shards: usize,
    /// `f32` (default) or `mixed_f16` (f16 forward/backward with f32 master weights and
    /// dynamic loss scaling; needs a backend with f16 arithmetic, e.g. wgpu on a GPU).
    pub precision: crate::step::Precision,
    /// After the last epoch, score `best/` on the test split and print the table (the test
    /// split is read only then). The offline default `configs/sim.toml` does.
    pub evaluate_test: bool,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            epochs: 100,
            batch_size: 64,
            lr: 1e-4,
            min_lr: 1e-6,
            warmup_epochs: 5.0,
            weight_decay: 1e-4,
            betas: [0.9, 0.999],
            clip_norm: 0.75,
            rotate: true,
            max_angle_deg: 180.0,
            speed_scale: [1.0, 1.0],
            seed: 42,
            lambda_ade: 1.0,
            lambda_fde: 1.0,
            lambda_prob: 0.1,
            lambda_comm: 0.05,
            prob_target: ProbTargetName::Soft,
            prob_temperature: 0.5,
            lambda_top: 0.0,
            select_top1_weight: 0.5,
            epoch_windows: 0,
            bucket_by_agents: true,
            max_train_windows: 0,
            max_val_windows: 0,
            device: "ndarray".into(),
            shards: 2,
            precision: crate::step::Precision::F32,
            evaluate_test: false,
        }
    }
}

impl TrainConfig {
    /// Checks values; the message names the key.
    pub fn validate(&self) -> Result<()> {
        if self.epochs == 0 {
            bail!("train.epochs must be at least 1");
        }
        if self.batch_size == 0 {
            bail!("train.batch_size must be at least 1");
        }
        if self.shards == 0 {
            bail!("train.shards must be at least 1 (1: no data parallelism)");
        }
        for (name, v) in [("lr", self.lr), ("clip_norm", self.clip_norm)] {
            if !(v.is_finite() && v > 0.0) {
                bail!("train.{name} must be a positive number, found {v}");
            }
        }
        for (name, v) in [
            ("min_lr", self.min_lr),
            ("warmup_epochs", self.warmup_epochs),
            ("weight_decay", self.weight_decay),
            ("max_angle_deg", self.max_angle_deg),
            ("lambda_ade", self.lambda_ade),
            ("lambda_fde", self.lambda_fde),
            ("lambda_prob", self.lambda_prob),
            ("lambda_comm", self.lambda_comm),
            ("lambda_top", self.lambda_top),
            ("select_top1_weight", self.select_top1_weight),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                bail!("train.{name} must be ≥ 0, found {v}");
            }
        }
        if self.min_lr > self.lr {
            bail!(
                "train.min_lr ({}) is above train.lr ({})",
                self.min_lr,
                self.lr
            );
        }
        if !(self.prob_temperature.is_finite() && self.prob_temperature > 0.0) {
            bail!(
                "train.prob_temperature must be a positive number, found {}",
                self.prob_temperature
            );
        }
        let [lo, hi] = self.speed_scale;
        if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= hi) {
            bail!("train.speed_scale must be [min, max] with 0 < min ≤ max, found [{lo}, {hi}]");
        }
        if self.betas.iter().any(|b| !(0.0..1.0).contains(b)) {
            bail!("train.betas must be in [0, 1), found {:?}", self.betas);
        }
        Ok(())
    }

    /// The loss weights.
    pub fn loss(&self) -> LossConfig {
        LossConfig::new()
            .with_lambda_ade(self.lambda_ade)
            .with_lambda_fde(self.lambda_fde)
            .with_lambda_prob(self.lambda_prob)
            .with_lambda_comm(self.lambda_comm)
            .with_prob_target(match self.prob_target {
                ProbTargetName::Soft => ProbTarget::Soft,
                ProbTargetName::Hard => ProbTarget::Hard,
            })
            .with_prob_temperature(self.prob_temperature)
            .with_lambda_top(self.lambda_top)
    }

    /// The checkpoint-selection score of val metrics (lower is better).
    pub fn selection_score(&self, val: &sgm_core::Metrics) -> f64 {
        (val.min_ade + val.min_fde) / 2.0 + self.select_top1_weight * (val.ade + val.fde) / 2.0
    }
}

/// `train.prob_target` as spelled in a config file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ProbTargetName {
    /// softmax(−error/τ) (design §13).
    #[default]
    Soft,
    /// One-hot on the best mode (the paper).
    Hard,
}

impl TrainFile {
    /// Parses TOML; `origin` names the file in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Self> {
        let file: TrainFile = toml::from_str(text).map_err(|e| anyhow::anyhow!("{origin}: {e}"))?;
        file.train.validate().with_context(|| origin.to_string())?;
        Ok(file)
    }

    /// Reads and parses a config file.
    pub fn load(path: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        Self::parse(&text, &path.display().to_string())
    }

    /// The resolved config as TOML (what a run directory keeps).
    pub fn to_toml(&self) -> Result<String> {
        Ok(toml::to_string(self)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str = "[data]\ndataset = \"eth_ucy\"\nscene = \"hotel\"\n";

    #[test]
    fn defaults_are_the_papers() {
        let f = TrainFile::parse(BASE, "x.toml").unwrap();
        assert_eq!(f.train.batch_size, 64);
        assert_eq!(f.train.clip_norm, 0.75);
        let m = f.model.resolve(8, 12, 0.4).unwrap();
        assert_eq!((m.d_model, m.modes, m.triplet_layers), (256, 20, 2));
    }

    #[test]
    fn unknown_keys_and_bad_values_name_the_key() {
        let e = TrainFile::parse(&format!("{BASE}[train]\nepochz = 3\n"), "x.toml").unwrap_err();
        assert!(format!("{e:#}").contains("epochz"), "{e:#}");
        let e = TrainFile::parse(&format!("{BASE}[model]\nd_modle = 3\n"), "x.toml").unwrap_err();
        assert!(format!("{e:#}").contains("d_modle"), "{e:#}");
        let e = TrainFile::parse(&format!("{BASE}[train]\nlr = -1.0\n"), "x.toml").unwrap_err();
        assert!(format!("{e:#}").contains("train.lr"), "{e:#}");
        for bad in ["[0.0, 2.0]", "[2.0, 1.0]", "[1.0, inf]"] {
            let e = TrainFile::parse(&format!("{BASE}[train]\nspeed_scale = {bad}\n"), "x.toml")
                .unwrap_err();
            assert!(
                format!("{e:#}").contains("train.speed_scale"),
                "{bad}: {e:#}"
            );
        }
        let f = TrainFile::parse(
            &format!("{BASE}[train]\nspeed_scale = [0.8, 3.0]\n"),
            "x.toml",
        )
        .unwrap();
        assert_eq!(f.train.speed_scale, [0.8, 3.0]);
        let e = TrainFile::parse(&format!("{BASE}[train]\nbatch_size = \"big\"\n"), "x.toml")
            .unwrap_err();
        assert!(format!("{e:#}").contains("batch_size"), "{e:#}");
        let e = TrainFile::parse(&format!("{BASE}[train]\nprecision = \"f8\"\n"), "x.toml")
            .unwrap_err();
        assert!(format!("{e:#}").contains("precision"), "{e:#}");
        let f = TrainFile::parse(
            &format!("{BASE}[train]\nprecision = \"mixed_f16\"\n"),
            "x.toml",
        )
        .unwrap();
        assert_eq!(f.train.precision, crate::step::Precision::MixedF16);
        let f = TrainFile::parse(&format!("{BASE}[model]\nmodes = 0\n"), "x.toml").unwrap();
        let e = f.model.resolve(8, 12, 0.4).unwrap_err();
        assert!(e.to_string().contains("model.modes"), "{e}");
        for (key, value) in [
            ("community_loss", "\"dmoon\""),
            ("community_graph", "\"groups\""),
            ("community_sigma_d", "0.0"),
            ("community_affinity_floor", "1.0"),
            ("community_assignment", "\"spectral\""),
            ("community_kmeans_radius", "-1.0"),
            ("community_init_scale", "-1.0"),
            ("community_collapse", "-0.1"),
            ("community_temperature", "0.0"),
            ("anchor_max_speed", "-3.0"),
        ] {
            let f =
                TrainFile::parse(&format!("{BASE}[model]\n{key} = {value}\n"), "x.toml").unwrap();
            let e = f.model.resolve(8, 12, 0.4).unwrap_err();
            let want = key
                .replace("community_sigma_d", "community_affinity.sigma_d")
                .replace("community_affinity_floor", "community_affinity.floor")
                .replace("community_kmeans_radius", "community_kmeans.radius");
            assert!(e.to_string().contains(&want), "{key}: {e}");
        }
        let e = TrainFile::parse(&format!("{BASE}[model]\nscan = \"fast\"\n"), "x.toml")
            .unwrap()
            .model
            .resolve(8, 12, 0.4)
            .unwrap_err();
        assert_eq!(
            e.to_string(),
            "model.scan: expected \"fused\", \"sequential\" or \"prefix\", found \"fast\""
        );
        let e = TrainFile::parse(&format!("{BASE}[model]\nego = \"me\"\n"), "x.toml")
            .unwrap()
            .model
            .resolve(8, 12, 0.4)
            .unwrap_err();
        assert_eq!(
            e.to_string(),
            "model.ego: expected \"robot\" or \"most_central\", found \"me\""
        );
    }

    #[test]
    fn overrides_and_round_trip() {
        let f = TrainFile::parse(
            &format!("{BASE}[model]\npreset = \"cpu\"\nmodes = 5\nminimal = true\nego = \"most_central\"\n"),
            "x.toml",
        )
        .unwrap();
        let m = f.model.resolve(8, 12, 0.4).unwrap();
        assert_eq!((m.d_model, m.modes), (64, 5));
        assert!(!m.community && !m.triplet && !m.global_scan);
        assert_eq!(m.anchor_max_speed, 3.0, "the default");
        let f = TrainFile::parse(
            &format!("{BASE}[model]\nanchor_max_speed = 0.0\n"),
            "x.toml",
        )
        .unwrap();
        assert_eq!(f.model.resolve(8, 12, 0.4).unwrap().anchor_max_speed, 0.0);
        let back = TrainFile::parse(&f.to_toml().unwrap(), "resolved").unwrap();
        assert_eq!(back, f);
    }
}
