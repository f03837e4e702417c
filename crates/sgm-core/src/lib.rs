//! # sgm-core
//!
//! What scores and runs a Social Graph Mamba model, shared by `sgm-train`, `sgm-eval`,
//! `sgm-sim` and `sgm-predict`, and beneath all of them:
//!
//! - the run directory ([`run`]): its layout, defined once for the trainer that writes it and
//!   the tools that read it, and its `metrics.csv` ([`epoch_log`]);
//! - the one scoring path from forecasters to a table, baselines beside the model
//!   ([`score`]), and a run's best checkpoint scored ([`score_run`]);
//! - one evaluation loop for the model and the baselines ([`forecast`]), the protocol's pure
//!   metric functions ([`metrics`], design §10), TrajNet++'s collision rates ([`collision`]),
//!   constant velocity and CVM-S ([`baselines`]), and community recovery against true groups
//!   ([`community`]);
//! - the decoding rules that choose each agent's most probable mode ([`decoding`]): the
//!   minimum-risk mode ([`top_mode`]) and scene-consistent modes ([`scene_modes`]);
//! - the anchors of the motion prior and their CV + anchors baseline ([`anchors`]);
//! - backend selection by name ([`device`]), and the shipped models and how a tool picks one
//!   ([`shipped`]);
//! - tables with the paper's rows ([`report`]) and the figures' drawing primitives
//!   ([`figure`]).

pub mod anchors;
pub mod baselines;
pub mod collision;
pub mod community;
pub mod decoding;
pub mod device;
pub mod epoch_log;
pub mod figure;
pub mod forecast;
pub mod metrics;
pub mod report;
pub mod run;
pub mod scene_modes;
pub mod score;
pub mod shipped;
pub mod top_mode;

pub use baselines::ConstantVelocity;
pub use collision::CollisionRates;
pub use device::{DEFAULT_DEVICE, DEVICE_NAMES, cpu_backend, device, device_label};
pub use forecast::{Evaluation, Forecaster, ModelForecaster, WindowForecast, evaluate};
pub use metrics::{AgentErrors, MetricSums, Metrics};
pub use report::{Report, SceneResult};
pub use run::{RunDir, RunPaths, TopK};
pub use score::{ReportBuilder, ScoreOptions, ScoredRun, score_run, standard_baselines};
