//! The training loop (paper Sec. III-H-3; design §8-9).
//!
//! ```text
//! fresh run: init (seed) → fit the decoder's anchors on the training windows (motion prior)
//! for epoch: shuffle (seed, epoch) [→ the first `epoch_windows`] → batches of `batch_size`
//!   scenes → rotate, stretch (seed, epoch, i) → forward (permutation noise seeded by (seed, step))
//!   → L = L_reg + λ_prob L_prob + λ_comm L_comm → finite? → backward → global-norm clip
//!   → AdamW step at lr(step)
//! then validate (minADE/minFDE and the most probable mode's ADE/FDE, K modes) → metrics.csv
//!   → last/ (+ best/ when the selection score improves: `TrainConfig::selection_score`)
//! ```
//!
//! Every random choice is a pure function of the seed and the epoch or step, and `last/` holds
//! the model, the AdamW moments and the step count, so a run resumed from `last/` retraces the
//! uninterrupted run exactly. A stop request ([`TrainOptions::stop`]: SIGINT or SIGTERM in
//! `sgm-train`) ends the current step, writes `last/` with the epoch's progress (the batches
//! done, in their seeded order, and the metrics' running sums) and returns an error that says
//! how to resume; the resumed run skips those batches and ends where an uninterrupted one
//! would. `--resume` on a run that never wrote `last/` (killed in its first epoch) starts it
//! from the beginning and says so. The test split is never loaded here.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::{Context, Result, anyhow, bail};
use burn::module::ParamGroup;
use burn::optim::{AdamWConfig, ModuleOptimizer};
use burn::prelude::*;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use sgm_core::{Metrics, ModelForecaster, evaluate};
use sgm_data::{DatasetConfig, RandomRotation, RandomSpeed, Split, Window};
use sgm_model::checkpoint::write_atomic;
use sgm_model::load_model;

use crate::checkpoint::{
    PartialEpoch, RunPaths, TrainState, load_optim, load_state, save_best, save_last,
};
use crate::config::{SavedRun, TrainFile};
use crate::fault;
use crate::progress::Progress;
use crate::schedule::WarmupCosine;
use crate::step::{LossScale, StepConfig, shard_batches, train_step};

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

/// How a run ended.
#[derive(Debug, Clone)]
pub struct TrainSummary {
    /// Epochs finished.
    pub epochs_done: usize,
    /// Epochs this invocation trained (0 when it resumed a finished run).
    pub epochs_run: usize,
    /// Best val selection score ([`TrainConfig::selection_score`](crate::config::TrainConfig::selection_score)) and its epoch (1-based).
    pub best: Option<(f64, usize)>,
    /// Val metrics of the last epoch.
    pub last_val: Metrics,
    /// The run directory.
    pub run_dir: PathBuf,
    /// Wall time of this invocation.
    pub seconds: f64,
}

/// `runs/<scene>` for a config.
pub fn default_run_dir(config: &TrainFile) -> PathBuf {
    PathBuf::from("runs").join(config.data.scene_label())
}

const METRICS_HEADER: &str = "epoch,loss,reg,prob,comm,val_min_ade,val_min_fde,val_ade,val_fde,lr,grad_norm,grad_norm_max,clipped_steps,skipped_steps,seconds";

fn shuffled(n: usize, seed: u64, epoch: usize) -> Vec<usize> {
    let mut rng =
        StdRng::seed_from_u64(seed ^ (epoch as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    let mut order: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        order.swap(i, rng.random_range(0..=i));
    }
    order
}

fn step_seed(seed: u64, step: usize) -> u64 {
    seed.wrapping_mul(0xD1B5_4A32_D192_ED03) ^ (step as u64 + 1).wrapping_mul(0x94D0_49BB_1331_11EB)
}

/// The batches of one epoch: the shuffled order cut into batches, or, with `bucket`, pools of
/// 16 batches sorted by agent count before cutting (so a batch pads to similar N), the batches
/// then shuffled again. Both are pure functions of (seed, epoch).
fn epoch_batches(
    windows: &[Window],
    batch: usize,
    bucket: bool,
    seed: u64,
    epoch: usize,
    per_epoch: usize,
) -> Vec<Vec<usize>> {
    let mut order = shuffled(windows.len(), seed, epoch);
    order.truncate(epoch_size(windows.len(), per_epoch));
    if !bucket {
        return order.chunks(batch).map(<[usize]>::to_vec).collect();
    }
    let mut batches: Vec<Vec<usize>> = Vec::new();
    for pool in order.chunks(batch * 16) {
        let mut pool = pool.to_vec();
        pool.sort_by_key(|&i| windows[i].num_agents());
        batches.extend(pool.chunks(batch).map(<[usize]>::to_vec));
    }
    let perm = shuffled(batches.len(), seed ^ 0x5EED, epoch);
    perm.into_iter()
        .map(|i| std::mem::take(&mut batches[i]))
        .collect()
}

/// Windows an epoch draws from `n` with `train.epoch_windows` = `per_epoch` (0: all).
fn epoch_size(n: usize, per_epoch: usize) -> usize {
    if per_epoch == 0 { n } else { per_epoch.min(n) }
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
pub fn optimizer(cfg: &crate::config::TrainConfig) -> Result<ModuleOptimizer> {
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

/// Whether a stop was requested ([`TrainOptions::stop`]).
fn stop_requested(opts: &TrainOptions) -> bool {
    opts.stop.as_ref().is_some_and(|f| f.load(Ordering::SeqCst))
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

/// Trains (or resumes) a run; returns when it is done or fails.
pub fn train(opts: TrainOptions) -> Result<TrainSummary> {
    let started = Instant::now();
    let file = &opts.config;
    let tc = &file.train;
    tc.validate()?;
    let device = sgm_core::device(&tc.device)?;
    tc.precision.check(&device, &tc.device)?;
    let paths = RunPaths::new(&opts.out);
    let mut resume = opts.resume;
    if resume && !paths.config().exists() {
        eprintln!(
            "{}: nothing to resume (no config.toml): starting the run from the beginning",
            paths.root.display()
        );
        resume = false;
    } else if resume {
        let saved = SavedRun::load(&paths.config())?;
        check_resumable(&saved, file)?;
    } else if paths.state().exists() || paths.metrics().exists() {
        bail!(
            "{}: already holds a run; pass --resume to continue it, or --out for a new one",
            paths.root.display()
        );
    }

    prepare_data(&file.data, &opts.data_dir, opts.quiet)?;
    let train_data = file.data.load(&opts.data_dir, Split::Train)?;
    let val_data = file.data.load(&opts.data_dir, Split::Val)?;
    let train_windows = subsample(train_data.windows, tc.max_train_windows);
    let val_windows = subsample(val_data.windows, tc.max_val_windows);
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

    let ad = device.clone().autodiff();
    let steps_per_epoch = epoch_size(train_windows.len(), tc.epoch_windows).div_ceil(tc.batch_size);
    let schedule = WarmupCosine {
        lr: tc.lr,
        min_lr: tc.min_lr,
        warmup: (tc.warmup_epochs * steps_per_epoch as f64).round() as usize,
        total: tc.epochs * steps_per_epoch,
    };

    std::fs::create_dir_all(&paths.root)
        .with_context(|| format!("creating {}", paths.root.display()))?;
    let saved_state = if resume { load_state(&paths)? } else { None };
    if resume && saved_state.is_none() {
        eprintln!(
            "{}: no checkpoint yet (the run stopped before its first epoch ended): starting it from the beginning",
            paths.root.display()
        );
    }
    let (mut model, mut optim, mut state, mut rows) = if let Some(state) = saved_state {
        let (saved_cfg, model) = load_model(paths.last(), &ad)?;
        anyhow::ensure!(
            serde_json::to_string(&saved_cfg)? == serde_json::to_string(&model_cfg)?,
            "--resume: {} describes another model than the config",
            paths.last().join("model_config.json").display()
        );
        let optim = load_optim(&paths, optimizer(tc)?)?;
        let text = std::fs::read_to_string(paths.metrics()).unwrap_or_default();
        let rows: Vec<String> = text
            .lines()
            .skip(1)
            .take(state.epochs_done)
            .map(String::from)
            .collect();
        (model, optim, state, rows)
    } else {
        write_atomic(&paths.config(), file.to_toml()?.as_bytes())?;
        ad.seed(tc.seed);
        let mut model = model_cfg.init(&ad);
        if model_cfg.motion_prior {
            let (anchors, dropped) = sgm_core::anchors::fit_on_windows(
                &model_cfg,
                &train_windows,
                sgm_core::anchors::SEED,
                &device,
            )
            .context("fitting the decoder's anchors on the training split")?;
            if dropped > 0 {
                eprintln!(
                    "anchors: {dropped} training agents left out of the fit (their future \
                     leaves constant velocity faster than model.anchor_max_speed = {} m/s)",
                    model_cfg.anchor_max_speed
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
        (model, optimizer(tc)?, state, Vec::new())
    };

    // Data-parallel shards on the CPU backends; a GPU device runs one.
    let on_host = sgm_model::mamba::host_kernels_available(&device);
    let shard_count = if on_host { tc.shards } else { 1 };
    let device_label = sgm_core::device_label(&tc.device)?;
    let progress = Progress::new(tc.epochs, state.epochs_done, opts.quiet);
    progress.note(&format!(
        "{}: {} train / {} val windows, {} parameters, {} steps per epoch, device {} ({} shard{} per batch)",
        paths.root.display(),
        train_windows.len(),
        val_windows.len(),
        model.num_params(),
        steps_per_epoch,
        device_label,
        shard_count,
        if shard_count == 1 { "" } else { "s" }
    ));
    let rotation = RandomRotation {
        seed: tc.seed,
        max_angle: (tc.max_angle_deg as f32).to_radians(),
    };
    let speed = RandomSpeed {
        seed: tc.seed,
        min: tc.speed_scale[0] as f32,
        max: tc.speed_scale[1] as f32,
    };
    let loss_cfg = tc.loss();
    let mut last_val = None;

    let first_epoch = state.epochs_done;
    for epoch in state.epochs_done..tc.epochs {
        let epoch_start = Instant::now();
        progress.start_epoch(steps_per_epoch);
        let batches_of_epoch = epoch_batches(
            &train_windows,
            tc.batch_size,
            tc.bucket_by_agents,
            tc.seed,
            epoch,
            tc.epoch_windows,
        );
        // The epoch's running sums; a run stopped inside this epoch resumes after the batches
        // it trained, with their sums.
        let mut acc = state.partial.take().unwrap_or_default();
        let seconds_before = acc.seconds;
        let mut lr = schedule.at(state.step);
        for chunk in batches_of_epoch.iter().skip(acc.batches) {
            let windows: Vec<Window> = chunk
                .iter()
                .map(|&i| {
                    let (e, index) = (epoch as u64, i as u64);
                    let w = if tc.rotate {
                        rotation.apply(&train_windows[i], e, index)
                    } else {
                        train_windows[i].clone()
                    };
                    if speed.is_identity() {
                        w
                    } else {
                        speed.apply(&w, e, index)
                    }
                })
                .collect();
            let shards = shard_batches(&windows, shard_count, &ad)?;
            ad.seed(step_seed(tc.seed, state.step));
            lr = schedule.at(state.step);
            let step_cfg = StepConfig {
                loss: loss_cfg.clone(),
                lr,
                clip_norm: tc.clip_norm,
                precision: tc.precision,
                seed: step_seed(tc.seed, state.step),
            };
            let (next, stats) =
                train_step(model, &mut optim, &shards, &step_cfg, &mut state.loss_scale).map_err(
                    |e| {
                        anyhow!(
                            "epoch {} step {}: {e}; stopped. The last good checkpoint is {}",
                            epoch + 1,
                            state.step,
                            paths.last().display()
                        )
                    },
                )?;
            model = next;
            state.step += 1;
            let values = stats.losses;
            for (s, v) in acc.sums.iter_mut().zip(&values) {
                *s += *v as f64;
            }
            if stats.skipped {
                acc.skipped += 1;
            } else {
                let norm = stats.grad_norm;
                acc.norm_sum += norm;
                acc.norm_max = acc.norm_max.max(norm);
                acc.clipped += usize::from(norm > tc.clip_norm);
            }
            acc.batches += 1;
            progress.batch(values[0], lr);
            fault::point("step");
            if opts.stop_after_steps == Some(state.step) {
                bail!("stopped after {} steps (stop_after_steps)", state.step);
            }
            if stop_requested(&opts) && acc.batches < batches_of_epoch.len() {
                state.partial = Some(PartialEpoch {
                    seconds: seconds_before + epoch_start.elapsed().as_secs_f64(),
                    ..acc.clone()
                });
                save_last(&paths, &model_cfg, &model.valid(), &optim, &state)?;
                progress.finish();
                bail!(
                    "stopped on request at epoch {} step {} ({} of its {} batches); {} holds it: continue with `sgm-train --config <this config> --out {} --resume`",
                    epoch + 1,
                    state.step,
                    acc.batches,
                    batches_of_epoch.len(),
                    paths.last().display(),
                    paths.root.display()
                );
            }
        }

        let valid = model.valid();
        let mut forecaster = ModelForecaster {
            model: tc.precision.working(valid.clone()),
            device: device.clone(),
            label: "val".into(),
        };
        let val = evaluate(
            &mut forecaster,
            &val_windows,
            tc.batch_size,
            |_, _, _, _| Ok(()),
        )?
        .metrics;
        let n = acc.batches.max(1) as f64;
        let n_norm = (acc.batches - acc.skipped).max(1) as f64;
        let seconds = seconds_before + epoch_start.elapsed().as_secs_f64();
        rows.push(format!(
            "{},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.3e},{:.6},{:.6},{},{},{:.2}",
            epoch + 1,
            acc.sums[0] / n,
            acc.sums[1] / n,
            acc.sums[2] / n,
            acc.sums[3] / n,
            val.min_ade,
            val.min_fde,
            val.ade,
            val.fde,
            lr,
            acc.norm_sum / n_norm,
            acc.norm_max,
            acc.clipped,
            acc.skipped,
            seconds
        ));
        state.epochs_done = epoch + 1;
        let score = tc.selection_score(&val);
        let improved = state.best.is_none_or(|(b, _)| score < b);
        if improved {
            state.best = Some((score, epoch + 1));
            save_best(&paths, &model_cfg, &valid)?;
        }
        // metrics.csv before last/: a crash between the two leaves one row more than
        // state.json counts, which the resumed run drops and redoes (the other way round a row
        // would be lost).
        let mut csv = String::from(METRICS_HEADER);
        for r in &rows {
            csv.push('\n');
            csv.push_str(r);
        }
        csv.push('\n');
        write_atomic(&paths.metrics(), csv.as_bytes())?;
        fault::point("epoch_end");
        save_last(&paths, &model_cfg, &valid, &optim, &state)?;
        progress.end_epoch(&format!(
            "epoch {}/{}: loss {:.4} (reg {:.4}) | val minADE {:.3} minFDE {:.3} ADE {:.3} | lr {:.2e} | |g| {:.2} | {:.1}s{}",
            epoch + 1,
            tc.epochs,
            acc.sums[0] / n,
            acc.sums[1] / n,
            val.min_ade,
            val.min_fde,
            val.ade,
            lr,
            acc.norm_sum / n_norm,
            seconds,
            if improved { " *best" } else { "" }
        ));
        last_val = Some(val);
        if stop_requested(&opts) && epoch + 1 < tc.epochs {
            progress.finish();
            bail!(
                "stopped on request after epoch {} (step {}); {} holds it: continue with `sgm-train --config <this config> --out {} --resume`",
                epoch + 1,
                state.step,
                paths.last().display(),
                paths.root.display()
            );
        }
    }
    progress.finish();
    let last_val = match last_val {
        Some(v) => v,
        None => {
            // Resumed a finished run: report the stored best.
            let (_, model) = load_model(paths.last(), &device)?;
            let mut f = ModelForecaster {
                model: tc.precision.working(model),
                device: device.clone(),
                label: "val".into(),
            };
            evaluate(&mut f, &val_windows, tc.batch_size, |_, _, _, _| Ok(()))?.metrics
        }
    };
    Ok(TrainSummary {
        epochs_done: state.epochs_done,
        epochs_run: state.epochs_done - first_epoch,
        best: state.best,
        last_val,
        run_dir: paths.root.clone(),
        seconds: started.elapsed().as_secs_f64(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_epochs_draw_a_fresh_subset_each_epoch() {
        let windows: Vec<Window> = Vec::new();
        assert!(epoch_batches(&windows, 4, false, 1, 0, 3).is_empty());
        assert_eq!(epoch_size(10, 0), 10);
        assert_eq!(epoch_size(10, 4), 4);
        assert_eq!(epoch_size(3, 4), 3);
        // Without bucketing the batches are the shuffled order, cut: `per_epoch` indices, all
        // distinct, a different draw in the next epoch, and every window within a few epochs.
        let n = 40;
        let draw = |epoch: usize| -> Vec<usize> {
            let mut order = shuffled(n, 7, epoch);
            order.truncate(epoch_size(n, 8));
            order
        };
        let (a, b) = (draw(0), draw(1));
        assert_eq!(a.len(), 8);
        assert_ne!(a, b);
        let mut seen: Vec<usize> = (0..30).flat_map(draw).collect();
        seen.sort_unstable();
        seen.dedup();
        assert_eq!(seen.len(), n);
    }
}
