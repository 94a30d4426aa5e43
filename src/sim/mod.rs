//! The simulated UCAV: paper Eq. 1 with the parametric aerodynamics, actuator, control
//! augmentation system and trim of SPEC 2, integrated by fixed-step RK4. Time is an input:
//! `Vehicle::step` advances the state by `dt_s` and never reads a clock.
//!
//! CONTRACT (owned by the sim work; other modules rely on these names and signatures):
//! - `Airframe::load(name_or_path) -> Result<Airframe, SimError>` (built-ins `ucav-a`, `ucav-b`,
//!   `ucav-c`), `Airframe::from_toml_str(text, origin)`, `airframe.name()`, `airframe.h0_m()`.
//! - `Scenario::load(name_or_path)`, fields `name`, `duration_s`, `dt_s`, `h_init_m: Option<f64>`,
//!   `estimator_offset: [f64; 3]`; `scenario.command_m_s2(t_s)`, `scenario.disturbance_accel_m_s2(t_s)`.
//! - `Vehicle::trimmed(&Airframe, altitude_m) -> Result<Vehicle, SimError>`;
//!   `vehicle.step(dt_s, &dyn Fn(f64) -> f64 /*command at stage time*/, &dyn Fn(f64) -> f64
//!   /*a_d at stage time*/) -> Result<(), SimError>`; `vehicle.state() -> VehicleState`;
//!   `vehicle.time_s()`; `vehicle.airframe()`.
//! - `step_response(&Airframe, step_m_s2, duration_s) -> Result<StepResponse, SimError>`.

#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct VehicleState {
    pub time_s: f64,
    pub altitude_m: f64,
    pub climb_m_s: f64,
    pub accel_m_s2: f64,
    pub alpha_rad: f64,
    pub pitch_rate_rad_s: f64,
    pub pitch_rad: f64,
    /// Elevator after servo, backlash and dead zone.
    pub elevator_rad: f64,
    pub servo_rad: f64,
    pub cas_integrator_rad: f64,
    pub mach: f64,
    pub dynamic_pressure_pa: f64,
    /// The command the CAS tracked during the last step.
    pub applied_command_m_s2: f64,
    pub airspeed_m_s: f64,
}
