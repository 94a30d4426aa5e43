//! The ground side of an offline run through the engine (docs/design.md, "The engine"): what
//! `sim`, `sweep` and `replay` do with the datagrams the core transmits to the ground. It
//! decodes each UCAV_PREDICTION, scores it against the truth the driver gives for that
//! instant, and keeps every `record_every`-th instant as a trace row. The drivers differ only in
//! where the truth comes from (the built-in vehicle's tap, or the log's own telemetry) and in
//! the extra trace columns they fill.

use ucavlink_dialect::MessageData as _;
use ucavlink_dialect::ucav::{self, MavMessage};

use crate::estimate::{PredictorDiagnostics, PredictorKind, VerticalState};
use crate::offline::result::Trace;
use crate::offline::score::{ErrorAccumulator, StateErrors};
use crate::proto::{self, Chunk};

/// The UCAV_PREDICTIONs in a datagram the core sent to the ground.
pub fn predictions(datagram: &[u8]) -> impl Iterator<Item = ucav::UCAV_PREDICTION_DATA> + '_ {
    proto::split(datagram).filter_map(|chunk| {
        let Chunk::Frame(frame) = chunk else {
            return None;
        };
        if frame.msgid() != ucav::UCAV_PREDICTION_DATA::ID {
            return None;
        }
        match proto::decode(&frame) {
            Some(MavMessage::UCAV_PREDICTION(p)) => Some(p),
            _ => None,
        }
    })
}

/// The delayed state a prediction message reports (what the raw stream shows).
pub fn delayed_of(p: &ucav::UCAV_PREDICTION_DATA) -> VerticalState {
    VerticalState {
        altitude_m: f64::from(p.delayed_altitude_m),
        climb_m_s: f64::from(p.delayed_climb_m_s),
        accel_m_s2: f64::from(p.delayed_accel_m_s2),
    }
}

/// The predicted state a prediction message reports.
pub fn predicted_of(p: &ucav::UCAV_PREDICTION_DATA) -> VerticalState {
    VerticalState {
        altitude_m: f64::from(p.predicted_altitude_m),
        climb_m_s: f64::from(p.predicted_climb_m_s),
        accel_m_s2: f64::from(p.predicted_accel_m_s2),
    }
}

/// One prediction instant as the driver sees it.
pub struct Instant {
    /// The trace's time column, s.
    pub t_s: f64,
    /// Commanded vertical acceleration, m/s².
    pub command_m_s2: f64,
    /// Age of the delayed sample shown, s (the trace's delay column).
    pub sample_age_s: f64,
    /// The truth now; `None`: the instant is not scored.
    pub truth: Option<VerticalState>,
    /// The delayed state shown, in the truth's frame; `None`: not scored.
    pub delayed: Option<VerticalState>,
    /// Added to every prediction of the instant to bring it into the truth's frame; `None`:
    /// the instant's predictions are not scored.
    pub shift: Option<VerticalState>,
}

/// Scores and records what the core sent the ground (see the module doc).
pub struct GroundScorer {
    /// UCAV_PREDICTOR id → column (the core also runs the default when it was not asked for).
    index_of_id: [Option<usize>; 256],
    /// Errors are scored for instants at or after this.
    pub window_start_s: f64,
    record_every: usize,
    instants: usize,
    /// Scored instants (truth and delayed state known, in the window).
    pub scored_instants: usize,
    /// The current instant, whether it is kept in the trace, and its truth and shift.
    row: Option<(f64, bool)>,
    truth: Option<VerticalState>,
    shift: Option<VerticalState>,
    delayed_score: ErrorAccumulator,
    scores: Vec<ErrorAccumulator>,
    /// The recorded signals of the kept instants.
    pub trace: Trace,
}

impl GroundScorer {
    /// A scorer of `predictors` from `window_start_s` on, keeping every `record_every`-th instant.
    pub fn new(predictors: &[PredictorKind], window_start_s: f64, record_every: usize) -> Self {
        let mut index_of_id = [None; 256];
        for (i, k) in predictors.iter().enumerate() {
            index_of_id[usize::from(k.id())] = Some(i);
        }
        Self {
            index_of_id,
            window_start_s,
            record_every: record_every.max(1),
            instants: 0,
            scored_instants: 0,
            row: None,
            truth: None,
            shift: None,
            delayed_score: ErrorAccumulator::default(),
            scores: vec![ErrorAccumulator::default(); predictors.len()],
            trace: Trace {
                predictions: vec![Vec::new(); predictors.len()],
                diagnostics: vec![Vec::new(); predictors.len()],
                ..Trace::default()
            },
        }
    }

    /// Whether a prediction sent at `now_s` opens a new instant (the driver then calls
    /// [`Self::start`]).
    pub fn is_new_instant(&self, now_s: f64) -> bool {
        self.row.is_none_or(|(t, _)| t != now_s)
    }

    /// Opens the instant at `now_s`; returns whether it is kept in the trace (the driver then
    /// pushes its own extra columns).
    pub fn start(&mut self, now_s: f64, instant: Instant) -> bool {
        self.truth = instant.truth;
        self.shift = instant.shift;
        if now_s >= self.window_start_s
            && let (Some(truth), Some(delayed)) = (instant.truth, instant.delayed)
        {
            self.delayed_score.add(&truth, &delayed);
            self.scored_instants += 1;
        }
        let kept = self.instants.is_multiple_of(self.record_every);
        self.instants += 1;
        self.row = Some((now_s, kept));
        if kept {
            self.trace.pad_predictions();
            let tr = &mut self.trace;
            tr.t_s.push(instant.t_s);
            tr.command_m_s2.push(instant.command_m_s2);
            tr.delay_s.push(instant.sample_age_s);
            tr.truth
                .push(instant.truth.unwrap_or(VerticalState::UNKNOWN));
            tr.delayed
                .push(instant.delayed.unwrap_or(VerticalState::UNKNOWN));
        }
        kept
    }

    /// One predictor's answer at the current instant.
    pub fn add(&mut self, now_s: f64, p: &ucav::UCAV_PREDICTION_DATA) {
        let Some(index) = self.index_of_id[usize::from(p.predictor as u8)] else {
            return;
        };
        let (Some((_, kept)), Some(shift)) = (self.row, self.shift) else {
            return;
        };
        let raw = predicted_of(p);
        let predicted = VerticalState {
            altitude_m: raw.altitude_m + shift.altitude_m,
            climb_m_s: raw.climb_m_s + shift.climb_m_s,
            accel_m_s2: raw.accel_m_s2 + shift.accel_m_s2,
        };
        if now_s >= self.window_start_s
            && let Some(truth) = self.truth
        {
            self.scores[index].add(&truth, &predicted);
        }
        if kept {
            self.trace.predictions[index].push(predicted);
            self.trace.diagnostics[index].push(PredictorDiagnostics::default());
        }
    }

    /// The delayed stream's and each predictor's error statistics, and the trace.
    pub fn finish(mut self) -> (StateErrors, Vec<StateErrors>, Trace) {
        self.trace.pad_predictions();
        (
            self.delayed_score.finish(),
            self.scores.iter().map(ErrorAccumulator::finish).collect(),
            self.trace,
        )
    }
}
