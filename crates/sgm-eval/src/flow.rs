//! `sgm-eval --flow RUN[,RUN..]`: how much each agent's forecast moves when a neighbour's
//! observed track moves ([`sgm_model::flow`]), for each run at its initialisation and trained,
//! on the first windows of the run's own test split.
//!
//! ```text
//! run ──► its config ──► init (seed 0, the run's anchors) and best/ ──► FlowSums over windows
//!     ──► one row each: forecast flow by pair kind, feature flow, decoder input shares
//! ```

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use burn::prelude::*;
use sgm_data::{SceneBatch, Split};
use sgm_model::{FlowSums, PairKind, Sgm};

use sgm_core::forecast::model_input;
use sgm_core::run::RunDir;

/// One row of the flow table.
#[derive(Debug, Clone)]
pub struct FlowRow {
    /// Run directory.
    pub run: PathBuf,
    /// `init` or `trained`.
    pub state: &'static str,
    /// The sums.
    pub sums: FlowSums,
}

/// The run's model at its initialisation: `cfg.init` (seed 0) with the trained model's
/// anchors, so that every mode is its own CV + anchor start (uniform probabilities: the flow
/// does not depend on them at initialisation, where the heads' last layers are zero).
fn initialised(trained: &Sgm, cfg: &sgm_model::SgmConfig, device: &Device) -> Sgm {
    device.seed(0);
    let mut model = cfg.init(device);
    model.decoder.anchors = trained.decoder.anchors.clone();
    model
}

/// Flows of every run in `runs`, at initialisation and trained, over the first `windows`
/// windows of its test split, with `padding` padded agents per scene.
pub fn flow_rows(
    runs: &[PathBuf],
    data: &Path,
    device: &Device,
    windows: usize,
    padding: usize,
) -> Result<Vec<FlowRow>> {
    let mut rows = Vec::new();
    for dir in runs {
        let run = RunDir::open(dir)?;
        let dataset = run.dataset()?.with_context(|| {
            format!("{}: no config.toml, so its data is unknown", dir.display())
        })?;
        let test = dataset
            .load(data, Split::Test)
            .with_context(|| format!("loading {} test", dataset.scene_label()))?
            .windows;
        let (cfg, trained) = run.load(device)?;
        let init = initialised(&trained, &cfg, device);
        for (state, model) in [("init", init), ("trained", trained)] {
            let mut sums = FlowSums::default();
            for w in test.iter().take(windows) {
                let batch = SceneBatch::from_windows(std::slice::from_ref(w), device)
                    .context("batching a window")?;
                sums.add_scene(&model, &model_input(&batch), padding, 0.1);
            }
            rows.push(FlowRow {
                run: dir.clone(),
                state,
                sums,
            });
        }
    }
    Ok(rows)
}

/// The table of [`flow_rows`], markdown or plain.
pub fn render(rows: &[FlowRow], markdown: bool) -> String {
    let fmt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.4}"));
    let mut header = vec!["run".to_string(), "state".to_string()];
    for k in PairKind::ALL {
        header.push(format!("F {}", k.label()));
    }
    header.push("F max neighbour".into());
    header.push("G neighbour".into());
    header.push("G padded".into());
    header.push("decoder input shares".into());
    let body: Vec<Vec<String>> = rows
        .iter()
        .map(|r| {
            let mut row = vec![r.run.display().to_string(), r.state.to_string()];
            for k in PairKind::ALL {
                row.push(fmt(r.sums.mean_forecast(k)));
            }
            row.push(format!("{:.4}", r.sums.forecast_max[0]));
            row.push(fmt(r.sums.mean_features(PairKind::Neighbour)));
            row.push(fmt(r.sums.mean_features(PairKind::Padded)));
            let shares: Vec<String> = r
                .sums
                .shares()
                .iter()
                .map(|(n, s)| format!("{n} {:.0} %", s * 100.0))
                .collect();
            row.push(shares.join(", "));
            row
        })
        .collect();
    sgm_core::report::table(&header, &body, markdown)
}
