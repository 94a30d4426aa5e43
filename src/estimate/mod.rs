//! State estimation and prediction over a delayed link (paper Eqs. 2, 24, 33–36, docs/design.md "Estimation").
//!
//! CONTRACT (owned by the estimate work; other modules rely on these):
//! - `VerticalState` (below), `PredictorKind` (`name()`, `is_causal()`, `parse(&str)`, `ALL`,
//!   `default_causal()`, `id() -> u8` matching the dialect's UCAV_PREDICTOR enum),
//! - `EstimatorConfig::load(name_or_path)` / `EstimatorConfig::default()`,
//! - `build(kind, &EstimatorConfig, initial: VerticalState, max_round_trip_delay_s)
//!    -> Result<Box<dyn Predictor>, EstimateError>`, and `Predictor` (below).
//!
//! Files: `config` (the TOML parameters), `history` (the one search over time-ordered
//! histories, `TimeCursor`), `stream` (sample/command histories),
//! `least_squares` (RLS, and the ridge least squares `learned` identifies with), `baseline`
//! (none, cv, ca, smith, adaptive-smith), `smith_form` (the first-order models' exact solution
//! and Smith-form forecast), `rbf` (the RBF observer, `rbf`, `paper`),
//! `learned` (the default causal predictor), `guard` (the per-state hindcast guard around
//! it), `finite` (the wrapper that keeps every output finite).

// Numerical code indexes state vectors by component on purpose.
#![allow(clippy::needless_range_loop)]

mod baseline;
mod config;
mod finite;
pub mod guard;
pub(crate) mod history;
mod learned;
mod least_squares;
mod rbf;
#[cfg(test)]
mod reference_tests;
mod smith_form;
mod stream;

pub use guard::HindcastGuard;

pub use config::{
    AdaptiveSmithConfig, BUILTIN_ESTIMATOR_TOML, BasisKind, CaConfig, EstimatorConfig,
    LearnedConfig, PaperConfig, RbfConfig, SignMode, SmithConfig,
};

use baseline::{
    AdaptiveFirstOrder, ConstantAcceleration, ConstantVelocity, FixedFirstOrder, Hold,
    ModelPredictor,
};

/// The paper's universal state x = [H, V_y, a_y] (Eq. 2), SI, positive up.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct VerticalState {
    /// Altitude H above the datum, m.
    pub altitude_m: f64,
    /// Climb rate V_y, m/s (positive up).
    pub climb_m_s: f64,
    /// Vertical acceleration a_y, m/s² (positive up).
    pub accel_m_s2: f64,
}

impl VerticalState {
    /// No answer (every component NaN): a trace cell a predictor did not fill.
    pub const UNKNOWN: VerticalState = VerticalState {
        altitude_m: f64::NAN,
        climb_m_s: f64::NAN,
        accel_m_s2: f64::NAN,
    };
}

/// Every predictor answers "the state now" from delayed samples and the commands sent.
pub trait Predictor: Send {
    /// Which predictor this is.
    fn kind(&self) -> PredictorKind;
    /// The pilot's command a_yc, in effect at the vehicle from `t_s` on.
    fn on_command(&mut self, t_s: f64, accel_cmd_m_s2: f64);
    /// Any vertical setpoint, in effect from `t_s` on. A predictor that only understands an
    /// acceleration command gets it, and 0 ("none") for every other form.
    fn on_setpoint(&mut self, t_s: f64, setpoint: Setpoint) {
        self.on_command(t_s, setpoint.accel_m_s2());
    }
    /// A delayed measurement: the vehicle's state at `sample_time_s`. Samples not newer than the
    /// newest already seen are ignored.
    fn on_sample(&mut self, sample_time_s: f64, sample: VerticalState);
    /// The undelayed state; only non-causal predictors (`paper`) use it.
    fn on_truth(&mut self, _t_s: f64, _truth: VerticalState) {}
    /// The predicted state at `now_s` (not earlier than the newest sample). Asking changes
    /// nothing it learns: the answer at any instant does not depend on which other instants
    /// it was asked at.
    fn predict(&mut self, now_s: f64) -> VerticalState;
    /// Time has come to `now_s` (the clock `predict` is asked in), before a sample or a
    /// setpoint that arrives then is given: a predictor that learns from its own answers gives
    /// them at fixed instants of its clock up to `now_s` (docs/design.md, "Estimation"), with
    /// only what had arrived by then. `predict` calls it too; a driver that never does gives
    /// those answers a sample early.
    fn advance(&mut self, _now_s: f64) {}
    /// Whether its own model is still being identified (it shows a stand-in meanwhile): the
    /// hindcast guard judges it afresh once this ends.
    fn warming_up(&self) -> bool {
        false
    }
    /// Whether the samples, as measured so far, carry no noise beyond a MAVLink field's
    /// quantisation: the hindcast guard then trusts `ca` over a just-ready model.
    fn samples_clean(&self) -> bool {
        false
    }
    /// Internal signals for plots (f̂, ĝ of the RBF observer, ...); NaN where not applicable.
    fn diagnostics(&self) -> PredictorDiagnostics {
        PredictorDiagnostics::default()
    }
}

/// A vertical setpoint as the vehicle follows it (docs/design.md, "MAVLink"): the command
/// forms reduced to what they set, altitudes in the samples' reference (MSL).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Setpoint {
    /// Vertical acceleration a_yc, m/s² up.
    Accel(f64),
    /// Climb rate, m/s up.
    Climb(f64),
    /// Altitude, m.
    Altitude(f64),
    /// Pitch attitude, rad nose up; normalised thrust 0..1; a vertical stick −1..1 (+1 nose
    /// up or full climb): inputs whose gain and trim only the vehicle knows.
    Pitch(f64),
    /// Normalised thrust, 0..1.
    Thrust(f64),
    /// A vertical stick, −1..1 (+1 nose up or full climb).
    Stick(f64),
}

impl Setpoint {
    /// The acceleration command it is, or 0 for every other form.
    pub fn accel_m_s2(&self) -> f64 {
        match *self {
            Setpoint::Accel(a) => a,
            _ => 0.0,
        }
    }

    /// The number the setpoint carries, whatever its form.
    pub fn value(&self) -> f64 {
        use Setpoint::*;
        match *self {
            Accel(x) | Climb(x) | Altitude(x) | Pitch(x) | Thrust(x) | Stick(x) => x,
        }
    }
}

/// What a predictor shows of its insides, for traces and the gateway's flags.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PredictorDiagnostics {
    /// The RBF observer's estimate f̂ of the unknown dynamics (NaN elsewhere).
    pub f_hat: f64,
    /// The RBF observer's estimate ĝ of the input gain (NaN elsewhere).
    pub g_hat: f64,
    /// True while the predictor shows a baseline because its model is not trusted.
    pub fallback: bool,
    /// Times a non-finite prediction rebuilt the predictor from the newest finite sample.
    pub resets: u64,
    /// Input samples refused for a non-finite time or value.
    pub refused_samples: u64,
    /// Behind the hindcast guard: the candidate shown per state (H, V_y, a_y).
    pub shown: Option<[PredictorKind; 3]>,
}

impl Default for PredictorDiagnostics {
    fn default() -> Self {
        Self {
            f_hat: f64::NAN,
            g_hat: f64::NAN,
            fallback: false,
            resets: 0,
            refused_samples: 0,
            shown: None,
        }
    }
}

/// The predictors, by the names the CLI and the dialect's UCAV_PREDICTOR use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PredictorKind {
    /// Shows the delayed sample as it is.
    None,
    /// Constant velocity over the delay.
    Cv,
    /// Constant acceleration (with a jerk estimate) over the delay.
    Ca,
    /// Smith predictor with a fixed first-order CAS model.
    Smith,
    /// Smith predictor with the first-order model identified online (RLS).
    AdaptiveSmith,
    /// The paper's RBF observer and predictor, causal form (Eqs. 24, 33–36).
    Rbf,
    /// The paper's non-causal form: the observer reads the undelayed state.
    Paper,
    /// The learned causal predictor (the default): a discrete-time linear model of the
    /// aircraft-plus-CAS identified online, with hindcast-checked fallback to the baselines.
    Learned,
}

impl PredictorKind {
    /// Every predictor, causal ones first, in the order tables show them.
    pub const ALL: [PredictorKind; 8] = [
        PredictorKind::None,
        PredictorKind::Cv,
        PredictorKind::Ca,
        PredictorKind::Smith,
        PredictorKind::AdaptiveSmith,
        PredictorKind::Rbf,
        PredictorKind::Learned,
        PredictorKind::Paper,
    ];

    /// The name used on the command line, in configs and in `summary.json`.
    pub fn name(self) -> &'static str {
        match self {
            PredictorKind::None => "none",
            PredictorKind::Cv => "cv",
            PredictorKind::Ca => "ca",
            PredictorKind::Smith => "smith",
            PredictorKind::AdaptiveSmith => "adaptive-smith",
            PredictorKind::Rbf => "rbf",
            PredictorKind::Paper => "paper",
            PredictorKind::Learned => "learned",
        }
    }

    /// False for `paper`, which needs the undelayed state (simulation only).
    pub fn is_causal(self) -> bool {
        self != PredictorKind::Paper
    }

    /// The best causal predictor: what the gateway and `sim` use by default.
    pub fn default_causal() -> PredictorKind {
        PredictorKind::Learned
    }

    /// The value of the dialect's UCAV_PREDICTOR enum.
    pub fn id(self) -> u8 {
        match self {
            PredictorKind::None => 0,
            PredictorKind::Cv => 1,
            PredictorKind::Ca => 2,
            PredictorKind::Smith => 3,
            PredictorKind::AdaptiveSmith => 4,
            PredictorKind::Rbf => 5,
            PredictorKind::Paper => 6,
            PredictorKind::Learned => 7,
        }
    }

    /// Parses a name as `name()` spells it; an unknown name lists the valid ones.
    pub fn parse(name: &str) -> Result<PredictorKind, EstimateError> {
        let wanted = name.trim().to_ascii_lowercase().replace('_', "-");
        PredictorKind::ALL
            .into_iter()
            .find(|k| k.name() == wanted)
            .ok_or_else(|| EstimateError::UnknownPredictor {
                name: name.to_string(),
                valid: PredictorKind::ALL.map(|k| k.name()).join(", "),
            })
    }
}

impl std::fmt::Display for PredictorKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for PredictorKind {
    type Err = EstimateError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        PredictorKind::parse(s)
    }
}

/// Why a predictor or its configuration cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum EstimateError {
    /// A predictor name not in [`PredictorKind::ALL`].
    #[error("unknown predictor `{name}`; valid predictors: {valid}")]
    UnknownPredictor {
        /// The name given.
        name: String,
        /// The valid names, comma-separated.
        valid: String,
    },
    /// An estimator TOML that does not parse or holds a bad value.
    #[error("estimator config {file}: {message}{location}")]
    Config {
        /// The file (or built-in name).
        file: String,
        /// What is wrong.
        message: String,
        /// Where in the file (" at line L"), or empty.
        location: String,
    },
    /// An estimator file that cannot be read.
    #[error("cannot read estimator config {file}: {message}")]
    Io {
        /// The file.
        file: String,
        /// The operating system's reason.
        message: String,
    },
    /// A predictor gain that the longest round trip would make oscillate (K·τ ≥ π/2).
    #[error(
        "predictor `{predictor}`: gain K{index} = {gain} with a round-trip delay of up to \
         {max_delay_s} s gives K·τ = {product:.3} ≥ π/2: the delayed correction of Eq. 36 would \
         oscillate; lower K{index} below {limit:.3} or the delay"
    )]
    DelayedGainUnstable {
        /// The predictor's name.
        predictor: &'static str,
        /// Which gain, K1..K3.
        index: usize,
        /// The gain, 1/s.
        gain: f64,
        /// The longest round-trip delay, s.
        max_delay_s: f64,
        /// K·τ, dimensionless.
        product: f64,
        /// The largest stable gain for that delay, 1/s.
        limit: f64,
    },
    /// A maximum round-trip delay that is negative or not finite, s.
    #[error("invalid maximum round-trip delay {0} s (must be finite and ≥ 0)")]
    BadMaxDelay(f64),
}

/// How far back the causal predictors keep samples, beyond the longest delay.
const HISTORY_MARGIN_S: f64 = 2.0;

/// Builds a predictor. Fails when the delay makes the K correction unstable (K_i·τ_max ≥ π/2).
/// Every predictor comes wrapped so that it never shows a non-finite value (see `finite`);
/// the default one (`learned`) also behind the per-state [`HindcastGuard`] with every causal
/// baseline, so that each path that builds it runs the same predictor.
pub fn build(
    kind: PredictorKind,
    cfg: &EstimatorConfig,
    initial: VerticalState,
    max_round_trip_delay_s: f64,
) -> Result<Box<dyn Predictor>, EstimateError> {
    if !(max_round_trip_delay_s.is_finite() && max_round_trip_delay_s >= 0.0) {
        return Err(EstimateError::BadMaxDelay(max_round_trip_delay_s));
    }
    cfg.validate("estimator config")?;
    if matches!(kind, PredictorKind::Rbf | PredictorKind::Paper) {
        check_delayed_gain(kind, &cfg.rbf.k, max_round_trip_delay_s)?;
    }
    let keep_s = max_round_trip_delay_s + HISTORY_MARGIN_S;
    let inner = build_checked(kind, cfg, initial, keep_s);
    let cfg = cfg.clone();
    let rebuild = Box::new(move |start| build_checked(kind, &cfg, start, keep_s));
    Ok(Box::new(finite::Finite::new(
        inner, rebuild, initial, keep_s,
    )))
}

/// The causal baselines the guard of the default predictor compares it with (the held newest
/// sample, `none`, is always one).
const GUARD_BASELINES: [PredictorKind; 4] = [
    PredictorKind::Cv,
    PredictorKind::Ca,
    PredictorKind::Smith,
    PredictorKind::AdaptiveSmith,
];

/// [`build`] once the configuration and the delay are checked.
fn build_checked(
    kind: PredictorKind,
    cfg: &EstimatorConfig,
    initial: VerticalState,
    keep_s: f64,
) -> Box<dyn Predictor> {
    let plain = build_plain(kind, cfg, initial, keep_s);
    if kind != PredictorKind::default_causal() {
        return plain;
    }
    let baselines = GUARD_BASELINES
        .iter()
        .map(|&b| match b {
            // (its H the integral of its V_y: `ConstantAcceleration::consistent`)
            PredictorKind::Ca => Box::new(ModelPredictor::new(
                b,
                ConstantAcceleration::consistent(cfg.ca.jerk_window_s),
                initial,
                keep_s,
            )) as Box<dyn Predictor>,
            _ => build_plain(b, cfg, initial, keep_s),
        })
        .collect();
    let (short_s, long_s) = guard::GUARD_MEMORY_S;
    Box::new(HindcastGuard::with_candidates(
        plain, baselines, short_s, long_s,
    ))
}

/// One predictor, unwrapped.
fn build_plain(
    kind: PredictorKind,
    cfg: &EstimatorConfig,
    initial: VerticalState,
    keep_s: f64,
) -> Box<dyn Predictor> {
    match kind {
        PredictorKind::None => Box::new(ModelPredictor::new(kind, Hold, initial, keep_s)),
        PredictorKind::Cv => Box::new(ModelPredictor::new(kind, ConstantVelocity, initial, keep_s)),
        PredictorKind::Ca => Box::new(ModelPredictor::new(
            kind,
            ConstantAcceleration::reference(cfg.ca.jerk_window_s),
            initial,
            keep_s,
        )),
        PredictorKind::Smith => Box::new(ModelPredictor::new(
            kind,
            FixedFirstOrder::new(cfg.smith.time_constant_s),
            initial,
            keep_s,
        )),
        PredictorKind::AdaptiveSmith => Box::new(ModelPredictor::new(
            kind,
            AdaptiveFirstOrder::new(cfg),
            initial,
            keep_s,
        )),
        PredictorKind::Rbf => Box::new(rbf::CausalRbf::new(cfg, initial, keep_s)),
        PredictorKind::Paper => Box::new(rbf::PaperPredictor::new(cfg, initial)),
        PredictorKind::Learned => Box::new(learned::LearnedPredictor::new(cfg, initial, keep_s)),
    }
}

/// K_i·τ_max < π/2: the delayed loop x' = −K x(t − τ) is stable only then.
fn check_delayed_gain(
    kind: PredictorKind,
    k: &[f64; 3],
    max_delay_s: f64,
) -> Result<(), EstimateError> {
    for (i, &gain) in k.iter().enumerate() {
        let product = gain * max_delay_s;
        if product >= std::f64::consts::FRAC_PI_2 {
            return Err(EstimateError::DelayedGainUnstable {
                predictor: kind.name(),
                index: i + 1,
                gain,
                max_delay_s,
                product,
                limit: std::f64::consts::FRAC_PI_2 / max_delay_s,
            });
        }
    }
    Ok(())
}

/// The docs/design.md "Estimation" traps found in a configuration, as messages to show at load.
pub fn load_warnings(cfg: &EstimatorConfig, initial: VerticalState) -> Vec<String> {
    let mut warnings = Vec::new();
    for (who, basis) in [("rbf", cfg.rbf.basis), ("paper", cfg.paper.basis)] {
        let net = rbf::Basis::new(&cfg.rbf, basis);
        let peak = net.peak_activation(&initial);
        if peak < rbf::INACTIVE_BASIS_THRESHOLD {
            warnings.push(format!(
                "{who}: the {} RBF basis is inactive at the initial state (H = {} m, V_y = {} m/s, \
                 a_y = {} m/s²): its largest Gaussian is {peak:.3e}, so the network contributes \
                 nothing; use basis = \"normalised\"",
                match basis {
                    BasisKind::Paper => "paper's",
                    BasisKind::Normalised => "normalised",
                },
                initial.altitude_m,
                initial.climb_m_s,
                initial.accel_m_s2
            ));
        }
    }
    if cfg.rbf.sign_mode == SignMode::Sampled {
        warnings.push(
            "rbf: sign_mode = \"sampled\" reuses sign(ỹ) of Eq. 33 sampled at the step start; \
             it chatters every step and biases the forward prediction (about D·τ on a_y); use \
             \"boundary-layer\" or \"step-average\""
                .to_string(),
        );
    }
    let k_max = cfg.rbf.k.iter().cloned().fold(0.0, f64::max);
    if k_max > 0.0 {
        warnings.push(format!(
            "rbf/paper: K_i·τ_max < π/2 limits the round-trip delay to {:.3} s with K = {:?}; \
             build() refuses longer delays",
            std::f64::consts::FRAC_PI_2 / k_max,
            cfg.rbf.k
        ));
    }
    warnings
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_back_and_ids_are_distinct() {
        for kind in PredictorKind::ALL {
            assert_eq!(PredictorKind::parse(kind.name()).unwrap(), kind);
        }
        let mut ids: Vec<u8> = PredictorKind::ALL.iter().map(|k| k.id()).collect();
        ids.sort();
        ids.dedup();
        assert_eq!(ids.len(), PredictorKind::ALL.len());
        assert!(!PredictorKind::Paper.is_causal());
        assert!(PredictorKind::default_causal().is_causal());
        assert_eq!(
            PredictorKind::parse("Adaptive_Smith").unwrap(),
            PredictorKind::AdaptiveSmith
        );
    }

    /// Every causal predictor, the default with its guard too, answers the same at an instant
    /// whether it was asked every millisecond or every 100 ms before: a second-order plant
    /// with a varying command, 50 Hz samples 0.2–0.5 s late, advanced before each sample.
    #[test]
    fn answers_do_not_depend_on_how_often_a_predictor_was_asked() {
        let truth = |t: f64| VerticalState {
            altitude_m: 100.0 + 2.0 * (0.4 * t).sin() + 0.3 * t,
            climb_m_s: 0.8 * (0.4 * t).cos() + 0.3,
            accel_m_s2: -0.32 * (0.4 * t).sin(),
        };
        let command = |t: f64| -0.32 * (0.4 * t + 0.3).sin();
        let cfg = EstimatorConfig::default();
        for kind in PredictorKind::ALL.into_iter().filter(|k| k.is_causal()) {
            let mut often = build(kind, &cfg, truth(0.0), 0.6).unwrap();
            let mut seldom = build(kind, &cfg, truth(0.0), 0.6).unwrap();
            let mut compared = 0;
            for k in 0..30_000u32 {
                let t = f64::from(k) * 0.001;
                for p in [&mut often, &mut seldom] {
                    p.advance(t);
                    if k % 10 == 0 {
                        p.on_command(t, command(t));
                    }
                    if k % 20 == 0 {
                        let delay = 0.35 + 0.15 * (0.7 * t).sin();
                        p.on_sample(t - delay, truth(t - delay));
                    }
                }
                let asked = often.predict(t);
                if k % 100 == 37 {
                    let answer = seldom.predict(t);
                    assert_eq!(asked, answer, "{kind} at {t} s");
                    compared += 1;
                }
            }
            assert_eq!(compared, 300);
        }
    }

    #[test]
    fn unknown_name_lists_valid_names() {
        let err = PredictorKind::parse("kalman").unwrap_err().to_string();
        assert!(
            err.contains("kalman") && err.contains("adaptive-smith") && err.contains("learned")
        );
    }

    #[test]
    fn ids_match_the_dialect() {
        let xml = include_str!("../../dialects/message_definitions/ucav.xml");
        for kind in PredictorKind::ALL {
            let entry = format!(
                "value=\"{}\" name=\"UCAV_PREDICTOR_{}\"",
                kind.id(),
                kind.name().to_ascii_uppercase().replace('-', "_")
            );
            assert!(xml.contains(&entry), "dialect lacks {entry}");
        }
    }

    #[test]
    fn delayed_gain_trap_is_refused_at_build() {
        let cfg = EstimatorConfig::default();
        let x0 = VerticalState::default();
        // K1 = 2: τ_max must stay below π/4 ≈ 0.785 s.
        assert!(build(PredictorKind::Rbf, &cfg, x0, 0.6).is_ok());
        let err = build(PredictorKind::Rbf, &cfg, x0, 0.8)
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("K1") && err.contains("π/2"), "{err}");
        assert!(build(PredictorKind::Paper, &cfg, x0, 1.0).is_err());
        assert!(build(PredictorKind::AdaptiveSmith, &cfg, x0, 5.0).is_ok());
        assert!(build(PredictorKind::None, &cfg, x0, f64::NAN).is_err());
        let warnings = load_warnings(&cfg, x0);
        assert!(warnings.iter().any(|w| w.contains("π/2")));
    }

    #[test]
    fn vanishing_paper_basis_is_reported_at_load() {
        let mut cfg = EstimatorConfig::default();
        let x0 = VerticalState {
            altitude_m: 8001.0,
            climb_m_s: 0.5,
            accel_m_s2: 0.1,
        };
        let warnings = load_warnings(&cfg, x0);
        // `paper` uses the paper's basis by default; `rbf` the normalised one.
        assert!(
            warnings
                .iter()
                .any(|w| w.starts_with("paper:") && w.contains("inactive"))
        );
        assert!(
            !warnings
                .iter()
                .any(|w| w.starts_with("rbf:") && w.contains("inactive"))
        );
        cfg.rbf.basis = BasisKind::Paper;
        let warnings = load_warnings(&cfg, x0);
        assert!(
            warnings
                .iter()
                .any(|w| w.starts_with("rbf:") && w.contains("inactive"))
        );
        // Near the origin the paper's basis is active: no warning.
        cfg.paper.basis = BasisKind::Paper;
        let low = VerticalState::default();
        assert!(
            !load_warnings(&cfg, low)
                .iter()
                .any(|w| w.contains("inactive"))
        );
    }

    #[test]
    fn sampled_sign_is_reported_at_load() {
        let mut cfg = EstimatorConfig::default();
        assert!(
            !load_warnings(&cfg, VerticalState::default())
                .iter()
                .any(|w| w.contains("sign"))
        );
        cfg.rbf.sign_mode = SignMode::Sampled;
        assert!(
            load_warnings(&cfg, VerticalState::default())
                .iter()
                .any(|w| w.contains("sign_mode"))
        );
    }
}
