//! Training objective (paper Sec. III-H-2, Eqs. 21-24; design §8), pure tensor functions.
//!
//! ```text
//! ADE_k = mean_t |Ŷ_t^(k) − Y_t|,  FDE_k = |Ŷ_T'^(k) − Y_T'|      per agent
//! k* = argmin_k λ_ADE·ADE_k + λ_FDE·FDE_k                        (no gradient through k*)
//! L_reg = λ_ADE·ADE_k* + λ_FDE·FDE_k*                            means over real agents
//! L_prob = −log π_k*                                             hard target (the paper)
//!        | −Σ_k q_k log π_k,  q = softmax(−score/τ) (no gradient)  soft target (HiVT-style)
//! L_top = λ_ADE·ADE_k̂ + λ_FDE·FDE_k̂,  k̂ = argmax_k π_k           (no gradient through k̂)
//! L = L_reg + λ_prob·L_prob + λ_top·L_top + λ_comm·L_comm        λ_prob 0.1, λ_top 0, λ_comm 0.05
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
    let top_reg = score.gather(2, top).reshape([b, n]);
    let mask = mask.float();
    BestOfK {
        regression: masked_mean(reg, mask.clone()),
        probability: masked_mean(nll, mask.clone()),
        top: masked_mean(top_reg, mask),
        best_mode: best.reshape([b, n]),
    }
}

/// L = L_reg + λ_prob·L_prob + λ_top·L_top + λ_comm·L_comm; with `shares` (a, c), the shard
/// objective a·(L_reg + λ_prob·L_prob + λ_top·L_top) + c·λ_comm·L_comm of
/// [`LossTerms::shard_objective`].
fn combine(
    regression: Tensor<1>,
    probability: Tensor<1>,
    top: Tensor<1>,
    community: Tensor<1>,
    config: &LossConfig,
    shares: Option<(f64, f64)>,
) -> Tensor<1> {
    let agent_terms = regression + probability * config.lambda_prob + top * config.lambda_top;
    match shares {
        None => agent_terms + community * config.lambda_comm,
        Some((a, c)) => agent_terms * a + community * (config.lambda_comm * c),
    }
}

impl LossTerms {
    /// This shard's part of the loss of a batch split into shards of scenes, for data-parallel
    /// gradients: L_reg, L_prob and L_top are means over the shard's real agents and L_comm a
    /// mean over its scenes, so with `agent_share` = M_s / M (its real agents over the batch's)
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
    } = best_of_k(trajectories, logits, target, mask, config);
    let total = combine(
        regression.clone(),
        probability.clone(),
        top.clone(),
        community_loss.clone(),
        config,
        None,
    );
    LossTerms {
        total,
        regression,
        probability,
        top,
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
        let comm = Tensor::<1>::zeros([1], &device);
        let grad_of_mode_1 = |lambda_top: f64| {
            let cfg = LossConfig::new().with_lambda_top(lambda_top);
            let terms = total_loss(
                traj.clone(),
                logits.clone(),
                comm.clone(),
                target.clone(),
                mask.clone(),
                &cfg,
            );
            let grads = terms.total.backward();
            let g = traj
                .grad(&grads)
                .unwrap()
                .into_data()
                .try_to_vec::<f32>()
                .unwrap();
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
}
