//! A compact log-linear histogram of delays (about 1.6 % resolution, nanoseconds to centuries,
//! 15 KB), for per-direction delay percentiles and the gateway's release error.

use serde::{Serialize, Serializer};

/// Values below this many nanoseconds get a bucket each.
const EXACT_NS: u64 = 64;
/// Mantissa bits per power of two above `EXACT_NS`.
const SUB_BITS: u32 = 5;
const SUB_BUCKETS: usize = 1 << SUB_BITS;
/// log2(EXACT_NS): the first octave that is split into sub-buckets.
const FIRST_OCTAVE: u32 = 6;
const BUCKETS: usize = EXACT_NS as usize + (64 - FIRST_OCTAVE as usize) * SUB_BUCKETS;

fn bucket_of(value_ns: u64) -> usize {
    if value_ns < EXACT_NS {
        return value_ns as usize;
    }
    let octave = 63 - value_ns.leading_zeros();
    let mantissa = ((value_ns >> (octave - SUB_BITS)) as usize) & (SUB_BUCKETS - 1);
    EXACT_NS as usize + (octave - FIRST_OCTAVE) as usize * SUB_BUCKETS + mantissa
}

/// The middle of a bucket, in nanoseconds.
fn bucket_mid_ns(bucket: usize) -> f64 {
    if bucket < EXACT_NS as usize {
        return bucket as f64;
    }
    let above = bucket - EXACT_NS as usize;
    let octave = FIRST_OCTAVE + (above / SUB_BUCKETS) as u32;
    let mantissa = (above % SUB_BUCKETS) as u64;
    let width = 1u64 << (octave - SUB_BITS);
    let low = (SUB_BUCKETS as u64 + mantissa) * width;
    low as f64 + width as f64 / 2.0
}

/// Delays recorded in seconds; negative values count as 0 (and in `negative`).
#[derive(Debug, Clone)]
pub struct DelayHistogram {
    counts: Box<[u64]>,
    count: u64,
    negative: u64,
    sum_s: f64,
    max_s: f64,
}

impl Default for DelayHistogram {
    fn default() -> Self {
        Self {
            counts: vec![0; BUCKETS].into_boxed_slice(),
            count: 0,
            negative: 0,
            sum_s: 0.0,
            max_s: 0.0,
        }
    }
}

impl DelayHistogram {
    /// Records one delay, s (negative ones count as 0 and are counted apart; NaN is ignored).
    pub fn record_s(&mut self, value_s: f64) {
        if !value_s.is_finite() {
            return;
        }
        let clipped_s = if value_s < 0.0 {
            self.negative += 1;
            0.0
        } else {
            value_s
        };
        // `as` saturates at u64::MAX for absurdly long delays.
        self.counts[bucket_of((clipped_s * 1e9) as u64)] += 1;
        self.count += 1;
        self.sum_s += clipped_s;
        self.max_s = if self.count == 1 {
            clipped_s
        } else {
            self.max_s.max(clipped_s)
        };
    }

    /// Values recorded.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Adds what `other` recorded, as if every value had been recorded here (a formation's
    /// vehicles report one delay distribution).
    pub fn merge(&mut self, other: &DelayHistogram) {
        if other.count == 0 {
            return;
        }
        for (mine, theirs) in self.counts.iter_mut().zip(other.counts.iter()) {
            *mine += theirs;
        }
        self.max_s = if self.count == 0 {
            other.max_s
        } else {
            self.max_s.max(other.max_s)
        };
        self.count += other.count;
        self.negative += other.negative;
        self.sum_s += other.sum_s;
    }

    /// Values recorded below zero (a release earlier than requested, for the release error).
    pub fn negative_count(&self) -> u64 {
        self.negative
    }

    /// The largest value recorded, s (0 when empty).
    pub fn max_s(&self) -> f64 {
        self.max_s
    }

    /// The mean of the values recorded, s (0 when empty).
    pub fn mean_s(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.sum_s / self.count as f64
        }
    }

    /// The `q`-quantile (0 ≤ q ≤ 1) to the bucket's resolution, never above the maximum; 0 when
    /// empty.
    pub fn quantile_s(&self, q: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        // The smallest value with at least ceil(q·n) values at or below it.
        let rank = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (bucket, &n) in self.counts.iter().enumerate() {
            seen += n;
            if seen >= rank {
                return (bucket_mid_ns(bucket) * 1e-9).min(self.max_s);
            }
        }
        self.max_s
    }

    /// Count, mean, median, 90th and 99th percentiles and maximum.
    pub fn summary(&self) -> DelaySummary {
        DelaySummary {
            count: self.count,
            mean_s: self.mean_s(),
            p50_s: self.quantile_s(0.5),
            p90_s: self.quantile_s(0.9),
            p99_s: self.quantile_s(0.99),
            max_s: self.max_s,
        }
    }
}

/// What a histogram serialises as.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct DelaySummary {
    /// Values recorded.
    pub count: u64,
    /// Mean, s.
    pub mean_s: f64,
    /// Median, s.
    pub p50_s: f64,
    /// 90th percentile, s.
    pub p90_s: f64,
    /// 99th percentile, s.
    pub p99_s: f64,
    /// Maximum, s.
    pub max_s: f64,
}

impl Serialize for DelayHistogram {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        self.summary().serialize(serializer)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_are_monotone_and_cover_u64() {
        let mut previous = 0;
        for shift in 0u32..64 {
            for value in [1u64 << shift, (1u64 << shift) + ((1u64 << shift) >> 1)] {
                let bucket = bucket_of(value);
                assert!(bucket >= previous && bucket < BUCKETS, "value {value}");
                previous = bucket;
            }
        }
        assert_eq!(bucket_of(u64::MAX), BUCKETS - 1);
    }

    #[test]
    fn merged_histograms_equal_one_fed_everything() {
        let (mut a, mut b, mut all) = (
            DelayHistogram::default(),
            DelayHistogram::default(),
            DelayHistogram::default(),
        );
        for i in 0..1000 {
            let v = f64::from(i) * 1e-4 - 0.01;
            if i % 3 == 0 { &mut a } else { &mut b }.record_s(v);
            all.record_s(v);
        }
        let mut empty = DelayHistogram::default();
        empty.merge(&a);
        empty.merge(&b);
        let (m, w) = (empty.summary(), all.summary());
        assert_eq!(
            (m.count, m.p50_s, m.p90_s, m.p99_s, m.max_s),
            (w.count, w.p50_s, w.p90_s, w.p99_s, w.max_s)
        );
        assert!((m.mean_s - w.mean_s).abs() < 1e-12);
        assert_eq!(empty.negative_count(), all.negative_count());
        assert!(all.negative_count() > 0);
    }

    #[test]
    fn bucket_middle_lies_in_its_bucket() {
        for value in [0u64, 63, 64, 65, 1000, 123_456_789, 1 << 40] {
            let mid = bucket_mid_ns(bucket_of(value));
            assert!(
                (mid - value as f64).abs() <= value as f64 / 32.0 + 0.5,
                "{value} -> {mid}"
            );
        }
    }

    #[test]
    fn quantiles_of_a_uniform_ramp() {
        let mut histogram = DelayHistogram::default();
        for k in 1..=10_000 {
            histogram.record_s(k as f64 * 1e-4); // 0.1 ms .. 1 s
        }
        for (q, exact) in [(0.5, 0.5), (0.9, 0.9), (0.99, 0.99)] {
            let got = histogram.quantile_s(q);
            assert!((got - exact).abs() / exact < 0.02, "q{q}: {got}");
        }
        assert_eq!(histogram.max_s(), 1.0);
        assert!((histogram.mean_s() - 0.50005).abs() < 1e-9);
    }

    #[test]
    fn negative_values_count_as_zero() {
        let mut histogram = DelayHistogram::default();
        histogram.record_s(-1e-6);
        histogram.record_s(2e-6);
        assert_eq!(histogram.negative_count(), 1);
        assert_eq!(histogram.quantile_s(0.5), 0.0);
    }
}
