//! Training objective (paper Sec. III-H-2, Eqs. 21-24; design §8), pure tensor functions.
//!
//! ```text
//! ADE_k = mean_t |Ŷ_t^(k) − Y_t|,  FDE_k = |Ŷ_T'^(k) − Y_T'|      per agent
//! k* = argmin_k λ_ADE·ADE_k + λ_FDE·FDE_k                        (no gradient through k*)
//! L_reg = λ_ADE·ADE_k* + λ_FDE·FDE_k*                            means over real agents
//! L_prob = −log π_k*                                             hard target (the paper)
//!        | −Σ_k q_k log π_k,  q = softmax(−score/τ) (no gradient)  soft target (HiVT-style)
//! L_top = λ_ADE·ADE_k̂ + λ_FDE·FDE_k̂,  k̂ = argmax_k π_k           (no gradient through k̂)
//! L_col = Σ_{j≠i} Σ_t relu(min(d, |Y_i,t − Y_j,t|) − |Ŷ_i,t^(k̂) − Ŷ_j,t^(k̂)|)² / d²  per agent
//! L = L_reg + λ_prob·L_prob + λ_top·L_top + λ_col·L_col + λ_comm·L_comm
//!                                             λ_prob 0.1, λ_top 0, λ_col 0, λ_comm 0.05
//! ```
//!
//! The hard target flips between near-tied modes and tells the classifier nothing about the
//! runner-up; the soft target spreads the probability over every mode by how close it came
//! (τ in the score's unit, model units ≈ m), so π is trained as a calibrated distribution and
//! its arg-max (the mode a robot takes) is the mode most often close (design §13).
//!
//! L_top is not in the paper (λ_top 0 is its reading). Best-of-K trains only the winner, so the
//! mode the classifier ranks first is trained as a point forecast only when it happens to win;
//! L_top regresses that mode on the ground truth as well, so the forecast a robot takes (the
//! most probable mode) is trained for the error it is scored by.
//!
//! L_col is not in the paper either (λ_col 0 is its reading). Each agent's modes are decoded on
//! their own, so nothing keeps two agents' most probable modes from walking through each other,
//! and on real data they collide as often as constant velocity's. L_col pushes two agents' most
//! probable modes apart wherever they come closer than d (`col_distance`, model units ≈ m),
//! and never apart beyond where the ground truth itself brings the two people: a couple walking
//! 15 cm apart is not pushed to 30 cm. Its gradient moves the positions only; k̂ is not chosen
//! through it.
//!
//! Padded agents contribute nothing: every mean is over the mask.
//!
//! Dimension legend: B scenes, N agents, K modes, T' predicted steps.

use burn::prelude::*;
use burn::tensor::activation::{log_softmax, softmax};

/// The target of the mode classifier.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProbTarget {
    /// One-hot on k* (the paper).
    Hard,
    /// softmax(−score/τ) over the K modes.
    Soft,
}

crate::config_enum!(ProbTarget { Hard => "hard", Soft => "soft" });

/// Loss weights; defaults are the paper's.
#[derive(Config, Debug)]
pub struct LossConfig {
    /// λ_ADE.
    #[config(default = 1.0)]
    pub lambda_ade: f64,
    /// λ_FDE.
    #[config(default = 1.0)]
    pub lambda_fde: f64,
    /// λ_prob.
    #[config(default = 0.1)]
    pub lambda_prob: f64,
    /// λ_comm.
    #[config(default = 0.05)]
    pub lambda_comm: f64,
    /// Classifier target.
    #[config(default = "ProbTarget::Hard")]
    pub prob_target: ProbTarget,
    /// τ of the soft target (model units, ≈ m).
    #[config(default = 0.5)]
    pub prob_temperature: f64,
    /// λ_top, the weight of the most probable mode's own regression (0: the paper).
    #[config(default = 0.0)]
    pub lambda_top: f64,
    /// λ_col, the weight of the most probable modes' collision term (0: the paper).
    #[config(default = 0.0)]
    pub lambda_col: f64,
    /// d of L_col: the distance (model units, ≈ m) inside which two most probable modes are
    /// pushed apart. Default 0.3, TrajNet++'s 2 × 0.1 m collision distance with a margin for
    /// the points between steps, which its collision test also checks.
    #[config(default = 0.3)]
    pub col_distance: f64,
}

/// The loss and its terms, each `[1]`.
#[derive(Debug, Clone)]
pub struct LossTerms {
    /// L, the total.
    pub total: Tensor<1>,
    /// L_reg.
    pub regression: Tensor<1>,
    /// L_prob.
    pub probability: Tensor<1>,
    /// L_top (computed whatever λ_top is, for the log).
    pub top: Tensor<1>,
    /// L_col (zero, and not computed, when λ_col is 0).
    pub collision: Tensor<1>,
    /// L_comm.
    pub community: Tensor<1>,
    /// k* per agent `[B, N]`.
    pub best_mode: Tensor<2, Int>,
}

/// Euclidean errors `[B, N, K, T']` of every mode and step.
///
/// # Shapes
/// - `trajectories`: `[B, N, K, T', 2]`, `target`: `[B, N, T', 2]` → `[B, N, K, T']`
pub fn displacement_errors(trajectories: Tensor<5>, target: Tensor<4>) -> Tensor<4> {
    let [b, n, k, t, _] = trajectories.dims();
    assert_shape!(target, [b, n, t, 2]);
    // The tiny offset keeps sqrt's gradient finite at an exact hit.
    ((trajectories - target.unsqueeze_dim::<5>(2))
        .powi_scalar(2)
        .sum_dim(4)
        + 1e-12)
        .sqrt()
        .reshape([b, n, k, t])
}

fn masked_mean(values: Tensor<2>, mask: Tensor<2>) -> Tensor<1> {
    (values * mask.clone()).sum() / mask.sum().clamp_min(1.0)
}

/// The terms of [`best_of_k`], each a mean over real agents.
#[derive(Debug, Clone)]
pub struct BestOfK {
    /// L_reg, the winner's regression `[1]`.
    pub regression: Tensor<1>,
    /// L_prob `[1]`.
    pub probability: Tensor<1>,
    /// L_top, the most probable mode's regression `[1]`.
    pub top: Tensor<1>,
    /// k* per agent `[B, N]`.
    pub best_mode: Tensor<2, Int>,
    /// k̂, the most probable mode, per agent `[B, N]`.
    pub top_mode: Tensor<2, Int>,
}

/// Best-of-K regression and probability losses, and the most probable mode's regression.
///
/// # Shapes
/// - `trajectories`: `[B, N, K, T', 2]`, `logits`: `[B, N, K]`, `target`: `[B, N, T', 2]`,
///   `mask`: `[B, N]`
/// - output: L_reg, L_prob, L_top `[1]`; k* `[B, N]`
pub fn best_of_k(
    trajectories: Tensor<5>,
    logits: Tensor<3>,
    target: Tensor<4>,
    mask: Tensor<2, Bool>,
    config: &LossConfig,
) -> BestOfK {
    let [b, n, k, t, _] = trajectories.dims();
    let err = displacement_errors(trajectories, target);
    let ade = err.clone().mean_dim(3).reshape([b, n, k]);
    let fde = err.narrow(3, t - 1, 1).reshape([b, n, k]);
    let score = ade * config.lambda_ade + fde * config.lambda_fde; // [b, n, k]
    let best = score.clone().detach().argmin(2); // [b, n, 1]
    let top = logits.clone().detach().argmax(2); // [b, n, 1]
    let log_pi = log_softmax(logits, 2);
    let nll = match config.prob_target {
        ProbTarget::Hard => log_pi.gather(2, best.clone()).reshape([b, n]).neg(),
        ProbTarget::Soft => {
            let q = softmax(score.clone().detach() / (-config.prob_temperature), 2);
            (q * log_pi).sum_dim(2).reshape([b, n]).neg()
        }
    };
    let reg = score.clone().gather(2, best.clone()).reshape([b, n]);
    let top_reg = score.gather(2, top.clone()).reshape([b, n]);
    let mask = mask.float();
    BestOfK {
        regression: masked_mean(reg, mask.clone()),
        probability: masked_mean(nll, mask.clone()),
        top: masked_mean(top_reg, mask),
        best_mode: best.reshape([b, n]),
        top_mode: top.reshape([b, n]),
    }
}

/// L_col: per real agent, the sum over the other real agents and the steps of
/// relu(min(d, truth distance) − distance of the two most probable modes)² / d², then the mean
/// over real agents.
///
/// # Shapes
/// - `trajectories`: `[B, N, K, T', 2]`, `top_mode`: `[B, N]`, `target`: `[B, N, T', 2]`,
///   `mask`: `[B, N]`
/// - output: `[1]`
pub fn collision_loss(
    trajectories: Tensor<5>,
    top_mode: Tensor<2, Int>,
    target: Tensor<4>,
    mask: Tensor<2, Bool>,
    distance: f64,
) -> Tensor<1> {
    let [b, n, k, t, _] = trajectories.dims();
    assert_shape!(top_mode, [b, n]);
    assert_shape!(target, [b, n, t, 2]);
    assert_shape!(mask, [b, n]);
    assert!(
        k > 0 && distance > 0.0,
        "L_col needs modes and a positive distance"
    );
    let index = top_mode
        .reshape([b, n, 1, 1, 1])
        .repeat_dim(3, t)
        .repeat_dim(4, 2);
    let top = trajectories.gather(2, index).reshape([b, n, t, 2]);
    // Distances between every two agents at every step, `[B, N, N, T']`; the offset keeps
    // sqrt's gradient finite where two forecasts meet exactly (and on the diagonal).
    let pairwise = |p: Tensor<4>| {
        ((p.clone().unsqueeze_dim::<5>(2) - p.unsqueeze_dim::<5>(1))
            .powi_scalar(2)
            .sum_dim(4)
            + 1e-12)
            .sqrt()
            .reshape([b, n, n, t])
    };
    let reach = pairwise(target.detach()).clamp_max(distance);
    let inside = (reach - pairwise(top)).clamp_min(0.0).powi_scalar(2) / (distance * distance);
    let real = mask.float();
    // Pairs of two different real agents.
    let off_diagonal = Tensor::<2>::eye(n, &real.device()).neg() + 1.0;
    let others = real.clone().reshape([b, n, 1])
        * real.clone().reshape([b, 1, n])
        * off_diagonal.reshape([1, n, n]);
    let per_agent = (inside.sum_dim(3).reshape([b, n, n]) * others)
        .sum_dim(2)
        .reshape([b, n]);
    masked_mean(per_agent, real)
}

/// L = L_reg + λ_prob·L_prob + λ_top·L_top + λ_col·L_col + λ_comm·L_comm; with `shares` (a, c),
/// the shard objective a·(L_reg + λ_prob·L_prob + λ_top·L_top + λ_col·L_col) + c·λ_comm·L_comm
/// of [`LossTerms::shard_objective`].
fn combine(
    regression: Tensor<1>,
    probability: Tensor<1>,
    top: Tensor<1>,
    collision: Tensor<1>,
    community: Tensor<1>,
    config: &LossConfig,
    shares: Option<(f64, f64)>,
) -> Tensor<1> {
    let agent_terms = regression
        + probability * config.lambda_prob
        + top * config.lambda_top
        + collision * config.lambda_col;
    match shares {
        None => agent_terms + community * config.lambda_comm,
        Some((a, c)) => agent_terms * a + community * (config.lambda_comm * c),
    }
}

impl LossTerms {
    /// This shard's part of the loss of a batch split into shards of scenes, for data-parallel
    /// gradients: L_reg, L_prob, L_top and L_col are means over the shard's real agents and
    /// L_comm a mean over its scenes, so with `agent_share` = M_s / M (its real agents over the batch's)
    /// and `scene_share` = B_s / B, the shards' objectives sum to the batch's L exactly, and so
    /// do their gradients.
    ///
    /// # Shapes
    /// `[1]`
    pub fn shard_objective(
        &self,
        agent_share: f64,
        scene_share: f64,
        config: &LossConfig,
    ) -> Tensor<1> {
        combine(
            self.regression.clone(),
            self.probability.clone(),
            self.top.clone(),
            self.collision.clone(),
            self.community.clone(),
            config,
            Some((agent_share, scene_share)),
        )
    }
}

/// The total loss L of Eq. 24.
///
/// # Shapes
/// As [`best_of_k`], plus `community_loss` `[1]`.
pub fn total_loss(
    trajectories: Tensor<5>,
    logits: Tensor<3>,
    community_loss: Tensor<1>,
    target: Tensor<4>,
    mask: Tensor<2, Bool>,
    config: &LossConfig,
) -> LossTerms {
    let BestOfK {
        regression,
        probability,
        top,
        best_mode,
        top_mode,
    } = best_of_k(
        trajectories.clone(),
        logits,
        target.clone(),
        mask.clone(),
        config,
    );
    let collision = if config.lambda_col > 0.0 {
        collision_loss(trajectories, top_mode, target, mask, config.col_distance)
    } else {
        Tensor::zeros([1], &regression.device())
    };
    let total = combine(
        regression.clone(),
        probability.clone(),
        top.clone(),
        collision.clone(),
        community_loss.clone(),
        config,
        None,
    );
    LossTerms {
        total,
        regression,
        probability,
        top,
        collision,
        community: community_loss,
        best_mode,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mamba::scan::tests::device;
    use burn::tensor::Distribution;

    #[test]
    fn picks_the_best_mode_per_agent_and_ignores_padding() {
        let device = device();
        // Two agents (second padded), K = 2, T' = 2. Target: (1,0), (2,0).
        // Mode 0 is off by 1 in y at both steps (ADE 1, FDE 1); mode 1 is exact.
        let traj = Tensor::<5>::from_data(
            TensorData::new(
                vec![
                    1.0f32, 1.0, 2.0, 1.0, 1.0, 0.0, 2.0, 0.0, // agent 0
                    50.0, 50.0, 50.0, 50.0, 50.0, 50.0, 50.0, 50.0, // padded agent 1
                ],
                [1, 2, 2, 2, 2],
            ),
            &device,
        );
        let target = Tensor::<4>::from_data(
            TensorData::new(
                vec![1.0f32, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                [1, 2, 2, 2],
            ),
            &device,
        );
        let logits = Tensor::<3>::from_data(
            TensorData::new(vec![0.0f32, 0.0, 9.0, 9.0], [1, 2, 2]),
            &device,
        );
        let mask =
            Tensor::<2, Bool>::from_data(TensorData::new(vec![true, false], [1, 2]), &device);
        let cfg = LossConfig::new();
        let BestOfK {
            regression: reg,
            probability: prob,
            top,
            best_mode: best,
            ..
        } = best_of_k(traj, logits, target, mask, &cfg);
        assert!(reg.into_scalar::<f32>().abs() < 1e-5);
        assert!((prob.into_scalar::<f32>() - 2f32.ln()).abs() < 1e-5);
        // Tied logits: the arg-max is mode 0, ADE 1 + FDE 1.
        assert!((top.into_scalar::<f32>() - 2.0).abs() < 1e-5);
        let best: Vec<i64> = best
            .into_data()
            .convert::<i64>()
            .try_to_vec::<i64>()
            .unwrap();
        assert_eq!(best[0], 1);
    }

    #[test]
    fn total_weights_the_terms() {
        let device = device();
        let traj = Tensor::<5>::zeros([1, 1, 1, 1, 2], &device);
        let target =
            Tensor::<4>::from_data(TensorData::new(vec![3.0f32, 4.0], [1, 1, 1, 2]), &device);
        let mask = Tensor::<2, Bool>::from_data(TensorData::new(vec![true], [1, 1]), &device);
        let comm = Tensor::<1>::from_data(TensorData::new(vec![-0.5f32], [1]), &device);
        let terms = total_loss(
            traj,
            Tensor::zeros([1, 1, 1], &device),
            comm,
            target,
            mask,
            &LossConfig::new(),
        );
        // ADE = FDE = 5, L_prob = 0 (one mode), L_comm = −0.5: L = 10 − 0.025.
        assert!((terms.total.into_scalar::<f32>() - 9.975).abs() < 1e-5);
    }

    #[test]
    fn shard_objectives_sum_to_the_batch_loss() {
        let device = device();
        device.seed(3);
        // Three scenes with 3, 1 and 2 real agents of N = 3, K = 4, T' = 5; shards {0, 1}, {2}.
        let traj = Tensor::<5>::random([3, 3, 4, 5, 2], Distribution::Normal(0.0, 1.0), &device);
        let target = Tensor::<4>::random([3, 3, 5, 2], Distribution::Normal(0.0, 1.0), &device);
        let logits = Tensor::<3>::random([3, 3, 4], Distribution::Normal(0.0, 1.0), &device);
        let real = [3usize, 1, 2];
        let flags: Vec<bool> = real
            .iter()
            .flat_map(|&r| (0..3).map(move |i| i < r))
            .collect();
        let mask = Tensor::<2, Bool>::from_data(TensorData::new(flags, [3, 3]), &device);
        let per_scene = [-0.9f32, -0.2, -0.6];
        let comm = |r: std::ops::Range<usize>| {
            let v = &per_scene[r];
            Tensor::<1>::from_floats([v.iter().sum::<f32>() / v.len() as f32], &device)
        };
        let cfg = LossConfig::new().with_lambda_top(0.3);
        let whole = total_loss(
            traj.clone(),
            logits.clone(),
            comm(0..3),
            target.clone(),
            mask.clone(),
            &cfg,
        )
        .total
        .into_scalar::<f32>();
        let (mut sum, mut naive) = (0.0, 0.0);
        for r in [0..2, 2..3] {
            let terms = total_loss(
                traj.clone().slice(r.clone()),
                logits.clone().slice(r.clone()),
                comm(r.clone()),
                target.clone().slice(r.clone()),
                mask.clone().slice(r.clone()),
                &cfg,
            );
            let agents: usize = real[r.clone()].iter().sum();
            naive += terms.total.clone().into_scalar::<f32>() / 2.0;
            sum += terms
                .shard_objective(agents as f64 / 6.0, r.len() as f64 / 3.0, &cfg)
                .into_scalar::<f32>();
        }
        assert!((sum - whole).abs() < 1e-5 * whole.abs(), "{sum} vs {whole}");
        // The plain mean of the shards' losses is not the batch loss (4 and 2 agents).
        assert!((naive - whole).abs() > 1e-2, "{naive} vs {whole}");
    }

    #[test]
    fn the_soft_target_weighs_every_mode_by_its_error() {
        let device = device();
        // One agent, K = 2, T' = 1, target (0, 0): mode 0 misses by 1 (score ADE + FDE = 2),
        // mode 1 by 2 (score 4). τ = 1: q = softmax(−2, −4) = (0.8808, 0.1192).
        let traj = Tensor::<5>::from_data(
            TensorData::new(vec![1.0f32, 0.0, 0.0, 2.0], [1, 1, 2, 1, 2]),
            &device,
        );
        let target = Tensor::<4>::zeros([1, 1, 1, 2], &device);
        let mask = Tensor::<2, Bool>::from_data(TensorData::new(vec![true], [1, 1]), &device);
        let logits = Tensor::<3>::from_data(TensorData::new(vec![0.0f32, 1.0], [1, 1, 2]), &device);
        let cfg = LossConfig::new()
            .with_prob_target(ProbTarget::Soft)
            .with_prob_temperature(1.0);
        let BestOfK {
            regression: reg,
            probability: prob,
            top,
            best_mode: best,
            ..
        } = best_of_k(
            traj.clone(),
            logits.clone(),
            target.clone(),
            mask.clone(),
            &cfg,
        );
        // π ranks mode 1 first (logit 1 > 0): L_top is its score, 4.
        assert!((top.into_scalar::<f32>() - 4.0).abs() < 1e-5);
        let (q0, q1) = (1.0 / (1.0 + (-2f32).exp()), 1.0 / (1.0 + 2f32.exp()));
        let log_z = (1.0f32 + 1f32.exp()).ln();
        let want = -(q0 * (0.0 - log_z) + q1 * (1.0 - log_z));
        assert!((prob.into_scalar::<f32>() - want).abs() < 1e-5);
        assert!((reg.into_scalar::<f32>() - 2.0).abs() < 1e-5);
        assert_eq!(
            best.into_data()
                .convert::<i64>()
                .try_to_vec::<i64>()
                .unwrap(),
            vec![0]
        );
        // The hard target is −log π_0.
        let hard = best_of_k(traj, logits, target, mask, &LossConfig::new()).probability;
        assert!((hard.into_scalar::<f32>() - log_z).abs() < 1e-5);
    }

    /// The loss terms of `traj` (community loss 0) and the gradient of their total with
    /// respect to `traj`, flattened.
    fn loss_and_grad(
        traj: &Tensor<5>,
        logits: &Tensor<3>,
        target: &Tensor<4>,
        mask: &Tensor<2, Bool>,
        cfg: &LossConfig,
    ) -> (LossTerms, Vec<f32>) {
        let comm = Tensor::<1>::zeros([1], &traj.device());
        let terms = total_loss(
            traj.clone(),
            logits.clone(),
            comm,
            target.clone(),
            mask.clone(),
            cfg,
        );
        let grads = terms.total.backward();
        let g = traj
            .grad(&grads)
            .unwrap()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        (terms, g)
    }

    #[test]
    fn the_top_term_trains_the_most_probable_mode_even_when_another_wins() {
        let device = device().autodiff();
        // One agent, K = 2, T' = 1, target (0, 0): mode 0 is the winner (off by 1), mode 1 the
        // most probable (logit 3) and off by 2.
        let traj = Tensor::<5>::from_data(
            TensorData::new(vec![1.0f32, 0.0, 0.0, 2.0], [1, 1, 2, 1, 2]),
            &device,
        )
        .require_grad();
        let target = Tensor::<4>::zeros([1, 1, 1, 2], &device);
        let mask = Tensor::<2, Bool>::from_data(TensorData::new(vec![true], [1, 1]), &device);
        let logits = Tensor::<3>::from_data(TensorData::new(vec![0.0f32, 3.0], [1, 1, 2]), &device);
        let grad_of_mode_1 = |lambda_top: f64| {
            let cfg = LossConfig::new().with_lambda_top(lambda_top);
            let (terms, g) = loss_and_grad(&traj, &logits, &target, &mask, &cfg);
            (terms.top.into_scalar::<f32>(), g[2..].to_vec())
        };
        // λ_top 0 (the paper): the losing mode gets no gradient.
        let (top, g) = grad_of_mode_1(0.0);
        assert!(
            (top - 4.0).abs() < 1e-5,
            "L_top = ADE 2 + FDE 2, logged at any λ_top"
        );
        assert_eq!(g, vec![0.0, 0.0]);
        // λ_top 0.5: d(0.5·(ADE + FDE))/dy = 0.5·2·(y/|y|) = 1 toward the target.
        let (_, g) = grad_of_mode_1(0.5);
        assert!(g[0].abs() < 1e-5 && (g[1] - 1.0).abs() < 1e-4, "{g:?}");
    }

    /// `[1, n, k, t, 2]` trajectories from `points[i][k][t]`.
    fn modes(points: &[Vec<Vec<[f32; 2]>>], device: &Device) -> Tensor<5> {
        let (n, k, t) = (points.len(), points[0].len(), points[0][0].len());
        let flat: Vec<f32> = points
            .iter()
            .flatten()
            .flatten()
            .flatten()
            .copied()
            .collect();
        Tensor::from_data(TensorData::new(flat, [1, n, k, t, 2]), device)
    }

    fn paths(points: &[Vec<[f32; 2]>], device: &Device) -> Tensor<4> {
        let (n, t) = (points.len(), points[0].len());
        let flat: Vec<f32> = points.iter().flatten().flatten().copied().collect();
        Tensor::from_data(TensorData::new(flat, [1, n, t, 2]), device)
    }

    fn ints(v: &[i64], device: &Device) -> Tensor<2, Int> {
        Tensor::from_data(TensorData::new(v.to_vec(), [1, v.len()]), device)
    }

    fn bools(v: &[bool], device: &Device) -> Tensor<2, Bool> {
        Tensor::from_data(TensorData::new(v.to_vec(), [1, v.len()]), device)
    }

    #[test]
    fn the_collision_term_counts_the_most_probable_modes_of_real_agents_only() {
        let device = device();
        let d = 0.3;
        // Three agents, K = 2, T' = 2; the truths 5 m apart. Agents 0 and 1 have most probable
        // modes (mode 1) on the same point at step 0 and 1 m apart at step 1; their mode 0s
        // are on top of each other throughout, but are not the most probable. Agent 2 is
        // padding, parked on agent 0's forecast.
        let far = |i: f32| vec![[5.0 * i, 0.0], [5.0 * i, 1.0]];
        let truth = paths(&[far(0.0), far(1.0), far(2.0)], &device);
        let same = vec![[9.0, 9.0], [9.0, 9.0]];
        let traj = modes(
            &[
                vec![same.clone(), vec![[0.0, 0.0], [0.0, 0.0]]],
                vec![same.clone(), vec![[0.0, 0.0], [1.0, 0.0]]],
                vec![same, vec![[0.0, 0.0], [0.0, 0.0]]],
            ],
            &device,
        );
        let mask = bools(&[true, true, false], &device);
        let loss = |top: &[i64]| {
            collision_loss(
                traj.clone(),
                ints(top, &device),
                truth.clone(),
                mask.clone(),
                d,
            )
            .into_scalar::<f32>()
        };
        // Each real agent: (d − 0)²/d² = 1 at step 0, nothing at step 1; the mean over the two
        // real agents is 1 (less 10⁻⁵: sqrt's offset makes a meeting 10⁻⁶ apart). The padded
        // agent adds nothing, though it sits on agent 0.
        assert!(
            (loss(&[1, 1, 1]) - 1.0).abs() < 1e-4,
            "{}",
            loss(&[1, 1, 1])
        );
        // The mode 0s meet at both steps: 2 per agent.
        assert!(
            (loss(&[0, 0, 0]) - 2.0).abs() < 1e-4,
            "{}",
            loss(&[0, 0, 0])
        );
        // Agent 0's mode 1 against agent 1's mode 0 (9 m away): nothing.
        assert!(loss(&[1, 0, 1]).abs() < 1e-6);
    }

    #[test]
    fn the_collision_term_never_pushes_apart_beyond_the_truth() {
        let device = device();
        let d = 0.3;
        // Two agents whose truths walk 0.1 m apart: forecasts 0.1 m apart cost nothing, and
        // forecasts 0.05 m apart cost (0.1 − 0.05)²/d² per agent.
        let truth = paths(&[vec![[0.0, 0.0]], vec![[0.1, 0.0]]], &device);
        let at = |gap: f32| modes(&[vec![vec![[0.0, 0.0]]], vec![vec![[gap, 0.0]]]], &device);
        let mask = bools(&[true, true], &device);
        let loss = |gap: f32| {
            collision_loss(
                at(gap),
                ints(&[0, 0], &device),
                truth.clone(),
                mask.clone(),
                d,
            )
            .into_scalar::<f32>()
        };
        assert!(loss(0.1).abs() < 1e-6, "{}", loss(0.1));
        let want = (0.05f32 * 0.05) / (0.09);
        assert!((loss(0.05) - want).abs() < 1e-5, "{} vs {want}", loss(0.05));
        // Truths far apart: the cap is d, and 0.5 m is outside it.
        let far = paths(&[vec![[0.0, 0.0]], vec![[3.0, 0.0]]], &device);
        let l = collision_loss(
            at(0.5),
            ints(&[0, 0], &device),
            far.clone(),
            mask.clone(),
            d,
        );
        assert!(l.into_scalar::<f32>().abs() < 1e-6);
        let l = collision_loss(at(0.15), ints(&[0, 0], &device), far, mask, d);
        assert!(
            (l.into_scalar::<f32>() - 0.25).abs() < 1e-5,
            "(0.3 − 0.15)²/0.09"
        );
    }

    #[test]
    fn the_collision_term_pushes_the_two_most_probable_modes_apart() {
        let device = device().autodiff();
        // Two agents, K = 2, T' = 1, truths 5 m apart; the most probable modes (mode 1, logit
        // 3) 0.1 m apart along x; the mode 0s far away.
        let traj = modes(
            &[
                vec![vec![[-9.0, 0.0]], vec![[0.0, 0.0]]],
                vec![vec![[9.0, 0.0]], vec![[0.1, 0.0]]],
            ],
            &device,
        )
        .require_grad();
        let target = paths(&[vec![[0.0, 0.0]], vec![[5.0, 0.0]]], &device);
        let mask = bools(&[true, true], &device);
        let logits = Tensor::<3>::from_data(
            TensorData::new(vec![0.0f32, 3.0, 0.0, 3.0], [1, 2, 2]),
            &device,
        );
        let grad = |lambda_col: f64| {
            let cfg = LossConfig::new().with_lambda_col(lambda_col);
            let (terms, g) = loss_and_grad(&traj, &logits, &target, &mask, &cfg);
            (terms.collision.into_scalar::<f32>(), g)
        };
        let (off, _) = grad(0.0);
        assert_eq!(off, 0.0, "λ_col 0: not computed");
        // λ_col 1 against λ_col 0: the difference is L_col's gradient alone. Each agent's term
        // is (0.3 − 0.1)²/0.09 and the mean over the two is the same; d/dx of it pushes agent 0
        // toward −x and agent 1 toward +x, with equal size, and moves nothing else.
        let (col, g1) = grad(1.0);
        let (_, g0) = grad(0.0);
        assert!((col - 0.04 / 0.09).abs() < 1e-5, "{col}");
        let diff: Vec<f32> = g1.iter().zip(&g0).map(|(a, b)| a - b).collect();
        // Layout [agent][mode][x, y]: agent 0 mode 1 is diff[2..4], agent 1 mode 1 diff[6..8].
        // Gradient descent moves against the gradient, so agent 0's x gradient is positive.
        let (g_a, g_b) = (diff[2], diff[6]);
        assert!(
            g_a > 0.0 && g_b < 0.0 && (g_a + g_b).abs() < 1e-4,
            "{diff:?}"
        );
        // Per agent: d/dx_a of 2·(0.3 − (x_b − x_a))²/0.09 / 2 = 2·0.2/0.09.
        assert!((g_a - 0.4 / 0.09).abs() < 1e-3, "{g_a}");
        for (i, v) in diff.iter().enumerate() {
            if i != 2 && i != 6 {
                assert!(v.abs() < 1e-6, "element {i}: {v}");
            }
        }
    }
}
