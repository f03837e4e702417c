//! # sgm-train
//!
//! The trainer behind `sgm-train --config configs/eth.toml` (paper Sec. III-H-3, design §8-9):
//! a TOML config ([`config`]), AdamW with per-step linear warmup then cosine to a floor
//! ([`schedule`]), gradient clipping by the global norm ([`clip`]), the best-of-K loss, seeded
//! rotation augmentation, per-epoch validation, and a self-describing, resumable run directory
//! ([`checkpoint`]). One step, in f32 or mixed f16 precision, is [`step`]; setting a run up is
//! [`setup`]; an epoch, its validation and its record are [`epoch`]; the loop that runs them is
//! [`train_loop`].

pub mod checkpoint;
pub mod clip;
pub mod config;
pub mod epoch;
pub mod fault;
pub mod progress;
pub mod schedule;
pub mod setup;
pub mod step;
pub mod train_loop;

pub use config::{ModelSection, SavedRun, TrainConfig, TrainFile};
pub use schedule::WarmupCosine;
pub use sgm_model::Preset;
pub use step::{LossScale, Precision, StepConfig, StepStats, train_step};
pub use train_loop::{TrainOptions, TrainSummary, train};
