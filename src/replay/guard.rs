//! A per-state hindcast guard around a predictor: "a predictor that cannot help must not
//! harm". Each time a delayed sample arrives, every answer the predictor showed since the
//! previous sample's vehicle time is scored against the two samples interpolated, and so is
//! what the raw delayed stream showed then; per state, the predictor's answer is shown only
//! while its error is clearly lower over a short and a long memory. Causal: it uses only
//! samples that arrived.

// Per-state loops index several arrays by state.
#![allow(clippy::needless_range_loop)]

use std::collections::VecDeque;

use crate::estimate::{Predictor, PredictorDiagnostics, PredictorKind, VerticalState};

/// The predictor is trusted again once its recent squared error is below this fraction of the
/// raw stream's, and distrusted once above its inverse.
pub const TRUST_MARGIN: f64 = 0.7;

fn components(s: &VerticalState) -> [f64; 3] {
    [s.altitude_m, s.climb_m_s, s.accel_m_s2]
}

/// What the ground side showed at one query instant.
#[derive(Debug, Clone, Copy)]
struct Shown {
    t_s: f64,
    predicted: [f64; 3],
    held: [f64; 3],
}

pub struct HindcastGuard {
    inner: Box<dyn Predictor>,
    /// The newest sample (what the raw stream shows).
    newest: Option<(f64, VerticalState)>,
    shown: VecDeque<Shown>,
    /// Exponentially averaged squared errors, [memory][state][predictor, held], over a short
    /// memory (reacts within a manoeuvre) and a long one (the predictor must also help on the
    /// whole): it is shown only while better on both.
    mse: [[[f64; 2]; 3]; 2],
    /// Averaging times of the short and the long average, s.
    memory_s: [f64; 2],
    /// Query time of the last answer scored.
    last_scored_s: Option<f64>,
    /// Per state: is the predictor's answer shown (else the newest sample's)?
    trusted: [bool; 3],
    /// Queries answered, and per state how many showed the held value.
    queries: u64,
    held_queries: [u64; 3],
}

impl HindcastGuard {
    /// `short_s`, `long_s`: the averaging times of the two error averages.
    pub fn new(inner: Box<dyn Predictor>, short_s: f64, long_s: f64) -> Self {
        Self {
            inner,
            newest: None,
            shown: VecDeque::new(),
            mse: [[[f64::NAN; 2]; 3]; 2],
            memory_s: [short_s, long_s].map(|m| m.max(1e-3)),
            last_scored_s: None,
            // Until a hindcast says otherwise, the raw stream (which cannot harm).
            trusted: [false; 3],
            queries: 0,
            held_queries: [0; 3],
        }
    }

    /// Per state (H, V_y, a_y): the fraction of queries that showed the raw delayed value.
    pub fn held_fraction(&self) -> [f64; 3] {
        let q = self.queries.max(1) as f64;
        self.held_queries.map(|n| n as f64 / q)
    }

    /// Scores every answer shown since the previous sample against the truth the ground now
    /// knows there: the two newest samples, linearly interpolated (as the scoring does).
    fn hindcast(&mut self, s: f64, actual: &VerticalState) {
        let Some((s_prev, prev)) = self.newest else {
            self.shown.clear();
            return;
        };
        let (x0, x1) = (components(&prev), components(actual));
        while let Some(shown) = self.shown.front().copied() {
            if shown.t_s > s {
                break;
            }
            self.shown.pop_front();
            if shown.t_s < s_prev {
                continue;
            }
            let w = if s > s_prev {
                (shown.t_s - s_prev) / (s - s_prev)
            } else {
                1.0
            };
            let dt = match self.last_scored_s {
                Some(last) => (shown.t_s - last).max(0.0),
                None => 0.0,
            };
            self.last_scored_s = Some(shown.t_s);
            let alpha = self.memory_s.map(|m| (dt / m).min(1.0));
            for j in 0..3 {
                let truth = x0[j] + (x1[j] - x0[j]) * w;
                let errors = [shown.predicted[j] - truth, shown.held[j] - truth];
                for (mse, a) in self.mse.iter_mut().zip(alpha) {
                    for (m, e) in mse[j].iter_mut().zip(errors) {
                        let e2 = if e.is_finite() { e * e } else { f64::INFINITY };
                        *m = if m.is_nan() { e2 } else { *m + a * (e2 - *m) };
                    }
                }
                // Hysteresis: switching on noise costs more than either choice.
                let ratio = if self.trusted[j] {
                    1.0 / TRUST_MARGIN
                } else {
                    TRUST_MARGIN
                };
                self.trusted[j] = self.mse.iter().all(|m| m[j][0] < ratio * m[j][1]);
            }
        }
    }
}

impl Predictor for HindcastGuard {
    fn kind(&self) -> PredictorKind {
        self.inner.kind()
    }

    fn on_command(&mut self, t_s: f64, accel_cmd_m_s2: f64) {
        self.inner.on_command(t_s, accel_cmd_m_s2);
    }

    fn on_sample(&mut self, sample_time_s: f64, sample: VerticalState) {
        if self.newest.is_some_and(|(t, _)| sample_time_s <= t) {
            return;
        }
        self.hindcast(sample_time_s, &sample);
        self.newest = Some((sample_time_s, sample));
        self.inner.on_sample(sample_time_s, sample);
    }

    fn on_truth(&mut self, t_s: f64, truth: VerticalState) {
        self.inner.on_truth(t_s, truth);
    }

    fn predict(&mut self, now_s: f64) -> VerticalState {
        let predicted = self.inner.predict(now_s);
        let Some((_, held)) = self.newest else {
            return predicted;
        };
        let (p, h) = (components(&predicted), components(&held));
        self.shown.push_back(Shown {
            t_s: now_s,
            predicted: p,
            held: h,
        });
        self.queries += 1;
        let mut out = [0.0; 3];
        for j in 0..3 {
            out[j] = if self.trusted[j] && p[j].is_finite() {
                p[j]
            } else {
                self.held_queries[j] += 1;
                h[j]
            };
        }
        VerticalState {
            altitude_m: out[0],
            climb_m_s: out[1],
            accel_m_s2: out[2],
        }
    }

    fn diagnostics(&self) -> PredictorDiagnostics {
        let inner = self.inner.diagnostics();
        PredictorDiagnostics {
            fallback: inner.fallback || self.trusted.iter().any(|t| !t),
            ..inner
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Predicts the newest sample plus a fixed bias: worse than holding, always.
    struct Biased(Option<VerticalState>);

    impl Predictor for Biased {
        fn kind(&self) -> PredictorKind {
            PredictorKind::Cv
        }
        fn on_command(&mut self, _: f64, _: f64) {}
        fn on_sample(&mut self, _: f64, s: VerticalState) {
            self.0 = Some(s);
        }
        fn predict(&mut self, _: f64) -> VerticalState {
            let s = self.0.unwrap_or_default();
            VerticalState {
                altitude_m: s.altitude_m + 5.0,
                ..s
            }
        }
    }

    #[test]
    fn a_harmful_state_falls_back_to_the_delayed_value_and_a_helpful_one_stays() {
        // Truth H = t (1 m/s), V_y = 1: the bias of +5 m on H is worse than a 0.5 s-old sample
        // (0.5 m behind); V_y is predicted exactly by both.
        let mut g = HindcastGuard::new(Box::new(Biased(None)), 2.0, 20.0);
        let truth = |t: f64| VerticalState {
            altitude_m: t,
            climb_m_s: 1.0,
            accel_m_s2: 0.0,
        };
        let mut last = VerticalState::default();
        for k in 0..400 {
            let t = k as f64 * 0.05;
            if k % 10 == 0 && t >= 0.5 {
                g.on_sample(t - 0.5, truth(t - 0.5));
            }
            last = g.predict(t);
        }
        let t_end: f64 = 399.0 * 0.05;
        let newest = truth(((t_end - 0.5) * 2.0).floor() / 2.0);
        assert_eq!(
            last.altitude_m, newest.altitude_m,
            "H shows the held sample"
        );
        assert_eq!(last.climb_m_s, 1.0);
        let held = g.held_fraction();
        assert!(held[0] > 0.9, "{held:?}");
        assert!(g.diagnostics().fallback);
    }
}
