//! Learning-rate schedule per optimiser step (design §9): linear warmup over the first
//! `warmup` steps, then cosine from `lr` to `min_lr` at the last step, clamped there.
//!
//! ```text
//! lr(s) = lr · (s + 1) / W                                      s < W
//! lr(s) = min + (lr − min) · ½ (1 + cos(π · min(1, (s − W) / (S − W − 1))))   otherwise
//! ```
//!
//! A pure function of the step, so a resumed run needs only the step count. (Burn's cosine
//! scheduler rises again after its period; this one stays at `min_lr`.)

/// Warmup + cosine schedule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WarmupCosine {
    /// Peak learning rate.
    pub lr: f64,
    /// Floor reached at the last step.
    pub min_lr: f64,
    /// Warmup steps W.
    pub warmup: usize,
    /// Total steps S.
    pub total: usize,
}

impl WarmupCosine {
    /// The learning rate of step `s` (0-based).
    pub fn at(&self, s: usize) -> f64 {
        if s < self.warmup {
            return self.lr * (s + 1) as f64 / self.warmup as f64;
        }
        let span = self.total.saturating_sub(self.warmup + 1).max(1) as f64;
        let progress = ((s - self.warmup) as f64 / span).min(1.0);
        self.min_lr
            + (self.lr - self.min_lr) * 0.5 * (1.0 + (std::f64::consts::PI * progress).cos())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warms_up_linearly_then_decays_to_the_floor_and_stays() {
        let s = WarmupCosine {
            lr: 1e-3,
            min_lr: 1e-5,
            warmup: 10,
            total: 110,
        };
        assert!((s.at(0) - 1e-4).abs() < 1e-12);
        assert!((s.at(9) - 1e-3).abs() < 1e-12);
        assert!((s.at(10) - 1e-3).abs() < 1e-12);
        let mid = s.at(10 + 99 / 2);
        assert!(mid < 6e-4 && mid > 4e-4, "{mid}");
        assert!((s.at(109) - 1e-5).abs() < 1e-12);
        // Past the end it stays at the floor (Burn's cosine would climb back).
        assert!((s.at(500) - 1e-5).abs() < 1e-12);
        let mut prev = f64::INFINITY;
        for step in 10..110 {
            assert!(s.at(step) <= prev);
            prev = s.at(step);
        }
    }
}
