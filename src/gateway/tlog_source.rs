//! `--vehicle tlog:FILE`: a captured log as the gateway's vehicle. The log's vehicle frames
//! (every record not from a ground station) are handed to the core as an external vehicle's
//! datagrams at the log's own pace × `--speed`; what the ground stations send the vehicle has
//! nowhere to go and is dropped and counted. Sans-IO: the shell asks when the next frame is due
//! and takes what is due (docs/design.md, "Files and commands").

use std::net::SocketAddr;
use std::path::Path;

use serde::Serialize;

use super::GatewayError;
use crate::proto::{self, FrameView, ucav};
use crate::replay::tlog::TlogReader;

/// The address the log's frames come "from" (the core learns the vehicle from it).
pub const TLOG_VEHICLE_ADDR: SocketAddr = SocketAddr::V4(std::net::SocketAddrV4::new(
    std::net::Ipv4Addr::UNSPECIFIED,
    0,
));

/// Ground stations speak as sysid 255 by convention (MAVProxy, QGC, Mission Planner).
const GCS_SYSID: u8 = 255;
const MAV_TYPE_GCS: u8 = 6;

/// The log's schedule: vehicle frames at gateway seconds from the start of the replay.
pub struct TlogVehicle {
    /// (log seconds from the first record, frame), in log order.
    frames: Vec<(f64, Vec<u8>)>,
    next: usize,
    speed: f64,
    /// Uplink frames addressed to the vehicle: dropped (a log cannot be commanded).
    pub uplink_dropped: u64,
}

/// What `--stats` says of the log source.
#[derive(Debug, Clone, Serialize)]
pub struct TlogVehicleReport {
    /// The log file replayed.
    pub file: String,
    /// Replay speed, times the log's own pace.
    pub speed: f64,
    /// Vehicle frames in the log.
    pub vehicle_frames: usize,
    /// Vehicle frames fed to the gateway so far.
    pub frames_fed: usize,
    /// Frames the ground stations sent the vehicle, dropped (a log cannot answer).
    pub uplink_frames_dropped: u64,
}

impl TlogVehicle {
    /// Reads the log's vehicle frames; `speed` > 0 scales its pace.
    pub fn open(path: &Path, speed: f64) -> Result<Self, GatewayError> {
        let fail = |why: String| GatewayError::Config {
            file: path.display().to_string(),
            why,
        };
        let mut reader = TlogReader::open(path).map_err(|e| fail(e.to_string()))?;
        let mut records = Vec::new();
        while let Some(r) = reader.next_record().map_err(|e| fail(e.to_string()))? {
            records.push((r.timestamp_us, r.frame.bytes().to_vec()));
        }
        if records.is_empty() {
            return Err(fail("no MAVLink record in the log".to_string()));
        }
        Self::from_records(records, speed).map_err(fail)
    }

    /// A schedule over `(timestamp µs, frame)` records in log order.
    pub fn from_records(records: Vec<(u64, Vec<u8>)>, speed: f64) -> Result<Self, String> {
        if !(speed.is_finite() && speed > 0.0) {
            return Err(format!("--speed {speed}: must be a positive number"));
        }
        let gcs = ground_station_sysids(&records);
        let first_us = records.first().map_or(0, |r| r.0);
        let frames = records
            .into_iter()
            .filter(|(_, f)| FrameView::new(f).is_ok_and(|v| !gcs.contains(&v.sysid())))
            // A timestamp before the first (a clock step in the log) plays at once.
            .map(|(t, f)| (t.saturating_sub(first_us) as f64 * 1e-6, f))
            .collect();
        Ok(Self {
            frames,
            next: 0,
            speed,
            uplink_dropped: 0,
        })
    }

    /// When the next frame is due, gateway seconds from the replay's start; `None` at the end.
    pub fn next_due_s(&self) -> Option<f64> {
        self.frames.get(self.next).map(|(t, _)| *t / self.speed)
    }

    /// The next frame if it is due at `now_s`.
    pub fn pop_due(&mut self, now_s: f64) -> Option<&[u8]> {
        let due = self.next_due_s()? <= now_s;
        if !due {
            return None;
        }
        self.next += 1;
        Some(&self.frames[self.next - 1].1)
    }

    /// The report for `--stats`, naming `file`.
    pub fn report(&self, file: &Path) -> TlogVehicleReport {
        TlogVehicleReport {
            file: file.display().to_string(),
            speed: self.speed,
            vehicle_frames: self.frames.len(),
            frames_fed: self.next,
            uplink_frames_dropped: self.uplink_dropped,
        }
    }
}

/// Sysid 255 and every system whose HEARTBEAT says it is a ground station.
fn ground_station_sysids(records: &[(u64, Vec<u8>)]) -> Vec<u8> {
    let mut gcs = vec![GCS_SYSID];
    for (_, frame) in records {
        if let Ok(view) = FrameView::new(frame)
            && view.msgid() == 0
            && let Some(ucav::MavMessage::HEARTBEAT(hb)) = proto::decode(&view)
            && hb.mavtype as u8 == MAV_TYPE_GCS
            && !gcs.contains(&view.sysid())
        {
            gcs.push(view.sysid());
        }
    }
    gcs
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::proto::Encoder;

    fn heartbeat(sysid: u8, mavtype: ucav::MavType) -> Vec<u8> {
        Encoder::new(sysid, 1).encode(&ucav::MavMessage::HEARTBEAT(ucav::HEARTBEAT_DATA {
            mavtype,
            ..Default::default()
        }))
    }

    #[test]
    fn vehicle_frames_only_at_log_pace_times_speed() {
        let vehicle = heartbeat(1, ucav::MavType::MAV_TYPE_QUADROTOR);
        let gcs_255 = heartbeat(255, ucav::MavType::MAV_TYPE_GCS);
        let gcs_other = heartbeat(42, ucav::MavType::MAV_TYPE_GCS);
        let t0 = 1_700_000_000_000_000u64;
        let records = vec![
            (t0, vehicle.clone()),
            (t0 + 500_000, gcs_255),
            (t0 + 1_000_000, gcs_other.clone()),
            (t0 + 2_000_000, vehicle.clone()),
            (t0 + 3_000_000, gcs_other),
            (t0 + 4_000_000, vehicle.clone()),
        ];
        let mut log = TlogVehicle::from_records(records, 4.0).unwrap();
        // Log seconds 0, 2, 4 at speed 4: gateway seconds 0, 0.5, 1.
        let mut fed = Vec::new();
        while let Some(due) = log.next_due_s() {
            assert!(log.pop_due(due - 1e-9).is_none(), "nothing early");
            fed.push((due, log.pop_due(due).unwrap().to_vec()));
        }
        assert_eq!(
            fed,
            vec![
                (0.0, vehicle.clone()),
                (0.5, vehicle.clone()),
                (1.0, vehicle)
            ]
        );
        assert_eq!(log.report(Path::new("x.tlog")).frames_fed, 3);
    }

    #[test]
    fn bad_speed_and_empty_or_missing_logs_are_refused() {
        assert!(TlogVehicle::from_records(Vec::new(), 0.0).is_err());
        assert!(TlogVehicle::from_records(Vec::new(), f64::NAN).is_err());
        let err = TlogVehicle::open(Path::new("/nonexistent/x.tlog"), 1.0)
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("x.tlog"), "{err}");
    }
}
