//! Topology-guided node prioritization (paper Sec. III-D; design §4) and community
//! information chunking (Sec. III-F-3).
//!
//! ```text
//! score_i(t) = H_i(t) (+ H_i^comm)                       [B, T, N]
//! training:  score += N(0, 1) · perm_noise · std(scene's real scores)   (permutation training)
//! order(t)   = argsort ascending (most central last), padded agents after every real one
//! chunked:   key = rank of argmax community (by mean member score, ascending)
//!                  + member score normalised to [0, ½)    → communities contiguous
//! inverse    = argsort(order): gathers the scan's outputs back to input order
//! ties:      scores (and community means) are compared on a grid of TIE = 1e-4; equal ones
//!            keep the agents' index order
//! ```
//!
//! The order matters only where a scan runs along agents (the global interaction scan). The tie
//! rule is not in the paper (design §4): in exact arithmetic a two-person scene's two degrees are
//! equal (every term of Eq. 3 is symmetric in i and j), and without the grid the order of such a
//! pair, and everything the scan computes after it, was decided by float rounding, which differs
//! between backends (ndarray and flex forecast 10 of hotel's 301 test windows differently).
//!
//! Dimension legend: B scenes, T observed steps, N agents, C communities, d model.

use burn::module::{Flag, Param};
use burn::prelude::*;
use burn::tensor::Distribution;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;

/// Configuration of the [`NodePrioritizer`], the `[model.prioritizer]` table of a config.
#[derive(Config, Debug)]
pub struct NodePrioritizerConfig {
    /// Std of the training noise on scores, as a fraction of the scene's score std.
    #[config(default = 0.1)]
    pub perm_noise: f64,
    /// Noisy orderings averaged at evaluation (1: the noiseless order only; more needs the
    /// `experiments` feature).
    #[config(default = 1)]
    pub eval_orderings: usize,
}

/// Sorts agents by centrality per step.
#[derive(Module, Debug)]
pub struct NodePrioritizer {
    /// Noise fraction.
    pub perm_noise: f64,
    /// Training behaviour (noise) on; cleared by `valid()`/`freeze()`.
    pub training: Param<Flag>,
}

impl NodePrioritizerConfig {
    /// Builds the prioritizer.
    pub fn init(&self) -> NodePrioritizer {
        NodePrioritizer {
            perm_noise: self.perm_noise,
            training: Param::from_bool(true),
        }
    }
}

/// An agent order per step and its inverse.
#[derive(Debug, Clone)]
pub struct Ordering {
    /// `order[b, t, k]` = the agent at sequence position k, `[B, T, N]`.
    pub order: Tensor<3, Int>,
    /// `inverse[b, t, i]` = the position of agent i, `[B, T, N]`.
    pub inverse: Tensor<3, Int>,
}

impl Ordering {
    /// Reorders features into sequence order.
    ///
    /// # Shapes
    /// - `x`: `[B, T, N, d]` → `[B, T, N, d]`
    pub fn apply(&self, x: Tensor<4>) -> Tensor<4> {
        gather_agents(x, self.order.clone())
    }

    /// Restores the input order.
    ///
    /// # Shapes
    /// - `x`: `[B, T, N, d]` → `[B, T, N, d]`
    pub fn restore(&self, x: Tensor<4>) -> Tensor<4> {
        gather_agents(x, self.inverse.clone())
    }
}

fn gather_agents(x: Tensor<4>, index: Tensor<3, Int>) -> Tensor<4> {
    let [b, t, n, d] = x.dims();
    x.gather(2, index.unsqueeze_dim::<4>(3).expand([b, t, n, d]))
}

/// A key larger than any real one, so padded agents sort last.
const PADDED_KEY: f64 = 1e9;

/// Scores that round to the same multiple of this are a tie (broken by agent index): far above
/// the float rounding of a degree (≈ 1e-7 of it), far below any difference that means something.
pub const TIE: f64 = 1e-4;

/// `x` snapped to the [`TIE`] grid, in units of it (whole numbers, exact in f32 below 2²⁴).
pub fn tie_grid<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    (x / TIE).round()
}

/// The candidates whose `key` is the largest among the candidates on the [`TIE`] grid (several
/// where they tie).
///
/// # Shapes
/// - `key`: `[B, N]`, `candidates`: `[B, N]` → `[B, N]`
pub fn largest_on_grid(key: Tensor<2>, candidates: Tensor<2, Bool>) -> Tensor<2, Bool> {
    let [b, n] = key.dims();
    let q = tie_grid(key).mask_fill(candidates.clone().bool_not(), f64::from(f32::MIN));
    let top = q.clone().max_dim(1).expand([b, n]);
    q.equal(top).bool_and(candidates)
}

/// The lowest index whose flag is set, per row (0 for a row with none).
///
/// # Shapes
/// - `flags`: `[B, N]` → `[B]`
pub fn first_set(flags: Tensor<2, Bool>) -> Tensor<1, Int> {
    let [b, n] = flags.dims();
    // Weights n, n − 1, …, 1 by index: the argmax is the first set flag.
    let first = Tensor::<1, Int>::arange(0..n as i64, &flags.device())
        .float()
        .neg()
        .add_scalar(n as f64)
        .reshape([1, n])
        .expand([b, n]);
    (flags.float() * first).argmax(1).reshape([b])
}

/// The rank of each element along the last dim by `key` on the [`TIE`] grid, equal keys by
/// index: a permutation of 0..N per row whatever rounding the backend did below the grid.
///
/// # Shapes
/// - `key`: `[B, T, N]` → `[B, T, N]`
pub fn tie_ranks(key: Tensor<3>) -> Tensor<3, Int> {
    let [b, t, n] = key.dims();
    let q = tie_grid(key);
    let qi = q.clone().reshape([b, t, n, 1]).expand([b, t, n, n]);
    let qj = q.reshape([b, t, 1, n]).expand([b, t, n, n]);
    let index = Tensor::<1, Int>::arange(0..n as i64, &qi.device());
    let earlier = index
        .clone()
        .reshape([1, n])
        .lower(index.reshape([n, 1])) // [i, j]: j < i
        .reshape([1, 1, n, n])
        .expand([b, t, n, n]);
    let before = qj
        .clone()
        .lower(qi.clone())
        .bool_or(qj.equal(qi).bool_and(earlier));
    before.int().sum_dim(3).reshape([b, t, n])
}

impl NodePrioritizer {
    /// Whether scores get permutation noise: the training flag on an autodiff device.
    pub fn is_training(&self, device: &Device) -> bool {
        self.training.is_enabled() && device.is_autodiff() && self.perm_noise > 0.0
    }

    /// Adds the training noise (no-op in eval). Std is per scene over real agents and steps.
    /// The N(0, 1) draws come from `seed` where given (a host generator, the same numbers on
    /// every backend and thread), else from the device's generator.
    ///
    /// # Shapes
    /// - `scores`: `[B, T, N]`, `mask`: `[B, N]` → `[B, T, N]`
    pub fn perturb(
        &self,
        scores: Tensor<3>,
        mask: Tensor<2, Bool>,
        force: bool,
        seed: Option<u64>,
    ) -> Tensor<3> {
        if !force && !self.is_training(&scores.device()) {
            return scores;
        }
        let [b, t, n] = scores.dims();
        let m = mask.float().reshape([b, 1, n]).expand([b, t, n]);
        let count = m.clone().sum_dims(&[1, 2]).clamp_min(1.0); // [b,1,1]
        let mean = (scores.clone() * m.clone()).sum_dims(&[1, 2]) / count.clone();
        let var = ((scores.clone() - mean).powi_scalar(2) * m).sum_dims(&[1, 2]) / count;
        let std = var.sqrt().clamp_min(1e-6);
        let device = scores.device();
        let noise = match seed {
            None => Tensor::random([b, t, n], Distribution::Normal(0.0, 1.0), &device),
            Some(seed) => {
                let mut rng = StdRng::seed_from_u64(seed);
                let draws: Vec<f32> = (0..b * t * n)
                    .map(|_| rng.sample::<f32, _>(StandardNormal))
                    .collect();
                Tensor::from_data(TensorData::new(draws, [b, t, n]), &device)
            }
        };
        scores + noise * std * self.perm_noise
    }

    /// Ascending order of `scores` (most central last), padded agents last; with assignments,
    /// the community-chunked order.
    ///
    /// # Shapes
    /// - `scores`: `[B, T, N]` (already perturbed if wanted), `mask`: `[B, N]`,
    ///   `assignments`: `[B, N, C]`
    /// - output: order and inverse `[B, T, N]`
    pub fn order(
        &self,
        scores: Tensor<3>,
        mask: Tensor<2, Bool>,
        assignments: Option<Tensor<3>>,
    ) -> Ordering {
        let [b, t, n] = scores.dims();
        // On the tie grid from the start, so that the chunked keys below are computed from the
        // same numbers on every backend.
        let scores = tie_grid(scores.detach()) * TIE;
        let padded = mask.clone().bool_not().reshape([b, 1, n]).expand([b, t, n]);
        let key = match assignments {
            None => scores.mask_fill(padded, PADDED_KEY),
            Some(s) => chunk_keys(scores, mask, s.detach()).mask_fill(padded, PADDED_KEY),
        };
        // The ranks are a permutation (no ties left), so the argsort needs no stability.
        let inverse = tie_ranks(key);
        let order = inverse.clone().argsort(2);
        Ordering { order, inverse }
    }
}

/// Sort keys that put each argmax community in one contiguous block (blocks ascending by the
/// mean score of their members, members ascending by score).
fn chunk_keys(scores: Tensor<3>, mask: Tensor<2, Bool>, s: Tensor<3>) -> Tensor<3> {
    let [b, t, n] = scores.dims();
    let c = s.dims()[2];
    let community = s.argmax(2).reshape([b, n]); // [b, n]
    let real = mask.float().reshape([b, n, 1]);
    // arange == community rather than one_hot, which refuses C = 1.
    let member = Tensor::<1, Int>::arange(0..c as i64, &scores.device())
        .reshape([1, 1, c])
        .expand([b, n, c])
        .equal(community.clone().reshape([b, n, 1]).expand([b, n, c]))
        .float()
        * real.clone(); // [b, n, c]
    let counts = member.clone().sum_dim(1); // [b, 1, c]
    let mean = scores.clone().matmul(member) / counts.clone().clamp_min(1.0); // [b, t, c]
    let mean = mean.mask_fill(counts.equal_elem(0.0).expand([b, t, c]), PADDED_KEY);
    let rank = tie_ranks(mean).float(); // [b, t, c]
    let agent_rank = rank.gather(2, community.reshape([b, 1, n]).expand([b, t, n]));
    // Scores squeezed into [0, 1/2) per (scene, step) over real agents.
    let real_t = real.reshape([b, 1, n]).expand([b, t, n]).equal_elem(1.0);
    let lo = scores
        .clone()
        .mask_fill(real_t.clone().bool_not(), PADDED_KEY)
        .min_dim(2);
    let hi = scores
        .clone()
        .mask_fill(real_t.bool_not(), -PADDED_KEY)
        .max_dim(2);
    let within = (scores - lo.clone()) / (hi - lo).clamp_min(1e-9) * 0.499;
    agent_rank + within
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mamba::scan::tests::device;

    fn floats<const D: usize>(values: Vec<f32>, shape: [usize; D], device: &Device) -> Tensor<D> {
        Tensor::from_data(TensorData::new(values, shape), device)
    }

    /// A one-scene mask `[1, n]`.
    fn present(values: Vec<bool>, device: &Device) -> Tensor<2, Bool> {
        let n = values.len();
        Tensor::from_data(TensorData::new(values, [1, n]), device)
    }

    fn ints(t: Tensor<3, Int>) -> Vec<i64> {
        t.into_data().convert::<i64>().try_to_vec::<i64>().unwrap()
    }

    #[test]
    fn ascending_with_padding_last_and_inverse_restores() {
        let device = device();
        let scores = floats(vec![3.0f32, 0.5, 9.0, 1.0], [1, 1, 4], &device);
        let mask = present(vec![true, true, false, true], &device);
        let p = NodePrioritizerConfig::new().init();
        let o = p.order(scores, mask, None);
        assert_eq!(ints(o.order.clone()), vec![1, 3, 0, 2]);
        let x = floats(vec![10.0f32, 11.0, 12.0, 13.0], [1, 1, 4, 1], &device);
        let seq: Vec<f32> = o.apply(x.clone()).into_data().try_to_vec::<f32>().unwrap();
        assert_eq!(seq, vec![11.0, 13.0, 10.0, 12.0]);
        o.restore(o.apply(x.clone()))
            .into_data()
            .assert_eq(&x.into_data(), true);
    }

    #[test]
    fn chunking_keeps_communities_contiguous() {
        let device = device();
        // Agents 0,2 in community 1 (scores 5, 6), agents 1,3 in community 0 (scores 1, 9):
        // community means 5.5 vs 5 → community 0 first: [1, 3] then [0, 2].
        let scores = floats(vec![5.0f32, 1.0, 6.0, 9.0], [1, 1, 4], &device);
        let mask = present(vec![true; 4], &device);
        let s = floats(
            vec![0.1f32, 0.9, 0.8, 0.2, 0.3, 0.7, 0.6, 0.4],
            [1, 4, 2],
            &device,
        );
        let o = NodePrioritizerConfig::new()
            .init()
            .order(scores.clone(), mask.clone(), Some(s));
        assert_eq!(ints(o.order), vec![1, 3, 0, 2]);
        // Without chunking it is plain ascending.
        let o = NodePrioritizerConfig::new()
            .init()
            .order(scores, mask, None);
        assert_eq!(ints(o.order), vec![1, 0, 2, 3]);
    }

    #[test]
    fn scores_within_the_tie_grid_keep_the_index_order_and_ranks_are_a_permutation() {
        // Agents 0 and 1 differ by float rounding (a two-person scene's equal degrees), either
        // way round: both orders put agent 0 first. Agent 2 is a real 1e-3 ahead of them.
        let device = device();
        let mask = present(vec![true; 4], &device);
        let p = NodePrioritizerConfig::new().init();
        for (a, b) in [(0.7f32, 0.700_000_1), (0.700_000_1, 0.7)] {
            let scores = floats(vec![a, b, 0.699, 0.701], [1, 1, 4], &device);
            let o = p.order(scores.clone(), mask.clone(), None);
            assert_eq!(ints(o.order.clone()), vec![2, 0, 1, 3], "{a} {b}");
            assert_eq!(ints(o.inverse), vec![1, 2, 0, 3]);
            // Chunked, all in one community: the same.
            let s = Tensor::<3>::ones([1, 4, 1], &device);
            let o = p.order(scores, mask.clone(), Some(s));
            assert_eq!(ints(o.order), vec![2, 0, 1, 3], "chunked {a} {b}");
        }
        // Two communities whose means tie within the grid: the one with the lower index first.
        let scores = floats(vec![0.5f32, 0.500_000_1], [1, 1, 2], &device);
        let mask2 = present(vec![true; 2], &device);
        let s = floats(vec![0.0f32, 1.0, 1.0, 0.0], [1, 2, 2], &device);
        let o = p.order(scores, mask2, Some(s));
        assert_eq!(ints(o.order), vec![1, 0], "community 0 (agent 1) first");
        let many = floats(
            vec![3.0f32, 3.0, 1.0, 3.000_01, 2.0, 1.0],
            [1, 1, 6],
            &device,
        );
        let mut ranks = ints(tie_ranks(many));
        assert_eq!(ranks, vec![3, 4, 0, 5, 2, 1]);
        ranks.sort();
        assert_eq!(ranks, (0..6).collect::<Vec<_>>());
    }

    #[test]
    fn noise_only_in_training() {
        let device = device();
        let p = NodePrioritizerConfig::new().init();
        let scores = floats(vec![1.0f32, 2.0, 3.0], [1, 1, 3], &device);
        let mask = present(vec![true; 3], &device);
        // A plain (non-autodiff) device is evaluation: scores untouched.
        p.perturb(scores.clone(), mask.clone(), false, None)
            .into_data()
            .assert_eq(&scores.clone().into_data(), true);
        let ad = device.autodiff();
        ad.seed(3);
        let s_ad = floats(vec![1.0f32, 2.0, 3.0], [1, 1, 3], &ad);
        let m_ad = present(vec![true; 3], &ad);
        let noisy = p.perturb(s_ad.clone(), m_ad, false, None);
        let diff = (noisy - s_ad).abs().max().into_scalar::<f32>();
        // std of scores is 0.816, noise std 0.08: non-zero but small.
        assert!(diff > 0.0 && diff < 0.5, "{diff}");
        assert!(!p.valid().is_training(&ad));
    }

    #[test]
    fn seeded_noise_ignores_the_device_generator() {
        let ad = device().autodiff();
        let p = NodePrioritizerConfig::new().init();
        let scores = floats(vec![1.0f32, 2.0, 3.0, 5.0, 4.0, 0.0], [1, 2, 3], &ad);
        let mask = present(vec![true; 3], &ad);
        let draw = |device_seed: u64, seed: u64| {
            ad.seed(device_seed);
            p.perturb(scores.clone(), mask.clone(), false, Some(seed))
                .into_data()
                .convert::<f32>()
                .try_to_vec::<f32>()
                .unwrap()
        };
        let a = draw(1, 7);
        assert_eq!(a, draw(2, 7), "the device's generator must not matter");
        assert_ne!(a, draw(1, 8), "another seed, other noise");
        let plain: Vec<f32> = scores.into_data().convert::<f32>().try_to_vec().unwrap();
        assert_ne!(a, plain);
    }
}
