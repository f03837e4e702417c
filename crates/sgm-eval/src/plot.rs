//! `--plot DIR`: the paper's qualitative figure for any run or baseline. For each chosen window,
//! one PNG: observed tracks (blue, a dot at each step; the robot's in black), ground truth
//! (green), the most probable mode (dark red, its probability written at its end while the
//! window has at most 16 agents) and the other modes (red, opacity by probability), on axes at
//! equal scale in the dataset's unit (metres, pixels for SDD), under a title naming the scene,
//! split, window, why it was chosen (best, worst, random), its minADE and the forecaster, with a
//! legend. Windows are chosen by their mean minADE: the best, the worst, and a seeded random
//! sample.
//!
//! Where the window has true groups and the forecaster has community assignments (the model on
//! simulated data), a second PNG per window is the paper's Fig. 4 in three panels, left to
//! right: observed tracks coloured by true group, the same tracks coloured by discovered
//! community (argmax S), people alone (or in a community of one) in grey, and S itself as a
//! heatmap (one row per agent, top to bottom in agent order; one column per community slot;
//! white 0, dark blue 1), with the window's ARI and NMI in the title (on its scored agents,
//! [`sgm_core::community::true_groups`], as the community table scores every window). Matching colours across
//! the first two panels are not meaningful, only which agents share one. Text, axes and legend:
//! [`sgm_core::figure`].

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow};
use plotters::prelude::*;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use sgm_data::Window;

use sgm_core::community::{Recovery, argmax_labels, on_scored, true_groups};
use sgm_core::figure::{self, Entry, Key, TextStyle, drawing};
use sgm_core::forecast::{WindowForecast, WindowScore};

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

/// What a figure's title says about where its window comes from.
#[derive(Debug, Clone, Copy)]
pub struct Caption<'a> {
    /// Scene (or dataset) label.
    pub scene: &'a str,
    /// Split name.
    pub split: &'a str,
    /// The forecaster's name (`SGM (runs/hotel/best)`, `CVM`, ...).
    pub method: &'a str,
}

/// Agents whose top-mode probability is written at its end, at most (beyond it the labels
/// would cover the tracks).
const MAX_PROBABILITY_LABELS: usize = 16;

/// Dark red of the most probable mode; the other modes are [`RED`] at their opacity.
const TOP_MODE: RGBColor = RGBColor(170, 0, 0);
/// Grey of people walking alone in the group panels.
const ALONE: RGBColor = RGBColor(150, 150, 150);
/// The heatmap's colour at S = 1.
const HEAT: RGBColor = RGBColor(20, 50, 140);

fn point(p: &[f32; 2]) -> (f64, f64) {
    (p[0] as f64, p[1] as f64)
}

/// Draws one window to `path` (PNG): the map with its modes, a title naming scene, split,
/// window, score and forecaster, and a legend.
pub fn draw_window(
    path: &Path,
    window: &Window,
    forecast: &WindowForecast,
    title: &[String],
) -> Result<()> {
    draw_window_inner(path, window, forecast, title).with_context(|| path.display().to_string())
}

fn draw_window_inner(
    path: &Path,
    window: &Window,
    forecast: &WindowForecast,
    title: &[String],
) -> Result<()> {
    let unit = window.unit.suffix();
    let root = BitMapBackend::new(path, (720 + figure::LEGEND_WIDTH, 790)).into_drawing_area();
    root.fill(&WHITE).map_err(drawing)?;
    let below = figure::title(&root, title)?;
    let (left, right) = figure::with_legend_column(&below);
    let mut all: Vec<(f64, f64)> = window.positions.iter().map(point).collect();
    for agent in &forecast.modes {
        for mode in agent {
            all.extend(mode.iter().map(point));
        }
    }
    let mut chart = figure::map_chart(&left, all, unit, 0.5)?;
    let n = forecast.modes.len();
    let mut robot = false;
    // Each agent's most probable mode: where it ends, and its probability.
    let mut top_ends: Vec<([f32; 2], f32)> = Vec::with_capacity(n);
    for (i, agent) in forecast.modes.iter().enumerate() {
        let probs = &forecast.probs[i];
        let max_p = probs.iter().copied().fold(f32::MIN_POSITIVE, f32::max);
        let last = window.pos(i, window.t_obs - 1);
        // Least probable first, so the most probable mode is drawn on top.
        let mut order: Vec<usize> = (0..agent.len()).collect();
        order.sort_by(|&a, &b| probs[a].total_cmp(&probs[b]));
        if let Some(&top) = order.last()
            && let Some(end) = agent[top].last()
        {
            top_ends.push((*end, probs[top]));
        }
        for (j, &k) in order.iter().enumerate() {
            let line = std::iter::once(point(&last)).chain(agent[k].iter().map(point));
            let style = if j + 1 == order.len() {
                TOP_MODE.stroke_width(3)
            } else {
                RED.mix((0.1 + 0.7 * probs[k] / max_p) as f64)
                    .stroke_width(2)
            };
            chart
                .draw_series(LineSeries::new(line, style))
                .map_err(drawing)?;
        }
        let track = window.track(i);
        let observed = &track[..window.t_obs];
        let truth = &track[window.t_obs - 1..];
        let colour = if window.agents[i].is_robot {
            robot = true;
            BLACK
        } else {
            BLUE
        };
        chart
            .draw_series(LineSeries::new(
                truth.iter().map(point),
                GREEN.stroke_width(3),
            ))
            .map_err(drawing)?;
        chart
            .draw_series(LineSeries::new(
                observed.iter().map(point),
                colour.stroke_width(3),
            ))
            .map_err(drawing)?;
        chart
            .draw_series(
                observed
                    .iter()
                    .map(|p| Circle::new(point(p), 3, colour.filled())),
            )
            .map_err(drawing)?;
    }
    // The top mode's probability at its end.
    let labelled = n <= MAX_PROBABILITY_LABELS;
    if labelled {
        let (bx, by) = left.get_base_pixel();
        let style = TextStyle::new(figure::TICK_SIZE - 1).colour(TOP_MODE);
        for (end, p) in &top_ends {
            let (px, py) = chart.backend_coord(&point(end));
            let (x, y) = (px - bx + 4, py - by);
            let label = format!("{p:.2}");
            // On a light box, so it reads over the modes.
            let w = figure::text_width(&label, style.size).ceil() as i32;
            let h = style.size as i32;
            left.draw(&Rectangle::new(
                [(x - 2, y - 1), (x + w + 2, y + h + 1)],
                WHITE.mix(0.8).filled(),
            ))
            .map_err(drawing)?;
            figure::draw_text(&left, &label, (x, y), style)?;
        }
    }
    let k = forecast.probs.first().map_or(0, Vec::len);
    let secs = |steps: usize| steps as f32 * window.dt;
    let mut entries = vec![
        Entry::new(
            Key::DottedLine(BLUE.to_rgba(), 3),
            format!(
                "observed: {} steps, {:.1} s",
                window.t_obs,
                secs(window.t_obs)
            ),
        ),
        Entry::new(
            Key::Line(GREEN.to_rgba(), 3),
            format!(
                "ground truth: {} steps, {:.1} s",
                window.t_pred,
                secs(window.t_pred)
            ),
        ),
        Entry::new(
            Key::Line(TOP_MODE.to_rgba(), 3),
            if labelled {
                "most probable mode,\nits probability at its end".to_string()
            } else {
                "most probable mode".to_string()
            },
        ),
        Entry::new(
            Key::Opacities(RED.to_rgba()),
            format!(
                "the other {} modes,\nopacity ∝ probability",
                k.saturating_sub(1)
            ),
        ),
    ];
    if robot {
        entries.push(Entry::new(
            Key::DottedLine(BLACK.to_rgba(), 3),
            "robot (observed)",
        ));
    }
    entries.push(Entry::new(
        Key::None,
        format!("{}, K = {k}; axes in {}", agents(n), unit_name(unit)),
    ));
    figure::legend(&right, &entries)?;
    root.present().map_err(drawing)?;
    Ok(())
}

/// `1 agent`, `2 agents`.
fn agents(n: usize) -> String {
    if n == 1 {
        "1 agent".into()
    } else {
        format!("{n} agents")
    }
}

/// `metres` or `pixels`.
fn unit_name(suffix: &str) -> &'static str {
    if suffix == "px" { "pixels" } else { "metres" }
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

/// Members per label.
fn sizes(labels: &[i64]) -> std::collections::BTreeMap<i64, usize> {
    let mut count = std::collections::BTreeMap::new();
    for l in labels {
        *count.entry(*l).or_insert(0) += 1;
    }
    count
}

/// Draws the community figure (see the module docs) of one window to `path`; returns false
/// (and writes nothing) when the window has no true groups or the forecast no assignments.
pub fn draw_communities(
    path: &Path,
    window: &Window,
    forecast: &WindowForecast,
    title: &[String],
) -> Result<bool> {
    let (Some(s), Some(scored)) = (&forecast.assignments, true_groups(window)) else {
        return Ok(false);
    };
    draw_communities_inner(path, window, s, &scored, title)
        .with_context(|| path.display().to_string())?;
    Ok(true)
}

fn draw_communities_inner(
    path: &Path,
    window: &Window,
    s: &[Vec<f32>],
    (idx, scored_truth): &(Vec<usize>, Vec<i64>),
    title: &[String],
) -> Result<()> {
    let n = window.num_agents();
    // Colours for every agent (someone without a group id is a group of one); the scores and
    // the counts on the scored agents only, as `sgm-eval`'s community table has them.
    let truth: Vec<i64> = window
        .agents
        .iter()
        .enumerate()
        .map(|(i, a)| a.group.unwrap_or(-1 - i as i64))
        .collect();
    let found = argmax_labels(s);
    let scored_found = on_scored(idx, &found);
    let Recovery { ari, nmi } = Recovery::between(scored_truth, &scored_found);
    let unit = window.unit.suffix();
    let observed: Vec<(f64, f64)> = (0..n)
        .flat_map(|i| window.track(i)[..window.t_obs].iter().map(point))
        .collect();

    let root = BitMapBackend::new(path, (3 * 540 + figure::LEGEND_WIDTH, 640)).into_drawing_area();
    root.fill(&WHITE).map_err(drawing)?;
    let mut lines = title.to_vec();
    lines.push(format!(
        "{}, {} scored (pedestrians with a group id) · found against true: ARI {ari:.2}, \
         NMI {nmi:.2}",
        agents(n),
        idx.len()
    ));
    let below = figure::title(&root, &lines)?;
    let (left, right) = figure::with_legend_column(&below);
    let panels = left.split_evenly((1, 3));
    let groups = |labels: &[i64]| {
        let count = sizes(labels);
        let together = count.values().filter(|&&c| c > 1).count();
        let alone = count.values().filter(|&&c| c == 1).count();
        (together, alone)
    };
    let (tg, ta) = groups(scored_truth);
    let (fg, fa) = groups(&scored_found);
    let captions = [
        format!("true groups: {tg}, and {ta} alone"),
        format!("communities (argmax S): {fg}, and {fa} alone"),
    ];
    for ((panel, labels), caption) in panels.iter().zip([&truth, &found]).zip(&captions) {
        let colours = colour_indices(labels);
        // Members among the pedestrians: someone whose community holds only the robot besides
        // them is alone, as the caption counts them.
        let pedestrians: Vec<i64> = (0..n)
            .filter(|&i| !window.agents[i].is_robot)
            .map(|i| labels[i])
            .collect();
        let count = sizes(&pedestrians);
        let area = figure::caption(panel, caption)?;
        let mut chart = figure::map_chart(&area, observed.iter().copied(), unit, 0.5)?;
        for (i, &colour) in colours.iter().enumerate() {
            let colour = if window.agents[i].is_robot {
                BLACK.to_rgba()
            } else if count.get(&labels[i]) == Some(&1) {
                ALONE.to_rgba()
            } else {
                Palette99::pick(colour).to_rgba()
            };
            let track = &window.track(i)[..window.t_obs];
            chart
                .draw_series(LineSeries::new(
                    track.iter().map(point),
                    colour.stroke_width(3),
                ))
                .map_err(drawing)?;
            chart
                .draw_series(std::iter::once(Circle::new(
                    point(&track[window.t_obs - 1]),
                    6,
                    colour.filled(),
                )))
                .map_err(drawing)?;
        }
    }
    // S as a heatmap: agent i's row at y = n − 1 − i (first agent on top), slot k at x = k.
    let c = s.first().map_or(1, Vec::len).max(1);
    let area = figure::caption(&panels[2], "soft assignments S")?;
    let mut heat = figure::chart(&area, (-0.5, c as f64 - 0.5), (-0.5, n.max(1) as f64 - 0.5))?;
    // Every slot; every agent up to 12, else every other (or sparser), first agent on top.
    let every = n.div_ceil(12).max(1);
    let slots = figure::Axis {
        ticks: (0..c).map(|k| (k as f64, format!("{}", k + 1))).collect(),
        name: "community slot".into(),
    };
    let agents = figure::Axis {
        ticks: (0..n)
            .step_by(every)
            .map(|i| ((n - 1 - i) as f64, format!("{}", i + 1)))
            .collect(),
        name: "agent (first on top)".into(),
    };
    heat.draw_series(s.iter().enumerate().flat_map(|(i, row)| {
        row.iter().enumerate().map(move |(k, &v)| {
            let y = (n - 1 - i) as f64;
            Rectangle::new(
                [(k as f64 - 0.5, y - 0.5), (k as f64 + 0.5, y + 0.5)],
                figure::shade(HEAT, v as f64).filled(),
            )
        })
    }))
    .map_err(drawing)?;
    figure::axes(&area, &heat, &slots, &agents, false)?;
    let swatches: Vec<RGBAColor> = (0..4).map(|i| Palette99::pick(i).to_rgba()).collect();
    let mut entries = vec![
        Entry::new(
            Key::Swatches(swatches),
            "one colour per group\n(left) or community\n(middle); colours are\nnot matched across them",
        ),
        Entry::new(
            Key::Line(ALONE.to_rgba(), 3),
            "walking alone / a\ncommunity of one",
        ),
        Entry::new(
            Key::Dot(RGBColor(90, 90, 90).to_rgba(), 6),
            "position at the last\nobserved step",
        ),
    ];
    if window.agents.iter().any(|a| a.is_robot) {
        entries.push(Entry::new(Key::Line(BLACK.to_rgba(), 3), "robot"));
    }
    entries.push(Entry::new(Key::Ramp(HEAT), "S from 0 (white) to 1"));
    entries.push(Entry::new(
        Key::None,
        format!(
            "observed {} steps; axes in {}",
            window.t_obs,
            unit_name(unit)
        ),
    ));
    figure::legend(&right, &entries)?;
    root.present().map_err(drawing)?;
    Ok(())
}

/// Draws the chosen windows of one scene into `dir` (and their community figures, where
/// [`draw_communities`] has one); returns the files written.
pub fn draw_chosen(
    dir: &Path,
    caption: Caption<'_>,
    chosen: &[(&str, usize)],
    windows: &[Window],
    forecasts: &std::collections::BTreeMap<usize, WindowForecast>,
    scores: &[WindowScore],
) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).map_err(|e| anyhow!("{}: {e}", dir.display()))?;
    let scene = caption.scene;
    let mut written = Vec::new();
    for (n, (kind, index)) in chosen.iter().enumerate() {
        let Some(forecast) = forecasts.get(index) else {
            continue;
        };
        let window = &windows[*index];
        let score = scores
            .iter()
            .find(|s| s.index == *index)
            .map(|s| format!(", minADE {:.3} {}", s.min_ade, window.unit.suffix()))
            .unwrap_or_default();
        let head = format!("{scene} {} · window {index} ({kind}{score})", caption.split);
        let title = [head, caption.method.to_string()];
        let path = dir.join(format!("{scene}_{kind}_{n:02}_window{index}.png"));
        draw_window(&path, window, forecast, &title)?;
        written.push(path);
        let path = dir.join(format!(
            "{scene}_{kind}_{n:02}_window{index}_communities.png"
        ));
        if draw_communities(&path, window, forecast, &title)? {
            written.push(path);
        }
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    use sgm_data::{AgentInfo, CoordScale, Unit};

    /// A window of `agents` walking along x in rows one apart, observed 3 steps, 2 to come.
    fn toy_window(agents: Vec<AgentInfo>, unit: Unit) -> Window {
        let (t_obs, t_pred) = (3, 2);
        let positions = (0..agents.len())
            .flat_map(|i| (0..t_obs + t_pred).map(move |t| [t as f32 * 0.4, i as f32]))
            .collect();
        Window {
            scene: "toy".into(),
            source: "toy".into(),
            frames: (0..5).collect(),
            t_obs,
            t_pred,
            dt: 0.4,
            unit,
            coord_scale: CoordScale::IDENTITY,
            agents,
            positions,
        }
    }

    #[test]
    fn the_community_figure_needs_groups_and_assignments() {
        let agents = (0..3)
            .map(|i| AgentInfo {
                group: Some(i / 2),
                ..AgentInfo::pedestrian(i)
            })
            .collect();
        let mut w = toy_window(agents, Unit::Meters);
        let t_pred = w.t_pred;
        let mut f = WindowForecast {
            modes: vec![vec![vec![[0.0, 0.0]; t_pred]]; 3],
            probs: vec![vec![1.0]; 3],
            assignments: Some(vec![vec![0.9, 0.1], vec![0.8, 0.2], vec![0.3, 0.7]]),
        };
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.png");
        let title = ["toy test · window 0".to_string()];
        assert!(draw_communities(&path, &w, &f, &title).unwrap());
        assert!(std::fs::read(&path).unwrap().starts_with(b"\x89PNG"));
        std::fs::remove_file(&path).unwrap();
        f.assignments = None;
        assert!(!draw_communities(&path, &w, &f, &title).unwrap());
        f.assignments = Some(vec![vec![1.0, 0.0]; 3]);
        w.agents.iter_mut().for_each(|a| a.group = None);
        assert!(!draw_communities(&path, &w, &f, &title).unwrap());
        assert!(!path.exists());
    }

    #[test]
    fn a_window_figure_is_drawn_and_its_errors_name_the_file() {
        let mut agents: Vec<AgentInfo> = (0..2).map(AgentInfo::pedestrian).collect();
        agents[1].is_robot = true;
        let w = toy_window(agents, Unit::Pixels);
        let mode = |dy: f32| vec![[1.2, dy], [1.6, dy]];
        let f = WindowForecast {
            modes: vec![vec![mode(0.0), mode(0.3)], vec![mode(1.0), mode(1.4)]],
            probs: vec![vec![0.2, 0.8], vec![0.5, 0.5]],
            assignments: None,
        };
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("w.png");
        let title = ["toy test · window 0 (best)".to_string(), "CVM".to_string()];
        draw_window(&path, &w, &f, &title).unwrap();
        assert!(std::fs::read(&path).unwrap().starts_with(b"\x89PNG"));
        assert_eq!(super::agents(1), "1 agent");
        assert_eq!(unit_name(w.unit.suffix()), "pixels");
        let bad = dir.path().join("missing").join("w.png");
        let e = draw_window(&bad, &w, &f, &title).unwrap_err();
        assert!(format!("{e:#}").contains("w.png"), "{e:#}");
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
