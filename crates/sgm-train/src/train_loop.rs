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
//!
//! [`train`] sets the run up and starts or resumes it ([`crate::setup`]), then runs
//! [`crate::epoch`]'s pieces per epoch: `train_epoch`, `validate`, `end_epoch`.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use burn::prelude::*;
use sgm_core::Metrics;
use sgm_model::load_model;

use crate::checkpoint::RunPaths;
use crate::config::TrainFile;
use crate::epoch::{end_epoch, train_epoch, validate};
use crate::progress::Progress;
pub use crate::setup::{RunSetup, TrainOptions, Training, optimizer, prepare_data};
use crate::setup::{resume_wanted, stop_requested};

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

/// Trains (or resumes) a run; returns when it is done or fails.
pub fn train(opts: TrainOptions) -> Result<TrainSummary> {
    let started = Instant::now();
    let tc = &opts.config.train;
    tc.validate()?;
    let device = sgm_core::device(&tc.device)?;
    tc.precision.check(&device, &tc.device)?;
    let paths = RunPaths::new(&opts.out);
    let resume = resume_wanted(&opts, &paths)?;
    let run = RunSetup::new(&opts, paths, device)?;
    std::fs::create_dir_all(&run.paths.root)
        .with_context(|| format!("creating {}", run.paths.root.display()))?;
    let mut t = match if resume { run.resume(tc)? } else { None } {
        Some(t) => t,
        None => run.start(&opts.config)?,
    };
    let progress = Progress::new(tc.epochs, t.state.epochs_done, opts.quiet);
    progress.note(&run.describe(&t, &sgm_core::device_label(&tc.device)?));
    let first_epoch = t.state.epochs_done;
    let mut last_val = None;
    for epoch in first_epoch..tc.epochs {
        let (trained, end) = train_epoch(&run, &opts, t, epoch, &progress)?;
        t = trained;
        let valid = t.model.valid();
        let val = validate(&run, tc, valid.clone())?;
        end_epoch(&run, tc, &mut t, &end, &valid, &val, &progress)?;
        last_val = Some(val);
        if stop_requested(&opts) && epoch + 1 < tc.epochs {
            progress.finish();
            bail!(
                "stopped on request after epoch {} (step {}); {} holds it: continue with `sgm-train --config <this config> --out {} --resume`",
                epoch + 1,
                t.state.step,
                run.paths.last().display(),
                run.paths.root.display()
            );
        }
    }
    progress.finish();
    let last_val = match last_val {
        Some(v) => v,
        // Resumed a finished run: report the stored last epoch's model.
        None => validate(&run, tc, load_model(run.paths.last(), &run.device)?.1)?,
    };
    Ok(TrainSummary {
        epochs_done: t.state.epochs_done,
        epochs_run: t.state.epochs_done - first_epoch,
        best: t.state.best,
        last_val,
        run_dir: run.paths.root.clone(),
        seconds: started.elapsed().as_secs_f64(),
    })
}
