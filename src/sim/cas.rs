//! The control augmentation system (docs/design.md, "The simulated vehicle"): pitch-rate and alpha
//! feedback plus an integrator on the acceleration error, optionally scheduled with dynamic
//! pressure.

use serde::{Deserialize, Serialize};

use super::{SimError, check_param};

/// CAS gains (`[cas]` of an airframe file).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct CasGains {
    /// Pitch-rate gain Kq, rad per rad/s.
    pub kq: f64,
    /// Angle-of-attack gain Ka, rad per rad.
    pub ka: f64,
    /// Integral gain Ki on the acceleration error, rad/s per m/s².
    pub ki: f64,
    /// Proportional gain Kp on the acceleration error, rad per m/s².
    pub kp: f64,
    /// Feed-forward gain Kff on the command, rad per m/s².
    pub kff: f64,
    /// Scale the gains with k = clip(q̄_design/q̄, 0.25, 4).
    pub schedule: bool,
}

impl CasGains {
    /// Checks every gain is finite (`origin` names the file in the error).
    pub fn validate(&self, origin: &str) -> Result<(), SimError> {
        for (key, value) in [
            ("cas.kq", self.kq),
            ("cas.ka", self.ka),
            ("cas.ki", self.ki),
            ("cas.kp", self.kp),
            ("cas.kff", self.kff),
        ] {
            check_param(origin, key, value, |_| true, "")?;
        }
        Ok(())
    }

    /// The gain scale k: 1, or clip(q̄_design/q̄, 0.25, 4) when scheduled.
    #[inline]
    pub fn schedule_factor(&self, design_qbar_pa: f64, qbar_pa: f64) -> f64 {
        if self.schedule {
            (design_qbar_pa / qbar_pa).clamp(0.25, 4.0)
        } else {
            1.0
        }
    }

    /// Elevator command δc = servo_trim + k (Kq q + Ka (alpha − alpha_trim) − Kp e + Kff u) − I
    /// and the integrator rate I' = k Ki e, with e = u − a_y.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    pub fn elevator_command(
        &self,
        k: f64,
        servo_trim_rad: f64,
        alpha_trim_rad: f64,
        pitch_rate_rad_s: f64,
        alpha_rad: f64,
        integrator_rad: f64,
        command_m_s2: f64,
        accel_m_s2: f64,
    ) -> (f64, f64) {
        let error = command_m_s2 - accel_m_s2;
        let feedback = self.kq * pitch_rate_rad_s + self.ka * (alpha_rad - alpha_trim_rad)
            - self.kp * error
            + self.kff * command_m_s2;
        (
            servo_trim_rad + k * feedback - integrator_rad,
            k * self.ki * error,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_factor_is_clipped() {
        let mut g = CasGains {
            kq: 1.0,
            ka: 2.0,
            ki: 0.5,
            kp: 0.0,
            kff: 0.0,
            schedule: false,
        };
        assert_eq!(g.schedule_factor(100.0, 1.0), 1.0);
        g.schedule = true;
        assert_eq!(g.schedule_factor(100.0, 1.0), 4.0);
        assert_eq!(g.schedule_factor(1.0, 100.0), 0.25);
        assert_eq!(g.schedule_factor(2.0, 1.0), 2.0);
    }

    #[test]
    fn command_and_integrator_rate() {
        let g = CasGains {
            kq: 1.0,
            ka: 2.0,
            ki: 0.5,
            kp: 0.1,
            kff: 0.2,
            schedule: false,
        };
        // e = 3 − 1 = 2: δc = 0.01 + 2 (1·0.1 + 2·0.05 − 0.1·2 + 0.2·3) − 0.3
        let (dc, di) = g.elevator_command(2.0, 0.01, 0.05, 0.1, 0.1, 0.3, 3.0, 1.0);
        assert!((dc - (0.01 + 2.0 * (0.1 + 0.1 - 0.2 + 0.6) - 0.3)).abs() < 1e-15);
        assert!((di - 2.0 * 0.5 * 2.0).abs() < 1e-15);
    }
}
