//! What every causal predictor knows: the delayed samples received so far (with their vehicle
//! timestamps) and the pilot commands sent, both as short time-ordered histories, plus the
//! forward integration of a model over the delay window with the buffered commands.

use super::VerticalState;
use super::history::{TimeCursor, count_at_or_before};

/// A queue in one contiguous allocation: the front is dropped lazily and compacted in bulk,
/// so the hot loops index it as a plain slice (no ring buffer's wrap-around per access).
#[derive(Debug, Clone)]
pub(crate) struct Fifo<T> {
    items: Vec<T>,
    start: usize,
}

/// Dropped front entries compacted away once they are this many and half the buffer.
const FIFO_COMPACT_MIN: usize = 256;

impl<T: Copy> Fifo<T> {
    pub(crate) fn new() -> Self {
        Self {
            items: Vec::new(),
            start: 0,
        }
    }

    #[inline]
    pub(crate) fn as_slice(&self) -> &[T] {
        &self.items[self.start..]
    }

    pub(crate) fn len(&self) -> usize {
        self.items.len() - self.start
    }

    pub(crate) fn front(&self) -> Option<&T> {
        self.items.get(self.start)
    }

    pub(crate) fn back(&self) -> Option<&T> {
        self.as_slice().last()
    }

    pub(crate) fn get(&self, i: usize) -> Option<&T> {
        self.as_slice().get(i)
    }

    pub(crate) fn push_back(&mut self, item: T) {
        if self.start >= FIFO_COMPACT_MIN && 2 * self.start >= self.items.len() {
            self.items.drain(..self.start);
            self.start = 0;
        }
        self.items.push(item);
    }

    pub(crate) fn pop_back(&mut self) -> Option<T> {
        if self.len() == 0 {
            return None;
        }
        self.items.pop()
    }

    pub(crate) fn pop_front(&mut self) -> Option<T> {
        let front = self.front().copied()?;
        self.start += 1;
        Some(front)
    }

    pub(crate) fn iter_mut(&mut self) -> std::slice::IterMut<'_, T> {
        self.items[self.start..].iter_mut()
    }
}

impl<T> std::ops::Index<usize> for Fifo<T> {
    type Output = T;
    #[inline]
    fn index(&self, i: usize) -> &T {
        &self.items[self.start + i]
    }
}

/// Delayed samples, oldest first; only strictly newer samples are kept.
#[derive(Debug, Clone)]
pub(crate) struct SampleHistory {
    samples: Fifo<(f64, VerticalState)>,
    keep_s: f64,
}

impl SampleHistory {
    pub(crate) fn new(keep_s: f64) -> Self {
        Self {
            samples: Fifo::new(),
            keep_s,
        }
    }

    /// Adds a sample; returns false (and keeps nothing) when it is not newer than the newest.
    pub(crate) fn push(&mut self, t_s: f64, sample: VerticalState) -> bool {
        if !t_s.is_finite() || !is_finite_state(&sample) {
            return false;
        }
        if let Some(&(newest, _)) = self.samples.back()
            && t_s <= newest
        {
            return false;
        }
        self.samples.push_back((t_s, sample));
        while self.samples.len() > 2
            && self
                .samples
                .get(1)
                .is_some_and(|&(t1, _)| t_s - t1 > self.keep_s)
        {
            self.samples.pop_front();
        }
        true
    }

    pub(crate) fn newest(&self) -> Option<(f64, VerticalState)> {
        self.samples.back().copied()
    }

    /// The time of the sample before the newest.
    pub(crate) fn previous_time_s(&self) -> Option<f64> {
        self.previous().map(|(t, _)| t)
    }

    /// The sample before the newest.
    pub(crate) fn previous(&self) -> Option<(f64, VerticalState)> {
        let n = self.samples.len();
        (n >= 2).then(|| self.samples[n - 2])
    }

    pub(crate) fn oldest_time_s(&self) -> Option<f64> {
        self.samples.front().map(|&(t, _)| t)
    }

    fn count_at_or_before(&self, t_s: f64) -> usize {
        count_at_or_before(self.samples.as_slice(), t_s)
    }

    /// The newest sample taken at or before `t_s`.
    pub(crate) fn at_or_before(&self, t_s: f64) -> Option<(f64, VerticalState)> {
        let i = self.count_at_or_before(t_s);
        (i > 0).then(|| self.samples[i - 1])
    }

    /// Linear interpolation of the history at `t_s`, clamped to the ends.
    pub(crate) fn at(&self, t_s: f64) -> Option<VerticalState> {
        if t_s.is_nan() {
            return None;
        }
        let (first_t, first) = *self.samples.front()?;
        let (last_t, last) = *self.samples.back()?;
        if t_s <= first_t {
            return Some(first);
        }
        if t_s >= last_t {
            return Some(last);
        }
        let i = self.count_at_or_before(t_s);
        let (t0, x0) = self.samples[i - 1];
        let (t1, x1) = self.samples[i];
        let w = (t_s - t0) / (t1 - t0);
        Some(lerp_state(&x0, &x1, w))
    }

    /// a_y of [`SampleHistory::at`] at `t_s − (j+1)·step_s` for each `out[j]`, by one walk back
    /// from the newest sample (the learned forecast's start); `missing` if there are none.
    pub(crate) fn accel_back_from(&self, t_s: f64, step_s: f64, out: &mut [f64], missing: f64) {
        let samples = self.samples.as_slice();
        // Regular samples move the cursor by the same stride each time.
        let mut cursor = TimeCursor::newest();
        for (j, o) in out.iter_mut().enumerate() {
            let t = t_s - (j + 1) as f64 * step_s;
            let i = cursor.count_at_or_before(samples, t);
            *o = match (samples.first(), samples.last()) {
                (Some(&(t_first, first)), _) if t <= t_first => first.accel_m_s2,
                (_, Some(&(t_last, last))) if t >= t_last => last.accel_m_s2,
                _ if i > 0 && i < samples.len() => {
                    let (t0, x0) = samples[i - 1];
                    let (t1, x1) = samples[i];
                    lerp_state(&x0, &x1, (t - t0) / (t1 - t0)).accel_m_s2
                }
                // (no samples, or a NaN time: as `at` answers None)
                _ => missing,
            };
        }
    }

    /// The gap between the samples that bracket `t_s` (0 outside the history).
    pub(crate) fn gap_around_s(&self, t_s: f64) -> f64 {
        let i = self.count_at_or_before(t_s);
        if i == 0 || i >= self.samples.len() {
            return 0.0;
        }
        self.samples[i].0 - self.samples[i - 1].0
    }
}

/// The number of equal steps (at least 1) that cover `span_s` with steps of at most
/// `max_step_s`, up to rounding: a span a few ulps longer than a whole number of steps (the
/// difference of two sample times) takes no extra step.
pub(crate) fn steps_of_at_most(span_s: f64, max_step_s: f64) -> f64 {
    (span_s / max_step_s * (1.0 - 1e-9)).ceil().max(1.0)
}

/// Spacing of the instants a predictor answers itself at, s (docs/design.md, "Estimation"):
/// what it learns from its own answers (the guard's scores, the learned predictor's horizons)
/// comes from answers on this fixed grid of its clock, so what it shows does not depend on
/// when or how often it is asked, and a replay shows what the gateway showed. (20 ms: the
/// built-in vehicle's noisy altitude, with a new setpoint form every 6 s, 1.021 of withholding
/// the setpoints instead of 1.006 at 10 ms, tests/setpoints.rs.)
pub(crate) const ANSWER_GRID_S: f64 = 0.01;

/// A gap longer than this between two calls is not walked instant by instant, s: only its
/// last stretch is (a vehicle silent for an hour must not cost 180 000 answers at once).
const MAX_CATCH_UP_S: f64 = 5.0;

/// The instants k · [`ANSWER_GRID_S`] of a predictor's clock, each taken once, in order.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct AnswerGrid {
    next: Option<i64>,
}

impl AnswerGrid {
    /// The earliest instant not after `now_s` not taken yet (the first call takes only the
    /// last one), or `None` once none is due.
    pub(crate) fn take_due(&mut self, now_s: f64) -> Option<f64> {
        if !now_s.is_finite() {
            return None;
        }
        // (an instant k · step computed elsewhere may divide back to a hair under k)
        let last = (now_s / ANSWER_GRID_S + 1e-6).floor() as i64;
        let earliest = ((now_s - MAX_CATCH_UP_S) / ANSWER_GRID_S).ceil() as i64;
        let k = self.next.map_or(last, |next| next.max(earliest));
        if k > last {
            return None;
        }
        self.next = Some(k + 1);
        Some(k as f64 * ANSWER_GRID_S)
    }
}

pub(crate) fn lerp_state(x0: &VerticalState, x1: &VerticalState, w: f64) -> VerticalState {
    VerticalState {
        altitude_m: x0.altitude_m + w * (x1.altitude_m - x0.altitude_m),
        climb_m_s: x0.climb_m_s + w * (x1.climb_m_s - x0.climb_m_s),
        accel_m_s2: x0.accel_m_s2 + w * (x1.accel_m_s2 - x0.accel_m_s2),
    }
}

pub(crate) fn to_array(x: &VerticalState) -> [f64; 3] {
    [x.altitude_m, x.climb_m_s, x.accel_m_s2]
}

pub(crate) fn from_array(x: &[f64; 3]) -> VerticalState {
    VerticalState {
        altitude_m: x[0],
        climb_m_s: x[1],
        accel_m_s2: x[2],
    }
}

pub(crate) fn is_finite_state(x: &VerticalState) -> bool {
    x.altitude_m.is_finite() && x.climb_m_s.is_finite() && x.accel_m_s2.is_finite()
}

/// Reads a [`CommandHistory`] at times that mostly increase: O(1) per query once placed.
pub(crate) struct CommandCursor<'a> {
    commands: &'a [(f64, f64)],
    cursor: TimeCursor,
}

impl<'a> CommandCursor<'a> {
    /// A cursor starting from where `hint` (an earlier cursor's [`CommandCursor::hint`] on the
    /// same history, or a new one) was left.
    pub(crate) fn resume(history: &'a CommandHistory, hint: TimeCursor) -> Self {
        Self {
            commands: history.pieces(),
            cursor: hint,
        }
    }

    pub(crate) fn hint(&self) -> TimeCursor {
        self.cursor
    }

    /// [`CommandHistory::at`].
    pub(crate) fn at(&mut self, t_s: f64) -> f64 {
        let i = self.cursor.count_at_or_before(self.commands, t_s);
        if i == 0 { 0.0 } else { self.commands[i - 1].1 }
    }
}

/// Pilot commands as a piecewise-constant signal: each value holds from its time on, with the
/// running integral at each command time (the forecasts' means without walking the pieces).
#[derive(Debug, Clone)]
pub(crate) struct CommandHistory {
    pub(super) commands: Fifo<(f64, f64)>,
    /// ∫ u dt from an arbitrary origin to each command's time.
    integral: Fifo<f64>,
    /// Where the last search well behind the newest command ended: such queries (a sample's
    /// time, a delay behind the clock) creep forward by about one command per call.
    far_cursor: std::cell::Cell<TimeCursor>,
}

/// Queries within this many commands of the newest are searched from that end.
const NEAR_NEWEST: usize = 8;

/// The running integral is rebased past this magnitude (differences of it would lose digits).
const MAX_COMMAND_INTEGRAL: f64 = 1e4;

impl CommandHistory {
    pub(crate) fn new() -> Self {
        Self {
            commands: Fifo::new(),
            integral: Fifo::new(),
            far_cursor: std::cell::Cell::new(TimeCursor::new()),
        }
    }

    pub(crate) fn push(&mut self, t_s: f64, accel_cmd_m_s2: f64) {
        if !t_s.is_finite() || !accel_cmd_m_s2.is_finite() {
            return;
        }
        // A command for an earlier time rewrites what follows it (a corrected schedule).
        while self.commands.back().is_some_and(|&(t, _)| t >= t_s) {
            self.commands.pop_back();
            self.integral.pop_back();
        }
        let integral = match (self.commands.back(), self.integral.back()) {
            (Some(&(t, u)), Some(&i)) => i + u * (t_s - t),
            _ => 0.0,
        };
        self.commands.push_back((t_s, accel_cmd_m_s2));
        self.integral.push_back(integral);
    }

    /// Drops commands no longer needed for times at or after `t_s` (keeps the one in effect).
    pub(crate) fn forget_before(&mut self, t_s: f64) {
        while self.commands.len() > 1 && self.commands.get(1).is_some_and(|&(t, _)| t <= t_s) {
            self.commands.pop_front();
            self.integral.pop_front();
            self.far_cursor.get_mut().dropped_front(1);
        }
        if let Some(&base) = self.integral.front()
            && base.abs() > MAX_COMMAND_INTEGRAL
        {
            self.integral.iter_mut().for_each(|i| *i -= base);
        }
    }

    /// The command in effect at `t_s` (0 before the first command: the vehicle's default).
    pub(crate) fn at(&self, t_s: f64) -> f64 {
        let i = self.count_at_or_before(t_s);
        if i == 0 { 0.0 } else { self.commands[i - 1].1 }
    }

    /// The number of commands at or before `t_s` (fast for recent times).
    pub(crate) fn count_at_or_before(&self, t_s: f64) -> usize {
        let pieces = self.commands.as_slice();
        let n = pieces.len();
        if n <= NEAR_NEWEST || t_s.is_nan() || pieces[n - NEAR_NEWEST].0 <= t_s {
            return count_at_or_before(pieces, t_s);
        }
        let mut cursor = self.far_cursor.get();
        let i = cursor.count_at_or_before(pieces, t_s);
        self.far_cursor.set(cursor);
        i
    }

    /// (time, value) of each command, oldest first.
    pub(crate) fn pieces(&self) -> &[(f64, f64)] {
        self.commands.as_slice()
    }

    /// Reads means over consecutive intervals from `t0_s` on, from the running integral.
    pub(crate) fn walker(&self, t0_s: f64) -> CommandWalker<'_> {
        let i = self.count_at_or_before(t0_s);
        let (pieces, integrals) = (self.commands.as_slice(), self.integral.as_slice());
        CommandWalker {
            pieces,
            integrals,
            count: i,
            cursor: TimeCursor::at(i),
            t_s: t0_s,
            integral: integral_at(pieces, integrals, i, t0_s),
        }
    }

    /// Mean command over [t0, t1] (the exact integral of the piecewise-constant signal).
    pub(crate) fn mean(&self, t0_s: f64, t1_s: f64) -> f64 {
        if t1_s <= t0_s {
            return self.at(t0_s);
        }
        let mut i = self.count_at_or_before(t0_s);
        let mut value = if i == 0 { 0.0 } else { self.commands[i - 1].1 };
        let mut t = t0_s;
        let mut integral = 0.0;
        while i < self.commands.len() && self.commands[i].0 < t1_s {
            let (ti, ui) = self.commands[i];
            integral += value * (ti - t);
            t = ti;
            value = ui;
            i += 1;
        }
        integral += value * (t1_s - t);
        integral / (t1_s - t0_s)
    }
}

/// A forward-only reader of command means over consecutive intervals: the difference of the
/// running integral at the interval's ends over its length.
pub(crate) struct CommandWalker<'a> {
    /// The history's commands and running integrals, as slices (kept in registers).
    pieces: &'a [(f64, f64)],
    integrals: &'a [f64],
    /// The number of commands at or before `t_s`.
    count: usize,
    cursor: TimeCursor,
    t_s: f64,
    integral: f64,
}

impl CommandWalker<'_> {
    /// The running integral at `t_s` (`count` placed for it).
    #[inline]
    fn integral_at(&self, t_s: f64) -> f64 {
        integral_at(self.pieces, self.integrals, self.count, t_s)
    }

    /// ∫ u dt over [previous end, `t1_s`] (`t1_s` later than the previous end), then moves
    /// there: a mean for a caller that knows the interval's length.
    #[inline]
    pub(crate) fn integral_until(&mut self, t1_s: f64) -> f64 {
        self.count = self.cursor.count_at_or_before(self.pieces, t1_s);
        let integral = self.integral_at(t1_s);
        let delta = integral - self.integral;
        self.integral = integral;
        self.t_s = t1_s;
        delta
    }

    /// Fills `means` with the means over consecutive intervals of `h_s` from the previous end,
    /// in one loop that keeps the walker in registers.
    #[inline(never)]
    pub(crate) fn fill_means(&mut self, h_s: f64, means: &mut [f64]) {
        for u in means {
            *u = self.mean_until(self.t_s + h_s);
        }
    }

    /// Mean over [previous end, `t1_s`], then moves there.
    #[inline]
    pub(crate) fn mean_until(&mut self, t1_s: f64) -> f64 {
        if t1_s <= self.t_s || t1_s.is_nan() {
            return if self.count == 0 {
                0.0
            } else {
                self.pieces[self.count - 1].1
            };
        }
        let span = t1_s - self.t_s;
        self.integral_until(t1_s) / span
    }
}

/// The running integral at `t_s`, given `i` = the number of commands at or before it.
#[inline]
fn integral_at(pieces: &[(f64, f64)], integrals: &[f64], i: usize, t_s: f64) -> f64 {
    if i == 0 {
        // u = 0 before the first command.
        return integrals.first().copied().unwrap_or(0.0);
    }
    let (t, u) = pieces[i - 1];
    integrals[i - 1] + u * (t_s - t)
}

/// Integrates a_y' = `accel_rate(u, a_y)` together with V_y' = a_y, H' = V_y from `start` at
/// `t0_s` to `t1_s` by RK4 with steps no longer than `max_step_s`, u held at each step's mean
/// of the buffered commands (the tests' reference for the closed-form models).
#[cfg(test)]
pub(crate) fn integrate_accel_model(
    start: VerticalState,
    t0_s: f64,
    t1_s: f64,
    max_step_s: f64,
    commands: &CommandHistory,
    accel_rate: impl Fn(f64, f64) -> f64,
) -> VerticalState {
    let span = t1_s - t0_s;
    if span <= 0.0 {
        return start;
    }
    let n = (span / max_step_s).ceil().max(1.0);
    let h = span / n;
    let mut x = [start.altitude_m, start.climb_m_s, start.accel_m_s2];
    let mut walker = commands.walker(t0_s);
    let mut t = t0_s;
    for _ in 0..n as usize {
        let u = walker.mean_until(t + h);
        let f = |x: &[f64; 3]| [x[1], x[2], accel_rate(u, x[2])];
        let k1 = f(&x);
        let k2 = f(&add(&x, &k1, h / 2.0));
        let k3 = f(&add(&x, &k2, h / 2.0));
        let k4 = f(&add(&x, &k3, h));
        for i in 0..3 {
            x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
        t += h;
    }
    VerticalState {
        altitude_m: x[0],
        climb_m_s: x[1],
        accel_m_s2: x[2],
    }
}

#[cfg(test)]
pub(crate) fn add<const N: usize>(x: &[f64; N], k: &[f64; N], h: f64) -> [f64; N] {
    let mut out = *x;
    for i in 0..N {
        out[i] += h * k[i];
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(a: f64) -> VerticalState {
        VerticalState {
            altitude_m: 10.0 * a,
            climb_m_s: a,
            accel_m_s2: -a,
        }
    }

    #[test]
    fn history_ignores_non_newer_samples_and_interpolates() {
        let mut h = SampleHistory::new(10.0);
        assert!(h.push(1.0, state(1.0)));
        assert!(!h.push(1.0, state(5.0)));
        assert!(!h.push(0.5, state(5.0)));
        assert!(h.push(2.0, state(3.0)));
        let mid = h.at(1.5).unwrap();
        assert!((mid.climb_m_s - 2.0).abs() < 1e-12);
        assert_eq!(h.at(0.0).unwrap(), state(1.0));
        assert_eq!(h.at(9.0).unwrap(), state(3.0));
        assert!(!h.push(f64::NAN, state(1.0)));
    }

    #[test]
    fn the_answer_grid_takes_each_instant_once_whenever_it_is_called() {
        let instants = |calls: &[f64]| {
            let mut grid = AnswerGrid::default();
            let mut taken = Vec::new();
            for &now in calls {
                while let Some(t) = grid.take_due(now) {
                    taken.push((t / ANSWER_GRID_S).round() as i64);
                }
            }
            taken
        };
        // The first call takes the instant at or before it; later ones every instant up to
        // theirs, however the calls fall.
        let k = |t: f64| (t / ANSWER_GRID_S + 1e-6).floor() as i64;
        let sparse = instants(&[1.013, 1.1, 1.3]);
        let dense = instants(&[1.013, 1.015, 1.04, 1.0401, 1.17, 1.2, 1.3, 1.25]);
        assert_eq!(sparse, (k(1.013)..=k(1.3)).collect::<Vec<i64>>());
        assert!(sparse.len() > 10);
        assert_eq!(dense, sparse);
        assert!(instants(&[f64::NAN, 0.05]) == vec![k(0.05)]);
        // A long silence: only its last stretch is walked.
        let after_gap = instants(&[1.0, 3600.0]);
        let stretch = (MAX_CATCH_UP_S / ANSWER_GRID_S).round() as usize;
        assert!(
            (stretch..=stretch + 2).contains(&after_gap.len()),
            "{}",
            after_gap.len()
        );
        assert!(after_gap[1] >= k(3595.0) - 1 && after_gap.last() >= Some(&(k(3600.0) - 1)));
    }

    #[test]
    fn fifo_behaves_like_a_deque_across_compactions() {
        let (mut fifo, mut deque) = (Fifo::new(), std::collections::VecDeque::new());
        // A pseudo-random mix of pushes, front and back pops (long enough to compact often).
        let mut state = 12345u64;
        for k in 0..20_000u64 {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            match state >> 61 {
                0 => assert_eq!(fifo.pop_back(), deque.pop_back()),
                1 | 2 => assert_eq!(fifo.pop_front(), deque.pop_front()),
                _ => {
                    fifo.push_back(k);
                    deque.push_back(k);
                }
            }
            assert_eq!(fifo.len(), deque.len());
            assert_eq!(fifo.front(), deque.front());
            assert_eq!(fifo.back(), deque.back());
            assert_eq!(fifo.get(1), deque.get(1));
        }
        assert!(fifo.as_slice().iter().eq(deque.iter()));
        fifo.iter_mut().for_each(|x| *x += 1);
        assert!(
            fifo.as_slice()
                .iter()
                .eq(deque.iter().map(|x| x + 1).collect::<Vec<_>>().iter())
        );
        // The storage does not grow with the number of items ever pushed.
        assert!(fifo.items.len() <= 2 * (deque.len() + FIFO_COMPACT_MIN));
    }

    #[test]
    fn backward_walk_reads_like_at() {
        let mut h = SampleHistory::new(100.0);
        let mut out = [0.0; 5];
        h.accel_back_from(1.0, 0.01, &mut out, 7.0);
        assert_eq!(out, [7.0; 5]);
        for k in 0..400 {
            let t = k as f64 * 0.001 + if k % 9 == 0 { 0.0003 } else { 0.0 };
            let a = (5.0 * t).sin();
            h.push(
                t,
                VerticalState {
                    accel_m_s2: a,
                    ..state(a)
                },
            );
        }
        h.push(0.9, state(2.0)); // a gap before the newest sample
        for (start, step) in [(0.9, 0.01), (0.3997, 0.0013), (0.02, 0.01), (5.0, 0.3)] {
            h.accel_back_from(start, step, &mut out, f64::NAN);
            for (j, &a) in out.iter().enumerate() {
                let expect = h.at(start - (j + 1) as f64 * step).unwrap().accel_m_s2;
                assert_eq!(a, expect, "start {start} step {step} j {j}");
            }
        }
    }

    /// The command search with its hint answers like `partition_point` for queries that creep
    /// forward, jump about, follow forgotten commands and a rewritten schedule.
    #[test]
    fn hinted_command_search_counts_like_partition_point() {
        let mut c = CommandHistory::new();
        let check = |c: &CommandHistory, t: f64| {
            let expect = c.pieces().partition_point(|&(tc, _)| tc <= t);
            assert_eq!(c.count_at_or_before(t), expect, "t {t}");
        };
        for k in 0..3000 {
            let now = k as f64 * 0.001;
            c.push(now, k as f64);
            if k % 400 == 399 {
                c.forget_before(now - 1.0);
            }
            if k == 2000 {
                c.push(1.5, -1.0); // a corrected schedule drops what followed 1.5 s
            }
            for t in [now - 0.3, now - 0.3004, now - 2.5, now, now + 1.0, f64::NAN] {
                check(&c, t);
            }
        }
    }

    #[test]
    fn command_mean_is_the_exact_integral() {
        let mut c = CommandHistory::new();
        c.push(0.0, 1.0);
        c.push(1.0, 3.0);
        assert_eq!(c.at(-1.0), 0.0);
        assert_eq!(c.at(0.5), 1.0);
        assert_eq!(c.at(1.0), 3.0);
        assert!((c.mean(0.5, 1.5) - 2.0).abs() < 1e-12);
        assert!((c.mean(-1.0, 1.0) - 0.5).abs() < 1e-12);
        let mut w = c.walker(-1.0);
        assert!((w.mean_until(0.5) - (0.5 / 1.5)).abs() < 1e-12);
        assert!((w.mean_until(1.5) - 2.0).abs() < 1e-12);
        assert!((w.mean_until(2.0) - 3.0).abs() < 1e-12);
        // The walker (running integral) against the piecewise integral on a 1 kHz schedule
        // with irregular bursts, a rewrite, and rebasing far from the origin.
        let mut long = CommandHistory::new();
        for k in 0..3000 {
            let t = 5000.0 + k as f64 * 0.001 + if k % 97 < 3 { 0.0004 } else { 0.0 };
            long.push(
                t,
                3.0 * (0.25 * t).sin() + if k % 500 < 250 { 7.0 } else { -7.0 },
            );
        }
        long.push(5002.5, 1.0);
        long.forget_before(5000.5);
        for (t0, h) in [
            (5000.9, 0.01),
            (5001.0003, 0.0107),
            (5002.45, 0.013),
            (4999.0, 0.5),
        ] {
            let mut w = long.walker(t0);
            let mut means = [0.0; 20];
            w.fill_means(h, &mut means);
            let mut t = t0;
            for fast in means {
                let exact = long.mean(t, t + h);
                assert!(
                    (fast - exact).abs() < 1e-9,
                    "[{t}, +{h}]: {fast} vs {exact}"
                );
                t += h;
            }
        }
        c.forget_before(1.2);
        assert_eq!(c.at(1.1), 3.0);
    }

    #[test]
    fn rk4_integrates_constant_jerk_exactly() {
        let x0 = VerticalState {
            altitude_m: 100.0,
            climb_m_s: 2.0,
            accel_m_s2: 1.0,
        };
        let x = integrate_accel_model(x0, 0.0, 0.37, 0.01, &CommandHistory::new(), |_, _| 0.5);
        let t: f64 = 0.37;
        let h = 100.0 + 2.0 * t + 0.5 * t * t + 0.5 * t.powi(3) / 6.0;
        assert!((x.altitude_m - h).abs() < 1e-10);
        assert!((x.accel_m_s2 - (1.0 + 0.5 * t)).abs() < 1e-12);
    }

    #[test]
    fn cursor_reads_like_the_history_forwards_and_backwards() {
        let mut h = CommandHistory::new();
        for k in 0..500 {
            let t = k as f64 * 0.001;
            h.push(t, (7.3 * t).sin() + if k % 37 == 0 { 1.0 } else { 0.0 });
        }
        let mut cursor = CommandCursor::resume(&h, TimeCursor::new());
        // Increasing queries, small steps back, a jump back, outside the history, NaN.
        let queries = [
            0.2,
            0.2,
            0.2005,
            0.201,
            0.2049,
            0.2,
            0.1995,
            0.3,
            0.05,
            -1.0,
            0.0,
            0.4999,
            0.7,
            0.15,
            f64::NAN,
            0.33,
        ];
        for &t in &queries {
            let (a, b) = (cursor.at(t), h.at(t));
            assert!(a == b || (a.is_nan() && b.is_nan()), "at({t}): {a} vs {b}");
        }
    }
}
