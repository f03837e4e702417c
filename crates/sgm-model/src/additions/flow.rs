//! How much information flows between agents: a diagnostic, not part of the paper.
//!
//! ```text
//! for every agent j of a scene: x_j ← x_j + δ·e (its whole observed track moved by δ along e,
//!                                                the world's x and then y axis)
//!   forecast flow  F_ij = mean_t |Ê_i(t; moved) − Ê_i(t)| / δ     Ê_i = Σ_k π_ik Ŷ_ik
//!   feature flow   G_ij = |x_i^dec(moved) − x_i^dec| / δ           the decoder's MLP_enc input
//! pairs (i, j), i a real agent, i ≠ j, by what j is to i:
//!   neighbour  an edge of i's last-step graph row (w_ij > 0)
//!   other      a real agent without that edge
//!   ego        the agent the frame is centred on (moving it moves the frame)
//!   padded     a padded agent (mask 0), appended near agent 0 so it would be a neighbour
//! decoder share: for each MLP_enc input block b (global, community, social, motion),
//!   V_b = Σ_o Var_i[(x_b W_b)_o] over real agents, share_b = V_b / Σ V
//! ```
//!
//! F and G of a padded agent must be exactly zero; F of a neighbour is zero at initialisation
//! (the decoder's last layers start at zero, so every mode is CV + anchor) and grows with
//! training wherever a module carries neighbours' motion to the forecast. The shares say how
//! much of what the decoder reads varies with the social path rather than the own-motion skip.
//!
//! Dimension legend: N agents, T observed steps, T' predicted steps, K modes, d model.

use burn::prelude::*;

use crate::model::{Sgm, SgmInput};

/// What agent j is to agent i.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PairKind {
    /// j is in i's last-step graph row.
    Neighbour,
    /// j is real, not the ego, and not in i's row.
    Other,
    /// j is the ego.
    Ego,
    /// j is padding.
    Padded,
}

impl PairKind {
    /// All kinds, in table order.
    pub const ALL: [PairKind; 4] = [Self::Neighbour, Self::Other, Self::Ego, Self::Padded];

    /// Row label.
    pub fn label(self) -> &'static str {
        match self {
            Self::Neighbour => "neighbour",
            Self::Other => "other agent",
            Self::Ego => "ego",
            Self::Padded => "padded",
        }
    }

    fn index(self) -> usize {
        self as usize
    }
}

/// Sums of the flows over scenes; [`FlowSums::add_scene`] adds one.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FlowSums {
    /// Pairs per kind.
    pub pairs: [usize; 4],
    /// Σ F per kind.
    pub forecast: [f64; 4],
    /// Max F per kind.
    pub forecast_max: [f64; 4],
    /// Σ G per kind.
    pub features: [f64; 4],
    /// Σ V_b per decoder input block, by name.
    pub variance: Vec<(&'static str, f64)>,
    /// Scenes added.
    pub scenes: usize,
}

impl FlowSums {
    /// Mean forecast flow of a kind (m per m), `None` without pairs.
    pub fn mean_forecast(&self, kind: PairKind) -> Option<f64> {
        let i = kind.index();
        (self.pairs[i] > 0).then(|| self.forecast[i] / self.pairs[i] as f64)
    }

    /// Mean feature flow of a kind (per m), `None` without pairs.
    pub fn mean_features(&self, kind: PairKind) -> Option<f64> {
        let i = kind.index();
        (self.pairs[i] > 0).then(|| self.features[i] / self.pairs[i] as f64)
    }

    /// Each decoder input block's share of the summed variance.
    pub fn shares(&self) -> Vec<(&'static str, f64)> {
        let total: f64 = self.variance.iter().map(|(_, v)| v).sum();
        self.variance
            .iter()
            .map(|&(name, v)| (name, if total > 0.0 { v / total } else { 0.0 }))
            .collect()
    }

    /// Adds the flows of one scene (`input` with B = 1), with `padding` padded agents appended
    /// next to agent 0, its track moved by `delta` (model units) along each world axis.
    pub fn add_scene(&mut self, model: &Sgm, input: &SgmInput, padding: usize, delta: f32) {
        let input = padded(input, padding);
        let [b, n, t, _] = input.positions.dims();
        assert_eq!(b, 1, "one scene at a time");
        let device = input.positions.device();
        let (base, trace) = model.forward_traced(input.clone());
        let real: Vec<bool> = input
            .mask
            .clone()
            .into_data()
            .try_to_vec::<bool>()
            .expect("bool mask");
        let weights = host(trace.last_weights.clone());
        let ego = base
            .ego
            .clone()
            .into_data()
            .convert::<i64>()
            .try_to_vec::<i64>()
            .expect("ego index")[0] as usize;
        let base_expected = host(expected(&base));
        let base_features = host(decoder_input(&trace.decoder_inputs));
        let d_in = base_features.len() / n;
        let tp = base_expected.len() / (n * 2);

        // Decoder input variance per block, over the real agents.
        let first = model.decoder.encoder.linears[0].weight.val(); // MLP_enc's first, [d_in, d]
        let mut row = 0;
        for (name, x) in &trace.decoder_inputs {
            let [_, _, d_b] = x.dims();
            let w_b = first.clone().narrow(0, row, d_b);
            row += d_b;
            let u = host(x.clone().reshape([n, d_b]).matmul(w_b)); // [n, d]
            let d = u.len() / n;
            let rows: Vec<&[f32]> = (0..n)
                .filter(|&i| real[i])
                .map(|i| &u[i * d..(i + 1) * d])
                .collect();
            let v = if rows.len() < 2 {
                0.0
            } else {
                (0..d)
                    .map(|o| {
                        let m = rows.iter().map(|r| r[o] as f64).sum::<f64>() / rows.len() as f64;
                        rows.iter().map(|r| (r[o] as f64 - m).powi(2)).sum::<f64>()
                            / rows.len() as f64
                    })
                    .sum()
            };
            match self.variance.iter_mut().find(|(n, _)| n == name) {
                Some(slot) => slot.1 += v,
                None => self.variance.push((name, v)),
            }
        }

        for axis in 0..2 {
            // Copy j moves agent j: positions [N, N, T, 2].
            let mut shift = vec![0.0f32; n * n * t * 2];
            for j in 0..n {
                for s in 0..t {
                    shift[((j * n + j) * t + s) * 2 + axis] = delta;
                }
            }
            let shift = Tensor::<4>::from_data(TensorData::new(shift, [n, n, t, 2]), &device);
            let moved = SgmInput {
                positions: input.positions.clone().expand([n, n, t, 2]) + shift,
                mask: input.mask.clone().expand([n, n]),
                ego: input.ego.clone().map(|e| e.expand([n])),
                dt: input.dt.clone().map(|d| d.expand([n])),
                noise_seed: input.noise_seed,
            };
            let (out, moved_trace) = model.forward_traced(moved);
            let e = host(expected(&out)); // [n(j), n(i), T', 2]
            let f = host(decoder_input(&moved_trace.decoder_inputs)); // [n(j), n(i), d_in]
            for j in 0..n {
                for i in (0..n).filter(|&i| real[i] && i != j) {
                    let kind = if !real[j] {
                        PairKind::Padded
                    } else if j == ego {
                        PairKind::Ego
                    } else if weights[i * n + j] > 0.0 {
                        PairKind::Neighbour
                    } else {
                        PairKind::Other
                    };
                    let mut flow = 0.0f64;
                    for s in 0..tp {
                        let at = (i * tp + s) * 2;
                        let moved_at = ((j * n + i) * tp + s) * 2;
                        let dx = (e[moved_at] - base_expected[at]) as f64;
                        let dy = (e[moved_at + 1] - base_expected[at + 1]) as f64;
                        flow += (dx * dx + dy * dy).sqrt();
                    }
                    let flow = flow / tp as f64 / delta as f64;
                    let feat = (0..d_in)
                        .map(|c| {
                            let v =
                                (f[(j * n + i) * d_in + c] - base_features[i * d_in + c]) as f64;
                            v * v
                        })
                        .sum::<f64>()
                        .sqrt()
                        / delta as f64;
                    let k = kind.index();
                    // Each axis counts as one pair: the means average the two directions.
                    self.pairs[k] += 1;
                    self.forecast[k] += flow;
                    self.forecast_max[k] = self.forecast_max[k].max(flow);
                    self.features[k] += feat;
                }
            }
        }
        self.scenes += 1;
    }
}

fn host<const D: usize>(x: Tensor<D>) -> Vec<f32> {
    x.into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .expect("f32 tensor")
}

/// Σ_k π_k Ŷ_k `[B, N, T', 2]`.
fn expected(out: &crate::model::SgmOutput) -> Tensor<4> {
    let [b, n, k, tp, _] = out.trajectories.dims();
    let p = out.probabilities().reshape([b, n, k, 1, 1]);
    (out.trajectories.clone() * p)
        .sum_dim(2)
        .reshape([b, n, tp, 2])
}

/// The decoder's MLP_enc input `[B, N, d_in]`.
fn decoder_input(blocks: &[(&'static str, Tensor<3>)]) -> Tensor<3> {
    Tensor::cat(blocks.iter().map(|(_, x)| x.clone()).collect(), 2)
}

/// `input` with `padding` padded agents appended, their tracks agent 0's moved by 0.5 m per
/// padded agent (close enough to be a neighbour, were they real).
fn padded(input: &SgmInput, padding: usize) -> SgmInput {
    if padding == 0 {
        return input.clone();
    }
    let [b, _, _, _] = input.positions.dims();
    let device = input.positions.device();
    let first = input.positions.clone().narrow(1, 0, 1);
    let pads: Vec<Tensor<4>> = (1..=padding)
        .map(|p| first.clone() + 0.5 * p as f64)
        .collect();
    let mut positions = vec![input.positions.clone()];
    positions.extend(pads);
    let pad_mask = Tensor::<2, Bool>::full([b, padding], false, &device);
    SgmInput {
        positions: Tensor::cat(positions, 1),
        mask: Tensor::cat(vec![input.mask.clone(), pad_mask], 1),
        ..input.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mamba::scan::tests::device;
    use crate::model::tests::{all_real, tiny, trained, walkers};

    #[test]
    fn padding_carries_nothing_and_neighbours_reach_the_decoder() {
        let ad = device().autodiff();
        ad.seed(95);
        // Ten steps move the decoder's zero-initialised last layers far enough for a margin
        // over the bound below whatever the shared generator draws (three left it at 0.9e-4 in
        // one CI run).
        let model = trained(
            tiny().edited(|c| c.prioritizer.perm_noise = 0.0).init(&ad),
            10,
            &ad,
        )
        .valid();
        let device = device();
        let input = SgmInput::new(walkers(1, 5, 4, 11, &device), all_real(1, 5, &device));
        let mut sums = FlowSums::default();
        sums.add_scene(&model, &input, 2, 0.05);
        assert_eq!(sums.scenes, 1);
        // 5 real agents × 2 padded × 2 axes.
        assert_eq!(sums.pairs[PairKind::Padded.index()], 20);
        assert_eq!(sums.mean_forecast(PairKind::Padded), Some(0.0));
        assert_eq!(sums.mean_features(PairKind::Padded), Some(0.0));
        let nb = sums.pairs[PairKind::Neighbour.index()];
        assert!(nb > 0, "{sums:?}");
        // Padding moves nothing at all (exactly 0 above); a neighbour moves the forecast by a
        // margin far above f32 noise. How far depends on the ten steps' draws, which the
        // shared generator makes vary with the tests running beside this one (2.6e-5 per
        // pair has been seen), so the bound is that margin, not a size.
        assert!(
            sums.mean_forecast(PairKind::Neighbour).unwrap() > 1e-6,
            "{sums:?}"
        );
        assert!(
            sums.mean_features(PairKind::Neighbour).unwrap() > 1e-3,
            "{sums:?}"
        );
        let shares = sums.shares();
        let names: Vec<&str> = shares.iter().map(|(n, _)| *n).collect();
        assert_eq!(names, ["global", "community", "social", "motion"]);
        assert!((shares.iter().map(|(_, s)| s).sum::<f64>() - 1.0).abs() < 1e-9);
        assert!(shares[2].1 > 0.0);
    }

    #[test]
    fn without_cross_agent_modules_neighbours_do_not_reach_the_forecast() {
        // `minimal` has no path between agents but the ego frame: a neighbour's track moving
        // changes no other agent's decoder input.
        let ad = device().autodiff();
        ad.seed(96);
        let model = trained(tiny().minimal().init(&ad), 2, &ad).valid();
        let device = device();
        let input = SgmInput::new(walkers(1, 5, 4, 12, &device), all_real(1, 5, &device));
        let mut sums = FlowSums::default();
        sums.add_scene(&model, &input, 1, 0.05);
        assert!(sums.pairs[PairKind::Neighbour.index()] > 0);
        assert!(
            sums.mean_features(PairKind::Neighbour).unwrap() < 1e-5,
            "{sums:?}"
        );
        assert!(
            sums.mean_forecast(PairKind::Neighbour).unwrap() < 1e-5,
            "{sums:?}"
        );
        assert!(
            sums.mean_features(PairKind::Ego).unwrap() > 1e-3,
            "{sums:?}"
        );
    }
}
