//! The one search over time-ordered histories (sample buffers, command histories, delay
//! traces): "how many entries are at or before t", as `partition_point` answers it, started
//! from a remembered place so that queries that move little cost O(1), and any other query
//! O(log distance) by galloping (docs/design.md, "Estimation").

use std::collections::VecDeque;

/// A time-ordered history: entry times by index, non-decreasing.
pub(crate) trait TimeOrdered {
    fn len(&self) -> usize;
    fn time_s(&self, i: usize) -> f64;
}

impl<T> TimeOrdered for VecDeque<(f64, T)> {
    fn len(&self) -> usize {
        VecDeque::len(self)
    }
    #[inline]
    fn time_s(&self, i: usize) -> f64 {
        self[i].0
    }
}

impl<T> TimeOrdered for [(f64, T)] {
    fn len(&self) -> usize {
        <[(f64, T)]>::len(self)
    }
    #[inline]
    fn time_s(&self, i: usize) -> f64 {
        self[i].0
    }
}

/// The number of entries of `history` at or before `t_s` (0 for NaN), searched from the newest
/// entry: for queries about recent times with no place to remember.
pub(crate) fn count_at_or_before<H: TimeOrdered + ?Sized>(history: &H, t_s: f64) -> usize {
    TimeCursor::newest().count_at_or_before(history, t_s)
}

/// A place in a time-ordered history kept from one query to the next, and how far the last
/// query moved it. The next query is tried at the place plus that move (regular sample or
/// command times, forward or backward), then galloped from there. It is only a starting
/// guess: any history, changed or not since the last query, is read right.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct TimeCursor {
    /// The answer to the last query (clamped to the history's length when used).
    count: usize,
    /// The last query's move, in entries.
    stride: isize,
}

impl TimeCursor {
    /// A cursor at the oldest entry.
    pub(crate) fn new() -> Self {
        Self::default()
    }

    /// A cursor at the newest entry, whatever the history's length.
    pub(crate) fn newest() -> Self {
        Self {
            count: usize::MAX,
            stride: 0,
        }
    }

    /// A cursor at a known answer: `count` entries at or before the last query.
    pub(crate) fn at(count: usize) -> Self {
        Self { count, stride: 0 }
    }

    /// The number of entries of `history` at or before `t_s` (0 for NaN), and moves there.
    #[inline]
    pub(crate) fn count_at_or_before<H: TimeOrdered + ?Sized>(
        &mut self,
        history: &H,
        t_s: f64,
    ) -> usize {
        let n = history.len();
        let from = self.count.min(n);
        let found = if t_s.is_nan() {
            0
        } else {
            let guess = (from as isize)
                .saturating_add(self.stride)
                .clamp(0, n as isize) as usize;
            gallop_from(history, guess, t_s)
        };
        self.stride = found as isize - from as isize;
        self.count = found;
        found
    }

    /// The history dropped `dropped` entries from its front since the last query.
    pub(crate) fn dropped_front(&mut self, dropped: usize) {
        self.count = self.count.saturating_sub(dropped);
    }
}

/// The number of entries at or before `t_s` (not NaN), galloping from `start` (≤ len) toward
/// it: O(1 + log |answer − start|).
#[inline]
fn gallop_from<H: TimeOrdered + ?Sized>(history: &H, start: usize, t_s: f64) -> usize {
    let n = history.len();
    let at_or_before = |i: usize| history.time_s(i) <= t_s;
    let (lo, hi) = if start > 0 && !at_or_before(start - 1) {
        // Backward: the answer is below `hi`, where history[hi] > t_s.
        let (mut hi, mut step) = (start - 1, 1);
        loop {
            if step > hi {
                break (0, hi);
            }
            let probe = hi - step;
            if at_or_before(probe) {
                break (probe + 1, hi);
            }
            hi = probe;
            step *= 2;
        }
    } else if start < n && at_or_before(start) {
        // Forward: the answer is at least `lo`, where history[lo − 1] ≤ t_s.
        let (mut lo, mut step) = (start + 1, 1);
        loop {
            let probe = lo + step - 1;
            if probe >= n {
                break (lo, n);
            }
            if !at_or_before(probe) {
                break (lo, probe);
            }
            lo = probe + 1;
            step *= 2;
        }
    } else {
        return start;
    };
    // history[lo − 1] ≤ t_s (or lo = 0) and history[hi] > t_s (or hi = n): bisect between.
    let (mut lo, mut hi) = (lo, hi);
    while lo < hi {
        let mid = lo + (hi - lo) / 2;
        if at_or_before(mid) {
            lo = mid + 1;
        } else {
            hi = mid;
        }
    }
    lo
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small deterministic generator (the tests need no statistical quality).
    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> u64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            self.0 >> 33
        }
        fn uniform(&mut self) -> f64 {
            self.next() as f64 / (1u64 << 31) as f64
        }
    }

    fn brute_force(history: &[(f64, ())], t_s: f64) -> usize {
        history.iter().filter(|&&(t, _)| t <= t_s).count()
    }

    /// Random non-decreasing times with runs of equal times and irregular gaps.
    fn monotone_times(rng: &mut Lcg, n: usize) -> Vec<(f64, ())> {
        let mut t = -1.0 + rng.uniform();
        (0..n)
            .map(|_| {
                match rng.next() % 5 {
                    0 => {}                          // an equal time
                    1 => t += 0.5 * rng.uniform(),   // a gap
                    _ => t += 0.001 * rng.uniform(), // regular-ish
                }
                (t, ())
            })
            .collect()
    }

    /// A query near an entry (exactly on it, or just either side), before the first, after
    /// the last, far back, or NaN.
    fn query(rng: &mut Lcg, history: &[(f64, ())], previous: f64) -> f64 {
        let n = history.len();
        let entry = |rng: &mut Lcg| history[rng.next() as usize % n].0;
        match rng.next() % 12 {
            _ if n == 0 => rng.uniform() - 0.5,
            0 => entry(rng),
            1 => entry(rng) + 1e-4 * (rng.uniform() - 0.5),
            2 => history[0].0 - rng.uniform(),
            3 => history[n - 1].0 + rng.uniform(),
            4 => f64::NAN,
            5 => previous - 0.01 * rng.uniform(), // backwards a little
            6 => previous - rng.uniform(),        // backwards a lot
            _ => previous + 0.002 * rng.uniform(), // forwards, the common case
        }
    }

    #[test]
    fn cursor_counts_like_brute_force_on_random_monotone_data() {
        let mut rng = Lcg(7);
        for trial in 0..200 {
            let history = monotone_times(&mut rng, trial % 60 + (trial / 60) * 300);
            let (mut cursor, mut from_newest) = (TimeCursor::new(), TimeCursor::newest());
            let mut t = history.first().map_or(0.0, |&(t, _)| t);
            for k in 0..500 {
                let q = query(&mut rng, &history, t);
                let expect = if q.is_nan() {
                    0
                } else {
                    brute_force(&history, q)
                };
                assert_eq!(
                    cursor.count_at_or_before(&history[..], q),
                    expect,
                    "{trial}/{k}"
                );
                assert_eq!(from_newest.count_at_or_before(&history[..], q), expect);
                assert_eq!(count_at_or_before(&history[..], q), expect);
                if q.is_finite() {
                    t = q;
                }
            }
        }
    }

    /// Regular queries stepping back (a walk back from the newest sample) and forward by a
    /// stride that is no whole number of entries.
    #[test]
    fn strided_queries_both_ways() {
        let history: Vec<(f64, ())> = (0..2000).map(|k| (k as f64 * 1e-3, ())).collect();
        for step_s in [0.0107, -0.0107, 0.001, -0.001, 0.0004, -0.25] {
            let mut cursor = TimeCursor::newest();
            let mut t = if step_s > 0.0 { -0.01 } else { 2.01 };
            for _ in 0..300 {
                assert_eq!(
                    cursor.count_at_or_before(&history[..], t),
                    brute_force(&history, t),
                    "t {t} step {step_s}"
                );
                t += step_s;
            }
        }
    }

    /// The place survives a history that grows at the back and loses entries at the front
    /// between queries, told or not (it is only a guess), and an empty history.
    #[test]
    fn cursor_follows_a_changing_history() {
        let mut history: VecDeque<(f64, ())> = VecDeque::new();
        let (mut told, mut untold) = (TimeCursor::new(), TimeCursor::newest());
        assert_eq!(told.count_at_or_before(&history, 1.0), 0);
        for k in 0..3000 {
            let t = k as f64 * 0.001 + if k % 13 == 0 { 0.0004 } else { 0.0 };
            history.push_back((t, ()));
            if history.len() > 400 {
                history.pop_front();
                told.dropped_front(1);
            }
            let query = match k % 50 {
                7 => t - 0.35,
                19 => t + 1.0,
                23 => -1.0,
                31 => f64::NAN,
                41 => t - 0.001 * (k % 9) as f64,
                _ => t - 0.3,
            };
            let expect = if query.is_nan() {
                0
            } else {
                history.iter().filter(|&&(ts, _)| ts <= query).count()
            };
            assert_eq!(told.count_at_or_before(&history, query), expect, "k {k}");
            assert_eq!(untold.count_at_or_before(&history, query), expect, "k {k}");
        }
    }
}
