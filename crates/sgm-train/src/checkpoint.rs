//! Writing the run directory's checkpoints (the layout is `sgm_core::run`'s).
//!
//! Every file is written to a temporary name, flushed and renamed, and a checkpoint directory
//! is assembled beside its target (`.last.staging`) then swapped in, with `SHA256SUMS` over
//! all its files, so an interrupted run leaves the previous checkpoint whole: a crash between
//! the swap's two renames leaves it parked as `.last.old`, which [`recover`] puts back (the
//! trainer on `--resume`, `sgm_model::load_model` and `sgm-eval` all do). metrics.csv is
//! written before `last/`, so a row never goes missing: a resumed run keeps the rows its
//! `state.json` counts and redoes the rest.

use std::path::Path;

use anyhow::{Context, Result};
use burn::optim::ModuleOptimizer;
use burn::store::{ModuleSnapshot, SafetensorsStore};
use serde::{Deserialize, Serialize};

use crate::fault;
pub use sgm_core::run::RunPaths;
use sgm_model::checkpoint::{
    CONFIG_FILE, MANIFEST_FILE, Verification, WEIGHTS_FILE, swap_sibling, verify_manifest,
    write_atomic, write_manifest,
};
use sgm_model::{Sgm, SgmConfig, save_model};

/// Progress of a run, saved with `last/`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainState {
    /// Epochs finished.
    pub epochs_done: usize,
    /// Optimiser steps taken.
    pub step: usize,
    /// Best val selection score so far (dataset unit; `train.select_top1_weight`) and its
    /// epoch (1-based).
    pub best: Option<(f64, usize)>,
    /// Mixed precision's dynamic loss scale (unused in f32; absent in older runs).
    #[serde(default)]
    pub loss_scale: crate::step::LossScale,
    /// The epoch after `epochs_done`, when a signal stopped the run inside it: how far it got.
    #[serde(default)]
    pub partial: Option<PartialEpoch>,
}

/// How far a stopped epoch got: the batches it trained (in the epoch's seeded order, so a
/// resumed run skips exactly these) and the sums its metrics row averages.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PartialEpoch {
    /// Batches of the epoch trained.
    pub batches: usize,
    /// Sums of the loss, L_reg, L_prob and L_comm over those batches.
    pub sums: [f64; 4],
    /// Sum of the gradient norms of the steps not skipped.
    pub norm_sum: f64,
    /// Largest gradient norm.
    pub norm_max: f64,
    /// Steps whose gradient was clipped.
    pub clipped: usize,
    /// Steps skipped (non-finite gradients under mixed precision).
    pub skipped: usize,
    /// Wall time the epoch had taken.
    pub seconds: f64,
}

/// Files of a model directory the trainer writes, in manifest order.
const MODEL_FILES: [&str; 3] = [CONFIG_FILE, WEIGHTS_FILE, "model.safetensors"];
/// Files `last/` adds to them, in manifest order.
const LAST_FILES: [&str; 2] = [RunPaths::OPTIM_FILE, RunPaths::STATE_FILE];

/// Writes a model directory (config, burnpack, safetensors, then `extra`'s files, then
/// `SHA256SUMS` over all of them) at `dir` via a staging directory.
fn write_model_dir(
    dir: &Path,
    config: &SgmConfig,
    model: &Sgm,
    extra: impl FnOnce(&Path) -> Result<Vec<&'static str>>,
) -> Result<()> {
    let staging = swap_sibling(dir, "staging");
    let old = swap_sibling(dir, "old");
    let _ = std::fs::remove_dir_all(&staging);
    save_model(&staging, config, model)?;
    let st = staging.join("model.safetensors");
    let mut store = SafetensorsStore::from_file(&st);
    model
        .save_into(&mut store)
        .map_err(|e| anyhow::anyhow!("{}: {e:?}", st.display()))?;
    fault::point("checkpoint");
    let mut files = MODEL_FILES.to_vec();
    files.extend(extra(&staging)?);
    write_manifest(&staging, &files)?;
    // Swap: dir → old, staging → dir, drop old. A crash in between leaves `old` or `staging`
    // whole; `recover` puts the parked one back.
    let _ = std::fs::remove_dir_all(&old);
    if dir.exists() {
        std::fs::rename(dir, &old).with_context(|| format!("moving {} aside", dir.display()))?;
    }
    fault::point("swap");
    std::fs::rename(&staging, dir).with_context(|| format!("installing {}", dir.display()))?;
    let _ = std::fs::remove_dir_all(&old);
    Ok(())
}

/// Puts `best/` and `last/` back if a crash interrupted their swap.
pub fn recover(paths: &RunPaths) -> Result<()> {
    for dir in [paths.best(), paths.last()] {
        if sgm_model::checkpoint::recover(&dir)
            .with_context(|| format!("restoring {}", dir.display()))?
        {
            eprintln!(
                "{}: restored from {} (a crash interrupted its last swap)",
                dir.display(),
                swap_sibling(&dir, "old").display()
            );
        }
    }
    Ok(())
}

/// Saves `best/`.
pub fn save_best(paths: &RunPaths, config: &SgmConfig, model: &Sgm) -> Result<()> {
    write_model_dir(&paths.best(), config, model, |_| Ok(Vec::new()))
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
        write_atomic(&dir.join(RunPaths::OPTIM_FILE), &bytes)?;
        write_atomic(
            &dir.join(RunPaths::STATE_FILE),
            serde_json::to_string_pretty(state)?.as_bytes(),
        )?;
        Ok(LAST_FILES.to_vec())
    })
}

/// Reads `last/state.json`, after checking every file of `last/` against its manifest;
/// `None` when the run never finished a checkpoint.
pub fn load_state(paths: &RunPaths) -> Result<Option<TrainState>> {
    recover(paths)?;
    let path = paths.state();
    if !path.exists() {
        return Ok(None);
    }
    // The trainer writes a manifest into every last/, so one that lacks it, or lists fewer
    // files than resuming reads, is damaged: resuming from it would trust unchecked state.
    let mut required = MODEL_FILES.to_vec();
    required.extend(LAST_FILES);
    if verify_manifest(&paths.last(), &required)? == Verification::NoManifest {
        anyhow::bail!(
            "{}: no {MANIFEST_FILE}, which every checkpoint this trainer writes has: the directory is damaged or was not written by sgm-train; start the run again without --resume",
            paths.last().display()
        );
    }
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text)
        .map(Some)
        .with_context(|| format!("{}: not a train state", path.display()))
}

/// Loads the optimiser state of `last/` into `optim`.
pub fn load_optim(paths: &RunPaths, optim: ModuleOptimizer) -> Result<ModuleOptimizer> {
    let path = paths.optim();
    optim
        .load(&path)
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_train_state_reads_back_bit_for_bit() {
        // The best selection score decides every later `best/`: after a resume it must equal
        // the uninterrupted run's to the last bit (serde_json's `float_roundtrip`; without it
        // 0.014198626165688481 came back as 0.01419862616568848).
        let state = TrainState {
            epochs_done: 1,
            step: 5,
            best: Some((0.014198626165688481, 1)),
            loss_scale: crate::step::LossScale::default(),
            partial: Some(PartialEpoch {
                batches: 2,
                sums: [0.1 + 0.2, 1.0 / 3.0, 2.0f64.sqrt(), -0.995_817_000_000_1],
                norm_sum: 0.7,
                norm_max: 0.45,
                clipped: 1,
                skipped: 0,
                seconds: 1.25,
            }),
        };
        let text = serde_json::to_string_pretty(&state).unwrap();
        let back: TrainState = serde_json::from_str(&text).unwrap();
        assert_eq!(back, state);
        let bits = |s: &TrainState| s.best.unwrap().0.to_bits();
        assert_eq!(bits(&back), bits(&state));
    }
}
