//! The run directory: its layout, defined here once for `sgm-train`, which writes it, and for
//! every tool that reads it.
//!
//! ```text
//! runs/<scene>/config.toml   the resolved training config ([data], [model], [train])
//!              metrics.csv   one row per finished epoch (its columns: crate::epoch_log)
//!              best/         model_config.json, model.bpk, model.safetensors, SHA256SUMS
//!                            (the epoch with the lowest val selection score)
//!              last/         the same, plus optim.bpk (AdamW moments) and state.json (epoch,
//!                            step, best so far, a stopped epoch's progress): what --resume needs
//! ```
//!
//! [`RunPaths`] names every path; [`RunDir`] opens a run (or a bare model directory: `best/`,
//! `last/`, `models/<scene>`, any directory with `model_config.json` and `model.bpk`) and
//! loads its model. How the trainer writes these files atomically is `sgm_train::checkpoint`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use burn::prelude::*;
use serde::Deserialize;
use sgm_data::{DatasetConfig, Window};
use sgm_model::{Sgm, SgmConfig, load_model};

use crate::forecast::{Forecaster, ModelForecaster, WindowForecast};

/// Where a run keeps its files: the one definition of the run-directory layout, used by the
/// trainer to write it and by [`RunDir`] to read it.
#[derive(Debug, Clone)]
pub struct RunPaths {
    /// The run directory.
    pub root: PathBuf,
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
        self.last().join(Self::STATE_FILE)
    }
    /// `last/optim.bpk`.
    pub fn optim(&self) -> PathBuf {
        self.last().join(Self::OPTIM_FILE)
    }
    /// The train state's file in `last/`.
    pub const STATE_FILE: &str = "state.json";
    /// The optimiser state's file in `last/`.
    pub const OPTIM_FILE: &str = "optim.bpk";
}

/// The `[data]` section of a run's `config.toml` (other sections are the trainer's).
#[derive(Debug, Deserialize)]
struct RunConfig {
    data: DatasetConfig,
}

/// A run (or model) directory.
#[derive(Debug, Clone)]
pub struct RunDir {
    /// The directory given.
    pub root: PathBuf,
    /// Where `model_config.json` and `model.bpk` are.
    pub model_dir: PathBuf,
}

impl RunDir {
    /// Resolves `dir`: a run directory (uses `best/`) or a model directory.
    pub fn open(dir: &Path) -> Result<Self> {
        if !dir.is_dir() {
            bail!(
                "{}: no such run directory (train one with sgm-train, or pass --checkpoint)",
                dir.display()
            );
        }
        let best = RunPaths::new(dir).best();
        // A crash in the middle of best/'s swap parks it as .best.old: put it back.
        if sgm_model::checkpoint::recover(&best)
            .with_context(|| format!("restoring {}", best.display()))?
        {
            eprintln!(
                "{}: restored from .best.old (a crash interrupted its last swap)",
                best.display()
            );
        }
        let model_dir = if best.join(sgm_model::checkpoint::CONFIG_FILE).exists() {
            best
        } else if dir.join(sgm_model::checkpoint::CONFIG_FILE).exists() {
            dir.to_path_buf()
        } else {
            bail!(
                "{}: not a run directory: missing best/{} (is the run finished, or did it stop before its first epoch?)",
                dir.display(),
                sgm_model::checkpoint::CONFIG_FILE
            );
        };
        Ok(Self {
            root: dir.to_path_buf(),
            model_dir,
        })
    }

    /// The dataset the run trained on, from `config.toml` next to the model (or one level up).
    pub fn dataset(&self) -> Result<Option<DatasetConfig>> {
        for dir in [self.root.as_path(), self.model_dir.as_path()] {
            let path = RunPaths::new(dir).config();
            if path.exists() {
                let text = std::fs::read_to_string(&path)
                    .with_context(|| format!("reading {}", path.display()))?;
                let cfg: RunConfig =
                    toml::from_str(&text).with_context(|| format!("{}: [data]", path.display()))?;
                return Ok(Some(cfg.data));
            }
        }
        Ok(None)
    }

    /// Loads the model on `device`, in evaluation mode.
    pub fn load(&self, device: &Device) -> Result<(SgmConfig, Sgm)> {
        let (cfg, model) = load_model(&self.model_dir, device)?;
        Ok((cfg, model.valid()))
    }

    /// Loads the model as a forecaster of its `k` most probable modes (`None`: all it has),
    /// named `SGM (<dir>)`: what every table scores a run with.
    pub fn forecaster(
        &self,
        device: &Device,
        k: Option<usize>,
    ) -> Result<(SgmConfig, TopK<ModelForecaster>)> {
        let (cfg, model) = self.load(device)?;
        let k = k.unwrap_or(cfg.modes());
        let inner = ModelForecaster {
            model,
            device: device.clone(),
            label: format!("SGM ({})", self.root.display()),
        };
        Ok((cfg, TopK { inner, k }))
    }
}

/// Errors, naming both, when `windows` were cut with another T_obs, T_pred or dt than the
/// model `name` was trained on (its forecast would be scored against the wrong horizon, or fed
/// a history of another length).
pub fn check_windowing(cfg: &SgmConfig, name: &str, windows: &[Window], data: &str) -> Result<()> {
    let Some(w) = windows.first() else {
        return Ok(());
    };
    let same_dt = ((w.dt as f64) - cfg.dt).abs() <= 1e-4 * cfg.dt.abs().max(1e-6);
    if w.t_obs != cfg.t_obs || w.t_pred != cfg.t_pred || !same_dt {
        bail!(
            "{name} was trained on windows of T_obs {} and T_pred {} steps at dt {} s, but {data} has T_obs {} and T_pred {} at dt {} s: score it on the data of its own config.toml (leave out --scene/--dataset), or on data windowed like it",
            cfg.t_obs,
            cfg.t_pred,
            cfg.dt,
            w.t_obs,
            w.t_pred,
            w.dt
        );
    }
    Ok(())
}

/// Keeps the `k` most probable modes of another forecaster (renormalised).
pub struct TopK<F> {
    /// The wrapped forecaster.
    pub inner: F,
    /// Modes kept.
    pub k: usize,
}

impl<F: Forecaster> Forecaster for TopK<F> {
    fn name(&self) -> String {
        self.inner.name()
    }

    fn forecast(&mut self, windows: &[Window]) -> Result<Vec<WindowForecast>> {
        let mut out = self.inner.forecast(windows)?;
        for f in &mut out {
            for (modes, probs) in f.modes.iter_mut().zip(&mut f.probs) {
                if probs.len() <= self.k {
                    continue;
                }
                let mut order: Vec<usize> = (0..probs.len()).collect();
                order.sort_by(|&a, &b| probs[b].total_cmp(&probs[a]));
                order.truncate(self.k);
                let total: f32 = order.iter().map(|&m| probs[m]).sum();
                *modes = order.iter().map(|&m| modes[m].clone()).collect();
                *probs = order
                    .iter()
                    .map(|&m| probs[m] / total.max(f32::MIN_POSITIVE))
                    .collect();
            }
        }
        Ok(out)
    }
}
