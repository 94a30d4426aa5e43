//! Samples from decoded standard telemetry (docs/design.md, "The engine"): the one place where
//! the messages any autopilot sends become (vehicle time, H, V_y, a_y) for the predictor. The
//! built-in vehicle, an external vehicle and a replayed log all pass through it; `UCAV_STATE`
//! (the simulator's truth) is never read here.
//!
//! Sources, best first among those heard within [`SOURCE_FRESH_S`]: LOCAL_POSITION_NED (f32 z
//! and vz, with the MSL altitude of its origin learned from GLOBAL_POSITION_INT or ALTITUDE
//! pairs), GLOBAL_POSITION_INT (mm, cm/s), VFR_HUD (f32, no timestamp of its own). A sample is
//! made on each message of the chosen source; a_y comes from the newest IMU message (any of
//! them, rotated into the earth frame with the attitude: [`crate::proto::imu`]), or, with
//! none, from the climb signal (flagged as estimated).

use ucavlink_dialect::ucav::MavMessage;

use super::vehicle_time::{MAX_CLOCK_LEAD_S, REBOOT_BACK_S};
use crate::estimate::VerticalState;
use crate::proto::imu::{self, ClimbDifferentiator, ImuVerticalAccel, SampleClock};
use crate::proto::rewrite::FieldConventions;

/// A source not heard for this long (vehicle time) gives way to the next one, s.
pub const SOURCE_FRESH_S: f64 = 1.0;
/// An IMU sample further than this from the position sample is not its a_y, s.
const IMU_FRESH_S: f64 = 0.25;
/// Origin estimates further than this from their mean mean the vehicle moved its origin, m.
const ORIGIN_RESET_M: f64 = 1.0;
/// An altitude that moves this much further than its climb explains (plus what a 3 g
/// acceleration adds over the gap) is a new reference (a GPS fix, an origin reset), not
/// motion, m.
const ALTITUDE_STEP_M: f64 = 5.0;
const ALTITUDE_STEP_ACCEL_M_S2: f64 = 30.0;

/// Is `to_m`, `dt_s` after `from_m` at `climb_m_s`, further away than the climb and a 3 g
/// manoeuvre explain (`ALTITUDE_STEP_M`)?
pub fn is_altitude_step(from_m: f64, climb_m_s: f64, dt_s: f64, to_m: f64) -> bool {
    let dt = dt_s.abs();
    let unexplained_m = (to_m - from_m - climb_m_s * dt_s).abs();
    unexplained_m > ALTITUDE_STEP_M + 0.5 * ALTITUDE_STEP_ACCEL_M_S2 * dt * dt
}

/// A vertical-state measurement the vehicle made at `time_s` (vehicle clock).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// The vehicle's time of the measurement, s.
    pub time_s: f64,
    /// H, V_y, a_y.
    pub state: VerticalState,
    /// a_y was derived from the climb signal (no IMU heard), not measured.
    pub accel_estimated: bool,
    /// The altitude stepped to a new reference since the previous sample (see
    /// `ALTITUDE_STEP_M`): what was learned about the old one no longer applies.
    pub altitude_step: bool,
}

/// Where a sample's altitude and climb came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum AltitudeSource {
    /// LOCAL_POSITION_NED z and vz, with the learned MSL origin.
    LocalPositionNed,
    /// GLOBAL_POSITION_INT alt and vz (mm, cm/s).
    GlobalPositionInt,
    /// VFR_HUD alt and climb.
    VfrHud,
}

impl AltitudeSource {
    const BEST_FIRST: [AltitudeSource; 3] = [
        AltitudeSource::LocalPositionNed,
        AltitudeSource::GlobalPositionInt,
        AltitudeSource::VfrHud,
    ];

    fn index(self) -> usize {
        self as usize
    }
}

/// What the assembler did, for the statistics.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct SampleSourceReport {
    /// Samples made, per source in [`AltitudeSource`] order.
    pub samples: [u64; 3],
    /// Samples whose a_y was estimated from the climb signal.
    pub accel_estimated: u64,
    /// Times the chosen source changed.
    pub source_switches: u64,
    /// Times the learned local origin moved by more than a metre (restarted).
    pub origin_resets: u64,
    /// Times the chosen altitude stepped to a new reference (the predictors restarted).
    pub altitude_steps: u64,
    /// Vertical messages left as sent because their altitude was not in the frame of the
    /// prediction (the first frames after a GPS fix moves GLOBAL_POSITION_INT.alt).
    pub off_frame_messages: u64,
    /// Per source: its climb field runs against its own altitude's derivative and is taken
    /// with the opposite sign (seen on real logs: GLOBAL_POSITION_INT.vz).
    pub climb_sign_flipped: [bool; 3],
}

/// Checks a source's climb field against the derivative of its own altitude over spans of at
/// least [`Self::SPAN_S`] (short spans are all noise), and flips its sign when the opposite sign
/// explains the derivative far better (with hysteresis).
#[derive(Debug, Clone, Copy, Default)]
struct ClimbSignCheck {
    /// Start of the current span: (time, altitude, sum of climbs, count).
    span: Option<(f64, f64, f64, u32)>,
    err_as_is: f64,
    err_flipped: f64,
    spans: u32,
    flipped: bool,
}

impl ClimbSignCheck {
    const SPAN_S: f64 = 1.0;
    /// A gap longer than this starts a new span unscored, s.
    const MAX_SPAN_S: f64 = 5.0;
    /// Spans scored before a sign is decided.
    const MIN_SPANS: u32 = 10;
    /// Exponential memory of the errors, per span.
    const MEMORY: f64 = 0.98;

    /// The sign to apply to the climb field (+1 or −1).
    fn observe(&mut self, t_s: f64, altitude_m: f64, climb_m_s: f64) -> f64 {
        if !(t_s.is_finite() && altitude_m.is_finite() && climb_m_s.is_finite()) {
            return self.sign();
        }
        match self.span {
            Some((t0, h0, sum, n)) if t_s > t0 && t_s - t0 <= Self::MAX_SPAN_S => {
                let (sum, n) = (sum + climb_m_s, n + 1);
                if t_s - t0 >= Self::SPAN_S {
                    let derivative = (altitude_m - h0) / (t_s - t0);
                    let mean = sum / f64::from(n);
                    self.err_as_is = Self::MEMORY * self.err_as_is + (mean - derivative).powi(2);
                    self.err_flipped =
                        Self::MEMORY * self.err_flipped + (-mean - derivative).powi(2);
                    self.spans += 1;
                    if self.spans >= Self::MIN_SPANS {
                        self.flipped = if self.flipped {
                            self.err_as_is >= 0.5 * self.err_flipped
                        } else {
                            self.err_flipped < 0.5 * self.err_as_is
                        };
                    }
                    self.span = Some((t_s, altitude_m, 0.0, 0));
                } else {
                    self.span = Some((t0, h0, sum, n));
                }
            }
            _ => self.span = Some((t_s, altitude_m, 0.0, 0)),
        }
        self.sign()
    }

    fn sign(&self) -> f64 {
        if self.flipped { -1.0 } else { 1.0 }
    }
}

/// The running mean of a constant offset between two altitudes, restarted when it moves: the
/// MSL altitude of LOCAL_POSITION_NED's origin (every GLOBAL_POSITION_INT / LOCAL_POSITION_NED
/// pair with the same time_boot_ms, and every ALTITUDE message, gives one estimate), or VFR_HUD's
/// offset from GLOBAL_POSITION_INT.alt. Rounding errors (mm, f32) and noise average out.
#[derive(Debug, Clone, Default)]
struct OffsetEstimate {
    sum_m: f64,
    count: u64,
    resets: u64,
}

impl OffsetEstimate {
    /// Estimates kept before the mean turns into an exponential average (follows a slow drift).
    const MAX_COUNT: u64 = 10_000;

    /// One more estimate; one further than `reset_m` from the mean starts the mean over.
    fn add(&mut self, estimate_m: f64, reset_m: f64) {
        if !estimate_m.is_finite() {
            return;
        }
        if let Some(mean) = self.mean_m()
            && (estimate_m - mean).abs() > reset_m
        {
            self.sum_m = 0.0;
            self.count = 0;
            self.resets += 1;
        }
        if self.count >= Self::MAX_COUNT {
            self.sum_m -= self.sum_m / self.count as f64;
            self.count -= 1;
        }
        self.sum_m += estimate_m;
        self.count += 1;
    }

    fn mean_m(&self) -> Option<f64> {
        (self.count > 0).then(|| self.sum_m / self.count as f64)
    }
}

/// Turns decoded downlink messages into samples (see the module doc).
#[derive(Debug, Clone, Default)]
pub struct SampleAssembler {
    /// LOCAL_POSITION_NED's origin, MSL.
    origin: OffsetEstimate,
    /// The newest GLOBAL_POSITION_INT and LOCAL_POSITION_NED: (time_boot_ms, value).
    last_global_alt_mm: Option<(u32, i32)>,
    last_local_z_m: Option<(u32, f32)>,
    /// Vehicle time each source was last heard.
    heard_s: [Option<f64>; 3],
    /// Newest vehicle time any timestamped message carried (VFR_HUD has none).
    newest_time_s: Option<f64>,
    /// Earth-frame a_y from the IMU messages and the attitude.
    imu_accel: ImuVerticalAccel,
    /// (vehicle time, a_y) from the newest IMU sample.
    imu: Option<(f64, f64)>,
    /// a_y from the climb signal, for a vehicle that sends no IMU.
    climb_derivative: ClimbDifferentiator,
    last_climb_derivative_m_s2: Option<f64>,
    chosen: Option<AltitudeSource>,
    /// The previous sample: (time, altitude, climb), for the step check.
    previous: Option<(f64, f64, f64)>,
    climb_sign: [ClimbSignCheck; 3],
    /// VFR_HUD.alt minus GLOBAL_POSITION_INT.alt: 0 where VFR_HUD is MSL as MAVLink says,
    /// minus the home altitude on vehicles that send it relative.
    vfr_hud_offset: OffsetEstimate,
    report: SampleSourceReport,
}

impl SampleAssembler {
    /// The sample a decoded downlink message completes, if any.
    pub fn sample(&mut self, msg: &MavMessage) -> Option<Sample> {
        if let Some(a) = self.imu_accel.on_message(msg) {
            if a.accel_m_s2.is_finite() {
                self.imu = Some((a.time_s, a.accel_m_s2));
            }
            // An unconverted Unix stamp is not on the boot clock the sources are timed on.
            if a.clock == SampleClock::Boot {
                self.saw_time(a.time_s);
            }
            return None;
        }
        let (source, time_s, altitude_m, climb_m_s) = match msg {
            MavMessage::HIGHRES_IMU(_)
            | MavMessage::SCALED_IMU(_)
            | MavMessage::SCALED_IMU2(_)
            | MavMessage::SCALED_IMU3(_)
            | MavMessage::RAW_IMU(_)
            | MavMessage::ATTITUDE_QUATERNION(_)
            | MavMessage::SYSTEM_TIME(_) => return None,
            MavMessage::ALTITUDE(d) => {
                // time_usec may be a Unix stamp: only a boot stamp times the sources.
                if let Some(t) = imu::boot_stamp_s(msg) {
                    self.saw_time(t);
                }
                self.origin.add(
                    f64::from(d.altitude_amsl) - f64::from(d.altitude_local),
                    ORIGIN_RESET_M,
                );
                return None;
            }
            MavMessage::ATTITUDE(d) => {
                self.saw_time(f64::from(d.time_boot_ms) * 1e-3);
                return None;
            }
            MavMessage::GLOBAL_POSITION_INT(d) => {
                self.last_global_alt_mm = Some((d.time_boot_ms, d.alt));
                self.learn_origin();
                (
                    AltitudeSource::GlobalPositionInt,
                    f64::from(d.time_boot_ms) * 1e-3,
                    f64::from(d.alt) * 1e-3,
                    -f64::from(d.vz) * 1e-2,
                )
            }
            MavMessage::LOCAL_POSITION_NED(d) => {
                self.last_local_z_m = Some((d.time_boot_ms, d.z));
                self.learn_origin();
                let origin_m = self.origin.mean_m().unwrap_or(f64::NAN);
                (
                    AltitudeSource::LocalPositionNed,
                    f64::from(d.time_boot_ms) * 1e-3,
                    origin_m - f64::from(d.z),
                    -f64::from(d.vz),
                )
            }
            MavMessage::VFR_HUD(d) => {
                if let Some((_, alt_mm)) = self.last_global_alt_mm {
                    // Noisy sensors make single estimates scatter by a metre; a frame change
                    // moves them by far more.
                    self.vfr_hud_offset
                        .add(f64::from(d.alt) - f64::from(alt_mm) * 1e-3, ALTITUDE_STEP_M);
                }
                (
                    AltitudeSource::VfrHud,
                    self.newest_time_s?,
                    f64::from(d.alt),
                    f64::from(d.climb),
                )
            }
            _ => return None,
        };
        // A non-finite altitude or climb is still a sample: the sanity gate in front of the
        // predictor is the one place that refuses (and counts) absurd telemetry.
        if !time_s.is_finite() {
            return None;
        }
        self.heard_s[source.index()] = Some(time_s);
        self.saw_time(time_s);
        let climb_m_s =
            climb_m_s * self.climb_sign[source.index()].observe(time_s, altitude_m, climb_m_s);
        if self.best_live_source() != Some(source) {
            return None;
        }
        if self.chosen.is_some_and(|c| c != source) {
            self.report.source_switches += 1;
        }
        self.chosen = Some(source);
        let (accel_m_s2, accel_estimated) = self.accel_at(time_s, climb_m_s);
        self.report.samples[source.index()] += 1;
        self.report.accel_estimated += u64::from(accel_estimated);
        let altitude_step = self.altitude_stepped(time_s, altitude_m, climb_m_s);
        self.report.altitude_steps += u64::from(altitude_step);
        Some(Sample {
            time_s,
            state: VerticalState {
                altitude_m,
                climb_m_s,
                accel_m_s2,
            },
            accel_estimated,
            altitude_step,
        })
    }

    /// Did the altitude move further since the previous sample than its climb explains?
    fn altitude_stepped(&mut self, t_s: f64, altitude_m: f64, climb_m_s: f64) -> bool {
        if !(altitude_m.is_finite() && climb_m_s.is_finite()) {
            return false;
        }
        let previous = self.previous.replace((t_s, altitude_m, climb_m_s));
        let Some((t0, h0, v0)) = previous.filter(|(t0, _, _)| t_s > *t0) else {
            return false;
        };
        is_altitude_step(h0, 0.5 * (v0 + climb_m_s), t_s - t0, altitude_m)
    }

    /// A downlink message's own altitude, in the samples' frame (MSL), where its frame is known.
    pub fn altitude_in_sample_frame_m(&self, msg: &MavMessage) -> Option<f64> {
        match msg {
            MavMessage::GLOBAL_POSITION_INT(d) => Some(f64::from(d.alt) * 1e-3),
            MavMessage::VFR_HUD(d) => Some(f64::from(d.alt) - self.vfr_hud_offset.mean_m()?),
            MavMessage::LOCAL_POSITION_NED(d) => Some(self.origin.mean_m()? - f64::from(d.z)),
            MavMessage::ALTITUDE(d) => Some(f64::from(d.altitude_amsl)),
            _ => None,
        }
        .filter(|h| h.is_finite())
    }

    /// Counts a message whose altitude was not in the samples' frame, so was left as sent.
    pub fn count_off_frame(&mut self) {
        self.report.off_frame_messages += 1;
    }

    /// The vehicle's newest time, for the sources' freshness: a stamp that leaps ahead is not
    /// taken (the sanity gate decides on it with the one rule, docs/design.md, "Vehicle time",
    /// and a confirmed new base restarts this assembler); a clock that went back is a reboot.
    fn saw_time(&mut self, t_s: f64) {
        if !t_s.is_finite() {
            return;
        }
        self.newest_time_s = Some(match self.newest_time_s {
            None => t_s,
            Some(n) if t_s > n + MAX_CLOCK_LEAD_S => n,
            Some(n) if t_s < n - REBOOT_BACK_S => t_s,
            Some(n) => n.max(t_s),
        });
    }

    fn learn_origin(&mut self) {
        if let (Some((tg, alt_mm)), Some((tl, z_m))) =
            (self.last_global_alt_mm, self.last_local_z_m)
            && tg == tl
        {
            self.origin
                .add(f64::from(alt_mm) * 1e-3 + f64::from(z_m), ORIGIN_RESET_M);
            // One estimate per pair.
            self.last_local_z_m = None;
        }
    }

    /// The best source heard recently; LOCAL_POSITION_NED only once its origin is known.
    fn best_live_source(&self) -> Option<AltitudeSource> {
        let newest = self.newest_time_s?;
        AltitudeSource::BEST_FIRST.into_iter().find(|s| {
            let live = self.heard_s[s.index()].is_some_and(|t| newest - t <= SOURCE_FRESH_S);
            live && (*s != AltitudeSource::LocalPositionNed || self.origin.count > 0)
        })
    }

    /// a_y at `time_s`: the newest IMU's, or the derivative of the climb signal.
    fn accel_at(&mut self, time_s: f64, climb_m_s: f64) -> (f64, bool) {
        if let Some(a) = self.climb_derivative.push(time_s, climb_m_s) {
            self.last_climb_derivative_m_s2 = Some(a.accel_m_s2);
        }
        match self.imu {
            Some((t, a)) if (time_s - t).abs() <= IMU_FRESH_S => (a, false),
            _ => (self.last_climb_derivative_m_s2.unwrap_or(0.0), true),
        }
    }

    /// The vehicle's clock restarted: forget what was keyed on the old one.
    pub fn restart(&mut self) {
        self.newest_time_s = None;
        self.previous = None;
        self.heard_s = [None; 3];
        self.imu = None;
        self.imu_accel.restart();
        self.climb_derivative.restart();
        self.last_climb_derivative_m_s2 = None;
    }

    /// The source chosen for the newest sample.
    pub fn chosen_source(&self) -> Option<AltitudeSource> {
        self.chosen
    }

    /// The learned MSL altitude of LOCAL_POSITION_NED's origin.
    pub fn local_origin_m(&self) -> Option<f64> {
        self.origin.mean_m()
    }

    /// How this vehicle's fields relate to the samples' altitude and climb, for rewriting each
    /// field in its own meaning (docs/design.md, "MAVLink").
    pub fn conventions(&self) -> FieldConventions {
        let flipped = |s: AltitudeSource| self.climb_sign[s.index()].flipped;
        FieldConventions {
            local_origin_altitude_m: self.origin.mean_m(),
            vfr_hud_alt_offset_m: self.vfr_hud_offset.mean_m(),
            global_vz_flipped: flipped(AltitudeSource::GlobalPositionInt),
            local_vz_flipped: flipped(AltitudeSource::LocalPositionNed),
            vfr_hud_climb_flipped: flipped(AltitudeSource::VfrHud),
        }
    }

    /// What the assembler did so far.
    pub fn report(&self) -> SampleSourceReport {
        SampleSourceReport {
            origin_resets: self.origin.resets,
            climb_sign_flipped: self.climb_sign.map(|c| c.flipped),
            ..self.report
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::G0_M_S2;
    use ucavlink_dialect::ucav::{
        GLOBAL_POSITION_INT_DATA, HIGHRES_IMU_DATA, LOCAL_POSITION_NED_DATA, UCAV_STATE_DATA,
        VFR_HUD_DATA,
    };

    fn gpi(t_ms: u32, alt_mm: i32, vz_cm_s: i16) -> MavMessage {
        MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
            time_boot_ms: t_ms,
            alt: alt_mm,
            vz: vz_cm_s,
            ..Default::default()
        })
    }

    fn lpn(t_ms: u32, z: f32, vz: f32) -> MavMessage {
        MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: t_ms,
            z,
            vz,
            ..Default::default()
        })
    }

    fn level_attitude(t_ms: u32) -> MavMessage {
        MavMessage::ATTITUDE(ucavlink_dialect::ucav::ATTITUDE_DATA {
            time_boot_ms: t_ms,
            ..Default::default()
        })
    }

    fn imu(t_us: u64, zacc: f32) -> MavMessage {
        MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
            time_usec: t_us,
            zacc,
            ..Default::default()
        })
    }

    #[test]
    fn global_position_gives_mm_and_cm_s_and_the_imu_gives_a_y() {
        let mut a = SampleAssembler::default();
        assert_eq!(a.sample(&level_attitude(1500)), None);
        assert_eq!(a.sample(&imu(1_500_000, -(G0_M_S2 as f32) - 0.5)), None);
        let s = a.sample(&gpi(1500, 8_000_250, -150)).unwrap();
        assert_eq!(s.time_s, 1.5);
        assert!((s.state.altitude_m - 8000.25).abs() < 1e-9);
        assert!((s.state.climb_m_s - 1.5).abs() < 1e-12);
        assert!((s.state.accel_m_s2 - 0.5).abs() < 1e-6);
        assert!(!s.accel_estimated);
        assert_eq!(a.chosen_source(), Some(AltitudeSource::GlobalPositionInt));
    }

    #[test]
    fn the_simulators_truth_is_never_a_sample() {
        let mut a = SampleAssembler::default();
        let truth = MavMessage::UCAV_STATE(UCAV_STATE_DATA {
            time_usec: 1_000_000,
            altitude_m: 8000.0,
            ..Default::default()
        });
        assert_eq!(a.sample(&truth), None);
    }

    #[test]
    fn local_position_takes_over_once_its_origin_is_learned_and_is_finer() {
        let mut a = SampleAssembler::default();
        // Origin at 8000.0004 m: GLOBAL_POSITION_INT rounds to mm, the mean recovers it.
        let origin = 8000.0004;
        let mut last = None;
        for k in 0..400u32 {
            let t_ms = 1000 + 20 * k;
            let h = origin + 0.37 * f64::from(k) * 0.02 + 0.01 * f64::from(k % 7);
            let alt_mm = (h * 1e3).round() as i32;
            let z = -(h - origin) as f32;
            let first = a.sample(&gpi(t_ms, alt_mm, -37));
            if k == 0 {
                assert!(
                    first.is_some(),
                    "GLOBAL_POSITION_INT before an origin is known"
                );
            }
            last = a.sample(&lpn(t_ms, z, -0.37)).map(|s| (s, h));
            if k > 0 {
                assert!(first.is_none(), "one source at a time");
            }
        }
        let (s, h) = last.unwrap();
        assert_eq!(a.chosen_source(), Some(AltitudeSource::LocalPositionNed));
        assert!(
            (s.state.altitude_m - h).abs() < 1e-4,
            "{} vs {h}",
            s.state.altitude_m
        );
        assert!((s.state.climb_m_s - 0.37).abs() < 1e-6);
        assert_eq!(a.report().source_switches, 1);
    }

    #[test]
    fn a_silent_source_gives_way_and_without_imu_a_y_is_estimated() {
        let mut a = SampleAssembler::default();
        for k in 0..10u32 {
            a.sample(&gpi(1000 + 100 * k, 1_000_000, -100 * k as i16));
        }
        // GLOBAL_POSITION_INT stops; VFR_HUD (no timestamp) carries on from the newest time.
        let hud = MavMessage::VFR_HUD(VFR_HUD_DATA {
            alt: 1000.0,
            climb: 9.0,
            ..Default::default()
        });
        assert_eq!(a.sample(&hud), None, "GLOBAL_POSITION_INT is still fresh");
        a.sample(&MavMessage::ATTITUDE(Default::default()));
        a.sample(&MavMessage::ATTITUDE(
            ucavlink_dialect::ucav::ATTITUDE_DATA {
                time_boot_ms: 1900 + 1100,
                ..Default::default()
            },
        ));
        let s = a.sample(&hud).expect("VFR_HUD once the others are stale");
        assert_eq!(s.time_s, 3.0);
        assert!(s.accel_estimated);
        // The climb rose 1 m/s every 0.1 s: the filtered derivative approaches 10 m/s².
        let r = a.report();
        assert_eq!(r.samples[AltitudeSource::VfrHud.index()], 1);
        assert!(r.accel_estimated >= 10);
    }

    #[test]
    fn a_climb_field_of_the_wrong_sign_is_caught_and_flipped() {
        let mut a = SampleAssembler::default();
        let mut last = None;
        // 20 Hz, noisy altitude (±0.3 m) of a climb that changes every 5 s; vz sent with the
        // wrong sign (NED down would be −climb; this vehicle sends +climb).
        let mut h = 1000.0;
        for k in 0..600u32 {
            let t = f64::from(k) * 0.05;
            let climb = if ((t / 5.0) as u32).is_multiple_of(2) {
                4.0
            } else {
                -3.0
            };
            h += climb * 0.05;
            let noisy = h + 0.3 * (f64::from(k) * 1.7).sin();
            let vz_cm_s = (climb * 100.0) as i16;
            last = a.sample(&gpi(1000 + 50 * k, (noisy * 1e3) as i32, vz_cm_s));
        }
        assert!(a.report().climb_sign_flipped[AltitudeSource::GlobalPositionInt.index()]);
        let s = last.unwrap();
        // The last 5 s descend at 3 m/s, and the flipped field says so.
        assert!(
            (s.state.climb_m_s + 3.0).abs() < 1e-9,
            "{}",
            s.state.climb_m_s
        );
        // A correct sign is left alone.
        let mut b = SampleAssembler::default();
        for k in 0..600u32 {
            let t = f64::from(k) * 0.05;
            let h = 1000.0 + 4.0 * t;
            b.sample(&gpi(1000 + 50 * k, (h * 1e3) as i32, -400));
        }
        assert!(!b.report().climb_sign_flipped.iter().any(|f| *f));
    }

    #[test]
    fn a_new_altitude_reference_is_a_step_and_a_fast_climb_is_not() {
        let mut a = SampleAssembler::default();
        let mut steps = Vec::new();
        // 100 m/s climb at 5 Hz, then a GPS fix moves alt by 590 m.
        for k in 0..50u32 {
            let t = f64::from(k) * 0.2;
            let h = 10.0 + 100.0 * t + if k >= 30 { 590.0 } else { 0.0 };
            let s = a
                .sample(&gpi(1000 + 200 * k, (h * 1e3) as i32, -10_000))
                .unwrap();
            if s.altitude_step {
                steps.push(k);
            }
        }
        assert_eq!(steps, vec![30]);
        assert_eq!(a.report().altitude_steps, 1);
        assert!(is_altitude_step(0.0, 0.0, 1.0, 21.0));
        assert!(!is_altitude_step(0.0, 0.0, 1.0, 19.0), "3 g for 1 s");
    }

    #[test]
    fn field_conventions_are_learned_from_the_vehicles_own_frames() {
        let mut a = SampleAssembler::default();
        // VFR_HUD relative to a home at 584 m, and a climb field of the wrong sign.
        let mut h_true = 600.0;
        for k in 0..600u32 {
            let t = f64::from(k) * 0.05;
            let climb = if ((t / 5.0) as u32).is_multiple_of(2) {
                2.0
            } else {
                -1.5
            };
            h_true += climb * 0.05;
            let h = h_true + 0.2 * (f64::from(k) * 1.3).sin();
            a.sample(&gpi(
                1000 + 50 * k,
                (h * 1e3) as i32,
                -(climb * 100.0) as i16,
            ));
            a.sample(&MavMessage::VFR_HUD(VFR_HUD_DATA {
                alt: (h - 584.0) as f32,
                climb: -climb as f32,
                ..Default::default()
            }));
        }
        let c = a.conventions();
        let offset = c.vfr_hud_alt_offset_m.unwrap();
        assert!((offset + 584.0).abs() < 0.01, "{offset}");
        assert!(c.vfr_hud_climb_flipped && !c.global_vz_flipped);
        let hud = MavMessage::VFR_HUD(VFR_HUD_DATA {
            alt: 16.0,
            ..Default::default()
        });
        let in_frame = a.altitude_in_sample_frame_m(&hud).unwrap();
        assert!((in_frame - 600.0).abs() < 0.01, "{in_frame}");
    }

    #[test]
    fn non_finite_fields_are_left_to_the_sanity_gate() {
        let mut a = SampleAssembler::default();
        for k in 0..3u32 {
            a.sample(&gpi(1000 + 20 * k, 1_000_000, 0));
            a.sample(&lpn(1000 + 20 * k, 0.0, 0.0));
        }
        let s = a
            .sample(&lpn(1100, f32::NAN, 0.0))
            .expect("passed on to the gate");
        assert!(s.state.altitude_m.is_nan());
        // A non-finite climb does not poison the next samples' estimated a_y.
        a.sample(&lpn(1120, 0.0, f32::INFINITY));
        let next = a.sample(&lpn(1140, 0.0, 0.0)).unwrap();
        assert!(next.state.accel_m_s2.is_finite());
    }
}
