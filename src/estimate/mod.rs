//! State estimation and prediction over a delayed link (paper Eqs. 2, 24, 33–36, SPEC 4).
//!
//! CONTRACT (owned by the estimate work; other modules rely on these):
//! - `VerticalState` (below), `PredictorKind` (`name()`, `is_causal()`, `parse(&str)`, `ALL`,
//!   `default_causal()`, `id() -> u8` matching the dialect's UCAV_PREDICTOR enum),
//! - `EstimatorConfig::load(name_or_path)` / `EstimatorConfig::default()`,
//! - `build(kind, &EstimatorConfig, initial: VerticalState, max_round_trip_delay_s)
//!    -> Result<Box<dyn Predictor>, EstimateError>`, and `Predictor` (below).

/// The paper's universal state x = [H, V_y, a_y] (Eq. 2), SI, positive up.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct VerticalState {
    pub altitude_m: f64,
    pub climb_m_s: f64,
    pub accel_m_s2: f64,
}

/// Every predictor answers "the state now" from delayed samples and the commands sent.
pub trait Predictor: Send {
    fn kind(&self) -> PredictorKind;
    /// The pilot's command a_yc, in effect at the vehicle from `t_s` on.
    fn on_command(&mut self, t_s: f64, accel_cmd_m_s2: f64);
    /// A delayed measurement: the vehicle's state at `sample_time_s`. Samples not newer than the
    /// newest already seen are ignored.
    fn on_sample(&mut self, sample_time_s: f64, sample: VerticalState);
    /// The undelayed state; only non-causal predictors (`paper`) use it.
    fn on_truth(&mut self, _t_s: f64, _truth: VerticalState) {}
    /// The predicted state at `now_s` (not earlier than the newest sample).
    fn predict(&mut self, now_s: f64) -> VerticalState;
    /// Internal signals for plots (f̂, ĝ of the RBF observer, ...); NaN where not applicable.
    fn diagnostics(&self) -> PredictorDiagnostics {
        PredictorDiagnostics::default()
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PredictorDiagnostics {
    pub f_hat: f64,
    pub g_hat: f64,
    /// True while the predictor shows a baseline because its model is not trusted.
    pub fallback: bool,
}

impl Default for PredictorDiagnostics {
    fn default() -> Self {
        Self {
            f_hat: f64::NAN,
            g_hat: f64::NAN,
            fallback: false,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PredictorKind {
    None,
    Cv,
    Ca,
    Smith,
    AdaptiveSmith,
    Rbf,
    Paper,
}
