//! The vehicle of paper Eq. 1: state [alpha, q, theta, V_y, H, servo, cas_integrator] plus the
//! backlash memory, the derivatives, the trim at level flight, and the fixed-step RK4 whose four
//! stages share the backlash memory of the step start (committed once per step;
//! docs/design.md, "The simulated vehicle").

use super::air_data::{AirAnchor, AirData};
use super::trig::TrigAnchor;
use super::{Airframe, CasGains, SimError, VehicleState};
use crate::G0_M_S2;

/// The sim aborts beyond this angle of attack (the envelope in
/// docs/design.md, "The simulated vehicle").
pub const MAX_ALPHA_RAD: f64 = 0.6;
/// Trim bisection bracket on alpha, rad (upper end: the airframe's alpha_s).
const TRIM_ALPHA_MIN_RAD: f64 = -0.2;

const ALPHA: usize = 0;
const Q: usize = 1;
const THETA: usize = 2;
const VY: usize = 3;
const H: usize = 4;
const SERVO: usize = 5;
const INTEGRATOR: usize = 6;
const N: usize = 7;

type StateVector = [f64; N];

/// Outputs of one derivative evaluation.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Outputs {
    accel_m_s2: f64,
    elevator_rad: f64,
    mach: f64,
    dynamic_pressure_pa: f64,
}

/// The derivatives at the current state for the inputs they were evaluated with: the next
/// step's first stage reuses them when its inputs are the same.
#[derive(Debug, Clone, Copy)]
struct Evaluation {
    command_m_s2: f64,
    disturbance_m_s2: f64,
    derivative: StateVector,
    outputs: Outputs,
}

/// What the derivatives depend on besides the state: the airframe, the trim the CAS
/// references, and the airframe's factors the RK4 stages use (products and reciprocals of its
/// parameters, so a stage divides nowhere; each within an ulp of the formula's own division).
#[derive(Debug, Clone)]
struct Plant {
    airframe: Airframe,
    alpha_trim_rad: f64,
    servo_trim_rad: f64,
    design_qbar_pa: f64,
    /// S/m: a_y per q̄ and C_L.
    lift_accel_per_qbar: f64,
    /// S cbar/Iyy: q' per q̄ and C_M.
    pitch_accel_per_qbar: f64,
    inv_v0: f64,
    /// cbar/(2 V0): the pitch-damping argument per unit q.
    damping_per_pitch_rate: f64,
    /// 1/(3 alpha_s²) of the stall softening.
    stall_cubic: f64,
    inv_servo_time_constant: f64,
}

/// Where the slowly varying terms of the derivatives are continued from (caches: exact values
/// at an anchor, short series near it; see `AirAnchor` and `TrigAnchor`). The flight-path
/// angle theta − alpha moves ~0.03 rad/s: libm's cos runs every few hundred steps.
#[derive(Debug, Clone, Copy)]
struct Anchors {
    air: AirAnchor,
    flight_path: TrigAnchor,
}

/// The simulated UCAV, trimmed at construction, advanced by `step`.
#[derive(Debug, Clone)]
pub struct Vehicle {
    plant: Plant,
    x: StateVector,
    /// Backlash output memory, committed at the end of each step.
    backlash_rad: f64,
    time_s: f64,
    current: Evaluation,
    /// q̄, the Mach-dependent coefficients and cos(theta − alpha) near the last values
    /// evaluated exactly (caches: they move on their own; the state depends on where they are
    /// only at the 1e-15 level).
    anchors: Anchors,
}

impl Plant {
    fn new(airframe: &Airframe, alpha_trim_rad: f64, servo_trim_rad: f64) -> Plant {
        let (v0, cbar) = (airframe.v0_m_s(), airframe.ref_length_m());
        let alpha_s = airframe.aero().alpha_s_rad;
        Plant {
            airframe: airframe.clone(),
            alpha_trim_rad,
            servo_trim_rad,
            design_qbar_pa: airframe.design_dynamic_pressure_pa(),
            lift_accel_per_qbar: airframe.ref_area_m2() / airframe.mass_kg(),
            pitch_accel_per_qbar: airframe.ref_area_m2() * cbar / airframe.iyy_kg_m2(),
            inv_v0: 1.0 / v0,
            damping_per_pitch_rate: cbar / (2.0 * v0),
            stall_cubic: 1.0 / (3.0 * alpha_s * alpha_s),
            inv_servo_time_constant: 1.0 / airframe.actuator().time_constant_s,
        }
    }

    /// The CAS at state `x` (docs/design.md, "The simulated vehicle"): elevator command and
    /// integrator rate.
    #[inline(always)]
    fn cas(&self, qbar_pa: f64, x: &StateVector, command: f64, accel: f64) -> (f64, f64) {
        let gains = self.airframe.cas_gains();
        gains.elevator_command(
            gains.schedule_factor(self.design_qbar_pa, qbar_pa),
            self.servo_trim_rad,
            self.alpha_trim_rad,
            x[Q],
            x[ALPHA],
            x[INTEGRATOR],
            command,
            accel,
        )
    }

    /// Eq. 1 with the actuator and CAS: derivatives at state `x` with backlash memory
    /// `backlash_rad`, pilot command `command` and disturbance specific force `disturbance`;
    /// the air data and cos(theta − alpha) come from `anchors` (which move when the state has
    /// gone far). Outside the ISA range: its error, which the caller turns into an envelope
    /// error. The formulas are those of `Aero`, `Actuator` and `CasGains` with the divisions by
    /// parameters turned into the `Plant` factors (the test `matches_the_direct_formulas`).
    #[inline(always)]
    fn evaluate(
        &self,
        anchors: &mut Anchors,
        x: &StateVector,
        backlash_rad: f64,
        command: f64,
        disturbance: f64,
    ) -> Result<Evaluation, SimError> {
        let af = &self.airframe;
        let air_data = anchors.air.at(af, x[H])?;
        let qbar = air_data.dynamic_pressure_pa;
        let mach = air_data.mach;
        let aero = af.aero();
        let actuator = af.actuator();
        let lift_slope = air_data.lift_slope;
        let static_margin = air_data.static_margin;

        let (alpha, q, theta, servo) = (x[ALPHA], x[Q], x[THETA], x[SERVO]);
        let elevator = actuator.dead_zone(actuator.backlash(backlash_rad, servo));
        let alpha_cubed = alpha * alpha * alpha;
        // Aero::lift_coefficient and Aero::moment_without_elevator.
        let cl =
            aero.cl0 + lift_slope * (alpha - alpha_cubed * self.stall_cubic) + aero.cld * elevator;
        let cm = aero.cm0 - static_margin * lift_slope * alpha
            + aero.cm3 * alpha_cubed
            + aero.cmq * (q * self.damping_per_pitch_rate)
            + aero.cmd * elevator;
        // Eq. 1; a_d is an external normal specific force, so the CAS senses it.
        let accel = qbar * self.lift_accel_per_qbar * cl
            - G0_M_S2 * anchors.flight_path.cos(theta - alpha)
            + disturbance;

        let (elevator_cmd, integrator_rate) = self.cas(qbar, x, command, accel);

        let mut dx = [0.0; N];
        dx[ALPHA] = q - accel * self.inv_v0;
        dx[Q] = qbar * self.pitch_accel_per_qbar * cm;
        dx[THETA] = q;
        dx[VY] = accel;
        dx[H] = x[VY];
        dx[SERVO] = actuator.servo_rate_with(elevator_cmd, servo, self.inv_servo_time_constant);
        dx[INTEGRATOR] = integrator_rate;
        Ok(Evaluation {
            command_m_s2: command,
            disturbance_m_s2: disturbance,
            derivative: dx,
            outputs: Outputs {
                accel_m_s2: accel,
                elevator_rad: elevator,
                mach,
                dynamic_pressure_pa: qbar,
            },
        })
    }
}

impl Vehicle {
    /// Trimmed level flight at `altitude_m` (a_y = 0, C_M = 0, q = 0), time 0.
    pub fn trimmed(airframe: &Airframe, altitude_m: f64) -> Result<Vehicle, SimError> {
        let air = AirData::direct(airframe, altitude_m)?;
        let qbar = air.dynamic_pressure_pa;
        let aero = airframe.aero();
        let (lift_slope, static_margin) = (air.lift_slope, air.static_margin);
        let trim_error = |reason: String| SimError::Trim {
            airframe: airframe.name().to_string(),
            altitude_m,
            reason,
        };

        // δe(alpha) from C_M = 0 at q = 0, then C_L(alpha, δe(alpha)) = m g / (q̄ S).
        let elevator_for = |alpha: f64| {
            -aero.moment_without_elevator(lift_slope, static_margin, alpha, 0.0) / aero.cmd
        };
        let cl_required = airframe.mass_kg() * G0_M_S2 / (qbar * airframe.ref_area_m2());
        let lift_excess = |alpha: f64| {
            aero.lift_coefficient(lift_slope, alpha, elevator_for(alpha)) - cl_required
        };
        let (mut lo, mut hi) = (TRIM_ALPHA_MIN_RAD, aero.alpha_s_rad);
        let (f_lo, f_hi) = (lift_excess(lo), lift_excess(hi));
        if !(f_lo.is_finite() && f_hi.is_finite()) || f_lo * f_hi > 0.0 {
            return Err(trim_error(format!(
                "C_L = {cl_required:.4} is not reachable for alpha in [{lo}, {hi}] rad"
            )));
        }
        let rising = f_hi > f_lo;
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if mid <= lo || mid >= hi {
                break;
            }
            if (lift_excess(mid) > 0.0) == rising {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        let alpha_trim = 0.5 * (lo + hi);
        let elevator_trim = elevator_for(alpha_trim);
        let actuator = airframe.actuator();
        let servo_trim = actuator.dead_zone_inverse(elevator_trim);
        if servo_trim.abs() > actuator.position_max_rad {
            return Err(trim_error(format!(
                "trim elevator {:.2}° exceeds the servo limit",
                servo_trim * crate::DEG_PER_RAD_PAPER
            )));
        }

        let mut x = [0.0; N];
        x[ALPHA] = alpha_trim;
        x[THETA] = alpha_trim; // level: flight-path angle theta − alpha = 0
        x[H] = altitude_m;
        x[SERVO] = servo_trim;
        let plant = Plant::new(airframe, alpha_trim, servo_trim);
        let mut anchors = Anchors {
            air: AirAnchor::new(airframe, altitude_m)?,
            flight_path: TrigAnchor::new(0.0),
        };
        let current = plant.evaluate(&mut anchors, &x, servo_trim, 0.0, 0.0)?;
        Ok(Vehicle {
            plant,
            x,
            backlash_rad: servo_trim,
            time_s: 0.0,
            current,
            anchors,
        })
    }

    fn envelope(&self, reason: String) -> SimError {
        SimError::Envelope {
            airframe: self.plant.airframe.name().to_string(),
            time_s: self.time_s,
            reason,
        }
    }

    /// One RK4 step of `dt_s`; `command` and `disturbance_accel` are evaluated at the stage
    /// times t, t + dt/2, t + dt/2, t + dt. On error the state stays at the step start.
    pub fn step(
        &mut self,
        dt_s: f64,
        command: &dyn Fn(f64) -> f64,
        disturbance_accel: &dyn Fn(f64) -> f64,
    ) -> Result<(), SimError> {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return Err(SimError::InvalidArgument {
                name: "dt_s",
                value: dt_s,
                reason: "the step must be positive and finite",
            });
        }
        self.advance(dt_s, command, disturbance_accel)
            .map_err(|reason| self.envelope(reason))
    }

    /// `step` after its argument check; the error is the envelope's reason. Commits the state
    /// only at the end (the anchors are caches and may move before a failure).
    #[inline(always)]
    fn advance(
        &mut self,
        dt_s: f64,
        command: &dyn Fn(f64) -> f64,
        disturbance_accel: &dyn Fn(f64) -> f64,
    ) -> Result<(), String> {
        let t = self.time_s;
        let mem = self.backlash_rad;
        let inputs = |time: f64| {
            let (u, ad) = (command(time), disturbance_accel(time));
            if u.is_finite() && ad.is_finite() {
                Ok((u, ad))
            } else {
                Err(format!(
                    "non-finite input at t = {time}: command {u}, disturbance {ad}"
                ))
            }
        };
        let stage = |x: &StateVector, k: &StateVector, h: f64| {
            let mut out = *x;
            for i in 0..N {
                out[i] += h * k[i];
            }
            out
        };
        let outside = |e: SimError| e.to_string();
        let (plant, anchors, x0) = (&self.plant, &mut self.anchors, self.x);
        let (u1, ad1) = inputs(t)?;
        let k1 = if u1.to_bits() == self.current.command_m_s2.to_bits()
            && ad1.to_bits() == self.current.disturbance_m_s2.to_bits()
        {
            self.current.derivative
        } else {
            plant
                .evaluate(anchors, &x0, mem, u1, ad1)
                .map_err(outside)?
                .derivative
        };
        let (u2, ad2) = inputs(t + 0.5 * dt_s)?;
        let k2 = plant
            .evaluate(anchors, &stage(&x0, &k1, 0.5 * dt_s), mem, u2, ad2)
            .map_err(outside)?
            .derivative;
        let k3 = plant
            .evaluate(anchors, &stage(&x0, &k2, 0.5 * dt_s), mem, u2, ad2)
            .map_err(outside)?
            .derivative;
        let (u4, ad4) = inputs(t + dt_s)?;
        let k4 = plant
            .evaluate(anchors, &stage(&x0, &k3, dt_s), mem, u4, ad4)
            .map_err(outside)?
            .derivative;

        let mut x = x0;
        for i in 0..N {
            x[i] += dt_s / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
        if let Some(i) = x.iter().position(|v| !v.is_finite()) {
            return Err(format!("state component {i} became {}", x[i]));
        }
        if x[ALPHA].abs() > MAX_ALPHA_RAD {
            return Err(format!(
                "|alpha| = {:.3} rad exceeds {MAX_ALPHA_RAD} rad",
                x[ALPHA].abs()
            ));
        }
        let backlash = plant.airframe.actuator().backlash(mem, x[SERVO]);
        self.current = plant
            .evaluate(anchors, &x, backlash, u4, ad4)
            .map_err(outside)?;
        self.x = x;
        self.backlash_rad = backlash;
        self.time_s = t + dt_s;
        Ok(())
    }

    /// The outputs at the current time.
    pub fn state(&self) -> VehicleState {
        let out = &self.current.outputs;
        VehicleState {
            time_s: self.time_s,
            altitude_m: self.x[H],
            climb_m_s: self.x[VY],
            accel_m_s2: out.accel_m_s2,
            alpha_rad: self.x[ALPHA],
            pitch_rate_rad_s: self.x[Q],
            pitch_rad: self.x[THETA],
            elevator_rad: out.elevator_rad,
            servo_rad: self.x[SERVO],
            cas_integrator_rad: self.x[INTEGRATOR],
            mach: out.mach,
            dynamic_pressure_pa: out.dynamic_pressure_pa,
            applied_command_m_s2: self.current.command_m_s2,
            airspeed_m_s: self.plant.airframe.v0_m_s(),
        }
    }

    /// The current simulation time, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// The airframe flown.
    pub fn airframe(&self) -> &Airframe {
        &self.plant.airframe
    }

    /// Trim values (alpha, servo) the CAS references.
    pub fn trim_alpha_rad(&self) -> f64 {
        self.plant.alpha_trim_rad
    }
    /// Trim servo position, rad.
    pub fn trim_servo_rad(&self) -> f64 {
        self.plant.servo_trim_rad
    }

    /// Replaces the CAS gains in flight (MAVLink parameters); the trim stays.
    pub fn set_cas_gains(&mut self, gains: CasGains) -> Result<(), SimError> {
        let airframe = self.plant.airframe.with_cas_gains(gains)?;
        self.plant = Plant::new(
            &airframe,
            self.plant.alpha_trim_rad,
            self.plant.servo_trim_rad,
        );
        let (x, mem, u, ad) = (
            self.x,
            self.backlash_rad,
            self.current.command_m_s2,
            self.current.disturbance_m_s2,
        );
        self.current = self
            .plant
            .evaluate(&mut self.anchors, &x, mem, u, ad)
            .map_err(|e| self.envelope(e.to_string()))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::super::{Atmosphere, ISA_MAX_ALTITUDE_M, ISA_MIN_ALTITUDE_M};
    use super::*;

    fn zero(_: f64) -> f64 {
        0.0
    }

    /// Eq. 1 straight from the formulas of docs/design.md, "The simulated vehicle" (the ISA,
    /// `Aero`, `Actuator` and `CasGains` as they stand, libm cos), the reference of
    /// `Plant::evaluate`.
    fn direct_derivative(
        plant: &Plant,
        x: &StateVector,
        backlash_rad: f64,
        command: f64,
        disturbance: f64,
    ) -> StateVector {
        let af = &plant.airframe;
        let atm = Atmosphere::at(x[H]).unwrap();
        let v0 = af.v0_m_s();
        let qbar = 0.5 * atm.density_kg_m3 * v0 * v0;
        let mach = v0 / atm.speed_of_sound_m_s;
        let (aero, actuator) = (af.aero(), af.actuator());
        let lift_slope = aero.lift_slope(mach);
        let (alpha, q, theta, servo) = (x[ALPHA], x[Q], x[THETA], x[SERVO]);
        let elevator = actuator.dead_zone(actuator.backlash(backlash_rad, servo));
        let cl = aero.lift_coefficient(lift_slope, alpha, elevator);
        let damping = q * af.ref_length_m() / (2.0 * v0);
        let cm = aero.moment_without_elevator(lift_slope, aero.static_margin(mach), alpha, damping)
            + aero.cmd * elevator;
        let accel = qbar * af.ref_area_m2() * cl / af.mass_kg() - G0_M_S2 * (theta - alpha).cos()
            + disturbance;
        let (elevator_cmd, integrator_rate) = plant.cas(qbar, x, command, accel);
        [
            q - accel / v0,
            qbar * af.ref_area_m2() * af.ref_length_m() * cm / af.iyy_kg_m2(),
            q,
            accel,
            x[VY],
            actuator.servo_rate(elevator_cmd, servo),
            integrator_rate,
        ]
    }

    #[test]
    fn derivatives_match_the_direct_formulas() {
        // A fixed pseudo-random walk over the envelope: altitudes over the whole ISA range
        // (both layers), |alpha| < 0.6, flight-path angles from −1.5 to 1.5 rad, servo inside
        // and at its limits; the anchors follow the walk (mostly served from the series).
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut uniform = |lo: f64, hi: f64| {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            lo + (hi - lo) * (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        for name in ["ucav-a", "ucav-b", "ucav-c"] {
            let af = Airframe::load(name).unwrap();
            let v = Vehicle::trimmed(&af, 8000.0).unwrap();
            let mut anchors = v.anchors;
            let (mut worst_error, mut scale) = ([0.0f64; N], [0.0f64; N]);
            let mut h = ISA_MIN_ALTITUDE_M;
            let mut gamma = -1.5;
            while h < ISA_MAX_ALTITUDE_M {
                for _ in 0..4 {
                    let alpha = uniform(-0.59, 0.59);
                    let x: StateVector = [
                        alpha,
                        uniform(-1.0, 1.0),
                        alpha + gamma + uniform(-0.004, 0.004),
                        uniform(-300.0, 300.0),
                        (h + uniform(-3.0, 3.0)).clamp(ISA_MIN_ALTITUDE_M, ISA_MAX_ALTITUDE_M),
                        uniform(-0.5, 0.5),
                        uniform(-0.2, 0.2),
                    ];
                    let (mem, u, ad) = (
                        x[SERVO] + uniform(-0.002, 0.002),
                        uniform(-20.0, 20.0),
                        uniform(-1.0, 1.0),
                    );
                    let fast = v
                        .plant
                        .evaluate(&mut anchors, &x, mem, u, ad)
                        .unwrap()
                        .derivative;
                    let direct = direct_derivative(&v.plant, &x, mem, u, ad);
                    for i in 0..N {
                        worst_error[i] = worst_error[i].max((fast[i] - direct[i]).abs());
                        scale[i] = scale[i].max(direct[i].abs());
                    }
                }
                h += uniform(0.0, 9.0);
                gamma = (gamma + uniform(0.0, 4e-4)).min(1.5);
            }
            for i in 0..N {
                assert!(
                    worst_error[i] <= 1e-13 * scale[i],
                    "{name}: component {i} off by {:e} of {:e}",
                    worst_error[i],
                    scale[i]
                );
            }
        }
    }

    #[test]
    fn flies_the_trajectory_of_the_direct_formulas() {
        // The RK4 (docs/design.md, "The simulated vehicle") on `direct_derivative` (libm
        // everywhere, no anchors, no memory of earlier evaluations): over the 100 s paper flight
        // the vehicle stays within rounding.
        let scenario = super::super::Scenario::load("paper").unwrap();
        let (command, disturbance) = (
            |t: f64| scenario.command_m_s2(t),
            |t: f64| scenario.disturbance_accel_m_s2(t),
        );
        for name in ["ucav-a", "ucav-b", "ucav-c"] {
            let af = Airframe::load(name).unwrap();
            let mut v = Vehicle::trimmed(&af, 8000.0).unwrap();
            let (mut x, mut mem, mut t) = (v.x, v.backlash_rad, 0.0);
            let (h, mut worst_accel, mut worst_altitude) = (scenario.dt_s, 0.0f64, 0.0f64);
            for _ in 0..scenario.steps() {
                let f = |x: &StateVector, t: f64| {
                    direct_derivative(&v.plant, x, mem, command(t), disturbance(t))
                };
                let k1 = f(&x, t);
                let k2 = f(
                    &std::array::from_fn(|i| x[i] + 0.5 * h * k1[i]),
                    t + 0.5 * h,
                );
                let k3 = f(
                    &std::array::from_fn(|i| x[i] + 0.5 * h * k2[i]),
                    t + 0.5 * h,
                );
                let k4 = f(&std::array::from_fn(|i| x[i] + h * k3[i]), t + h);
                for i in 0..N {
                    x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
                }
                mem = af.actuator().backlash(mem, x[SERVO]);
                t += h;
                v.step(h, &command, &disturbance).unwrap();
                let accel = direct_derivative(&v.plant, &x, mem, command(t), disturbance(t))[VY];
                worst_accel = worst_accel.max((v.state().accel_m_s2 - accel).abs());
                worst_altitude = worst_altitude.max((v.state().altitude_m - x[H]).abs());
            }
            assert!(
                worst_accel < 1e-9 && worst_altitude < 1e-9,
                "{name}: a_y off by {worst_accel:e} m/s², H by {worst_altitude:e} m"
            );
        }
    }

    #[test]
    fn trim_balances_moment_and_lift() {
        for (name, h) in [("ucav-a", 8000.0), ("ucav-a", 12000.0), ("ucav-b", 8000.0)] {
            let af = Airframe::load(name).unwrap();
            let v = Vehicle::trimmed(&af, h).unwrap();
            let s = v.state();
            let atm = Atmosphere::at(h).unwrap();
            let qbar = 0.5 * atm.density_kg_m3 * af.v0_m_s().powi(2);
            let aero = af.aero();
            let mach = af.v0_m_s() / atm.speed_of_sound_m_s;
            let cla = aero.lift_slope(mach);
            let cm = aero.moment_without_elevator(cla, aero.static_margin(mach), s.alpha_rad, 0.0)
                + aero.cmd * s.elevator_rad;
            let lift_n =
                qbar * af.ref_area_m2() * aero.lift_coefficient(cla, s.alpha_rad, s.elevator_rad);
            assert!(cm.abs() < 1e-12, "{name}: C_M = {cm}");
            let weight_n = af.mass_kg() * G0_M_S2;
            assert!(
                (lift_n - weight_n).abs() < 1e-9 * weight_n,
                "{name}: {lift_n} vs {weight_n}"
            );
            assert!(s.accel_m_s2.abs() < 1e-10);
            assert_eq!((s.pitch_rate_rad_s, s.climb_m_s), (0.0, 0.0));
            assert_eq!(s.pitch_rad, s.alpha_rad);
            // The servo sits just outside the dead zone, on the elevator's side.
            let dz = af.actuator().dead_zone_rad;
            assert!((s.servo_rad.abs() - s.elevator_rad.abs() - dz).abs() < 1e-15);
            assert_eq!(s.servo_rad.signum(), s.elevator_rad.signum());
            assert!((s.dynamic_pressure_pa - qbar).abs() < 1e-9);
        }
    }

    #[test]
    fn trimmed_vehicle_stays_in_level_flight() {
        let af = Airframe::load("ucav-b").unwrap();
        let mut v = Vehicle::trimmed(&af, 8000.0).unwrap();
        for _ in 0..2000 {
            v.step(0.001, &zero, &zero).unwrap();
        }
        let s = v.state();
        assert!((s.time_s - 2.0).abs() < 1e-9);
        assert!((s.altitude_m - 8000.0).abs() < 1e-6, "{}", s.altitude_m);
        assert!(s.accel_m_s2.abs() < 1e-9);
    }

    #[test]
    fn cas_tracks_a_constant_command() {
        let af = Airframe::load("ucav-a").unwrap();
        let mut v = Vehicle::trimmed(&af, af.h0_m()).unwrap();
        for _ in 0..15_000 {
            v.step(0.001, &|_| 2.0, &zero).unwrap();
        }
        let s = v.state();
        assert!((s.accel_m_s2 - 2.0).abs() < 0.15, "{}", s.accel_m_s2);
        assert_eq!(s.applied_command_m_s2, 2.0);
        assert!(s.climb_m_s > 20.0);
    }

    #[test]
    fn every_builtin_flies_the_paper_scenario() {
        let scenario = super::super::Scenario::load("paper").unwrap();
        for name in ["ucav-a", "ucav-b", "ucav-c"] {
            let af = Airframe::load(name).unwrap();
            let mut v = Vehicle::trimmed(&af, scenario.h_init_m.unwrap()).unwrap();
            let mut worst_error = 0.0f64;
            for _ in 0..scenario.steps() {
                v.step(scenario.dt_s, &|t| scenario.command_m_s2(t), &|t| {
                    scenario.disturbance_accel_m_s2(t)
                })
                .unwrap_or_else(|e| panic!("{name}: {e}"));
                let s = v.state();
                if s.time_s > 3.0 {
                    worst_error = worst_error.max((s.accel_m_s2 - s.applied_command_m_s2).abs());
                }
            }
            // The CAS follows the slow sine within a fraction of its 6 m/s² amplitude.
            assert!(worst_error < 1.2, "{name}: tracking error {worst_error}");
            assert!((v.time_s() - 100.0).abs() < 1e-6);
        }
    }

    #[test]
    fn huge_command_leaves_the_envelope_with_an_error() {
        let af = Airframe::load("ucav-a").unwrap();
        let mut v = Vehicle::trimmed(&af, 8000.0).unwrap();
        let err = (0..100_000)
            .find_map(|_| v.step(0.001, &|_| 500.0, &zero).err())
            .expect("a 50 g command must leave the envelope");
        assert!(matches!(err, SimError::Envelope { .. }), "{err}");
        assert!(err.to_string().contains("UCAV-A"), "{err}");
        // The state is the last good one.
        assert!(v.state().alpha_rad.abs() <= MAX_ALPHA_RAD);
    }

    #[test]
    fn destabilised_cas_diverges_into_an_error() {
        let af = Airframe::load("ucav-b").unwrap();
        let gains = CasGains {
            kq: 0.0,
            ka: 0.0,
            ..*af.cas_gains()
        };
        let open_loop = af.with_cas_gains(gains).unwrap();
        let mut v = Vehicle::trimmed(&open_loop, 8000.0).unwrap();
        let err = (0..200_000)
            .find_map(|_| {
                v.step(0.001, &|t| if t > 0.1 { 1.0 } else { 0.0 }, &zero)
                    .err()
            })
            .expect("the open-loop unstable airframe must diverge");
        assert!(matches!(err, SimError::Envelope { .. }), "{err}");
    }

    #[test]
    fn bad_inputs_are_errors() {
        let af = Airframe::load("ucav-a").unwrap();
        assert!(matches!(
            Vehicle::trimmed(&af, 25_000.0),
            Err(SimError::OutsideAtmosphere { .. })
        ));
        let mut v = Vehicle::trimmed(&af, 8000.0).unwrap();
        assert!(v.step(0.0, &zero, &zero).is_err());
        assert!(v.step(f64::NAN, &zero, &zero).is_err());
        assert!(v.step(0.001, &|_| f64::NAN, &zero).is_err());
        assert_eq!(v.time_s(), 0.0);
        // Too slow to fly: no alpha in the bracket gives the lift.
        let text =
            include_str!("../../configs/ucav-a.toml").replace("v0_m_s = 246.0", "v0_m_s = 20.0");
        let slow = Airframe::from_toml_str(&text, "slow.toml").unwrap();
        assert!(matches!(
            Vehicle::trimmed(&slow, 8000.0),
            Err(SimError::Trim { .. })
        ));
    }

    #[test]
    fn altitude_outside_the_atmosphere_is_an_envelope_error() {
        let af = Airframe::load("ucav-a").unwrap();
        let mut v = Vehicle::trimmed(&af, -300.0).unwrap();
        let err = (0..100_000)
            .find_map(|_| v.step(0.001, &|_| -3.0, &zero).err())
            .expect("diving must leave the ISA range");
        assert!(err.to_string().contains("ISA"), "{err}");
    }
}
