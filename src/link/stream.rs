//! The offline delayed-measurement stream (SPEC 3, paper Eq. 4): ȳ(t) = y(s_eff(t)) with
//! s_eff(t_k) = max(s_eff(t_{k−1}), t_k − τ_d(t_k)), the history linearly interpolated and the
//! t = 0 value before it. Memory is bounded by the delay process's maximum.

use std::collections::VecDeque;

use super::delay::DelayProcess;

/// What the ground side sees at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DelayedSample<const N: usize> {
    /// s_eff: the vehicle time the values belong to (negative at the start: pre-history).
    pub sample_time_s: f64,
    pub values: [f64; N],
    /// τ_d at the asking time, as the delay process gave it; the sample's age is
    /// `t − sample_time_s`, which is smaller when an earlier packet is the newest (FIFO).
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
}

impl<const N: usize> DelayedStream<N> {
    pub fn new(delay: Box<dyn DelayProcess>) -> Self {
        Self {
            delay,
            history: VecDeque::new(),
            initial: None,
            effective_time_s: f64::NEG_INFINITY,
            pruned: false,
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
        self.initial.get_or_insert(values);
        self.prune(t_s - self.delay.max_delay_s());
    }

    /// Drops samples no future s_eff can reach: s_eff never goes below its current value, nor
    /// below (newest time − max delay) for questions asked at the newest time.
    fn prune(&mut self, horizon_s: f64) {
        let keep_from_s = horizon_s.max(self.effective_time_s);
        while self.history.len() >= 2 && self.history[1].0 <= keep_from_s {
            self.history.pop_front();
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

    fn interpolate(&self, s: f64, newest_t_s: f64, newest: [f64; N]) -> [f64; N] {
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
        let upper = self.history.partition_point(|&(t, _)| t <= s);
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
