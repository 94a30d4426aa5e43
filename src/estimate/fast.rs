//! Fast paths of the predictors' hot loops (issue 2): forward-walking cursors over
//! time-ordered histories, kept from one call to the next (the command history read per RK4
//! stage, past outputs and states read at the newest sample time; instead of a search per
//! read), and the Gaussians of a uniform 1-D RBF grid by a product recurrence (two `exp` per
//! evaluation instead of one per neuron).
//! Each computes what the general path computes, to floating-point rounding.

use super::stream::{CommandHistory, TimeOrdered, count_at_or_before};

/// The number of entries of a time-ordered history at or before a query time
/// (`partition_point`), for queries that mostly move forward: O(1) per query once placed. It
/// is only a starting guess: any history, changed or not since the last query, is read right.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct TimeCursor {
    count: usize,
}

/// A backward (or forward) walk longer than this re-places a cursor by binary search.
const MAX_CURSOR_WALK: usize = 8;

impl TimeCursor {
    pub(crate) fn new() -> Self {
        Self::default()
    }

    /// The number of entries of `history` at or before `t_s` (0 for NaN), and places the
    /// cursor there.
    pub(crate) fn count_at_or_before<H: TimeOrdered + ?Sized>(
        &mut self,
        history: &H,
        t_s: f64,
    ) -> usize {
        let n = history.len();
        let mut i = self.count.min(n);
        let mut walked = 0;
        while i > 0 && history.time_s(i - 1) > t_s && walked < MAX_CURSOR_WALK {
            i -= 1;
            walked += 1;
        }
        if t_s.is_nan() {
            i = 0;
        } else if i > 0 && history.time_s(i - 1) > t_s {
            i = count_at_or_before(history, t_s);
        } else {
            while i < n && history.time_s(i) <= t_s && walked < MAX_CURSOR_WALK {
                i += 1;
                walked += 1;
            }
            if i < n && history.time_s(i) <= t_s {
                i = count_at_or_before(history, t_s);
            }
        }
        self.count = i;
        i
    }

    /// The history dropped `dropped` entries from its front since the last query.
    pub(crate) fn dropped_front(&mut self, dropped: usize) {
        self.count = self.count.saturating_sub(dropped);
    }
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

/// Gaussians exp(−k (x − c_j)²) on centres c_j = c_0 + jΔ: with d the offset from the
/// nearest centre m, neighbours follow e_{j±1} = e_j · exp(∓2kΔ(x − c_j) − kΔ²), and
/// successive ratios shrink by the constant q = exp(−2kΔ²).
#[derive(Debug, Clone, Copy)]
pub(crate) struct UniformGaussians {
    first_centre: f64,
    spacing: f64,
    k: f64,
    q: f64,
}

impl UniformGaussians {
    /// Some when `centres` (at least 2) are ascending and equally spaced to rounding.
    pub(crate) fn detect(centres: &[f64], k: f64) -> Option<Self> {
        let (&first, &last) = (centres.first()?, centres.last()?);
        if centres.len() < 2 || !(k.is_finite() && k > 0.0) {
            return None;
        }
        let spacing = (last - first) / (centres.len() - 1) as f64;
        let uniform = spacing > 0.0
            && centres
                .iter()
                .enumerate()
                .all(|(j, &c)| (c - (first + j as f64 * spacing)).abs() <= 1e-12 * spacing);
        uniform.then(|| Self {
            first_centre: first,
            spacing,
            k,
            q: (-2.0 * k * spacing * spacing).exp(),
        })
    }

    /// The distance between neighbouring centres.
    pub(crate) fn spacing(&self) -> f64 {
        self.spacing
    }

    /// out[j] = exp(−k (x − c_j)²) for every j < out.len().
    pub(crate) fn eval(&self, x: f64, out: &mut [f64]) {
        let n = out.len();
        let (k, dx) = (self.k, self.spacing);
        let pos = (x - self.first_centre) / dx;
        if n == 0 || !pos.is_finite() || self.q == 0.0 {
            for (j, o) in out.iter_mut().enumerate() {
                let d = x - (self.first_centre + j as f64 * dx);
                *o = (-k * d * d).exp();
            }
            return;
        }
        // The nearest centre m (clamped to the grid) carries the largest Gaussian.
        let m = (pos + 0.5).clamp(0.0, (n - 1) as f64) as usize;
        let d = x - (self.first_centre + m as f64 * dx);
        let e_m = (-k * d * d).exp();
        out[m] = e_m;
        // e_{j+1}/e_j = exp(2kΔ(x − c_j) − kΔ²) upwards, exp(−2kΔ(x − c_j) − kΔ²) downwards;
        // their product is q. Take exp of the one ≤ 1 (no overflow), the other as q / it.
        let (up, down) = if d < 0.0 {
            let up = (2.0 * k * dx * d - k * dx * dx).exp();
            (up, self.q / up)
        } else {
            let down = (-2.0 * k * dx * d - k * dx * dx).exp();
            (self.q / down, down)
        };
        let (mut ratio, mut e) = (up, e_m);
        for o in out[m + 1..].iter_mut() {
            e *= ratio;
            ratio *= self.q;
            *o = e;
        }
        let (mut ratio, mut e) = (down, e_m);
        for o in out[..m].iter_mut().rev() {
            e *= ratio;
            ratio *= self.q;
            *o = e;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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

    /// The cursor counts like `partition_point` on a history that grows at the back and
    /// loses entries at the front between queries (told, or not: the count is only a guess).
    #[test]
    fn time_cursor_counts_like_partition_point() {
        let mut history: std::collections::VecDeque<(f64, ())> = std::collections::VecDeque::new();
        let (mut told, mut untold) = (TimeCursor::new(), TimeCursor::new());
        for k in 0..3000 {
            let t = k as f64 * 0.001 + if k % 13 == 0 { 0.0004 } else { 0.0 };
            history.push_back((t, ()));
            if history.len() > 400 {
                history.pop_front();
                told.dropped_front(1);
            }
            // Mostly forward by a step, jumps forward and back, out of range, NaN.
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
                history.partition_point(|&(ts, _)| ts <= query)
            };
            assert_eq!(told.count_at_or_before(&history, query), expect, "k {k}");
            assert_eq!(untold.count_at_or_before(&history, query), expect, "k {k}");
        }
    }

    #[test]
    fn uniform_gaussians_match_direct_evaluation() {
        let centres: Vec<f64> = (-3..=3).map(|j| 2.0 * j as f64).collect();
        let k = 1.0 / (2.0 * 2.0 * 2.0);
        let g = UniformGaussians::detect(&centres, k).expect("uniform grid");
        let mut out = [0.0; 7];
        for x in [-40.0, -6.3, -1.0, 0.0, 0.999, 1.0, 3.7, 5.99, 12.0, 300.0] {
            g.eval(x, &mut out);
            for (j, &c) in centres.iter().enumerate() {
                let direct: f64 = (-k * (x - c) * (x - c)).exp();
                let tol = 1e-13 * direct + 1e-300;
                assert!(
                    (out[j] - direct).abs() <= tol,
                    "x {x} j {j}: {} vs {direct}",
                    out[j]
                );
            }
        }
        assert!(UniformGaussians::detect(&[0.0, 1.0, 3.0], k).is_none());
        assert!(UniformGaussians::detect(&[1.0], k).is_none());
    }
}
