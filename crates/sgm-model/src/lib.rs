//! Social Graph Mamba (SGM) as Burn modules.
//!
//! The model of *Social Graph Mamba* (Sec. III), one paper component per file:
//!
//! ```text
//! positions [B,N,T,2] ─► graph (W, degree) ─► embed [p̄,v] → MLP → d_e → proj → d
//!   ─► community enrichment (S, Z', H^comm) ─► node prioritization (order per step)
//!   ─► neighbourhood (each agent's top-k graph neighbours → social context c_i)
//!   ─► social triplet (temporal / egocentric / goalcentric Cycle Mamba) ─► social gate
//!   ─► global interaction scan (Mamba along agents, prioritized order, restored;
//!       or, as a latency baseline, attention over the agents: `attention`)
//!   ─► multimodal decoder (K heads: constant velocity + fitted anchor + residual in each
//!       agent's heading frame, or the paper's cumsum; π conditioned on S)
//! ```
//!
//! Frames (crate::frame, design §13): the interaction modules read the robot-centric input
//! of Sec. III-A (origin the ego's last position, axes along its heading, positions scaled to
//! O(1)) plus each agent's own motion in its own heading frame; the decoder predicts in each
//! agent's frame and maps back exactly. `SgmConfig::paper_reading` switches all of it off.
//!
//! How ambiguous parts of the paper are read is fixed in the repository's design record,
//! `docs/design.md`, whose sections the docs cite as "design §N"; every module's doc also
//! cites the paper's section and equation it implements.
//!
//! Dimension legend used throughout: B scenes, N agents (padded, with a mask), T = T_obs,
//! T' = T_pred, d hidden size, d_e embedding size, K modes, C max communities,
//! and inside Mamba: b batch, l length, i inner (expand·d), n state, r dt rank, k conv width.

pub mod config;
pub mod keys;
pub mod model;
pub mod names;

/// The backend kernels that run the paper's Mamba fast: the fused scan, conv and mixer ops,
/// their CPU kernels and CubeCL kernels (design §5).
pub mod kernels;

/// The paper's modules (Sec. II-C, III): Mamba and Cycle Mamba, the interaction graph, the
/// embedding, node prioritisation, community-aware encoding, the social triplet and gate, the
/// global interaction scan, the multimodal decoder and the losses.
pub mod paper {
    pub mod community;
    pub mod decoder;
    pub mod embed;
    pub mod gate;
    pub mod global_scan;
    pub mod graph;
    pub mod loss;
    pub mod mamba;
    pub mod mlp;
    pub mod prioritize;
    pub mod triplet;
}

/// This project's additions to the paper (design §13-§14): agent frames, the motion prior's
/// anchors, the group-affinity graph and soft k-means communities, each agent's neighbourhood,
/// the flow diagnostic, and the attention baseline of the latency table.
pub mod additions {
    pub mod affinity;
    pub mod anchors;
    #[cfg(feature = "experiments")]
    pub mod attention;
    pub mod clustering;
    pub mod flow;
    pub mod frame;
    pub mod neighbourhood;
}

/// Running a trained model: checkpoints, the streaming predictor, mixed precision.
pub mod runtime {
    pub mod checkpoint;
    pub mod precision;
    pub mod predictor;
}

// Every module keeps its path at the crate root (`sgm_model::graph`, `crate::checkpoint`).
#[cfg(feature = "experiments")]
pub use additions::attention;
pub use additions::{affinity, anchors, clustering, flow, frame, neighbourhood};
pub use paper::{
    community, decoder, embed, gate, global_scan, graph, loss, mamba, mlp, prioritize, triplet,
};
pub use runtime::{checkpoint, precision, predictor};

pub use affinity::{GroupAffinity, GroupAffinityConfig};
pub use anchors::{Anchors, fit_anchors, future_residuals, kmeans, plausible_residuals};
#[cfg(feature = "experiments")]
pub use attention::{AgentAttention, AgentAttentionConfig};
pub use checkpoint::{CheckpointError, load_model, save_model};
pub use clustering::{SoftKMeans, SoftKMeansConfig};
pub use community::{
    CommunityAssignment, CommunityEncoder, CommunityEncoderConfig, CommunityGraph, CommunityLoss,
    CommunityOutput,
};
pub use config::{EgoMode, Preset, SgmConfig};
pub use decoder::{
    DecoderBase, DecoderInputs, DecoderOutput, MultimodalDecoder, MultimodalDecoderConfig,
};
pub use embed::{Embedding, EmbeddingConfig};
pub use flow::{FlowSums, PairKind};
pub use frame::AgentFrames;
pub use gate::{SocialGate, SocialGateConfig};
pub use global_scan::{GlobalInteraction, GlobalInteractionScan, GlobalInteractionScanConfig};
pub use graph::{InteractionGraph, InteractionGraphConfig};
pub use keys::{KeyError, Keys};
pub use loss::{BestOfK, LossConfig, LossTerms, ProbTarget, best_of_k, total_loss};
pub use mamba::{
    CycleMamba, CycleMambaConfig, CycleMambaLayer, MambaBlock, MambaConfig, MambaLayer, MambaState,
    ScanKind,
};
pub use mlp::{Mlp, MlpConfig};
pub use model::{Sgm, SgmInput, SgmOutput, SgmTrace};
pub use neighbourhood::{
    NeighbourMixer, NeighbourhoodEncoder, NeighbourhoodEncoderConfig, Neighbours,
};
pub use predictor::{Forecast, Mode, Observation, Predictor, PredictorError, PredictorSettings};
pub use prioritize::{NodePrioritizer, NodePrioritizerConfig, Ordering};
pub use triplet::{EdgeToken, SocialTriplet, SocialTripletConfig, TripletOutput};
