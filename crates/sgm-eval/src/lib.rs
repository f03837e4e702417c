//! # sgm-eval
//!
//! The benchmark tools of Social Graph Mamba, on top of [`sgm_core`]'s evaluation loop,
//! metrics, baselines and tables (scored the way published tables are, design §10): the module
//! and accuracy ablation tables ([`ablation`]), the flow diagnostic of how far one agent's
//! forecast moves with another's track ([`flow`]), PNG figures of scored windows ([`plot`]),
//! and a CSV export of every prediction ([`export`]). The `sgm-eval` command runs them.

pub mod ablation;
pub mod export;
pub mod flow;
pub mod plot;
