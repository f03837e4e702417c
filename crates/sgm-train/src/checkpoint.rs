//! The run directory (`runs/<scene>/` or `--out`) and its checkpoints.
//!
//! ```text
//! config.toml          the resolved training config ([data], [model], [train])
//! metrics.csv          one row per finished epoch
//! best/                model_config.json, model.bpk, model.safetensors   (lowest val minADE)
//! last/                the same, plus optim.bpk (AdamW moments) and state.json (epoch, step,
//!                      best so far): everything --resume needs
//! ```
//!
//! Every file is written to a temporary name and renamed, and a checkpoint directory is
//! assembled beside its target then swapped in, so an interrupted run leaves the previous
//! checkpoint whole.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use burn::optim::ModuleOptimizer;
use burn::store::{ModuleSnapshot, SafetensorsStore};
use serde::{Deserialize, Serialize};
use sgm_model::checkpoint::write_atomic;
use sgm_model::{Sgm, SgmConfig, save_model};

/// Where a run keeps its files.
#[derive(Debug, Clone)]
pub struct RunPaths {
    /// The run directory.
    pub root: PathBuf,
}

/// Progress of a run, saved with `last/`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainState {
    /// Epochs finished.
    pub epochs_done: usize,
    /// Optimiser steps taken.
    pub step: usize,
    /// Best val minADE so far (dataset unit) and its epoch (1-based).
    pub best: Option<(f64, usize)>,
    /// Mixed precision's dynamic loss scale (unused in f32; absent in older runs).
    #[serde(default)]
    pub loss_scale: crate::step::LossScale,
}

impl RunPaths {
    /// Paths under `root`.
    pub fn new(root: impl Into<PathBuf>) -> Self {
        Self { root: root.into() }
    }
    /// `config.toml`.
    pub fn config(&self) -> PathBuf {
        self.root.join("config.toml")
    }
    /// `metrics.csv`.
    pub fn metrics(&self) -> PathBuf {
        self.root.join("metrics.csv")
    }
    /// `best/`.
    pub fn best(&self) -> PathBuf {
        self.root.join("best")
    }
    /// `last/`.
    pub fn last(&self) -> PathBuf {
        self.root.join("last")
    }
    /// `last/state.json`.
    pub fn state(&self) -> PathBuf {
        self.last().join("state.json")
    }
    /// `last/optim.bpk`.
    pub fn optim(&self) -> PathBuf {
        self.last().join("optim.bpk")
    }
}

/// `.<name>.<tag>` beside `dir`: where a checkpoint swap stages and parks directories.
fn sibling(dir: &Path, tag: &str) -> PathBuf {
    let parent = dir.parent().unwrap_or(Path::new("."));
    let name = dir.file_name().and_then(|n| n.to_str()).unwrap_or("model");
    parent.join(format!(".{name}.{tag}"))
}

/// Writes a model directory (config, burnpack, safetensors) at `dir` via a staging directory.
fn write_model_dir(
    dir: &Path,
    config: &SgmConfig,
    model: &Sgm,
    extra: impl FnOnce(&Path) -> Result<()>,
) -> Result<()> {
    let staging = sibling(dir, "staging");
    let old = sibling(dir, "old");
    let _ = std::fs::remove_dir_all(&staging);
    save_model(&staging, config, model)?;
    let st = staging.join("model.safetensors");
    let mut store = SafetensorsStore::from_file(&st);
    model
        .save_into(&mut store)
        .map_err(|e| anyhow::anyhow!("{}: {e:?}", st.display()))?;
    extra(&staging)?;
    // Swap: dir → old, staging → dir, drop old. A crash in between leaves `old` or `staging`
    // whole; `recover` puts the newest back.
    let _ = std::fs::remove_dir_all(&old);
    if dir.exists() {
        std::fs::rename(dir, &old).with_context(|| format!("moving {} aside", dir.display()))?;
    }
    std::fs::rename(&staging, dir).with_context(|| format!("installing {}", dir.display()))?;
    let _ = std::fs::remove_dir_all(&old);
    Ok(())
}

/// If a crash happened between the two renames of a checkpoint swap, restores the directory.
pub fn recover(dir: &Path) {
    let old = sibling(dir, "old");
    if !dir.exists() && old.exists() {
        let _ = std::fs::rename(&old, dir);
    }
}

/// Saves `best/`.
pub fn save_best(paths: &RunPaths, config: &SgmConfig, model: &Sgm) -> Result<()> {
    write_model_dir(&paths.best(), config, model, |_| Ok(()))
}

/// Saves `last/` with the optimiser and the train state.
pub fn save_last(
    paths: &RunPaths,
    config: &SgmConfig,
    model: &Sgm,
    optim: &ModuleOptimizer,
    state: &TrainState,
) -> Result<()> {
    write_model_dir(&paths.last(), config, model, |dir| {
        let bytes = optim
            .into_bytes()
            .map_err(|e| anyhow::anyhow!("optimizer state: {e}"))?;
        write_atomic(&dir.join("optim.bpk"), &bytes)?;
        write_atomic(
            &dir.join("state.json"),
            serde_json::to_string_pretty(state)?.as_bytes(),
        )?;
        Ok(())
    })
}

/// Reads `last/state.json`.
pub fn load_state(paths: &RunPaths) -> Result<TrainState> {
    recover(&paths.last());
    let path = paths.state();
    if !path.exists() {
        bail!(
            "{}: no checkpoint to resume from (the run never finished an epoch)",
            path.display()
        );
    }
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{}: not a train state", path.display()))
}

/// Loads the optimiser state of `last/` into `optim`.
pub fn load_optim(paths: &RunPaths, optim: ModuleOptimizer) -> Result<ModuleOptimizer> {
    let path = paths.optim();
    optim
        .load(&path)
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}
