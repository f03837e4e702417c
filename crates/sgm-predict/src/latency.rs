//! Per-frame latencies in bounded memory: counts in log-spaced buckets 1 % wide, from 1 µs to
//! 1,000 s, so that a stream that runs for days keeps the same 17 kB and still reports its
//! percentiles to within half a per cent (the minimum and maximum exactly).
//!
//! ```text
//! bucket(ms) = ⌊ln(ms / 10⁻³) / ln 1.01⌋, clamped to [0, 2083]
//! value(b)   = 10⁻³ · 1.01^(b + ½)        (within [min, max] of what was recorded)
//! ```

/// The smallest latency told apart, ms.
const LOWEST: f64 = 1e-3;
/// Each bucket's upper edge over its lower one.
const RATIO: f64 = 1.01;
/// Buckets: 10⁻³ · 1.01^2084 ≈ 10⁶ ms.
const BUCKETS: usize = 2084;

/// A histogram of latencies (ms) with nearest-rank percentiles.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LatencyLog {
    /// Counts per bucket; allocated at the first record, never grown after.
    counts: Vec<u64>,
    /// Latencies recorded.
    count: u64,
    /// The smallest and largest recorded.
    min: f64,
    max: f64,
}

fn bucket(ms: f64) -> usize {
    if ms <= LOWEST {
        0
    } else {
        (((ms / LOWEST).ln() / RATIO.ln()) as usize).min(BUCKETS - 1)
    }
}

fn value(b: usize) -> f64 {
    LOWEST * RATIO.powf(b as f64 + 0.5)
}

impl LatencyLog {
    /// Records one latency, ms (a negative one as 0; a NaN is not recorded).
    pub fn record(&mut self, ms: f64) {
        if ms.is_nan() {
            return;
        }
        if self.counts.is_empty() {
            self.counts = vec![0; BUCKETS];
            self.min = f64::INFINITY;
        }
        let ms = ms.max(0.0);
        self.counts[bucket(ms)] += 1;
        self.count += 1;
        self.min = self.min.min(ms);
        self.max = self.max.max(ms);
    }

    /// Latencies recorded.
    pub fn len(&self) -> u64 {
        self.count
    }

    /// Whether none was recorded.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Nearest-rank percentile `q` (0-100), to within 0.5 % (the minimum and the maximum
    /// exactly); `None` when nothing was recorded.
    pub fn percentile(&self, q: f64) -> Option<f64> {
        if self.count == 0 {
            return None;
        }
        let rank = ((q / 100.0) * self.count as f64).ceil().max(1.0) as u64;
        if rank >= self.count {
            return Some(self.max);
        }
        if rank == 1 {
            return Some(self.min);
        }
        let mut seen = 0;
        for (b, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return Some(value(b).clamp(self.min, self.max));
            }
        }
        Some(self.max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The nearest-rank percentile of sorted `v`.
    fn exact(v: &[f64], q: f64) -> f64 {
        let rank = ((q / 100.0) * v.len() as f64).ceil().max(1.0) as usize;
        v[rank.min(v.len()) - 1]
    }

    #[test]
    fn percentiles_are_within_half_a_per_cent_of_the_exact_ones() {
        // Seeded log-normal-ish latencies from 0.5 to 200 ms.
        let mut state = 0x2545_F491_4F6C_DD1Du64;
        let mut values: Vec<f64> = (0..20_000)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                let u = (state >> 11) as f64 / (1u64 << 53) as f64;
                0.5 * (400f64).powf(u * u)
            })
            .collect();
        let mut log = LatencyLog::default();
        assert_eq!(log.percentile(50.0), None);
        for &v in &values {
            log.record(v);
        }
        values.sort_by(f64::total_cmp);
        assert_eq!(log.len(), 20_000);
        for q in [0.0, 1.0, 10.0, 50.0, 90.0, 99.0, 99.9] {
            let (got, want) = (log.percentile(q).unwrap(), exact(&values, q));
            assert!(
                (got / want - 1.0).abs() <= 0.005,
                "p{q}: {got} against {want}"
            );
        }
        assert_eq!(log.percentile(100.0), Some(*values.last().unwrap()));
    }

    #[test]
    fn its_memory_does_not_grow_with_the_frames() {
        let mut log = LatencyLog::default();
        for k in 0..1_000_000u64 {
            log.record((k % 97) as f64 * 0.37 + 1e-6 * k as f64);
        }
        assert_eq!(log.counts.len(), BUCKETS);
        assert_eq!(log.counts.capacity(), BUCKETS, "allocated once");
        assert_eq!(log.len(), 1_000_000);
        // Out of range: clamped into the end buckets, the extremes kept exactly.
        log.record(-3.0);
        log.record(5e7);
        log.record(f64::NAN);
        assert_eq!(log.len(), 1_000_002);
        assert_eq!(log.percentile(0.0), Some(0.0));
        assert_eq!(log.percentile(100.0), Some(5e7));
    }
}
