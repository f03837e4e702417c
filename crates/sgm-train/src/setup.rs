//! Setting a training run up (design §9): the options, the splits and the model resolved on
//! them, the schedule and the shards ([`RunSetup`]), and the run started afresh or resumed from
//! `last/` ([`Training`]).
//!
//! ```text
//! TrainOptions → resume_wanted (config.toml there? the same [data] and [train]?)
//!   → RunSetup::new: [generate the sim data] → train / val windows → SgmConfig → schedule
//!   → RunSetup::resume: last/ (model, AdamW moments, state.json) + metrics.csv's rows
//!     or RunSetup::start: config.toml, seeded init, the decoder's anchors (motion prior)
//! ```

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use burn::module::ParamGroup;
use burn::optim::{AdamWConfig, ModuleOptimizer};
use burn::prelude::*;
use sgm_core::epoch_log::{self, EpochRow};
use sgm_data::{DatasetConfig, Split, Window};
use sgm_model::checkpoint::write_atomic;
use sgm_model::{Sgm, SgmConfig, load_model};

use crate::checkpoint::{RunPaths, TrainState, load_optim, load_state};
use crate::config::{SavedRun, TrainConfig, TrainFile};
use crate::schedule::WarmupCosine;
use crate::step::LossScale;

/// What to train, where.
#[derive(Debug, Clone)]
pub struct TrainOptions {
    /// The parsed config.
    pub config: TrainFile,
    /// Data directory.
    pub data_dir: PathBuf,
    /// Run directory.
    pub out: PathBuf,
    /// Continue the run in `out` from its `last/` checkpoint.
    pub resume: bool,
    /// No progress output.
    pub quiet: bool,
    /// Stop (as if killed) after this many optimiser steps in total: for tests of `resume`.
    pub stop_after_steps: Option<usize>,
    /// Set (by a signal handler, another thread) to stop after the current step: `last/` is
    /// written with the epoch's progress, and `train` returns an error saying how to resume.
    pub stop: Option<Arc<AtomicBool>>,
}

/// What a run trains on and how, fixed once it is set up.
pub struct RunSetup {
    /// Where its files go.
    pub paths: RunPaths,
    /// The model it trains.
    pub model_cfg: SgmConfig,
    /// The training windows (after `train.max_train_windows`).
    pub train_windows: Vec<Window>,
    /// The validation windows (after `train.max_val_windows`).
    pub val_windows: Vec<Window>,
    /// The device validation runs on.
    pub device: Device,
    /// Its autodiff twin, which training runs on.
    pub ad: Device,
    /// The learning rate per step.
    pub schedule: WarmupCosine,
    /// Optimiser steps per epoch.
    pub steps_per_epoch: usize,
    /// Data-parallel shards per batch (1 on a GPU).
    pub shard_count: usize,
}

/// What changes as a run trains.
pub struct Training {
    /// The model, on the autodiff device.
    pub model: Sgm,
    /// AdamW and its moments.
    pub optim: ModuleOptimizer,
    /// Epochs and steps done, the best score, a stopped epoch's progress.
    pub state: TrainState,
    /// metrics.csv's rows so far.
    pub rows: Vec<EpochRow>,
}

/// Windows an epoch draws from `n` with `train.epoch_windows` = `per_epoch` (0: all).
pub fn epoch_size(n: usize, per_epoch: usize) -> usize {
    if per_epoch == 0 { n } else { per_epoch.min(n) }
}

/// Whether a stop was requested ([`TrainOptions::stop`]).
pub fn stop_requested(opts: &TrainOptions) -> bool {
    opts.stop.as_ref().is_some_and(|f| f.load(Ordering::SeqCst))
}

/// Evenly spaced subset of at most `max` windows (all when `max` is 0).
fn subsample(windows: Vec<Window>, max: usize) -> Vec<Window> {
    if max == 0 || windows.len() <= max {
        return windows;
    }
    let n = windows.len();
    (0..max).map(|i| windows[i * n / max].clone()).collect()
}

/// AdamW as the paper trains it: no weight decay on `a_log` and `d`, ε 1e-8.
pub fn optimizer(cfg: &TrainConfig) -> Result<ModuleOptimizer> {
    let adamw = |wd: f64| {
        AdamWConfig::new()
            .with_beta_1(cfg.betas[0] as f32)
            .with_beta_2(cfg.betas[1] as f32)
            .with_epsilon(1e-8)
            .with_weight_decay(wd as f32)
    };
    // mamba_simple.py's `_no_weight_decay` on A_log and D.
    let no_decay =
        ParamGroup::from_regex(r"(^|\.)(a_log|d)$").map_err(|e| anyhow::anyhow!("{e:?}"))?;
    Ok(adamw(cfg.weight_decay)
        .init()
        .with_group(no_decay, adamw(0.0).build(), None))
}

/// `--resume`'s check of the run's saved config against this one: `[data]` and `[train]` here,
/// the model against the checkpoint's `model_config.json` once it is loaded.
fn check_resumable(saved: &SavedRun, now: &TrainFile) -> Result<()> {
    if saved.data != now.data {
        bail!("--resume: [data] differs from the run's config.toml");
    }
    let mut a = saved.train.clone();
    let mut b = now.train.clone();
    a.device.clear();
    b.device.clear();
    (a.shards, b.shards) = (1, 1);
    a.precision = Default::default();
    b.precision = Default::default();
    if a != b {
        bail!(
            "--resume: [train] differs from the run's config.toml (epochs, seed and the schedule must stay the same; only the device, the shards and the precision may change)"
        );
    }
    Ok(())
}

/// Generates the simulated dataset where a `[data]` section asks for it (`generate = {..}`) and
/// it is not there yet; anything else is left as it is.
pub fn prepare_data(data: &DatasetConfig, data_dir: &Path, quiet: bool) -> Result<()> {
    let DatasetConfig::Sim(sim) = data else {
        return Ok(());
    };
    let Some(spec) = &sim.generate else {
        return Ok(());
    };
    if sim.exists(data_dir) {
        return Ok(());
    }
    let root = sim.root(data_dir);
    let started = Instant::now();
    let probe = spec
        .probe
        .as_deref()
        .map(sgm_sim::Probe::parse)
        .transpose()
        .map_err(|e| anyhow::anyhow!("data.generate.probe: {e}"))?;
    let scenario = sgm_sim::ScenarioConfig {
        probe,
        ..Default::default()
    };
    let report = sgm_sim::generate(&root, spec.scenarios, spec.seed, &scenario, true)
        .with_context(|| format!("generating the simulated dataset in {}", root.display()))?;
    if !quiet {
        println!(
            "generated {}: {} / {} / {} train / val / test scenarios (seed {}) in {:.1}s",
            root.display(),
            report.splits[0],
            report.splits[1],
            report.splits[2],
            spec.seed,
            started.elapsed().as_secs_f64()
        );
    }
    Ok(())
}

/// Whether this invocation resumes the run in `paths`: `--resume` on a run that has its
/// config.toml (checked against this one), and an error where a run is there without it.
pub fn resume_wanted(opts: &TrainOptions, paths: &RunPaths) -> Result<bool> {
    if opts.resume && !paths.config().exists() {
        eprintln!(
            "{}: nothing to resume (no config.toml): starting the run from the beginning",
            paths.root.display()
        );
        Ok(false)
    } else if opts.resume {
        check_resumable(&SavedRun::load(&paths.config())?, &opts.config)?;
        Ok(true)
    } else if paths.state().exists() || paths.metrics().exists() {
        bail!(
            "{}: already holds a run; pass --resume to continue it, or --out for a new one",
            paths.root.display()
        )
    } else {
        Ok(false)
    }
}

impl RunSetup {
    /// Loads the splits (generating the simulated data where the config asks), resolves the
    /// model on them, and fixes the schedule and the shards.
    pub fn new(opts: &TrainOptions, paths: RunPaths, device: Device) -> Result<Self> {
        let file = &opts.config;
        let tc = &file.train;
        prepare_data(&file.data, &opts.data_dir, opts.quiet)?;
        let train_windows = subsample(
            file.data.load(&opts.data_dir, Split::Train)?.windows,
            tc.max_train_windows,
        );
        let val_windows = subsample(
            file.data.load(&opts.data_dir, Split::Val)?.windows,
            tc.max_val_windows,
        );
        let first = train_windows
            .first()
            .context("the training split has no window")?;
        anyhow::ensure!(
            !val_windows.is_empty(),
            "the val split has no window: checkpoints are chosen on val"
        );
        let model_cfg = file
            .model
            .resolve(first.t_obs, first.t_pred, first.dt as f64)?;
        let steps_per_epoch =
            epoch_size(train_windows.len(), tc.epoch_windows).div_ceil(tc.batch_size);
        let schedule = WarmupCosine {
            lr: tc.lr,
            min_lr: tc.min_lr,
            warmup: (tc.warmup_epochs * steps_per_epoch as f64).round() as usize,
            total: tc.epochs * steps_per_epoch,
        };
        // Data-parallel shards on the CPU backends; a GPU device runs one.
        let on_host = sgm_model::mamba::host_kernels_available(&device);
        Ok(Self {
            paths,
            model_cfg,
            train_windows,
            val_windows,
            ad: device.clone().autodiff(),
            device,
            schedule,
            steps_per_epoch,
            shard_count: if on_host { tc.shards } else { 1 },
        })
    }

    /// The run from `last/`, or `None` where it has none yet (stopped in its first epoch).
    pub fn resume(&self, tc: &TrainConfig) -> Result<Option<Training>> {
        let Some(state) = load_state(&self.paths)? else {
            eprintln!(
                "{}: no checkpoint yet (the run stopped before its first epoch ended): starting it from the beginning",
                self.paths.root.display()
            );
            return Ok(None);
        };
        let (saved_cfg, model) = load_model(self.paths.last(), &self.ad)?;
        anyhow::ensure!(
            serde_json::to_string(&saved_cfg)? == serde_json::to_string(&self.model_cfg)?,
            "--resume: {} describes another model than the config",
            self.paths.last().join("model_config.json").display()
        );
        let optim = load_optim(&self.paths, optimizer(tc)?)?;
        let mut rows = if self.paths.metrics().exists() {
            epoch_log::read(&self.paths.metrics())?
        } else {
            Vec::new()
        };
        rows.truncate(state.epochs_done);
        Ok(Some(Training {
            model,
            optim,
            state,
            rows,
        }))
    }

    /// A new run: its config.toml, the seeded model, and the decoder's anchors fitted on the
    /// training windows (the motion prior).
    pub fn start(&self, file: &TrainFile) -> Result<Training> {
        let tc = &file.train;
        write_atomic(&self.paths.config(), file.to_toml()?.as_bytes())?;
        self.ad.seed(tc.seed);
        let mut model = self.model_cfg.init(&self.ad);
        if self.model_cfg.decoder.motion_prior {
            let (anchors, dropped) = sgm_core::anchors::fit_on_windows(
                &self.model_cfg,
                &self.train_windows,
                sgm_core::anchors::SEED,
                &self.device,
            )
            .context("fitting the decoder's anchors on the training split")?;
            if dropped > 0 {
                eprintln!(
                    "anchors: {dropped} training agents left out of the fit (their future \
                     leaves constant velocity faster than model.decoder.anchor_max_speed = {} m/s)",
                    self.model_cfg.decoder.anchor_max_speed
                );
            }
            model.set_anchors(&anchors);
        }
        let state = TrainState {
            epochs_done: 0,
            step: 0,
            best: None,
            loss_scale: LossScale::default(),
            partial: None,
        };
        Ok(Training {
            model,
            optim: optimizer(tc)?,
            state,
            rows: Vec::new(),
        })
    }

    /// The line a run starts with: its data, model size, steps and device.
    pub fn describe(&self, t: &Training, device_label: &str) -> String {
        format!(
            "{}: {} train / {} val windows, {} parameters, {} steps per epoch, device {} ({} shard{} per batch)",
            self.paths.root.display(),
            self.train_windows.len(),
            self.val_windows.len(),
            t.model.num_params(),
            self.steps_per_epoch,
            device_label,
            self.shard_count,
            if self.shard_count == 1 { "" } else { "s" }
        )
    }
}
