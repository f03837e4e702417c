//! One epoch of training, its validation and its record (paper Sec. III-H-3; design §8-9):
//! the pieces the loop in [`crate::train_loop`] runs in turn on a [`RunSetup`].
//!
//! ```text
//! train_epoch: epoch_batches (seed, epoch) → skip the batches a stopped run trained
//!   → per batch: augment (seed, epoch, i) → shards → train_step at lr(step) → accumulate
//!   → stop requested? save last/ with the epoch's progress, return how to resume
//! validate:    the val split through the model, K modes → Metrics
//! end_epoch:   EpochRow → best/ if the selection score improved → metrics.csv → last/
//! ```
//!
//! Every random choice is a pure function of the seed and the epoch or step, so a run resumed
//! from `last/` retraces the uninterrupted run exactly.

use std::time::Instant;

use anyhow::{Result, anyhow, bail};
use burn::prelude::*;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use sgm_core::epoch_log::{self, EpochRow};
use sgm_core::{Metrics, ModelForecaster, evaluate};
use sgm_data::{RandomRotation, RandomSpeed, Window};
use sgm_model::Sgm;
use sgm_model::checkpoint::write_atomic;

use crate::checkpoint::{PartialEpoch, save_best, save_last};
use crate::config::TrainConfig;
use crate::fault;
use crate::progress::Progress;
use crate::setup::{RunSetup, TrainOptions, Training, epoch_size, stop_requested};
use crate::step::{StepConfig, StepStats, shard_batches, train_step};

/// How an epoch's training ended.
pub struct EpochEnd {
    /// Its running sums.
    pub acc: PartialEpoch,
    /// The learning rate of its last step.
    pub lr: f64,
    /// When this invocation started the epoch; with `acc.seconds` (what a stopped run had
    /// spent on it before), its wall time.
    pub started: Instant,
}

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

/// The windows of one batch, rotated and stretched as `train` asks, seeded by (epoch, index).
fn augmented(windows: &[Window], chunk: &[usize], epoch: usize, tc: &TrainConfig) -> Vec<Window> {
    let rotation = RandomRotation {
        seed: tc.seed,
        max_angle: (tc.max_angle_deg as f32).to_radians(),
    };
    let speed = RandomSpeed {
        seed: tc.seed,
        min: tc.speed_scale[0] as f32,
        max: tc.speed_scale[1] as f32,
    };
    chunk
        .iter()
        .map(|&i| {
            let (e, index) = (epoch as u64, i as u64);
            let w = if tc.rotate {
                rotation.apply(&windows[i], e, index)
            } else {
                windows[i].clone()
            };
            if speed.is_identity() {
                w
            } else {
                speed.apply(&w, e, index)
            }
        })
        .collect()
}

/// Adds one step's statistics to the epoch's running sums.
fn accumulate(acc: &mut PartialEpoch, stats: &StepStats, clip_norm: f64) {
    for (s, v) in acc.sums.iter_mut().zip(&stats.losses) {
        *s += f64::from(*v);
    }
    if stats.skipped {
        acc.skipped += 1;
    } else {
        acc.norm_sum += stats.grad_norm;
        acc.norm_max = acc.norm_max.max(stats.grad_norm);
        acc.clipped += usize::from(stats.grad_norm > clip_norm);
    }
    acc.batches += 1;
}

/// Trains epoch `epoch` (0-based) from where `t.state` says it stands. A stop request inside
/// the epoch saves `last/` with its progress and returns the error that says how to resume.
///
/// # Errors
/// A step that fails, `stop_after_steps` reached, or a stop request.
pub fn train_epoch(
    run: &RunSetup,
    opts: &TrainOptions,
    mut t: Training,
    epoch: usize,
    progress: &Progress,
) -> Result<(Training, EpochEnd)> {
    let tc = &opts.config.train;
    let epoch_start = Instant::now();
    progress.start_epoch(run.steps_per_epoch);
    let batches = epoch_batches(
        &run.train_windows,
        tc.batch_size,
        tc.bucket_by_agents,
        tc.seed,
        epoch,
        tc.epoch_windows,
    );
    // A run stopped inside this epoch resumes after the batches it trained, with their sums.
    let mut acc = t.state.partial.take().unwrap_or_default();
    let mut lr = run.schedule.at(t.state.step);
    let loss = tc.loss();
    for chunk in batches.iter().skip(acc.batches) {
        let windows = augmented(&run.train_windows, chunk, epoch, tc);
        let shards = shard_batches(&windows, run.shard_count, &run.ad)?;
        let seed = step_seed(tc.seed, t.state.step);
        run.ad.seed(seed);
        lr = run.schedule.at(t.state.step);
        let step_cfg = StepConfig {
            loss: loss.clone(),
            lr,
            clip_norm: tc.clip_norm,
            precision: tc.precision,
            seed,
        };
        let (next, stats) = train_step(
            t.model,
            &mut t.optim,
            &shards,
            &step_cfg,
            &mut t.state.loss_scale,
        )
        .map_err(|e| {
            anyhow!(
                "epoch {} step {}: {e}; stopped. The last good checkpoint is {}",
                epoch + 1,
                t.state.step,
                run.paths.last().display()
            )
        })?;
        t.model = next;
        t.state.step += 1;
        accumulate(&mut acc, &stats, tc.clip_norm);
        progress.batch(stats.losses[0], lr);
        fault::point("step");
        if opts.stop_after_steps == Some(t.state.step) {
            bail!("stopped after {} steps (stop_after_steps)", t.state.step);
        }
        if stop_requested(opts) && acc.batches < batches.len() {
            return Err(stop_on_request(
                run,
                &mut t,
                &acc,
                epoch_start,
                epoch,
                batches.len(),
                progress,
            ));
        }
    }
    Ok((
        t,
        EpochEnd {
            acc,
            lr,
            started: epoch_start,
        },
    ))
}

/// Saves a run stopped on request inside `epoch` into last/, with the sums of the batches it
/// trained (so that `--resume` picks up after them), and returns the error that says so and how
/// to continue (or the error that saving gave).
fn stop_on_request(
    run: &RunSetup,
    t: &mut Training,
    acc: &PartialEpoch,
    started: Instant,
    epoch: usize,
    batches: usize,
    progress: &Progress,
) -> anyhow::Error {
    t.state.partial = Some(PartialEpoch {
        seconds: acc.seconds + started.elapsed().as_secs_f64(),
        ..acc.clone()
    });
    let saved = save_last(
        &run.paths,
        &run.model_cfg,
        &t.model.valid(),
        &t.optim,
        &t.state,
    );
    progress.finish();
    match saved {
        Err(e) => e,
        Ok(()) => anyhow!(
            "stopped on request at epoch {} step {} ({} of its {batches} batches); {} holds it: continue with `sgm-train --config <this config> --out {} --resume`",
            epoch + 1,
            t.state.step,
            acc.batches,
            run.paths.last().display(),
            run.paths.root.display()
        ),
    }
}

/// The val split's scores of `model` (K modes; the most probable mode's ADE / FDE).
///
/// # Errors
/// A forward that fails.
pub fn validate(run: &RunSetup, tc: &TrainConfig, model: Sgm) -> Result<Metrics> {
    let mut forecaster = ModelForecaster {
        model: tc.precision.working(model),
        device: run.device.clone(),
        label: "val".into(),
    };
    Ok(evaluate(
        &mut forecaster,
        &run.val_windows,
        tc.batch_size,
        |_, _, _, _| Ok(()),
    )?
    .metrics)
}

/// metrics.csv's row for epoch `epoch` (0-based), which took `seconds` with its validation.
fn epoch_row(epoch: usize, end: &EpochEnd, val: &Metrics, seconds: f64) -> EpochRow {
    let acc = &end.acc;
    let n = acc.batches.max(1) as f64;
    let n_norm = (acc.batches - acc.skipped).max(1) as f64;
    EpochRow {
        epoch: epoch + 1,
        loss: acc.sums[0] / n,
        reg: acc.sums[1] / n,
        prob: acc.sums[2] / n,
        comm: acc.sums[3] / n,
        val_min_ade: val.min_ade,
        val_min_fde: val.min_fde,
        val_ade: val.ade,
        val_fde: val.fde,
        lr: end.lr,
        grad_norm: acc.norm_sum / n_norm,
        grad_norm_max: acc.norm_max,
        clipped_steps: acc.clipped,
        skipped_steps: acc.skipped,
        seconds,
    }
}

/// Records a validated epoch (`valid`, the model without its autodiff graph, scored `val`): its row, `best/` if its selection score is the best so far,
/// metrics.csv, then `last/`, and the progress line.
///
/// # Errors
/// A checkpoint or metrics.csv that cannot be written.
pub fn end_epoch(
    run: &RunSetup,
    tc: &TrainConfig,
    t: &mut Training,
    end: &EpochEnd,
    valid: &Sgm,
    val: &Metrics,
    progress: &Progress,
) -> Result<()> {
    // The epoch just trained: the one after those done.
    let epoch = t.state.epochs_done;
    let seconds = end.acc.seconds + end.started.elapsed().as_secs_f64();
    let row = epoch_row(epoch, end, val, seconds);
    t.rows.push(row.clone());
    t.state.epochs_done = epoch + 1;
    let score = tc.selection_score(val);
    let improved = t.state.best.is_none_or(|(b, _)| score < b);
    if improved {
        t.state.best = Some((score, epoch + 1));
        save_best(&run.paths, &run.model_cfg, valid)?;
    }
    // metrics.csv before last/: a crash between the two leaves one row more than state.json
    // counts, which the resumed run drops and redoes (the other way round a row would be lost).
    write_atomic(&run.paths.metrics(), &epoch_log::to_csv(&t.rows)?)?;
    fault::point("epoch_end");
    save_last(&run.paths, &run.model_cfg, valid, &t.optim, &t.state)?;
    progress.end_epoch(&format!(
        "epoch {}/{}: loss {:.4} (reg {:.4}) | val minADE {:.3} minFDE {:.3} ADE {:.3} | lr {:.2e} | |g| {:.2} | {:.1}s{}",
        epoch + 1,
        tc.epochs,
        row.loss,
        row.reg,
        row.val_min_ade,
        row.val_min_fde,
        row.val_ade,
        row.lr,
        row.grad_norm,
        row.seconds,
        if improved { " *best" } else { "" }
    ));
    Ok(())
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

    #[test]
    fn the_epoch_row_averages_the_sums_over_the_steps_that_count() {
        // Four batches, one skipped: the losses average over all four, the norms over three.
        let end = EpochEnd {
            acc: PartialEpoch {
                batches: 4,
                sums: [4.0, 2.0, 8.0, -1.0],
                norm_sum: 3.0,
                norm_max: 1.5,
                clipped: 1,
                skipped: 1,
                seconds: 2.0,
            },
            lr: 5e-4,
            started: Instant::now(),
        };
        let val = Metrics {
            min_ade: 0.1,
            min_fde: 0.2,
            ade: 0.3,
            fde: 0.4,
            medoid_ade: 0.0,
            medoid_fde: 0.0,
            joint_min_ade: 0.0,
            joint_min_fde: 0.0,
            windows: 1,
            agents: 2,
            collisions: None,
        };
        let row = epoch_row(2, &end, &val, 12.5);
        assert_eq!(row.epoch, 3);
        assert_eq!(
            (row.loss, row.reg, row.prob, row.comm),
            (1.0, 0.5, 2.0, -0.25)
        );
        assert_eq!((row.grad_norm, row.grad_norm_max), (1.0, 1.5));
        assert_eq!((row.clipped_steps, row.skipped_steps), (1, 1));
        assert_eq!((row.val_ade, row.lr, row.seconds), (0.3, 5e-4, 12.5));
    }
}
