//! Random rotation augmentation (DECISIONS 9), for training scenes only.
//!
//! A scene is rotated as a whole about the origin, p ↦ R(φ)·p, which keeps every pairwise
//! distance and relative heading, so the interaction graph is unchanged and the model (which
//! re-centres on its ego) sees the same scene in another orientation.
//!
//! The angle of window `i` in epoch `e` is a pure function of (seed, e, i), not of an RNG's
//! position in a stream: an interrupted run that resumes at epoch e draws the same angles as one
//! that never stopped, whatever the batch order or worker count.

use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::window::Window;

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
        let key = self.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ epoch.wrapping_add(1).wrapping_mul(0xBF58_476D_1CE4_E5B9)
            ^ index.wrapping_add(1).wrapping_mul(0x94D0_49BB_1331_11EB);
        let mut rng = StdRng::seed_from_u64(key);
        rng.random_range(-1.0f32..1.0) * self.max_angle
    }

    /// The rotated copy of window `index` for `epoch`.
    pub fn apply(&self, window: &Window, epoch: u64, index: u64) -> Window {
        rotate_window(window, self.angle(epoch, index))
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
}
