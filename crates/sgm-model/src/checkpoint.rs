//! A model directory another Burn project can load: `model_config.json` (the [`SgmConfig`])
//! and `model.bpk` (the weights, burnpack). This is the Burn guide's pattern: rebuild the model
//! from its config, then apply the record.
//!
//! ```no_run
//! # use burn::prelude::*;
//! # fn main() -> Result<(), sgm_model::CheckpointError> {
//! # #[allow(deprecated)]
//! let device = Device::ndarray(); // or Device::flex(), Device::wgpu(..)
//! let (config, model) = sgm_model::load_model("runs/hotel/best", &device)?;
//! # Ok(()) }
//! ```
//!
//! Files are written to a temporary name in the same directory and renamed, so a reader never
//! sees a half-written file.

use std::path::{Path, PathBuf};

use burn::prelude::*;
use burn::store::{ModuleRecord, RecordError};

use crate::config::SgmConfig;
use crate::model::Sgm;

/// The config file of a model directory.
pub const CONFIG_FILE: &str = "model_config.json";
/// The weights file of a model directory.
pub const WEIGHTS_FILE: &str = "model.bpk";

/// Why a model directory could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The config is not valid JSON for [`SgmConfig`], or fails validation.
    #[error("{path}: {message}")]
    Config {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The weights do not load into the model the config describes.
    #[error("{path}: {source}")]
    Record {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: RecordError,
    },
}

/// Writes `bytes` to `path` through a temporary file in the same directory and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("file");
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    std::fs::write(&tmp, bytes)?;
    std::fs::rename(&tmp, path).inspect_err(|_| {
        let _ = std::fs::remove_file(&tmp);
    })
}

/// Saves `model` and its `config` into `dir` (created if missing).
pub fn save_model(
    dir: impl AsRef<Path>,
    config: &SgmConfig,
    model: &Sgm,
) -> Result<(), CheckpointError> {
    let dir = dir.as_ref();
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| CheckpointError::Io { path, source }
    };
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let config_path = dir.join(CONFIG_FILE);
    let json = serde_json::to_vec_pretty(config).map_err(|e| CheckpointError::Config {
        path: config_path.clone(),
        message: e.to_string(),
    })?;
    write_atomic(&config_path, &json).map_err(io(&config_path))?;
    let weights_path = dir.join(WEIGHTS_FILE);
    let bytes =
        model
            .clone()
            .into_record()
            .into_bytes()
            .map_err(|source| CheckpointError::Record {
                path: weights_path.clone(),
                source,
            })?;
    write_atomic(&weights_path, &bytes).map_err(io(&weights_path))
}

/// Lays `file` over `defaults`, key by key, so that keys a config file lacks take their
/// defaults.
fn overlay(defaults: &mut serde_json::Value, file: serde_json::Value) {
    match (defaults, file) {
        (serde_json::Value::Object(d), serde_json::Value::Object(f)) => {
            for (k, v) in f {
                match d.get_mut(&k) {
                    Some(slot) => overlay(slot, v),
                    None => {
                        d.insert(k, v);
                    }
                }
            }
        }
        (slot, v) => *slot = v,
    }
}

/// Reads the config of a model directory. Keys added to [`SgmConfig`] after the checkpoint was
/// written take their documented defaults (so older checkpoints keep loading), except the
/// switches of DECISIONS 13 (frames, motion prior, edge token), which take the paper's reading
/// that every checkpoint written before them was trained with.
pub fn load_config(dir: impl AsRef<Path>) -> Result<SgmConfig, CheckpointError> {
    let path = dir.as_ref().join(CONFIG_FILE);
    let text = std::fs::read_to_string(&path).map_err(|source| CheckpointError::Io {
        path: path.clone(),
        source,
    })?;
    let bad = |e: serde_json::Error| CheckpointError::Config {
        path: path.clone(),
        message: e.to_string(),
    };
    let file: serde_json::Value = serde_json::from_str(&text).map_err(bad)?;
    let mut merged = serde_json::to_value(SgmConfig::new().paper_reading()).map_err(bad)?;
    overlay(&mut merged, file);
    let config: SgmConfig = serde_json::from_value(merged).map_err(bad)?;
    config
        .validate()
        .map_err(|message| CheckpointError::Config { path, message })?;
    Ok(config)
}

/// Rebuilds the model of a directory on `device` and loads its weights.
pub fn load_model(
    dir: impl AsRef<Path>,
    device: &Device,
) -> Result<(SgmConfig, Sgm), CheckpointError> {
    let dir = dir.as_ref();
    let config = load_config(dir)?;
    let path = dir.join(WEIGHTS_FILE);
    let record = ModuleRecord::load(&path).map_err(|source| CheckpointError::Record {
        path: path.clone(),
        source,
    })?;
    let model = config
        .init(device)
        .try_load_record(record)
        .map_err(|source| CheckpointError::Record { path, source })?;
    Ok((config, model))
}
