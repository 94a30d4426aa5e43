//! The elevator actuator (docs/design.md, "The simulated vehicle"): a first-order servo with
//! position and rate limits, then a backlash of total width b (its memory is committed once per
//! integration step), then a dead zone.

/// Actuator parameters, SI and rad.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Actuator {
    /// First-order servo time constant T_s, s.
    pub time_constant_s: f64,
    /// Servo rate limit, rad/s.
    pub rate_max_rad_s: f64,
    /// Servo position limit, ± rad.
    pub position_max_rad: f64,
    /// Total width b of the backlash.
    pub backlash_rad: f64,
    /// Half-width dz of the dead zone, rad.
    pub dead_zone_rad: f64,
}

impl Actuator {
    /// servo' = clip((clip(δc, ±pos_max) − servo)/T_s, ±rate_max).
    #[inline]
    pub fn servo_rate(&self, commanded_rad: f64, servo_rad: f64) -> f64 {
        let target = clip(commanded_rad, -self.position_max_rad, self.position_max_rad);
        clip(
            (target - servo_rad) / self.time_constant_s,
            -self.rate_max_rad_s,
            self.rate_max_rad_s,
        )
    }

    /// `servo_rate` with 1/T_s given (the RK4 stages multiply instead of dividing).
    #[inline]
    pub(crate) fn servo_rate_with(
        &self,
        commanded_rad: f64,
        servo_rad: f64,
        inv_time_constant: f64,
    ) -> f64 {
        let target = clip(commanded_rad, -self.position_max_rad, self.position_max_rad);
        clip(
            (target - servo_rad) * inv_time_constant,
            -self.rate_max_rad_s,
            self.rate_max_rad_s,
        )
    }

    /// Backlash output: the previous output dragged along once the servo reaches either side
    /// of the gap.
    #[inline]
    pub fn backlash(&self, previous_output_rad: f64, servo_rad: f64) -> f64 {
        let half = 0.5 * self.backlash_rad;
        clip(previous_output_rad, servo_rad - half, servo_rad + half)
    }

    /// δe = sign(x) max(|x| − dz, 0).
    #[inline]
    pub fn dead_zone(&self, x_rad: f64) -> f64 {
        sign(x_rad) * (x_rad.abs() - self.dead_zone_rad).max(0.0)
    }

    /// The input that lands just outside the dead zone for output `elevator_rad` (trim).
    #[inline]
    pub fn dead_zone_inverse(&self, elevator_rad: f64) -> f64 {
        elevator_rad + self.dead_zone_rad * sign(elevator_rad)
    }
}

/// f64::clamp without its bounds assertion (which kept it out of line in the RK4 stages); the
/// same comparisons, so the same result, NaN included.
#[inline]
fn clip(x: f64, lo: f64, hi: f64) -> f64 {
    if x < lo {
        lo
    } else if x > hi {
        hi
    } else {
        x
    }
}

/// sign with sign(0) = 0 (f64::signum gives ±1 at ±0).
#[inline]
fn sign(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ACT: Actuator = Actuator {
        time_constant_s: 0.05,
        rate_max_rad_s: 80.0 / 57.3,
        position_max_rad: 25.0 / 57.3,
        backlash_rad: 0.2 / 57.3,
        dead_zone_rad: 0.15 / 57.3,
    };

    #[test]
    fn servo_is_first_order_within_limits() {
        assert!((ACT.servo_rate(0.01, 0.0) - 0.2).abs() < 1e-12);
        assert_eq!(ACT.servo_rate(1.0, 0.0), 80.0 / 57.3);
        assert_eq!(ACT.servo_rate(-1.0, 0.0), -80.0 / 57.3);
        // Position limit: a command beyond 25° drives towards 25°, and at 25° stops.
        assert_eq!(ACT.servo_rate(10.0, 25.0 / 57.3), 0.0);
    }

    #[test]
    fn backlash_holds_inside_the_gap_and_drags_outside() {
        let half = 0.1 / 57.3;
        assert_eq!(ACT.backlash(0.0, 0.5 * half), 0.0);
        assert_eq!(ACT.backlash(0.0, -half), 0.0);
        assert!((ACT.backlash(0.0, 3.0 * half) - 2.0 * half).abs() < 1e-15);
        assert!((ACT.backlash(0.0, -3.0 * half) + 2.0 * half).abs() < 1e-15);
    }

    #[test]
    fn dead_zone_and_its_inverse() {
        let dz = 0.15 / 57.3;
        assert_eq!(ACT.dead_zone(0.5 * dz), 0.0);
        assert_eq!(ACT.dead_zone(-0.5 * dz), 0.0);
        assert!((ACT.dead_zone(3.0 * dz) - 2.0 * dz).abs() < 1e-15);
        assert!((ACT.dead_zone(-3.0 * dz) + 2.0 * dz).abs() < 1e-15);
        for de in [-0.01, 0.0, 0.004, 0.2] {
            assert!((ACT.dead_zone(ACT.dead_zone_inverse(de)) - de).abs() < 1e-15);
        }
    }
}
