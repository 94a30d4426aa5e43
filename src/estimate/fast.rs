//! Fast paths of the predictors' hot loops (issue 2): a forward-walking cursor over the
//! command history (instead of a binary search per RK4 stage of the observers) and the
//! Gaussians of a uniform 1-D RBF grid by a product recurrence (two `exp` per evaluation
//! instead of one per neuron).
//! Each computes what the general path computes, to floating-point rounding.

use super::stream::CommandHistory;

/// Reads a [`CommandHistory`] at times that mostly increase: O(1) per query once placed.
pub(crate) struct CommandCursor<'a> {
    commands: &'a [(f64, f64)],
    /// `partition_point(|t| t <= last query)`; None until the first query.
    index: Option<usize>,
}

/// A backward move longer than this re-places the cursor by binary search.
const MAX_BACKWARD_WALK: usize = 8;

impl<'a> CommandCursor<'a> {
    pub(crate) fn new(history: &'a CommandHistory) -> Self {
        Self {
            commands: history.pieces(),
            index: None,
        }
    }

    /// Places the cursor at `t_s` and returns the number of commands at or before it.
    fn seek(&mut self, t_s: f64) -> usize {
        let c = self.commands;
        let by_search = || c.partition_point(|&(t, _)| t <= t_s);
        let i = match self.index {
            Some(mut i) if !t_s.is_nan() => {
                let mut back = 0;
                while i > 0 && c[i - 1].0 > t_s && back < MAX_BACKWARD_WALK {
                    i -= 1;
                    back += 1;
                }
                if i > 0 && c[i - 1].0 > t_s {
                    by_search()
                } else {
                    while i < c.len() && c[i].0 <= t_s {
                        i += 1;
                    }
                    i
                }
            }
            _ => by_search(),
        };
        self.index = Some(i);
        i
    }

    /// [`CommandHistory::at`].
    pub(crate) fn at(&mut self, t_s: f64) -> f64 {
        let i = self.seek(t_s);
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
        let mut cursor = CommandCursor::new(&h);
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
