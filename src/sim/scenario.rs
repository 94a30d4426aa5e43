//! Flight scenarios (`[scenario]` TOML, docs/design.md, "Files and commands"): duration, step,
//! initial altitude, the pilot's acceleration command (sum of sines, optional step) and the
//! disturbance d(t) = amp cos(ω t), which enters the vehicle as the specific force a_d(t) = (amp/ω)
//! sin(ω t).

use std::cell::Cell;

use serde::Deserialize;

use super::atmosphere::{ISA_MAX_ALTITUDE_M, ISA_MIN_ALTITUDE_M};
use super::trig::TrigAnchor;
use super::{SimError, check_param, parse_toml, read_config};

/// Built-in scenarios, selectable by name wherever a path is accepted.
pub const BUILTIN_SCENARIOS: &[(&str, &str)] = &[
    ("paper", include_str!("../../configs/paper.toml")),
    ("step", include_str!("../../configs/step.toml")),
];

/// amp · sin(omega t) for a command term, amp · cos(omega t) for the disturbance d(t).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct Sine {
    /// Amplitude (m/s² for a command term).
    pub amp: f64,
    /// Angular frequency, rad/s.
    pub omega: f64,
}

/// A command step of `amp` from `at_s` on.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct Step {
    /// Step height, m/s².
    pub amp: f64,
    /// When the step starts, s.
    pub at_s: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ScenarioFile {
    scenario: Scenario,
}

/// A flight to fly: its command u(t), disturbance d(t), length and step (`[scenario]` TOML).
#[derive(Debug, Clone, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// The scenario's name.
    pub name: String,
    /// Length of the flight, s.
    pub duration_s: f64,
    /// Integration step, s.
    pub dt_s: f64,
    /// Initial altitude; `None` starts at the airframe's h0_m.
    #[serde(default)]
    pub h_init_m: Option<f64>,
    /// Estimators start at x(0) + this ([H, V_y, a_y]).
    pub estimator_offset: [f64; 3],
    /// The command u(t): the sum of these sines, m/s².
    pub command: Vec<Sine>,
    /// An optional command step added to the sines.
    #[serde(default)]
    pub step: Option<Step>,
    /// The disturbance term d(t) (see [`Sine`]).
    pub disturbance: Sine,
}

impl Scenario {
    /// A built-in name (`paper`, `step`) or a path to a TOML file.
    pub fn load(name_or_path: &str) -> Result<Scenario, SimError> {
        let (text, origin) = read_config(name_or_path, BUILTIN_SCENARIOS)?;
        Scenario::from_toml_str(&text, &origin)
    }

    /// A scenario from TOML text, validated (`origin` names it in errors).
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Scenario, SimError> {
        let scenario = parse_toml::<ScenarioFile>(text, origin)?.scenario;
        let positive = |key: &str, v: f64| check_param(origin, key, v, |v| v > 0.0, "> 0");
        let finite = |key: &str, v: f64| check_param(origin, key, v, |_| true, "");
        positive("scenario.duration_s", scenario.duration_s)?;
        let dt = scenario.duration_s;
        check_param(
            origin,
            "scenario.dt_s",
            scenario.dt_s,
            |v| v > 0.0 && v <= dt,
            "> 0 and <= duration_s",
        )?;
        if let Some(h) = scenario.h_init_m {
            check_param(
                origin,
                "scenario.h_init_m",
                h,
                |h| (ISA_MIN_ALTITUDE_M..=ISA_MAX_ALTITUDE_M).contains(&h),
                "inside the ISA range -500..20000 m",
            )?;
        }
        for offset in scenario.estimator_offset {
            finite("scenario.estimator_offset", offset)?;
        }
        for term in &scenario.command {
            finite("scenario.command.amp", term.amp)?;
            finite("scenario.command.omega", term.omega)?;
        }
        if let Some(step) = scenario.step {
            finite("scenario.step.amp", step.amp)?;
            finite("scenario.step.at_s", step.at_s)?;
        }
        finite("scenario.disturbance.amp", scenario.disturbance.amp)?;
        // a_d = (amp/omega) sin(omega t) needs omega > 0.
        positive("scenario.disturbance.omega", scenario.disturbance.omega)?;
        Ok(scenario)
    }

    /// The pilot's command a_yc(t) = Σ amp sin(omega t) (+ the step once t ≥ at_s).
    pub fn command_m_s2(&self, t_s: f64) -> f64 {
        self.command_with(t_s, |_, angle| angle.sin())
    }

    /// `command_m_s2` with `sin(i, angle)` for the sine of term i.
    #[inline]
    fn command_with(&self, t_s: f64, mut sin: impl FnMut(usize, f64) -> f64) -> f64 {
        let sines: f64 = self
            .command
            .iter()
            .enumerate()
            .map(|(i, term)| term.amp * sin(i, term.omega * t_s))
            .sum();
        match self.step {
            Some(step) if t_s >= step.at_s => sines + step.amp,
            _ => sines,
        }
    }

    /// The disturbance d(t) = amp cos(omega t) of the paper.
    pub fn disturbance_m_s3(&self, t_s: f64) -> f64 {
        self.disturbance.amp * (self.disturbance.omega * t_s).cos()
    }

    /// The specific force a_d(t) = (amp/omega) sin(omega t) whose derivative is d(t).
    pub fn disturbance_accel_m_s2(&self, t_s: f64) -> f64 {
        self.disturbance_accel_with(t_s, f64::sin)
    }

    #[inline]
    fn disturbance_accel_with(&self, t_s: f64, sin: impl FnOnce(f64) -> f64) -> f64 {
        let d = &self.disturbance;
        d.amp / d.omega * sin(d.omega * t_s)
    }

    /// The command and disturbance for an integrator's stage times, which advance by small
    /// steps: each sine continued from an exact libm value by `TrigAnchor` (within 1e-15 of the
    /// amplitude of `command_m_s2` / `disturbance_accel_m_s2`, no drift).
    pub fn stage_inputs(&self) -> StageInputs<'_> {
        StageInputs {
            scenario: self,
            command: self
                .command
                .iter()
                .map(|_| Cell::new(TrigAnchor::new(0.0)))
                .collect(),
            disturbance: Cell::new(TrigAnchor::new(0.0)),
        }
    }

    /// The number of fixed steps covering `duration_s`.
    pub fn steps(&self) -> usize {
        (self.duration_s / self.dt_s).round() as usize
    }
}

/// `Scenario::stage_inputs`: the scenario's signals with a sine anchor per term.
pub struct StageInputs<'a> {
    scenario: &'a Scenario,
    command: Vec<Cell<TrigAnchor>>,
    disturbance: Cell<TrigAnchor>,
}

impl StageInputs<'_> {
    /// The command u(t_s), m/s².
    pub fn command_m_s2(&self, t_s: f64) -> f64 {
        self.scenario.command_with(t_s, |i, angle| {
            let mut anchor = self.command[i].get();
            let sin = anchor.sin(angle);
            self.command[i].set(anchor);
            sin
        })
    }

    /// The disturbance's vertical acceleration at `t_s`, m/s².
    pub fn disturbance_accel_m_s2(&self, t_s: f64) -> f64 {
        self.scenario.disturbance_accel_with(t_s, |angle| {
            let mut anchor = self.disturbance.get();
            let sin = anchor.sin(angle);
            self.disturbance.set(anchor);
            sin
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PAPER: &str = include_str!("../../configs/paper.toml");

    #[test]
    fn paper_scenario_is_the_papers() {
        let s = Scenario::load("paper").unwrap();
        assert_eq!(s.name, "paper");
        assert_eq!(
            (s.duration_s, s.dt_s, s.h_init_m),
            (100.0, 0.001, Some(8000.0))
        );
        assert_eq!(s.estimator_offset, [1.0, 0.5, 0.1]);
        assert_eq!(s.steps(), 100_000);
        for t in [0.0f64, 1.0, 10.0, 37.5] {
            let u = 3.0 * (0.25 * t).sin() + 3.0 * (0.01 * t).sin();
            assert!((s.command_m_s2(t) - u).abs() < 1e-12);
        }
        // a_d' = d by central difference.
        for t in [0.3, 5.0, 40.0] {
            let h = 1e-5;
            let slope =
                (s.disturbance_accel_m_s2(t + h) - s.disturbance_accel_m_s2(t - h)) / (2.0 * h);
            assert!((slope - s.disturbance_m_s3(t)).abs() < 1e-8);
        }
        assert_eq!(s.disturbance_accel_m_s2(0.0), 0.0);
    }

    #[test]
    fn stage_inputs_match_the_direct_signals() {
        let s = Scenario::load("paper").unwrap();
        let inputs = s.stage_inputs();
        let (mut worst_command, mut worst_disturbance) = (0.0f64, 0.0f64);
        // The stage times of the 100 s flight, accumulated as the vehicle does.
        let (mut t, h) = (0.0, s.dt_s);
        for _ in 0..s.steps() {
            for time in [t, t + 0.5 * h, t + 0.5 * h, t + h] {
                worst_command =
                    worst_command.max((inputs.command_m_s2(time) - s.command_m_s2(time)).abs());
                worst_disturbance = worst_disturbance.max(
                    (inputs.disturbance_accel_m_s2(time) - s.disturbance_accel_m_s2(time)).abs(),
                );
            }
            t += h;
        }
        // Amplitudes: 3 + 3 m/s² and 0.1/0.7 m/s².
        assert!(worst_command <= 6.0 * 1e-15, "{worst_command:e}");
        assert!(worst_disturbance <= 0.15 * 1e-15, "{worst_disturbance:e}");
        // A jump far ahead moves the anchors; the step term is kept.
        let step = Scenario::load("step").unwrap();
        let jumpy = step.stage_inputs();
        assert_eq!(jumpy.command_m_s2(50.0), step.command_m_s2(50.0));
        assert_eq!(inputs.command_m_s2(1e4), s.command_m_s2(1e4));
    }

    #[test]
    fn step_scenario_steps() {
        let s = Scenario::load("step").unwrap();
        assert_eq!(s.h_init_m, None);
        assert_eq!(s.command_m_s2(0.0), 5.0);
        assert_eq!(s.command_m_s2(3.0), 5.0);
        assert_eq!(s.disturbance_accel_m_s2(2.0), 0.0);
        let later = Scenario::from_toml_str(
            &include_str!("../../configs/step.toml").replace("at_s = 0.0", "at_s = 1.0"),
            "later.toml",
        )
        .unwrap();
        assert_eq!(later.command_m_s2(0.999), 0.0);
        assert_eq!(later.command_m_s2(1.0), 5.0);
    }

    #[test]
    fn bad_scenarios_name_key_and_file() {
        for (from, to, key) in [
            (
                "duration_s = 100.0",
                "duration_s = 100.0\nduraton = 1.0",
                "duraton",
            ),
            ("dt_s = 0.001\n", "", "dt_s"),
            ("dt_s = 0.001", "dt_s = 0.0", "scenario.dt_s"),
            (
                "h_init_m = 8000.0",
                "h_init_m = 90000.0",
                "scenario.h_init_m",
            ),
            ("omega = 0.7", "omega = 0.0", "scenario.disturbance.omega"),
            (
                "amp = 3.0, omega = 0.25",
                "amp = nan, omega = 0.25",
                "scenario.command.amp",
            ),
            ("omega = 0.25 }", "omega = 0.25, phase = 1.0 }", "phase"),
        ] {
            let text = PAPER.replace(from, to);
            assert_ne!(text, PAPER, "pattern {from} not found");
            let msg = Scenario::from_toml_str(&text, "scen.toml")
                .unwrap_err()
                .to_string();
            assert!(msg.contains(key) && msg.contains("scen.toml"), "{msg}");
        }
        let msg = Scenario::from_toml_str("[scenario\nname = 1", "scen.toml")
            .unwrap_err()
            .to_string();
        assert!(msg.contains("scen.toml"), "{msg}");
    }
}
