//! The telemetry stream schedule: which messages the vehicle emits, at which interval, and when
//! each is next due (MAV_CMD_SET_MESSAGE_INTERVAL changes it).

use ucavlink_dialect::MessageData as _;
use ucavlink_dialect::ucav::{
    ALTITUDE_DATA, ATTITUDE_DATA, EXTENDED_SYS_STATE_DATA, GLOBAL_POSITION_INT_DATA,
    HEARTBEAT_DATA, HIGHRES_IMU_DATA, HOME_POSITION_DATA, LOCAL_POSITION_NED_DATA, SYS_STATUS_DATA,
    SYSTEM_TIME_DATA, UCAV_STATE_DATA, VFR_HUD_DATA,
};

/// A message the vehicle can stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum StreamKind {
    /// HEARTBEAT.
    Heartbeat,
    /// SYS_STATUS.
    SysStatus,
    /// SYSTEM_TIME.
    SystemTime,
    // Within one instant the streams go out in this order: the IMU and attitude before the
    // position messages, so a receiver that builds a sample on GLOBAL_POSITION_INT already
    // has that instant's IMU.
    /// ATTITUDE.
    Attitude,
    /// HIGHRES_IMU.
    HighresImu,
    /// GLOBAL_POSITION_INT.
    GlobalPositionInt,
    /// LOCAL_POSITION_NED.
    LocalPositionNed,
    /// VFR_HUD.
    VfrHud,
    /// ALTITUDE.
    Altitude,
    /// UCAV_STATE.
    UcavState,
    /// Not in the list of docs/design.md, "MAVLink"; MAVSDK and QGC read the landed state (in
    /// air) from it.
    ExtendedSysState,
    /// Off by default (sent on request); MAVSDK's health checks wait for it.
    HomePosition,
}

impl StreamKind {
    /// Every stream, in emission order within one instant.
    pub const ALL: [StreamKind; 12] = [
        StreamKind::Heartbeat,
        StreamKind::SysStatus,
        StreamKind::SystemTime,
        StreamKind::Attitude,
        StreamKind::HighresImu,
        StreamKind::GlobalPositionInt,
        StreamKind::LocalPositionNed,
        StreamKind::VfrHud,
        StreamKind::Altitude,
        StreamKind::UcavState,
        StreamKind::ExtendedSysState,
        StreamKind::HomePosition,
    ];

    /// The MAVLink message id.
    pub fn msgid(self) -> u32 {
        match self {
            StreamKind::Heartbeat => HEARTBEAT_DATA::ID,
            StreamKind::SysStatus => SYS_STATUS_DATA::ID,
            StreamKind::SystemTime => SYSTEM_TIME_DATA::ID,
            StreamKind::Attitude => ATTITUDE_DATA::ID,
            StreamKind::GlobalPositionInt => GLOBAL_POSITION_INT_DATA::ID,
            StreamKind::LocalPositionNed => LOCAL_POSITION_NED_DATA::ID,
            StreamKind::VfrHud => VFR_HUD_DATA::ID,
            StreamKind::Altitude => ALTITUDE_DATA::ID,
            StreamKind::HighresImu => HIGHRES_IMU_DATA::ID,
            StreamKind::UcavState => UCAV_STATE_DATA::ID,
            StreamKind::ExtendedSysState => EXTENDED_SYS_STATE_DATA::ID,
            StreamKind::HomePosition => HOME_POSITION_DATA::ID,
        }
    }

    /// The stream of message id `msgid`, if any.
    pub fn from_msgid(msgid: u32) -> Option<StreamKind> {
        StreamKind::ALL
            .into_iter()
            .find(|kind| kind.msgid() == msgid)
    }

    /// docs/design.md, "MAVLink": HEARTBEAT and SYS_STATUS 1 Hz, VFR_HUD 10 Hz, the telemetry
    /// 50 Hz;
    /// EXTENDED_SYS_STATE 1 Hz; HOME_POSITION only on request (`None`).
    pub fn default_interval_s(self) -> Option<f64> {
        match self {
            StreamKind::Heartbeat | StreamKind::SysStatus | StreamKind::ExtendedSysState => {
                Some(1.0)
            }
            StreamKind::VfrHud => Some(0.1),
            StreamKind::HomePosition => None,
            _ => Some(TELEMETRY_INTERVAL_S),
        }
    }

    /// The default interval with ideal sensors (`ideal`) on a sim stepped every `sim_dt_s`:
    /// every 50 Hz stream but SYSTEM_TIME at every step, the rest as
    /// [`default_interval_s`](Self::default_interval_s).
    pub fn default_interval_for_s(self, ideal: bool, sim_dt_s: f64) -> Option<f64> {
        let interval_s = self.default_interval_s();
        if ideal && self != StreamKind::SystemTime && interval_s == Some(TELEMETRY_INTERVAL_S) {
            Some(sim_dt_s)
        } else {
            interval_s
        }
    }

    /// Whether the message reports sensed values (the standard telemetry).
    pub fn is_sensed(self) -> bool {
        matches!(
            self,
            StreamKind::Attitude
                | StreamKind::HighresImu
                | StreamKind::GlobalPositionInt
                | StreamKind::LocalPositionNed
                | StreamKind::VfrHud
                | StreamKind::Altitude
        )
    }
}

/// The telemetry interval (50 Hz; docs/design.md, "MAVLink").
const TELEMETRY_INTERVAL_S: f64 = 0.02;

/// One stream's schedule; `interval_s = None` is disabled.
#[derive(Debug, Clone, Copy)]
struct Stream {
    kind: StreamKind,
    interval_s: Option<f64>,
    next_due_s: f64,
}

/// The schedule of every stream, in vehicle time (seconds since boot).
#[derive(Debug, Clone)]
pub struct StreamTable {
    streams: Vec<Stream>,
    ideal: bool,
    sim_dt_s: f64,
}

impl StreamTable {
    /// Every stream at its default rate (see [`StreamKind::default_interval_for_s`]), the first
    /// sample of each due at boot.
    pub fn with_defaults(ideal: bool, sim_dt_s: f64) -> StreamTable {
        StreamTable {
            streams: StreamKind::ALL
                .into_iter()
                .map(|kind| Stream {
                    kind,
                    interval_s: kind.default_interval_for_s(ideal, sim_dt_s),
                    next_due_s: 0.0,
                })
                .collect(),
            ideal,
            sim_dt_s,
        }
    }

    /// Makes every stream due at `t_s` at the earliest.
    pub fn delay_all_to(&mut self, t_s: f64) {
        for stream in &mut self.streams {
            stream.next_due_s = stream.next_due_s.max(t_s);
        }
    }

    /// The interval `kind` starts with (and returns to on MAV_CMD_SET_MESSAGE_INTERVAL 0).
    pub fn default_interval_s(&self, kind: StreamKind) -> Option<f64> {
        kind.default_interval_for_s(self.ideal, self.sim_dt_s)
    }

    /// The earliest due time of an enabled stream.
    pub fn next_due_s(&self) -> Option<f64> {
        self.streams
            .iter()
            .filter(|stream| stream.interval_s.is_some())
            .map(|stream| stream.next_due_s)
            .min_by(f64::total_cmp)
    }

    /// Pops the streams due at or before `t_s` into `due`, rescheduling each one interval
    /// later. A stream that fell more than `catch_up_s` behind skips the missed samples.
    pub fn take_due(&mut self, t_s: f64, catch_up_s: f64, due: &mut Vec<StreamKind>) -> u64 {
        let mut skipped = 0;
        for stream in &mut self.streams {
            let Some(interval_s) = stream.interval_s else {
                continue;
            };
            if stream.next_due_s > t_s + TIME_EPS_S {
                continue;
            }
            due.push(stream.kind);
            stream.next_due_s += interval_s;
            if stream.next_due_s < t_s - catch_up_s {
                let missed = ((t_s - stream.next_due_s) / interval_s).ceil();
                skipped += missed as u64;
                stream.next_due_s += missed * interval_s;
            }
        }
        skipped
    }

    /// The interval of `kind`, `None` when disabled.
    pub fn interval_s(&self, kind: StreamKind) -> Option<f64> {
        self.streams
            .iter()
            .find(|stream| stream.kind == kind)
            .and_then(|stream| stream.interval_s)
    }

    /// Sets the interval of `kind` (`None` disables it); the next sample is due one interval
    /// after `t_s`.
    pub fn set_interval(&mut self, kind: StreamKind, interval_s: Option<f64>, t_s: f64) {
        if let Some(stream) = self.streams.iter_mut().find(|stream| stream.kind == kind) {
            stream.interval_s = interval_s;
            if let Some(interval_s) = interval_s {
                stream.next_due_s = t_s + interval_s;
            }
        }
    }
}

/// Tolerance when comparing due times with step-quantised time.
pub const TIME_EPS_S: f64 = 1e-9;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn msgids_round_trip_and_defaults_follow_spec() {
        for kind in StreamKind::ALL {
            assert_eq!(StreamKind::from_msgid(kind.msgid()), Some(kind));
        }
        assert_eq!(StreamKind::Heartbeat.default_interval_s(), Some(1.0));
        assert_eq!(StreamKind::VfrHud.default_interval_s(), Some(0.1));
        assert_eq!(StreamKind::UcavState.default_interval_s(), Some(0.02));
        assert_eq!(StreamKind::HomePosition.default_interval_s(), None);
    }

    #[test]
    fn far_behind_streams_skip_instead_of_bursting() {
        let mut table = StreamTable::with_defaults(false, 0.001);
        let mut due = Vec::new();
        let enabled = StreamKind::ALL.len() - 1;
        table.take_due(0.0, 0.5, &mut due);
        assert_eq!(due.len(), enabled);
        due.clear();
        // 10 s later: every stream emits once and jumps to the present.
        let skipped = table.take_due(10.0, 0.5, &mut due);
        assert_eq!(due.len(), enabled);
        assert!(skipped > 0);
        assert!(table.next_due_s().unwrap() >= 10.0 - 0.5);
    }
}
