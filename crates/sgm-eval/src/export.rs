//! `--export-predictions`: every mode of every agent with its ground truth, as CSV
//! `scene,window,agent,mode,prob,t,x,y,gt_x,gt_y` in the dataset's unit, so anyone can re-score
//! the predictions with their own tools.

use std::io::Write;

use anyhow::Result;
use sgm_data::Window;

use sgm_core::forecast::{WindowForecast, future};

/// Header of the export CSV.
pub const HEADER: [&str; 10] = [
    "scene", "window", "agent", "mode", "prob", "t", "x", "y", "gt_x", "gt_y",
];

/// Writes rows for one window. `window_index` is its index in the split; `agent` is the
/// dataset's agent id.
pub fn write_window<W: Write>(
    out: &mut csv::Writer<W>,
    window_index: usize,
    window: &Window,
    forecast: &WindowForecast,
) -> Result<()> {
    for (i, agent) in window.agents.iter().enumerate() {
        let truth = future(window, i);
        for (k, mode) in forecast.modes[i].iter().enumerate() {
            let prob = forecast.probs[i][k];
            for (t, (p, g)) in mode.iter().zip(truth).enumerate() {
                out.write_record([
                    window.scene.clone(),
                    window_index.to_string(),
                    agent.id.to_string(),
                    k.to_string(),
                    format!("{prob:.6}"),
                    t.to_string(),
                    format!("{:.4}", p[0]),
                    format!("{:.4}", p[1]),
                    format!("{:.4}", g[0]),
                    format!("{:.4}", g[1]),
                ])?;
            }
        }
    }
    Ok(())
}
