//! What one offline flight produced: the recorded signals, the error statistics per
//! predictor, and the errors an offline driver reports.

use crate::estimate::{PredictorDiagnostics, PredictorKind, VerticalState};
use crate::offline::score::StateErrors;

/// The recorded signals, one entry per kept row.
#[derive(Debug, Default)]
pub struct Trace {
    /// Row time, s from the start of the flight.
    pub t_s: Vec<f64>,
    /// Commanded vertical acceleration, m/s².
    pub command_m_s2: Vec<f64>,
    /// Round-trip delay τ_d(t) the link applied at this instant.
    pub delay_s: Vec<f64>,
    /// The vehicle's true vertical state.
    pub truth: Vec<VerticalState>,
    /// The vertical state as the ground sees it after the link delay.
    pub delayed: Vec<VerticalState>,
    /// `predictions[i][row]` is predictor `i`'s answer at row `row`.
    pub predictions: Vec<Vec<VerticalState>>,
    /// `diagnostics[i][row]` is predictor `i`'s internals at row `row`.
    pub diagnostics: Vec<Vec<PredictorDiagnostics>>,
    /// Angle of attack, rad.
    pub alpha_rad: Vec<f64>,
    /// Elevator deflection, rad.
    pub elevator_rad: Vec<f64>,
}

impl Trace {
    /// Every predictor column as long as the rows: a predictor that did not answer at an
    /// instant shows [`VerticalState::UNKNOWN`] there, so the columns stay aligned.
    pub fn pad_predictions(&mut self) {
        let rows = self.t_s.len();
        for (column, diagnostics) in self.predictions.iter_mut().zip(&mut self.diagnostics) {
            column.resize(rows, VerticalState::UNKNOWN);
            diagnostics.resize(rows, PredictorDiagnostics::default());
        }
    }
}

/// The outcome of one flight.
#[derive(Debug)]
pub struct ExperimentResult {
    /// Airframe name.
    pub airframe: String,
    /// Scenario name.
    pub scenario: String,
    /// Link profile name.
    pub link: String,
    /// Flight length, s.
    pub duration_s: f64,
    /// Integration step, s.
    pub dt_s: f64,
    /// Start of the scoring window, s.
    pub window_start_s: f64,
    /// The predictors flown, in column order.
    pub predictors: Vec<PredictorKind>,
    /// The delayed stream shown as is, always scored (docs/design.md "Files and commands": `none` always present).
    pub delayed_errors: StateErrors,
    /// Per predictor, in the order of `predictors`.
    pub errors: Vec<StateErrors>,
    /// The recorded signals.
    pub trace: Trace,
    /// The estimator traps found at load (docs/design.md "Estimation"), for the user to read.
    pub warnings: Vec<String>,
    /// Integration steps the simulation took.
    pub integration_steps: usize,
}

/// Why an offline flight could not be set up or flown.
#[derive(Debug, thiserror::Error)]
pub enum OfflineError {
    /// The vehicle simulation failed.
    #[error(transparent)]
    Sim(#[from] crate::sim::SimError),
    /// The link profile is invalid.
    #[error(transparent)]
    Link(#[from] crate::link::LinkError),
    /// The estimator failed.
    #[error(transparent)]
    Estimate(#[from] crate::estimate::EstimateError),
    /// An invalid argument or combination, in words.
    #[error("{0}")]
    Invalid(String),
}

impl ExperimentResult {
    /// The errors of `kind`, if it was run.
    pub fn errors_of(&self, kind: PredictorKind) -> Option<&StateErrors> {
        self.predictors
            .iter()
            .position(|&k| k == kind)
            .map(|i| &self.errors[i])
    }

    /// The causal predictor with the lowest a_y RMS (ties broken by V_y, then H).
    pub fn best_causal(&self) -> Option<PredictorKind> {
        self.predictors
            .iter()
            .zip(&self.errors)
            .filter(|(k, e)| k.is_causal() && e.accel_m_s2.rms.is_finite())
            .min_by(|(_, a), (_, b)| {
                let key = |e: &StateErrors| (e.accel_m_s2.rms, e.climb_m_s.rms, e.altitude_m.rms);
                key(a)
                    .partial_cmp(&key(b))
                    .unwrap_or(std::cmp::Ordering::Equal)
            })
            .map(|(k, _)| *k)
    }
}
