//! `--plot DIR`: the paper's qualitative figure for any run or baseline. For each chosen window,
//! one PNG: observed tracks (blue, dots at each step), ground truth (green), and the K modes (red,
//! opacity by probability), on equal axes in the dataset's unit. Windows are chosen by their mean
//! minADE: the best, the worst, and a seeded random sample.
//!
//! Where the window has true groups and the forecaster has community assignments (the model on
//! simulated data), a second PNG per window is the paper's Fig. 4 in three panels, left to
//! right: observed tracks coloured by true group, the same tracks coloured by discovered
//! community (argmax S), and S itself as a heatmap (one row per agent, top to bottom in agent
//! order; one column per community; white 0, dark blue 1). Matching colours across the first two
//! panels are not meaningful, only which agents share one. The robot is drawn in black. Plotters
//! is built without fonts, so panels carry no text.

use std::path::{Path, PathBuf};

use anyhow::{Result, anyhow};
use plotters::prelude::*;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use sgm_data::Window;

use crate::community::{argmax_labels, true_groups};
use crate::forecast::{WindowForecast, WindowScore};

/// Which windows to draw: `count` best, `count` worst and `count` random ones (distinct).
pub fn choose(scores: &[WindowScore], count: usize, seed: u64) -> Vec<(&'static str, usize)> {
    let mut by_error: Vec<&WindowScore> = scores.iter().collect();
    by_error.sort_by(|a, b| a.min_ade.total_cmp(&b.min_ade));
    let mut chosen: Vec<(&'static str, usize)> = Vec::new();
    let mut taken = std::collections::BTreeSet::new();
    for s in by_error.iter().take(count) {
        if taken.insert(s.index) {
            chosen.push(("best", s.index));
        }
    }
    for s in by_error.iter().rev().take(count) {
        if taken.insert(s.index) {
            chosen.push(("worst", s.index));
        }
    }
    let mut rng = StdRng::seed_from_u64(seed);
    let mut tries = 0;
    let mut random = 0;
    while random < count && tries < 100 * count.max(1) && !scores.is_empty() {
        tries += 1;
        let i = scores[rng.random_range(0..scores.len())].index;
        if taken.insert(i) {
            chosen.push(("random", i));
            random += 1;
        }
    }
    chosen
}

/// Centre and half-width of square axes around `points` with an 8 % margin (at least 0.5).
fn equal_axes(points: &[[f32; 2]]) -> (f64, f64, f64) {
    let (mut x0, mut x1, mut y0, mut y1) = (f32::MAX, f32::MIN, f32::MAX, f32::MIN);
    for p in points {
        x0 = x0.min(p[0]);
        x1 = x1.max(p[0]);
        y0 = y0.min(p[1]);
        y1 = y1.max(p[1]);
    }
    let half = ((x1 - x0).max(y1 - y0) * 0.54).max(0.5) as f64;
    (((x0 + x1) / 2.0) as f64, ((y0 + y1) / 2.0) as f64, half)
}

/// Draws one window to `path` (PNG).
pub fn draw_window(path: &Path, window: &Window, forecast: &WindowForecast) -> Result<()> {
    let mut all: Vec<[f32; 2]> = window.positions.clone();
    for agent in &forecast.modes {
        for mode in agent {
            all.extend(mode.iter().copied());
        }
    }
    let (cx, cy, half) = equal_axes(&all);
    let err = |e: &dyn std::fmt::Debug| anyhow!("{}: {e:?}", path.display());

    let root = BitMapBackend::new(path, (720, 720)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let mut chart = ChartBuilder::on(&root)
        .margin(12)
        .build_cartesian_2d(cx - half..cx + half, cy - half..cy + half)
        .map_err(|e| err(&e))?;
    let xy = |p: &[f32; 2]| (p[0] as f64, p[1] as f64);
    for (i, agent) in forecast.modes.iter().enumerate() {
        let max_p = forecast.probs[i]
            .iter()
            .copied()
            .fold(f32::MIN_POSITIVE, f32::max);
        let last = window.pos(i, window.t_obs - 1);
        for (k, mode) in agent.iter().enumerate() {
            let alpha = (0.15 + 0.85 * forecast.probs[i][k] / max_p) as f64;
            let line = std::iter::once(xy(&last)).chain(mode.iter().map(xy));
            chart
                .draw_series(LineSeries::new(line, RED.mix(alpha).stroke_width(2)))
                .map_err(|e| err(&e))?;
        }
        let track = window.track(i);
        let observed = &track[..window.t_obs];
        let truth = &track[window.t_obs - 1..];
        chart
            .draw_series(LineSeries::new(truth.iter().map(xy), GREEN.stroke_width(3)))
            .map_err(|e| err(&e))?;
        chart
            .draw_series(LineSeries::new(
                observed.iter().map(xy),
                BLUE.stroke_width(3),
            ))
            .map_err(|e| err(&e))?;
        chart
            .draw_series(
                observed
                    .iter()
                    .map(|p| Circle::new(xy(p), 3, BLUE.filled())),
            )
            .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

/// Small colour indices for labels, in order of first appearance.
fn colour_indices(labels: &[i64]) -> Vec<usize> {
    let mut seen: Vec<i64> = Vec::new();
    labels
        .iter()
        .map(|l| match seen.iter().position(|s| s == l) {
            Some(p) => p,
            None => {
                seen.push(*l);
                seen.len() - 1
            }
        })
        .collect()
}

/// Draws the community figure (see the module docs) of one window to `path`; returns false
/// (and writes nothing) when the window has no true groups or the forecast no assignments.
pub fn draw_communities(path: &Path, window: &Window, forecast: &WindowForecast) -> Result<bool> {
    let (Some(s), Some(_)) = (&forecast.assignments, true_groups(window)) else {
        return Ok(false);
    };
    let err = |e: &dyn std::fmt::Debug| anyhow!("{}: {e:?}", path.display());
    let n = window.num_agents();
    let truth: Vec<i64> = window
        .agents
        .iter()
        .enumerate()
        .map(|(i, a)| a.group.unwrap_or(-1 - i as i64))
        .collect();
    let found = argmax_labels(s);
    let observed: Vec<[f32; 2]> = (0..n)
        .flat_map(|i| window.track(i)[..window.t_obs].iter().copied())
        .collect();
    let (cx, cy, half) = equal_axes(&observed);
    let xy = |p: &[f32; 2]| (p[0] as f64, p[1] as f64);

    let root = BitMapBackend::new(path, (1560, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let panels = root.split_evenly((1, 3));
    for (panel, labels) in panels.iter().zip([&truth, &found]) {
        let colours = colour_indices(labels);
        let mut chart = ChartBuilder::on(panel)
            .margin(12)
            .build_cartesian_2d(cx - half..cx + half, cy - half..cy + half)
            .map_err(|e| err(&e))?;
        for (i, &colour) in colours.iter().enumerate() {
            let colour = if window.agents[i].is_robot {
                BLACK.to_rgba()
            } else {
                Palette99::pick(colour).to_rgba()
            };
            let observed = &window.track(i)[..window.t_obs];
            chart
                .draw_series(LineSeries::new(
                    observed.iter().map(xy),
                    colour.stroke_width(3),
                ))
                .map_err(|e| err(&e))?;
            chart
                .draw_series(std::iter::once(Circle::new(
                    xy(&observed[window.t_obs - 1]),
                    6,
                    colour.filled(),
                )))
                .map_err(|e| err(&e))?;
        }
    }
    let c = s.first().map_or(1, Vec::len).max(1);
    let mut heat = ChartBuilder::on(&panels[2])
        .margin(12)
        .build_cartesian_2d(0.0..c as f64, 0.0..n.max(1) as f64)
        .map_err(|e| err(&e))?;
    heat.draw_series(s.iter().enumerate().flat_map(|(i, row)| {
        row.iter().enumerate().map(move |(k, &v)| {
            let v = v.clamp(0.0, 1.0) as f64;
            let shade = |hi: f64| (255.0 - v * (255.0 - hi)) as u8;
            let top = (n - i) as f64;
            Rectangle::new(
                [(k as f64, top - 1.0), (k as f64 + 1.0, top)],
                RGBColor(shade(20.0), shade(50.0), shade(140.0)).filled(),
            )
        })
    }))
    .map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))?;
    Ok(true)
}

/// Draws the chosen windows of one scene into `dir` (and their community figures, where
/// [`draw_communities`] has one); returns the files written.
pub fn draw_chosen(
    dir: &Path,
    scene: &str,
    chosen: &[(&str, usize)],
    windows: &[Window],
    forecasts: &std::collections::BTreeMap<usize, WindowForecast>,
) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).map_err(|e| anyhow!("{}: {e}", dir.display()))?;
    let mut written = Vec::new();
    for (n, (kind, index)) in chosen.iter().enumerate() {
        let Some(forecast) = forecasts.get(index) else {
            continue;
        };
        let path = dir.join(format!("{scene}_{kind}_{n:02}_window{index}.png"));
        draw_window(&path, &windows[*index], forecast)?;
        written.push(path);
        let path = dir.join(format!(
            "{scene}_{kind}_{n:02}_window{index}_communities.png"
        ));
        if draw_communities(&path, &windows[*index], forecast)? {
            written.push(path);
        }
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_community_figure_needs_groups_and_assignments() {
        use sgm_data::{AgentInfo, CoordScale, Unit};
        let (t_obs, t_pred) = (3, 2);
        let positions = (0..3)
            .flat_map(|i| (0..t_obs + t_pred).map(move |t| [t as f32 * 0.4, i as f32]))
            .collect();
        let mut w = Window {
            scene: "toy".into(),
            source: "toy".into(),
            frames: (0..5).collect(),
            t_obs,
            t_pred,
            dt: 0.4,
            unit: Unit::Meters,
            coord_scale: CoordScale::IDENTITY,
            agents: (0..3)
                .map(|i| AgentInfo {
                    group: Some(i / 2),
                    ..AgentInfo::pedestrian(i)
                })
                .collect(),
            positions,
        };
        let mut f = WindowForecast {
            modes: vec![vec![vec![[0.0, 0.0]; t_pred]]; 3],
            probs: vec![vec![1.0]; 3],
            assignments: Some(vec![vec![0.9, 0.1], vec![0.8, 0.2], vec![0.3, 0.7]]),
        };
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.png");
        assert!(draw_communities(&path, &w, &f).unwrap());
        assert!(std::fs::read(&path).unwrap().starts_with(b"\x89PNG"));
        std::fs::remove_file(&path).unwrap();
        f.assignments = None;
        assert!(!draw_communities(&path, &w, &f).unwrap());
        f.assignments = Some(vec![vec![1.0, 0.0]; 3]);
        w.agents.iter_mut().for_each(|a| a.group = None);
        assert!(!draw_communities(&path, &w, &f).unwrap());
        assert!(!path.exists());
    }

    #[test]
    fn colours_follow_first_appearance() {
        assert_eq!(colour_indices(&[7, 3, 7, -2, 3]), vec![0, 1, 0, 2, 1]);
    }

    #[test]
    fn chooses_best_worst_and_random_without_repeats() {
        let scores: Vec<WindowScore> = (0..10)
            .map(|i| WindowScore {
                index: i,
                min_ade: (i as f32 - 4.5).abs(),
            })
            .collect();
        let c = choose(&scores, 2, 1);
        assert_eq!(&c[..2], &[("best", 4), ("best", 5)]);
        assert_eq!(&c[2..4], &[("worst", 9), ("worst", 0)]);
        assert_eq!(c.len(), 6);
        let mut idx: Vec<usize> = c.iter().map(|x| x.1).collect();
        idx.sort();
        idx.dedup();
        assert_eq!(idx.len(), 6);
    }
}
