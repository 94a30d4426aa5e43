//! The estimator parameters (`configs/estimator.toml`): every predictor's settings, with the
//! paper's values (docs/design.md "Estimation") as `Default`. Unknown or missing keys are errors naming key and file.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::EstimateError;

/// The built-in estimator file (the paper's parameters).
pub const BUILTIN_ESTIMATOR_TOML: &str = include_str!("../../configs/estimator.toml");

/// Every predictor's parameters (`configs/estimator.toml`, or a user's TOML).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EstimatorConfig {
    /// Longest RK4 step used when integrating a model over the delay window (≤ 10 ms).
    pub integration_step_s: f64,
    /// The `ca` predictor's parameters.
    pub ca: CaConfig,
    /// The `smith` predictor's parameters.
    pub smith: SmithConfig,
    /// The `adaptive-smith` predictor's parameters.
    pub adaptive_smith: AdaptiveSmithConfig,
    /// The RBF observer's parameters (`rbf`, and `paper` unless overridden).
    pub rbf: RbfConfig,
    /// What the non-causal `paper` predictor changes from `rbf`.
    pub paper: PaperConfig,
    /// The default `learned` predictor's parameters.
    pub learned: LearnedConfig,
}

/// Parameters of the constant-acceleration predictor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CaConfig {
    /// Backward-difference window for the jerk estimate.
    pub jerk_window_s: f64,
}

/// Parameters of the fixed-model Smith predictor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SmithConfig {
    /// T of the fixed CAS model a_y' = (u − a_y)/T.
    pub time_constant_s: f64,
}

/// Parameters of the adaptive Smith predictor (RLS on a first-order CAS model).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdaptiveSmithConfig {
    /// State-variable filter w/(s + w).
    pub filter_rad_s: f64,
    /// RLS forgetting exp(−dt / forgetting_time_s).
    pub forgetting_time_s: f64,
    /// Initial (c, b) of a_y' = c (u − a_y) + b.
    pub theta0: [f64; 2],
    /// Initial RLS covariance diagonal of (c, b).
    pub p0: [f64; 2],
    /// Smallest identified c accepted, 1/s.
    pub c_min: f64,
    /// Largest identified c accepted, 1/s.
    pub c_max: f64,
}

/// Which RBF basis the observer uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BasisKind {
    /// The paper's 3-7-1 net on [H, V_y, a_y] (vanishes at H ≈ 8000 m: docs/design.md "Estimation" trap).
    Paper,
    /// Gaussians on a_y only, centres `normalised_centres_m_s2`, width `normalised_width_m_s2`.
    Normalised,
}

/// How the sliding term v = −D sign(ỹ) of Eq. 33 is evaluated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SignMode {
    /// sat(ỹ/φ) with φ = `boundary_layer`, evaluated at every RK4 stage.
    BoundaryLayer,
    /// sign(ỹ) at every stage; the forward model uses its step average.
    StepAverage,
    /// sign(ỹ) sampled at the step start and reused (the biased trap; for demonstration).
    Sampled,
}

/// Parameters of the RBF observer and predictor (paper Eqs. 24, 33–36).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RbfConfig {
    /// Which basis the observer's network uses.
    pub basis: BasisKind,
    /// Paper basis: centres per input (7 each) and common width.
    pub paper_centres_h_m: Vec<f64>,
    /// Paper basis: centres on V_y, m/s.
    pub paper_centres_vy_m_s: Vec<f64>,
    /// Paper basis: centres on a_y, m/s².
    pub paper_centres_ay_m_s2: Vec<f64>,
    /// Paper basis: the Gaussians' common width.
    pub paper_width: f64,
    /// Normalised basis: centres on a_y, m/s².
    pub normalised_centres_m_s2: Vec<f64>,
    /// Normalised basis: the Gaussians' width, m/s².
    pub normalised_width_m_s2: f64,
    /// Observer gains Γ1..Γ3 (Eq. 24).
    pub gamma: [f64; 3],
    /// Adaptive gains F1, F2 and leakage κ (Eq. 34).
    pub f1: f64,
    /// Adaptive gain F2 (Eq. 34).
    pub f2: f64,
    /// Leakage κ of the adaptive law (Eq. 34).
    pub kappa: f64,
    /// Sliding gains D1, D2 (Eq. 33).
    pub d1: f64,
    /// Sliding gain D2 (Eq. 33).
    pub d2: f64,
    /// How sign(ỹ) of the sliding term is evaluated.
    pub sign_mode: SignMode,
    /// Boundary-layer width φ of sat(ỹ/φ), in the units of ỹ.
    pub boundary_layer: f64,
    /// Pole of L⁻¹(s) = 1/(s + p) filtering the adaptive law's regressor.
    pub regressor_filter_pole: f64,
    /// Predictor gains K1..K3 (Eq. 36).
    pub k: [f64; 3],
    /// Longest observer integration step.
    pub observer_step_s: f64,
}

/// What the non-causal `paper` predictor uses instead of the `rbf` settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PaperConfig {
    /// The non-causal `paper` predictor's basis (the paper's own by default).
    pub basis: BasisKind,
    /// The sliding term's evaluation inside `paper`'s observer. `sampled` is safe here: the
    /// predictor reuses only the observer's step-averaged a_y slope, never the sampled sign.
    pub sign_mode: SignMode,
}

/// Parameters of the default `learned` predictor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LearnedConfig {
    /// Grid of the identified discrete-time model.
    pub grid_step_s: f64,
    /// Autoregressive order (past a_y differences) and input order (past command means).
    pub accel_order: usize,
    /// Input order: past command means in the model.
    pub command_order: usize,
    /// Memory of the identification with clean telemetry, s.
    pub forgetting_time_s: f64,
    /// The memory while the telemetry is noisy (the filter smooths it).
    pub noisy_forgetting_time_s: f64,
    /// Initial parameter covariance (the prior information 1/p0 is forgotten like data).
    pub p0: f64,
    /// The least-squares ridge δ (a floor under the information matrix: directions the flight
    /// does not excite stay at 0).
    pub ridge: f64,
    /// Samples further apart than this many grid steps are not used for identification.
    pub max_sample_gap_steps: f64,
    /// Model updates before the learned model is trusted at all.
    pub warmup_updates: usize,
    /// Hindcast: how often, and the averaging time of the squared hindcast errors.
    pub hindcast_interval_s: f64,
    /// Averaging time of the squared hindcast errors, s.
    pub hindcast_time_constant_s: f64,
    /// The learned model is used for a state while its hindcast error is below this fraction
    /// of the best baseline's.
    pub fallback_ratio: f64,
    /// Telemetry filter: the largest PSD of the white snap driving its jerk (m²/s⁷: how fast
    /// a_y may bend; six filters, one a decade from it down, and the one that forecasts best
    /// is shown), of the IMU bias's random walk (m²/s⁵), and the averaging time of the
    /// measured sample noise.
    pub filter_snap_psd: f64,
    /// PSD of the IMU bias's random walk, m²/s⁵.
    pub filter_bias_walk_psd: f64,
    /// Averaging time of the measured sample noise, s.
    pub noise_time_constant_s: f64,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        let seven = |scale: f64| (-3..=3).map(|j| scale * j as f64).collect::<Vec<_>>();
        Self {
            integration_step_s: 0.01,
            ca: CaConfig {
                jerk_window_s: 0.05,
            },
            smith: SmithConfig {
                time_constant_s: 0.5,
            },
            adaptive_smith: AdaptiveSmithConfig {
                filter_rad_s: 4.0,
                forgetting_time_s: 20.0,
                theta0: [2.0, 0.0],
                p0: [100.0, 1.0],
                c_min: 0.2,
                c_max: 20.0,
            },
            rbf: RbfConfig {
                basis: BasisKind::Normalised,
                paper_centres_h_m: seven(10000.0 / 3.0),
                paper_centres_vy_m_s: seven(50.0 / 3.0),
                paper_centres_ay_m_s2: seven(1.0),
                paper_width: 15.0,
                normalised_centres_m_s2: seven(2.0),
                normalised_width_m_s2: 2.0,
                gamma: [40.0, 40.0, 50.0],
                f1: 15000.0,
                f2: 15000.0,
                kappa: 0.01,
                d1: 0.5,
                d2: 0.5,
                sign_mode: SignMode::BoundaryLayer,
                boundary_layer: 0.01,
                regressor_filter_pole: 0.5,
                k: [2.0, 1.5, 1.5],
                observer_step_s: 0.001,
            },
            paper: PaperConfig {
                basis: BasisKind::Paper,
                sign_mode: SignMode::Sampled,
            },
            learned: LearnedConfig {
                grid_step_s: 0.01,
                // 5 past a_y differences: with 4 the built-in vehicle's realistic V_y and a_y
                // were 4–6 % worse (`sweep`, 20 seeds) and 30 instead of 26 of 384 JSBSim
                // exact-sensor cells over 1.05 of the best baseline; 6 gave 31 (docs/results.md).
                accel_order: 5,
                command_order: 4,
                forgetting_time_s: 1.5,
                noisy_forgetting_time_s: 8.0,
                p0: 100.0,
                ridge: 1e-6,
                max_sample_gap_steps: 2.5,
                warmup_updates: 200,
                hindcast_interval_s: 0.05,
                hindcast_time_constant_s: 5.0,
                fallback_ratio: 1.0,
                filter_snap_psd: 10000.0,
                filter_bias_walk_psd: 1e-6,
                noise_time_constant_s: 5.0,
            },
        }
    }
}

impl EstimatorConfig {
    /// `paper` / `default` (the built-in file) or a path to a TOML file.
    pub fn load(name_or_path: &str) -> Result<Self, EstimateError> {
        match name_or_path {
            "paper" | "default" => {
                Self::from_toml_str(BUILTIN_ESTIMATOR_TOML, "built-in estimator")
            }
            path => {
                let text =
                    std::fs::read_to_string(Path::new(path)).map_err(|e| EstimateError::Io {
                        file: path.to_string(),
                        message: e.to_string(),
                    })?;
                Self::from_toml_str(&text, path)
            }
        }
    }

    /// Parses a TOML text; `origin` names the file in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, EstimateError> {
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct File {
            estimator: EstimatorConfig,
        }
        let file: File = toml::from_str(text).map_err(|e| EstimateError::Config {
            file: origin.to_string(),
            message: e.message().to_string(),
            location: e
                .span()
                .map(|s| format!(" (at byte {})", s.start))
                .unwrap_or_default(),
        })?;
        file.estimator.validate(origin)?;
        Ok(file.estimator)
    }

    /// Range checks on values serde cannot express.
    pub fn validate(&self, origin: &str) -> Result<(), EstimateError> {
        let bad = |key: &str, why: &str| {
            Err(EstimateError::Config {
                file: origin.to_string(),
                message: format!("`{key}` {why}"),
                location: String::new(),
            })
        };
        let positive = [
            ("estimator.integration_step_s", self.integration_step_s),
            ("estimator.ca.jerk_window_s", self.ca.jerk_window_s),
            (
                "estimator.smith.time_constant_s",
                self.smith.time_constant_s,
            ),
            (
                "estimator.adaptive_smith.filter_rad_s",
                self.adaptive_smith.filter_rad_s,
            ),
            (
                "estimator.adaptive_smith.forgetting_time_s",
                self.adaptive_smith.forgetting_time_s,
            ),
            ("estimator.adaptive_smith.c_min", self.adaptive_smith.c_min),
            ("estimator.rbf.paper_width", self.rbf.paper_width),
            (
                "estimator.rbf.normalised_width_m_s2",
                self.rbf.normalised_width_m_s2,
            ),
            ("estimator.rbf.boundary_layer", self.rbf.boundary_layer),
            ("estimator.rbf.observer_step_s", self.rbf.observer_step_s),
            ("estimator.learned.grid_step_s", self.learned.grid_step_s),
            (
                "estimator.learned.forgetting_time_s",
                self.learned.forgetting_time_s,
            ),
            (
                "estimator.learned.noisy_forgetting_time_s",
                self.learned.noisy_forgetting_time_s,
            ),
            ("estimator.learned.p0", self.learned.p0),
            ("estimator.learned.ridge", self.learned.ridge),
            (
                "estimator.learned.max_sample_gap_steps",
                self.learned.max_sample_gap_steps,
            ),
            (
                "estimator.learned.hindcast_interval_s",
                self.learned.hindcast_interval_s,
            ),
            (
                "estimator.learned.hindcast_time_constant_s",
                self.learned.hindcast_time_constant_s,
            ),
            (
                "estimator.learned.fallback_ratio",
                self.learned.fallback_ratio,
            ),
            (
                "estimator.learned.filter_snap_psd",
                self.learned.filter_snap_psd,
            ),
            (
                "estimator.learned.filter_bias_walk_psd",
                self.learned.filter_bias_walk_psd,
            ),
            (
                "estimator.learned.noise_time_constant_s",
                self.learned.noise_time_constant_s,
            ),
        ];
        for (key, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(key, &format!("must be a positive finite number, got {v}"));
            }
        }
        if self.integration_step_s > 0.01 {
            return bad("estimator.integration_step_s", "must be at most 0.01 s");
        }
        if self.adaptive_smith.c_max < self.adaptive_smith.c_min {
            return bad("estimator.adaptive_smith.c_max", "must be at least c_min");
        }
        let finite_lists: [(&str, &[f64]); 9] = [
            (
                "estimator.adaptive_smith.theta0",
                &self.adaptive_smith.theta0,
            ),
            ("estimator.adaptive_smith.p0", &self.adaptive_smith.p0),
            (
                "estimator.rbf.paper_centres_h_m",
                &self.rbf.paper_centres_h_m,
            ),
            (
                "estimator.rbf.paper_centres_vy_m_s",
                &self.rbf.paper_centres_vy_m_s,
            ),
            (
                "estimator.rbf.paper_centres_ay_m_s2",
                &self.rbf.paper_centres_ay_m_s2,
            ),
            (
                "estimator.rbf.normalised_centres_m_s2",
                &self.rbf.normalised_centres_m_s2,
            ),
            ("estimator.rbf.gamma", &self.rbf.gamma),
            ("estimator.rbf.k", &self.rbf.k),
            (
                "estimator.rbf.f1/f2/kappa/d1/d2/regressor_filter_pole",
                &[
                    self.rbf.f1,
                    self.rbf.f2,
                    self.rbf.kappa,
                    self.rbf.d1,
                    self.rbf.d2,
                    self.rbf.regressor_filter_pole,
                ],
            ),
        ];
        for (key, values) in finite_lists {
            if values.iter().any(|v| !v.is_finite()) {
                return bad(key, "must hold finite numbers");
            }
        }
        let n = self.rbf.paper_centres_h_m.len();
        if n == 0
            || self.rbf.paper_centres_vy_m_s.len() != n
            || self.rbf.paper_centres_ay_m_s2.len() != n
        {
            return bad(
                "estimator.rbf.paper_centres_*",
                "must be non-empty and of equal length (one centre per neuron)",
            );
        }
        if self.rbf.normalised_centres_m_s2.is_empty() {
            return bad("estimator.rbf.normalised_centres_m_s2", "must not be empty");
        }
        if !(1..=8).contains(&self.learned.accel_order) {
            return bad("estimator.learned.accel_order", "must be in 1..=8");
        }
        if !(1..=8).contains(&self.learned.command_order) {
            return bad("estimator.learned.command_order", "must be in 1..=8");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_file_is_the_paper_default() {
        let loaded = EstimatorConfig::load("paper").unwrap();
        assert_eq!(loaded, EstimatorConfig::default());
    }

    #[test]
    fn unknown_key_is_named_with_the_file() {
        let text = BUILTIN_ESTIMATOR_TOML.replace("jerk_window_s", "jerk_windw_s");
        let err = EstimatorConfig::from_toml_str(&text, "my.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("my.toml"), "{err}");
        assert!(err.contains("jerk_windw_s"), "{err}");
    }

    #[test]
    fn missing_key_is_named_with_the_file() {
        let text = BUILTIN_ESTIMATOR_TOML.replace("time_constant_s = 0.5", "");
        let err = EstimatorConfig::from_toml_str(&text, "my.toml")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("my.toml") && err.contains("time_constant_s"),
            "{err}"
        );
    }

    #[test]
    fn bad_values_are_rejected() {
        let text = BUILTIN_ESTIMATOR_TOML
            .replace("integration_step_s = 0.01", "integration_step_s = 0.05");
        assert!(EstimatorConfig::from_toml_str(&text, "x").is_err());
        let text = BUILTIN_ESTIMATOR_TOML.replace("f1 = 15000.0", "f1 = nan");
        let err = EstimatorConfig::from_toml_str(&text, "x")
            .unwrap_err()
            .to_string();
        assert!(err.contains("f1"), "{err}");
        assert!(EstimatorConfig::load("/nonexistent/estimator.toml").is_err());
    }
}
