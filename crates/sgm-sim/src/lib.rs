//! # sgm-sim
//!
//! The simulated crowd of Social Graph Mamba (paper Sec. IV-A; design §11): a Social Force
//! Model ([`sfm`]) with Moussaïd group forces ([`groups`]) and a robot, scenarios of one robot
//! and 15-29 pedestrians in 3-5 groups ([`scenario`]), and the dataset writer behind
//! `sgm-sim generate` ([`dataset`]), whose files sgm-data reads with robot flags and
//! ground-truth groups; the interaction probes ([`probe`]); and the robot navigation experiment behind `sgm-sim navigate`
//! ([`navigate`], with the robot's [`controller`], its sampling [`planner`] and [`nav_plot`]).
//!
//! ```text
//! (seed, index) ──► scenario::sample ──► World ──► simulate (SFM + groups, 0.02 s steps)
//!               ──► Recording (10 FPS) ──► dataset::generate ──► <out>/{train,val,test}/
//! (seed, trial) ──► navigate::trial_world ──► run_trial (forecaster ► controller ► SFM)
//!               ──► TrialResult ──► Summary ──► table
//! ```

pub mod controller;
pub mod dataset;
pub mod groups;
pub mod nav_plot;
pub mod navigate;
pub mod planner;
pub mod probe;
pub mod scenario;
pub mod sfm;

pub use dataset::{GenerateReport, generate};
pub use groups::GroupParams;
pub use probe::Probe;
pub use scenario::{Layout, ScenarioConfig, World};
pub use sfm::{Agent, SfmParams};
