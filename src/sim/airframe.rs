//! Airframe configuration (docs/design.md, "Files and commands": `[airframe]`, `[aero]`,
//! `[actuator]`, `[cas]`, optional `[sensors]`), its validation, and the parametric aerodynamic
//! coefficients (docs/design.md, "The simulated vehicle": lift and pitching moment
//! as functions of alpha, elevator, pitch rate and Mach).

use serde::Deserialize;

use super::actuator::Actuator;
use super::atmosphere::{Atmosphere, ISA_MAX_ALTITUDE_M, ISA_MIN_ALTITUDE_M};
use super::cas::CasGains;
use super::sensors::SensorConfig;
use super::{SimError, check_param, parse_toml, read_config};
use crate::DEG_PER_RAD_PAPER;

/// Built-in airframes, selectable by name wherever a path is accepted.
pub const BUILTIN_AIRFRAMES: &[(&str, &str)] = &[
    ("ucav-a", include_str!("../../configs/ucav-a.toml")),
    ("ucav-b", include_str!("../../configs/ucav-b.toml")),
    ("ucav-c", include_str!("../../configs/ucav-c.toml")),
];

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct AirframeFile {
    airframe: AirframeSection,
    aero: Aero,
    actuator: ActuatorSection,
    cas: CasGains,
    /// `[sensors]` table or `sensors = "ideal"`; absent = realistic defaults.
    #[serde(default)]
    sensors: SensorConfig,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct AirframeSection {
    name: String,
    mass_kg: f64,
    iyy_kg_m2: f64,
    ref_area_m2: f64,
    ref_length_m: f64,
    h0_m: f64,
    v0_m_s: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ActuatorSection {
    t_s: f64,
    rate_max_deg_s: f64,
    pos_max_deg: f64,
    backlash_deg: f64,
    dead_zone_deg: f64,
}

/// Parameters of the aerodynamic model (docs/design.md, "The simulated vehicle"),
/// dimensionless, angles in rad.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct Aero {
    /// Lift coefficient at zero alpha and elevator, CL0.
    pub cl0: f64,
    /// Lift slope away from Mach 1, CLa0, 1/rad.
    pub cla0: f64,
    /// Lift per elevator deflection, CLd, 1/rad.
    pub cld: f64,
    /// Stall angle alpha_s of the lift curve's cubic softening, rad.
    pub alpha_s_rad: f64,
    /// Peak transonic rise kL_bump of the lift slope (fraction of CLa0).
    pub kl_bump: f64,
    /// Width Ma_bump_w of the transonic lift bump, in Mach.
    pub ma_bump_w: f64,
    /// Subsonic static margin SM_sub (negative: statically unstable).
    pub sm_sub: f64,
    /// Change dSM of the static margin through the transonic region.
    pub dsm: f64,
    /// Width Ma_trans_w of the static margin's transition, in Mach.
    pub ma_trans_w: f64,
    /// Pitching moment coefficient at zero alpha, CM0.
    pub cm0: f64,
    /// Cubic pitching moment coefficient CM3, 1/rad³.
    pub cm3: f64,
    /// Pitching moment per elevator deflection, CMd, 1/rad.
    pub cmd: f64,
    /// Pitch damping CMq (per q cbar/(2 V0)).
    pub cmq: f64,
}

impl Aero {
    /// C_Lα(Ma) = CLa0 kL(Ma), with the transonic bump kL = 1 + kL_bump exp(−((Ma−1)/w)²).
    #[inline]
    pub fn lift_slope(&self, mach: f64) -> f64 {
        self.lift_slope_with_bump(self.bump_exponent(mach).exp())
    }

    /// −((Ma − 1)/w)², the exponent of the transonic lift bump.
    pub(crate) fn bump_exponent(&self, mach: f64) -> f64 {
        let x = (mach - 1.0) / self.ma_bump_w;
        -x * x
    }

    /// C_Lα from the bump exp(−((Ma − 1)/w)²).
    pub(crate) fn lift_slope_with_bump(&self, bump: f64) -> f64 {
        self.cla0 * (1.0 + self.kl_bump * bump)
    }

    /// SM(Ma) = SM_sub + dSM ½(1 + tanh((Ma − 1)/w)); negative means statically unstable.
    #[inline]
    pub fn static_margin(&self, mach: f64) -> f64 {
        // ½(1 + tanh x) = 1 − 1/(e^{2x} + 1): one exp instead of libm's slower tanh (this
        // runs at every RK4 stage); e^{2x} overflowing to inf still gives the limit 1.
        self.static_margin_with_transition(self.transition_exponent(mach).exp())
    }

    /// 2 (Ma − 1)/w, the exponent of the static margin's transonic shift.
    pub(crate) fn transition_exponent(&self, mach: f64) -> f64 {
        2.0 * (mach - 1.0) / self.ma_trans_w
    }

    /// SM from e^{2 (Ma − 1)/w}.
    pub(crate) fn static_margin_with_transition(&self, e2x: f64) -> f64 {
        self.sm_sub + self.dsm * (1.0 - 1.0 / (e2x + 1.0))
    }

    /// C_L with the cubic stall softening alpha − alpha³/(3 alpha_s²).
    #[inline]
    pub fn lift_coefficient(&self, lift_slope: f64, alpha_rad: f64, elevator_rad: f64) -> f64 {
        let alpha_eff = alpha_rad - alpha_rad.powi(3) / (3.0 * self.alpha_s_rad * self.alpha_s_rad);
        self.cl0 + lift_slope * alpha_eff + self.cld * elevator_rad
    }

    /// C_M without the elevator term: CM0 − SM C_Lα alpha + CM3 alpha³ + CMq q cbar/(2 V0).
    #[inline]
    pub fn moment_without_elevator(
        &self,
        lift_slope: f64,
        static_margin: f64,
        alpha_rad: f64,
        pitch_damping_term: f64,
    ) -> f64 {
        self.cm0 - static_margin * lift_slope * alpha_rad
            + self.cm3 * alpha_rad.powi(3)
            + self.cmq * pitch_damping_term
    }
}

/// A validated airframe: body, aerodynamics, actuator and CAS, all SI and rad.
#[derive(Debug, Clone, PartialEq)]
pub struct Airframe {
    name: String,
    origin: String,
    mass_kg: f64,
    iyy_kg_m2: f64,
    ref_area_m2: f64,
    ref_length_m: f64,
    h0_m: f64,
    v0_m_s: f64,
    aero: Aero,
    actuator: Actuator,
    cas: CasGains,
    sensors: SensorConfig,
}

impl Airframe {
    /// A built-in name (`ucav-a`, `ucav-b`, `ucav-c`) or a path to a TOML file.
    pub fn load(name_or_path: &str) -> Result<Airframe, SimError> {
        let (text, origin) = read_config(name_or_path, BUILTIN_AIRFRAMES)?;
        Airframe::from_toml_str(&text, &origin)
    }

    /// Parses and validates `text`; `origin` (a file name) goes into every error message.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Airframe, SimError> {
        let file: AirframeFile = parse_toml(text, origin)?;
        let positive = |key: &str, v: f64| check_param(origin, key, v, |v| v > 0.0, "> 0");
        let non_negative = |key: &str, v: f64| check_param(origin, key, v, |v| v >= 0.0, ">= 0");
        let finite = |key: &str, v: f64| check_param(origin, key, v, |_| true, "");

        let body = &file.airframe;
        let h0_m = check_param(
            origin,
            "airframe.h0_m",
            body.h0_m,
            |h| (ISA_MIN_ALTITUDE_M..=ISA_MAX_ALTITUDE_M).contains(&h),
            "inside the ISA range -500..20000 m",
        )?;
        let v0_m_s = positive("airframe.v0_m_s", body.v0_m_s)?;

        let a = &file.aero;
        finite("aero.cl0", a.cl0)?;
        positive("aero.cla0", a.cla0)?;
        finite("aero.cld", a.cld)?;
        positive("aero.alpha_s_rad", a.alpha_s_rad)?;
        non_negative("aero.kl_bump", a.kl_bump)?;
        positive("aero.ma_bump_w", a.ma_bump_w)?;
        finite("aero.sm_sub", a.sm_sub)?;
        finite("aero.dsm", a.dsm)?;
        positive("aero.ma_trans_w", a.ma_trans_w)?;
        finite("aero.cm0", a.cm0)?;
        finite("aero.cm3", a.cm3)?;
        // Trim solves C_M = 0 for the elevator: it needs elevator authority.
        check_param(origin, "aero.cmd", a.cmd, |v| v != 0.0, "non-zero")?;
        finite("aero.cmq", a.cmq)?;

        let act = &file.actuator;
        let actuator = Actuator {
            time_constant_s: positive("actuator.t_s", act.t_s)?,
            rate_max_rad_s: positive("actuator.rate_max_deg_s", act.rate_max_deg_s)?
                / DEG_PER_RAD_PAPER,
            position_max_rad: positive("actuator.pos_max_deg", act.pos_max_deg)?
                / DEG_PER_RAD_PAPER,
            backlash_rad: non_negative("actuator.backlash_deg", act.backlash_deg)?
                / DEG_PER_RAD_PAPER,
            dead_zone_rad: non_negative("actuator.dead_zone_deg", act.dead_zone_deg)?
                / DEG_PER_RAD_PAPER,
        };
        file.cas.validate(origin)?;
        file.sensors.validate(origin)?;

        Ok(Airframe {
            name: body.name.clone(),
            origin: origin.to_string(),
            mass_kg: positive("airframe.mass_kg", body.mass_kg)?,
            iyy_kg_m2: positive("airframe.iyy_kg_m2", body.iyy_kg_m2)?,
            ref_area_m2: positive("airframe.ref_area_m2", body.ref_area_m2)?,
            ref_length_m: positive("airframe.ref_length_m", body.ref_length_m)?,
            h0_m,
            v0_m_s,
            aero: file.aero,
            actuator,
            cas: file.cas,
            sensors: file.sensors,
        })
    }

    /// The airframe's name (`ucav-a`, ...).
    pub fn name(&self) -> &str {
        &self.name
    }
    /// Where it was loaded from (a path or `built-in ...`).
    pub fn origin(&self) -> &str {
        &self.origin
    }
    /// Mass, kg.
    pub fn mass_kg(&self) -> f64 {
        self.mass_kg
    }
    /// Pitch moment of inertia Iyy, kg m².
    pub fn iyy_kg_m2(&self) -> f64 {
        self.iyy_kg_m2
    }
    /// Reference (wing) area S, m².
    pub fn ref_area_m2(&self) -> f64 {
        self.ref_area_m2
    }
    /// Mean aerodynamic chord cbar.
    pub fn ref_length_m(&self) -> f64 {
        self.ref_length_m
    }
    /// Design altitude (Table 1).
    pub fn h0_m(&self) -> f64 {
        self.h0_m
    }
    /// Airspeed, held constant (the paper has no V equation).
    pub fn v0_m_s(&self) -> f64 {
        self.v0_m_s
    }
    /// The aerodynamic coefficients.
    pub fn aero(&self) -> &Aero {
        &self.aero
    }
    /// The elevator actuator's parameters.
    pub fn actuator(&self) -> &Actuator {
        &self.actuator
    }
    /// The control augmentation system's gains.
    pub fn cas_gains(&self) -> &CasGains {
        &self.cas
    }
    /// How its standard telemetry is sensed (the `[sensors]` table).
    pub fn sensors(&self) -> &SensorConfig {
        &self.sensors
    }
    /// The same airframe with other sensors (e.g. `--sensors ideal`).
    pub fn with_sensors(&self, sensors: SensorConfig) -> Result<Airframe, SimError> {
        sensors.validate(&self.origin)?;
        Ok(Airframe {
            sensors,
            ..self.clone()
        })
    }
    /// The same airframe with other CAS gains (e.g. set as MAVLink parameters).
    pub fn with_cas_gains(&self, gains: CasGains) -> Result<Airframe, SimError> {
        gains.validate(&self.origin)?;
        Ok(Airframe {
            cas: gains,
            ..self.clone()
        })
    }
    /// q̄ at the design point, the reference of the optional gain scheduling.
    pub fn design_dynamic_pressure_pa(&self) -> f64 {
        // h0 was validated inside the ISA range at load.
        Atmosphere::at(self.h0_m)
            .map(|atm| 0.5 * atm.density_kg_m3 * self.v0_m_s * self.v0_m_s)
            .unwrap_or(f64::NAN)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const UCAV_A: &str = include_str!("../../configs/ucav-a.toml");

    fn load_err(text: &str) -> String {
        Airframe::from_toml_str(text, "test.toml")
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn builtins_load_and_match_table_1() {
        let a = Airframe::load("ucav-a").unwrap();
        assert_eq!(a.name(), "UCAV-A");
        assert_eq!((a.mass_kg(), a.iyy_kg_m2()), (260.0, 1305.0));
        assert_eq!((a.h0_m(), a.v0_m_s()), (12000.0, 246.0));
        assert_eq!(a.actuator().backlash_rad, 0.2 / 57.3);
        assert_eq!(a.actuator().dead_zone_rad, 0.15 / 57.3);
        let b = Airframe::load("ucav-b").unwrap();
        assert_eq!(
            (b.mass_kg(), b.ref_area_m2(), b.ref_length_m()),
            (480.0, 0.279, 6.9)
        );
        assert_eq!(b.cas_gains().kq, 0.528123);
        let c = Airframe::load("ucav-c").unwrap();
        assert_ne!(c.mass_kg(), a.mass_kg());
    }

    #[test]
    fn a_file_path_loads() {
        let dir = std::env::temp_dir().join(format!("ucavlink-sim-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("mine.toml");
        std::fs::write(&path, UCAV_A.replace("UCAV-A", "Mine")).unwrap();
        let mine = Airframe::load(path.to_str().unwrap()).unwrap();
        assert_eq!(mine.name(), "Mine");
        assert_eq!(mine.origin(), path.to_str().unwrap());
        let missing = Airframe::load("/nonexistent/x.toml")
            .unwrap_err()
            .to_string();
        assert!(missing.contains("/nonexistent/x.toml"), "{missing}");
    }

    #[test]
    fn unknown_key_is_named_with_the_file() {
        let msg = load_err(&UCAV_A.replace("cmq = -5.0", "cmq = -5.0\ncmqq = 1.0"));
        assert!(msg.contains("test.toml") && msg.contains("cmqq"), "{msg}");
        let msg = load_err(&format!("{UCAV_A}\n[extra]\nx = 1\n"));
        assert!(msg.contains("test.toml") && msg.contains("extra"), "{msg}");
    }

    #[test]
    fn missing_key_is_named_with_the_file() {
        let msg = load_err(&UCAV_A.replace("iyy_kg_m2 = 1305.0", ""));
        assert!(
            msg.contains("test.toml") && msg.contains("iyy_kg_m2"),
            "{msg}"
        );
        let msg = load_err(&UCAV_A.replace("dead_zone_deg = 0.15", ""));
        assert!(msg.contains("dead_zone_deg"), "{msg}");
    }

    #[test]
    fn malformed_toml_is_an_error_with_a_line() {
        let msg = load_err(&UCAV_A.replace("mass_kg = 260.0", "mass_kg = = 260.0"));
        assert!(msg.contains("test.toml") && msg.contains("line 4"), "{msg}");
        let msg = load_err(&UCAV_A.replace("mass_kg = 260.0", "mass_kg = \"heavy\""));
        assert!(msg.contains("test.toml"), "{msg}");
    }

    #[test]
    fn non_finite_and_non_physical_values_name_the_key() {
        for (from, to, key) in [
            ("mass_kg = 260.0", "mass_kg = nan", "airframe.mass_kg"),
            ("mass_kg = 260.0", "mass_kg = -1.0", "airframe.mass_kg"),
            (
                "iyy_kg_m2 = 1305.0",
                "iyy_kg_m2 = 0.0",
                "airframe.iyy_kg_m2",
            ),
            ("cla0 = 28.0", "cla0 = inf", "aero.cla0"),
            ("cmd = -1.5", "cmd = 0.0", "aero.cmd"),
            ("h0_m = 12000.0", "h0_m = 30000.0", "airframe.h0_m"),
            ("t_s = 0.05", "t_s = -inf", "actuator.t_s"),
            (
                "backlash_deg = 0.2",
                "backlash_deg = -0.2",
                "actuator.backlash_deg",
            ),
            ("ki = 0.07107034896720837", "ki = nan", "cas.ki"),
        ] {
            let text = UCAV_A.replace(from, to);
            assert_ne!(text, UCAV_A, "pattern {from} not found");
            let msg = load_err(&text);
            assert!(msg.contains(key) && msg.contains("test.toml"), "{msg}");
        }
    }

    #[test]
    fn aerodynamics_follow_the_parametric_family() {
        let a = Airframe::load("ucav-a").unwrap();
        let aero = a.aero();
        // Far from Mach 1 the bump vanishes; at Mach 1 it adds kL_bump.
        assert!((aero.lift_slope(0.0) - 28.0).abs() < 1e-5);
        assert!((aero.lift_slope(1.0) - 28.0 * 1.3).abs() < 1e-12);
        assert!((aero.static_margin(0.5) - (-0.02)).abs() < 1e-6);
        assert!((aero.static_margin(1.5) - (-0.005)).abs() < 1e-6);
        assert!((aero.static_margin(1.0) - (-0.0125)).abs() < 1e-12);
        // At alpha_s the cubic term takes off one third of the linear lift.
        let cl = aero.lift_coefficient(28.0, 0.35, 0.0);
        assert!((cl - 28.0 * 0.35 * 2.0 / 3.0).abs() < 1e-12);
    }
}
