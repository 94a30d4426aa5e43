//! Gateway statistics: what the core counts per direction beyond the link's own statistics,
//! and the report written as JSON on exit (`--stats FILE`).

use serde::Serialize;

use super::vehicle_time::DelaySource;
use crate::link::stats::{DelayHistogram, DelaySummary};

/// What the gateway counted on one direction (uplink GCS → vehicle, downlink vehicle → GCS).
#[derive(Debug, Clone, Default)]
pub struct DirectionCounters {
    /// Datagrams received at the ingress of this direction.
    pub datagrams_in: u64,
    /// Valid frames (or unknown-id frames) entering the link model.
    pub frames_in: u64,
    /// Frames sent out of the direction (counted once per destination datagram group).
    pub frames_out: u64,
    /// Frames that failed the CRC check at ingress: counted and not forwarded.
    pub crc_failures: u64,
    /// Frames with an id the gateway does not know, forwarded byte-exact.
    pub unknown_ids_forwarded: u64,
    /// Bytes between frames that are not a frame.
    pub garbage_bytes: u64,
    /// Frames cut short at the end of a datagram.
    pub truncated_frames: u64,
    /// Uplink frames refused by MAVLink 2 signing (unsigned, wrong key, replayed).
    pub signing_rejections: u64,
    /// Frames whose altitude/climb fields were rewritten by compensation.
    pub frames_rewritten: u64,
    /// Frames the link corrupted that the gateway sent on as they are (the receiver sees a
    /// CRC failure, as on a real link).
    pub corrupted_released: u64,
    /// Largest number of frames the direction's queue held.
    pub max_queue_len: usize,
}

/// One direction's figures in the `--stats` report: the gateway's counters and the link's.
#[derive(Debug, Clone, Default, Serialize)]
pub struct DirectionReport {
    /// Datagrams received at the ingress of this direction.
    pub datagrams_in: u64,
    /// Valid frames (or unknown-id frames) entering the link model.
    pub frames_in: u64,
    /// Frames sent out of the direction.
    pub frames_out: u64,
    /// Frames the link model lost.
    pub dropped_by_loss: u64,
    /// Frames dropped for any other reason.
    pub dropped_other: u64,
    /// Of `dropped_other`: refused because the direction's queue held `queue_limit` frames.
    pub dropped_queue_full: u64,
    /// Frames the link model corrupted.
    pub corrupted: u64,
    /// Frames the link model duplicated.
    pub duplicated: u64,
    /// Frames that failed the CRC check at ingress.
    pub crc_failures: u64,
    /// Frames with an id the gateway does not know, forwarded byte-exact.
    pub unknown_ids_forwarded: u64,
    /// Bytes between frames that are not a frame.
    pub garbage_bytes: u64,
    /// Frames cut short at the end of a datagram.
    pub truncated_frames: u64,
    /// Uplink frames refused by MAVLink 2 signing.
    pub signing_rejections: u64,
    /// Frames whose altitude/climb fields were rewritten by compensation.
    pub frames_rewritten: u64,
    /// Frames in the direction's queue at exit.
    pub queue_len: usize,
    /// Largest number of frames the direction's queue held.
    pub max_queue_len: usize,
    /// Injected delay (requested release − entry) of the released frames.
    pub delay: DelaySummary,
}

/// Everything written to `--stats FILE` on exit.
#[derive(Debug, Clone, Serialize)]
pub struct GatewayReport {
    /// Gateway time the run lasted, s.
    pub elapsed_s: f64,
    /// Unix time at gateway time 0, s: where the emulated link's delay sequence starts
    /// (`ucavlink replay --clock-start-unix` replays a flight on the sequence it flew).
    pub link_clock_start_unix_s: f64,
    /// Ground station → vehicle figures.
    pub uplink: DirectionReport,
    /// Vehicle → ground station figures.
    pub downlink: DirectionReport,
    /// Actual − requested send time of released frames, measured by the shell.
    pub release_error: Option<DelaySummary>,
    /// How late the release thread woke after its deadline (its share of `release_error`;
    /// the rest is the work done before the send).
    pub timer_wake_error: Option<DelaySummary>,
    /// Datagrams the shell could not send (full socket buffer, unreachable peer).
    pub send_failures: u64,
    /// Datagrams the receivers dropped because the core's input queue was full (a flood
    /// faster than the core); filled by the shell.
    pub ingress_dropped_datagrams: u64,
    /// What the allow-list, the client rate limit, the client-table bound and the telemetry
    /// sanity gate refused.
    pub access: super::access::AccessReport,
    /// Ground-station peers in the table at exit.
    pub clients: usize,
    /// Predictor name.
    pub predictor: String,
    /// Whether compensation rewrote the telemetry.
    pub compensate: bool,
    /// Prediction messages sent to the ground stations.
    pub predictions_emitted: u64,
    /// UCAV_LINK_STATUS messages sent to the ground stations.
    pub link_status_emitted: u64,
    /// Commands the virtual pilot sent.
    pub pilot_commands_sent: u64,
    /// RMS of (shown − true) altitude and climb over the run, when the truth is known (the
    /// built-in vehicle): the figure compensation is judged by.
    pub shown_error: Option<ShownError>,
    /// How the compensation knows each sample's age, and the delays it estimates.
    pub sample_age: SampleAgeReport,
    /// Frames that crossed the ground-station side: what the ground tlog holds.
    pub ground: GroundCounters,
    /// Ground-station frames addressed to a system no vehicle here has (dropped).
    pub unroutable_frames: u64,
    /// With several vehicles (`--count`), each one's own figures; the fields above are totals.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub vehicles: Vec<VehicleReport>,
}

/// How sample ages are known (docs/design.md, "Vehicle time"): injected by the gateway
/// (exact), or estimated from the vehicle's clocks in front of a link the gateway does not
/// emulate. The delays are the newest: the newest sample's age on arrival, the newest TIMESYNC
/// request's trip to the vehicle.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct SampleAgeReport {
    /// How the compensation knows each sample's age.
    pub source: DelaySource,
    /// The newest sample's age on arrival, s; `None` when not known.
    pub downlink_delay_s: Option<f64>,
    /// The newest TIMESYNC request's trip to the vehicle, s; `None` when not known.
    pub uplink_delay_s: Option<f64>,
    /// Bound on the error of both delays, s.
    pub error_bound_s: Option<f64>,
    /// `min-filter`: the delays read low by the link's minimum delay, which it cannot see.
    pub reads_low_by_minimum_delay: bool,
    /// TIMESYNC requests sent.
    pub timesync_requests_sent: u64,
}

/// One vehicle of a formation.
#[derive(Debug, Clone, Serialize)]
pub struct VehicleReport {
    /// The vehicle's MAVLink system id.
    pub sysid: u8,
    /// Its own figures.
    #[serde(flatten)]
    pub report: GatewayReport,
}

/// Frames on the ground stations' side of the gateway, counted as `--tlog` records them.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq, Eq)]
pub struct GroundCounters {
    /// Frames sent to ground stations, once each however many stations were sent it.
    pub frames_sent: u64,
    /// Frames in the ground stations' datagrams, whatever their CRC or signature.
    pub frames_received: u64,
    /// Vehicle frames the `--tlog` tap could not hold (the shell fell behind): not recorded.
    pub vehicle_tap_overflowed: u64,
}

/// RMS of (shown − true) and of (delayed − true) altitude and climb over the run.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct ShownError {
    /// Samples scored.
    pub samples: u64,
    /// RMS altitude error of what the ground stations were shown, m.
    pub compensated_altitude_rms_m: f64,
    /// RMS climb error of what the ground stations were shown, m/s.
    pub compensated_climb_rms_m_s: f64,
    /// RMS altitude error of what the vehicle sent, as delayed, m.
    pub delayed_altitude_rms_m: f64,
    /// RMS climb error of what the vehicle sent, as delayed, m/s.
    pub delayed_climb_rms_m_s: f64,
}

impl DirectionReport {
    /// Several vehicles' directions as one: counts summed, the delay distribution merged.
    pub fn merged<'a>(
        mut parts: impl Iterator<Item = &'a DirectionReport>,
        delay: &DelayHistogram,
    ) -> DirectionReport {
        let mut total = parts.next().cloned().unwrap_or_default();
        for d in parts {
            total.datagrams_in += d.datagrams_in;
            total.frames_in += d.frames_in;
            total.frames_out += d.frames_out;
            total.dropped_by_loss += d.dropped_by_loss;
            total.dropped_other += d.dropped_other;
            total.dropped_queue_full += d.dropped_queue_full;
            total.corrupted += d.corrupted;
            total.duplicated += d.duplicated;
            total.crc_failures += d.crc_failures;
            total.unknown_ids_forwarded += d.unknown_ids_forwarded;
            total.garbage_bytes += d.garbage_bytes;
            total.truncated_frames += d.truncated_frames;
            total.signing_rejections += d.signing_rejections;
            total.frames_rewritten += d.frames_rewritten;
            total.queue_len += d.queue_len;
            total.max_queue_len = total.max_queue_len.max(d.max_queue_len);
        }
        total.delay = delay.summary();
        total
    }
}

impl ShownError {
    /// RMS over every vehicle's samples together.
    pub fn combined(parts: impl Iterator<Item = ShownError>) -> Option<ShownError> {
        let mut n = 0u64;
        let mut sums = [0.0f64; 4];
        for e in parts {
            let w = e.samples as f64;
            n += e.samples;
            for (sum, rms) in sums.iter_mut().zip([
                e.compensated_altitude_rms_m,
                e.compensated_climb_rms_m_s,
                e.delayed_altitude_rms_m,
                e.delayed_climb_rms_m_s,
            ]) {
                *sum += w * rms * rms;
            }
        }
        let rms = |s: f64| (s / n as f64).sqrt();
        (n > 0).then(|| ShownError {
            samples: n,
            compensated_altitude_rms_m: rms(sums[0]),
            compensated_climb_rms_m_s: rms(sums[1]),
            delayed_altitude_rms_m: rms(sums[2]),
            delayed_climb_rms_m_s: rms(sums[3]),
        })
    }
}
