//! The first-order models of `smith` and `adaptive-smith` (a_y' = c (u + u_off − a_y), V_y' =
//! a_y, H' = V_y) solved exactly on piecewise-constant commands, and their forecast in Smith
//! form: x̂(t) = m(t) + Φ(t − s) (y(s) − m(s)), m one open-loop trajectory advanced as time goes.
//!
//! Exact for a linear time-invariant model: the forced response over [s, t] is m(t) − Φ m(s)
//! whatever m started from, so each prediction costs one step of m and one Φ, not a walk over
//! the delay window. The direct walk ([`propagate_exact`]) is kept for one-off forecasts.

use std::collections::VecDeque;

use super::VerticalState;
use super::history::count_at_or_before;
use super::stream::{CommandHistory, from_array, to_array};

/// The exact step coefficients of the model over `h`: e = exp(−c h), p1 = (1 − e)/c,
/// p2 = (h − p1)/c (the a_y → V_y and a_y → H weights of Φ(h)).
#[derive(Debug, Clone, Copy)]
struct StepCoefficients {
    c: f64,
    h: f64,
    e: f64,
    p1: f64,
    p2: f64,
}

impl StepCoefficients {
    fn new(c: f64, h: f64) -> Self {
        let x = c * h;
        let e = (-x).exp();
        let p1 = -(-x).exp_m1() / c;
        // h − p1 cancels for small c h: its series instead (error below x⁵/5040 relative).
        let p2 = if x < 1e-2 {
            h * h * (0.5 - x / 6.0 + x * x / 24.0 - x * x * x / 120.0 + x * x * x * x / 720.0)
        } else {
            (h - p1) / c
        };
        Self { c, h, e, p1, p2 }
    }

    /// Φ(h) δ: the homogeneous solution (u = 0) after h.
    fn phi(&self, d: &[f64; 3]) -> [f64; 3] {
        [
            d[0] + d[1] * self.h + d[2] * self.p2,
            d[1] + d[2] * self.p1,
            d[2] * self.e,
        ]
    }

    /// The state after h with the input u (+ offset) held: a_y relaxes to u.
    fn step(&self, x: &[f64; 3], u: f64) -> [f64; 3] {
        let p = self.phi(&[x[0], x[1], x[2] - u]);
        let h = self.h;
        [p[0] + u * h * h / 2.0, p[1] + u * h, p[2] + u]
    }
}

/// The last coefficients computed, reused while c and h repeat (1 kHz pieces all have the same
/// length up to the rounding of their end times; 1e-13 s of it changes e by ~c·1e-13).
#[derive(Debug, Clone, Copy, Default)]
struct CoefficientCache {
    last: Option<StepCoefficients>,
}

impl CoefficientCache {
    fn get(&mut self, c: f64, h: f64) -> StepCoefficients {
        match self.last {
            Some(k) if k.c == c && (k.h - h).abs() <= 1e-13 => StepCoefficients { h, ..k },
            _ => {
                let k = StepCoefficients::new(c, h);
                self.last = Some(k);
                k
            }
        }
    }
}

/// The model's parameters: a_y' = c (u + u_offset − a_y), c > 0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct FirstOrderModel {
    pub(crate) c: f64,
    pub(crate) u_offset: f64,
}

/// Integrates the model exactly from `start` at `t0_s` to `t1_s`, one closed-form step per
/// command piece (the commands are piecewise constant).
pub(crate) fn propagate_exact(
    model: FirstOrderModel,
    start: VerticalState,
    t0_s: f64,
    t1_s: f64,
    commands: &CommandHistory,
) -> VerticalState {
    let mut cache = CoefficientCache::default();
    let mut x = to_array(&start);
    for_each_piece(commands, t0_s, t1_s, |t0, t1, u| {
        x = cache.get(model.c, t1 - t0).step(&x, u + model.u_offset);
    });
    from_array(&x)
}

/// Calls `f(t0, t1, u)` for each piece of [t0_s, t1_s] over which the command u is constant.
fn for_each_piece(
    commands: &CommandHistory,
    t0_s: f64,
    t1_s: f64,
    mut f: impl FnMut(f64, f64, f64),
) {
    let list = &commands.commands;
    let mut i = commands.count_at_or_before(t0_s);
    let mut u = if i == 0 { 0.0 } else { list[i - 1].1 };
    let mut t = t0_s;
    while t < t1_s {
        let piece_end = if i < list.len() && list[i].0 < t1_s {
            list[i].0
        } else {
            t1_s
        };
        f(t, piece_end, u);
        t = piece_end;
        if i < list.len() && list[i].0 <= t {
            u = list[i].1;
            i += 1;
        }
    }
}

/// Beyond this model-vs-sample difference the trajectory restarts at the sample: the Smith
/// form subtracts m from y, and a far-drifted m would cost digits.
const MAX_DRIFT: [f64; 3] = [1e4, 1e3, 1e3];

/// m at a point of the trajectory, and the command of the piece that ends there (the first
/// point has none).
#[derive(Debug, Clone, Copy)]
struct TrajectoryPoint {
    m: [f64; 3],
    piece_command: f64,
}

/// The open-loop trajectory m of one [`FirstOrderModel`] and the Smith-form forecast on it.
/// A point sits at its start (a sample) and at every command change after it, so between
/// consecutive points the command is constant and m is exact at any time inside them. Where
/// the points sit depends on the samples and the commands only, never on when forecasts are
/// asked: every answer is the same whatever was asked before (docs/design.md, "Estimation").
#[derive(Debug, Clone, Default)]
pub(crate) struct SmithForecast {
    model: Option<FirstOrderModel>,
    points: VecDeque<(f64, TrajectoryPoint)>,
}

impl SmithForecast {
    /// A command for `t_s` arrived: m after `t_s` was built with what it replaces (or holds).
    pub(crate) fn on_command(&mut self, t_s: f64) {
        if !t_s.is_finite() {
            return;
        }
        while self.points.back().is_some_and(|&(t, _)| t > t_s) {
            self.points.pop_back();
        }
    }

    /// A new sample `y` at `s` (samples only get newer): m before it is never needed again,
    /// and m starts afresh from it when the model changed or m drifted far from it.
    pub(crate) fn on_sample(
        &mut self,
        model: FirstOrderModel,
        s: f64,
        y: VerticalState,
        commands: &CommandHistory,
    ) {
        while self.points.len() >= 2 && self.points[1].0 <= s {
            self.points.pop_front();
        }
        self.start_unless_near(model, s, &to_array(&y), commands);
    }

    /// m at `s`, starting m afresh at the sample `y` there when the model changed, `s` is
    /// before m's start, or m drifted beyond [`MAX_DRIFT`] from `y`.
    fn start_unless_near(
        &mut self,
        model: FirstOrderModel,
        s: f64,
        y: &[f64; 3],
        commands: &CommandHistory,
    ) -> [f64; 3] {
        let m_s = if self.model == Some(model) {
            self.m_at(model, s, commands)
        } else {
            None
        };
        let near = m_s.filter(|m| {
            (0..3).all(|i| {
                let d = (y[i] - m[i]).abs();
                d <= MAX_DRIFT[i]
            })
        });
        if let Some(m) = near {
            return m;
        }
        self.model = Some(model);
        self.points.clear();
        let first = TrajectoryPoint {
            m: *y,
            piece_command: f64::NAN,
        };
        self.points.push_back((s, first));
        *y
    }

    /// m at `t_s`, with a point added at each command change up to it; None before m's start.
    fn m_at(
        &mut self,
        model: FirstOrderModel,
        t_s: f64,
        commands: &CommandHistory,
    ) -> Option<[f64; 3]> {
        self.extend_to(model, t_s, commands);
        let i = count_at_or_before(&self.points, t_s);
        let (t0, TrajectoryPoint { m: m0, .. }) = *self.points.get(i.checked_sub(1)?)?;
        if t0 == t_s {
            return Some(m0);
        }
        let u = match self.points.get(i) {
            Some((_, next)) => next.piece_command,
            None => commands.at(t0),
        };
        Some(StepCoefficients::new(model.c, t_s - t0).step(&m0, u + model.u_offset))
    }

    /// Adds a point at each command change after m's last point, up to `t_s`.
    fn extend_to(&mut self, model: FirstOrderModel, t_s: f64, commands: &CommandHistory) {
        let Some(&(mut t, TrajectoryPoint { mut m, .. })) = self.points.back() else {
            return;
        };
        let list = &commands.commands;
        let mut i = commands.count_at_or_before(t);
        let mut u = if i == 0 { 0.0 } else { list[i - 1].1 };
        while i < list.len() && list[i].0 <= t_s {
            let (t1, next) = list[i];
            if t1 > t {
                m = StepCoefficients::new(model.c, t1 - t).step(&m, u + model.u_offset);
                let point = TrajectoryPoint {
                    m,
                    piece_command: u,
                };
                self.points.push_back((t1, point));
                t = t1;
            }
            u = next;
            i += 1;
        }
    }

    /// The model's state at `end_s` from the sample `y` at `s` (end_s ≥ s), in Smith form.
    pub(crate) fn forecast(
        &mut self,
        model: FirstOrderModel,
        s: f64,
        y: VerticalState,
        end_s: f64,
        commands: &CommandHistory,
    ) -> VerticalState {
        let y = to_array(&y);
        let m_s = self.start_unless_near(model, s, &y, commands);
        let Some(m_end) = self.m_at(model, end_s, commands) else {
            return from_array(&y);
        };
        let delta = [y[0] - m_s[0], y[1] - m_s[1], y[2] - m_s[2]];
        let correction = StepCoefficients::new(model.c, end_s - s).phi(&delta);
        from_array(&[
            m_end[0] + correction[0],
            m_end[1] + correction[1],
            m_end[2] + correction[2],
        ])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimate::stream::integrate_accel_model;

    fn state(h: f64, v: f64, a: f64) -> VerticalState {
        VerticalState {
            altitude_m: h,
            climb_m_s: v,
            accel_m_s2: a,
        }
    }

    fn close(a: &VerticalState, b: &VerticalState, tol: f64) -> bool {
        (a.altitude_m - b.altitude_m).abs() <= tol
            && (a.climb_m_s - b.climb_m_s).abs() <= tol
            && (a.accel_m_s2 - b.accel_m_s2).abs() <= tol
    }

    /// The closed form against fine RK4 on a single constant command, small and large c h.
    #[test]
    fn exact_step_matches_fine_rk4() {
        let mut commands = CommandHistory::new();
        commands.push(0.0, 1.7);
        for (c, span) in [(2.0, 0.4), (0.2, 0.003), (20.0, 1.5), (0.2, 2.6)] {
            let model = FirstOrderModel { c, u_offset: -0.3 };
            let x0 = state(100.0, -2.0, 0.5);
            let exact = propagate_exact(model, x0, 0.0, span, &commands);
            let rk4 =
                integrate_accel_model(x0, 0.0, span, 1e-4, &commands, |u, a| c * (u - 0.3 - a));
            assert!(close(&exact, &rk4, 1e-10), "c {c}: {exact:?} vs {rk4:?}");
        }
    }

    /// A 1 kHz command, a sliding start and end (the offline pattern), a delay that jumps, a
    /// command rewrite, a query back in time and the adaptive model changing: the Smith form
    /// equals the direct exact integration to 1e-9 throughout.
    #[test]
    fn smith_form_equals_full_re_integration() {
        let mut commands = CommandHistory::new();
        let mut forecast = SmithForecast::default();
        let mut model = FirstOrderModel {
            c: 2.0,
            u_offset: 0.0,
        };
        let sample = |t: f64| state(8000.0 + 3.0 * t, (0.7 * t).sin(), (1.3 * t).cos());
        let mut worst: f64 = 0.0;
        for k in 0..5000 {
            let now = k as f64 * 0.001;
            let u = 3.0 * (0.25 * now).sin() + if k % 700 < 350 { 1.0 } else { -1.0 };
            commands.push(now, u);
            forecast.on_command(now);
            if k == 3000 {
                model = FirstOrderModel {
                    c: 1.1,
                    u_offset: 0.05,
                };
            }
            let delay = if (k / 500) % 2 == 0 { 0.3 } else { 0.55 };
            let s = ((now - delay).max(0.0) * 1000.0).round() / 1000.0;
            let y = sample(s);
            let fast = forecast.forecast(model, s, y, now, &commands);
            let direct = propagate_exact(model, y, s, now, &commands);
            worst = worst.max(
                (fast.altitude_m - direct.altitude_m)
                    .abs()
                    .max((fast.climb_m_s - direct.climb_m_s).abs())
                    .max((fast.accel_m_s2 - direct.accel_m_s2).abs()),
            );
            if k == 4000 {
                // The schedule is corrected from 3.9 s on, then a query 50 ms back in time.
                commands.push(3.9, -2.0);
                forecast.on_command(3.9);
                let back = now - 0.05;
                let fast = forecast.forecast(model, s.min(back), y, back, &commands);
                let direct = propagate_exact(model, y, s.min(back), back, &commands);
                assert!(close(&fast, &direct, 1e-9), "{fast:?} vs {direct:?}");
            }
        }
        assert!(worst < 1e-9, "worst difference {worst}");
    }
}
