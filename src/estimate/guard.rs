//! The per-state hindcast guard: "a predictor that cannot help must not harm". It runs the
//! guarded predictor beside candidates (the causal baselines, and always the held newest
//! sample); each time a delayed sample arrives, every answer each of them gave since the
//! previous sample's vehicle time is scored against the two samples interpolated, and per
//! state the candidate with the clearly lowest error over a short and a long memory is shown
//! (docs/design.md, "Estimation"). Causal: it uses only samples that arrived.

// Per-state loops index several arrays by state.
#![allow(clippy::needless_range_loop)]

use std::collections::VecDeque;

use super::stream::{lerp_state, to_array};
use super::{Predictor, PredictorDiagnostics, PredictorKind, VerticalState};

/// A baseline replaces the shown candidate of a state once its averaged squared error is below
/// this fraction of the shown one's over both memories (switching on noise costs more than
/// either choice); the guarded predictor, the default, returns once it is better over either.
pub const TRUST_MARGIN: f64 = 0.7;

/// Averaging times of the short and the long error average `build` guards with, s: the short
/// one reacts within a manoeuvre, the long one asks a baseline to help on the whole. (Chosen
/// on the ArduCopter log and the 20 Hz plant of the tests; 10 s / 300 s kept a baseline on
/// the plant for 50 s.)
pub const GUARD_MEMORY_S: (f64, f64) = (2.0, 20.0);

/// Answers closer than this are not all scored (a 1 kHz ground station would score a thousand
/// a second of every candidate: the cost of the guard, not of the predictor), s.
const SCORED_ANSWER_SPACING_S: f64 = 0.01;

/// The held newest sample, the guarded predictor and at most this many more candidates.
const MAX_CANDIDATES: usize = 8;
/// Candidate 0 is the held newest sample (what the raw stream shows), 1 the guarded predictor.
const HELD: usize = 0;
const GUARDED: usize = 1;

/// What every candidate answered at one query instant.
#[derive(Debug, Clone, Copy)]
struct Answers {
    t_s: f64,
    values: [[f64; 3]; MAX_CANDIDATES],
}

/// The per-state hindcast guard around the default predictor (see the module docs).
pub struct HindcastGuard {
    /// The guarded predictor first, then the other candidates (the held sample is implicit).
    predictors: Vec<Box<dyn Predictor>>,
    /// The newest sample (what the raw stream shows).
    newest: Option<(f64, VerticalState)>,
    answers: VecDeque<Answers>,
    /// Exponentially weighted sums of squared errors [memory][state][candidate] and of the
    /// weights [memory] (the average is their ratio: no prior value dominates it).
    error_sums: [[[f64; MAX_CANDIDATES]; 3]; 2],
    weight_sums: [f64; 2],
    memory_s: [f64; 2],
    /// The last weight dt and its decay factors exp(−dt/memory) (queries are mostly regular).
    decay: (f64, [f64; 2]),
    /// Query time of the last answer scored.
    last_scored_s: Option<f64>,
    /// Per state: the candidate shown.
    shown: [usize; 3],
    /// Queries answered, and per state and candidate how many showed it.
    queries: u64,
    shown_queries: [[u64; MAX_CANDIDATES]; 3],
}

impl HindcastGuard {
    /// Guards `inner` with the held newest sample alone; `short_s`, `long_s`: the averaging
    /// times of the two error averages.
    pub fn new(inner: Box<dyn Predictor>, short_s: f64, long_s: f64) -> Self {
        Self::with_candidates(inner, Vec::new(), short_s, long_s)
    }

    /// Guards `inner` with the held newest sample and `others` (at most six more).
    pub fn with_candidates(
        inner: Box<dyn Predictor>,
        others: Vec<Box<dyn Predictor>>,
        short_s: f64,
        long_s: f64,
    ) -> Self {
        let mut predictors = vec![inner];
        predictors.extend(others.into_iter().take(MAX_CANDIDATES - 2));
        Self {
            predictors,
            newest: None,
            answers: VecDeque::new(),
            error_sums: [[[0.0; MAX_CANDIDATES]; 3]; 2],
            weight_sums: [0.0; 2],
            memory_s: [short_s, long_s].map(|m| m.max(1e-3)),
            decay: (0.0, [1.0; 2]),
            last_scored_s: None,
            // (the guarded predictor starts from the held sample itself, if it is `learned`)
            shown: [GUARDED; 3],
            queries: 0,
            shown_queries: [[0; MAX_CANDIDATES]; 3],
        }
    }

    fn candidates(&self) -> usize {
        self.predictors.len() + 1
    }

    /// The predictor candidate `c` stands for.
    fn kind_of(&self, c: usize) -> PredictorKind {
        match c {
            HELD => PredictorKind::None,
            _ => self.predictors[c - 1].kind(),
        }
    }

    /// Per state (H, V_y, a_y): the fraction of queries that showed the raw delayed value.
    pub fn held_fraction(&self) -> [f64; 3] {
        let q = self.queries.max(1) as f64;
        std::array::from_fn(|j| self.shown_queries[j][HELD] as f64 / q)
    }

    /// Per candidate: its kind and, per state, the fraction of queries that showed it.
    pub fn shown_fractions(&self) -> Vec<(PredictorKind, [f64; 3])> {
        let q = self.queries.max(1) as f64;
        (0..self.candidates())
            .map(|c| {
                let share = std::array::from_fn(|j| self.shown_queries[j][c] as f64 / q);
                (self.kind_of(c), share)
            })
            .collect()
    }

    /// Scores every answer given since the previous sample against the truth the ground now
    /// knows there: the two newest samples, linearly interpolated (as the scoring does).
    fn hindcast(&mut self, s: f64, actual: &VerticalState) {
        let Some((s_prev, prev)) = self.newest else {
            self.answers.clear();
            return;
        };
        let n = self.candidates();
        while let Some(answers) = self.answers.front().copied() {
            if answers.t_s > s {
                break;
            }
            self.answers.pop_front();
            if answers.t_s < s_prev {
                continue;
            }
            let w = if s > s_prev {
                (answers.t_s - s_prev) / (s - s_prev)
            } else {
                1.0
            };
            let truth = to_array(&lerp_state(&prev, actual, w));
            // Each answer weighs the time since the one before (dense queries do not count
            // more than sparse ones).
            let dt = self.last_scored_s.map_or(0.0, |last| answers.t_s - last);
            self.last_scored_s = Some(answers.t_s);
            let dt = dt.max(0.0);
            if dt != self.decay.0 {
                self.decay = (dt, self.memory_s.map(|m| (-dt / m).exp()));
            }
            for m in 0..2 {
                let decay = self.decay.1[m];
                self.weight_sums[m] = self.weight_sums[m] * decay + dt;
                for j in 0..3 {
                    for c in 0..n {
                        let e = answers.values[c][j] - truth[j];
                        let e2 = if e.is_finite() { e * e } else { f64::INFINITY };
                        let sum = &mut self.error_sums[m][j][c];
                        *sum = *sum * decay + dt * e2;
                    }
                }
            }
        }
        for j in 0..3 {
            self.shown[j] = self.choose(j);
        }
    }

    /// The candidate to show on state `j`: the shown one, unless a baseline's error is below
    /// [`TRUST_MARGIN`] of it over both memories or the guarded predictor's is below it over
    /// either (then the one of those lowest over the long memory).
    fn choose(&self, j: usize) -> usize {
        if self.weight_sums.iter().any(|&w| w <= 0.0) {
            return self.shown[j];
        }
        let sums = |c: usize| [self.error_sums[0][j][c], self.error_sums[1][j][c]];
        let current = sums(self.shown[j]);
        (0..self.candidates())
            .filter(|&c| {
                let e = sums(c);
                if c == GUARDED {
                    e[0] < current[0] || e[1] < current[1]
                } else {
                    e[0] < TRUST_MARGIN * current[0] && e[1] < TRUST_MARGIN * current[1]
                }
            })
            .min_by(|&a, &b| sums(a)[1].total_cmp(&sums(b)[1]))
            .unwrap_or(self.shown[j])
    }
}

impl Predictor for HindcastGuard {
    fn kind(&self) -> PredictorKind {
        self.predictors[0].kind()
    }

    fn on_command(&mut self, t_s: f64, accel_cmd_m_s2: f64) {
        for p in &mut self.predictors {
            p.on_command(t_s, accel_cmd_m_s2);
        }
    }

    fn on_setpoint(&mut self, t_s: f64, setpoint: super::Setpoint) {
        for p in &mut self.predictors {
            p.on_setpoint(t_s, setpoint);
        }
    }

    fn on_sample(&mut self, sample_time_s: f64, sample: VerticalState) {
        if self.newest.is_some_and(|(t, _)| sample_time_s <= t) {
            return;
        }
        self.hindcast(sample_time_s, &sample);
        self.newest = Some((sample_time_s, sample));
        for p in &mut self.predictors {
            p.on_sample(sample_time_s, sample);
        }
    }

    fn on_truth(&mut self, t_s: f64, truth: VerticalState) {
        for p in &mut self.predictors {
            p.on_truth(t_s, truth);
        }
    }

    fn predict(&mut self, now_s: f64) -> VerticalState {
        let Some((_, held)) = self.newest else {
            return self.predictors[0].predict(now_s);
        };
        // Every candidate answers for scoring at most every `SCORED_ANSWER_SPACING_S`; between,
        // only the guarded predictor (always: it may learn from being asked) and those shown.
        let scored = self
            .answers
            .back()
            .is_none_or(|a| now_s - a.t_s >= SCORED_ANSWER_SPACING_S);
        let mut values = [[f64::NAN; 3]; MAX_CANDIDATES];
        values[HELD] = to_array(&held);
        for (c, p) in self.predictors.iter_mut().enumerate() {
            if scored || c + 1 == GUARDED || self.shown.contains(&(c + 1)) {
                values[c + 1] = to_array(&p.predict(now_s));
            }
        }
        if scored {
            self.answers.push_back(Answers { t_s: now_s, values });
        }
        self.queries += 1;
        let out: [f64; 3] = std::array::from_fn(|j| {
            let c = self.shown[j];
            let c = if values[c][j].is_finite() { c } else { HELD };
            self.shown_queries[j][c] += 1;
            values[c][j]
        });
        VerticalState {
            altitude_m: out[0],
            climb_m_s: out[1],
            accel_m_s2: out[2],
        }
    }

    fn diagnostics(&self) -> PredictorDiagnostics {
        let inner = self.predictors[0].diagnostics();
        let shown = self.shown.map(|c| self.kind_of(c));
        PredictorDiagnostics {
            fallback: self.shown.iter().any(|&c| c != GUARDED) || inner.fallback,
            shown: Some(shown),
            ..inner
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimate::{EstimatorConfig, build};

    /// Predicts the newest sample plus a fixed bias on H: worse than holding, always.
    struct Biased(Option<VerticalState>, f64);

    impl Predictor for Biased {
        fn kind(&self) -> PredictorKind {
            PredictorKind::Rbf
        }
        fn on_command(&mut self, _: f64, _: f64) {}
        fn on_sample(&mut self, _: f64, s: VerticalState) {
            self.0 = Some(s);
        }
        fn predict(&mut self, _: f64) -> VerticalState {
            let s = self.0.unwrap_or_default();
            VerticalState {
                altitude_m: s.altitude_m + self.1,
                ..s
            }
        }
    }

    /// Truth H = t (1 m/s), V_y = 1, samples every 0.5 s arriving 0.5 s late, queries at
    /// 20 Hz for 20 s; returns the last answer and the guard.
    fn fly(mut g: HindcastGuard) -> (VerticalState, HindcastGuard) {
        let truth = |t: f64| VerticalState {
            altitude_m: t,
            climb_m_s: 1.0,
            accel_m_s2: 0.0,
        };
        let mut last = VerticalState::default();
        for k in 0..400 {
            let t = k as f64 * 0.05;
            if k % 10 == 0 && t >= 0.5 {
                g.on_command(t, 0.0);
                g.on_sample(t - 0.5, truth(t - 0.5));
            }
            last = g.predict(t);
        }
        (last, g)
    }

    #[test]
    fn a_harmful_state_falls_back_to_the_delayed_value_and_a_helpful_one_stays() {
        // The bias of +5 m on H is worse than a 0.5 s-old sample (0.5 m behind); V_y is
        // predicted exactly by both.
        let (last, g) = fly(HindcastGuard::new(Box::new(Biased(None, 5.0)), 2.0, 20.0));
        let t_end: f64 = 399.0 * 0.05;
        let newest = ((t_end - 0.5) * 2.0).floor() / 2.0;
        assert_eq!(last.altitude_m, newest, "H shows the held sample");
        assert_eq!(last.climb_m_s, 1.0);
        let held = g.held_fraction();
        assert!(held[0] > 0.9, "{held:?}");
        assert!(g.diagnostics().fallback);
        assert_eq!(g.diagnostics().shown.unwrap()[0], PredictorKind::None);
    }

    /// On a constant climb `cv` is exact: the guard shows it on H instead of a predictor a
    /// little better than holding (a bias of 0.3 m against the held sample's 0.5 m lag).
    #[test]
    fn the_best_candidate_is_shown_per_state() {
        let cfg = EstimatorConfig::default();
        let x0 = VerticalState::default();
        let cv = build(PredictorKind::Cv, &cfg, x0, 0.6).unwrap();
        let g = HindcastGuard::with_candidates(
            Box::new(Biased(None, 0.3)),
            vec![cv],
            GUARD_MEMORY_S.0,
            GUARD_MEMORY_S.1,
        );
        let (last, g) = fly(g);
        assert!(
            (last.altitude_m - 399.0 * 0.05).abs() < 1e-9,
            "H {} is cv's exact answer",
            last.altitude_m
        );
        let shown = g.diagnostics().shown.unwrap();
        assert_eq!(shown[0], PredictorKind::Cv, "{shown:?}");
        assert!(g.diagnostics().fallback, "a baseline is shown on H");
        let fractions = g.shown_fractions();
        assert_eq!(fractions[2].0, PredictorKind::Cv);
        assert!(fractions[2].1[0] > 0.8, "{fractions:?}");
    }
}
