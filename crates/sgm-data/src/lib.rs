//! # sgm-data
//!
//! Trajectory data for Social Graph Mamba: ETH/UCY (leave-one-out), the Stanford Drone Dataset
//! (TrajNet split), a user's own tracks and simulated crowds (with robot and group labels), cut into scene [`Window`]s exactly as the published
//! protocols do, then padded into [`SceneBatch`]es of Burn tensors.
//!
//! ```text
//! files ──► parse (Row, file:line errors) ──► cut_windows (Social-GAN) ──► Window ──► SceneBatch
//!                                                                   └─ RandomRotation (train)
//! ```
//!
//! Entry point: [`DatasetConfig::load`] with a data directory ([`data_dir`]) and a [`Split`].
//! This crate knows nothing of the model; the model knows nothing of files.

pub mod augment;
pub mod batch;
pub mod budget;
pub mod cli;
pub mod dataset;
pub mod error;
pub mod ethucy;
pub mod io;
pub mod sdd;
pub mod sim;
pub mod split;
pub mod tracks;
pub mod window;
pub mod windowing;

pub use augment::{RandomRotation, RandomSpeed, rotate_window, scale_window};
pub use batch::{SceneBatch, SceneBatcher};
pub use budget::{MAX_WINDOW_MEMORY_ENV, WindowBudget};
pub use dataset::{DatasetConfig, SplitData, SplitStats, mean_observed_speed};
pub use error::{DataError, Result};
pub use ethucy::EthUcyConfig;
pub use sdd::SddConfig;
pub use sim::{GenerateSpec, SimAgent, SimConfig};
pub use split::{DATA_DIR_ENV, EthUcyScene, Split, data_dir};
pub use tracks::{Homography, TracksConfig};
pub use window::{AgentInfo, CoordScale, Unit, Window};
pub use windowing::{FrameIndexing, WindowSpec};
