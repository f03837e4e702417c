//! # sgm-eval
//!
//! Benchmark tables for Social Graph Mamba, scored the way published tables are (design §10):
//! pure metric functions ([`metrics`]), one evaluation loop for the model and the baselines
//! ([`forecast`], [`baselines`]), tables with the paper's rows ([`report`]), a CSV export of
//! every prediction ([`export`]), PNG figures ([`plot`]), run-directory loading ([`run`]), and
//! community-recovery scores against true groups ([`community`]), the ablation tables
//! ([`ablation`]), and the anchors of the motion prior with their CV + anchors baseline
//! ([`anchors`]).

pub mod ablation;
pub mod anchors;
pub mod baselines;
pub mod community;
pub mod device;
pub mod export;
pub mod figure;
pub mod flow;
pub mod forecast;
pub mod metrics;
pub mod plot;
pub mod report;
pub mod run;
pub mod stream;

pub use baselines::ConstantVelocity;
pub use device::{DEVICE_NAMES, device};
pub use forecast::{Evaluation, Forecaster, ModelForecaster, WindowForecast, evaluate};
pub use metrics::{AgentErrors, MetricSums, Metrics};
pub use report::{Report, SceneResult};
pub use run::{RunDir, RunPaths, TopK, score_run};
