//! Cutting a recording's rows into scene windows, the way the Social-GAN loader does.
//!
//! design §10, the protocol of every published ETH/UCY table: take the recording's unique frame
//! ids in order; a window is T = T_obs + T_pred consecutive unique frame ids, starting at every
//! `skip`-th index; an agent belongs to the window only if it has a row in each of the T frames;
//! the window is kept if it has at least `min_agents` such agents (default 2, which is Social-GAN's
//! `num_peds_considered > min_ped` with `min_ped = 1`). Agents are ordered by id, as
//! `np.unique` orders them. Frame gaps are not detected in this mode: the published numbers
//! include windows that span them.
//!
//! [`FrameIndexing::Grid`] is the gap-aware alternative (a switch, off for ETH/UCY by default):
//! the frames of a window starting at frame f0 are f0, f0 + s, …, f0 + (T-1)·s for the frame step s,
//! so a window never spans a gap. It is the default for user-supplied tracks, whose frame step is
//! known and whose gaps are real.
//!
//! Social-GAN only compares an agent's first and last frame inside the window; an agent that misses
//! a middle frame makes its loader fail on an array shape mismatch. We require all T frames, which
//! agrees with it on every file it can read and rejects only what it cannot handle.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::budget::{FileUsage, WindowBudget, window_bytes};
use crate::error::{DataError, Result};
use crate::window::{AgentInfo, CoordScale, Unit, Window};

/// One (frame, agent) observation read from a file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    /// Frame id.
    pub frame: i64,
    /// Agent id.
    pub agent: i64,
    /// Position, native units.
    pub pos: [f32; 2],
    /// Ground-truth group id, where the source has one.
    pub group: Option<i64>,
    /// 1-based line number in the source file, for error messages.
    pub line: usize,
}

/// How the frames of a window are chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "mode")]
pub enum FrameIndexing {
    /// T consecutive entries of the sorted unique frame ids (Social-GAN; ignores gaps).
    Unique,
    /// f0 + k·frame_step for k in 0..T (gap-aware).
    Grid {
        /// Frame ids per model step.
        frame_step: i64,
    },
}

/// How windows are cut from a recording.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindowSpec {
    /// Observed steps (T_obs), 8 on ETH/UCY and SDD.
    pub t_obs: usize,
    /// Predicted steps (T_pred), 12 on ETH/UCY and SDD.
    pub t_pred: usize,
    /// Stride between window starts, in unique frames (1: a window at every frame).
    pub skip: usize,
    /// Minimum number of agents present in all T frames for a window to be kept.
    pub min_agents: usize,
    /// How the T frames are chosen.
    pub frames: FrameIndexing,
}

impl WindowSpec {
    /// The Social-GAN protocol: 8 + 12 steps, skip 1, at least 2 agents, unique frame ids.
    pub fn social_gan() -> Self {
        Self {
            t_obs: 8,
            t_pred: 12,
            skip: 1,
            min_agents: 2,
            frames: FrameIndexing::Unique,
        }
    }

    /// T = T_obs + T_pred.
    pub fn seq_len(&self) -> usize {
        self.t_obs + self.t_pred
    }

    /// Rejects settings that cannot produce a window.
    pub fn validate(&self) -> Result<()> {
        if self.t_obs < 2 {
            return Err(DataError::config(
                "t_obs",
                format!(
                    "must be at least 2 (velocities need two observed steps), got {}",
                    self.t_obs
                ),
            ));
        }
        if self.t_pred < 1 {
            return Err(DataError::config("t_pred", "must be at least 1, got 0"));
        }
        if self.skip < 1 {
            return Err(DataError::config("skip", "must be at least 1, got 0"));
        }
        if self.min_agents < 1 {
            return Err(DataError::config("min_agents", "must be at least 1, got 0"));
        }
        if let FrameIndexing::Grid { frame_step } = self.frames
            && frame_step < 1
        {
            return Err(DataError::config(
                "frame_step",
                format!("must be a positive number of frame ids, got {frame_step}"),
            ));
        }
        Ok(())
    }
}

/// Checks a `dt` setting: positive, finite seconds per step.
pub(crate) fn check_dt(dt: f32) -> Result<()> {
    if !(dt.is_finite() && dt > 0.0) {
        return Err(DataError::config(
            "dt",
            format!("must be positive seconds, got {dt}"),
        ));
    }
    Ok(())
}

/// What a window inherits from the recording it is cut from.
#[derive(Debug, Clone, PartialEq)]
pub struct SourceInfo {
    /// Scene (recording) name.
    pub scene: String,
    /// Source file (for provenance).
    pub path: PathBuf,
    /// Seconds per step.
    pub dt: f32,
    /// Native unit.
    pub unit: Unit,
    /// Native → model scale.
    pub coord_scale: CoordScale,
    /// Id of the robot agent in this recording, if any.
    pub robot: Option<i64>,
}

/// Rejects a second row for the same (frame, agent).
///
/// `rows` are in file order; the error names both lines.
pub fn check_duplicates(path: &Path, rows: &[Row]) -> Result<()> {
    let mut seen: HashMap<(i64, i64), usize> = HashMap::with_capacity(rows.len());
    for r in rows {
        if let Some(&first_line) = seen.get(&(r.frame, r.agent)) {
            return Err(DataError::Duplicate {
                file: path.to_path_buf(),
                line: r.line,
                first_line,
                frame: r.frame,
                agent: r.agent,
            });
        }
        seen.insert((r.frame, r.agent), r.line);
    }
    Ok(())
}

/// Cuts one recording's rows into windows, charging each to `budget` before it is allocated.
///
/// Rows may be in any order; duplicates must already have been rejected by
/// [`check_duplicates`]. Returns the windows in order of their start frame.
///
/// # Errors
/// [`DataError::TooLarge`] at the first window that does not fit in `budget`, naming
/// `src.path`; nothing of this recording is kept then.
pub fn cut_windows(
    rows: &[Row],
    spec: &WindowSpec,
    src: &SourceInfo,
    budget: &mut WindowBudget,
) -> Result<Vec<Window>> {
    let t = spec.seq_len();
    // frame -> (agent -> row index), frames sorted.
    let mut by_frame: BTreeMap<i64, HashMap<i64, usize>> = BTreeMap::new();
    for (k, r) in rows.iter().enumerate() {
        by_frame.entry(r.frame).or_default().insert(r.agent, k);
    }
    let frames: Vec<i64> = by_frame.keys().copied().collect();
    let frame_set: HashSet<i64> = frames.iter().copied().collect();
    let source = src.path.display().to_string();
    let starts = match spec.frames {
        FrameIndexing::Unique => (frames.len() + 1).saturating_sub(t).div_ceil(spec.skip),
        FrameIndexing::Grid { .. } => frames.len().div_ceil(spec.skip),
    };
    let mut usage = FileUsage {
        starts,
        ..FileUsage::default()
    };

    let mut windows = Vec::new();
    let mut start = 0;
    while start < frames.len() {
        let window_frames: Option<Vec<i64>> = match spec.frames {
            FrameIndexing::Unique => frames.get(start..start + t).map(<[i64]>::to_vec),
            FrameIndexing::Grid { frame_step } => {
                let fs: Vec<i64> = (0..t as i64)
                    .map(|k| frames[start] + k * frame_step)
                    .collect();
                fs.iter().all(|f| frame_set.contains(f)).then_some(fs)
            }
        };
        usage.tried += 1;
        let Some(window_frames) = window_frames else {
            if matches!(spec.frames, FrameIndexing::Unique) {
                break; // fewer than T unique frames left
            }
            start += spec.skip;
            continue;
        };
        let first = &by_frame[&window_frames[0]];
        let mut agents: Vec<i64> = first
            .keys()
            .copied()
            .filter(|a| {
                window_frames[1..]
                    .iter()
                    .all(|f| by_frame[f].contains_key(a))
            })
            .collect();
        if agents.len() >= spec.min_agents {
            let bytes = window_bytes(agents.len(), t, &src.scene, &source);
            budget.charge_window(&src.path, &mut usage, agents.len(), bytes, || {
                format!(
                    "T = {t} steps, skip {}, min_agents {}",
                    spec.skip, spec.min_agents
                )
            })?;
            agents.sort_unstable();
            let mut positions = Vec::with_capacity(agents.len() * t);
            let mut infos = Vec::with_capacity(agents.len());
            for &a in &agents {
                for f in &window_frames {
                    positions.push(rows[by_frame[f][&a]].pos);
                }
                infos.push(AgentInfo {
                    id: a,
                    is_robot: src.robot == Some(a),
                    group: rows[first[&a]].group,
                });
            }
            windows.push(Window {
                scene: src.scene.clone(),
                source: source.clone(),
                frames: window_frames,
                t_obs: spec.t_obs,
                t_pred: spec.t_pred,
                dt: src.dt,
                unit: src.unit,
                coord_scale: src.coord_scale,
                agents: infos,
                positions,
            });
        }
        start += spec.skip;
    }
    Ok(windows)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `cut_windows` with no memory limit.
    fn cut(rows: &[Row], spec: &WindowSpec, src: &SourceInfo) -> Vec<Window> {
        cut_windows(rows, spec, src, &mut WindowBudget::unlimited()).unwrap()
    }

    fn src() -> SourceInfo {
        SourceInfo {
            scene: "s".into(),
            path: "s.txt".into(),
            dt: 0.4,
            unit: Unit::Meters,
            coord_scale: CoordScale::IDENTITY,
            robot: None,
        }
    }

    fn spec(t_obs: usize, t_pred: usize, min_agents: usize) -> WindowSpec {
        WindowSpec {
            t_obs,
            t_pred,
            skip: 1,
            min_agents,
            frames: FrameIndexing::Unique,
        }
    }

    /// Rows for `agent` at the given frames, x = frame, y = agent.
    fn track(agent: i64, frames: &[i64]) -> Vec<Row> {
        frames
            .iter()
            .map(|&f| Row {
                frame: f,
                agent,
                pos: [f as f32, agent as f32],
                group: None,
                line: 0,
            })
            .collect()
    }

    /// [`track`] for each of `agents`, all at the same frames.
    fn tracks(agents: &[i64], frames: &[i64]) -> Vec<Row> {
        agents.iter().flat_map(|&a| track(a, frames)).collect()
    }

    #[test]
    fn counts_follow_sliding_unique_frames() {
        // 6 frames, T = 3: starts 0..=3, both agents everywhere.
        let frames: Vec<i64> = (0..6).map(|f| f * 10).collect();
        let mut rows = track(2, &frames);
        rows.extend(track(1, &frames));
        let w = cut(&rows, &spec(2, 1, 2), &src());
        assert_eq!(w.len(), 4);
        assert_eq!(w[0].frames, vec![0, 10, 20]);
        assert_eq!(w[3].frames, vec![30, 40, 50]);
        // Sorted by id, positions agent-major.
        assert_eq!(w[1].agents[0].id, 1);
        assert_eq!(w[1].pos(0, 0), [10.0, 1.0]);
        assert_eq!(w[1].pos(1, 2), [30.0, 2.0]);
    }

    #[test]
    fn an_agent_missing_one_frame_is_left_out() {
        let frames: Vec<i64> = (0..5).map(|f| f * 10).collect();
        let mut rows = tracks(&[1, 2], &frames);
        rows.extend(track(3, &[0, 10, 30, 40])); // misses 20
        let w = cut(&rows, &spec(2, 1, 1), &src());
        assert_eq!(w.len(), 3);
        for win in &w {
            let ids: Vec<i64> = win.agents.iter().map(|a| a.id).collect();
            assert_eq!(ids, vec![1, 2], "frames {:?}", win.frames);
        }
    }

    #[test]
    fn min_agents_drops_windows_with_fewer_agents() {
        let frames: Vec<i64> = (0..4).map(|f| f * 10).collect();
        let mut rows = track(1, &frames);
        rows.extend(track(2, &frames[..3]));
        // T = 3: window [0,10,20] has 2 agents, [10,20,30] only agent 1.
        assert_eq!(cut(&rows, &spec(2, 1, 2), &src()).len(), 1);
        let all = cut(&rows, &spec(2, 1, 1), &src());
        assert_eq!(all.len(), 2);
        assert_eq!(all[1].num_agents(), 1);
    }

    #[test]
    fn unique_mode_spans_gaps_and_grid_mode_does_not() {
        let frames = [0, 10, 20, 100, 110, 120];
        let rows = tracks(&[1, 2], &frames);
        let unique = cut(&rows, &spec(2, 1, 2), &src());
        assert_eq!(unique.len(), 4, "Social-GAN cuts across the gap");
        let grid = WindowSpec {
            frames: FrameIndexing::Grid { frame_step: 10 },
            ..spec(2, 1, 2)
        };
        let gapless = cut(&rows, &grid, &src());
        assert_eq!(gapless.len(), 2);
        assert_eq!(gapless[0].frames, vec![0, 10, 20]);
        assert_eq!(gapless[1].frames, vec![100, 110, 120]);
    }

    #[test]
    fn grid_mode_uses_every_phase_of_dense_tracks() {
        // Annotated every frame, step 2: windows start at every frame.
        let frames: Vec<i64> = (0..7).collect();
        let rows = tracks(&[1, 2], &frames);
        let grid = WindowSpec {
            frames: FrameIndexing::Grid { frame_step: 2 },
            ..spec(2, 1, 2)
        };
        let w = cut(&rows, &grid, &src());
        let starts: Vec<Vec<i64>> = w.iter().map(|w| w.frames.clone()).collect();
        assert_eq!(
            starts,
            vec![vec![0, 2, 4], vec![1, 3, 5], vec![2, 4, 6]],
            "one window per start frame, frames two apart"
        );
    }

    #[test]
    fn skip_strides_window_starts() {
        let frames: Vec<i64> = (0..8).collect();
        let rows = tracks(&[1, 2], &frames);
        let s = WindowSpec {
            skip: 3,
            ..spec(2, 1, 2)
        };
        let starts: Vec<i64> = cut(&rows, &s, &src())
            .iter()
            .map(Window::start_frame)
            .collect();
        assert_eq!(starts, vec![0, 3]);
    }

    #[test]
    fn robot_and_groups_travel_with_agents() {
        let frames = [0, 1, 2];
        let mut rows = track(7, &frames);
        for r in track(4, &frames) {
            rows.push(Row {
                group: Some(9),
                ..r
            });
        }
        let s = SourceInfo {
            robot: Some(7),
            ..src()
        };
        let w = cut(&rows, &spec(2, 1, 2), &s);
        assert_eq!(w[0].agents[0].id, 4);
        assert_eq!(w[0].agents[0].group, Some(9));
        assert_eq!(w[0].robot_index(), Some(1));
    }

    #[test]
    fn windows_beyond_the_memory_budget_are_refused_before_they_are_allocated() {
        // 4 agents over 200 frames, 8 + 12 steps: 181 window starts, 181 windows.
        let frames: Vec<i64> = (0..200).collect();
        let rows: Vec<Row> = (1..=4).flat_map(|a| track(a, &frames)).collect();
        let s = WindowSpec::social_gan();
        let all = cut(&rows, &s, &src());
        assert_eq!(all.len(), 181);
        let one = window_bytes(4, 20, "s", "s.txt");
        assert!(one >= 4 * 20 * 8, "positions alone are 640 bytes");

        // Exactly enough: every window, and the budget used to the byte.
        let mut exact = WindowBudget::with_limit(181 * one);
        assert_eq!(cut_windows(&rows, &s, &src(), &mut exact).unwrap(), all);
        assert_eq!(exact.used(), exact.limit());

        // Ten windows' worth: the eleventh is refused, nothing is returned, and the error names
        // the file, the settings, the limit and an estimate of the whole file's need.
        let mut small = WindowBudget::with_limit(10 * one);
        let err = cut_windows(&rows, &s, &src(), &mut small).unwrap_err();
        assert!(matches!(err, DataError::TooLarge { .. }), "{err:?}");
        let msg = err.to_string();
        for want in [
            "s.txt: its windows would need about ",
            "10 windows with 40 agent-windows fit in the first 11 of 181 window starts",
            "T = 20 steps, skip 1, min_agents 2",
            "the window memory limit is ",
            "raise `skip`",
        ] {
            assert!(msg.contains(want), "missing `{want}` in: {msg}");
        }
        // The estimate extrapolates the 10 windows over the 181 starts: 164.5 windows' bytes.
        let estimate = (10 * one) as f64 / 11.0 * 181.0;
        let shown = bytesize::ByteSize(estimate as u64)
            .display()
            .iec()
            .to_string();
        assert!(msg.contains(&shown), "estimate {shown} in: {msg}");
        assert_eq!(small.used(), 10 * one, "the refused window charged nothing");

        // A budget shared by two files: the second file gets what the first left.
        let mut shared = WindowBudget::with_limit(181 * one + one);
        cut_windows(&rows, &s, &src(), &mut shared).unwrap();
        let err = cut_windows(&rows, &s, &src(), &mut shared).unwrap_err();
        assert!(
            err.to_string().contains("fit in the first 2 of 181"),
            "{err}"
        );
    }

    #[test]
    fn duplicates_name_both_lines() {
        let mut rows = track(1, &[0, 10]);
        rows[0].line = 1;
        rows[1].line = 2;
        rows.push(Row { line: 3, ..rows[1] });
        let err = check_duplicates(Path::new("f.txt"), &rows).unwrap_err();
        assert_eq!(
            err.to_string(),
            "f.txt:3: duplicate row for frame 10, agent 1 (first seen on line 2)"
        );
    }

    #[test]
    fn validate_rejects_degenerate_specs() {
        assert!(WindowSpec::social_gan().validate().is_ok());
        for bad in [
            WindowSpec {
                t_obs: 1,
                ..WindowSpec::social_gan()
            },
            WindowSpec {
                skip: 0,
                ..WindowSpec::social_gan()
            },
            WindowSpec {
                min_agents: 0,
                ..WindowSpec::social_gan()
            },
            WindowSpec {
                frames: FrameIndexing::Grid { frame_step: 0 },
                ..WindowSpec::social_gan()
            },
        ] {
            assert!(matches!(bad.validate(), Err(DataError::Config { .. })));
        }
    }
}
