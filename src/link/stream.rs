//! The offline delayed-measurement stream (docs/design.md, "The link"; paper Eq. 4): ȳ(t) =
//! y(s_eff(t)) with s_eff(t_k) = max(s_eff(t_{k−1}), t_k − τ_d(t_k)), the history linearly
//! interpolated and the t = 0 value before it. Memory is bounded by the delay process's maximum.

use std::collections::VecDeque;

use super::delay::DelayProcess;
use crate::estimate::history::TimeCursor;

/// How far `push` may run ahead of `delayed` (the history kept covers it, so memory is bounded
/// by (max delay + this) × push rate even when nobody asks).
pub const PUSH_AHEAD_ALLOWANCE_S: f64 = 1.0;

/// What the ground side sees at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DelayedSample<const N: usize> {
    /// s_eff: the vehicle time the values belong to (negative at the start: pre-history).
    pub sample_time_s: f64,
    /// The values y(s_eff), interpolated in the history.
    pub values: [f64; N],
    /// τ_d at the asking time, as the delay process gave it. The sample's age `t −
    /// sample_time_s` is smaller while s_eff holds after τ_d grew (the newest sample seen is one
    /// that came in faster).
    pub delay_s: f64,
}

/// Truth in, delayed samples out.
pub struct DelayedStream<const N: usize> {
    delay: Box<dyn DelayProcess>,
    /// `(t_s, y)`, strictly increasing in t.
    history: VecDeque<(f64, [f64; N])>,
    /// The first sample's values: what is seen before the history begins.
    initial: Option<[f64; N]>,
    /// The running maximum of t − τ_d(t).
    effective_time_s: f64,
    /// Whether the first sample has been dropped from the history.
    pruned: bool,
    /// Where s_eff was found in the history (it creeps forward, near the front).
    cursor: TimeCursor,
}

impl<const N: usize> DelayedStream<N> {
    /// An empty stream delayed by `delay`.
    pub fn new(delay: Box<dyn DelayProcess>) -> Self {
        Self {
            delay,
            history: VecDeque::new(),
            initial: None,
            effective_time_s: f64::NEG_INFINITY,
            pruned: false,
            cursor: TimeCursor::new(),
        }
    }

    /// The truth y(t_s). Times must increase; an older time is ignored, an equal one replaces.
    pub fn push(&mut self, t_s: f64, values: [f64; N]) {
        if !t_s.is_finite() {
            return;
        }
        match self.history.back_mut() {
            Some((last_t_s, last)) if t_s == *last_t_s => *last = values,
            Some((last_t_s, _)) if t_s < *last_t_s => {}
            _ => self.history.push_back((t_s, values)),
        }
        if self.history.len() == 1 && !self.pruned {
            self.initial = Some(self.history[0].1);
        }
        self.prune(t_s - self.delay.max_delay_s() - PUSH_AHEAD_ALLOWANCE_S);
    }

    /// Drops samples no future s_eff can reach: s_eff never goes below its current value, nor
    /// below (asking time − max delay), and the asking time trails the newest push by at most
    /// [`PUSH_AHEAD_ALLOWANCE_S`].
    fn prune(&mut self, horizon_s: f64) {
        let keep_from_s = horizon_s.max(self.effective_time_s);
        while self.history.len() >= 2 && self.history[1].0 <= keep_from_s {
            self.history.pop_front();
            self.cursor.dropped_front(1);
            self.pruned = true;
        }
    }

    /// What the ground side sees at `t_s`. Before any `push` the values are NaN.
    pub fn delayed(&mut self, t_s: f64) -> DelayedSample<N> {
        let delay_s = self.delay.delay_s(t_s);
        self.effective_time_s = self.effective_time_s.max(t_s - delay_s);
        let Some(&(newest_t_s, newest)) = self.history.back() else {
            return DelayedSample {
                sample_time_s: self.effective_time_s,
                values: [f64::NAN; N],
                delay_s,
            };
        };
        // Nothing newer than the newest truth can be seen.
        let sample_time_s = self.effective_time_s.min(newest_t_s);
        let values = self.interpolate(sample_time_s, newest_t_s, newest);
        self.prune(f64::NEG_INFINITY);
        DelayedSample {
            sample_time_s,
            values,
            delay_s,
        }
    }

    fn interpolate(&mut self, s: f64, newest_t_s: f64, newest: [f64; N]) -> [f64; N] {
        let (oldest_t_s, oldest) = self.history[0];
        if s >= newest_t_s {
            return newest;
        }
        if s < oldest_t_s {
            // Pre-history is the t = 0 value; once the start is pruned, the oldest kept one.
            return if self.pruned {
                oldest
            } else {
                self.initial.unwrap_or(oldest)
            };
        }
        // oldest ≤ s < newest: 0 < upper < len.
        let upper = self.cursor.count_at_or_before(&self.history, s);
        let (t0, y0) = self.history[upper - 1];
        let (t1, y1) = self.history[upper];
        let fraction = (s - t0) / (t1 - t0);
        std::array::from_fn(|i| y0[i] + (y1[i] - y0[i]) * fraction)
    }

    /// Feeds the vehicle's range to a range-dependent delay.
    pub fn observe_range_m(&mut self, range_m: f64) {
        self.delay.observe_range_m(range_m);
    }

    /// Samples held (bounded by max delay over the push interval, plus one).
    pub fn history_len(&self) -> usize {
        self.history.len()
    }
}

#[cfg(test)]
mod tests {
    use std::io::{BufRead, BufReader};

    use super::*;
    use crate::link::LinkProfile;
    use crate::link::delay::{ConstantDelay, KnotDelay, KnotShape};

    #[test]
    fn zero_delay_passes_the_truth() {
        let mut stream = DelayedStream::<2>::new(Box::new(ConstantDelay { delay_s: 0.0 }));
        for k in 0..100 {
            let t_s = f64::from(k) * 1e-3;
            stream.push(t_s, [t_s.sin(), 3.0 * t_s]);
            let sample = stream.delayed(t_s);
            assert_eq!(sample.values, [t_s.sin(), 3.0 * t_s]);
            assert_eq!((sample.sample_time_s, sample.delay_s), (t_s, 0.0));
        }
    }

    #[test]
    fn constant_delay_on_a_ramp_is_exact_with_the_start_value_before() {
        let delay_s = 0.1234;
        let mut stream = DelayedStream::<1>::new(Box::new(ConstantDelay { delay_s }));
        for k in 0..2000 {
            let t_s = f64::from(k) * 1e-3;
            stream.push(t_s, [1.0 + 2.0 * t_s]);
            let sample = stream.delayed(t_s);
            let expected = if t_s < delay_s {
                1.0
            } else {
                1.0 + 2.0 * (t_s - delay_s)
            };
            assert!((sample.values[0] - expected).abs() < 1e-12, "t = {t_s}");
            assert!((sample.sample_time_s - (t_s - delay_s)).abs() < 1e-12);
        }
        assert!(
            stream.history_len() <= 125,
            "history {}",
            stream.history_len()
        );
    }

    #[test]
    fn effective_time_never_goes_back_when_the_delay_jumps_up() {
        // τ jumps between knots: t − τ falls at a jump up, s_eff holds instead.
        let mut stream =
            DelayedStream::<1>::new(Box::new(KnotDelay::new(KnotShape::Hold, 0.6, 0.5, 12345)));
        let mut previous_s = f64::NEG_INFINITY;
        let mut held = 0;
        for k in 0..20_000 {
            let t_s = f64::from(k) * 1e-3;
            stream.push(t_s, [t_s]);
            let sample = stream.delayed(t_s);
            assert!(sample.sample_time_s >= previous_s);
            held += usize::from(sample.sample_time_s == previous_s);
            assert!(t_s - sample.sample_time_s <= sample.delay_s + 1e-12);
            previous_s = sample.sample_time_s;
            // A ramp interpolates exactly: the value is the sample time, or the t = 0 value.
            assert!((sample.values[0] - sample.sample_time_s.max(0.0)).abs() < 1e-9);
        }
        assert!(held > 100, "held {held}");
        assert!(stream.history_len() <= 1602);
    }

    #[test]
    fn memory_is_bounded_even_when_nobody_asks() {
        let mut stream = DelayedStream::<1>::new(Box::new(ConstantDelay { delay_s: 0.6 }));
        for k in 0..100_000 {
            stream.push(f64::from(k) * 1e-3, [0.0]);
        }
        assert!(
            stream.history_len() <= 1602,
            "history {}",
            stream.history_len()
        );
    }

    #[test]
    fn nan_before_any_truth() {
        let mut stream = DelayedStream::<3>::new(Box::new(ConstantDelay { delay_s: 0.1 }));
        assert!(stream.delayed(0.0).values.iter().all(|v| v.is_nan()));
    }

    /// Columns of a reference CSV, by name.
    fn reference_columns(airframe: &str, names: &[&str]) -> Vec<Vec<f64>> {
        let path = format!(
            "{}/data/reference/ref_{airframe}_100Hz.csv.gz",
            env!("CARGO_MANIFEST_DIR")
        );
        let file = std::fs::File::open(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
        let mut lines = BufReader::new(flate2::read::GzDecoder::new(file)).lines();
        let header = lines.next().unwrap().unwrap();
        let index: Vec<usize> = names
            .iter()
            .map(|name| {
                header
                    .split(',')
                    .position(|h| h == *name)
                    .unwrap_or_else(|| panic!("{name}"))
            })
            .collect();
        let mut columns = vec![Vec::new(); names.len()];
        for line in lines {
            let line = line.unwrap();
            let fields: Vec<&str> = line.split(',').collect();
            for (column, &i) in columns.iter_mut().zip(&index) {
                column.push(fields[i].parse().unwrap());
            }
        }
        columns
    }

    /// The paper link's round trip applied to the reference truth reproduces the reference's
    /// delayed columns. The reference steps at 1 ms and we interpolate its 100 Hz truth, so
    /// values agree to the interpolation error of a 10 ms grid (README: about 1e−3).
    fn check_reference(airframe: &str) {
        let names = [
            "t",
            "tau_d",
            "tau_eff",
            "true_H",
            "true_Vy",
            "true_ay",
            "delayed_H",
            "delayed_Vy",
            "delayed_ay",
        ];
        let c = reference_columns(airframe, &names);
        let profile = LinkProfile::load("paper").unwrap();
        let mut stream = DelayedStream::<3>::new(profile.round_trip_delay(0).unwrap());
        let mut worst = [0.0f64; 5];
        let rows = c[0].len();
        let truth = |k: usize| [c[3][k], c[4][k], c[5][k]];
        stream.push(c[0][0], truth(0));
        for k in 0..rows {
            // The reference asks at every 1 ms step (s_eff is a running maximum over the steps
            // asked), and compares at every 10th.
            if k + 1 < rows {
                stream.push(c[0][k + 1], truth(k + 1));
            }
            let t_s = (10 * k) as f64 * 1e-3;
            let sample = stream.delayed(t_s);
            for substep in 1..10 {
                stream.delayed((10 * k + substep) as f64 * 1e-3);
            }
            let errors = [
                (sample.delay_s - c[1][k]).abs(),
                (t_s - sample.sample_time_s - c[2][k]).abs(),
                (sample.values[0] - c[6][k]).abs(),
                (sample.values[1] - c[7][k]).abs(),
                (sample.values[2] - c[8][k]).abs(),
            ];
            for (w, e) in worst.iter_mut().zip(errors) {
                *w = w.max(e);
            }
        }
        eprintln!("{airframe}: worst |error| tau_d, tau_eff, H, Vy, ay = {worst:?}");
        assert!(worst[0] < 1e-9 && worst[1] < 1e-8, "{airframe}: {worst:?}");
        assert!(
            worst[2] < 1e-3 && worst[3] < 1e-3 && worst[4] < 1e-3,
            "{airframe}: {worst:?}"
        );
    }

    #[test]
    fn matches_reference_delayed_columns_ucav_a() {
        check_reference("A");
    }

    #[test]
    fn matches_reference_delayed_columns_ucav_b() {
        check_reference("B");
    }
}
