//! Vertical acceleration from whatever IMU a vehicle sends (HIGHRES_IMU, SCALED_IMU/2/3,
//! RAW_IMU), rotated into the earth frame with the newest ATTITUDE or ATTITUDE_QUATERNION, and
//! the vehicle-time rules for `time_usec` stamps (boot or Unix epoch). Without an IMU stream,
//! [`ClimbDifferentiator`] estimates a_y from climb samples, flagged as estimated
//! (docs/design.md, "MAVLink").

use std::collections::VecDeque;

use ucavlink_dialect::MessageData;
use ucavlink_dialect::ucav::{
    ALTITUDE_DATA, ATTITUDE_DATA, ATTITUDE_QUATERNION_DATA, GLOBAL_POSITION_INT_DATA,
    HIGHRES_IMU_DATA, LOCAL_POSITION_NED_DATA, MavMessage, RAW_IMU_DATA, SCALED_IMU_DATA,
    SCALED_IMU2_DATA, SCALED_IMU3_DATA, SYSTEM_TIME_DATA,
};

use crate::G0_M_S2;
use crate::gateway::vehicle_time::REBOOT_BACK_S;

/// A `time_usec` above this (≈ 31.7 years) is a Unix epoch stamp, not time since boot.
pub const EPOCH_THRESHOLD_USEC: u64 = 1_000_000_000_000_000;
/// One milli-g, m/s².
pub const MG_M_S2: f64 = G0_M_S2 * 1e-3;

/// Which clock a sample's `time_s` is on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SampleClock {
    /// Seconds since the vehicle booted (the clock of time_boot_ms).
    Boot,
    /// Unix seconds: an epoch stamp arrived before any SYSTEM_TIME told the boot offset.
    Unix,
}

/// The vehicle's Unix time minus its boot time, s, from a SYSTEM_TIME (None until the vehicle
/// knows the Unix time: it sends time_unix_usec = 0 before a GPS fix).
pub fn unix_minus_boot_s(d: &SYSTEM_TIME_DATA) -> Option<f64> {
    (d.time_unix_usec != 0)
        .then(|| d.time_unix_usec as f64 * 1e-6 - f64::from(d.time_boot_ms) * 1e-3)
}

/// A vehicle `time_usec` as seconds since boot, or as Unix seconds flagged [`SampleClock::Unix`]
/// when it is an epoch stamp and the boot offset is not known.
pub fn usec_to_boot_s(time_usec: u64, unix_minus_boot_s: Option<f64>) -> (f64, SampleClock) {
    let t_s = time_usec as f64 * 1e-6;
    if time_usec <= EPOCH_THRESHOLD_USEC {
        return (t_s, SampleClock::Boot);
    }
    match unix_minus_boot_s {
        Some(offset_s) => (t_s - offset_s, SampleClock::Boot),
        None => (t_s, SampleClock::Unix),
    }
}

/// Whether [`ImuVerticalAccel::on_message`] reads messages of this id (every IMU, both attitude
/// forms, SYSTEM_TIME): a caller that decodes only some messages must hand it all of these, or a
/// vehicle that sends ATTITUDE_QUATERNION instead of ATTITUDE (PX4) gets no measured a_y.
pub fn is_imu_input(msgid: u32) -> bool {
    msgid == HIGHRES_IMU_DATA::ID
        || msgid == SCALED_IMU_DATA::ID
        || msgid == SCALED_IMU2_DATA::ID
        || msgid == SCALED_IMU3_DATA::ID
        || msgid == RAW_IMU_DATA::ID
        || msgid == ATTITUDE_DATA::ID
        || msgid == ATTITUDE_QUATERNION_DATA::ID
        || msgid == SYSTEM_TIME_DATA::ID
}

/// Whether messages of this id carry a vehicle timestamp [`boot_stamp_s`] reads: what any
/// telemetry style sends at its full rate (ArduPilot: GLOBAL_POSITION_INT, ATTITUDE; PX4:
/// LOCAL_POSITION_NED, ATTITUDE_QUATERNION, HIGHRES_IMU, ALTITUDE).
pub fn is_boot_stamped(msgid: u32) -> bool {
    (is_imu_input(msgid) && msgid != SYSTEM_TIME_DATA::ID)
        || msgid == GLOBAL_POSITION_INT_DATA::ID
        || msgid == LOCAL_POSITION_NED_DATA::ID
        || msgid == ALTITUDE_DATA::ID
}

/// The vehicle's time since boot a message is stamped with, s: its time_boot_ms, or its
/// time_usec when that is a boot stamp. A Unix epoch `time_usec` gives `None`: without the
/// SYSTEM_TIME offset it is on another clock than time_boot_ms, and mixing the two would read
/// as a clock leap (docs/design.md, "Vehicle time").
pub fn boot_stamp_s(msg: &MavMessage) -> Option<f64> {
    let ms = |t: u32| Some(f64::from(t) * 1e-3);
    let usec = |t: u64| match usec_to_boot_s(t, None) {
        (t_s, SampleClock::Boot) => Some(t_s),
        (_, SampleClock::Unix) => None,
    };
    match msg {
        MavMessage::GLOBAL_POSITION_INT(d) => ms(d.time_boot_ms),
        MavMessage::LOCAL_POSITION_NED(d) => ms(d.time_boot_ms),
        MavMessage::ATTITUDE(d) => ms(d.time_boot_ms),
        MavMessage::ATTITUDE_QUATERNION(d) => ms(d.time_boot_ms),
        MavMessage::SCALED_IMU(d) => ms(d.time_boot_ms),
        MavMessage::SCALED_IMU2(d) => ms(d.time_boot_ms),
        MavMessage::SCALED_IMU3(d) => ms(d.time_boot_ms),
        MavMessage::HIGHRES_IMU(d) => usec(d.time_usec),
        MavMessage::RAW_IMU(d) => usec(d.time_usec),
        MavMessage::ALTITUDE(d) => usec(d.time_usec),
        _ => None,
    }
}

/// The message an acceleration came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum AccelSource {
    /// HIGHRES_IMU.
    HighresImu,
    /// SCALED_IMU.
    ScaledImu,
    /// SCALED_IMU2.
    ScaledImu2,
    /// SCALED_IMU3.
    ScaledImu3,
    /// RAW_IMU.
    RawImu,
    /// Differentiated climb rate ([`ClimbDifferentiator`]): no IMU at all.
    ClimbDerivative,
}

/// Vertical acceleration a_y (up, m/s²) the vehicle had at `time_s`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VerticalAccelSample {
    /// Time of the sample on `clock`, s.
    pub time_s: f64,
    /// Which clock `time_s` is on.
    pub clock: SampleClock,
    /// Vertical acceleration, up, m/s².
    pub accel_m_s2: f64,
    /// The message it was computed from.
    pub source: AccelSource,
    /// Not measured: derived from another state (never a fabricated 0 presented as measured).
    pub estimated: bool,
}

/// Settings of [`ImuVerticalAccel`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImuConfig {
    /// RAW_IMU acceleration scale, mG per LSB (ArduPilot sends mG, so 1).
    pub raw_imu_mg_per_lsb: f64,
    /// An attitude further than this from the IMU sample (either way) is not used, s.
    pub max_attitude_age_s: f64,
    /// Samples come from one IMU message at a time (the first heard); another takes over
    /// after this long without it, s. Interleaving sensors would add their bias difference
    /// to a_y as noise.
    pub source_timeout_s: f64,
}

impl Default for ImuConfig {
    fn default() -> Self {
        Self {
            raw_imu_mg_per_lsb: 1.0,
            max_attitude_age_s: 0.2,
            source_timeout_s: 1.0,
        }
    }
}

/// Why IMU messages gave no sample, counted for the statistics.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ImuRejects {
    /// No attitude received yet.
    pub no_attitude: u64,
    /// The newest attitude was older (or newer) than `max_attitude_age_s`.
    pub stale_attitude: u64,
    /// A non-finite acceleration.
    pub invalid: u64,
    /// Another IMU than the one in use.
    pub other_source: u64,
}

/// The attitude as far as a_y needs it: the third (down) row of R_body→NED.
#[derive(Clone, Copy, Debug, PartialEq)]
struct DownRow {
    time_s: f64,
    row: [f64; 3],
}

impl DownRow {
    /// From Euler angles (aerospace Z-Y-X: yaw, then pitch, then roll); yaw drops out.
    fn from_euler(time_s: f64, roll_rad: f64, pitch_rad: f64) -> Option<Self> {
        let row = [
            -pitch_rad.sin(),
            roll_rad.sin() * pitch_rad.cos(),
            roll_rad.cos() * pitch_rad.cos(),
        ];
        Self::checked(time_s, row)
    }

    /// From a body→NED quaternion (w, x, y, z), normalised first.
    fn from_quaternion(time_s: f64, q: [f64; 4]) -> Option<Self> {
        let norm = q.iter().map(|c| c * c).sum::<f64>().sqrt();
        if norm.is_nan() || norm <= 1e-6 {
            return None;
        }
        let [w, x, y, z] = q.map(|c| c / norm);
        let row = [
            2.0 * (x * z - w * y),
            2.0 * (y * z + w * x),
            w * w - x * x - y * y + z * z,
        ];
        Self::checked(time_s, row)
    }

    fn checked(time_s: f64, row: [f64; 3]) -> Option<Self> {
        row.iter()
            .all(|c| c.is_finite())
            .then_some(Self { time_s, row })
    }

    /// a_y (up) from the body specific force f, m/s²: a_down = (R f)_z + g.
    fn accel_up_m_s2(&self, f_body_m_s2: [f64; 3]) -> f64 {
        let f_down: f64 = self.row.iter().zip(f_body_m_s2).map(|(r, f)| r * f).sum();
        -f_down - G0_M_S2
    }
}

/// Turns the downlink's IMU and attitude messages into vertical-acceleration samples.
#[derive(Clone, Debug, Default)]
pub struct ImuVerticalAccel {
    config: ImuConfig,
    attitude: Option<DownRow>,
    unix_minus_boot_s: Option<f64>,
    /// The IMU message in use and the time of its newest sample.
    source: Option<(AccelSource, f64, SampleClock)>,
    rejects: ImuRejects,
}

impl ImuVerticalAccel {
    /// An estimator with `config` that has seen no message yet.
    pub fn new(config: ImuConfig) -> Self {
        Self {
            config,
            ..Self::default()
        }
    }

    /// Feeds one downlink message; an IMU message with a usable attitude gives a sample.
    pub fn on_message(&mut self, msg: &MavMessage) -> Option<VerticalAccelSample> {
        let boot_ms = |ms: u32| (f64::from(ms) * 1e-3, SampleClock::Boot);
        let mg = |a: [i16; 3], scale: f64| a.map(|c| f64::from(c) * scale * MG_M_S2);
        // SCALED_IMU, SCALED_IMU2 and SCALED_IMU3 are the same message from IMUs 1, 2 and 3.
        let scaled = |t_ms: u32, acc: [i16; 3], imu: u8| {
            let source = match imu {
                1 => AccelSource::ScaledImu,
                2 => AccelSource::ScaledImu2,
                _ => AccelSource::ScaledImu3,
            };
            (boot_ms(t_ms), mg(acc, 1.0), source)
        };
        let (time, f_body, source) = match msg {
            MavMessage::ATTITUDE(d) => {
                let t = f64::from(d.time_boot_ms) * 1e-3;
                let att = DownRow::from_euler(t, f64::from(d.roll), f64::from(d.pitch));
                self.attitude = att.or(self.attitude);
                return None;
            }
            MavMessage::ATTITUDE_QUATERNION(d) => {
                let t = f64::from(d.time_boot_ms) * 1e-3;
                let q = [d.q1, d.q2, d.q3, d.q4].map(f64::from);
                self.attitude = DownRow::from_quaternion(t, q).or(self.attitude);
                return None;
            }
            MavMessage::SYSTEM_TIME(d) => {
                self.unix_minus_boot_s = unix_minus_boot_s(d).or(self.unix_minus_boot_s);
                return None;
            }
            MavMessage::HIGHRES_IMU(d) => (
                usec_to_boot_s(d.time_usec, self.unix_minus_boot_s),
                [d.xacc, d.yacc, d.zacc].map(f64::from),
                AccelSource::HighresImu,
            ),
            MavMessage::SCALED_IMU(d) => scaled(d.time_boot_ms, [d.xacc, d.yacc, d.zacc], 1),
            MavMessage::SCALED_IMU2(d) => scaled(d.time_boot_ms, [d.xacc, d.yacc, d.zacc], 2),
            MavMessage::SCALED_IMU3(d) => scaled(d.time_boot_ms, [d.xacc, d.yacc, d.zacc], 3),
            MavMessage::RAW_IMU(d) => (
                usec_to_boot_s(d.time_usec, self.unix_minus_boot_s),
                mg([d.xacc, d.yacc, d.zacc], self.config.raw_imu_mg_per_lsb),
                AccelSource::RawImu,
            ),
            _ => return None,
        };
        self.sample(time, f_body, source)
    }

    fn sample(
        &mut self,
        (time_s, clock): (f64, SampleClock),
        f_body_m_s2: [f64; 3],
        source: AccelSource,
    ) -> Option<VerticalAccelSample> {
        let Some(att) = self.attitude else {
            self.rejects.no_attitude += 1;
            return None;
        };
        // An unconverted epoch stamp cannot be compared with time_boot_ms: the newest attitude
        // is taken as is (the `Unix` flag tells the consumer this sample is unaligned).
        if clock == SampleClock::Boot
            && (time_s - att.time_s).abs() > self.config.max_attitude_age_s
        {
            self.rejects.stale_attitude += 1;
            return None;
        }
        let accel_m_s2 = att.accel_up_m_s2(f_body_m_s2);
        if !accel_m_s2.is_finite() {
            self.rejects.invalid += 1;
            return None;
        }
        if let Some((current, last_s, last_clock)) = self.source
            && current != source
            && last_clock == clock
            && time_s - last_s <= self.config.source_timeout_s
            && time_s >= last_s - REBOOT_BACK_S
        {
            self.rejects.other_source += 1;
            return None;
        }
        self.source = Some((source, time_s, clock));
        Some(VerticalAccelSample {
            time_s,
            clock,
            accel_m_s2,
            source,
            estimated: false,
        })
    }

    /// The vehicle's Unix − boot offset learned from SYSTEM_TIME, s.
    pub fn unix_minus_boot_s(&self) -> Option<f64> {
        self.unix_minus_boot_s
    }

    /// Messages refused so far, by reason.
    pub fn rejects(&self) -> ImuRejects {
        self.rejects
    }

    /// Forgets what is keyed on the vehicle's clock (attitude, IMU in use, Unix offset), not
    /// the counts: for the caller's `VehicleTimeline` saying the clock restarted.
    pub fn restart(&mut self) {
        *self = Self {
            rejects: self.rejects,
            ..Self::new(self.config)
        };
    }
}

/// a_y estimated from successive climb samples when the vehicle sends no IMU: the least-squares
/// slope of the climb rate over a short window, stamped at the window's mean time (where that
/// slope is exact for a climb rate quadratic in time, so the estimate lags by half a window).
/// A slow stream (GLOBAL_POSITION_INT at 2 Hz) stretches the window to its three newest
/// samples, up to [`CLIMB_MAX_SPAN_WINDOWS`] windows.
#[derive(Clone, Debug)]
pub struct ClimbDifferentiator {
    window_s: f64,
    samples: VecDeque<(f64, f64)>,
}

/// The longest span, in windows, three samples of a slow stream may cover.
pub const CLIMB_MAX_SPAN_WINDOWS: f64 = 4.0;
/// Samples a slope is fitted to, at least.
const CLIMB_MIN_SAMPLES: usize = 3;

impl Default for ClimbDifferentiator {
    /// 0.5 s: a few GLOBAL_POSITION_INT at 10 Hz, enough to average cm/s quantisation.
    fn default() -> Self {
        Self::new(0.5)
    }
}

impl ClimbDifferentiator {
    /// A differentiator over a trailing window of `window_s` seconds.
    pub fn new(window_s: f64) -> Self {
        Self {
            window_s,
            samples: VecDeque::new(),
        }
    }

    /// Forgets the samples: for the caller's `VehicleTimeline` saying the clock restarted.
    pub fn restart(&mut self) {
        self.samples.clear();
    }

    /// Feeds a climb rate (m/s, up) measured at `time_s` (vehicle clock); answers a_y once three
    /// samples span at least half a window.
    pub fn push(&mut self, time_s: f64, climb_m_s: f64) -> Option<VerticalAccelSample> {
        if !time_s.is_finite() || !climb_m_s.is_finite() {
            return None;
        }
        if let Some(&(newest_s, _)) = self.samples.back() {
            if time_s < newest_s - REBOOT_BACK_S {
                self.samples.clear();
            } else if time_s <= newest_s {
                return None;
            }
        }
        self.samples.push_back((time_s, climb_m_s));
        let max_span_s = CLIMB_MAX_SPAN_WINDOWS * self.window_s;
        while let Some(&(oldest_s, _)) = self.samples.front() {
            let stale = oldest_s < time_s - self.window_s;
            if time_s - oldest_s > max_span_s || (stale && self.samples.len() > CLIMB_MIN_SAMPLES) {
                self.samples.pop_front();
            } else {
                break;
            }
        }
        let span_s = time_s - self.samples.front()?.0;
        if self.samples.len() < CLIMB_MIN_SAMPLES || span_s < 0.5 * self.window_s {
            return None;
        }
        let n = self.samples.len() as f64;
        let mean_t = self.samples.iter().map(|s| s.0).sum::<f64>() / n;
        let mean_v = self.samples.iter().map(|s| s.1).sum::<f64>() / n;
        let (sxy, sxx) = self.samples.iter().fold((0.0, 0.0), |(sxy, sxx), &(t, v)| {
            let dt = t - mean_t;
            (sxy + dt * (v - mean_v), sxx + dt * dt)
        });
        Some(VerticalAccelSample {
            time_s: mean_t,
            clock: SampleClock::Boot,
            accel_m_s2: sxy / sxx,
            source: AccelSource::ClimbDerivative,
            estimated: true,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ucavlink_dialect::ucav::{
        ATTITUDE_DATA, ATTITUDE_QUATERNION_DATA, HIGHRES_IMU_DATA, RAW_IMU_DATA, SCALED_IMU_DATA,
        SCALED_IMU2_DATA, SCALED_IMU3_DATA,
    };

    const G: f64 = G0_M_S2;

    fn attitude(t_ms: u32, roll: f64, pitch: f64, yaw: f64) -> MavMessage {
        MavMessage::ATTITUDE(ATTITUDE_DATA {
            time_boot_ms: t_ms,
            roll: roll as f32,
            pitch: pitch as f32,
            yaw: yaw as f32,
            ..Default::default()
        })
    }

    fn highres(t_usec: u64, f: [f64; 3]) -> MavMessage {
        MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
            time_usec: t_usec,
            xacc: f[0] as f32,
            yacc: f[1] as f32,
            zacc: f[2] as f32,
            ..Default::default()
        })
    }

    /// Body→NED quaternion of Z-Y-X Euler angles, from the half-angle formula (independent of
    /// the rotation rows the module uses).
    fn quaternion(roll: f64, pitch: f64, yaw: f64) -> [f64; 4] {
        let (sr, cr) = (roll / 2.0).sin_cos();
        let (sp, cp) = (pitch / 2.0).sin_cos();
        let (sy, cy) = (yaw / 2.0).sin_cos();
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    }

    fn accel_of(imu: &mut ImuVerticalAccel, msg: &MavMessage) -> f64 {
        imu.on_message(msg).expect("a sample").accel_m_s2
    }

    #[test]
    fn level_at_rest_reads_zero() {
        let mut imu = ImuVerticalAccel::default();
        imu.on_message(&attitude(1000, 0.0, 0.0, 1.2));
        let s = imu.on_message(&highres(1_000_000, [0.0, 0.0, -G])).unwrap();
        assert!(s.accel_m_s2.abs() < 1e-6, "{}", s.accel_m_s2);
        assert_eq!((s.time_s, s.clock), (1.0, SampleClock::Boot));
        assert_eq!(s.source, AccelSource::HighresImu);
        assert!(!s.estimated);
    }

    #[test]
    fn coordinated_level_turn_is_not_a_climb() {
        // 30° bank, level: lift along body z carries g / cos φ; the earth-frame a_y is 0 where
        // the attitude-blind −zacc − g would read g (1/cos φ − 1) ≈ 1.5 m/s².
        let bank = 30f64.to_radians();
        let mut imu = ImuVerticalAccel::default();
        imu.on_message(&attitude(2000, bank, 0.0, 0.4));
        let f_z = -G / bank.cos();
        let a = accel_of(&mut imu, &highres(2_010_000, [0.0, 0.0, f_z]));
        assert!(a.abs() < 1e-5, "{a}");
        assert!(-f_z - G > 1.5, "the naive reading is a climb");
    }

    #[test]
    fn pitched_climb_with_acceleration() {
        // Pitch θ, accelerating upwards at a: f_NED = (0, 0, −(a + g)), and with a pitch-only
        // rotation f_body = (sin θ (a + g), 0, −cos θ (a + g)).
        let (pitch, a_up) = (12f64.to_radians(), 2.5);
        let mut imu = ImuVerticalAccel::default();
        imu.on_message(&attitude(500, 0.0, pitch, 0.0));
        let f = [pitch.sin() * (a_up + G), 0.0, -pitch.cos() * (a_up + G)];
        let a = accel_of(&mut imu, &highres(500_000, f));
        assert!((a - a_up).abs() < 1e-5, "{a}");
        // Steady climb at the same pitch: a_y = 0 although xacc = g sin θ.
        let f = [pitch.sin() * G, 0.0, -pitch.cos() * G];
        assert!(accel_of(&mut imu, &highres(510_000, f)).abs() < 1e-5);
    }

    #[test]
    fn quaternion_and_euler_agree() {
        let (roll, pitch, yaw) = (0.4, -0.25, 2.0);
        let f = [1.3, -0.7, -10.9];
        let mut euler = ImuVerticalAccel::default();
        euler.on_message(&attitude(100, roll, pitch, yaw));
        let mut quat = ImuVerticalAccel::default();
        let q = quaternion(roll, pitch, yaw).map(|c| c as f32);
        quat.on_message(&MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
            time_boot_ms: 100,
            q1: q[0],
            q2: q[1],
            q3: q[2],
            q4: q[3],
            ..Default::default()
        }));
        let imu = highres(100_000, f);
        let (a_e, a_q) = (accel_of(&mut euler, &imu), accel_of(&mut quat, &imu));
        assert!((a_e - a_q).abs() < 1e-5, "{a_e} vs {a_q}");
        // And both equal the analytic down row (−sθ, sφcθ, cφcθ)·f − g, sign flipped.
        let row = [
            -pitch.sin(),
            roll.sin() * pitch.cos(),
            roll.cos() * pitch.cos(),
        ];
        let expected = -(row[0] * f[0] + row[1] * f[1] + row[2] * f[2]) - G;
        assert!((a_e - expected).abs() < 1e-5, "{a_e} vs {expected}");
    }

    #[test]
    fn milli_g_messages_are_scaled() {
        let mut imu = ImuVerticalAccel::default();
        imu.on_message(&attitude(3000, 0.0, 0.0, 0.0));
        // −1200 mG on body z, level: a_y = 1.2 g − g = 0.2 g.
        let xyz = (0i16, 0i16, -1200i16);
        let scaled = [
            MavMessage::SCALED_IMU(SCALED_IMU_DATA {
                time_boot_ms: 3000,
                xacc: xyz.0,
                yacc: xyz.1,
                zacc: xyz.2,
                ..Default::default()
            }),
            MavMessage::SCALED_IMU2(SCALED_IMU2_DATA {
                time_boot_ms: 3000,
                zacc: xyz.2,
                ..Default::default()
            }),
            MavMessage::SCALED_IMU3(SCALED_IMU3_DATA {
                time_boot_ms: 3000,
                zacc: xyz.2,
                ..Default::default()
            }),
        ];
        let sources = [
            AccelSource::ScaledImu,
            AccelSource::ScaledImu2,
            AccelSource::ScaledImu3,
        ];
        for (msg, source) in scaled.iter().zip(sources) {
            // A fresh reader each: one reader keeps to the first IMU it hears.
            let mut imu = imu.clone();
            let s = imu.on_message(msg).unwrap();
            assert!((s.accel_m_s2 - 0.2 * G).abs() < 1e-9, "{s:?}");
            assert_eq!((s.source, s.time_s), (source, 3.0));
        }
        let raw = |scale| {
            let mut imu = ImuVerticalAccel::new(ImuConfig {
                raw_imu_mg_per_lsb: scale,
                ..ImuConfig::default()
            });
            imu.on_message(&attitude(3000, 0.0, 0.0, 0.0));
            imu.on_message(&MavMessage::RAW_IMU(RAW_IMU_DATA {
                time_usec: 3_000_000,
                zacc: -600,
                ..Default::default()
            }))
            .unwrap()
        };
        // ArduPilot's 1 mG/LSB: −600 mG reads as a 0.4 g descent acceleration...
        assert!((raw(1.0).accel_m_s2 + 0.4 * G).abs() < 1e-9);
        // ...and a 2 mG/LSB sensor's −600 LSB is −1200 mG.
        let s = raw(2.0);
        assert!((s.accel_m_s2 - 0.2 * G).abs() < 1e-9);
        assert_eq!(s.source, AccelSource::RawImu);
    }

    #[test]
    fn epoch_stamps_use_the_system_time_offset_or_are_flagged() {
        let unix_boot_s = 1_766_000_000.0;
        let epoch_usec = ((unix_boot_s + 42.0) * 1e6) as u64;
        let mut imu = ImuVerticalAccel::default();
        imu.on_message(&attitude(42_000, 0.0, 0.0, 0.0));
        let s = imu
            .on_message(&highres(epoch_usec, [0.0, 0.0, -G]))
            .unwrap();
        assert_eq!(s.clock, SampleClock::Unix, "no SYSTEM_TIME yet");
        assert!((s.time_s - (unix_boot_s + 42.0)).abs() < 1e-3);
        // A vehicle without GPS time says nothing about the offset.
        imu.on_message(&MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
            time_unix_usec: 0,
            time_boot_ms: 41_000,
        }));
        assert_eq!(imu.unix_minus_boot_s(), None);
        imu.on_message(&MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
            time_unix_usec: ((unix_boot_s + 41.0) * 1e6) as u64,
            time_boot_ms: 41_000,
        }));
        let s = imu
            .on_message(&highres(epoch_usec, [0.0, 0.0, -G]))
            .unwrap();
        assert_eq!(s.clock, SampleClock::Boot);
        assert!((s.time_s - 42.0).abs() < 1e-5, "{}", s.time_s);
        // Boot stamps are taken as they are.
        assert_eq!(usec_to_boot_s(42_000_000, None), (42.0, SampleClock::Boot));
    }

    #[test]
    fn stale_attitude_is_refused() {
        let mut imu = ImuVerticalAccel::default();
        let level = [0.0, 0.0, -G];
        assert_eq!(imu.on_message(&highres(1_000_000, level)), None);
        assert_eq!(imu.rejects().no_attitude, 1);
        imu.on_message(&attitude(1000, 0.5, 0.0, 0.0));
        assert!(imu.on_message(&highres(1_150_000, level)).is_some());
        assert_eq!(imu.on_message(&highres(1_250_000, level)), None);
        assert_eq!(imu.rejects().stale_attitude, 1);
        // An attitude from the future is no better aligned.
        assert_eq!(imu.on_message(&highres(700_000, level)), None);
        assert_eq!(imu.rejects().stale_attitude, 2);
        // A NaN attitude does not replace the last good one.
        imu.on_message(&attitude(1240, f64::NAN, 0.0, 0.0));
        assert_eq!(imu.on_message(&highres(1_250_000, level)), None);
        // A restart forgets the attitude too.
        imu.restart();
        assert_eq!(imu.on_message(&highres(1_000_000, level)), None);
        assert_eq!(imu.rejects().no_attitude, 2, "the counts go on");
    }

    #[test]
    fn every_telemetry_style_is_stamped_on_the_boot_clock() {
        use ucavlink_dialect::Message;
        use ucavlink_dialect::ucav::{
            ALTITUDE_DATA, GLOBAL_POSITION_INT_DATA, LOCAL_POSITION_NED_DATA, VFR_HUD_DATA,
        };
        let q = MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
            time_boot_ms: 12_340,
            q1: 1.0,
            ..Default::default()
        });
        let lpn = MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: 12_360,
            ..Default::default()
        });
        let altitude = MavMessage::ALTITUDE(ALTITUDE_DATA {
            time_usec: 12_380_000,
            ..Default::default()
        });
        let gpi = MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
            time_boot_ms: 12_400,
            ..Default::default()
        });
        // PX4 style (no GLOBAL_POSITION_INT, no ATTITUDE) and ArduPilot style alike.
        for (msg, t_s) in [
            (q.clone(), 12.34),
            (lpn, 12.36),
            (highres(12_370_000, [0.0; 3]), 12.37),
            (altitude, 12.38),
            (gpi, 12.4),
            (attitude(12_410, 0.0, 0.0, 0.0), 12.41),
        ] {
            let got = boot_stamp_s(&msg).expect("a boot stamp");
            assert!((got - t_s).abs() < 1e-9, "{msg:?}: {got}");
            assert!(is_boot_stamped(msg.message_id()), "{msg:?}");
        }
        // A Unix epoch time_usec is another clock: not a boot stamp.
        let epoch = highres(1_766_000_012_370_000, [0.0; 3]);
        assert_eq!(boot_stamp_s(&epoch), None);
        let hud = MavMessage::VFR_HUD(VFR_HUD_DATA::default());
        assert_eq!(boot_stamp_s(&hud), None);
        assert!(!is_boot_stamped(hud.message_id()));
        // What the reader needs is what `is_imu_input` lets through: the quaternion alone
        // gives the attitude a PX4-style HIGHRES_IMU is rotated with.
        let mut imu = ImuVerticalAccel::default();
        assert!(is_imu_input(q.message_id()));
        imu.on_message(&q);
        let s = imu.on_message(&highres(12_350_000, [0.0, 0.0, -G - 1.0]));
        assert!((s.expect("a sample").accel_m_s2 - 1.0).abs() < 1e-6);
        for id in [
            SCALED_IMU2_DATA::ID,
            SCALED_IMU3_DATA::ID,
            RAW_IMU_DATA::ID,
            SYSTEM_TIME_DATA::ID,
        ] {
            assert!(is_imu_input(id), "{id}");
        }
        assert!(!is_imu_input(GLOBAL_POSITION_INT_DATA::ID));
    }

    #[test]
    fn one_imu_at_a_time() {
        let mut imu = ImuVerticalAccel::default();
        imu.on_message(&attitude(1000, 0.0, 0.0, 0.0));
        let scaled2 = |t_ms| {
            MavMessage::SCALED_IMU2(SCALED_IMU2_DATA {
                time_boot_ms: t_ms,
                zacc: -1000,
                ..Default::default()
            })
        };
        let raw = |t_usec| {
            MavMessage::RAW_IMU(RAW_IMU_DATA {
                time_usec: t_usec,
                zacc: -1010,
                ..Default::default()
            })
        };
        // RAW_IMU is heard first: SCALED_IMU2 beside it is left out.
        assert_eq!(
            imu.on_message(&raw(1_000_000)).unwrap().source,
            AccelSource::RawImu
        );
        assert_eq!(imu.on_message(&scaled2(1010)), None);
        assert_eq!(imu.rejects().other_source, 1);
        imu.on_message(&attitude(2150, 0.0, 0.0, 0.0));
        // RAW_IMU falls silent for more than a second: SCALED_IMU2 takes over, and keeps it.
        let s = imu.on_message(&scaled2(2100)).unwrap();
        assert_eq!(s.source, AccelSource::ScaledImu2);
        assert_eq!(imu.on_message(&raw(2_110_000)), None);
    }

    #[test]
    fn climb_derivative_of_a_slow_stream() {
        // 2 Hz climb samples on a 0.8 m/s² ramp: three samples span 1 s, twice the window.
        let mut d = ClimbDifferentiator::new(0.5);
        let got: Vec<_> = (0..10)
            .filter_map(|i| {
                let t = 0.5 * i as f64;
                d.push(t, 0.8 * t)
            })
            .collect();
        assert_eq!(got.len(), 8, "from the third sample on");
        assert!(got.iter().all(|s| (s.accel_m_s2 - 0.8).abs() < 1e-9));
        // A 2.5 s gap is more than four windows: the old samples go.
        assert_eq!(d.push(7.0, 5.6), None);
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig { cases: 256, ..Default::default() })]

        /// Any attitude, any manoeuvre: the body specific force built with nalgebra's Z-Y-X
        /// rotation (independent of the module's rows) gives back the earth-frame a_y, from
        /// ATTITUDE and from ATTITUDE_QUATERNION alike.
        #[test]
        fn any_attitude_recovers_the_vertical_acceleration(
            roll in -3.1f64..3.1,
            pitch in -1.5f64..1.5,
            yaw in -3.1f64..3.1,
            a_north in -20.0f64..20.0,
            a_east in -20.0f64..20.0,
            a_up in -30.0f64..30.0,
        ) {
            let r = nalgebra::Rotation3::from_euler_angles(roll, pitch, yaw);
            let f_ned = nalgebra::Vector3::new(a_north, a_east, -a_up - G);
            let f_body = r.inverse() * f_ned;
            let imu = highres(1_000_000, [f_body.x, f_body.y, f_body.z]);
            let mut euler = ImuVerticalAccel::default();
            euler.on_message(&attitude(1000, roll, pitch, yaw));
            let q = nalgebra::UnitQuaternion::from_rotation_matrix(&r);
            let mut quat = ImuVerticalAccel::default();
            quat.on_message(&MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
                time_boot_ms: 1000,
                q1: q.w as f32,
                q2: q.i as f32,
                q3: q.j as f32,
                q4: q.k as f32,
                ..Default::default()
            }));
            // f32 fields: a few 1e-6 of the ~40 m/s² magnitudes.
            for got in [accel_of(&mut euler, &imu), accel_of(&mut quat, &imu)] {
                proptest::prop_assert!((got - a_up).abs() < 1e-3, "{} vs {}", got, a_up);
            }
        }
    }

    #[test]
    fn climb_derivative_is_exact_for_a_quadratic_climb() {
        // V_y = 0.3 t² − 2 t + 1: a_y = 0.6 t − 2, exact at the window's mean time.
        let mut d = ClimbDifferentiator::new(0.5);
        let climb = |t: f64| 0.3 * t * t - 2.0 * t + 1.0;
        let mut last = None;
        for i in 0..40 {
            let t = 10.0 + 0.1 * i as f64;
            if let Some(s) = d.push(t, climb(t)) {
                assert!(s.estimated);
                assert_eq!(s.source, AccelSource::ClimbDerivative);
                assert!(
                    (s.accel_m_s2 - (0.6 * s.time_s - 2.0)).abs() < 1e-9,
                    "{s:?}"
                );
                assert!(s.time_s < t, "stamped inside the window");
                last = Some(s);
            }
        }
        assert!(last.is_some(), "answers once the window fills");
    }

    #[test]
    fn climb_derivative_averages_quantisation_and_resets_on_reboot() {
        // GLOBAL_POSITION_INT's cm/s steps on a 1.5 m/s² ramp.
        let mut d = ClimbDifferentiator::default();
        let mut got = Vec::new();
        for i in 0..50 {
            let t = 0.1 * i as f64;
            let climb = (1.5 * t * 100.0).round() / 100.0;
            got.extend(d.push(t, climb));
        }
        assert!(got.iter().all(|s| (s.accel_m_s2 - 1.5).abs() < 0.05));
        // Nothing before three samples; a clock jump back starts over.
        assert_eq!(d.push(1.0, 0.0), None);
        assert_eq!(d.push(1.1, 0.0), None);
        assert!(d.push(1.4, 0.0).is_some());
        // The caller's timeline says the clock restarted: nothing old is fitted.
        d.restart();
        assert_eq!(d.push(1.5, 0.0), None);
        assert_eq!(d.push(1.4, 0.0), None, "a repeated stamp is no new sample");
        assert_eq!(d.push(f64::NAN, 0.0), None);
    }
}
