//! Training-scene augmentation: random rotation (design §9) and random speed (ours, off by
//! default), for training scenes only.
//!
//! A scene is rotated as a whole about the origin, p ↦ R(φ)·p, which keeps every pairwise
//! distance and relative heading, so the interaction graph is unchanged and the model (which
//! re-centres on its ego) sees the same scene in another orientation.
//!
//! A scene's speed is scaled by stretching it about its centroid c at the last observed step,
//! p ↦ c + s·(p − c), with the time step unchanged: every velocity is multiplied by s, and so is
//! every distance. It is for a test scene whose walkers move unlike the training scenes' (eth's
//! test split moves about three times as fast as its training split). s is drawn log-uniformly
//! in [min, max], so s and 1/s are equally likely where the range allows.
//!
//! The angle and the factor of window `i` in epoch `e` are pure functions of (seed, e, i), not
//! of an RNG's position in a stream: an interrupted run that resumes at epoch e draws the same
//! ones as one that never stopped, whatever the batch order or worker count.

use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::window::Window;

/// The generator of window `index` in `epoch`; `salt` separates one augmentation's draws from
/// another's.
fn window_rng(seed: u64, salt: u64, epoch: u64, index: u64) -> StdRng {
    let key = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ epoch.wrapping_add(1).wrapping_mul(0xBF58_476D_1CE4_E5B9)
        ^ index.wrapping_add(1).wrapping_mul(0x94D0_49BB_1331_11EB)
        ^ salt;
    StdRng::seed_from_u64(key)
}

/// Rotates a window's positions by `angle` radians about the origin.
pub fn rotate_window(window: &Window, angle: f32) -> Window {
    let (s, c) = angle.sin_cos();
    let mut out = window.clone();
    for p in &mut out.positions {
        *p = [c * p[0] - s * p[1], s * p[0] + c * p[1]];
    }
    out
}

/// Seeded uniform random rotation in [0, 2π) (or ± `max_angle`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RandomRotation {
    /// Base seed.
    pub seed: u64,
    /// Largest rotation in radians, each side of zero. Default π: any orientation.
    pub max_angle: f32,
}

impl RandomRotation {
    /// Full-circle rotation with the given seed.
    pub fn new(seed: u64) -> Self {
        Self {
            seed,
            max_angle: std::f32::consts::PI,
        }
    }

    /// The angle for window `index` in `epoch`, in [-max_angle, max_angle).
    pub fn angle(&self, epoch: u64, index: u64) -> f32 {
        let mut rng = window_rng(self.seed, 0, epoch, index);
        rng.random_range(-1.0f32..1.0) * self.max_angle
    }

    /// The rotated copy of window `index` for `epoch`.
    pub fn apply(&self, window: &Window, epoch: u64, index: u64) -> Window {
        rotate_window(window, self.angle(epoch, index))
    }
}

/// Stretches a window about its agents' centroid at the last observed step by `factor`: every
/// velocity and every distance is multiplied by it.
pub fn scale_window(window: &Window, factor: f32) -> Window {
    let n = window.num_agents();
    let t_last = window.t_obs - 1;
    let mut c = [0.0f32; 2];
    for i in 0..n {
        let p = window.pos(i, t_last);
        c = [c[0] + p[0] / n as f32, c[1] + p[1] / n as f32];
    }
    let mut out = window.clone();
    for p in &mut out.positions {
        *p = [c[0] + factor * (p[0] - c[0]), c[1] + factor * (p[1] - c[1])];
    }
    out
}

/// Seeded random speed factor, log-uniform in [`min`, `max`].
///
/// [`min`]: RandomSpeed::min
/// [`max`]: RandomSpeed::max
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RandomSpeed {
    /// Base seed.
    pub seed: u64,
    /// Smallest factor (> 0).
    pub min: f32,
    /// Largest factor (≥ `min`).
    pub max: f32,
}

impl RandomSpeed {
    /// Whether every factor is 1 (the augmentation is off).
    pub fn is_identity(&self) -> bool {
        self.min == 1.0 && self.max == 1.0
    }

    /// The factor for window `index` in `epoch`, in [min, max].
    pub fn factor(&self, epoch: u64, index: u64) -> f32 {
        if self.min == self.max {
            return self.min;
        }
        let mut rng = window_rng(self.seed, 0x5EED_5CA1_E000_0001, epoch, index);
        let (lo, hi) = (self.min.ln(), self.max.ln());
        (lo + rng.random_range(0.0f32..1.0) * (hi - lo)).exp()
    }

    /// The stretched copy of window `index` for `epoch`.
    pub fn apply(&self, window: &Window, epoch: u64, index: u64) -> Window {
        scale_window(window, self.factor(epoch, index))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::window::tests::straight_window;

    fn dist(a: [f32; 2], b: [f32; 2]) -> f32 {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
    }

    #[test]
    fn rotation_keeps_pairwise_distances() {
        let w = straight_window(4, 3, 2);
        let rot = RandomRotation::new(7);
        for index in 0..5 {
            let r = rot.apply(&w, 3, index);
            assert_ne!(r.positions, w.positions, "a non-trivial rotation");
            for t in 0..w.seq_len() {
                for i in 0..4 {
                    assert!(
                        (dist(r.pos(i, t), [0.0, 0.0]) - dist(w.pos(i, t), [0.0, 0.0])).abs()
                            < 1e-4
                    );
                    for j in 0..4 {
                        let (d0, d1) = (
                            dist(w.pos(i, t), w.pos(j, t)),
                            dist(r.pos(i, t), r.pos(j, t)),
                        );
                        assert!((d0 - d1).abs() < 1e-4, "{d0} vs {d1}");
                    }
                }
            }
        }
    }

    #[test]
    fn quarter_turn_is_exact_and_angles_are_reproducible() {
        let w = straight_window(1, 2, 1);
        let r = rotate_window(&w, std::f32::consts::FRAC_PI_2);
        let p = w.pos(0, 2);
        let q = r.pos(0, 2);
        assert!((q[0] + p[1]).abs() < 1e-6 && (q[1] - p[0]).abs() < 1e-6);

        let a = RandomRotation::new(1);
        assert_eq!(a.angle(2, 9), RandomRotation::new(1).angle(2, 9));
        assert_ne!(a.angle(2, 9), a.angle(3, 9));
        assert_ne!(a.angle(2, 9), a.angle(2, 10));
        assert_ne!(a.angle(2, 9), RandomRotation::new(2).angle(2, 9));
        let angles: Vec<f32> = (0..2000).map(|i| a.angle(0, i)).collect();
        assert!(angles.iter().all(|x| x.abs() <= std::f32::consts::PI));
        let mean = angles.iter().sum::<f32>() / angles.len() as f32;
        assert!(mean.abs() < 0.15, "roughly centred: {mean}");
    }

    #[test]
    fn speed_scaling_multiplies_every_velocity_and_keeps_the_centroid() {
        let w = straight_window(3, 3, 2);
        let s = scale_window(&w, 2.5);
        let centroid = |w: &Window| {
            let ps: Vec<[f32; 2]> = (0..3).map(|i| w.pos(i, 2)).collect();
            [
                ps.iter().map(|p| p[0]).sum::<f32>() / 3.0,
                ps.iter().map(|p| p[1]).sum::<f32>() / 3.0,
            ]
        };
        let (c0, c1) = (centroid(&w), centroid(&s));
        assert!((c0[0] - c1[0]).abs() < 1e-5 && (c0[1] - c1[1]).abs() < 1e-5);
        for i in 0..3 {
            for t in 1..w.seq_len() {
                let v0 = dist(w.pos(i, t), w.pos(i, t - 1));
                let v1 = dist(s.pos(i, t), s.pos(i, t - 1));
                assert!((v1 - 2.5 * v0).abs() < 1e-4, "{v1} vs 2.5 × {v0}");
            }
            assert!(
                (dist(s.pos(i, 4), s.pos(0, 4)) - 2.5 * dist(w.pos(i, 4), w.pos(0, 4))).abs()
                    < 1e-4
            );
        }
        assert_eq!(scale_window(&w, 1.0).positions, w.positions);
    }

    #[test]
    fn speed_factors_are_log_uniform_in_range_and_reproducible() {
        let a = RandomSpeed {
            seed: 3,
            min: 0.5,
            max: 2.0,
        };
        assert!(!a.is_identity());
        assert_eq!(a.factor(1, 7), a.factor(1, 7));
        assert_ne!(a.factor(1, 7), a.factor(2, 7));
        assert_ne!(a.factor(1, 7), a.factor(1, 8));
        // Not the rotation's draw of the same window.
        let r = RandomRotation::new(3);
        assert_ne!(
            (a.factor(0, 0).ln() / 2f32.ln() + 1.0) / 2.0,
            (r.angle(0, 0) / std::f32::consts::PI + 1.0) / 2.0
        );
        let f: Vec<f32> = (0..4000).map(|i| a.factor(0, i)).collect();
        assert!(f.iter().all(|&x| (0.5..=2.0).contains(&x)));
        // log-uniform on [1/2, 2]: half the draws below 1, a quarter below 1/√2.
        let below = |x: f32| f.iter().filter(|&&v| v < x).count() as f32 / f.len() as f32;
        assert!((below(1.0) - 0.5).abs() < 0.03, "{}", below(1.0));
        assert!((below(0.5f32.sqrt()) - 0.25).abs() < 0.03);
        let off = RandomSpeed {
            seed: 3,
            min: 1.0,
            max: 1.0,
        };
        assert!(off.is_identity());
        assert_eq!(off.factor(5, 5), 1.0);
    }
}
