//! `sgm-sim navigate --plot FILE`: one trial as a PNG, one panel per controller variant, left to
//! right as in the table. Each panel: every pedestrian's path (thin, coloured by group; people
//! walking alone in grey), the robot's path (thick black) with its start (square) and goal
//! (cross), and, at the frame where the robot came closest to a pedestrian, everyone's position
//! (dots) and the forecasts the controller was given then (red, opacity by probability). The
//! axes are the arena's, in metres. Plotters is built without fonts, so panels carry no text.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Result, anyhow};
use glam::DVec2;
use plotters::prelude::*;

use crate::navigate::{Traced, TrialTrace};

/// Draws `traces` (one per variant) of a trial on an arena of side `arena` to `path`.
pub fn draw_trial(path: &Path, traces: &[&TrialTrace], arena: f64, goal: DVec2) -> Result<()> {
    let err = |e: &dyn std::fmt::Debug| anyhow!("{}: {e:?}", path.display());
    let panels = traces.len().max(1);
    let root = BitMapBackend::new(path, (600 * panels as u32, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let h = arena / 2.0 + 1.0;
    for (area, trace) in root.split_evenly((1, panels)).iter().zip(traces) {
        let mut chart = ChartBuilder::on(area)
            .margin(10)
            .build_cartesian_2d(-h..h, -h..h)
            .map_err(|e| err(&e))?;
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(-arena / 2.0, -arena / 2.0), (arena / 2.0, arena / 2.0)],
                BLACK.mix(0.3).stroke_width(1),
            )))
            .map_err(|e| err(&e))?;
        // Paths per agent.
        let mut paths: BTreeMap<i64, (Traced, Vec<(f64, f64)>)> = BTreeMap::new();
        for frame in &trace.frames {
            for a in frame {
                paths
                    .entry(a.id)
                    .or_insert((*a, Vec::new()))
                    .1
                    .push((a.pos.x, a.pos.y));
            }
        }
        for (a, pts) in paths.values() {
            let (robot, group) = (&a.robot, &a.group);
            let style = match (robot, group) {
                (true, _) => BLACK.stroke_width(4),
                (false, Some(g)) => Palette99::pick(*g).stroke_width(2),
                (false, None) => RGBColor(150, 150, 150).stroke_width(1),
            };
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), style))
                .map_err(|e| err(&e))?;
            if *robot && let Some(&start) = pts.first() {
                chart
                    .draw_series(std::iter::once(Rectangle::new(
                        [
                            (start.0 - 0.2, start.1 - 0.2),
                            (start.0 + 0.2, start.1 + 0.2),
                        ],
                        BLACK.filled(),
                    )))
                    .map_err(|e| err(&e))?;
            }
        }
        chart
            .draw_series(std::iter::once(Cross::new(
                (goal.x, goal.y),
                8,
                BLACK.stroke_width(3),
            )))
            .map_err(|e| err(&e))?;
        // The closest frame: positions and forecasts.
        if let Some(closest) = &trace.closest
            && let Some(agents) = trace.frames.get(closest.frame)
        {
            for &Traced {
                pos: p,
                robot,
                group,
                ..
            } in agents
            {
                let colour = match (robot, group) {
                    (true, _) => BLACK.to_rgba(),
                    (false, Some(g)) => Palette99::pick(g).to_rgba(),
                    (false, None) => RGBColor(150, 150, 150).to_rgba(),
                };
                chart
                    .draw_series(std::iter::once(Circle::new(
                        (p.x, p.y),
                        if robot { 7 } else { 5 },
                        colour.filled(),
                    )))
                    .map_err(|e| err(&e))?;
            }
            for (id, modes) in &closest.forecasts {
                let Some(now) = agents.iter().find(|a| a.id == *id).map(|a| a.pos) else {
                    continue;
                };
                let max_p = modes.iter().map(|m| m.1).fold(1e-12, f64::max);
                for (mode, p) in modes {
                    let line =
                        std::iter::once((now.x, now.y)).chain(mode.iter().map(|q| (q.x, q.y)));
                    chart
                        .draw_series(LineSeries::new(
                            line,
                            RED.mix(0.1 + 0.8 * p / max_p).stroke_width(1),
                        ))
                        .map_err(|e| err(&e))?;
                }
            }
        }
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}
