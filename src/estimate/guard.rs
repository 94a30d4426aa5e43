//! The per-state hindcast guard: "a predictor that cannot help must not harm". It runs the
//! guarded predictor beside candidates (the causal baselines, and always the held newest
//! sample). They answer at the instants of a 10 ms grid of their own clock, not when the guard
//! is asked (what it shows then does not depend on when or how often it was asked before); each
//! time a delayed sample arrives, every answer given since the previous sample's vehicle time is
//! scored against the two samples interpolated. Per state it
//! then has two answers: the *switched* one (the candidate with the clearly lowest error over a
//! short and a long memory, which reacts within a manoeuvre) and the *combined* one (the
//! members weighted to the least error over a long memory, which wins where the noise of the
//! samples hides a lead from a switch); it shows the one of those two whose own answers scored
//! clearly better over that long memory, except for the first seconds of scores, when it shows
//! the guarded predictor blended with one other candidate, `ca` unless another is clearly
//! better ([`EARLY_BLEND_S`]; docs/design.md, "Estimation"), and from a fresh start to its
//! first score, `ca` or the guarded predictor, whichever erred less just before (on clean
//! samples `ca` there, and for the first [`CLEAN_DEBUT_CA_S`] of scores where it erred clearly
//! less). Where the switch shows the guarded predictor or `ca`, what is shown is their
//! least-error blend ([`HindcastGuard::ca_blend`]). Causal: it uses only samples that arrived.

// Per-state loops index several arrays by state and candidate.
#![allow(clippy::needless_range_loop)]

use std::collections::VecDeque;

use super::stream::{AnswerGrid, lerp_state, to_array};
use super::{Predictor, PredictorDiagnostics, PredictorKind, VerticalState};

/// The switch: a baseline replaces the shown candidate of a state once its averaged squared
/// error is below this fraction of the shown one's over both memories (switching on noise
/// costs more than either choice); the guarded predictor, the default, returns once it is
/// better over either. (0.95 switched on noise on the ArduCopter log's 2.7 Hz climb.)
pub const TRUST_MARGIN: f64 = 0.7;

/// Averaging times of the switch's short and long error averages `build` guards with, s: the
/// short one reacts within a manoeuvre, the long one asks a baseline to help on the whole.
/// (Chosen on the ArduCopter log and the 20 Hz plant of the tests; 10 s / 300 s kept a baseline
/// on the plant for 50 s.)
pub const GUARD_MEMORY_S: (f64, f64) = (2.0, 20.0);

/// Averaging time of the error covariance the combination's weights come from, and of the
/// score that decides between the switched and the combined answer, s. Six weights need many
/// samples: at the ArduCopter log's 2.7 Hz, 20 s gave a combination 2 % worse than `none` on
/// climb, 200 s one 2 % better; 400 s is no better.
pub const COMBINATION_MEMORY_S: f64 = 200.0;

/// The combined answer is not shown before this much vehicle time was scored, s: six weights
/// from fewer samples, or from an average still holding the guarded predictor's learning
/// transient, show worse than either (on a 60 s plant that `learned` identifies exactly, a_y
/// RMS 0.01 instead of under 0.001). The built-in vehicle's 100 s flights never reach it.
pub const COMBINATION_WARMUP_S: f64 = 100.0;

/// The combined answer replaces the switched one once its own error over the combination's
/// memory is below this fraction of the switched one's, and the other way round: a tie (both
/// showing the held sample) keeps the switch.
const COMBINATION_MARGIN: f64 = 0.99;

/// Diagonal loading of the error covariance, as a fraction of each member's own mean squared
/// error: keeps members that answer alike (`none` and `cv` on climb) from cancelling each
/// other's weights. (0.1 instead moves the ArduCopter a_y by 3 %, H and V_y by under 1 %.)
const COVARIANCE_LOADING: f64 = 0.01;

/// For this much scored vehicle time after the scores first start (at the start, or afresh
/// when the guarded predictor's model is first ready), the guard shows a blend of the guarded
/// predictor and the candidate that scored best beside it, weighted by the inverse of their
/// squared errors over the short memory, instead of the switch's pick, s. So few errors rank the
/// candidates badly, and that is when the errors are largest: the start of a flight, a model
/// just trained. Two forecasts whose ranking is unsure, averaged, cost less than the wrong
/// pick. Sixteen JSBSim exact-sensor flights replayed with eight link seeds each: default /
/// best baseline over 1.05 in 38 of 384 cells instead of 59, largest 1.68 instead of 2.15; the
/// built-in vehicle's V_y and a_y 0.6–2.3 % worse, H 1.7–3.1 % better (docs/results.md). 3 s
/// gave 44 cells, 7 s 37 and 10 s 37 with the built-in vehicle's a_y 4 % worse; every
/// candidate blended, 44 cells and a_y 3–10 % worse. Not after a later fresh start (a new
/// setpoint form restarts the model's warm-up): the flight is under way then, and against
/// noisy samples two scores so young weigh the forecasts nearly alike (tests/setpoints.rs,
/// a new form every 6 s: noisy altitude 1.026 of withholding the setpoints instead of 1.00).
pub const EARLY_BLEND_S: f64 = 5.0;

/// On clean samples ([`Predictor::samples_clean`]), for this much scored vehicle time after
/// the fresh start when the guarded predictor's model is first ready, a state whose `ca`
/// errors are below [`CLEAN_DEBUT_CA_MARGIN`] of the model's shows `ca` instead of the early
/// blend, s. A just-identified model's first forecasts at the delay's long ages are its worst,
/// and there the blend weighs it alike with `ca` (no answer that old was scored yet): in the
/// JSBSim exact-sensor flights the default lost to `ca` on, 30–80 % of the flight's excess
/// squared error sat in the first second of scores, where the young model mistook the start
/// of a climb. On exact samples `ca` extrapolates well; on noisy ones it amplifies the noise,
/// so they keep the blend. (32 exact flights × 8 link seeds: 19 → 11 of 768 cells over 1.05
/// of the best baseline, geometric mean 0.5–0.7 % better; 24 flights flown on other link
/// draws 22 → 15 of 576; 60 s flights 0 and 0 of 192; noisy flights, the built-in vehicle's
/// realistic flights and the ArduCopter log unchanged; built-in ideal sensors H 0–1 % worse.
/// `ca` whatever the scores: 9 and 9 cells, but the built-in vehicle's ideal a_y 5–84 %
/// worse; 1.5, 2 and 3 s gave 11, 12 and 12 cells, geometric means up to 1.7 % worse;
/// docs/results.md, "The model's debut on clean samples".)
pub const CLEAN_DEBUT_CA_S: f64 = 1.0;

/// How much lower `ca`'s young errors must be for [`CLEAN_DEBUT_CA_S`] to show it: a clear
/// lead, not the scatter of a few scores (1.0: 13 instead of 15 cells of the 576, but the
/// built-in vehicle's ideal V_y up to 7 % worse; 0.7: 1.5 %).
const CLEAN_DEBUT_CA_MARGIN: f64 = 0.5;

/// The held newest sample, the guarded predictor and at most this many more candidates.
const MAX_CANDIDATES: usize = 8;
/// Candidate 0 is the held newest sample (what the raw stream shows), 1 the guarded predictor.
const HELD: usize = 0;
const GUARDED: usize = 1;
/// The combination's weights before it has any: the guarded predictor alone.
const ONLY_GUARDED: [f64; MAX_CANDIDATES] = {
    let mut w = [0.0; MAX_CANDIDATES];
    w[GUARDED] = 1.0;
    w
};
/// Beyond the candidates, the answer slots of the switched and of the combined answer.
const SWITCHED: usize = MAX_CANDIDATES;
const COMBINED: usize = MAX_CANDIDATES + 1;
const SLOTS: usize = MAX_CANDIDATES + 2;

/// The memories: the switch's short and long ones, and the combination's.
const SHORT: usize = 0;
const LONG: usize = 1;
const COMBINATION: usize = 2;

/// The early blend averages its two members alike where the newest sample is more than this
/// many times older than any answer scored since the scores started: no error says how either
/// forecasts that far. (32 JSBSim exact-sensor flights × 8 link seeds: 23 → 19 of 768 cells
/// over 1.05; 8 flights flown afterwards, largest 1.65 → 1.39; built-in vehicle's V_y 0.4–0.7 %
/// and a_y 0.1–1.0 % worse; 2 gave 20 cells, 1.2 gave 23; docs/results.md.) On clean samples
/// it shows `ca` there instead ([`HindcastGuard::early_blend`]).
const UNSCORED_HORIZON_RATIO: f64 = 1.5;

/// On clean samples, while the scores are young, where the guarded predictor's answer departs
/// from `ca`'s by more than this many times the root of their mean squared errors summed,
/// `ca` is shown: the young model claims what no score of it vouches for (at a change of the
/// climb it has not yet been scored through), and on exact samples `ca` extrapolates well.
/// (64 JSBSim exact flights flown live × 8 link seeds, scored on the ground station's
/// window: 32 → 26 of 1536 cells over 1.05, geometric means a little better; the built-in
/// vehicle unchanged. 5 gave 25 cells but the built-in vehicle's ideal H 10–55 % worse;
/// docs/results.md.)
const UNVOUCHED_DEPARTURE: f64 = 10.0;

/// Which answer the guard shows, by how young its scores are (see [`HindcastGuard::phase`]).
#[derive(Debug, Clone, Copy)]
struct Phase {
    /// After a fresh start, before its first score.
    unscored: bool,
    /// The early blend ([`EARLY_BLEND_S`]).
    early: bool,
    /// Past it: the guarded predictor and `ca` blended where the switch shows either.
    ca_blended: bool,
    /// The first [`CLEAN_DEBUT_CA_S`] of the early blend, on clean samples.
    clean_debut: bool,
    /// The samples are clean ([`Predictor::samples_clean`]).
    clean: bool,
}

/// What every candidate, the switched and the combined answer gave at one instant of the
/// answer grid.
#[derive(Debug, Clone, Copy)]
struct Answers {
    t_s: f64,
    /// The age of the newest sample then (the answers' horizon).
    age_s: f64,
    values: [[f64; 3]; SLOTS],
}

/// The per-state hindcast guard around the default predictor (see the module docs).
pub struct HindcastGuard {
    /// The guarded predictor first, then the other candidates (the held sample is implicit).
    predictors: Vec<Box<dyn Predictor>>,
    /// The newest sample (what the raw stream shows).
    newest: Option<(f64, VerticalState)>,
    /// The answers scored are given on this grid, not when the guard is asked: what it shows
    /// does not depend on when or how often it is asked.
    grid: AnswerGrid,
    answers: VecDeque<Answers>,
    /// Exponentially weighted sums of squared errors [memory][state][slot] and of the weights
    /// [memory] (the average is their ratio: no prior value dominates it).
    error_sums: [[[f64; SLOTS]; 3]; 3],
    /// Over the combination's memory, per state, the weighted sums of the candidates' error
    /// products (their covariance times the weight sum; the diagonal is `error_sums`').
    error_products: [[[f64; MAX_CANDIDATES]; MAX_CANDIDATES]; 3],
    /// Over the switch's short and long memory, per state, the weighted sum of the products of
    /// the guarded predictor's and `ca`'s errors (their covariance times the weight sum; over
    /// the combination's memory it is in `error_products`).
    ca_products: [[f64; 3]; 2],
    weight_sums: [f64; 3],
    memory_s: [f64; 3],
    /// The last weight dt and its decay factors exp(−dt/memory) (queries are mostly regular).
    decay: (f64, [f64; 3]),
    /// Query time of the last answer scored, and the time scored so far.
    last_scored_s: Option<f64>,
    scored_s: f64,
    /// Per state: the candidate the switch shows, the combination's weights, and whether the
    /// combined answer is shown (instead of the switched one).
    switched: [usize; 3],
    weights: [[f64; MAX_CANDIDATES]; 3],
    combined: [bool; 3],
    /// Queries answered, and per state and candidate how many showed it (the combination
    /// counts for its heaviest member).
    queries: u64,
    shown_queries: [[u64; MAX_CANDIDATES]; 3],
    /// Whether the guarded predictor was warming up at the last sample.
    guarded_warming_up: bool,
    /// Times the scores started afresh.
    fresh_starts: u32,
    /// Per state, while the early blend is shown: its heavier member; between a fresh start and
    /// its first score, the candidate shown then.
    blended: [Option<usize>; 3],
    /// Per state, from a fresh start to its first score: the candidate shown (see
    /// [`Self::judge_afresh`]).
    until_scored: [usize; 3],
    /// The largest horizon of the answers scored since the scores started, s.
    max_scored_age_s: f64,
}

impl HindcastGuard {
    /// Guards `inner` with the held newest sample alone; `short_s`, `long_s`: the averaging
    /// times of the switch's two error averages.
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
            grid: AnswerGrid::default(),
            answers: VecDeque::new(),
            error_sums: [[[0.0; SLOTS]; 3]; 3],
            error_products: [[[0.0; MAX_CANDIDATES]; MAX_CANDIDATES]; 3],
            ca_products: [[0.0; 3]; 2],
            weight_sums: [0.0; 3],
            memory_s: [short_s, long_s, COMBINATION_MEMORY_S].map(|m| m.max(1e-3)),
            decay: (0.0, [1.0; 3]),
            last_scored_s: None,
            scored_s: 0.0,
            // (the guarded predictor starts from the held sample itself, if it is `learned`)
            switched: [GUARDED; 3],
            weights: [ONLY_GUARDED; 3],
            combined: [false; 3],
            queries: 0,
            shown_queries: [[0; MAX_CANDIDATES]; 3],
            guarded_warming_up: false,
            fresh_starts: 0,
            blended: [None; 3],
            until_scored: [GUARDED; 3],
            max_scored_age_s: 0.0,
        }
    }

    fn candidates(&self) -> usize {
        self.predictors.len() + 1
    }

    /// The `ca` candidate, if it is one.
    fn ca(&self) -> Option<usize> {
        (GUARDED + 1..self.candidates()).find(|&c| self.kind_of(c) == PredictorKind::Ca)
    }

    /// The predictor candidate `c` stands for.
    fn kind_of(&self, c: usize) -> PredictorKind {
        match c {
            HELD => PredictorKind::None,
            _ => self.predictors[c - 1].kind(),
        }
    }

    /// Per state: the candidate shown, or the heaviest member of the combination or of the
    /// early blend shown.
    fn shown(&self) -> [usize; 3] {
        std::array::from_fn(|j| {
            if let Some(member) = self.blended[j] {
                member
            } else if self.combined[j] {
                let w = &self.weights[j];
                (0..self.candidates())
                    .max_by(|&a, &b| w[a].total_cmp(&w[b]))
                    .unwrap_or(GUARDED)
            } else {
                self.switched[j]
            }
        })
    }

    /// Per state (H, V_y, a_y): the fraction of queries that showed the raw delayed value.
    pub fn held_fraction(&self) -> [f64; 3] {
        let q = self.queries.max(1) as f64;
        std::array::from_fn(|j| self.shown_queries[j][HELD] as f64 / q)
    }

    /// Per candidate: its kind and, per state, the fraction of queries that showed it (or
    /// showed a combination in which it weighed most).
    pub fn shown_fractions(&self) -> Vec<(PredictorKind, [f64; 3])> {
        let q = self.queries.max(1) as f64;
        (0..self.candidates())
            .map(|c| {
                let share = std::array::from_fn(|j| self.shown_queries[j][c] as f64 / q);
                (self.kind_of(c), share)
            })
            .collect()
    }

    /// Per state (H, V_y, a_y): the combination's weight of each candidate, in the order of
    /// [`Self::shown_fractions`], and whether the combination is what is shown.
    pub fn combination(&self) -> [(Vec<f64>, bool); 3] {
        std::array::from_fn(|j| {
            (
                self.weights[j][..self.candidates()].to_vec(),
                self.combined[j],
            )
        })
    }

    /// The guarded predictor's own model is ready: every score so far held its stand-in's
    /// errors and the start of the flight, when every candidate is worst, so all start anew
    /// with the guarded one shown (the switch then needs the same evidence against it as at
    /// any time). The answers not yet scored are the stand-in's too. (Sixteen JSBSim
    /// exact-sensor flights replayed with eight link seeds each: default / best baseline at
    /// most 1.71 instead of 3.84, docs/results.md.)
    ///
    /// Until the first of the fresh errors (a delay and a sample interval later) nothing weighs
    /// the ready model against the others; per state, `ca` is shown meanwhile where its errors
    /// over the short memory were no larger than the stand-in's, the guarded predictor
    /// elsewhere. (The just-ready model shown alone in that window cost the worst c172x cells
    /// most; `ca` always there ruined noisy telemetry, where the stand-in filters and `ca` does
    /// not. 24 JSBSim exact flights × 8 link seeds: 36 → 32 of 576 cells over 1.05; noisy
    /// unchanged; docs/results.md.) On clean samples ([`Predictor::samples_clean`]) `ca` is
    /// shown there whatever the stand-in's errors were: they say nothing of the model just
    /// ready, and on exact telemetry `ca` extrapolates well. (32 JSBSim exact flights flown
    /// live × 8 link seeds, scored on the ground station's window: 29 → 23 of 768 cells over
    /// 1.05; built-in vehicle and noisy telemetry unchanged; docs/results.md.)
    fn judge_afresh(&mut self) {
        self.fresh_starts += 1;
        let ca = self.ca();
        let clean = self.predictors[0].samples_clean();
        self.until_scored = std::array::from_fn(|j| {
            let e2 = |c: usize| self.error_sums[SHORT][j][c];
            match ca {
                Some(ca) if clean || e2(ca) <= e2(GUARDED) => ca,
                _ => GUARDED,
            }
        });
        self.answers.clear();
        self.last_scored_s = None;
        self.error_sums = [[[0.0; SLOTS]; 3]; 3];
        self.error_products = [[[0.0; MAX_CANDIDATES]; MAX_CANDIDATES]; 3];
        self.ca_products = [[0.0; 3]; 2];
        self.weight_sums = [0.0; 3];
        self.scored_s = 0.0;
        self.max_scored_age_s = 0.0;
        self.switched = [GUARDED; 3];
        self.combined = [false; 3];
        self.weights = [ONLY_GUARDED; 3];
    }

    /// Which answer the guard shows now, by how young its scores are.
    fn phase(&self) -> Phase {
        let clean = self.predictors[0].samples_clean();
        // (after a fresh start, before its first score)
        let unscored = self.fresh_starts > 0 && self.scored_s <= 0.0 && !self.guarded_warming_up;
        let early = self.fresh_starts <= 1
            && self.scored_s > 0.0
            && self.scored_s < EARLY_BLEND_S
            && !self.guarded_warming_up;
        Phase {
            unscored,
            early,
            ca_blended: self.scored_s >= EARLY_BLEND_S && !self.guarded_warming_up,
            clean_debut: early
                && self.fresh_starts == 1
                && self.scored_s < CLEAN_DEBUT_CA_S
                && clean,
            clean,
        }
    }

    /// The answers at `t_s` of every candidate (`all`, to be scored) or of those the guard may
    /// show then (the guarded predictor, the switch's pick, those blended or weighed in a
    /// combination shown), and the switched and combined answers.
    fn values_at(
        &mut self,
        t_s: f64,
        held: &VerticalState,
        all: bool,
        phase: &Phase,
    ) -> [[f64; 3]; SLOTS] {
        let ca = self.ca();
        let mut values = [[f64::NAN; 3]; SLOTS];
        values[HELD] = to_array(held);
        for (i, p) in self.predictors.iter_mut().enumerate() {
            let c = i + 1;
            let weighed = (0..3).any(|j| self.combined[j] && self.weights[j][c] > 0.0);
            let shown =
                self.switched.contains(&c) || phase.unscored && self.until_scored.contains(&c);
            let blended = phase.early || phase.ca_blended && Some(c) == ca;
            if all || weighed || c == GUARDED || shown || blended {
                values[c] = to_array(&p.predict(t_s));
            }
        }
        let n = self.candidates();
        for j in 0..3 {
            let c = self.switched[j];
            values[SWITCHED][j] = if values[c][j].is_finite() {
                values[c][j]
            } else {
                values[HELD][j]
            };
            if all || self.combined[j] {
                let w = &self.weights[j];
                let x: f64 = (0..n)
                    .filter(|&c| w[c] > 0.0)
                    .map(|c| w[c] * values[c][j])
                    .sum();
                values[COMBINED][j] = if x.is_finite() {
                    x
                } else {
                    values[SWITCHED][j]
                };
            }
        }
        values
    }

    /// Scores every answer given since the previous sample against the truth the ground now
    /// knows there: the two newest samples, linearly interpolated (as the scoring does).
    fn hindcast(&mut self, s: f64, actual: &VerticalState) {
        let Some((s_prev, prev)) = self.newest else {
            self.answers.clear();
            return;
        };
        let n = self.candidates();
        let ca = self.ca();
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
            self.max_scored_age_s = self.max_scored_age_s.max(answers.age_s);
            // Each answer weighs the time since the one before (dense queries do not count
            // more than sparse ones).
            let dt = self.last_scored_s.map_or(0.0, |last| answers.t_s - last);
            self.last_scored_s = Some(answers.t_s);
            let dt = dt.max(0.0);
            self.scored_s += dt;
            if dt != self.decay.0 {
                self.decay = (dt, self.memory_s.map(|m| (-dt / m).exp()));
            }
            for j in 0..3 {
                // A non-finite answer counts as an infinite squared error (that candidate is
                // never shown again) and as no error in the products (it gets no weight).
                let errors: [f64; SLOTS] = std::array::from_fn(|c| {
                    let e = answers.values[c][j] - truth[j];
                    if e.is_finite() { e } else { f64::NAN }
                });
                let slots = (0..n).chain([SWITCHED, COMBINED]);
                for m in 0..3 {
                    let decay = self.decay.1[m];
                    for c in slots.clone() {
                        let e = errors[c];
                        let e2 = if e.is_finite() { e * e } else { f64::INFINITY };
                        let sum = &mut self.error_sums[m][j][c];
                        *sum = *sum * decay + dt * e2;
                    }
                }
                if let Some(ca) = ca {
                    let (g, c) = (errors[GUARDED], errors[ca]);
                    let product = if g.is_finite() && c.is_finite() {
                        g * c
                    } else {
                        0.0
                    };
                    for m in [SHORT, LONG] {
                        let sum = &mut self.ca_products[m][j];
                        *sum = *sum * self.decay.1[m] + dt * product;
                    }
                }
                let decay = self.decay.1[COMBINATION];
                let e = errors.map(|e| if e.is_finite() { e } else { 0.0 });
                let products = &mut self.error_products[j];
                for a in 0..n {
                    for b in 0..=a {
                        products[a][b] = products[a][b] * decay + dt * e[a] * e[b];
                        products[b][a] = products[a][b];
                    }
                }
            }
            for m in 0..3 {
                self.weight_sums[m] = self.weight_sums[m] * self.decay.1[m] + dt;
            }
        }
        if self.weight_sums.iter().any(|&w| w <= 0.0) {
            return;
        }
        for j in 0..3 {
            self.switched[j] = self.choose(j);
            // (the weights cost a solve per sample: none before they may be shown)
            if self.scored_s >= COMBINATION_WARMUP_S {
                self.weights[j] = self.least_error_weights(j);
            }
            let score = &self.error_sums[COMBINATION][j];
            self.combined[j] = if self.scored_s < COMBINATION_WARMUP_S {
                false
            } else if self.combined[j] {
                score[SWITCHED] >= COMBINATION_MARGIN * score[COMBINED]
            } else {
                score[COMBINED] < COMBINATION_MARGIN * score[SWITCHED]
            };
        }
    }

    /// While the scores are young ([`EARLY_BLEND_S`]): on state `j`, the guarded predictor's
    /// answer and one other candidate's (not the held sample's: its error, large as it is,
    /// would still weigh), weighted by the inverse of their squared errors over the short
    /// memory, and the heavier of the two; `None` (the switch's pick) while either has no
    /// error to weigh by. The other is `ca` unless another candidate's error is below
    /// [`TRUST_MARGIN`] of `ca`'s: on so few errors the lowest is often luck, and `ca` is the
    /// one that extrapolates a smooth manoeuvre best (JSBSim exact, 16 flights × 8 link seeds:
    /// 22 of 384 cells over 1.05 instead of 27 with the lowest-error partner; `ca` always: 21,
    /// but the built-in vehicle's V_y 0.6–2.9 % worse instead of 0.4–1.4 %; docs/results.md).
    /// On `clean` samples the other is `ca` whatever the errors: a lead of another baseline
    /// over a few seconds of exact samples was luck there (JSBSim exact, windowed replays:
    /// 18 → 6 of 768 cells over 1.05 on the tuning set, 52 → 41 of 1536 on flights flown live;
    /// the built-in vehicle's ideal-sensor V_y 2–10 % worse, its model-based baselines being
    /// good partners there). Where the newest sample's age `age_s` exceeds the scored answers'
    /// horizons by more than [`UNSCORED_HORIZON_RATIO`], the two weigh alike, and on clean
    /// samples `ca` is shown (6 → 5 and 41 → 32 cells), as it is where the guarded answer
    /// departs from `ca`'s by more than [`UNVOUCHED_DEPARTURE`] (docs/results.md, "`ca` where
    /// the young model's answer is not vouched for").
    fn early_blend(
        &self,
        j: usize,
        values: &[[f64; 3]; SLOTS],
        age_s: f64,
        clean: bool,
    ) -> Option<(f64, usize)> {
        let e2 = |c: usize| self.error_sums[SHORT][j][c];
        let weighable = |c: usize| e2(c) > 0.0 && e2(c).is_finite() && values[c][j].is_finite();
        let best = (GUARDED + 1..self.candidates())
            .filter(|&c| weighable(c))
            .min_by(|&a, &b| e2(a).total_cmp(&e2(b)))?;
        let ca = self.ca().filter(|&c| weighable(c));
        let other = match ca {
            Some(ca) if clean || e2(best) >= TRUST_MARGIN * e2(ca) => ca,
            _ => best,
        };
        if !weighable(GUARDED) {
            return None;
        }
        let beyond = age_s > UNSCORED_HORIZON_RATIO * self.max_scored_age_s;
        if let Some(ca) = ca.filter(|&ca| clean && (beyond || self.unvouched(j, ca, values))) {
            return Some((values[ca][j], ca));
        }
        let (w_guarded, w_other) = if beyond {
            (1.0, 1.0)
        } else {
            (1.0 / e2(GUARDED), 1.0 / e2(other))
        };
        let blend =
            (w_guarded * values[GUARDED][j] + w_other * values[other][j]) / (w_guarded + w_other);
        let heavier = if w_guarded >= w_other { GUARDED } else { other };
        blend.is_finite().then_some((blend, heavier))
    }

    /// Whether the guarded predictor's answer on state `j` departs from `ca`'s (candidate
    /// `ca`) by more than [`UNVOUCHED_DEPARTURE`] times the root of their mean squared errors
    /// over the short memory, summed.
    fn unvouched(&self, j: usize, ca: usize, values: &[[f64; 3]; SLOTS]) -> bool {
        let weight = self.weight_sums[SHORT];
        let e2 = &self.error_sums[SHORT][j];
        let departure = values[GUARDED][j] - values[ca][j];
        weight > 0.0
            && departure * departure
                > UNVOUCHED_DEPARTURE * UNVOUCHED_DEPARTURE * (e2[GUARDED] + e2[ca]) / weight
    }

    /// Whether `ca` (candidate `ca`) answers state `j` and its squared error over the short
    /// memory is below [`CLEAN_DEBUT_CA_MARGIN`] of the guarded predictor's.
    fn ca_clearly_better(&self, j: usize, ca: usize, values: &[[f64; 3]; SLOTS]) -> bool {
        let e2 = &self.error_sums[SHORT][j];
        values[ca][j].is_finite() && e2[ca] <= CLEAN_DEBUT_CA_MARGIN * e2[GUARDED]
    }

    /// On state `j`, from [`EARLY_BLEND_S`] of scored time on (before, the early blend shows;
    /// after a later fresh start, the switch: so young a covariance weighs noisy forecasts
    /// badly, tests/setpoints.rs, a new setpoint form every 6 s: noisy altitude 1.013 of
    /// withholding the setpoints instead of 1.006), where the switch shows the guarded predictor
    /// or `ca`: the blend (1 − w)·guarded + w·`ca` and the heavier of the two, `None` while
    /// either has no answer or no error. w is the least-error weight of the pair,
    /// (C_gg − C_gc) / (C_gg + C_cc − 2 C_gc) from their error covariance C (loaded, clipped to
    /// [0, 1]), the smaller of the weights over the short and the long memory: both must ask
    /// for `ca`. Forecasts from one sample err alike; where `ca`'s errors are the guarded
    /// predictor's scaled up (a model that is right, `ca` lagging it) w is 0, and where they
    /// differ (a young model that flattens a ramp `ca` follows) the blend errs less than
    /// either. The sample noise adds the same to every entry of C and leaves w alone. (32
    /// JSBSim exact-sensor flights × 8 link seeds: 30 of 768 cells over 1.05 of the best
    /// baseline instead of 49, no flight's mean over 1.05; noisy 0; built-in vehicle within
    /// 0.4 %. Inverse-error weights instead, with the hindcast at long ages: 24 cells, but
    /// the built-in vehicle's a_y 17–58 % worse; docs/results.md.)
    fn ca_blend(&self, j: usize, values: &[[f64; 3]; SLOTS]) -> Option<(f64, usize)> {
        let ca = self.ca()?;
        let (guarded, other) = (values[GUARDED][j], values[ca][j]);
        if !(guarded.is_finite() && other.is_finite()) {
            return None;
        }
        let weight = |m: usize| {
            let (g, c) = (self.error_sums[m][j][GUARDED], self.error_sums[m][j][ca]);
            if !(g > 0.0 && c > 0.0 && g.is_finite() && c.is_finite()) {
                return None;
            }
            let (g, c) = (
                g * (1.0 + COVARIANCE_LOADING),
                c * (1.0 + COVARIANCE_LOADING),
            );
            let gc = self.ca_products[m][j];
            let w = ((g - gc) / (g + c - 2.0 * gc)).clamp(0.0, 1.0);
            w.is_finite().then_some(w)
        };
        let w = weight(SHORT)?.min(weight(LONG)?);
        let heavier = if w <= 0.5 { GUARDED } else { ca };
        Some(((1.0 - w) * guarded + w * other, heavier))
    }

    /// The candidate the switch shows on state `j`: the shown one, unless a baseline's error
    /// is below [`TRUST_MARGIN`] of it over both memories or the guarded predictor's is below
    /// it over either (then the one of those lowest over the long memory).
    fn choose(&self, j: usize) -> usize {
        let sums = |c: usize| [self.error_sums[SHORT][j][c], self.error_sums[LONG][j][c]];
        let current = sums(self.switched[j]);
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
            .unwrap_or(self.switched[j])
    }

    /// The non-negative weights, summing to 1, of the candidates' answers on state `j` that
    /// give the least squared error over the combination's memory: w ∝ C⁻¹·1 with C the
    /// (loaded) error covariance, dropping the most negative member until none is. Scoring
    /// against noisy samples adds the same noise variance to every entry of C, which moves
    /// every combination summing to 1 by the same amount: unlike ratios of errors, these
    /// weights do not depend on the samples' noise.
    fn least_error_weights(&self, j: usize) -> [f64; MAX_CANDIDATES] {
        let products = &self.error_products[j];
        let mut members: Vec<usize> = (0..self.candidates())
            .filter(|&c| self.error_sums[COMBINATION][j][c].is_finite())
            .collect();
        let mut weights = [0.0; MAX_CANDIDATES];
        // An exact member needs no partner (and would make C singular).
        if let Some(&exact) = members.iter().find(|&&c| products[c][c] <= 0.0) {
            weights[exact] = 1.0;
            return weights;
        }
        while !members.is_empty() {
            let k = members.len();
            let matrix: Vec<Vec<f64>> = members
                .iter()
                .map(|&a| {
                    members
                        .iter()
                        .map(|&b| {
                            let loading = if a == b { COVARIANCE_LOADING } else { 0.0 };
                            products[a][b] + loading * products[a][a]
                        })
                        .collect()
                })
                .collect();
            let Some(x) = solve(matrix, vec![1.0; k]) else {
                break;
            };
            let total: f64 = x.iter().sum();
            if !(total.is_finite() && total > 0.0) {
                break;
            }
            let (worst, least) = x
                .iter()
                .enumerate()
                .min_by(|a, b| a.1.total_cmp(b.1))
                .map(|(i, &v)| (i, v))
                .unwrap_or((0, 0.0));
            if least < 0.0 {
                members.remove(worst);
                continue;
            }
            for (i, &c) in members.iter().enumerate() {
                weights[c] = x[i] / total;
            }
            return weights;
        }
        // No solution (cannot happen with a loaded covariance): the switch's choice alone.
        weights[self.switched[j]] = 1.0;
        weights
    }
}

/// Solves `a·x = b` by Gaussian elimination with partial pivoting; `None` when singular.
fn solve(mut a: Vec<Vec<f64>>, mut b: Vec<f64>) -> Option<Vec<f64>> {
    let k = b.len();
    for i in 0..k {
        let pivot = (i..k).max_by(|&p, &q| a[p][i].abs().total_cmp(&a[q][i].abs()))?;
        a.swap(i, pivot);
        b.swap(i, pivot);
        if a[i][i] == 0.0 || !a[i][i].is_finite() {
            return None;
        }
        for r in i + 1..k {
            let f = a[r][i] / a[i][i];
            for c in i..k {
                a[r][c] -= f * a[i][c];
            }
            b[r] -= f * b[i];
        }
    }
    let mut x = vec![0.0; k];
    for i in (0..k).rev() {
        let rest: f64 = (i + 1..k).map(|c| a[i][c] * x[c]).sum();
        x[i] = (b[i] - rest) / a[i][i];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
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
        let warming_up = self.predictors[0].warming_up();
        if self.guarded_warming_up && !warming_up {
            self.judge_afresh();
        }
        self.guarded_warming_up = warming_up;
    }

    fn on_truth(&mut self, t_s: f64, truth: VerticalState) {
        for p in &mut self.predictors {
            p.on_truth(t_s, truth);
        }
    }

    fn advance(&mut self, now_s: f64) {
        while let Some(t_s) = self.grid.take_due(now_s) {
            for p in &mut self.predictors {
                p.advance(t_s);
            }
            let Some((newest_s, held)) = self.newest else {
                continue;
            };
            if t_s < newest_s {
                continue;
            }
            let phase = self.phase();
            let values = self.values_at(t_s, &held, true, &phase);
            self.answers.push_back(Answers {
                t_s,
                age_s: t_s - newest_s,
                values,
            });
        }
    }

    fn predict(&mut self, now_s: f64) -> VerticalState {
        self.advance(now_s);
        let Some((newest_s, held)) = self.newest else {
            return self.predictors[0].predict(now_s);
        };
        let age_s = now_s - newest_s;
        let phase = self.phase();
        let values = self.values_at(now_s, &held, false, &phase);
        let Phase {
            unscored,
            early,
            ca_blended,
            clean_debut,
            clean,
        } = phase;
        let ca = self.ca();
        self.queries += 1;
        let blends: [Option<(f64, usize)>; 3] = std::array::from_fn(|j| {
            let switched = self.switched[j];
            if unscored {
                let c = self.until_scored[j];
                values[c][j].is_finite().then_some((values[c][j], c))
            } else if let Some(ca) =
                ca.filter(|&c| clean_debut && self.ca_clearly_better(j, c, &values))
            {
                Some((values[ca][j], ca))
            } else if early {
                self.early_blend(j, &values, age_s, clean)
            } else if ca_blended
                && !self.combined[j]
                && (switched == GUARDED || Some(switched) == ca)
            {
                self.ca_blend(j, &values)
            } else {
                None
            }
        });
        self.blended = blends.map(|b| b.map(|(_, member)| member));
        let shown = self.shown();
        let out: [f64; 3] = std::array::from_fn(|j| {
            if let Some((blend, member)) = blends[j] {
                self.shown_queries[j][member] += 1;
                return blend;
            }
            let (slot, member) = if self.combined[j] {
                (COMBINED, shown[j])
            } else if values[shown[j]][j].is_finite() {
                (SWITCHED, shown[j])
            } else {
                (SWITCHED, HELD)
            };
            self.shown_queries[j][member] += 1;
            values[slot][j]
        });
        VerticalState {
            altitude_m: out[0],
            climb_m_s: out[1],
            accel_m_s2: out[2],
        }
    }

    fn diagnostics(&self) -> PredictorDiagnostics {
        let inner = self.predictors[0].diagnostics();
        // Fallback: the switch no longer trusts the guarded predictor on a state (a
        // combination shown is a blend that may weigh it little, but not a distrust of it).
        PredictorDiagnostics {
            fallback: self.switched.iter().any(|&c| c != GUARDED) || inner.fallback,
            shown: Some(self.shown().map(|c| self.kind_of(c))),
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
    fn fly(g: HindcastGuard) -> (VerticalState, HindcastGuard) {
        let (last, g, _) = fly_traced(g, 20.0);
        (last, g)
    }

    /// One query of [`fly_traced`]: its time, the answer, the kind the diagnostics name on H,
    /// and the vehicle time scored so far.
    #[derive(Debug, Clone, Copy)]
    struct Query {
        t: f64,
        answer: VerticalState,
        shown: PredictorKind,
        scored_s: f64,
    }

    /// [`fly`] for `seconds`, also returning every query.
    fn fly_traced(
        mut g: HindcastGuard,
        seconds: f64,
    ) -> (VerticalState, HindcastGuard, Vec<Query>) {
        let truth = |t: f64| VerticalState {
            altitude_m: t,
            climb_m_s: 1.0,
            accel_m_s2: 0.0,
        };
        let mut last = VerticalState::default();
        let mut shown = Vec::new();
        for k in 0..(seconds / 0.05).round() as usize {
            let t = k as f64 * 0.05;
            g.advance(t);
            if k % 10 == 0 && t >= 0.5 {
                g.on_command(t, 0.0);
                g.on_sample(t - 0.5, truth(t - 0.5));
            }
            last = g.predict(t);
            shown.push(Query {
                t,
                answer: last,
                shown: g.diagnostics().shown.map_or(g.kind(), |s| s[0]),
                scored_s: g.scored_s,
            });
        }
        (last, g, shown)
    }

    #[test]
    fn a_harmful_state_falls_back_to_the_delayed_value_and_a_helpful_one_stays() {
        // The bias of +5 m on H is worse than a 0.5 s-old sample (0.5 m behind); V_y is
        // predicted exactly by both.
        let (last, g) = fly(HindcastGuard::new(Box::new(Biased(None, 5.0)), 2.0, 20.0));
        let t_end: f64 = 399.0 * 0.05;
        let newest = ((t_end - 0.5) * 2.0).floor() / 2.0;
        // The held sample or a blend that corrects its lag with a little of the biased answer
        // (their errors differ by a constant): never further from the truth than holding.
        assert!(
            (last.altitude_m - t_end).abs() <= (newest - t_end).abs(),
            "H {} against the held sample {newest}, truth {t_end}",
            last.altitude_m
        );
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

    /// `ready_m` off on H on the plant of [`fly`] once its model is ready (after a sample of
    /// `ready_at_s`), 5 m off before (a stand-in still being identified).
    struct Warming {
        ready_at_s: f64,
        ready_m: f64,
        newest_s: f64,
        /// What [`Predictor::samples_clean`] says.
        clean: bool,
    }

    impl Predictor for Warming {
        fn kind(&self) -> PredictorKind {
            PredictorKind::Learned
        }
        fn on_command(&mut self, _: f64, _: f64) {}
        fn on_sample(&mut self, t: f64, _: VerticalState) {
            self.newest_s = t;
        }
        fn predict(&mut self, t: f64) -> VerticalState {
            let bias = if self.warming_up() { 5.0 } else { self.ready_m };
            VerticalState {
                altitude_m: t + bias,
                climb_m_s: 1.0,
                accel_m_s2: 0.0,
            }
        }
        fn warming_up(&self) -> bool {
            self.newest_s < self.ready_at_s
        }
        fn samples_clean(&self) -> bool {
            self.clean
        }
    }

    /// A baseline (0.1 m off on H) is shown while the guarded predictor warms up; once its
    /// model is ready (exact) it is shown at once, not after its warm-up errors have faded
    /// from the switch's memories (which, exact as it then is, takes over 10 s here).
    #[test]
    fn a_predictor_whose_warm_up_ends_is_judged_afresh() {
        let g = HindcastGuard::with_candidates(
            Box::new(Warming {
                ready_at_s: 8.0,
                ready_m: 0.0,
                newest_s: f64::NEG_INFINITY,
                clean: false,
            }),
            vec![Box::new(Biased(None, 0.1))],
            GUARD_MEMORY_S.0,
            GUARD_MEMORY_S.1,
        );
        let (last, _, shown) = fly_traced(g, 20.0);
        let at = |time: f64| shown.iter().find(|q| q.t >= time).unwrap().shown;
        // (the sample of 8 s arrives at 8.5 s)
        assert_eq!(
            at(7.0),
            PredictorKind::Rbf,
            "the baseline during the warm-up"
        );
        assert_eq!(at(8.5), PredictorKind::Learned);
        assert!(
            shown
                .iter()
                .all(|q| q.t < 8.5 || q.shown == PredictorKind::Learned),
            "the ready predictor stays shown"
        );
        assert!((last.altitude_m - 399.0 * 0.05).abs() < 1e-9);
    }

    /// [`fly_traced`] for `seconds`: a [`Warming`] predictor ready at 8 s and then 0.3 m off,
    /// telling `clean`, beside a `ca` `ca_m` off.
    fn fly_warming_beside_ca(clean: bool, ca_m: f64, seconds: f64) -> Vec<Query> {
        let g = HindcastGuard::with_candidates(
            Box::new(Warming {
                ready_at_s: 8.0,
                ready_m: 0.3,
                newest_s: f64::NEG_INFINITY,
                clean,
            }),
            vec![Box::new(Offset::new(ca_m, PredictorKind::Ca))],
            GUARD_MEMORY_S.0,
            GUARD_MEMORY_S.1,
        );
        fly_traced(g, seconds).2
    }

    /// The queries at `from_s` ≤ t < `to_s`.
    fn queries_in(queries: &[Query], from_s: f64, to_s: f64) -> Vec<Query> {
        queries
            .iter()
            .filter(|q| q.t >= from_s - 1e-9 && q.t < to_s - 1e-9)
            .copied()
            .collect()
    }

    /// From the fresh start (the sample of 8 s, arriving at 8.5 s) to its first score (the
    /// sample of 9 s, at 9.5 s, is the first to cover an answer given after 8.5 s), `ca` is
    /// shown where it erred no more than the stand-in did (0.1 against 5 m: the ready model,
    /// 0.3 m off, is not shown yet), the guarded predictor where it erred more (6 m).
    #[test]
    fn until_the_first_fresh_score_ca_is_shown_where_it_did_better() {
        let fly_with_ca = |ca_m: f64| fly_warming_beside_ca(false, ca_m, 10.0);
        let off = |q: &Query| q.answer.altitude_m - q.t;
        let window = |queries: &[Query]| queries_in(queries, 8.5, 9.5);
        let queries = fly_with_ca(0.1);
        let unscored = window(&queries);
        assert_eq!(unscored.len(), 20);
        for q in &unscored {
            assert_eq!(q.scored_s, 0.0, "{q:?}");
            assert!((off(q) - 0.1).abs() < 1e-9, "{q:?}");
            assert_eq!(q.shown, PredictorKind::Ca, "{q:?}");
        }
        let first_scored = queries.iter().find(|q| q.t >= 9.5 - 1e-9).unwrap();
        assert!(first_scored.scored_s > 0.0, "{first_scored:?}");

        for q in &window(&fly_with_ca(6.0)) {
            assert!((off(q) - 0.3).abs() < 1e-9, "{q:?}");
            assert_eq!(q.shown, PredictorKind::Learned, "{q:?}");
        }
    }

    /// On clean samples `ca` is shown from the fresh start to its first score whatever the
    /// stand-in's errors were: they say nothing of the model just ready (6 m off `ca` against
    /// the stand-in's 5 m: the noisy flight above shows the model there).
    #[test]
    fn on_clean_samples_ca_is_shown_until_the_first_fresh_score() {
        let off = |q: &Query| q.answer.altitude_m - q.t;
        let unscored = queries_in(&fly_warming_beside_ca(true, 6.0, 10.0), 8.5, 9.5);
        assert_eq!(unscored.len(), 20);
        for q in &unscored {
            assert_eq!(q.scored_s, 0.0, "{q:?}");
            assert!((off(q) - 6.0).abs() < 1e-9, "{q:?}");
            assert_eq!(q.shown, PredictorKind::Ca, "{q:?}");
        }
    }

    /// On clean samples, for the first [`CLEAN_DEBUT_CA_S`] of scores after the fresh start
    /// (the sample of 9 s, at 9.5 s, scores the answers of 8.52–9 s; the sample of 10 s, at
    /// 10.5 s, brings the scored time past 1 s), `ca` is shown as it is where its errors were
    /// below [`CLEAN_DEBUT_CA_MARGIN`] of the ready model's (0.1 m off against 0.3 m); then,
    /// on noisy samples, and where `ca`'s lead is not that clear (0.25 m off), the early
    /// blend, between the two.
    #[test]
    fn on_clean_samples_a_clearly_better_ca_is_shown_for_the_first_fresh_scores() {
        let fly_with = |clean: bool, ca_m: f64| fly_warming_beside_ca(clean, ca_m, 12.0);
        let off = |q: &Query| q.answer.altitude_m - q.t;
        let debut = |queries: &[Query]| queries_in(queries, 9.5, 10.0);
        let clean = fly_with(true, 0.1);
        let (first, after): (Vec<Query>, Vec<Query>) = queries_in(&clean, 9.5, 12.0)
            .into_iter()
            .partition(|q| q.scored_s < CLEAN_DEBUT_CA_S);
        assert!(first.len() >= 10, "{}", first.len());
        for q in &first {
            assert!(q.scored_s > 0.0, "{q:?}");
            assert!((off(q) - 0.1).abs() < 1e-9, "{q:?}");
            assert_eq!(q.shown, PredictorKind::Ca, "{q:?}");
        }
        let between = |q: &Query, ca_m: f64| off(q) > ca_m + 1e-6 && off(q) < 0.3 - 1e-6;
        assert!(after.len() >= 20, "{}", after.len());
        for q in &after {
            assert!(
                between(q, 0.1),
                "the early blend after the first second: {q:?}"
            );
        }
        for q in &debut(&fly_with(false, 0.1)) {
            assert!(between(q, 0.1), "noisy samples: {q:?}");
        }
        for q in &debut(&fly_with(true, 0.25)) {
            assert!(between(q, 0.25), "no clear lead: {q:?}");
        }
    }

    /// Answers the plant of [`fly`] exactly, but `off_m` off on H; named as a kind.
    struct Offset {
        off_m: f64,
        kind: PredictorKind,
        /// From this time on, this far off instead, (s, m).
        jump: Option<(f64, f64)>,
    }

    impl Offset {
        fn new(off_m: f64, kind: PredictorKind) -> Self {
            Self {
                off_m,
                kind,
                jump: None,
            }
        }

        /// From `at_s` on, `to_m` off instead.
        fn jumping(self, at_s: f64, to_m: f64) -> Self {
            Self {
                jump: Some((at_s, to_m)),
                ..self
            }
        }
    }

    impl Predictor for Offset {
        fn kind(&self) -> PredictorKind {
            self.kind
        }
        fn on_command(&mut self, _: f64, _: f64) {}
        fn on_sample(&mut self, _: f64, _: VerticalState) {}
        fn predict(&mut self, t: f64) -> VerticalState {
            let off_m = match self.jump {
                Some((at_s, to_m)) if t >= at_s => to_m,
                _ => self.off_m,
            };
            VerticalState {
                altitude_m: t + off_m,
                climb_m_s: 1.0,
                accel_m_s2: 0.0,
            }
        }
    }

    /// The guard of an [`Offset`] `guarded_m` off (named `learned`) with one `other_m` off
    /// (named `ca`), flown by [`fly_traced`] for 20 s.
    fn fly_offsets(guarded_m: f64, other_m: f64) -> Vec<Query> {
        fly_candidates(guarded_m, &[(other_m, PredictorKind::Ca)])
    }

    /// [`fly_offsets`] with any candidates: (offset, kind) each.
    fn fly_candidates(guarded_m: f64, others: &[(f64, PredictorKind)]) -> Vec<Query> {
        let guarded = Offset::new(guarded_m, PredictorKind::Learned);
        fly_guarding(Box::new(guarded), others, 20.0)
    }

    /// The young blend's partner is `ca` even where another candidate's error is lower, unless
    /// that one's squared error is below `TRUST_MARGIN` of `ca`'s. `smith` 0.18 m off (0.0324
    /// against `ca`'s 0.04: not below 0.028): the blend of the guarded (0.1) and `ca` (−0.2),
    /// 0.04 m off as in the test above. `smith` 0.05 m off (0.0025): the blend of the guarded
    /// and `smith`, (100 · 0.1 + 400 · 0.05) / 500 = 0.06 m off, `smith` the heavier.
    #[test]
    fn the_young_blend_takes_ca_unless_another_is_clearly_better() {
        let at_3s = |queries: Vec<Query>| *queries.iter().find(|q| q.t >= 3.0 - 1e-9).unwrap();
        let off = |q: Query| q.answer.altitude_m - q.t;
        let close = at_3s(fly_candidates(
            0.1,
            &[(-0.2, PredictorKind::Ca), (0.18, PredictorKind::Smith)],
        ));
        assert!(
            close.scored_s > 0.0 && close.scored_s < EARLY_BLEND_S,
            "{close:?}"
        );
        assert!((off(close) - 0.04).abs() < 1e-9, "{close:?}");
        assert_eq!(close.shown, PredictorKind::Learned);
        let clearly = at_3s(fly_candidates(
            0.1,
            &[(-0.2, PredictorKind::Ca), (0.05, PredictorKind::Smith)],
        ));
        assert!((off(clearly) - 0.06).abs() < 1e-9, "{clearly:?}");
        assert_eq!(clearly.shown, PredictorKind::Smith);
    }

    /// A predictor that tells its samples are clean.
    struct Clean<P>(P);

    impl<P: Predictor> Predictor for Clean<P> {
        fn kind(&self) -> PredictorKind {
            self.0.kind()
        }
        fn on_command(&mut self, t: f64, accel_cmd_m_s2: f64) {
            self.0.on_command(t, accel_cmd_m_s2);
        }
        fn on_sample(&mut self, t: f64, sample: VerticalState) {
            self.0.on_sample(t, sample);
        }
        fn predict(&mut self, t: f64) -> VerticalState {
            self.0.predict(t)
        }
        fn samples_clean(&self) -> bool {
            true
        }
    }

    /// The guard of `guarded` with `Offset` candidates ((offset, kind) each), flown by
    /// [`fly_traced`] for `seconds`.
    fn fly_guarding(
        guarded: Box<dyn Predictor>,
        others: &[(f64, PredictorKind)],
        seconds: f64,
    ) -> Vec<Query> {
        let g = HindcastGuard::with_candidates(
            guarded,
            others
                .iter()
                .map(|&(m, kind)| Box::new(Offset::new(m, kind)) as Box<dyn Predictor>)
                .collect(),
            GUARD_MEMORY_S.0,
            GUARD_MEMORY_S.1,
        );
        fly_traced(g, seconds).2
    }

    /// On clean samples the young blend's partner is `ca` even where another baseline is
    /// clearly better: `smith` 0.05 m off, which the noisy flight of the test above blends
    /// with, is left out, and the blend of the guarded (0.1) and `ca` (−0.2) is 0.04 m off.
    #[test]
    fn on_clean_samples_the_young_blend_takes_ca_whatever_the_errors() {
        let queries = fly_guarding(
            Box::new(Clean(Offset::new(0.1, PredictorKind::Learned))),
            &[(-0.2, PredictorKind::Ca), (0.05, PredictorKind::Smith)],
            4.0,
        );
        let young = queries_in(&queries, 2.0, 4.0);
        assert!(young.len() >= 30, "{}", young.len());
        for q in &young {
            assert!(q.scored_s > 0.0 && q.scored_s < EARLY_BLEND_S, "{q:?}");
            assert!((q.answer.altitude_m - q.t - 0.04).abs() < 1e-9, "{q:?}");
            assert_eq!(q.shown, PredictorKind::Learned, "{q:?}");
        }
    }

    /// A young model that has erred 1 mm, and `ca` 2 mm: once the model departs from `ca` by
    /// 0.3 m, far more than either erred, on clean samples `ca` is shown until the departure
    /// is scored (the answers of 2.5 s are scored by the sample of 2.5 s, at 3 s); on noisy
    /// samples the blend, weighing the model's small errors, shows nearly its answer.
    #[test]
    fn on_clean_samples_a_young_answer_far_from_cas_shows_ca() {
        let jump = || Offset::new(0.001, PredictorKind::Learned).jumping(2.5, 0.3);
        let fly = |guarded: Box<dyn Predictor>| {
            fly_guarding(guarded, &[(-0.002, PredictorKind::Ca)], 3.0)
        };
        let off = |q: &Query| q.answer.altitude_m - q.t;
        let clean = fly(Box::new(Clean(jump())));
        let before = queries_in(&clean, 1.5, 2.5);
        assert!(before.len() >= 10, "{}", before.len());
        for q in &before {
            assert!(q.scored_s > 0.0, "{q:?}");
            assert!(off(q) > -0.002 && off(q) < 0.001, "{q:?}");
        }
        let departed = queries_in(&clean, 2.5, 3.0);
        assert_eq!(departed.len(), 10);
        for q in &departed {
            assert!((off(q) + 0.002).abs() < 1e-9, "{q:?}");
            assert_eq!(q.shown, PredictorKind::Ca, "{q:?}");
        }
        for q in &queries_in(&fly(Box::new(jump())), 2.5, 3.0) {
            assert!(off(q) > 0.2, "noisy samples: {q:?}");
        }
    }

    /// While the scores are young the shown H is the guarded predictor's answer (0.1 m off)
    /// and the best other candidate's (−0.2 m off; the held sample, 0.5–1 m behind, is left
    /// out) weighted by the inverse of their squared errors: (100 · 0.1 − 25 · 0.2) / 125 =
    /// 0.04 m off. Before any error the switch's pick, the guarded one; after `EARLY_BLEND_S`
    /// the switch keeps it (the other is not 30 % better) and `ca_blend` shows the pair's
    /// least-error blend; V_y, exact in both, is not blended. The diagnostics name the blend's
    /// heavier member: with the other at −0.18 m it weighs 1/0.0324 against 1/0.04, and is
    /// named while the switch would keep the guarded one.
    #[test]
    fn young_scores_show_the_blend_of_the_guarded_and_the_best_other() {
        let at =
            |queries: &[Query], time: f64| *queries.iter().find(|q| q.t >= time - 1e-9).unwrap();
        let off = |q: Query| q.answer.altitude_m - q.t;
        let queries = fly_offsets(0.1, -0.2);
        // (the first answers are scored by the sample arriving at 1.5 s)
        let first = at(&queries, 1.0);
        assert!((off(first) - 0.1).abs() < 1e-9, "{first:?}");
        for time in [2.0, 3.0, 4.5] {
            let q = at(&queries, time);
            assert!(q.scored_s > 0.0 && q.scored_s < EARLY_BLEND_S, "{q:?}");
            assert!((off(q) - 0.04).abs() < 1e-9, "at {time} s: {q:?}");
            assert_eq!(q.answer.climb_m_s, 1.0);
            assert_eq!(q.shown, PredictorKind::Learned);
        }
        let late = at(&queries, 15.0);
        assert!(late.scored_s > EARLY_BLEND_S, "{late:?}");
        let w = least_error_weight(0.1, -0.2);
        assert!((off(late) - (0.1 - 0.3 * w)).abs() < 1e-9, "{late:?}");
        assert!(off(late).abs() < 0.001, "{late:?}");

        let queries = fly_offsets(0.2, -0.18);
        let (w_guarded, w_other) = (1.0 / 0.04, 1.0 / 0.0324);
        let blend = (w_guarded * 0.2 - w_other * 0.18) / (w_guarded + w_other);
        let young = at(&queries, 3.0);
        assert!(
            (off(young) - blend).abs() < 1e-9,
            "{young:?} against {blend}"
        );
        assert_eq!(young.shown, PredictorKind::Ca);
        let late = at(&queries, 15.0);
        let w = least_error_weight(0.2, -0.18);
        assert!(w > 0.5, "{w}");
        assert!((off(late) - (0.2 - 0.38 * w)).abs() < 1e-9, "{late:?}");
        assert_eq!(late.shown, PredictorKind::Ca);
    }

    /// `ca`'s weight in [`HindcastGuard::ca_blend`] for constant errors `g` of the guarded
    /// predictor and `c` of `ca` (every memory holds the same errors).
    fn least_error_weight(g: f64, c: f64) -> f64 {
        let loaded = 1.0 + COVARIANCE_LOADING;
        ((loaded * g * g - g * c) / (loaded * (g * g + c * c) - 2.0 * g * c)).clamp(0.0, 1.0)
    }

    /// While the scores are young, a query whose newest sample is older than every scored
    /// answer's by more than [`UNSCORED_HORIZON_RATIO`] shows the two members averaged alike:
    /// the samples of [`fly_traced`] are 0.5–0.95 s old when answered, so 1.2 s still weighs
    /// by the errors (0.04 m off, as in the test above) and 2 s averages +0.1 and −0.2 (on
    /// clean samples, shows `ca`'s −0.2).
    #[test]
    fn beyond_the_scored_horizons_the_young_blend_weighs_alike() {
        let g = HindcastGuard::with_candidates(
            Box::new(Offset::new(0.1, PredictorKind::Learned)),
            vec![Box::new(Offset::new(-0.2, PredictorKind::Ca))],
            GUARD_MEMORY_S.0,
            GUARD_MEMORY_S.1,
        );
        let (_, mut g, _) = fly_traced(g, 3.0);
        assert!(
            g.scored_s > 0.0 && g.scored_s < EARLY_BLEND_S,
            "{}",
            g.scored_s
        );
        let within = g.predict(3.2).altitude_m - 3.2;
        assert!((within - 0.04).abs() < 1e-9, "{within}");
        let beyond = g.predict(4.0).altitude_m - 4.0;
        assert!((beyond + 0.05).abs() < 1e-9, "{beyond}");

        // On clean samples `ca` is shown there.
        let g = HindcastGuard::with_candidates(
            Box::new(Clean(Offset::new(0.1, PredictorKind::Learned))),
            vec![Box::new(Offset::new(-0.2, PredictorKind::Ca))],
            GUARD_MEMORY_S.0,
            GUARD_MEMORY_S.1,
        );
        let (_, mut g, _) = fly_traced(g, 3.0);
        let within = g.predict(3.2).altitude_m - 3.2;
        assert!((within - 0.04).abs() < 1e-9, "{within}");
        let beyond = g.predict(4.0).altitude_m - 4.0;
        assert!((beyond + 0.2).abs() < 1e-9, "{beyond}");
    }

    /// A burst of samples is a burst of queries at one instant; only the first of them is
    /// scored, and every one shows the blend (before, the others showed the switch's pick: the
    /// blend's partner had not answered them). Early (3 s) and late (15 s).
    #[test]
    fn queries_between_the_scored_ones_show_the_blend_too() {
        for t in [3.0, 15.0] {
            let g = HindcastGuard::with_candidates(
                Box::new(Offset::new(0.1, PredictorKind::Learned)),
                vec![Box::new(Offset::new(-0.2, PredictorKind::Ca))],
                GUARD_MEMORY_S.0,
                GUARD_MEMORY_S.1,
            );
            let (_, mut g, _) = fly_traced(g, t);
            let scored = g.predict(t).altitude_m - t;
            assert!(scored.abs() < 0.05, "at {t} s: {scored}");
            for _ in 0..3 {
                let again = g.predict(t).altitude_m - t;
                assert!(
                    (again - scored).abs() < 1e-12,
                    "at {t} s: {again} after {scored}"
                );
            }
        }
    }

    /// Where `ca` errs as the guarded predictor does, only more (+0.1 and +0.3 m: forecasts
    /// from one sample, `ca` lagging a model that is right), the blend gives it no weight and
    /// the guarded answer is shown as is; where they err apart, the blend beats both. Both
    /// once the early blend is over, with the switch on the guarded predictor (`ca` is not 30 %
    /// better).
    #[test]
    fn after_the_early_blend_ca_weighs_only_where_its_errors_differ() {
        let late = |guarded_m: f64, ca_m: f64| {
            let queries = fly_offsets(guarded_m, ca_m);
            *queries.iter().find(|q| q.t >= 15.0 - 1e-9).unwrap()
        };
        let off = |q: Query| q.answer.altitude_m - q.t;
        let alike = late(0.1, 0.3);
        assert!(alike.scored_s > EARLY_BLEND_S, "{alike:?}");
        assert!((off(alike) - 0.1).abs() < 1e-9, "{alike:?}");
        assert_eq!(alike.shown, PredictorKind::Learned);
        let apart = late(0.1, -0.3);
        assert!(off(apart).abs() < 0.01, "{apart:?}");
        assert_eq!(apart.shown, PredictorKind::Learned);
    }

    /// Answers the truth H = 10 sin(0.5 t) plus its own white noise of `sigma_m` (seeded), and
    /// the truth's V_y and a_y exactly.
    struct Noisy {
        sigma_m: f64,
        rng: crate::link::rng::LinkRng,
    }

    fn sine(t: f64) -> VerticalState {
        VerticalState {
            altitude_m: 10.0 * (0.5 * t).sin(),
            climb_m_s: 5.0 * (0.5 * t).cos(),
            accel_m_s2: -2.5 * (0.5 * t).sin(),
        }
    }

    impl Noisy {
        fn boxed(sigma_m: f64, seed: u64) -> Box<dyn Predictor> {
            Box::new(Noisy {
                sigma_m,
                rng: crate::link::rng::LinkRng::new(seed),
            })
        }
    }

    impl Predictor for Noisy {
        fn kind(&self) -> PredictorKind {
            PredictorKind::Smith
        }
        fn on_command(&mut self, _: f64, _: f64) {}
        fn on_sample(&mut self, _: f64, _: VerticalState) {}
        fn predict(&mut self, t: f64) -> VerticalState {
            let x = sine(t);
            VerticalState {
                altitude_m: x.altitude_m + self.sigma_m * self.rng.standard_normal(),
                ..x
            }
        }
    }

    /// The guard of a `Noisy` (σ, seed) with another as its one candidate.
    fn pair(guarded: (f64, u64), other: (f64, u64)) -> HindcastGuard {
        HindcastGuard::with_candidates(
            Noisy::boxed(guarded.0, guarded.1),
            vec![Noisy::boxed(other.0, other.1)],
            GUARD_MEMORY_S.0,
            GUARD_MEMORY_S.1,
        )
    }

    /// Samples of the sine every 0.1 s, with white noise of `sample_sigma_m` on H, arriving
    /// 0.5 s late; queries at 20 Hz for 300 s. Returns the RMS of the guard's H against the
    /// truth over the last 150 s, the guard, and per sample over them the H weights.
    fn fly_sine(mut g: HindcastGuard, sample_sigma_m: f64) -> (f64, HindcastGuard, Vec<Vec<f64>>) {
        let mut noise = crate::link::rng::LinkRng::new(99);
        let (mut sq, mut n, mut weights) = (0.0, 0usize, Vec::new());
        for k in 0..6000 {
            let t = k as f64 * 0.05;
            if k % 2 == 0 && t >= 0.5 {
                let s = t - 0.5;
                let mut x = sine(s);
                x.altitude_m += sample_sigma_m * noise.standard_normal();
                g.on_sample(s, x);
                if t >= 150.0 {
                    weights.push(g.combination()[0].0.clone());
                }
            }
            let y = g.predict(t);
            if t >= 150.0 {
                sq += (y.altitude_m - sine(t).altitude_m).powi(2);
                n += 1;
            }
        }
        ((sq / n as f64).sqrt(), g, weights)
    }

    /// Two candidates with known error levels (σ 0.4 m, the guarded one, and 0.2 m), scored
    /// against samples whose own noise (1 m) hides the difference from a ratio of errors: the
    /// shown H is no worse than the better one, since the combination weighs them by their
    /// errors (analytically 0.179 m at weights 0.2 / 0.8).
    #[test]
    fn the_shown_error_is_at_most_the_better_candidates_under_noisy_samples() {
        let g = pair((0.4, 1), (0.2, 2));
        let (rms, g, _) = fly_sine(g, 1.0);
        let (weights, combined) = g.combination()[0].clone();
        assert!(combined, "the combination is shown on H: {weights:?}");
        // (the switch, comparing 1.16 m² with 1.04 m², stays on the guarded one)
        assert!(!g.diagnostics().fallback);
        assert!(
            rms <= 0.2,
            "shown H RMS {rms} against the better candidate's 0.2"
        );
        assert!(
            rms > 0.15,
            "{rms}: better than the analytic optimum 0.179 by chance?"
        );
        // Held sample, the guarded (σ 0.4) and the better (σ 0.2) candidate.
        assert!(weights[0] < 0.05, "{weights:?}");
        assert!((weights[2] - 0.8).abs() < 0.1, "{weights:?}");
    }

    /// A candidate as good as the guarded one (both σ 0.2 m, independent): the switch never
    /// leaves the guarded predictor for it, and the combination's weights move slowly (no
    /// churn from one sample to the next), averaging the two to about 0.2/√2 m.
    #[test]
    fn a_candidate_better_only_by_noise_causes_no_churn() {
        let g = pair((0.2, 3), (0.2, 4));
        let (rms, g, weights) = fly_sine(g, 0.3);
        assert!(
            !g.diagnostics().fallback,
            "the switch left the guarded predictor"
        );
        assert!(rms < 0.2 && rms > 0.1, "shown H RMS {rms}");
        let steps = weights.windows(2).map(|w| (w[1][1] - w[0][1]).abs());
        let largest = steps.fold(0.0, f64::max);
        assert!(
            largest < 0.02,
            "the guarded weight moved by {largest} in one sample"
        );
        let last = weights.last().unwrap();
        assert!((last[1] - 0.5).abs() < 0.15, "{last:?}");
    }
}
