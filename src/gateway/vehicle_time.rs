//! Vehicle time: the one rule for a vehicle clock that jumps (docs/design.md, "Vehicle time"),
//! and the estimate of vehicle time − gateway time from the vehicle's own timestamps.
//!
//! [`VehicleTimeline`] classifies each vehicle timestamp against the previous one: a clock that
//! goes back by more than [`REBOOT_BACK_S`] is a reboot; one that runs ahead of the gateway's
//! clock by more than [`MAX_CLOCK_LEAD_S`] is a leap, refused until [`LEAP_CONFIRM_STAMPS`]
//! consecutive stamps agree on the new base. The clock estimate, the sample gate and the
//! compensator all ask it, each with its own instance at its own point of the path.

use serde::Serialize;
use ucavlink_dialect::MessageData as _;
use ucavlink_dialect::ucav::{MavMessage, SYSTEM_TIME_DATA, TIMESYNC_DATA, UcavDelaySource};

use crate::proto::timesync::{ClockEstimate, ClockMethod, LinkClock, LinkClockConfig};

/// A vehicle clock going back by more than this is a reboot, s.
pub const REBOOT_BACK_S: f64 = 1.0;
/// How far the vehicle's clock may run ahead of the gateway's between two stamps, s.
pub const MAX_CLOCK_LEAD_S: f64 = 5.0;
/// Consecutive stamps agreeing on a leapt time base before it is taken.
pub const LEAP_CONFIRM_STAMPS: u32 = 10;

/// What one vehicle timestamp means.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimeJump {
    /// The clock runs on as expected (also the first stamp).
    Continues,
    /// The clock went back: the vehicle rebooted. Everything keyed on its time starts over.
    Rebooted,
    /// The stamp leapt ahead and is not (yet) confirmed: refuse it.
    Leapt,
    /// Enough stamps agree on a leapt base: take it as a new time base (start over).
    NewBase,
}

impl TimeJump {
    /// Whether the stamp may be used.
    pub fn accepted(self) -> bool {
        self != TimeJump::Leapt
    }

    /// Whether what was keyed on the old time base must be dropped.
    pub fn restarts(self) -> bool {
        matches!(self, TimeJump::Rebooted | TimeJump::NewBase)
    }
}

/// The one rule for vehicle-time jumps, fed (gateway time, vehicle time) pairs.
#[derive(Debug, Clone, Copy, Default)]
pub struct VehicleTimeline {
    /// The last accepted stamp: (vehicle time, gateway time).
    last: Option<(f64, f64)>,
    /// Consecutive stamps on a leapt base: (newest vehicle time, gateway time, count).
    leap: Option<(f64, f64, u32)>,
}

impl VehicleTimeline {
    /// Classifies the vehicle stamp `vehicle_s` received at gateway time `now_s`.
    pub fn observe(&mut self, now_s: f64, vehicle_s: f64) -> TimeJump {
        let Some((last_v, last_g)) = self.last else {
            self.last = Some((vehicle_s, now_s));
            return TimeJump::Continues;
        };
        let jump = if vehicle_s < last_v - REBOOT_BACK_S {
            TimeJump::Rebooted
        } else if (vehicle_s - last_v) - (now_s - last_g) > MAX_CLOCK_LEAD_S {
            let count = match self.leap {
                Some((t, at_s, n))
                    if vehicle_s >= t && (vehicle_s - t) - (now_s - at_s) <= MAX_CLOCK_LEAD_S =>
                {
                    n + 1
                }
                _ => 1,
            };
            self.leap = Some((vehicle_s, now_s, count));
            if count >= LEAP_CONFIRM_STAMPS {
                TimeJump::NewBase
            } else {
                return TimeJump::Leapt;
            }
        } else {
            TimeJump::Continues
        };
        self.leap = None;
        // A stamp slightly back (jitter) does not move the reference back.
        let newest_v = if jump.restarts() {
            vehicle_s
        } else {
            vehicle_s.max(last_v)
        };
        self.last = Some((newest_v, now_s));
        jump
    }

    /// The newest accepted vehicle time.
    pub fn last_vehicle_s(&self) -> Option<f64> {
        self.last.map(|(v, _)| v)
    }
}

/// Estimates vehicle time − gateway time from the vehicle's timestamps as frames reach the
/// gateway, before it delays them: the largest offset seen is the least delayed; it slowly
/// gives way so clock drift is followed; a reboot or a confirmed new base resets it.
#[derive(Debug, Clone, Default)]
pub struct VehicleClock {
    offset_s: Option<f64>,
    updated_s: f64,
    timeline: VehicleTimeline,
}

impl VehicleClock {
    /// Follows drift of up to 100 ppm.
    const DRIFT_PER_S: f64 = 1e-4;

    /// Feeds a vehicle timestamp `vehicle_time_s` received at gateway time `now_s`.
    pub fn observe(&mut self, now_s: f64, vehicle_time_s: f64) {
        let jump = self.timeline.observe(now_s, vehicle_time_s);
        if !jump.accepted() {
            return;
        }
        let candidate = vehicle_time_s - now_s;
        self.offset_s = Some(match self.offset_s {
            Some(old) if !jump.restarts() => {
                let aged = old - Self::DRIFT_PER_S * (now_s - self.updated_s).max(0.0);
                aged.max(candidate)
            }
            _ => candidate,
        });
        self.updated_s = now_s;
    }

    /// The estimate of vehicle time − gateway time, s; `None` before the first stamp.
    pub fn offset_s(&self) -> Option<f64> {
        self.offset_s
    }
}

/// How the compensation knows each sample's age (docs/design.md, "Vehicle time").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum DelaySource {
    /// An external vehicle not heard from yet.
    Unknown,
    /// The gateway injects the delay itself: it knows each sample's age exactly.
    Injected,
    /// Estimated from the vehicle's clocks by [`LinkClock`].
    SystemTime,
    /// Estimated from TIMESYNC round trips.
    Timesync,
    /// Estimated from the least-delayed vehicle timestamps (minimum filter).
    MinFilter,
}

impl From<ClockMethod> for DelaySource {
    fn from(method: ClockMethod) -> Self {
        match method {
            ClockMethod::SystemTime => DelaySource::SystemTime,
            ClockMethod::Timesync => DelaySource::Timesync,
            ClockMethod::MinFilter => DelaySource::MinFilter,
        }
    }
}

impl DelaySource {
    /// Its UCAV_DELAY_SOURCE value in UCAV_LINK_STATUS.
    pub fn to_dialect(self) -> UcavDelaySource {
        match self {
            DelaySource::Unknown => UcavDelaySource::UCAV_DELAY_SOURCE_UNKNOWN,
            DelaySource::Injected => UcavDelaySource::UCAV_DELAY_SOURCE_INJECTED,
            DelaySource::SystemTime => UcavDelaySource::UCAV_DELAY_SOURCE_SYSTEM_TIME,
            DelaySource::Timesync => UcavDelaySource::UCAV_DELAY_SOURCE_TIMESYNC,
            DelaySource::MinFilter => UcavDelaySource::UCAV_DELAY_SOURCE_MIN_FILTER,
        }
    }
}

/// An external vehicle's clock as the compensation uses it. When the gateway injects the
/// delay, the offset fitted at ingress ([`VehicleClock`]) is exact up to the (unseen) delay in
/// front of the gateway, which is taken as none. When it does not (`--link zero` in front of a
/// real radio), the delay is all in front of it, so a [`LinkClock`] estimates it from the
/// vehicle's own clocks: SYSTEM_TIME, TIMESYNC exchanges, or a minimum filter.
#[derive(Debug, Clone)]
pub struct ExternalClock {
    fitted: VehicleClock,
    link: Option<LinkClock>,
    requests_sent: u64,
}

impl ExternalClock {
    /// `estimate`: the gateway injects no delay, so the link's delay must be estimated.
    pub fn new(estimate: bool, config: LinkClockConfig) -> Self {
        Self {
            fitted: VehicleClock::default(),
            link: estimate.then(|| LinkClock::new(config)),
            requests_sent: 0,
        }
    }

    /// Whether `msgid` carries something the clock reads (decode only these).
    pub fn reads(&self, msgid: u32) -> bool {
        crate::proto::imu::is_boot_stamped(msgid)
            || (self.link.is_some()
                && (msgid == SYSTEM_TIME_DATA::ID || msgid == TIMESYNC_DATA::ID))
    }

    /// A vehicle message as it reached the gateway, at `now_s` (monotonic) and `unix_s` (the
    /// gateway's Unix clock then).
    pub fn observe(&mut self, now_s: f64, unix_s: f64, msg: &MavMessage) {
        if let Some(vehicle_s) = crate::proto::imu::boot_stamp_s(msg) {
            self.fitted.observe(now_s, vehicle_s);
        }
        if let Some(link) = self.link.as_mut() {
            link.on_message(now_s, unix_s, msg);
        }
    }

    /// A TIMESYNC request to send up the link, when one is due.
    pub fn poll_request(&mut self, now_s: f64) -> Option<MavMessage> {
        let request = self.link.as_mut()?.poll_request(now_s);
        self.requests_sent += u64::from(request.is_some());
        request
    }

    /// When the next TIMESYNC request is due (the first at once); None: none is ever sent.
    pub fn poll_timeout(&self) -> Option<f64> {
        let link = self.link.as_ref()?;
        Some(link.poll_timeout().unwrap_or(f64::NEG_INFINITY))
    }

    /// The clock estimate in use, when delays are estimated and one is known.
    pub fn estimate(&self) -> Option<ClockEstimate> {
        self.link.as_ref()?.estimate()
    }

    /// Vehicle clock − gateway clock, s.
    pub fn offset_s(&self) -> Option<f64> {
        self.estimate()
            .map(|e| e.vehicle_minus_ground_s)
            .or(self.fitted.offset_s())
    }

    /// How long a command takes to reach the vehicle beyond the gateway's own link, s: the
    /// newest TIMESYNC request's, when delays are estimated (0 when injected or unknown).
    pub fn uplink_beyond_s(&self) -> f64 {
        self.estimate()
            .and_then(|e| e.uplink_delay_s)
            .unwrap_or(0.0)
            .max(0.0)
    }

    /// How each sample's age is known now.
    pub fn source(&self) -> DelaySource {
        match (&self.link, self.estimate()) {
            (None, _) => DelaySource::Injected,
            (Some(_), Some(e)) => e.method.into(),
            (Some(_), None) => DelaySource::Unknown,
        }
    }

    /// TIMESYNC requests sent so far.
    pub fn requests_sent(&self) -> u64 {
        self.requests_sent
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timeline_accepts_a_running_clock_and_flags_a_reboot() {
        let mut t = VehicleTimeline::default();
        assert_eq!(t.observe(0.0, 100.0), TimeJump::Continues);
        assert_eq!(t.observe(0.5, 100.5), TimeJump::Continues);
        // Jitter backwards by less than the reboot bound is not a reboot.
        assert_eq!(t.observe(0.6, 100.2), TimeJump::Continues);
        assert_eq!(t.observe(0.7, 0.3), TimeJump::Rebooted);
        assert_eq!(t.last_vehicle_s(), Some(0.3));
    }

    #[test]
    fn timeline_refuses_a_lone_leap_and_takes_a_confirmed_base() {
        let mut t = VehicleTimeline::default();
        t.observe(1.0, 101.0);
        assert_eq!(t.observe(1.05, 86_400.0), TimeJump::Leapt);
        assert_eq!(t.observe(1.1, 101.1), TimeJump::Continues);
        for k in 1..LEAP_CONFIRM_STAMPS {
            let now = 1.1 + 0.05 * f64::from(k);
            assert_eq!(t.observe(now, 5_000.0 + now), TimeJump::Leapt, "stamp {k}");
        }
        let now = 1.1 + 0.05 * f64::from(LEAP_CONFIRM_STAMPS);
        assert_eq!(t.observe(now, 5_000.0 + now), TimeJump::NewBase);
        assert_eq!(t.observe(now + 0.05, 5_000.05 + now), TimeJump::Continues);
    }

    #[test]
    fn clock_takes_the_least_delayed_offset_and_resets_on_reboot() {
        let mut c = VehicleClock::default();
        // Vehicle booted 100 s before the gateway started; transit jitter 0–5 ms.
        for (k, jitter) in [0.004, 0.0, 0.005, 0.001].iter().enumerate() {
            let now = 1.0 + k as f64 * 0.02;
            c.observe(now, now + 100.0 - jitter);
        }
        // Within the drift allowance (100 ppm) of the best sample.
        assert!((c.offset_s().unwrap() - 100.0).abs() < 1e-5);
        c.observe(2.0, 0.5);
        assert!((c.offset_s().unwrap() - (0.5 - 2.0)).abs() < 1e-12);
    }

    #[test]
    fn clock_ignores_one_leapt_timestamp_and_takes_a_confirmed_base() {
        let mut c = VehicleClock::default();
        c.observe(1.0, 101.0);
        c.observe(1.05, 86_400.0);
        assert!((c.offset_s().unwrap() - 100.0).abs() < 1e-3);
        for k in 0..LEAP_CONFIRM_STAMPS {
            let now = 1.1 + 0.05 * f64::from(k);
            c.observe(now, 5_000.0 + now);
        }
        assert!((c.offset_s().unwrap() - 5_000.0).abs() < 1e-3);
    }
}
