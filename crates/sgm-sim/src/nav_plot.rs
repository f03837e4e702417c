//! `sgm-sim navigate --plot FILE`: one trial as a PNG, one panel per controller variant, left to
//! right as in the table, each titled with its controller and how the trial ended. Each panel:
//! every pedestrian's path (coloured by group; people walking alone in grey), the robot's path
//! (thick black) with its start (square) and goal (cross), and, at the frame where the robot came
//! closest to a pedestrian, everyone's position (dots) and the forecasts the controller was given
//! then (red, opacity by probability). The axes are the arena's, in metres; a legend column on
//! the right says what is what (text and axes: `sgm_core::figure`).

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, Result};
use glam::DVec2;
use plotters::prelude::*;
use sgm_core::figure::{self, Entry, Key, drawing};

use crate::navigate::{Traced, TrialResult, TrialTrace};

/// Grey of pedestrians walking alone.
const ALONE: RGBColor = RGBColor(150, 150, 150);

/// One panel: a controller's run of the trial.
#[derive(Debug, Clone, Copy)]
pub struct Panel<'a> {
    /// The controller's name (as in the table).
    pub label: &'a str,
    /// What it recorded.
    pub trace: &'a TrialTrace,
    /// How the trial went.
    pub result: &'a TrialResult,
}

/// An agent's colour: the robot black, a pedestrian its group's, one walking alone grey.
fn colour(a: &Traced) -> RGBAColor {
    match (a.robot, a.group) {
        (true, _) => BLACK.to_rgba(),
        (false, Some(g)) => Palette99::pick(g).to_rgba(),
        (false, None) => ALONE.to_rgba(),
    }
}

/// How a trial ended, in a few words.
fn outcome(r: &TrialResult) -> String {
    let end = match (r.collided, r.time_to_goal) {
        (true, Some(t)) => format!("collision, goal in {t:.1} s"),
        (true, None) => "collision".to_string(),
        (false, Some(t)) => format!("goal in {t:.1} s"),
        (false, None) => "timeout".to_string(),
    };
    format!("{end}, clearance {:.2} m", r.min_clearance)
}

/// Draws `panels` of a trial on an arena of side `arena` (m) with the robot's `goal` to `path`,
/// under `title` (its lines); `frame_dt` (s) dates the closest approach.
pub fn draw_trial(
    path: &Path,
    panels: &[Panel<'_>],
    arena: f64,
    goal: DVec2,
    frame_dt: f64,
    title: &[String],
) -> Result<()> {
    let draw = || -> Result<()> {
        let count = panels.len().max(1);
        let size = (560 * count as u32 + figure::LEGEND_WIDTH, 690);
        let root = BitMapBackend::new(path, size).into_drawing_area();
        root.fill(&WHITE).map_err(drawing)?;
        let below = figure::title(&root, title)?;
        let (left, right) = figure::with_legend_column(&below);
        let h = arena / 2.0 + 0.5;
        let mut any_forecast = false;
        for (area, panel) in left.split_evenly((1, count)).iter().zip(panels) {
            let trace = panel.trace;
            let area =
                figure::caption(area, &format!("{}: {}", panel.label, outcome(panel.result)))?;
            let mut chart = figure::map_chart(&area, [(-h, -h), (h, h)], "m", 0.5)?;
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(-arena / 2.0, -arena / 2.0), (arena / 2.0, arena / 2.0)],
                    BLACK.mix(0.3).stroke_width(1),
                )))
                .map_err(drawing)?;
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
            // Pedestrians first, the robot on top.
            let mut order: Vec<&(Traced, Vec<(f64, f64)>)> = paths.values().collect();
            order.sort_by_key(|(a, _)| a.robot);
            for (a, pts) in order {
                let width = match (a.robot, a.group) {
                    (true, _) => 4,
                    (false, Some(_)) => 2,
                    (false, None) => 1,
                };
                let style = colour(a).stroke_width(width);
                chart
                    .draw_series(LineSeries::new(pts.iter().copied(), style))
                    .map_err(drawing)?;
                if a.robot
                    && let Some(&start) = pts.first()
                {
                    chart
                        .draw_series(std::iter::once(Rectangle::new(
                            [
                                (start.0 - 0.2, start.1 - 0.2),
                                (start.0 + 0.2, start.1 + 0.2),
                            ],
                            BLACK.filled(),
                        )))
                        .map_err(drawing)?;
                }
            }
            chart
                .draw_series(std::iter::once(Cross::new(
                    (goal.x, goal.y),
                    8,
                    BLACK.stroke_width(3),
                )))
                .map_err(drawing)?;
            // The closest frame: positions and forecasts.
            if let Some(closest) = &trace.closest
                && let Some(agents) = trace.frames.get(closest.frame)
            {
                for (id, modes) in &closest.forecasts {
                    let Some(now) = agents.iter().find(|a| a.id == *id).map(|a| a.pos) else {
                        continue;
                    };
                    let max_p = modes.iter().map(|m| m.1).fold(1e-12, f64::max);
                    for (mode, p) in modes {
                        any_forecast = true;
                        let line =
                            std::iter::once((now.x, now.y)).chain(mode.iter().map(|q| (q.x, q.y)));
                        chart
                            .draw_series(LineSeries::new(
                                line,
                                RED.mix(0.1 + 0.8 * p / max_p).stroke_width(1),
                            ))
                            .map_err(drawing)?;
                    }
                }
                for a in agents {
                    chart
                        .draw_series(std::iter::once(Circle::new(
                            (a.pos.x, a.pos.y),
                            if a.robot { 7 } else { 5 },
                            colour(a).filled(),
                        )))
                        .map_err(drawing)?;
                }
            }
        }
        let closest_at = panels
            .iter()
            .filter_map(|p| p.trace.closest.as_ref())
            .map(|c| format!("{:.1}", c.frame as f64 * frame_dt))
            .collect::<Vec<_>>()
            .join(" / ");
        let swatches: Vec<RGBAColor> = (0..4).map(|i| Palette99::pick(i).to_rgba()).collect();
        let mut entries = vec![
            Entry::new(Key::Line(BLACK.to_rgba(), 4), "robot's path"),
            Entry::new(Key::Square(BLACK.to_rgba()), "robot's start"),
            Entry::new(Key::Cross(BLACK.to_rgba()), "robot's goal"),
            Entry::new(
                Key::Swatches(swatches),
                "pedestrians in a group,\none colour per group",
            ),
            Entry::new(Key::Line(ALONE.to_rgba(), 1), "pedestrians walking alone"),
            Entry::new(
                Key::Dot(RGBColor(90, 90, 90).to_rgba(), 5),
                format!("everyone at the robot's\nclosest approach\n(t = {closest_at} s)"),
            ),
        ];
        if any_forecast {
            entries.push(Entry::new(
                Key::Opacities(RED.to_rgba()),
                "forecasts the controller\nhad then, opacity ∝ p",
            ));
        }
        entries.push(Entry::new(
            Key::Line(BLACK.mix(0.3), 1),
            "arena; axes in metres",
        ));
        figure::legend(&right, &entries)?;
        root.present().map_err(drawing)?;
        Ok(())
    };
    draw().with_context(|| path.display().to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::navigate::Closest;

    fn traced(id: i64, x: f64, y: f64, robot: bool, group: Option<usize>) -> Traced {
        Traced {
            id,
            pos: DVec2::new(x, y),
            robot,
            group,
        }
    }

    #[test]
    fn a_trial_draws_one_panel_per_controller_with_its_outcome() {
        // A robot walking right past a pair and a loner, closest at frame 1, with a forecast.
        let frames: Vec<Vec<Traced>> = (0..3)
            .map(|t| {
                let t = t as f64;
                vec![
                    traced(0, -3.0 + t, 0.0, true, None),
                    traced(1, 1.0, 2.0 - t, false, Some(0)),
                    traced(2, 1.5, 2.0 - t, false, Some(0)),
                    traced(3, -1.0, -2.0 + t, false, None),
                ]
            })
            .collect();
        let forecast = vec![(vec![DVec2::new(1.0, 0.5), DVec2::new(1.0, 0.0)], 0.7)];
        let trace = TrialTrace {
            frames,
            closest: Some(Closest {
                frame: 1,
                forecasts: vec![(1, forecast)],
            }),
        };
        let result = |collided: bool, time_to_goal: Option<f64>| TrialResult {
            reached: time_to_goal.is_some(),
            collided,
            time_to_goal,
            min_clearance: 0.4,
            min_ttc: 1.0,
            first_contact: None,
            predict_ms: 0.0,
            frames: 3,
        };
        let (ok, hit) = (result(false, Some(2.0)), result(true, None));
        assert_eq!(outcome(&ok), "goal in 2.0 s, clearance 0.40 m");
        assert_eq!(outcome(&hit), "collision, clearance 0.40 m");
        assert_eq!(
            outcome(&result(true, Some(3.0))),
            "collision, goal in 3.0 s, clearance 0.40 m"
        );
        assert_eq!(outcome(&result(false, None)), "timeout, clearance 0.40 m");
        let panels = [
            Panel {
                label: "SFM",
                trace: &trace,
                result: &hit,
            },
            Panel {
                label: "SFM + CV",
                trace: &trace,
                result: &ok,
            },
        ];
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("trial.png");
        let title = ["navigate · trial 0".to_string()];
        draw_trial(&path, &panels, 8.0, DVec2::new(4.0, 0.0), 0.1, &title).unwrap();
        let png = std::fs::read(&path).unwrap();
        assert!(png.starts_with(b"\x89PNG"));
        // Into a folder that does not exist: the error names the file.
        let bad = dir.path().join("missing").join("trial.png");
        let e = draw_trial(&bad, &panels, 8.0, DVec2::ZERO, 0.1, &title).unwrap_err();
        assert!(format!("{e:#}").contains("trial.png"), "{e:#}");
    }
}
