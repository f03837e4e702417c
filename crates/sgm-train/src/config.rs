//! The training config file: `[data]` (sgm-data's [`DatasetConfig`]), `[model]` (a preset with
//! any [`SgmConfig`] key laid over it) and `[train]` (optimisation). Unknown keys and bad values
//! are errors that name the file, the line and the key (`configs/README.md` lists every key).
//!
//! ```toml
//! [data]
//! dataset = "eth_ucy"
//! scene = "hotel"
//!
//! [model]
//! preset = "cpu"          # "paper", "sgm" (the default) or "cpu"
//! modes = 5               # any SgmConfig field
//! community_kmeans = { radius = 2.0 }   # nested where SgmConfig nests
//!
//! [train]
//! epochs = 100
//! ```

use std::path::Path;

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};
use sgm_data::DatasetConfig;
use sgm_model::{KeyError, Keys, LossConfig, Preset, ProbTarget, SgmConfig};

/// A whole config file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainFile {
    /// Data source.
    pub data: DatasetConfig,
    /// Model preset and the keys laid over it.
    #[serde(default)]
    pub model: ModelSection,
    /// Optimisation.
    #[serde(default)]
    pub train: TrainConfig,
}

/// `[model]`: a [`Preset`] and any [`SgmConfig`] field laid over it
/// ([`SgmConfig::with_keys`]), nested where the config nests.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ModelSection {
    /// The starting point (default `"sgm"`, this project's model at the paper's sizes).
    #[serde(default)]
    pub preset: Preset,
    /// Every other key of the table, as written.
    #[serde(flatten)]
    pub keys: toml::Table,
}

/// [`SgmConfig`] fields the data sets, which `[model]` therefore does not take.
const DATA_KEYS: [&str; 3] = ["t_obs", "t_pred", "dt"];

impl ModelSection {
    /// The preset with the keys laid over it, for windows at the preset's T_obs, T_pred and dt
    /// (not validated).
    pub fn config(&self) -> Result<SgmConfig, KeyError> {
        if let Some(key) = DATA_KEYS.iter().find(|k| self.keys.contains_key(**k)) {
            return Err(KeyError {
                path: key.to_string(),
                message: format!("set by the data (`{key}` in [data]), not by [model]"),
            });
        }
        let keys: Keys = match serde_json::to_value(&self.keys) {
            Ok(serde_json::Value::Object(keys)) => keys,
            _ => {
                return Err(KeyError {
                    path: String::new(),
                    message: "a value is not JSON-representable (a date?)".into(),
                });
            }
        };
        self.preset.config().with_keys(&keys)
    }

    /// The model config for windows of `t_obs` + `t_pred` steps of `dt` seconds, validated.
    pub fn resolve(&self, t_obs: usize, t_pred: usize, dt: f64) -> Result<SgmConfig> {
        let mut c = self.config()?;
        c.t_obs = t_obs;
        c.t_pred = t_pred;
        c.dt = dt;
        c.validate().map_err(anyhow::Error::msg)?;
        Ok(c)
    }
}

/// The line (1-based) of `key` under `[model]` in the TOML `text` (a dotted path for nested
/// keys), where the text has it.
fn model_key_line(text: &str, path: &str) -> Option<usize> {
    let doc = toml::de::DeTable::parse(text).ok()?;
    let mut table = doc.get_ref();
    let mut span = None;
    for key in std::iter::once("model").chain(path.split('.')) {
        let (k, v) = table.get_key_value(key)?;
        span = Some(k.span());
        match v.get_ref() {
            toml::de::DeValue::Table(t) => table = t,
            _ => break,
        }
    }
    Some(text[..span?.start].matches('\n').count() + 1)
}

/// Where `message` (a validation error such as `model.community.kmeans.radius must be ...`)
/// names a `[model]` key, that key's path.
fn named_model_key(message: &str) -> Option<&str> {
    let key = message.strip_prefix("model.")?;
    let end = key
        .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_' || c == '.'))
        .unwrap_or(key.len());
    Some(&key[..end])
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
    pub prob_target: ProbTarget,
    /// τ of the soft target, in model units (≈ m) of λ_ADE·ADE + λ_FDE·FDE.
    pub prob_temperature: f64,
    /// λ_top: weight of the most probable mode's own regression (λ_ADE·ADE + λ_FDE·FDE of the
    /// arg-max-π mode), which trains the forecast a robot takes as a point forecast. 0 (the
    /// paper, and the default): only the best-of-K winner is regressed.
    pub lambda_top: f64,
    /// λ_col: weight of the collision term, which pushes two agents' most probable modes apart
    /// where they come within `col_distance` of each other, but never beyond the distance
    /// their ground truths keep. 0 (the paper, and the default): off.
    pub lambda_col: f64,
    /// d of the collision term, in model units (≈ m). Default 0.3.
    pub col_distance: f64,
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
            prob_target: ProbTarget::Soft,
            prob_temperature: 0.5,
            lambda_top: 0.0,
            lambda_col: 0.0,
            col_distance: 0.3,
            select_top1_weight: 0.5,
            epoch_windows: 0,
            bucket_by_agents: true,
            max_train_windows: 0,
            max_val_windows: 0,
            device: sgm_core::DEFAULT_DEVICE.into(),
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
        // (key, value, whether 0 is allowed)
        for (name, v, zero_ok) in [
            ("lr", self.lr, false),
            ("clip_norm", self.clip_norm, false),
            ("prob_temperature", self.prob_temperature, false),
            ("col_distance", self.col_distance, false),
            ("min_lr", self.min_lr, true),
            ("warmup_epochs", self.warmup_epochs, true),
            ("weight_decay", self.weight_decay, true),
            ("max_angle_deg", self.max_angle_deg, true),
            ("lambda_ade", self.lambda_ade, true),
            ("lambda_fde", self.lambda_fde, true),
            ("lambda_prob", self.lambda_prob, true),
            ("lambda_comm", self.lambda_comm, true),
            ("lambda_top", self.lambda_top, true),
            ("lambda_col", self.lambda_col, true),
            ("select_top1_weight", self.select_top1_weight, true),
        ] {
            let (in_range, wanted) = if zero_ok {
                (v >= 0.0, "≥ 0")
            } else {
                (v > 0.0, "a positive number")
            };
            if !(v.is_finite() && in_range) {
                bail!("train.{name} must be {wanted}, found {v}");
            }
        }
        if self.min_lr > self.lr {
            bail!(
                "train.min_lr ({}) is above train.lr ({})",
                self.min_lr,
                self.lr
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
            .with_prob_target(self.prob_target)
            .with_prob_temperature(self.prob_temperature)
            .with_lambda_top(self.lambda_top)
            .with_lambda_col(self.lambda_col)
            .with_col_distance(self.col_distance)
    }

    /// The checkpoint-selection score of val metrics (lower is better).
    pub fn selection_score(&self, val: &sgm_core::Metrics) -> f64 {
        (val.min_ade + val.min_fde) / 2.0 + self.select_top1_weight * (val.ade + val.fde) / 2.0
    }
}

/// A run's saved `config.toml` as `--resume` reads it. Its `[model]` table is kept as written
/// and not compared: the checkpoint's `model_config.json` says what the model is (the trainer
/// compares it with the config's), and a run saved before `[model]` took [`SgmConfig`]'s keys
/// directly (`minimal = true`; `preset = "paper"` for what is now `"sgm"`) still resumes.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SavedRun {
    /// `[data]`.
    pub data: DatasetConfig,
    /// `[model]`, as written.
    #[serde(default)]
    pub model: Option<toml::Value>,
    /// `[train]`.
    #[serde(default)]
    pub train: TrainConfig,
}

impl SavedRun {
    /// Reads a run's `config.toml`.
    pub fn load(path: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
    }
}

impl TrainFile {
    /// Parses TOML; `origin` names the file in errors.
    /// The `[model]` table is resolved and validated here too (at the preset's T_obs, T_pred
    /// and dt; the data's are checked when the run starts), so that a bad key fails before any
    /// data is read, with its line.
    pub fn parse(text: &str, origin: &str) -> Result<Self> {
        let file: TrainFile = toml::from_str(text).map_err(|e| anyhow::anyhow!("{origin}: {e}"))?;
        file.train.validate().with_context(|| origin.to_string())?;
        // A key's line, where the text spells it as its path now or as a config written
        // before the nesting did (`community_kmeans.radius` for `community.kmeans.radius`).
        let at = |path: &str| {
            let line = model_key_line(text, path).or_else(|| {
                sgm_model::keys::legacy_path(path).and_then(|old| model_key_line(text, &old))
            });
            match line {
                Some(line) => format!("{origin}:{line}"),
                None => origin.to_string(),
            }
        };
        let model = file
            .model
            .config()
            .map_err(|e| anyhow::anyhow!("{}: {e}", at(&e.path)))?;
        model.validate().map_err(|e| {
            let place = named_model_key(&e).map_or_else(|| origin.to_string(), at);
            anyhow::anyhow!("{place}: {e}")
        })?;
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
        assert_eq!((m.d_model(), m.modes(), m.triplet.layers), (256, 20, 2));
        assert!(
            m.neighbourhood.enabled && m.decoder.motion_prior,
            "no preset: this project's model"
        );
    }

    #[test]
    fn each_preset_is_its_config() {
        for preset in Preset::ALL {
            let text = format!("{BASE}[model]\npreset = \"{}\"\n", preset.name());
            let f = TrainFile::parse(&text, "x.toml").unwrap();
            let got = f.model.resolve(8, 12, 0.4).unwrap();
            assert_eq!(
                got.to_keys(),
                preset.config().to_keys(),
                "{}",
                preset.name()
            );
        }
        let paper = TrainFile::parse(&format!("{BASE}[model]\npreset = \"paper\"\n"), "x.toml")
            .unwrap()
            .model
            .resolve(8, 12, 0.4)
            .unwrap();
        assert!(!paper.neighbourhood.enabled && !paper.decoder.motion_prior);
        assert!(!paper.agent_features);
        assert_eq!(paper.position_scale, 1.0);
        assert_eq!(paper.triplet.edge_token, sgm_model::EdgeToken::Scaled);
    }

    /// `text`'s error, with `BASE` above it (so `[model]` is on line 4).
    fn error(text: &str) -> String {
        format!(
            "{:#}",
            TrainFile::parse(&format!("{BASE}{text}"), "x.toml").unwrap_err()
        )
    }

    #[test]
    fn unknown_keys_and_bad_values_name_the_file_line_and_key() {
        assert!(error("[train]\nepochz = 3\n").contains("epochz"));
        assert_eq!(
            error("[model]\ndecoder = { modes = 5 }\nd_embd = 3\n"),
            "x.toml:6: model.d_embd: unknown key (did you mean `d_embed`?)"
        );
        assert_eq!(
            error("[model.community.kmeans]\nradiuss = 2.0\n"),
            "x.toml:5: model.community.kmeans.radiuss: unknown key (did you mean `radius`?)"
        );
        assert_eq!(
            error("[model.community.kmeans]\nbandwidth = 0.5\nradius = \"far\"\n"),
            "x.toml:6: model.community.kmeans.radius: invalid type: string \"far\", expected f64"
        );
        assert_eq!(
            error("[model]\ncommunity = 2.0\n"),
            "x.toml:5: model.community: expected a table of its keys"
        );
        assert_eq!(
            error("[model.mamba]\n\nscan = \"fast\"\n"),
            "x.toml:6: model.mamba.scan: unknown variant `fast`, expected one of `prefix`, \
             `sequential`, `fused`"
        );
        assert_eq!(
            error("[model.mamba]\nd_model = -3\n"),
            "x.toml:5: model.mamba.d_model: invalid value: integer `-3`, expected usize"
        );
        // The flat keys of configs written before the nesting, named as written.
        assert_eq!(
            error("[model]\nmodes = 5\nd_modle = 3\n"),
            "x.toml:6: model.d_modle: unknown key (did you mean `mamba.d_model`?)"
        );
        assert_eq!(
            error("[model]\ncommunity_kmeans = { radiuss = 2.0 }\n"),
            "x.toml:5: model.community_kmeans.radiuss: unknown key (did you mean `radius`?)"
        );
        assert_eq!(
            error("[model.community_kmeans]\nbandwidth = 0.5\nradius = \"far\"\n"),
            "x.toml:6: model.community_kmeans.radius: invalid type: string \"far\", expected f64"
        );
        assert_eq!(
            error("[model]\ncommunity_kmeans = 2.0\n"),
            "x.toml:5: model.community_kmeans: expected a table of its keys"
        );
        assert_eq!(
            error("[model]\n\nscan = \"fast\"\n"),
            "x.toml:6: model.scan: unknown variant `fast`, expected one of `prefix`, \
             `sequential`, `fused`"
        );
        assert_eq!(
            error("[model]\nd_model = -3\n"),
            "x.toml:5: model.d_model: invalid value: integer `-3`, expected usize"
        );
        assert_eq!(
            error("[model]\ntriplet_layers = 2\n[model.triplet]\nlayers = 3\n"),
            "x.toml:5: model.triplet_layers: set twice (also as `triplet.layers`)"
        );
        assert!(error("[model]\npreset = \"papr\"\n").contains("papr"));
        assert_eq!(
            error("[model]\nt_obs = 10\n"),
            "x.toml:5: model.t_obs: set by the data (`t_obs` in [data]), not by [model]"
        );
        // Validation: the value's key and line, nested or flat (a flat key is named where it
        // lives now).
        for (model, start) in [
            (
                "[model.decoder]\nmodes = 0",
                "model.decoder.modes must be at least 1",
            ),
            (
                "[model]\nmodes = 0",
                "model.decoder.modes must be at least 1",
            ),
            (
                "[model]\ncommunity = { kmeans = { radius = -1.0 } }",
                "model.community.kmeans.radius",
            ),
            (
                "[model]\ncommunity_kmeans = { radius = -1.0 }",
                "model.community.kmeans.radius",
            ),
            (
                "[model]\nanchor_max_speed = -3.0",
                "model.decoder.anchor_max_speed",
            ),
        ] {
            let e = error(&format!("{model}\n"));
            assert!(e.starts_with(&format!("x.toml:5: {start}")), "{model}: {e}");
        }
        // [train]
        assert!(error("[train]\nlr = -1.0\n").contains("train.lr"));
        for bad in ["[0.0, 2.0]", "[2.0, 1.0]", "[1.0, inf]"] {
            let e = error(&format!("[train]\nspeed_scale = {bad}\n"));
            assert!(e.contains("train.speed_scale"), "{bad}: {e}");
        }
        let f = TrainFile::parse(
            &format!("{BASE}[train]\nspeed_scale = [0.8, 3.0]\n"),
            "x.toml",
        )
        .unwrap();
        assert_eq!(f.train.speed_scale, [0.8, 3.0]);
        assert!(error("[train]\nbatch_size = \"big\"\n").contains("batch_size"));
        assert!(error("[train]\nprecision = \"f8\"\n").contains("precision"));
        assert!(error("[train]\nprob_target = \"soft_\"\n").contains("prob_target"));
        let f = TrainFile::parse(
            &format!("{BASE}[train]\nprecision = \"mixed_f16\"\nprob_target = \"hard\"\n"),
            "x.toml",
        )
        .unwrap();
        assert_eq!(f.train.precision, crate::step::Precision::MixedF16);
        assert_eq!(f.train.prob_target, ProbTarget::Hard);
    }

    #[test]
    fn keys_set_their_field_nested_ones_keep_their_siblings_and_round_trip() {
        let text = format!(
            "{BASE}[model]\npreset = \"cpu\"\ndecoder = {{ modes = 5 }}\nposition_scale = 2\n\
             ego = \"most_central\"\n[model.community]\nkmeans = {{ radius = 2.5 }}\n\
             [model.community.affinity]\nfloor = 0.3\n"
        );
        let f = TrainFile::parse(&text, "x.toml").unwrap();
        let m = f.model.resolve(10, 20, 0.1).unwrap();
        assert_eq!((m.d_model(), m.modes(), m.position_scale), (64, 5, 2.0));
        assert_eq!((m.t_obs, m.t_pred, m.dt), (10, 20, 0.1));
        assert_eq!(m.ego, sgm_model::EgoMode::MostCentral);
        assert_eq!(m.community.kmeans.radius, 2.5);
        let kmeans = SgmConfig::cpu().community.kmeans;
        assert_eq!(
            m.community.kmeans.bandwidth, kmeans.bandwidth,
            "a sibling kept"
        );
        assert_eq!(m.community.affinity.floor, 0.3);
        assert_eq!(m.decoder.anchor_max_speed, 3.0, "the preset's");
        let back = TrainFile::parse(&f.to_toml().unwrap(), "resolved").unwrap();
        assert_eq!(back, f);
        assert_eq!(
            back.model.resolve(10, 20, 0.1).unwrap().to_keys(),
            m.to_keys()
        );
        // The spelling Burn's derive gave the enums (old checkpoints) is read too.
        let f = TrainFile::parse(&format!("{BASE}[model]\nscan = \"Sequential\"\n"), "x.toml");
        assert_eq!(
            f.unwrap().model.resolve(8, 12, 0.4).unwrap().mamba.scan,
            sgm_model::ScanKind::Sequential
        );
    }
}
