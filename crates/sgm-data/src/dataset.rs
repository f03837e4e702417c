//! One entry point for every source: [`DatasetConfig`] → [`SplitData`] (windows + counts).
//!
//! This is the `[data]` section of a training config. `dataset` picks the source and the other
//! keys are that source's settings; unknown keys are errors.
//!
//! ```toml
//! [data]
//! dataset = "eth_ucy"
//! scene = "hotel"
//! ```

use std::path::{Path, PathBuf};

use burn::data::dataset::InMemDataset;
use serde::{Deserialize, Serialize};

use crate::budget::{WindowBudget, window_bytes};
use crate::error::{DataError, Result};
use crate::ethucy::{EthUcyConfig, count_frames};
use crate::sdd::SddConfig;
use crate::sim::SimConfig;
use crate::split::Split;
use crate::tracks::TracksConfig;
use crate::window::{Unit, Window};
use crate::windowing::{Row, SourceInfo, WindowSpec, cut_windows};

/// A data source and its settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "dataset", rename_all = "snake_case")]
pub enum DatasetConfig {
    /// ETH/UCY leave-one-out (`<data_dir>/eth_ucy/<scene>/`).
    EthUcy(EthUcyConfig),
    /// Stanford Drone Dataset, TrajNet split (`<data_dir>/sdd/`).
    Sdd(SddConfig),
    /// A user's own tracks CSV.
    Tracks(TracksConfig),
    /// Simulated crowds from `sgm-sim generate` (`<data_dir>/sim/`), with robot and groups.
    Sim(SimConfig),
}

impl DatasetConfig {
    /// Short name: `eth_ucy`, `sdd`, `tracks` or `sim`.
    pub fn name(&self) -> &'static str {
        match self {
            DatasetConfig::EthUcy(_) => "eth_ucy",
            DatasetConfig::Sdd(_) => "sdd",
            DatasetConfig::Tracks(_) => "tracks",
            DatasetConfig::Sim(_) => "sim",
        }
    }

    /// The scene label used for run directories and tables.
    pub fn scene_label(&self) -> String {
        match self {
            DatasetConfig::EthUcy(c) => c.scene.name().into(),
            DatasetConfig::Sdd(_) => "sdd".into(),
            DatasetConfig::Tracks(c) => c.name.clone(),
            DatasetConfig::Sim(_) => "sim".into(),
        }
    }

    /// Unit of the native coordinates, and of every metric on this source.
    pub fn unit(&self) -> Unit {
        match self {
            DatasetConfig::EthUcy(_) => Unit::Meters,
            DatasetConfig::Sdd(_) => Unit::Pixels,
            DatasetConfig::Tracks(c) => c.unit(),
            DatasetConfig::Sim(_) => Unit::Meters,
        }
    }

    /// Loads one split; `data_dir` is where relative dataset paths are resolved.
    pub fn load(&self, data_dir: &Path, split: Split) -> Result<SplitData> {
        match self {
            DatasetConfig::EthUcy(c) => c.load(data_dir, split),
            DatasetConfig::Sdd(c) => c.load(data_dir, split),
            DatasetConfig::Tracks(c) => c.load(data_dir, split),
            DatasetConfig::Sim(c) => c.load(data_dir, split),
        }
    }
}

/// The windows of one split, with what they came from.
#[derive(Debug, Clone, PartialEq)]
pub struct SplitData {
    /// Human-readable name, e.g. `eth_ucy hotel/val`.
    pub name: String,
    /// Which split this is.
    pub split: Split,
    /// Files read, in order.
    pub files: Vec<PathBuf>,
    /// Distinct frame ids, summed over files (or scenes).
    pub frames: usize,
    /// Data rows read.
    pub rows: usize,
    /// Files (of `files`) that hold no data row.
    pub empty_files: Vec<PathBuf>,
    /// The windows, file by file in order of start frame.
    pub windows: Vec<Window>,
    /// What the windows may take of memory, and what they take ([`crate::budget`]).
    pub budget: WindowBudget,
}

impl SplitData {
    /// An empty split to fill with [`SplitData::add_file`], its window memory limit read from
    /// the environment ([`WindowBudget::from_env`]).
    ///
    /// # Errors
    /// An `SGM_MAX_WINDOW_MEMORY` that is not a byte size.
    pub fn new(name: String, split: Split) -> Result<Self> {
        Ok(Self::with_budget(name, split, WindowBudget::from_env()?))
    }

    /// An empty split whose windows may take what `budget` allows.
    pub fn with_budget(name: String, split: Split, budget: WindowBudget) -> Self {
        Self {
            name,
            split,
            files: Vec::new(),
            frames: 0,
            rows: 0,
            empty_files: Vec::new(),
            windows: Vec::new(),
            budget,
        }
    }

    /// Records one file holding one recording: its rows, and the windows cut from them.
    ///
    /// # Errors
    /// [`DataError::TooLarge`] when the windows do not fit in what is left of the budget.
    pub fn add_file(
        &mut self,
        path: PathBuf,
        rows: &[Row],
        spec: &WindowSpec,
        src: &SourceInfo,
    ) -> Result<()> {
        if rows.is_empty() {
            self.empty_files.push(path.clone());
        }
        self.files.push(path);
        self.add_recording(rows, spec, src)
    }

    /// Cuts one recording's rows into windows and adds them (the file is recorded by the caller).
    ///
    /// # Errors
    /// [`DataError::TooLarge`] when the windows do not fit in what is left of the budget.
    pub fn add_recording(
        &mut self,
        rows: &[Row],
        spec: &WindowSpec,
        src: &SourceInfo,
    ) -> Result<()> {
        let windows = cut_windows(rows, spec, src, &mut self.budget)?;
        self.frames += count_frames(rows);
        self.rows += rows.len();
        self.windows.extend(windows);
        Ok(())
    }

    /// Errors when no window came out ("a split that yields no window").
    pub fn ensure_windows(&self, spec: &WindowSpec) -> Result<()> {
        if self.windows.is_empty() {
            let empty = match self.empty_files.as_slice() {
                [] => String::new(),
                files => format!(
                    "; empty (no data row): {}",
                    files
                        .iter()
                        .map(|p| p.display().to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            };
            return Err(DataError::NoWindows {
                what: self.name.clone(),
                detail: format!(
                    "{} file(s), {} rows{empty}; a window needs {} consecutive frames with at \
                     least {} agent(s) present in all of them",
                    self.files.len(),
                    self.rows,
                    spec.seq_len(),
                    spec.min_agents
                ),
            });
        }
        Ok(())
    }

    /// Counts for tables and `sgm-data stats`.
    pub fn stats(&self) -> SplitStats {
        SplitStats {
            files: self.files.len(),
            windows: self.windows.len(),
            agents: self.windows.iter().map(Window::num_agents).sum(),
            frames: self.frames,
            rows: self.rows,
            max_agents: self
                .windows
                .iter()
                .map(Window::num_agents)
                .max()
                .unwrap_or(0),
            window_bytes: self
                .windows
                .iter()
                .map(|w| window_bytes(w.num_agents(), w.frames.len(), &w.scene, &w.source))
                .sum(),
            mean_speed: mean_observed_speed(&self.windows),
        }
    }

    /// The windows as a Burn dataset, for a `DataLoader`.
    pub fn into_dataset(self) -> InMemDataset<Window> {
        InMemDataset::new(self.windows)
    }
}

/// Mean of [`Window::observed_speed`] over every agent-window (the average a metric takes; an
/// agent in several overlapping windows counts once per window); 0 without agents.
pub fn mean_observed_speed(windows: &[Window]) -> f64 {
    let (sum, count) = windows.iter().fold((0.0, 0usize), |(sum, count), w| {
        let s: f64 = (0..w.num_agents()).map(|i| w.observed_speed(i)).sum();
        (sum + s, count + w.num_agents())
    });
    if count == 0 { 0.0 } else { sum / count as f64 }
}

/// Counts of one split.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SplitStats {
    /// Files (ETH/UCY) or scenes (SDD) read.
    pub files: usize,
    /// Scene windows.
    pub windows: usize,
    /// Agent-windows: the number of trajectories a metric averages over.
    pub agents: usize,
    /// Distinct frame ids, summed over files.
    pub frames: usize,
    /// Data rows read.
    pub rows: usize,
    /// Largest number of agents in one window (the padded N of a batch holding it).
    pub max_agents: usize,
    /// Memory the windows hold, heap included ([`crate::budget::window_bytes`]).
    pub window_bytes: u64,
    /// Mean observed speed of the agent-windows ([`mean_observed_speed`]), native units per
    /// second (m/s for ETH/UCY and sim, px/s for SDD): how fast the split's walkers move.
    pub mean_speed: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_speed_averages_over_agent_windows() {
        use crate::window::tests::straight_window;
        let moving = straight_window(3, 8, 12); // every agent at 1.3975 m/s
        let mut standing = straight_window(1, 8, 12);
        standing.positions.fill([1.0, 1.0]);
        let v = 0.5f64.hypot(0.25) / 0.4;
        assert!((mean_observed_speed(std::slice::from_ref(&moving)) - v).abs() < 1e-6);
        // Three agents at v and one standing: 3v / 4, not the mean of the two windows' means.
        let mean = mean_observed_speed(&[moving, standing]);
        assert!((mean - 0.75 * v).abs() < 1e-6, "{mean}");
        assert_eq!(mean_observed_speed(&[]), 0.0);
    }

    #[test]
    fn config_sections_parse_with_defaults_and_reject_unknown_keys() {
        let c: DatasetConfig =
            toml::from_str("dataset = \"eth_ucy\"\nscene = \"hotel\"\n").unwrap();
        let DatasetConfig::EthUcy(e) = &c else {
            panic!("{c:?}")
        };
        assert_eq!(e, &EthUcyConfig::new(crate::split::EthUcyScene::Hotel));
        assert_eq!(c.scene_label(), "hotel");

        let err = toml::from_str::<DatasetConfig>(
            "dataset = \"eth_ucy\"\nscene = \"hotel\"\nmin_agent = 3\n",
        )
        .unwrap_err();
        assert!(err.to_string().contains("min_agent"), "{err}");
        let err = toml::from_str::<DatasetConfig>("dataset = \"eth_ucy\"\nscene = \"mars\"\n")
            .unwrap_err();
        assert!(err.to_string().contains("mars"), "{err}");
        let err = toml::from_str::<DatasetConfig>("dataset = \"kitti\"\n").unwrap_err();
        assert!(err.to_string().contains("kitti"), "{err}");
    }
}
