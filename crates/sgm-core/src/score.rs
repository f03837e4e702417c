//! Scoring: the one path from forecasters and their windows to a table (design §10).
//!
//! ```text
//! for each scene:  forecaster ─► evaluate(windows) ─► the model's row
//!                  each baseline ─► evaluate(the same windows) ─► its row
//! finish ─► Report { scenes, baselines }   (text, markdown, JSON: crate::report)
//! ```
//!
//! `sgm-eval` (one scene or `--scene all`), `sgm-train`'s test table and the ablation tables
//! all build their tables here, so a model's row is never printed without the baselines it
//! was asked to clear, scored on the same windows. [`score_run`] scores a run's best
//! checkpoint, loading its model once.

use std::path::Path;

use anyhow::{Context, Result};
use burn::prelude::*;
use sgm_data::{DatasetConfig, Split, Window};
use sgm_model::SgmConfig;

use crate::baselines::{CVM_S_SEED, ConstantVelocity};
use crate::decoding::Decoding;
use crate::forecast::{Evaluation, Forecaster, WindowForecast, evaluate};
use crate::metrics::AgentErrors;
use crate::report::{Report, SceneResult};
use crate::run::{RunDir, check_windowing};

/// A table built scene by scene: the forecaster's row for each scene and, on the same windows,
/// one row per baseline.
#[derive(Debug)]
pub struct ReportBuilder {
    methods: Vec<String>,
    unit: String,
    k: usize,
    scenes: Vec<SceneResult>,
    baselines: Vec<Report>,
}

impl ReportBuilder {
    /// An empty table for forecasts of (at most) `k` modes.
    pub fn new(k: usize) -> Self {
        Self {
            methods: Vec::new(),
            unit: "m".to_string(),
            k,
            scenes: Vec::new(),
            baselines: Vec::new(),
        }
    }

    /// Scores `forecaster` on `scene`'s `windows`, then each of `baselines` on the same
    /// windows, whose unit (`m` or `px`) the table takes. `visit` sees every window of the
    /// forecaster's pass (for export and figures). Returns the forecaster's evaluation.
    pub fn scene(
        &mut self,
        scene: &str,
        forecaster: &mut dyn Forecaster,
        baselines: &mut [Box<dyn Forecaster>],
        windows: &[Window],
        batch_size: usize,
        visit: impl FnMut(usize, &Window, &WindowForecast, &[AgentErrors]) -> Result<()>,
    ) -> Result<Evaluation> {
        if let Some(w) = windows.first() {
            self.unit = w.unit.suffix().to_string();
        }
        let method = forecaster.name();
        if !self.methods.contains(&method) {
            self.methods.push(method);
        }
        let (eval, k) = evaluate_counting(forecaster, windows, batch_size, self.k, visit)?;
        self.k = k;
        self.scenes.push(scene_result(scene, &eval));
        for (j, b) in baselines.iter_mut().enumerate() {
            let (eval, k) =
                evaluate_counting(b.as_mut(), windows, batch_size, self.k, |_, _, _, _| Ok(()))?;
            if self.baselines.len() == j {
                self.baselines.push(Report {
                    method: b.name(),
                    // Set by finish(), with the model's.
                    unit: String::new(),
                    k,
                    scenes: Vec::new(),
                    baselines: Vec::new(),
                });
            }
            self.baselines[j].scenes.push(SceneResult {
                community: None,
                ..scene_result(scene, &eval)
            });
        }
        Ok(eval)
    }

    /// The table. Its method is the forecaster's name, or, when scenes were scored by several
    /// checkpoints (`--scene all`), all of their names.
    pub fn finish(mut self) -> Report {
        for b in &mut self.baselines {
            b.unit = self.unit.clone();
        }
        let method = match self.methods.as_slice() {
            [one] => one.clone(),
            many => format!("SGM, one checkpoint per scene ({})", many.join(", ")),
        };
        Report {
            method,
            unit: self.unit,
            k: self.k,
            scenes: self.scenes,
            baselines: self.baselines,
        }
    }
}

/// [`evaluate`], also returning how many modes the forecasts carried (`k` when there were
/// none).
fn evaluate_counting(
    f: &mut dyn Forecaster,
    windows: &[Window],
    batch_size: usize,
    k: usize,
    mut visit: impl FnMut(usize, &Window, &WindowForecast, &[AgentErrors]) -> Result<()>,
) -> Result<(Evaluation, usize)> {
    let mut modes = k;
    let eval = evaluate(f, windows, batch_size, |i, w, fc, e| {
        modes = fc.probs.first().map_or(modes, Vec::len);
        visit(i, w, fc, e)
    })?;
    Ok((eval, modes))
}

fn scene_result(scene: &str, eval: &Evaluation) -> SceneResult {
    SceneResult {
        scene: scene.to_string(),
        metrics: eval.metrics,
        ms_per_window: eval.ms_per_window,
        community: eval.community,
    }
}

/// CVM and CVM-S with `k` modes: the bar every model table prints.
pub fn standard_baselines(k: usize) -> Vec<Box<dyn Forecaster>> {
    vec![
        Box::new(ConstantVelocity::new()),
        Box::new(ConstantVelocity::cvm_s(k, CVM_S_SEED)),
    ]
}

/// A run's best checkpoint, scored: its model config, parameter count and table.
#[derive(Debug)]
pub struct ScoredRun {
    /// The model's config.
    pub config: SgmConfig,
    /// Its parameter count.
    pub params: usize,
    /// The table (the baselines in it when asked for).
    pub report: Report,
}

/// What [`score_run`] scores a run on, and how.
#[derive(Debug, Clone)]
pub struct ScoreOptions {
    /// The data to score on (windowed as the model was trained, which is checked); `None`: the
    /// run's own data, from its `config.toml`.
    pub dataset: Option<DatasetConfig>,
    /// The split. Default test.
    pub split: Split,
    /// The model's most probable modes to score; `None` (the default): all it has.
    pub k: Option<usize>,
    /// The rules that pick the model's most probable modes ([`crate::decoding`]), applied to
    /// CVM-S too where `compare` asks for it. Default none: each agent's own most probable mode.
    pub decoding: Decoding,
    /// Windows per forward pass. Default 64.
    pub batch_size: usize,
    /// Score CVM and CVM-S (K = the modes scored) on the same windows. Default false.
    pub compare: bool,
}

impl Default for ScoreOptions {
    fn default() -> Self {
        Self {
            dataset: None,
            split: Split::Test,
            k: None,
            decoding: Decoding::default(),
            batch_size: 64,
            compare: false,
        }
    }
}

/// Scores the best checkpoint of the run in `dir` as `options` say, loading the model once:
/// with `compare`, the table `sgm-eval --checkpoint dir` prints.
pub fn score_run(
    dir: &Path,
    data_dir: &Path,
    device: &Device,
    options: &ScoreOptions,
) -> Result<ScoredRun> {
    let ScoreOptions {
        split,
        k,
        batch_size,
        compare,
        ..
    } = *options;
    let run = RunDir::open(dir)?;
    let dataset = match &options.dataset {
        Some(dataset) => dataset.clone(),
        None => run.dataset()?.with_context(|| {
            format!(
                "{}: no config.toml, so the dataset is unknown",
                dir.display()
            )
        })?,
    };
    let windows = dataset
        .load(data_dir, split)
        .with_context(|| format!("loading {} {}", dataset.scene_label(), split.name()))?
        .windows;
    let (config, f) = run.forecaster(device, k)?;
    check_windowing(
        &config,
        &run.model_dir.display().to_string(),
        &windows,
        &format!("{} {}", dataset.scene_label(), split.name()),
    )?;
    let params = f.inner.model.num_params();
    let k = f.k;
    let mut baselines = if compare {
        standard_baselines(k)
    } else {
        Vec::new()
    };
    if compare {
        baselines.extend(options.decoding.cvm_s(k, CVM_S_SEED));
    }
    let mut f = options.decoding.wrap(Box::new(f));
    let mut table = ReportBuilder::new(k);
    table.scene(
        &dataset.scene_label(),
        f.as_mut(),
        &mut baselines,
        &windows,
        batch_size,
        |_, _, _, _| Ok(()),
    )?;
    Ok(ScoredRun {
        config,
        params,
        report: table.finish(),
    })
}
