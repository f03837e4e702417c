//! Community-aware encoding (paper Sec. III-F, Alg. 2, Eqs. 11-13; design §7).
//!
//! ```text
//! d_i = Σ_j A_ij,  S = softmax(MLP([Z_last ; d]))     [B, N, C]  slots ≥ n masked to −∞,
//!                                                                padded rows zeroed
//! |C_c| = Σ_j S_jc,  S̃_ic = S_ic / |C_c|
//! c_proto = S·P,  c_agg = S̃ (Sᵀ Z_last)              [B, N, d]
//! Z'_t = LN(Z_t + MLP([Z_t ; c_proto + c_agg]))      every step t, same c per agent
//! H^comm_i = Σ_c S_ic |C_c| / n + 0.5·H(s_i) / log C  (Eq. 11)
//! L_cut = −Tr(SᵀAS) / (Tr(SᵀDS) + ε)                   (Eq. 12)
//! L_conf = −(1/n) Σ_i Σ_c S_ic log S_ic                (Eq. 13)
//! L_comm = mean over scenes of L_cut + 0.5·L_conf (+ w_o·L_orth, off by default)
//! L_orth = ‖SᵀS / ‖SᵀS‖_F − I_C' / √C'‖_F             (Bianchi et al. 2020; not the paper's)
//! L_mod = −(1/2m)[Tr(SᵀAS) − ‖Sᵀd‖²/2m]                 (DMoN, Tsitsulin et al. 2023; not
//! L_coll = √C'/n ‖Σ_i S_i‖ − 1                           the paper's: design §13)
//! ```
//!
//! n is the scene's real agent count, A the symmetrised adjacency of the last observed step.
//! The entropy is normalised by the log of the usable slots, min(C, n) (C when the paper's
//! N ≥ C; a scene with one agent has entropy 0). The abstract's "group-conditioned contrastive
//! embedding loss" is never defined in the method section and is not part of the loss.
//!
//! The paper's L_comm has no balance term ("without balance constraints"), and L_cut is −1,
//! its minimum, when every agent is in one community, which L_conf (lowest for one-hot rows)
//! does not oppose: trained on the simulated crowd, argmax S puts every agent in one community
//! (docs/results/communities.md). `orthogonality` > 0 adds MinCutPool's orthogonality loss,
//! which is smallest for hard, equally sized communities over the C' = min(C, n) usable slots;
//! 0, the default, is the paper.
//!
//! The default reading (design §13, "Communities"; the [`crate::SgmConfig`] defaults, the
//! paper's behind `paper_reading`): the group-affinity graph ([`crate::affinity`]) in place of
//! the interaction graph, log(1 + d) and one message-passing step in the MLP's input, DMoN's
//! loss, and S from soft k-means ([`crate::clustering`]) on the agents' graph-smoothed geometry
//! and the MLP's output, which opens as many slots as a scene has groups. Per-slot logits cannot
//! tell two groups apart that look alike to the MLP (same speed and heading in different
//! places), so however it is trained S merges them: on the simulated test split the best
//! per-slot run found 3.0 communities per window for 6.9 true groups (ARI 0.45), soft k-means
//! 4.9 (ARI 0.71). This config's own defaults remain the paper's module.
//!
//! Dimension legend: B scenes, N agents, T observed steps, d model, C max communities.

use burn::module::Param;
use burn::nn::{Initializer, LayerNorm, LayerNormConfig};
use burn::prelude::*;
use burn::tensor::activation::softmax;

use crate::affinity::{GroupAffinity, GroupAffinityConfig};
use crate::clustering::{SoftKMeans, SoftKMeansConfig};
use crate::mlp::{Mlp, MlpConfig};

/// The clustering objective L_comm.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommunityLoss {
    /// The paper's L_cut + 0.5·L_conf (Eqs. 12-13; + w_o·L_orth when set), whose optimum is
    /// one community.
    Paper,
    /// DMoN's −Q + w_c·L_coll (w_o·L_orth added when set), whose optimum is not collapse.
    Dmon,
}

crate::config_enum!(CommunityLoss { Paper => "paper", Dmon => "dmon" });

/// The graph S is computed on and its loss cuts (design §13, "Communities").
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommunityGraph {
    /// The symmetrised interaction graph of the last observed step (the paper's reading).
    Interaction,
    /// The group-affinity graph over the observed steps ([`crate::affinity`]).
    Affinity,
}

crate::config_enum!(CommunityGraph { Interaction => "interaction", Affinity => "affinity" });

/// How S is computed from the assignment MLP's output.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommunityAssignment {
    /// S = softmax(MLP(...) / τ), one logit per slot (the paper's).
    Mlp,
    /// Soft k-means on graph-smoothed geometry and the MLP's embedding, as many slots open as
    /// the scene has groups ([`crate::clustering`]; design §13).
    KMeans,
}

crate::config_enum!(CommunityAssignment { Mlp => "mlp", KMeans => "kmeans" });

/// Configuration of the [`CommunityEncoder`], the `[model.community]` table of a config. Its
/// defaults are this project's reading (design §13); [`paper_reading`](Self::paper_reading) is
/// the paper's. The model width d is the model's ([`init`](Self::init) takes it).
#[derive(Config, Debug)]
pub struct CommunityEncoderConfig {
    /// The module on (the module ablation's `community` switch; off: no communities, and the
    /// decoder reads no prototype context).
    #[config(default = true)]
    pub enabled: bool,
    /// Maximum number of communities C.
    #[config(default = 8)]
    pub max_communities: usize,
    /// ε in the MinCut denominator.
    #[config(default = 1e-8)]
    pub eps: f64,
    /// Weight w_o of MinCutPool's orthogonality loss in L_comm (0: the paper's loss, which lets
    /// every agent fall into one community).
    #[config(default = 0.0)]
    pub orthogonality: f64,
    /// The clustering objective L_comm (the paper's, or DMoN's modularity with its collapse
    /// regulariser; design §13).
    #[config(default = "CommunityLoss::Dmon")]
    pub loss: CommunityLoss,
    /// Weight w_c of DMoN's collapse regulariser (with [`CommunityLoss::Dmon`]); 0.1 is the
    /// DMoN reference's.
    #[config(default = 0.1)]
    pub collapse: f64,
    /// The graph S is computed on: the group-affinity graph ([`crate::affinity`]) or the
    /// interaction graph (the paper's reading).
    #[config(default = "CommunityGraph::Affinity")]
    pub graph: CommunityGraph,
    /// The affinity kernel's bandwidths (with [`CommunityGraph::Affinity`]).
    #[config(default = "GroupAffinityConfig::new()")]
    pub affinity: GroupAffinityConfig,
    /// The degree feature as log(1 + d) rather than d (the paper's), which grows to tens for
    /// busy agents and pushes every logit the same way.
    #[config(default = true)]
    pub log_degree: bool,
    /// One normalised message-passing step, D̂^−½ (A + I) D̂^−½ Z_last with D̂ = D + I, added to
    /// the assignment MLP's input (MinCutPool and DMoN compute S from GNN embeddings).
    #[config(default = true)]
    pub message_passing: bool,
    /// Scale of the assignment MLP's last layer at initialisation (1: Burn's default); small
    /// values start S near uniform, before any slot saturates.
    #[config(default = 1.0)]
    pub init_scale: f64,
    /// Softmax temperature τ of the assignments, S = softmax(logits / τ) (1: the paper's);
    /// below 1 sharpens S, whose near-uniform start is a stationary point of the DMoN loss.
    #[config(default = 1.0)]
    pub temperature: f64,
    /// How S is computed: soft k-means on graph-smoothed geometry ([`crate::clustering`];
    /// design §13) or per-slot logits (the paper's).
    #[config(default = "CommunityAssignment::KMeans")]
    pub assignment: CommunityAssignment,
    /// The soft k-means layer (with [`CommunityAssignment::KMeans`]).
    #[config(default = "SoftKMeansConfig::new()")]
    pub kmeans: SoftKMeansConfig,
}

impl CommunityEncoderConfig {
    /// The paper's reading (design §7): S = softmax(MLP([Z; d])) on the interaction graph with
    /// the raw degree, L_cut + 0.5·L_conf; the sizes and weights are kept.
    pub fn paper_reading(self) -> Self {
        self.with_loss(CommunityLoss::Paper)
            .with_graph(CommunityGraph::Interaction)
            .with_log_degree(false)
            .with_message_passing(false)
            .with_assignment(CommunityAssignment::Mlp)
    }

    /// Checks the weights and bandwidths; `prefix` is the table's path (`model.community`).
    pub fn validate(&self, prefix: &str) -> Result<(), String> {
        use crate::config::{non_negative_f32, positive_f32};
        non_negative_f32(&format!("{prefix}.orthogonality"), self.orthogonality)?;
        non_negative_f32(&format!("{prefix}.collapse"), self.collapse)?;
        positive_f32(&format!("{prefix}.init_scale"), self.init_scale)?;
        positive_f32(&format!("{prefix}.temperature"), self.temperature)?;
        self.affinity.validate(&format!("{prefix}.affinity"))?;
        self.kmeans.validate(&format!("{prefix}.kmeans"))
    }
}

/// Soft community discovery and feature enrichment.
#[derive(Module, Debug)]
pub struct CommunityEncoder {
    /// `[Z_last ; d] → C` assignment logits (`→ E` embedding dimensions with soft k-means).
    pub assign: Mlp,
    /// Community prototypes P `[C, d]`.
    pub prototypes: Param<Tensor<2>>,
    /// `[Z ; c] → d` residual update.
    pub fuse: Mlp,
    /// LayerNorm after the residual fusion.
    pub norm: LayerNorm,
    /// ε of the MinCut denominator.
    pub eps: f64,
    /// Weight of the orthogonality loss.
    pub orthogonality: f64,
    /// L_comm is DMoN's (else the paper's).
    pub dmon: bool,
    /// Weight of the collapse regulariser (with `dmon`).
    pub collapse: f64,
    /// The affinity graph when S is computed on it (else the interaction graph).
    pub affinity: Option<GroupAffinity>,
    /// log(1 + d) as the degree feature.
    pub log_degree: bool,
    /// The message-passing input.
    pub message_passing: bool,
    /// Softmax temperature of the assignments.
    pub temperature: f64,
    /// The soft k-means layer when S comes from it (else per-slot logits).
    pub kmeans: Option<SoftKMeans>,
}

/// What the community module gives the rest of the model.
#[derive(Debug, Clone)]
pub struct CommunityOutput {
    /// Enriched features Z' `[B, N, T, d]`.
    pub features: Tensor<4>,
    /// Soft assignments S `[B, N, C]` (rows of padded agents are zero).
    pub assignments: Tensor<3>,
    /// Prototype context c_proto = S·P `[B, N, d]` (the decoder's conditioning).
    pub prototype_context: Tensor<3>,
    /// Community centrality H^comm `[B, N]` (Eq. 11; zero for padded agents).
    pub centrality: Tensor<2>,
    /// L_cut per scene `[B]` (zeros with DMoN's loss).
    pub cut_loss: Tensor<1>,
    /// L_conf per scene `[B]` (zeros with DMoN's loss).
    pub confidence_loss: Tensor<1>,
    /// w_o·L_orth per scene `[B]` (zeros when the weight is 0).
    pub orthogonality_loss: Tensor<1>,
    /// DMoN's −Q per scene `[B]` (zeros with the paper's loss).
    pub modularity_loss: Tensor<1>,
    /// DMoN's collapse regulariser per scene `[B]` (unweighted; zeros with the paper's loss).
    pub collapse_loss: Tensor<1>,
    /// L_comm per scene `[B]`: the configured objective's terms, weighted.
    pub objective: Tensor<1>,
}

impl CommunityOutput {
    /// L_comm, the mean over scenes of [`Self::objective`]: L_cut + 0.5·L_conf (+ w_o·L_orth)
    /// for the paper's loss, −Q + w_c·L_coll (+ w_o·L_orth) for DMoN's; `[1]`.
    pub fn loss(&self) -> Tensor<1> {
        self.objective.clone().mean()
    }
}

impl CommunityEncoderConfig {
    /// Builds the module for model width `d_model`; prototypes start like a linear layer's
    /// weights, U(±1/√C).
    pub fn init(&self, d_model: usize, device: &Device) -> CommunityEncoder {
        let (d, c) = (d_model, self.max_communities);
        let bound = 1.0 / (c as f64).sqrt();
        let inputs = if self.message_passing {
            2 * d + 1
        } else {
            d + 1
        };
        let kmeans =
            (self.assignment == CommunityAssignment::KMeans).then(|| self.kmeans.init(device));
        let outputs = if kmeans.is_some() {
            self.kmeans.learned_dims
        } else {
            c
        };
        let mut assign = MlpConfig::new(inputs, d, outputs).init(device);
        if self.init_scale != 1.0 {
            let last = assign.linears.last_mut().expect("the MLP has layers");
            last.weight = last.weight.clone().map(|w| w * self.init_scale);
            if let Some(bias) = last.bias.take() {
                last.bias = Some(bias.map(|b| b * self.init_scale));
            }
        }
        CommunityEncoder {
            assign,
            prototypes: Initializer::Uniform {
                min: -bound,
                max: bound,
            }
            .init([c, d], device),
            fuse: MlpConfig::new(2 * d, d, d).init(device),
            norm: LayerNormConfig::new(d).init(device),
            eps: self.eps,
            orthogonality: self.orthogonality,
            dmon: self.loss == CommunityLoss::Dmon,
            collapse: self.collapse,
            affinity: (self.graph == CommunityGraph::Affinity).then(|| self.affinity.init()),
            log_degree: self.log_degree,
            message_passing: self.message_passing,
            temperature: self.temperature,
            kmeans,
        }
    }
}

/// Masked softmax over community slots: slots `c ≥ n_b` get −∞ (well, −1e9), padded rows 0.
///
/// # Shapes
/// - `logits`: `[B, N, C]`, `mask`: `[B, N]`
/// - output: `[B, N, C]`
pub fn masked_assignments(logits: Tensor<3>, mask: Tensor<2, Bool>) -> Tensor<3> {
    let [b, n, c] = logits.dims();
    let device = logits.device();
    let counts = mask.clone().int().sum_dim(1).reshape([b, 1, 1]); // [b,1,1]
    let slots = Tensor::<1, Int>::arange(0..c as i64, &device).reshape([1, 1, c]);
    let unusable = slots.greater_equal(counts).expand([b, n, c]);
    let s = softmax(logits.mask_fill(unusable, -1e9), 2);
    s * mask.float().reshape([b, n, 1])
}

/// MinCut loss of Eq. 12 per scene.
///
/// # Shapes
/// - `s`: `[B, N, C]`, `adjacency`: `[B, N, N]` (symmetric, zero for padded agents)
/// - output: `[B]`
pub fn mincut_loss(s: Tensor<3>, adjacency: Tensor<3>, eps: f64) -> Tensor<1> {
    let [b, _, _] = s.dims();
    let degree = adjacency.clone().sum_dim(2); // [b, n, 1]
    let cut = (adjacency.matmul(s.clone()) * s.clone())
        .sum_dims(&[1, 2])
        .reshape([b]);
    let volume = (s.powi_scalar(2) * degree).sum_dims(&[1, 2]).reshape([b]);
    assert_shape!(cut, [b]);
    cut.neg() / (volume + eps)
}

/// L_orth per scene: ‖SᵀS / ‖SᵀS‖_F − I_C' / √C'‖_F with C' = min(C, n) the usable slots.
///
/// # Shapes
/// - `s`: `[B, N, C]` (rows of padded agents zero), `mask`: `[B, N]`
/// - output: `[B]`
pub fn orthogonality_loss(s: Tensor<3>, mask: Tensor<2, Bool>) -> Tensor<1> {
    let [b, _, c] = s.dims();
    let device = s.device();
    let sts = s.clone().swap_dims(1, 2).matmul(s); // [b, c, c]
    let norm = sts
        .clone()
        .powi_scalar(2)
        .sum_dims(&[1, 2])
        .sqrt()
        .clamp_min(1e-12); // [b, 1, 1]
    let usable = mask
        .int()
        .sum_dim(1)
        .float()
        .clamp_max(c as f64)
        .clamp_min(1.0)
        .reshape([b, 1, 1]); // [b, 1, 1]
    let slots = Tensor::<1, Int>::arange(0..c as i64, &device).float();
    let on = slots
        .clone()
        .reshape([1, c])
        .equal(slots.reshape([c, 1]))
        .float()
        .reshape([1, c, c]); // I_C
    let in_range = Tensor::<1, Int>::arange(0..c as i64, &device)
        .float()
        .reshape([1, 1, c])
        .expand([b, 1, c])
        .lower(usable.clone().expand([b, 1, c]))
        .float(); // [b, 1, c]
    let target = on * in_range / usable.sqrt(); // [b, c, c]
    let loss = (sts / norm - target)
        .powi_scalar(2)
        .sum_dims(&[1, 2])
        .sqrt()
        .reshape([b]);
    assert_shape!(loss, [b]);
    loss
}

/// DMoN's spectral modularity loss per scene (Tsitsulin et al. 2023): −Q with
///
/// ```text
/// Q = (1 / 2m) · [Tr(SᵀAS) − ‖Sᵀd‖² / 2m],   d_i = Σ_j A_ij,  2m = Σ_i d_i
/// ```
///
/// Newman's modularity of the soft partition S: the share of edge weight inside communities
/// minus the share a random graph with the same degrees would put there. Q = 0 for one
/// community, and a graph without community structure (a complete graph) has Q ≤ 0 for every
/// split, so unlike [`mincut_loss`] its optimum is not collapse. 2m is divided out twice, once
/// in the null model d dᵀ / 2m and once overall, as in the DMoN reference; checked by hand in
/// the tests (two disjoint triangles split into their triangles: Q = 2·(3/6 − (6/12)²) = 1/2).
/// An edgeless scene gives 0.
///
/// # Shapes
/// - `s`: `[B, N, C]` (rows of padded agents zero), `adjacency`: `[B, N, N]` (symmetric, zero
///   for padded agents)
/// - output: `[B]`
pub fn modularity_loss(s: Tensor<3>, adjacency: Tensor<3>) -> Tensor<1> {
    let [b, _, _] = s.dims();
    let degree = adjacency.clone().sum_dim(2); // [b, n, 1]
    let two_m = degree
        .clone()
        .sum_dims(&[1, 2])
        .reshape([b])
        .clamp_min(1e-12);
    let inside = (adjacency.matmul(s.clone()) * s.clone())
        .sum_dims(&[1, 2])
        .reshape([b]);
    let pooled = s.swap_dims(1, 2).matmul(degree); // [b, c, 1]: Sᵀd
    let expected = pooled.powi_scalar(2).sum_dims(&[1, 2]).reshape([b]) / two_m.clone();
    let q = (inside - expected) / two_m;
    assert_shape!(q, [b]);
    q.neg()
}

/// DMoN's collapse regulariser per scene: `√C' / n · ‖Σ_i S_i‖ − 1`, with n the real agents
/// and C' = min(C, n) the usable slots (padded rows of S are zero): 0 when the usable slots
/// hold equal shares, √C' − 1 when one slot holds everyone.
///
/// # Shapes
/// - `s`: `[B, N, C]`, `mask`: `[B, N]`
/// - output: `[B]`
pub fn collapse_loss(s: Tensor<3>, mask: Tensor<2, Bool>) -> Tensor<1> {
    let [b, _, c] = s.dims();
    let n = mask.float().sum_dim(1).reshape([b]).clamp_min(1.0);
    let usable = n.clone().clamp_max(c as f64);
    let sizes = s.sum_dim(1); // [b, 1, c]
    let norm = sizes
        .powi_scalar(2)
        .sum_dims(&[1, 2])
        .reshape([b])
        .clamp_min(1e-12)
        .sqrt();
    norm * usable.sqrt() / n - 1.0
}

/// Entropy H(s_i) of each agent's assignment row (0 for padded agents, whose rows are zero).
///
/// # Shapes
/// - `s`: `[B, N, C]` → `[B, N]`
pub fn assignment_entropy(s: Tensor<3>) -> Tensor<2> {
    let [b, n, _] = s.dims();
    (s.clone() * s.clamp_min(1e-12).log())
        .sum_dim(2)
        .reshape([b, n])
        .neg()
}

/// Eq. 13 from per-agent entropies `[B, N]` and real counts `[B, 1]`: their mean per scene.
fn mean_entropy(entropy: Tensor<2>, n_real: Tensor<2>) -> Tensor<1> {
    let [b, _] = entropy.dims();
    (entropy.sum_dim(1) / n_real).reshape([b])
}

/// Assignment confidence loss of Eq. 13 per scene (mean entropy over real agents).
///
/// # Shapes
/// - `s`: `[B, N, C]`, `mask`: `[B, N]`
/// - output: `[B]`
pub fn confidence_loss(s: Tensor<3>, mask: Tensor<2, Bool>) -> Tensor<1> {
    let [b, _, _] = s.dims();
    let n_real = mask.float().sum_dim(1).reshape([b, 1]).clamp_min(1.0);
    mean_entropy(assignment_entropy(s), n_real)
}

impl CommunityEncoder {
    /// The graph A this module clusters: the group-affinity graph of the observed steps when
    /// configured, else the symmetrised interaction graph of the last step.
    ///
    /// # Shapes
    /// - `positions`, `velocities`: `[B, N, T, 2]`, `mask`: `[B, N]`
    /// - output: `[B, N, N]`
    pub fn adjacency(
        &self,
        graph: &crate::graph::GraphOutput,
        positions: Tensor<4>,
        velocities: Tensor<4>,
        mask: Tensor<2, Bool>,
    ) -> Tensor<3> {
        match &self.affinity {
            Some(affinity) => affinity.forward(positions, velocities, mask),
            None => graph.last_adjacency(),
        }
    }

    /// What soft k-means clusters besides the learned embedding: each agent's last observed
    /// position and weighted velocity (`None` with per-slot logits, which do not use it).
    ///
    /// # Shapes
    /// - `positions`, `velocities`: `[B, N, T, 2]`
    /// - output: `[B, N, 4]`
    pub fn geometry(&self, positions: Tensor<4>, velocities: Tensor<4>) -> Option<Tensor<3>> {
        self.kmeans
            .as_ref()
            .map(|k| k.geometry(positions, velocities))
    }

    /// # Shapes
    /// - `z`: `[B, N, T, d]` projected node features
    /// - `adjacency`: `[B, N, N]` the community graph ([`Self::adjacency`])
    /// - `geometry`: `[B, N, 4]` from [`Self::geometry`] (needed with soft k-means only)
    /// - `mask`: `[B, N]`
    /// - output: see [`CommunityOutput`]
    pub fn forward(
        &self,
        z: Tensor<4>,
        adjacency: Tensor<3>,
        geometry: Option<Tensor<3>>,
        mask: Tensor<2, Bool>,
    ) -> CommunityOutput {
        let [b, n, t, d] = z.dims();
        let c = self.prototypes.dims()[0];
        assert_shape!(adjacency, [b, n, n]);
        let mask_f = mask.clone().float().reshape([b, n, 1]);
        let z_last = z.clone().narrow(2, t - 1, 1).reshape([b, n, d]);
        let degree = adjacency.clone().sum_dim(2); // [b, n, 1]

        let mut inputs = vec![z_last.clone()];
        if self.message_passing {
            // D̂^−½ (A + I) D̂^−½ Z_last, D̂ = D + I: an isolated agent keeps its own features.
            let scale = (degree.clone() + 1.0).powf_scalar(-0.5); // [b, n, 1]
            let zs = z_last.clone() * scale.clone();
            inputs.push((adjacency.clone().matmul(zs.clone()) + zs) * scale * mask_f.clone());
        }
        inputs.push(if self.log_degree {
            degree.log1p()
        } else {
            degree
        });
        let out = self.assign.forward(Tensor::cat(inputs, 2));
        let s = match &self.kmeans {
            Some(kmeans) => {
                let geometry = geometry.expect("soft k-means needs the agents' geometry");
                kmeans.forward(geometry, out, adjacency.clone(), mask.clone(), c)
            }
            None if self.temperature != 1.0 => {
                masked_assignments(out / self.temperature, mask.clone())
            }
            None => masked_assignments(out, mask.clone()),
        }; // [b, n, c]
        let sizes = s.clone().sum_dim(1); // [b, 1, c]
        let s_norm = s.clone() / (sizes.clone() + 1e-8);
        let prototypes = self
            .prototypes
            .val()
            .unsqueeze_dim::<3>(0)
            .expand([b, c, d]);
        let c_proto = s.clone().matmul(prototypes); // [b, n, d]
        let group_sums = s.clone().swap_dims(1, 2).matmul(z_last * mask_f.clone()); // [b, c, d]
        let c_agg = s_norm.matmul(group_sums); // [b, n, d]
        let context = (c_proto.clone() + c_agg)
            .unsqueeze_dim::<4>(2)
            .expand([b, n, t, d]);
        let update = self.fuse.forward(Tensor::cat(vec![z.clone(), context], 3));
        let features = self.norm.forward(z + update);

        // Eq. 11, with n the real agent count and log of the usable slots.
        let n_real = mask
            .clone()
            .float()
            .sum_dim(1)
            .reshape([b, 1])
            .clamp_min(1.0); // [b, 1]
        let size_term = (s.clone() * sizes).sum_dim(2).reshape([b, n]) / n_real.clone();
        let entropy = assignment_entropy(s.clone()); // [b, n], computed once for Eqs. 11 and 13
        let slots = n_real.clone().clamp_max(c as f64).clamp_min(2.0).log();
        let centrality =
            (size_term + entropy.clone() / slots * 0.5) * mask_f.clone().reshape([b, n]);

        // The paper's terms only where they are the objective, DMoN's likewise (zeros otherwise,
        // as L_orth's): the default, DMoN, computes no L_cut or L_conf it would not use.
        let (cut_loss, confidence_loss) = if self.dmon {
            let zeros = Tensor::<1>::zeros([b], &s.device());
            (zeros.clone(), zeros)
        } else {
            (
                mincut_loss(s.clone(), adjacency.clone(), self.eps),
                mean_entropy(entropy, n_real),
            )
        };
        let orthogonality_loss = if self.orthogonality > 0.0 {
            orthogonality_loss(s.clone(), mask.clone()) * self.orthogonality
        } else {
            Tensor::zeros([b], &s.device())
        };
        let (modularity_loss, collapse_loss) = if self.dmon {
            (
                modularity_loss(s.clone(), adjacency),
                collapse_loss(s.clone(), mask),
            )
        } else {
            let zeros = Tensor::<1>::zeros([b], &s.device());
            (zeros.clone(), zeros)
        };
        let objective = if self.dmon {
            modularity_loss.clone() + collapse_loss.clone() * self.collapse
        } else {
            cut_loss.clone() + confidence_loss.clone() * 0.5
        } + orthogonality_loss.clone();
        CommunityOutput {
            features,
            cut_loss,
            confidence_loss,
            orthogonality_loss,
            modularity_loss,
            collapse_loss,
            objective,
            assignments: s,
            prototype_context: c_proto * mask_f,
            centrality,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mamba::scan::tests::device;
    use burn::tensor::Distribution;

    fn t3(v: Vec<f32>, s: [usize; 3], device: &Device) -> Tensor<3> {
        Tensor::from_data(TensorData::new(v, s), device)
    }

    #[test]
    fn orthogonality_is_zero_for_balanced_hard_communities_and_large_for_one() {
        let device = device();
        // Four agents, C = 3: two slots used equally (rows one-hot) is not balanced over the
        // three usable slots; three agents in three slots (one padded) is.
        let mask = Tensor::<2>::from_data(
            TensorData::new(vec![1.0f32, 1.0, 1.0, 0.0], [1, 4]),
            &device,
        )
        .equal_elem(1.0);
        let balanced = t3(
            vec![1., 0., 0., 0., 1., 0., 0., 0., 1., 0., 0., 0.],
            [1, 4, 3],
            &device,
        );
        let lumped = t3(
            vec![1., 0., 0., 1., 0., 0., 1., 0., 0., 0., 0., 0.],
            [1, 4, 3],
            &device,
        );
        let zero = orthogonality_loss(balanced, mask.clone()).into_scalar::<f32>();
        assert!(zero.abs() < 1e-5, "{zero}");
        // All in one: SᵀS/‖SᵀS‖ = e₁e₁ᵀ; ‖e₁e₁ᵀ − I/√3‖² = (1 − 1/√3)² + 2/3.
        let one = orthogonality_loss(lumped, mask).into_scalar::<f32>();
        let want = ((1.0 - 1.0 / 3f32.sqrt()).powi(2) + 2.0 / 3.0).sqrt();
        assert!((one - want).abs() < 1e-5, "{one} {want}");
    }

    /// A symmetric `[1, n, n]` adjacency with weight 1 between `edges`' pairs.
    fn graph(n: usize, edges: &[(usize, usize)], device: &Device) -> Tensor<3> {
        let mut a = vec![0.0f32; n * n];
        for &(i, j) in edges {
            a[i * n + j] = 1.0;
            a[j * n + i] = 1.0;
        }
        t3(a, [1, n, n], device)
    }

    /// Hard assignments `[1, n, c]` from each agent's community.
    fn hard(groups: &[usize], c: usize, device: &Device) -> Tensor<3> {
        let mut s = vec![0.0f32; groups.len() * c];
        for (i, &g) in groups.iter().enumerate() {
            s[i * c + g] = 1.0;
        }
        t3(s, [1, groups.len(), c], device)
    }

    fn all_real(n: usize, device: &Device) -> Tensor<2, Bool> {
        Tensor::<2, Bool>::from_data(TensorData::new(vec![true; n], [1, n]), device)
    }

    #[test]
    fn modularity_by_hand_on_two_triangles_and_one_community() {
        let device = device();
        let a = graph(
            6,
            &[(0, 1), (1, 2), (0, 2), (3, 4), (4, 5), (3, 5)],
            &device,
        );
        let q = |groups: &[usize]| {
            -modularity_loss(hard(groups, 2, &device), a.clone()).into_scalar::<f32>()
        };
        // m = 6; each triangle holds 3 of the 6 edges and 6 of the 12 degree: 2·(1/2 − 1/4).
        assert!((q(&[0, 0, 0, 1, 1, 1]) - 0.5).abs() < 1e-6);
        assert!(q(&[0; 6]).abs() < 1e-6, "one community: Q = 0");
        // A split across the triangles: {0, 1, 3} {2, 4, 5}: 1 + 1 edges inside, degrees 6, 6:
        // 2·(1/6 − 1/4) = −1/6.
        assert!((q(&[0, 0, 1, 0, 1, 1]) + 1.0 / 6.0).abs() < 1e-6);
        // No edges at all: 0, not NaN.
        let empty = modularity_loss(hard(&[0, 1], 2, &device), graph(2, &[], &device));
        assert_eq!(empty.into_scalar::<f32>(), 0.0);
    }

    #[test]
    fn modularity_does_not_split_a_complete_graph() {
        let device = device();
        let n = 5;
        let edges: Vec<_> = (0..n)
            .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
            .collect();
        let a = graph(n, &edges, &device);
        // Every split of K5 into two slots (and one slot) has Q ≤ 0, = 0 only for one slot.
        for code in 0..(1usize << n) {
            let groups: Vec<usize> = (0..n).map(|i| (code >> i) & 1).collect();
            let q = -modularity_loss(hard(&groups, 2, &device), a.clone()).into_scalar::<f32>();
            let split = code != 0 && code != (1 << n) - 1;
            assert!(
                if split { q < -1e-6 } else { q.abs() < 1e-6 },
                "{groups:?}: Q {q}"
            );
        }
    }

    #[test]
    fn collapse_is_zero_when_balanced_and_root_c_minus_one_for_one_slot() {
        let device = device();
        let four = all_real(4, &device);
        let balanced = collapse_loss(hard(&[0, 1, 0, 1], 2, &device), four.clone());
        assert!(balanced.into_scalar::<f32>().abs() < 1e-6);
        let lumped = collapse_loss(hard(&[0, 0, 0, 0], 2, &device), four);
        assert!((lumped.into_scalar::<f32>() - (2f32.sqrt() - 1.0)).abs() < 1e-6);
        // Two real agents of three, C = 4: C' = 2 usable slots, so one agent in each is 0.
        let mask =
            Tensor::<2, Bool>::from_data(TensorData::new(vec![true, true, false], [1, 3]), &device);
        let mut s = hard(&[0, 1, 2], 4, &device);
        s = s * mask.clone().float().reshape([1, 3, 1]);
        assert!(collapse_loss(s, mask).into_scalar::<f32>().abs() < 1e-6);
    }

    /// DMoN's objective (−Q + 0.1·collapse, its reference weight) prefers the two triangles to
    /// one community, and one community to any split of a complete graph, where the paper's
    /// L_cut scores one community as well as the triangles (−1: see the MinCut test).
    #[test]
    fn dmon_objective_prefers_real_groups_and_does_not_split_a_clique() {
        let device = device();
        let objective = |a: &Tensor<3>, groups: &[usize]| {
            let s = hard(groups, 2, &device);
            let mask = all_real(groups.len(), &device);
            (modularity_loss(s.clone(), a.clone()) + collapse_loss(s, mask) * 0.1)
                .into_scalar::<f32>()
        };
        let triangles = graph(
            6,
            &[(0, 1), (1, 2), (0, 2), (3, 4), (4, 5), (3, 5)],
            &device,
        );
        assert!(objective(&triangles, &[0, 0, 0, 1, 1, 1]) < objective(&triangles, &[0; 6]));
        let edges: Vec<_> = (0..4)
            .flat_map(|i| (i + 1..4).map(move |j| (i, j)))
            .collect();
        let k4 = graph(4, &edges, &device);
        let one = objective(&k4, &[0; 4]);
        for split in [[0, 0, 1, 1], [0, 1, 0, 1], [0, 0, 0, 1]] {
            assert!(one < objective(&k4, &split), "{split:?}");
        }
    }

    #[test]
    fn mincut_is_minus_one_on_an_ideal_partition() {
        let device = device();
        // Two cliques {0,1,2} and {3,4} with no edge between them.
        let n = 5;
        let group = [0, 0, 0, 1, 1];
        let mut a = vec![0.0f32; n * n];
        let mut s = vec![0.0f32; n * 2];
        for i in 0..n {
            s[i * 2 + group[i]] = 1.0;
            for j in 0..n {
                if i != j && group[i] == group[j] {
                    a[i * n + j] = 0.7;
                }
            }
        }
        let loss = mincut_loss(
            t3(s.clone(), [1, n, 2], &device),
            t3(a.clone(), [1, n, n], &device),
            1e-8,
        );
        assert!((loss.into_scalar::<f32>() + 1.0).abs() < 1e-6);
        // Putting everyone in one slot is also -1; splitting a clique is worse (> -1).
        let mut split = s;
        split[0] = 0.0;
        split[1] = 1.0;
        let worse = mincut_loss(
            t3(split, [1, n, 2], &device),
            t3(a, [1, n, n], &device),
            1e-8,
        );
        assert!(worse.into_scalar::<f32>() > -0.99);
    }

    #[test]
    fn confidence_is_zero_on_one_hot_and_log_c_on_uniform() {
        let device = device();
        let mask = Tensor::<2, Bool>::from_data(TensorData::new(vec![true, true], [1, 2]), &device);
        let one_hot = t3(vec![1.0, 0.0, 0.0, 0.0, 0.0, 1.0], [1, 2, 3], &device);
        assert!(
            confidence_loss(one_hot, mask.clone())
                .into_scalar::<f32>()
                .abs()
                < 1e-9
        );
        let uniform = t3(vec![1.0 / 3.0; 6], [1, 2, 3], &device);
        let l = confidence_loss(uniform, mask).into_scalar::<f32>();
        assert!((l - 3f32.ln()).abs() < 1e-5);
    }

    #[test]
    fn slots_beyond_the_agent_count_are_masked() {
        let device = device();
        device.seed(21);
        // Scene 0 has 2 real agents (of 3 padded), scene 1 has 3; C = 4.
        let logits = Tensor::<3>::random([2, 3, 4], Distribution::Normal(0.0, 3.0), &device);
        let mask = Tensor::<2, Bool>::from_data(
            TensorData::new(vec![true, true, false, true, true, true], [2, 3]),
            &device,
        );
        let s: Vec<f32> = masked_assignments(logits, mask)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let row = |b: usize, i: usize| &s[(b * 3 + i) * 4..(b * 3 + i) * 4 + 4];
        for i in 0..2 {
            assert!(
                row(0, i)[2] == 0.0 && row(0, i)[3] == 0.0,
                "{:?}",
                row(0, i)
            );
            assert!((row(0, i).iter().sum::<f32>() - 1.0).abs() < 1e-5);
        }
        assert!(
            row(0, 2).iter().all(|&v| v == 0.0),
            "padded row must be zero"
        );
        for i in 0..3 {
            assert_eq!(row(1, i)[3], 0.0);
            assert!(row(1, i)[2] > 0.0);
        }
    }

    /// The community switches of design §13 together: near-uniform S at initialisation (max_c S ≈ 1/C' on a
    /// random scene, padded agent zero), the objective is −Q + w_c·collapse, and the assignment
    /// MLP (message-passing input included) gets a gradient from it.
    #[test]
    fn dmon_with_message_passing_starts_near_uniform_and_trains() {
        let device = device().autodiff();
        device.seed(23);
        let enc = CommunityEncoderConfig::new()
            .paper_reading()
            .with_max_communities(4)
            .with_loss(CommunityLoss::Dmon)
            .with_log_degree(true)
            .with_message_passing(true)
            .with_init_scale(0.01)
            .init(8, &device);
        assert_eq!(enc.assign.linears[0].weight.dims(), [17, 8]);
        let z = Tensor::<4>::random([2, 6, 3, 8], Distribution::Normal(0.0, 1.0), &device);
        let a = Tensor::<3>::random([2, 6, 6], Distribution::Uniform(0.0, 3.0), &device);
        let real = [
            true, true, true, true, true, false, true, true, true, true, true, true,
        ];
        let mask = Tensor::<2, Bool>::from_data(TensorData::new(real.to_vec(), [2, 6]), &device);
        let pad = mask.clone().float().reshape([2, 6, 1]);
        let a = (a.clone() + a.swap_dims(1, 2)) * 0.5 * pad.clone() * pad.swap_dims(1, 2);
        let out = enc.forward(z, a, None, mask);
        let s: Vec<f32> = out
            .assignments
            .clone()
            .inner()
            .into_data()
            .try_to_vec()
            .unwrap();
        for (row, values) in s.chunks(4).enumerate() {
            if row == 5 {
                assert!(values.iter().all(|&v| v == 0.0), "padded row {values:?}");
            } else {
                let worst = values
                    .iter()
                    .map(|v| (v - 0.25).abs())
                    .fold(0.0f32, f32::max);
                assert!(worst < 0.02, "row {row}: {values:?}");
            }
        }
        let want = out.modularity_loss.clone() + out.collapse_loss.clone() * 0.1;
        out.objective
            .clone()
            .inner()
            .into_data()
            .assert_approx_eq::<f32>(&want.inner().into_data(), Default::default());
        let grads = out.loss().backward();
        let g = enc.assign.linears[0]
            .weight
            .grad(&grads)
            .expect("a gradient");
        assert!(g.abs().max().into_scalar::<f32>() > 0.0);
    }

    /// τ divides the logits: S at τ = 0.5 is the softmax of twice the τ = 1 logits.
    #[test]
    fn temperature_divides_the_logits() {
        let device = device();
        device.seed(24);
        let z = Tensor::<4>::random([1, 4, 2, 8], Distribution::Normal(0.0, 1.0), &device);
        let a = Tensor::<3>::zeros([1, 4, 4], &device);
        let mask = Tensor::<2, Bool>::from_data(TensorData::new(vec![true; 4], [1, 4]), &device);
        device.seed(25);
        let plain = CommunityEncoderConfig::new()
            .paper_reading()
            .with_max_communities(3)
            .init(8, &device);
        let mut sharp = plain.clone();
        sharp.temperature = 0.5;
        let s = |enc: &CommunityEncoder| enc.forward(z.clone(), a.clone(), None, mask.clone());
        let logits = plain.assign.forward(Tensor::cat(
            vec![
                z.clone().narrow(2, 1, 1).reshape([1, 4, 8]),
                a.clone().sum_dim(2),
            ],
            2,
        ));
        let want = masked_assignments(logits * 2.0, mask.clone());
        s(&sharp)
            .assignments
            .into_data()
            .assert_approx_eq::<f32>(&want.into_data(), Default::default());
        assert!(
            s(&plain).assignments.max().into_scalar::<f32>()
                < s(&sharp).assignments.max().into_scalar::<f32>()
        );
    }

    #[test]
    fn forward_shapes_and_centrality_range() {
        let device = device();
        device.seed(22);
        let enc = CommunityEncoderConfig::new()
            .paper_reading()
            .with_max_communities(3)
            .init(8, &device);
        let z = Tensor::<4>::random([2, 4, 5, 8], Distribution::Normal(0.0, 1.0), &device);
        let a = Tensor::<3>::random([2, 4, 4], Distribution::Uniform(0.0, 1.0), &device);
        let a = (a.clone() + a.swap_dims(1, 2)) * 0.5;
        let mask = Tensor::<2, Bool>::from_data(TensorData::new(vec![true; 8], [2, 4]), &device);
        let out = enc.forward(z, a, None, mask);
        assert_eq!(out.features.dims(), [2, 4, 5, 8]);
        assert_eq!(out.assignments.dims(), [2, 4, 3]);
        let h: Vec<f32> = out.centrality.into_data().try_to_vec::<f32>().unwrap();
        // Size term ≤ 1, entropy term ≤ 0.5.
        assert!(h.iter().all(|&v| (0.0..=1.5).contains(&v)), "{h:?}");
        let l = out.cut_loss.into_data().try_to_vec::<f32>().unwrap();
        assert!(l.iter().all(|&v| (-1.0..=0.0).contains(&v)), "{l:?}");
    }
}
