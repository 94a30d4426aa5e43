//! TEMPORARY stand-in for `sim::{Airframe, Vehicle, SimError}` with the contract's signatures
//! (a first-order a_y lag), so the autopilot compiles and tests before `src/sim` lands.

use crate::sim::VehicleState;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CasGains {
    pub kq: f64,
    pub ka: f64,
    pub ki: f64,
    pub kp: f64,
    pub kff: f64,
    pub schedule: bool,
}

#[derive(Debug, Clone)]
pub struct Airframe {
    gains: CasGains,
}

impl Airframe {
    pub fn load(_name: &str) -> Result<Airframe, SimError> {
        Ok(Airframe {
            gains: CasGains {
                kq: 1.580389907811909,
                ka: 6.610678430146607,
                ki: 0.07107034896720837,
                kp: 0.0,
                kff: 0.0,
                schedule: false,
            },
        })
    }
    pub fn name(&self) -> &str {
        "UCAV-A"
    }
    pub fn h0_m(&self) -> f64 {
        12000.0
    }
    pub fn v0_m_s(&self) -> f64 {
        246.0
    }
    pub fn cas_gains(&self) -> &CasGains {
        &self.gains
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("left the envelope at t = {time_s}: {reason}")]
    Envelope { time_s: f64, reason: String },
    #[error("altitude {0} outside ISA")]
    OutsideAtmosphere(f64),
}

#[derive(Debug, Clone)]
pub struct Vehicle {
    airframe: Airframe,
    state: VehicleState,
}

impl Vehicle {
    pub fn trimmed(airframe: &Airframe, altitude_m: f64) -> Result<Vehicle, SimError> {
        if !(-500.0..=20000.0).contains(&altitude_m) {
            return Err(SimError::OutsideAtmosphere(altitude_m));
        }
        Ok(Vehicle {
            airframe: airframe.clone(),
            state: VehicleState {
                altitude_m,
                airspeed_m_s: 246.0,
                ..VehicleState::default()
            },
        })
    }
    pub fn step(
        &mut self,
        dt_s: f64,
        command: &dyn Fn(f64) -> f64,
        _disturbance: &dyn Fn(f64) -> f64,
    ) -> Result<(), SimError> {
        let s = &mut self.state;
        let u = command(s.time_s);
        let tau_s = 0.3 / (self.airframe.gains.ka / 6.61);
        let accel = s.accel_m_s2 + dt_s * (u - s.accel_m_s2) / tau_s;
        if accel.abs() > 100.0 {
            return Err(SimError::Envelope {
                time_s: s.time_s,
                reason: "|a_y| > 100".into(),
            });
        }
        s.accel_m_s2 = accel;
        s.climb_m_s += dt_s * accel;
        s.altitude_m += dt_s * s.climb_m_s;
        s.time_s += dt_s;
        s.applied_command_m_s2 = u;
        Ok(())
    }
    pub fn state(&self) -> VehicleState {
        self.state
    }
    pub fn time_s(&self) -> f64 {
        self.state.time_s
    }
    pub fn airframe(&self) -> &Airframe {
        &self.airframe
    }
    pub fn set_cas_gains(&mut self, gains: CasGains) -> Result<(), SimError> {
        self.airframe.gains = gains;
        Ok(())
    }
}
