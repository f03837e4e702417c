//! Sanity baselines (design §10): constant velocity, and its sampled variant.
//!
//! - `cvm`: the last observed displacement repeated over T' steps; one mode.
//! - `cvm-s`: K modes, each the constant-velocity future with its heading rotated by an angle
//!   drawn from N(0, 25°), equal probabilities. Seeded, so a table is reproducible.

use anyhow::Result;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use sgm_data::Window;

use crate::forecast::{Forecaster, WindowForecast};

/// The standard deviation of CVM-S's heading noise, degrees.
pub const CVM_S_HEADING_STD_DEG: f32 = 25.0;

/// The seed of CVM-S when none is given (`sgm-eval --seed`'s default), so that every table of
/// the same windows prints the same CVM-S row.
pub const CVM_S_SEED: u64 = 0;

/// Constant-velocity forecaster.
#[derive(Debug)]
pub struct ConstantVelocity {
    samples: usize,
    heading_std: f32,
    rng: StdRng,
}

impl ConstantVelocity {
    /// `cvm`: one deterministic mode.
    pub fn new() -> Self {
        Self {
            samples: 1,
            heading_std: 0.0,
            rng: StdRng::seed_from_u64(0),
        }
    }

    /// `cvm-s` as every table prints it: `k` modes with headings rotated by
    /// N(0, [`CVM_S_HEADING_STD_DEG`]).
    pub fn cvm_s(k: usize, seed: u64) -> Self {
        Self::sampled(k, CVM_S_HEADING_STD_DEG, seed)
    }

    /// `k` modes with headings rotated by N(0, `heading_std_deg`).
    pub fn sampled(k: usize, heading_std_deg: f32, seed: u64) -> Self {
        Self {
            samples: k.max(1),
            heading_std: heading_std_deg.to_radians(),
            rng: StdRng::seed_from_u64(seed),
        }
    }

    fn normal(&mut self) -> f32 {
        // Box–Muller.
        let u1: f32 = self.rng.random_range(f32::EPSILON..1.0);
        let u2: f32 = self.rng.random_range(0.0..1.0);
        (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
    }
}

impl Default for ConstantVelocity {
    fn default() -> Self {
        Self::new()
    }
}

/// The constant-velocity future of one track (T_obs observed points), rotated by `angle`.
pub fn constant_velocity(observed: &[[f32; 2]], t_pred: usize, angle: f32) -> Vec<[f32; 2]> {
    let last = observed[observed.len() - 1];
    let d = if observed.len() >= 2 {
        let prev = observed[observed.len() - 2];
        [last[0] - prev[0], last[1] - prev[1]]
    } else {
        [0.0, 0.0]
    };
    let (s, c) = angle.sin_cos();
    let d = [c * d[0] - s * d[1], s * d[0] + c * d[1]];
    (1..=t_pred)
        .map(|t| [last[0] + t as f32 * d[0], last[1] + t as f32 * d[1]])
        .collect()
}

impl Forecaster for ConstantVelocity {
    fn name(&self) -> String {
        if self.samples == 1 && self.heading_std == 0.0 {
            "CVM".into()
        } else {
            format!("CVM-S (K={})", self.samples)
        }
    }

    fn forecast(&mut self, windows: &[Window]) -> Result<Vec<WindowForecast>> {
        let mut out = Vec::with_capacity(windows.len());
        for w in windows {
            let mut modes = Vec::with_capacity(w.num_agents());
            for i in 0..w.num_agents() {
                let observed = &w.track(i)[..w.t_obs];
                let agent: Vec<_> = (0..self.samples)
                    .map(|_| {
                        let angle = if self.heading_std > 0.0 {
                            self.normal() * self.heading_std
                        } else {
                            0.0
                        };
                        constant_velocity(observed, w.t_pred, angle)
                    })
                    .collect();
                modes.push(agent);
            }
            let probs = vec![vec![1.0 / self.samples as f32; self.samples]; w.num_agents()];
            out.push(WindowForecast {
                modes,
                probs,
                assignments: None,
            });
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn repeats_the_last_displacement() {
        let f = constant_velocity(&[[0.0, 0.0], [1.0, 0.5]], 3, 0.0);
        assert_eq!(f, vec![[2.0, 1.0], [3.0, 1.5], [4.0, 2.0]]);
        // A quarter turn maps (1, 0) steps to (0, 1).
        let f = constant_velocity(&[[0.0, 0.0], [1.0, 0.0]], 1, std::f32::consts::FRAC_PI_2);
        assert!((f[0][0] - 1.0).abs() < 1e-6 && (f[0][1] - 1.0).abs() < 1e-6);
    }

    #[test]
    fn sampled_headings_have_the_stated_spread_and_are_seeded() {
        let mut a = ConstantVelocity::sampled(20, 25.0, 7);
        let draws: Vec<f32> = (0..20_000).map(|_| a.normal() * 25.0).collect();
        let mean = draws.iter().sum::<f32>() / draws.len() as f32;
        let std =
            (draws.iter().map(|d| (d - mean).powi(2)).sum::<f32>() / draws.len() as f32).sqrt();
        assert!(mean.abs() < 0.5 && (std - 25.0).abs() < 0.5, "{mean} {std}");
        let mut b = ConstantVelocity::sampled(20, 25.0, 7);
        let mut c = ConstantVelocity::sampled(20, 25.0, 7);
        assert_eq!(b.normal(), c.normal());
    }
}
