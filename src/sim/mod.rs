//! The simulated UCAV: paper Eq. 1 with the parametric aerodynamics, actuator, control
//! augmentation system and trim of docs/design.md, "The simulated vehicle", integrated by
//! fixed-step RK4, and the sensors its telemetry reports through (docs/design.md, "Sensors").
//! Time is an input: `Vehicle::step` advances the state by `dt_s` and never reads a clock.
//!
//! CONTRACT (owned by the sim work; other modules rely on these names and signatures):
//! - `Airframe::load(name_or_path) -> Result<Airframe, SimError>` (built-ins `ucav-a`, `ucav-b`,
//!   `ucav-c`), `Airframe::from_toml_str(text, origin)`, `airframe.name()`, `airframe.h0_m()`.
//! - `Scenario::load(name_or_path)`, fields `name`, `duration_s`, `dt_s`, `h_init_m: Option<f64>`,
//!   `estimator_offset: [f64; 3]`; `scenario.command_m_s2(t_s)`,
//!   `scenario.disturbance_accel_m_s2(t_s)`; `scenario.stage_inputs()` (the same signals for an
//!   integrator's closely spaced stage times).
//! - `Vehicle::trimmed(&Airframe, altitude_m) -> Result<Vehicle, SimError>`;
//!   `vehicle.step(dt_s, &dyn Fn(f64) -> f64 /*command at stage time*/, &dyn Fn(f64) -> f64
//!   /*a_d at stage time*/) -> Result<(), SimError>`; `vehicle.state() -> VehicleState`;
//!   `vehicle.time_s()`; `vehicle.airframe()`.
//! - `SensorConfig` (`Ideal` | `Realistic(RealisticSensors)`, the airframe's `[sensors]` table,
//!   `airframe.sensors()`, `SensorConfig::parse_mode`), `SensorModel::new(&SensorConfig, seed)`,
//!   `model.sense(t_s, &VehicleState) -> SensedState`.
//! - `step_response(&Airframe, step_m_s2, duration_s) -> Result<StepResponse, SimError>`.
//!
//! Files: `atmosphere` (ISA), `airframe` (config + aerodynamic coefficients), `actuator` (servo,
//! backlash, dead zone), `cas` (control augmentation), `vehicle` (Eq. 1, trim, RK4), `scenario`
//! (pilot command and disturbance), `sensors` (what the telemetry reports), `step_response`
//! (rise time, overshoot, chatter); for speed, `air_data` (q̄ and the Mach terms as polynomials
//! around an exact ISA anchor) and `trig` (sin and cos near an exact anchor), both within ~1e-15
//! of the direct formulas.

mod actuator;
mod air_data;
mod airframe;
mod atmosphere;
mod cas;
mod scenario;
mod sensors;
mod step_response;
mod trig;
mod vehicle;

#[cfg(test)]
mod reference_check;

pub use actuator::Actuator;
pub use airframe::{Aero, Airframe, BUILTIN_AIRFRAMES};
pub use atmosphere::{Atmosphere, ISA_MAX_ALTITUDE_M, ISA_MIN_ALTITUDE_M};
pub use cas::CasGains;
pub use scenario::{BUILTIN_SCENARIOS, Scenario, Sine, StageInputs, Step};
pub use sensors::{
    RealisticSensors, SensedState, SensorConfig, SensorModel, body_specific_force_m_s2,
    vertical_accel_from_imu_m_s2,
};
pub use step_response::{STEP_COMMAND_M_S2, STEP_DURATION_S, StepResponse, step_response};
pub use vehicle::{MAX_ALPHA_RAD, Vehicle};

/// Everything the outside sees of the vehicle at one instant (outputs evaluated with the
/// command and disturbance at that instant).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct VehicleState {
    /// Simulation time, s.
    pub time_s: f64,
    /// Altitude H, m.
    pub altitude_m: f64,
    /// Climb rate V_y, m/s (positive up).
    pub climb_m_s: f64,
    /// Vertical acceleration a_y, m/s² (positive up).
    pub accel_m_s2: f64,
    /// Angle of attack, rad.
    pub alpha_rad: f64,
    /// Pitch rate q, rad/s.
    pub pitch_rate_rad_s: f64,
    /// Pitch angle θ, rad.
    pub pitch_rad: f64,
    /// Elevator after servo, backlash and dead zone.
    pub elevator_rad: f64,
    /// Servo position before backlash and dead zone, rad.
    pub servo_rad: f64,
    /// The CAS integrator's state, rad.
    pub cas_integrator_rad: f64,
    /// Mach number.
    pub mach: f64,
    /// Dynamic pressure q̄, Pa.
    pub dynamic_pressure_pa: f64,
    /// The command the CAS tracked during the last step.
    pub applied_command_m_s2: f64,
    /// True airspeed (held at the airframe's V0), m/s.
    pub airspeed_m_s: f64,
}

/// Every way loading or flying the vehicle can fail; each names what it was about.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A config file that cannot be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// Malformed TOML, unknown key or missing key (the message names the key).
    #[error("{origin}: {message}")]
    Config {
        /// The config (built-in name or file).
        origin: String,
        /// What is wrong, naming the key.
        message: String,
    },
    /// A parameter that is non-finite or physically meaningless.
    #[error("{origin}: `{key}` = {value}: {reason}")]
    InvalidParameter {
        /// The config (built-in name or file).
        origin: String,
        /// The key, dotted (`cas.kq`).
        key: String,
        /// Its value.
        value: f64,
        /// What it must be.
        reason: String,
    },
    /// An altitude outside the standard atmosphere's table.
    #[error("altitude {altitude_m} m is outside the ISA range {min_m}..{max_m} m")]
    OutsideAtmosphere {
        /// The altitude asked for, m.
        altitude_m: f64,
        /// The table's lowest altitude, m.
        min_m: f64,
        /// The table's highest altitude, m.
        max_m: f64,
    },
    /// No trimmed level flight at that altitude.
    #[error("airframe {airframe}: cannot trim at {altitude_m} m: {reason}")]
    Trim {
        /// The airframe's name.
        airframe: String,
        /// The trim altitude, m.
        altitude_m: f64,
        /// Why the trim failed.
        reason: String,
    },
    /// The vehicle left the flight envelope; the state is the one before the failed step.
    #[error("airframe {airframe} left the envelope at t = {time_s:.3} s: {reason}")]
    Envelope {
        /// The airframe's name.
        airframe: String,
        /// When it left, s.
        time_s: f64,
        /// Which limit it crossed.
        reason: String,
    },
    /// A function argument out of its range.
    #[error("invalid argument `{name}` = {value}: {reason}")]
    InvalidArgument {
        /// The argument's name.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        reason: &'static str,
    },
}

/// Reads a built-in config by name, else the file at `name_or_path`.
fn read_config(
    name_or_path: &str,
    builtins: &[(&'static str, &'static str)],
) -> Result<(String, String), SimError> {
    if let Some((name, text)) = builtins.iter().find(|(name, _)| *name == name_or_path) {
        return Ok(((*text).to_string(), format!("built-in `{name}`")));
    }
    let text = std::fs::read_to_string(name_or_path).map_err(|source| SimError::Io {
        path: name_or_path.to_string(),
        source,
    })?;
    Ok((text, name_or_path.to_string()))
}

/// Parses TOML into `T`, turning the parser's complaint (unknown/missing key, syntax) into an
/// error that names the file and the line.
fn parse_toml<T: serde::de::DeserializeOwned>(text: &str, origin: &str) -> Result<T, SimError> {
    toml::from_str(text).map_err(|err| {
        let location = err
            .span()
            .map(|span| {
                let line = text[..span.start.min(text.len())].matches('\n').count() + 1;
                format!("line {line}: ")
            })
            .unwrap_or_default();
        SimError::Config {
            origin: origin.to_string(),
            message: format!("{location}{}", err.message().trim()),
        }
    })
}

/// Checks one parameter: finite and satisfying `ok`, else an error naming `key` and `origin`.
fn check_param(
    origin: &str,
    key: &str,
    value: f64,
    ok: impl Fn(f64) -> bool,
    requirement: &str,
) -> Result<f64, SimError> {
    if !value.is_finite() {
        return Err(SimError::InvalidParameter {
            origin: origin.to_string(),
            key: key.to_string(),
            value,
            reason: "must be finite".to_string(),
        });
    }
    if !ok(value) {
        return Err(SimError::InvalidParameter {
            origin: origin.to_string(),
            key: key.to_string(),
            value,
            reason: format!("must be {requirement}"),
        });
    }
    Ok(value)
}
