//! Offline replay of a captured log (`ucavlink replay LOG`): the log's own vehicle telemetry is
//! the truth; its frames pass through the emulated downlink (release = entry + delay, FIFO,
//! docs/design.md "The link"), the ground side keeps the newest sample, and every predictor answers "the state
//! now" on a fixed query grid, with the pilot commands found in the log. Also writes the
//! compensated downlink as a ground station would have received it (`compensated.tlog`).

use std::path::{Path, PathBuf};

use serde::Serialize;

use std::net::{IpAddr, Ipv4Addr, SocketAddr};

use ucavlink_dialect::MessageData as _;

use crate::estimate::{self, EstimatorConfig, PredictorKind, VerticalState};
use crate::gateway::compensate::command_of;
use crate::gateway::samples::AltitudeSource;
use crate::gateway::stats::DirectionReport;
use crate::gateway::{CoreOptions, GatewayCore, Peer, UdpEndpoint, VehicleSetup};
use crate::link::LinkProfile;
use crate::offline::ground::{self, GroundScorer, Instant};
use crate::offline::output::{self, OutputError};
use crate::offline::plot::{self, PALETTE, Panel, Series as PlotSeries};
use crate::offline::result::ExperimentResult;
use crate::proto::setpoint::{SetpointTracker, VerticalSetpoint};
use crate::proto::{self, FrameView, ucav};
use crate::replay::sources::{self, ChosenSources, Field, Series, SourceError, SourceReport};
use crate::replay::tlog::{TlogError, TlogReader, TlogStats, TlogWriter};

/// Ground stations' usual system id (MAVProxy, QGroundControl, Mission Planner).
pub const GCS_SYSID: u8 = 255;
const MAV_TYPE_GCS: u8 = ucav::MavType::MAV_TYPE_GCS as u8;

#[derive(Debug, thiserror::Error)]
/// What can go wrong replaying a log.
pub enum ReplayError {
    #[error(transparent)]
    /// The log could not be read.
    Tlog(#[from] TlogError),
    #[error("{path}: {source} (read {records} records, {bytes} bytes)")]
    /// No usable altitude or climb source in the log.
    Sources {
        /// The log.
        path: String,
        /// Records read.
        records: u64,
        /// Bytes read.
        bytes: u64,
        /// Why no source was usable.
        source: SourceError,
    },
    #[error(transparent)]
    /// The link profile is invalid.
    Link(#[from] crate::link::LinkError),
    #[error(transparent)]
    /// A predictor could not be built.
    Estimate(#[from] crate::estimate::EstimateError),
    #[error("{0}")]
    /// An invalid option or an unscorable log.
    Invalid(String),
}

/// One record of the log, with its time from the log's first record.
#[derive(Debug, Clone)]
pub struct LogRecord {
    /// The tlog timestamp, µs since the Unix epoch.
    pub timestamp_us: u64,
    /// Seconds since the log's first record.
    pub t_s: f64,
    /// The MAVLink frame.
    pub frame: Vec<u8>,
    /// The sender's system id.
    pub sysid: u8,
    /// The message id.
    pub msgid: u32,
}

/// When the vehicle measured what a record carries, on the log's clock: the truth a replay
/// scores is the vehicle's state at an instant, and a real radio delivers it late by an amount
/// that varies (0.3 to 0.7 s typical on the shared ArduCopter log's 2.7 Hz telemetry), so
/// the arrival time is not it. A message with a timestamp of its own (GLOBAL_POSITION_INT,
/// LOCAL_POSITION_NED: time_boot_ms; ALTITUDE, UCAV_STATE: time_usec) is placed at its vehicle
/// time plus the smallest lateness of that message over its clock segment (the fastest
/// delivery is taken as immediate; a vehicle clock that jumps starts a new segment); a message
/// without one (VFR_HUD, AHRS2) travels in the same bursts as the newest timestamped message
/// before it and takes its lateness.
struct MeasurementClock {
    /// Per record: the vehicle time its message carries, s, or NaN.
    vehicle_s: Vec<f64>,
    /// Per record: the smallest arrival − vehicle time of its message type over its segment.
    min_lateness_s: Vec<f64>,
    /// The lateness of the newest timestamped record seen (arrival time, lateness).
    last_lateness: Option<(f64, f64)>,
}

impl MeasurementClock {
    /// A clock segment ends where arrival − vehicle time moves by more than this, s.
    const SEGMENT_JUMP_S: f64 = 5.0;
    /// An untimestamped message further than this after the newest timestamped one keeps
    /// its arrival time, s.
    const BURST_S: f64 = 0.5;

    fn new(records: &[LogRecord], vehicle_sysid: u8) -> Self {
        let vehicle_s: Vec<f64> = records
            .iter()
            .map(|r| {
                if r.sysid != vehicle_sysid {
                    return f64::NAN;
                }
                FrameView::new(&r.frame)
                    .ok()
                    .and_then(|v| proto::decode(&v))
                    .and_then(|m| match m {
                        ucav::MavMessage::GLOBAL_POSITION_INT(d) => {
                            Some(f64::from(d.time_boot_ms) * 1e-3)
                        }
                        ucav::MavMessage::LOCAL_POSITION_NED(d) => {
                            Some(f64::from(d.time_boot_ms) * 1e-3)
                        }
                        ucav::MavMessage::ALTITUDE(d) => Some(d.time_usec as f64 * 1e-6),
                        ucav::MavMessage::UCAV_STATE(d) => Some(d.time_usec as f64 * 1e-6),
                        _ => None,
                    })
                    .unwrap_or(f64::NAN)
            })
            .collect();
        // Per message type, segments of similar lateness; the minimum of each.
        let mut min_lateness_s = vec![f64::NAN; records.len()];
        let mut by_type: std::collections::BTreeMap<u32, Vec<usize>> = Default::default();
        for (i, r) in records.iter().enumerate() {
            if vehicle_s[i].is_finite() {
                by_type.entry(r.msgid).or_default().push(i);
            }
        }
        for indices in by_type.values() {
            let mut segment: Vec<usize> = Vec::new();
            let mut close = |segment: &mut Vec<usize>| {
                if Self::is_a_clock(records, &vehicle_s, segment) {
                    let min = segment
                        .iter()
                        .map(|&i| records[i].t_s - vehicle_s[i])
                        .fold(f64::INFINITY, f64::min);
                    for &i in segment.iter() {
                        min_lateness_s[i] = min;
                    }
                }
                segment.clear();
            };
            for &i in indices {
                let lateness = records[i].t_s - vehicle_s[i];
                if let Some(&first) = segment.first()
                    && (lateness - (records[first].t_s - vehicle_s[first])).abs()
                        > Self::SEGMENT_JUMP_S
                {
                    close(&mut segment);
                }
                segment.push(i);
            }
            close(&mut segment);
        }
        Self {
            vehicle_s,
            min_lateness_s,
            last_lateness: None,
        }
    }

    /// Does the vehicle time of these records (one message type, in arrival order) run like a
    /// clock: rising from record to record and over at least half the span of the arrivals?
    /// (A sender that leaves the field 0, or stamps at random, gives the arrival times.)
    fn is_a_clock(records: &[LogRecord], vehicle_s: &[f64], segment: &[usize]) -> bool {
        let (Some(&first), Some(&last)) = (segment.first(), segment.last()) else {
            return false;
        };
        let rising = segment
            .windows(2)
            .filter(|w| vehicle_s[w[1]] > vehicle_s[w[0]])
            .count();
        let arrival_span_s = records[last].t_s - records[first].t_s;
        segment.len() >= 2
            && rising * 10 >= (segment.len() - 1) * 9
            && vehicle_s[last] - vehicle_s[first] >= 0.5 * arrival_span_s
    }

    /// The measurement time of record `index`, which arrived at `arrival_s` (called in
    /// record order).
    fn time_s(&mut self, index: usize, arrival_s: f64) -> f64 {
        let (vehicle_s, min) = (self.vehicle_s[index], self.min_lateness_s[index]);
        if vehicle_s.is_finite() && min.is_finite() {
            let measured = vehicle_s + min;
            self.last_lateness = Some((arrival_s, arrival_s - measured));
            return measured;
        }
        match self.last_lateness {
            Some((at_s, lateness)) if arrival_s - at_s <= Self::BURST_S => arrival_s - lateness,
            _ => arrival_s,
        }
    }
}

/// A whole log in memory, with what the replay needs already pulled out of it.
#[derive(Debug)]
pub struct LoadedLog {
    /// The path as given.
    pub path: String,
    /// The file name (the summary's `scenario`).
    pub name: String,
    /// The log's records, in file order.
    pub records: Vec<LogRecord>,
    /// What reading the file found (records, bad bytes, bad CRCs).
    pub stats: TlogStats,
    /// The replay clock's zero, µs since the Unix epoch: the first record's timestamp, or the
    /// clock start given to [`load_log_from`].
    pub first_timestamp_us: u64,
    /// The system whose telemetry is the truth (most altitude/climb frames).
    pub vehicle_sysid: u8,
    /// `"<autopilot> <type> (sysid N)"` from its HEARTBEAT.
    pub vehicle: String,
    /// Systems taken for ground stations (HEARTBEAT type GCS, or sysid 255): their frames are
    /// uplink and are not sent down the emulated link.
    pub gcs_sysids: Vec<u8>,
    /// Candidate fields of the vehicle, one series per field present.
    pub series: Vec<Series>,
    /// Setpoints sent to the vehicle (log time, vertical channel), in every form the core
    /// reads (docs/design.md, "MAVLink"): acceleration, climb and altitude targets, attitude
    /// targets, sticks, RC overrides, altitude commands, and a mission's altitude while the
    /// vehicle flies it in AUTO (once per change).
    pub setpoints: Vec<(f64, VerticalSetpoint)>,
    /// Where the setpoints came from: `"MESSAGE (form)"`, each once.
    pub setpoint_sources: Vec<String>,
}

impl LoadedLog {
    /// From the first record to the last, s.
    pub fn duration_s(&self) -> f64 {
        self.records.last().map_or(0.0, |r| r.t_s)
    }

    /// Does this record go down the emulated downlink (anything not from a ground station)?
    pub fn is_downlink(&self, record: &LogRecord) -> bool {
        !self.gcs_sysids.contains(&record.sysid)
    }
}

/// Reads a tlog into memory. An empty file, one with no MAVLink record, or one without vehicle
/// altitude telemetry is an error that says what was read.
pub fn load_log(path: &Path) -> Result<LoadedLog, ReplayError> {
    load_log_from(path, None)
}

/// [`load_log`], with the replay's clock (the emulated link's, the scoring window's) started at
/// `clock_start_unix_us` instead of the first record: a live gateway's start, so its flight
/// replays on the same delay sequence (docs/results.md, "External vehicles"). It may not be
/// after the first record.
pub fn load_log_from(
    path: &Path,
    clock_start_unix_us: Option<u64>,
) -> Result<LoadedLog, ReplayError> {
    let mut reader = TlogReader::open(path)?;
    let shown = path.display().to_string();
    let mut records = Vec::new();
    let mut first_us = clock_start_unix_us;
    while let Some(r) = reader.next_record()? {
        let first = *first_us.get_or_insert(r.timestamp_us);
        records.push(LogRecord {
            timestamp_us: r.timestamp_us,
            // A clock that jumps backwards gives negative times; they are kept in file order.
            t_s: (r.timestamp_us as f64 - first as f64) * 1e-6,
            frame: r.frame.bytes().to_vec(),
            sysid: r.frame.sysid(),
            msgid: r.frame.msgid(),
        });
    }
    let stats = reader.stats();
    if stats.bytes_read == 0 {
        return Err(TlogError::Empty { path: shown }.into());
    }
    if records.is_empty() {
        return Err(TlogError::NotATlog {
            path: shown,
            bytes: stats.bytes_read,
            bad_bytes: stats.bad_bytes + stats.bad_crc_bytes,
            truncated_bytes: stats.truncated_bytes,
        }
        .into());
    }
    if let Some(start) = clock_start_unix_us
        && start > records[0].timestamp_us
    {
        return Err(ReplayError::Invalid(format!(
            "{shown}: the clock start {} s is after the log's first record at {} s",
            start as f64 * 1e-6,
            records[0].timestamp_us as f64 * 1e-6
        )));
    }
    // Time must not run backwards inside the replay: a jump back is clamped to the last time.
    let mut last_t = f64::NEG_INFINITY;
    for r in &mut records {
        r.t_s = r.t_s.max(last_t);
        last_t = r.t_s;
    }

    let mut gcs_sysids = vec![GCS_SYSID];
    let mut heartbeats: Vec<(u8, String)> = Vec::new();
    let mut field_counts: std::collections::BTreeMap<u8, usize> = Default::default();
    for r in &records {
        if r.msgid == ucav::HEARTBEAT_DATA::ID
            && let Ok(view) = FrameView::new(&r.frame)
            && let Some(ucav::MavMessage::HEARTBEAT(hb)) = proto::decode(&view)
        {
            if hb.mavtype as u8 == MAV_TYPE_GCS {
                if !gcs_sysids.contains(&r.sysid) {
                    gcs_sysids.push(r.sysid);
                }
            } else if !heartbeats.iter().any(|(s, _)| *s == r.sysid) {
                let name = format!("{:?} {:?}", hb.autopilot, hb.mavtype);
                heartbeats.push((r.sysid, name));
            }
        }
        if sources::carries_fields(r.msgid) {
            *field_counts.entry(r.sysid).or_default() += 1;
        }
    }
    let vehicle_sysid = field_counts
        .iter()
        .filter(|(s, _)| !gcs_sysids.contains(s))
        .max_by_key(|(_, n)| **n)
        .map(|(s, _)| *s)
        .ok_or_else(|| ReplayError::Sources {
            path: shown.clone(),
            records: stats.records,
            bytes: stats.bytes_read,
            source: SourceError::NoAltitude("no vehicle sent any of these messages".to_string()),
        })?;
    let vehicle = match heartbeats.iter().find(|(s, _)| *s == vehicle_sysid) {
        Some((_, name)) => format!("{name} (sysid {vehicle_sysid})"),
        None => format!("sysid {vehicle_sysid}"),
    };

    let mut measured_at = MeasurementClock::new(&records, vehicle_sysid);
    let mut points: Vec<(Field, f64, f64, usize)> = Vec::new();
    let mut setpoints = SetpointLog::new(vehicle_sysid);
    for (i, r) in records.iter().enumerate() {
        let Ok(view) = FrameView::new(&r.frame) else {
            continue;
        };
        setpoints.feed(r, &view);
        if r.sysid != vehicle_sysid || !sources::carries_fields(r.msgid) {
            continue;
        }
        let measured_s = measured_at.time_s(i, r.t_s);
        for (field, value) in sources::extract(&view) {
            points.push((field, measured_s, value, i));
        }
    }
    // In measurement order (the radio's lateness varies, so arrival order is not it).
    points.sort_by(|a, b| a.1.total_cmp(&b.1));
    let mut series: Vec<Series> = Field::ALL.iter().map(|&f| Series::new(f)).collect();
    for (field, t_s, value, record) in points {
        if let Some(s) = series.iter_mut().find(|s| s.field == field) {
            s.push(t_s, value, record);
        }
    }
    series.retain(|s| !s.is_empty());
    let name = path
        .file_name()
        .map_or_else(|| shown.clone(), |n| n.to_string_lossy().into_owned());
    Ok(LoadedLog {
        path: shown,
        name,
        first_timestamp_us: first_us.unwrap_or(records[0].timestamp_us),
        records,
        stats,
        vehicle_sysid,
        vehicle,
        gcs_sysids,
        series,
        setpoints: setpoints.setpoints,
        setpoint_sources: setpoints.sources,
    })
}

/// The setpoints of a log, read as the core reads them: a [`SetpointTracker`] fed the
/// vehicle's frames (its HEARTBEAT's type and mode, the mission it holds) and everyone else's.
struct SetpointLog {
    tracker: SetpointTracker,
    setpoints: Vec<(f64, VerticalSetpoint)>,
    sources: Vec<String>,
    mission: Option<VerticalSetpoint>,
}

impl SetpointLog {
    fn new(vehicle_sysid: u8) -> Self {
        Self {
            tracker: SetpointTracker::new(vehicle_sysid),
            setpoints: Vec::new(),
            sources: Vec::new(),
            mission: None,
        }
    }

    fn feed(&mut self, r: &LogRecord, view: &FrameView<'_>) {
        let Some(msg) = proto::decode(view) else {
            return;
        };
        let vehicle = self.tracker.vehicle().sysid;
        let sent = if r.sysid == vehicle {
            self.tracker.on_downlink(r.sysid, &msg);
            None
        } else {
            // (addressed to the vehicle or broadcast, finite: setpoint_of checks)
            self.tracker
                .on_uplink(&msg)
                .map(|s| (crate::replay::tlog::message_name(r.msgid), s.vertical))
        };
        let mission = self.tracker.mission_setpoint().map(|s| s.vertical);
        let flown = if mission != self.mission {
            self.mission = mission;
            mission.map(|m| ("mission item in AUTO".to_string(), m))
        } else {
            None
        };
        for (source, vertical) in sent.into_iter().chain(flown) {
            let named = format!("{source} ({})", vertical.form());
            if !self.sources.contains(&named) {
                self.sources.push(named);
            }
            self.setpoints.push((r.t_s, vertical));
        }
    }
}

/// How to replay.
#[derive(Debug, Clone)]
pub struct ReplaySpec {
    /// The emulated link the log is sent through.
    pub link: LinkProfile,
    /// The predictors' parameters.
    pub estimator: EstimatorConfig,
    /// The predictors scored (all causal).
    pub predictors: Vec<PredictorKind>,
    /// Added to every seed of the link profile.
    pub seed: u64,
    /// The ground station asks for the state this often, s.
    pub query_step_s: f64,
    /// Keep one trace row every this many queries.
    pub trace_every: usize,
    /// Scoring starts this long after the first sample reached the ground, s.
    pub window_s: f64,
    /// Only the instants in this span of the replay's clock are scored, s (a live ground
    /// station's window, to score what it scored); `None`: from `window_s` on to the end.
    pub score_window_s: Option<(f64, f64)>,
    /// Where to write the compensated downlink (None: not written).
    pub compensated_tlog: Option<PathBuf>,
}

impl ReplaySpec {
    /// A replay through `link` scoring `predictors`, with the defaults for the rest.
    pub fn new(link: LinkProfile, predictors: Vec<PredictorKind>) -> Self {
        Self {
            link,
            estimator: EstimatorConfig::default(),
            predictors,
            seed: 0,
            query_step_s: 0.02,
            trace_every: 5,
            window_s: 3.0,
            score_window_s: None,
            compensated_tlog: None,
        }
    }
}

/// The outcome of one replay.
#[derive(Debug)]
pub struct ReplayResult {
    /// Errors, trace and names in the `sim` layout (written by `offline::output`).
    pub experiment: ExperimentResult,
    /// Which fields were believed, and what disagreed.
    pub sources: SourceReport,
    /// `"none in the log: …"` or how many setpoints came from which messages and forms.
    pub commands: String,
    /// Pilot commands in the log.
    pub command_count: usize,
    /// The engine's downlink statistics.
    pub downlink: DirectionReport,
    /// Records written to compensated.tlog.
    pub compensated_records: u64,
    /// The predictor the compensated tlog was rewritten with.
    pub compensated_with: PredictorKind,
    /// Query instants scored (truth known and the window started).
    pub scored_queries: usize,
    /// What reading the log found.
    pub tlog_stats: TlogStats,
    /// Records in the log.
    pub records: usize,
    /// The vehicle's system id.
    pub vehicle_sysid: u8,
    /// With the guard: the default predictor's share of queries per state (H, V_y, a_y) that
    /// showed the raw delayed value.
    pub guard_held_fraction: Option<[f64; 3]>,
}

/// The log's vehicle and its ground station as the engine sees them (routing keys only).
const LOG_VEHICLE: SocketAddr = SocketAddr::new(IpAddr::V4(Ipv4Addr::LOCALHOST), 5760);
const LOG_GROUND: SocketAddr = SocketAddr::new(IpAddr::V4(Ipv4Addr::LOCALHOST), 14550);

/// Replays `log` offline through the engine (docs/design.md, "The engine"): the log's vehicle
/// frames enter the core as an external vehicle's, its ground stations' frames as a ground
/// station's (their commands go up the uplink), on a virtual clock at the log's own times; what
/// the core transmits to the ground (the rewritten telemetry and one UCAV_PREDICTION per
/// predictor) is the compensated log and is scored against the log's own telemetry at the
/// instant it is shown. `progress` gets the completed fraction now and then.
pub fn run_replay(
    log: &LoadedLog,
    spec: &ReplaySpec,
    progress: &mut dyn FnMut(f64),
) -> Result<ReplayResult, ReplayError> {
    if !(spec.query_step_s.is_finite() && spec.query_step_s > 0.0) {
        return Err(ReplayError::Invalid(format!(
            "query step {} s must be positive",
            spec.query_step_s
        )));
    }
    if let Some((from, until)) = spec.score_window_s
        && !(from.is_finite() && until.is_finite() && from < until)
    {
        return Err(ReplayError::Invalid(format!(
            "scoring window {from} s to {until} s: not a span"
        )));
    }
    let chosen: ChosenSources =
        sources::choose(log.series.clone()).map_err(|source| ReplayError::Sources {
            path: log.path.clone(),
            records: log.stats.records,
            bytes: log.stats.bytes_read,
            source,
        })?;
    let max_gap_s = chosen.report.max_gap_s;
    let truth_at = |t: f64| -> Option<VerticalState> {
        Some(VerticalState {
            altitude_m: chosen.altitude.at(t, max_gap_s)?,
            climb_m_s: chosen.climb.at(t, max_gap_s)?,
            accel_m_s2: chosen.accel.at(t, max_gap_s)?,
        })
    };
    let predictors: Vec<PredictorKind> = spec.predictors.clone();
    if let Some(k) = predictors.iter().find(|k| !k.is_causal()) {
        return Err(ReplayError::Invalid(format!(
            "predictor '{}' is not causal: the engine never gives a predictor the true state",
            k.name()
        )));
    }
    let default_kind = PredictorKind::default_causal();
    let mut options = CoreOptions::new(
        vec![UdpEndpoint::Out(LOG_GROUND)],
        VehicleSetup::External {
            fixed: Some(LOG_VEHICLE),
        },
        spec.link.clone(),
    );
    options.seed = spec.seed;
    options.predictor = default_kind;
    options.compare = predictors
        .iter()
        .copied()
        .filter(|&k| k != default_kind)
        .collect();
    options.estimator = spec.estimator.clone();
    options.prediction_rate_hz = 1.0 / spec.query_step_s;
    options.link_status_rate_hz = 0.0;
    options.stats_log_interval_s = 0.0;
    options.log_ground_stations = false;
    let mut core = GatewayCore::new(options).map_err(|e| ReplayError::Invalid(e.to_string()))?;

    let mut writer = match &spec.compensated_tlog {
        Some(path) => Some(TlogWriter::create(path)?),
        None => None,
    };
    let mut ground = ReplayGround {
        scorer: GroundScorer::new(
            &predictors,
            spec.score_window_s.map_or(f64::INFINITY, |(from, _)| from),
            spec.trace_every,
        ),
        window_s: spec.window_s,
        window_end_s: spec
            .score_window_s
            .map_or(f64::INFINITY, |(_, until)| until),
        engine_series: log
            .series
            .iter()
            .filter(|s| matches!(s.field, Field::GlobalAlt | Field::VfrAlt | Field::LocalZ))
            .cloned()
            .collect(),
        scored_altitude: chosen.altitude.clone(),
        max_gap_s,
        last_command: None,
    };
    let end_s = log.duration_s() + spec.link.max_round_trip_s() + spec.query_step_s;
    let progress_every = (log.records.len() / 200).max(1);
    let drain = |core: &mut GatewayCore,
                 ground: &mut ReplayGround,
                 writer: &mut Option<TlogWriter<std::fs::File>>,
                 until_s: f64|
     -> Result<(), ReplayError> {
        while let Some(t) = core.next_deadline_s().filter(|t| *t <= until_s) {
            core.handle_timeout(t);
            ground.drain(core, t, &truth_at, log.first_timestamp_us, writer.as_mut())?;
        }
        Ok(())
    };
    for (index, r) in log.records.iter().enumerate() {
        drain(&mut core, &mut ground, &mut writer, r.t_s)?;
        let from = if log.is_downlink(r) {
            Peer::Vehicle(LOG_VEHICLE)
        } else {
            if let Some(u) = FrameView::new(&r.frame)
                .ok()
                .and_then(|v| proto::decode(&v))
                .and_then(|m| command_of(&m, log.vehicle_sysid, manual_accel_max_m_s2()))
            {
                ground.last_command = Some(u);
            }
            Peer::Gcs {
                endpoint: 0,
                addr: LOG_GROUND,
            }
        };
        core.handle_datagram(r.t_s, from, &r.frame);
        ground.drain(
            &mut core,
            r.t_s,
            &truth_at,
            log.first_timestamp_us,
            writer.as_mut(),
        )?;
        if index % progress_every == 0 {
            progress(r.t_s / end_s.max(1e-9));
        }
    }
    drain(&mut core, &mut ground, &mut writer, end_s)?;
    progress(1.0);
    let compensated_records = match writer {
        Some(w) => {
            let records = w.records();
            w.finish()?;
            records
        }
        None => 0,
    };
    if ground.scorer.scored_instants == 0 {
        return Err(ReplayError::Invalid(format!(
            "{}: nothing to score: the chosen sources ({}, {}) never give a truth {} s after \
             the first sample reached the ground",
            log.path, chosen.report.altitude, chosen.report.climb, spec.window_s
        )));
    }
    let mut warnings = estimate::load_warnings(
        &spec.estimator,
        truth_at(ground.scorer.window_start_s).unwrap_or_default(),
    );
    let commands = if log.setpoints.is_empty() {
        "none in the log: predicted from the vehicle's own motion".to_string()
    } else {
        format!(
            "{} setpoints from {}",
            log.setpoints.len(),
            log.setpoint_sources.join(", ")
        )
    };
    if log.setpoints.is_empty() {
        warnings.push(
            "no setpoint in the log (no position, climb, acceleration or attitude target, \
             stick, RC override, altitude command or AUTO mission for the vehicle): the \
             predictors ran from the vehicle's own motion"
                .to_string(),
        );
    }
    let report = core.report();
    let (window_start_s, scored_queries) =
        (ground.scorer.window_start_s, ground.scorer.scored_instants);
    let (delayed_errors, errors, trace) = ground.scorer.finish();
    let experiment = ExperimentResult {
        airframe: log.vehicle.clone(),
        scenario: log.name.clone(),
        link: spec.link.name.clone(),
        duration_s: log.duration_s(),
        dt_s: spec.query_step_s,
        window_start_s,
        predictors,
        delayed_errors,
        errors,
        trace,
        warnings,
        integration_steps: (end_s / spec.query_step_s).ceil() as usize,
    };
    Ok(ReplayResult {
        experiment,
        sources: chosen.report,
        commands,
        command_count: log.setpoints.len(),
        downlink: report.downlink,
        compensated_records,
        compensated_with: default_kind,
        scored_queries,
        tlog_stats: log.stats,
        records: log.records.len(),
        vehicle_sysid: log.vehicle_sysid,
        guard_held_fraction: None,
    })
}

/// MANUAL_CONTROL x = ±1000 is ± the built-in vehicle's a_max (docs/design.md, "MAVLink").
fn manual_accel_max_m_s2() -> f64 {
    crate::autopilot::AutopilotConfig::default().manual_accel_max_m_s2
}

/// The ground side of a replay: decodes what the engine transmits, writes it to the
/// compensated tlog and scores it against the log's own telemetry.
struct ReplayGround {
    scorer: GroundScorer,
    /// The scoring window opens this long after the first prediction, s (unless it was
    /// given), and closes at `window_end_s`.
    window_s: f64,
    window_end_s: f64,
    /// The log's series of the fields the engine may read its altitude from, and the one
    /// scored.
    engine_series: Vec<Series>,
    scored_altitude: Series,
    /// The sources' longest gap interpolated over, s.
    max_gap_s: f64,
    last_command: Option<f64>,
}

/// Offsets between two altitude fields that differ by less than this are one frame, m (their
/// own rounding and filtering differ).
const FRAME_OFFSET_TOLERANCE_M: f64 = 1.0;

/// Which of the log's fields the engine's samples come from, when the ground side looks.
#[derive(Debug, Clone, Copy)]
struct EngineFrame {
    source: Option<AltitudeSource>,
    local_origin_m: Option<f64>,
}

impl ReplayGround {
    /// The engine's newest altitude at log time `t_s`: (the time it was measured, its value)
    /// from its source field in the log, in its frame.
    fn engine_altitude_m(&self, engine: EngineFrame, t_s: f64) -> Option<(f64, f64)> {
        let series = |field: Field| self.engine_series.iter().find(|s| s.field == field);
        let at = |field: Field| series(field)?.latest_sample_at(t_s);
        match engine.source? {
            AltitudeSource::GlobalPositionInt => at(Field::GlobalAlt),
            AltitudeSource::VfrHud => at(Field::VfrAlt),
            // The log's LocalZ is −z (positive up); the engine adds the origin's MSL altitude.
            AltitudeSource::LocalPositionNed => {
                let (t, z) = at(Field::LocalZ)?;
                Some((t, engine.local_origin_m? + z))
            }
        }
    }

    /// The scored field minus the engine's, at log time `t_s`: both at the instant the engine's
    /// newest sample was measured (the scored field interpolated there when it is another
    /// message at another rate: its newest sample instead would add the climb times the
    /// difference of their ages, ±0.3 m on a 3 m/s climb at 10 Hz against 50 Hz).
    fn frame_offset_m(&self, engine: EngineFrame, t_s: f64) -> Option<f64> {
        let (measured_s, engine_m) = self.engine_altitude_m(engine, t_s)?;
        let scored_m = self
            .scored_altitude
            .at(measured_s, self.max_gap_s)
            .or_else(|| self.scored_altitude.latest_at(measured_s))?;
        Some(scored_m - engine_m)
    }

    fn drain(
        &mut self,
        core: &mut GatewayCore,
        now_s: f64,
        truth_at: &dyn Fn(f64) -> Option<VerticalState>,
        first_timestamp_us: u64,
        mut writer: Option<&mut TlogWriter<std::fs::File>>,
    ) -> Result<(), ReplayError> {
        let engine = EngineFrame {
            source: core.samples().chosen_source(),
            local_origin_m: core.samples().local_origin_m(),
        };
        while let Some(tx) = core.poll_transmit() {
            if !matches!(tx.dest, Peer::Gcs { .. }) {
                continue;
            }
            if let Some(w) = writer.as_deref_mut() {
                let ts = first_timestamp_us as f64 + now_s * 1e6;
                w.write(ts.round().max(0.0) as u64, &tx.bytes)?;
            }
            if now_s > self.window_end_s {
                continue;
            }
            for p in ground::predictions(&tx.bytes) {
                if self.scorer.is_new_instant(now_s) {
                    self.start_row(now_s, &p, truth_at, engine);
                }
                self.scorer.add(now_s, &p);
            }
        }
        Ok(())
    }

    /// A new prediction instant. The engine predicts altitude in the frame of the field it
    /// reads (GLOBAL_POSITION_INT.alt, MSL), the log is scored on the field its sources analysis
    /// chose (often relative_alt, whose frame holds where alt steps at a GPS fix): the two
    /// differ by an offset that is constant between such steps, and the engine's altitudes
    /// are moved by it (measured from the log at the shown sample's time; climb and a_y are
    /// the same quantity in both, and compared as they are).
    fn start_row(
        &mut self,
        now_s: f64,
        p: &ucav::UCAV_PREDICTION_DATA,
        truth_at: &dyn Fn(f64) -> Option<VerticalState>,
        engine: EngineFrame,
    ) {
        if self.scorer.window_start_s.is_infinite() {
            self.scorer.window_start_s = now_s + self.window_s;
        }
        let sample_s = now_s - f64::from(p.sample_age_s);
        let offset_at = |t: f64| self.frame_offset_m(engine, t);
        // Across a step of either field's reference the offset is ambiguous (which side the
        // shown sample is on): such instants are not scored.
        let shift = match (offset_at(sample_s), offset_at(now_s)) {
            (Some(then), Some(now)) if (then - now).abs() <= FRAME_OFFSET_TOLERANCE_M => {
                Some(VerticalState {
                    altitude_m: now,
                    ..VerticalState::default()
                })
            }
            _ => None,
        };
        let engine_delayed = ground::delayed_of(p);
        self.scorer.start(
            now_s,
            Instant {
                t_s: now_s,
                command_m_s2: self.last_command.unwrap_or(0.0),
                sample_age_s: f64::from(p.sample_age_s),
                truth: truth_at(now_s),
                delayed: shift.map(|shift| VerticalState {
                    altitude_m: engine_delayed.altitude_m + shift.altitude_m,
                    ..engine_delayed
                }),
                shift,
            },
        );
    }
}

/// summary.json: the `sim` schema plus the replay's own report.
#[derive(Debug, Serialize)]
pub struct ReplayReport<'a> {
    /// Which fields were believed, and what disagreed.
    pub sources: &'a SourceReport,
    /// The pilot commands, in words.
    pub commands: &'a str,
    /// Pilot commands in the log.
    pub command_count: usize,
    /// The vehicle's system id.
    pub vehicle_sysid: u8,
    /// Records in the log.
    pub records: usize,
    /// What reading the log found.
    pub tlog: TlogStats,
    /// The engine's downlink statistics.
    pub downlink: &'a DirectionReport,
    /// Prediction instants scored.
    pub scored_queries: usize,
    /// Records written to compensated.tlog.
    pub compensated_tlog_records: u64,
    /// The predictor the compensated tlog was rewritten with.
    pub compensated_with: &'static str,
    /// Relative RMS improvement of the default predictor over `none`, percent per state.
    pub default_improvement_pct: std::collections::BTreeMap<&'static str, f64>,
    /// The default predictor ran behind the per-state hindcast guard: the share of queries per
    /// state that showed the raw delayed value instead (absent without the guard).
    pub guard_held_fraction: Option<std::collections::BTreeMap<&'static str, f64>>,
}

impl ReplayResult {
    /// Improvement of `kind` over the raw delayed stream per state, percent (positive: better).
    pub fn improvement_pct(
        &self,
        kind: PredictorKind,
    ) -> std::collections::BTreeMap<&'static str, f64> {
        let Some(e) = self.experiment.errors_of(kind) else {
            return Default::default();
        };
        let base = self.experiment.delayed_errors.as_array();
        ["H", "Vy", "ay"]
            .into_iter()
            .zip(base.iter().zip(e.as_array()))
            .map(|(name, (b, o))| (name, 100.0 * (1.0 - o.rms / b.rms)))
            .collect()
    }

    /// The summary.json `replay` block.
    pub fn report(&self) -> ReplayReport<'_> {
        ReplayReport {
            sources: &self.sources,
            commands: &self.commands,
            command_count: self.command_count,
            vehicle_sysid: self.vehicle_sysid,
            records: self.records,
            tlog: self.tlog_stats,
            downlink: &self.downlink,
            scored_queries: self.scored_queries,
            compensated_tlog_records: self.compensated_records,
            compensated_with: self.compensated_with.name(),
            default_improvement_pct: self.improvement_pct(PredictorKind::default_causal()),
            guard_held_fraction: self
                .guard_held_fraction
                .map(|f| ["H", "Vy", "ay"].into_iter().zip(f).collect()),
        }
    }
}

/// The replay's PNGs: `offline::output`'s delay/states/errors plots, plus `replay.png`
/// (truth vs delayed vs predicted altitude and climb over the whole log, and 60 s around the
/// fastest climb, where the delay shows).
pub fn write_replay_plots(dir: &Path, result: &ReplayResult) -> Result<Vec<PathBuf>, OutputError> {
    let e = &result.experiment;
    let mut written = output::write_plots(dir, e, &[])?;
    let tr = &e.trace;
    let busiest = tr
        .t_s
        .iter()
        .zip(&tr.truth)
        .filter(|(_, x)| x.climb_m_s.is_finite())
        .max_by(|a, b| a.1.climb_m_s.abs().total_cmp(&b.1.climb_m_s.abs()))
        .map_or(0.0, |(t, _)| *t);
    let zoom = (busiest - 15.0, busiest + 15.0);
    let shown: Vec<(usize, PredictorKind)> = e
        .predictors
        .iter()
        .enumerate()
        .filter(|(_, k)| **k == PredictorKind::default_causal())
        .map(|(i, k)| (i, *k))
        .collect();
    type Pick = fn(&VerticalState) -> f64;
    let picks: [(&str, &str, Pick); 2] = [
        ("Altitude H", "H [m]", |s| s.altitude_m),
        ("Climb rate V_y", "V_y [m/s]", |s| s.climb_m_s),
    ];
    for (range, label, file) in [
        (None, "whole log", "replay.png"),
        (
            Some(zoom),
            "30 s around the fastest climb",
            "replay_zoom.png",
        ),
    ] {
        let pts = |values: &[VerticalState], pick: Pick| {
            let v: Vec<(f64, f64)> = tr
                .t_s
                .iter()
                .zip(values.iter().zip(&tr.truth))
                .filter(|(t, (_, truth))| {
                    range.is_none_or(|(a, b)| **t >= a && **t <= b) && truth.altitude_m.is_finite()
                })
                .map(|(t, (x, _))| (*t, pick(x)))
                .filter(|p| p.1.is_finite())
                .collect();
            plot::decimate(v, 4000)
        };
        let mut panels = Vec::new();
        for (name, unit, pick) in picks {
            let mut series = vec![
                PlotSeries::new("truth (log)", pts(&tr.truth, pick), PALETTE[0]).thick(),
                PlotSeries::new(
                    "delayed (none)",
                    pts(&tr.delayed, pick),
                    output::color_of(PredictorKind::None),
                ),
            ];
            for &(i, kind) in &shown {
                series.push(PlotSeries::new(
                    kind.name(),
                    pts(&tr.predictions[i], pick),
                    output::color_of(kind),
                ));
            }
            panels.push(Panel::new(format!("{name}, {label}"), unit, series));
        }
        let path = dir.join(file);
        plot::stacked_chart(
            &path,
            &format!(
                "{}: truth vs delayed vs predicted, {} link",
                e.scenario, e.link
            ),
            "t [s] from the log's start",
            &panels,
            1400,
        )?;
        written.push(path);
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::proto::Encoder;

    /// A synthetic log: GLOBAL_POSITION_INT at `rate_hz` of a sine climb, with HEARTBEATs.
    fn synthetic_log(rate_hz: f64, duration_s: f64) -> Vec<u8> {
        synthetic_log_with_truth(rate_hz, duration_s, 0)
    }

    /// The sine climb's altitude and climb at `t`, s.
    fn sine(t: f64) -> (f64, f64) {
        (100.0 + 20.0 * (0.2 * t).sin(), 4.0 * (0.2 * t).cos())
    }

    /// [`synthetic_log`], and with `truth_per_sample` > 0 that many UCAV_STATEs (the exact
    /// state, as an instrumented vehicle sends it) per GLOBAL_POSITION_INT, evenly between.
    fn synthetic_log_with_truth(rate_hz: f64, duration_s: f64, truth_per_sample: usize) -> Vec<u8> {
        let mut enc = Encoder::new(1, 1);
        let mut w = TlogWriter::new(Vec::new(), "memory");
        let t0_us = 1_700_000_000_000_000u64;
        let n = (rate_hz * duration_s) as usize;
        for i in 0..n {
            let t = i as f64 / rate_hz;
            for k in 0..truth_per_sample {
                let tk = t + k as f64 / (rate_hz * truth_per_sample as f64);
                let (h, v) = sine(tk);
                let state = ucav::MavMessage::UCAV_STATE(ucav::UCAV_STATE_DATA {
                    time_usec: (tk * 1e6) as u64,
                    altitude_m: h as f32,
                    climb_m_s: v as f32,
                    accel_m_s2: (-0.8 * (0.2 * tk).sin()) as f32,
                    ..Default::default()
                });
                w.write(t0_us + (tk * 1e6) as u64, &enc.encode(&state))
                    .unwrap();
            }
            let (h, v) = sine(t);
            let gpi = ucav::MavMessage::GLOBAL_POSITION_INT(ucav::GLOBAL_POSITION_INT_DATA {
                time_boot_ms: (t * 1000.0) as u32,
                alt: (h * 1000.0) as i32,
                relative_alt: ((h - 100.0) * 1000.0) as i32,
                vz: (-v * 100.0) as i16,
                ..Default::default()
            });
            let ts = t0_us + (t * 1e6) as u64;
            w.write(ts, &enc.encode(&gpi)).unwrap();
            if i % (rate_hz as usize) == 0 {
                let hb = ucav::MavMessage::HEARTBEAT(ucav::HEARTBEAT_DATA {
                    mavtype: ucav::MavType::MAV_TYPE_QUADROTOR,
                    autopilot: ucav::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
                    ..Default::default()
                });
                w.write(ts, &enc.encode(&hb)).unwrap();
            }
        }
        w.finish().unwrap()
    }

    fn temp_file(name: &str, bytes: &[u8]) -> PathBuf {
        let path = std::env::temp_dir().join(format!("ucavlink-{}-{name}", std::process::id()));
        std::fs::write(&path, bytes).unwrap();
        path
    }

    /// A clock start before the first record shifts every record's time by the difference and
    /// moves the link's delay sequence against the flight; at the first record it changes
    /// nothing; after it, it is refused.
    #[test]
    fn the_clock_start_moves_the_link_against_the_log() {
        let path = temp_file("clock.tlog", &synthetic_log(10.0, 30.0));
        let log = load_log(&path).unwrap();
        let first = log.records[0].timestamp_us;
        let same = load_log_from(&path, Some(first)).unwrap();
        let earlier = load_log_from(&path, Some(first - 250_000)).unwrap();
        assert_eq!(earlier.first_timestamp_us, first - 250_000);
        for (a, b) in log.records.iter().zip(&earlier.records) {
            assert!((b.t_s - a.t_s - 0.25).abs() < 1e-9, "{} {}", a.t_s, b.t_s);
        }
        let kinds = vec![PredictorKind::None, PredictorKind::Cv];
        let replay = |log: &LoadedLog| {
            let spec = ReplaySpec::new(LinkProfile::load("paper").unwrap(), kinds.clone());
            let r = run_replay(log, &spec, &mut |_| {}).unwrap();
            (
                r.experiment.delayed_errors,
                *r.experiment.errors_of(PredictorKind::Cv).unwrap(),
            )
        };
        let (held, cv) = replay(&log);
        assert_eq!(replay(&same), (held, cv));
        // The paper link holds each delay 0.5 s: half a hold later, other delays meet the flight.
        let (held_earlier, _) = replay(&earlier);
        assert_ne!(held_earlier.altitude_m.rms, held.altitude_m.rms);
        let late = load_log_from(&path, Some(first + 1));
        assert!(
            matches!(&late, Err(ReplayError::Invalid(m)) if m.contains("after the log's first record")),
            "{:?}",
            late.err()
        );
        let _ = std::fs::remove_file(path);
    }

    /// [`synthetic_log`] with a ground station (sysid 255) sending, each second, a climb
    /// target (SET_POSITION_TARGET_LOCAL_NED with position and acceleration ignored), and a
    /// pitch-stick MANUAL_CONTROL for another vehicle.
    fn log_with_climb_targets() -> Vec<u8> {
        let mut w = TlogWriter::new(Vec::new(), "memory");
        let mut vehicle =
            TlogReader::new(std::io::Cursor::new(synthetic_log(10.0, 30.0)), "memory");
        let mut gcs = Encoder::new(GCS_SYSID, 190);
        let velocity_only = ucav::PositionTargetTypemask::from_bits_truncate(0b1101_1100_0111);
        let mut next_s = 0.0;
        let mut first_us = None;
        while let Some(r) = vehicle.next_record().unwrap() {
            let t_s = (r.timestamp_us - *first_us.get_or_insert(r.timestamp_us)) as f64 * 1e-6;
            w.write(r.timestamp_us, r.frame.bytes()).unwrap();
            if t_s >= next_s {
                next_s += 1.0;
                let climb = ucav::MavMessage::SET_POSITION_TARGET_LOCAL_NED(
                    ucav::SET_POSITION_TARGET_LOCAL_NED_DATA {
                        target_system: 1,
                        coordinate_frame: ucav::MavFrame::MAV_FRAME_LOCAL_NED,
                        type_mask: velocity_only,
                        vz: -2.0,
                        ..Default::default()
                    },
                );
                w.write(r.timestamp_us, &gcs.encode(&climb)).unwrap();
                let elsewhere = ucav::MavMessage::MANUAL_CONTROL(ucav::MANUAL_CONTROL_DATA {
                    target: 7,
                    x: 500,
                    ..Default::default()
                });
                w.write(r.timestamp_us, &gcs.encode(&elsewhere)).unwrap();
            }
        }
        w.finish().unwrap()
    }

    /// A log whose ground station sends climb targets reports them (not "none", no warning
    /// that the predictors ran without a command), and ignores setpoints for another system;
    /// a log without any says so.
    #[test]
    fn every_setpoint_form_in_a_log_is_reported() {
        let path = temp_file("climb-targets.tlog", &log_with_climb_targets());
        let log = load_log(&path).unwrap();
        assert_eq!(log.setpoints.len(), 30, "{:?}", log.setpoint_sources);
        assert!(
            log.setpoints
                .iter()
                .all(|(_, s)| *s == VerticalSetpoint::Climb(2.0))
        );
        assert_eq!(
            log.setpoint_sources,
            vec!["SET_POSITION_TARGET_LOCAL_NED (climb)".to_string()]
        );
        let kinds = vec![PredictorKind::None, PredictorKind::Cv];
        let spec = ReplaySpec::new(LinkProfile::load("paper").unwrap(), kinds);
        let r = run_replay(&log, &spec, &mut |_| {}).unwrap();
        assert_eq!(
            r.commands,
            "30 setpoints from SET_POSITION_TARGET_LOCAL_NED (climb)"
        );
        assert!(
            !r.experiment
                .warnings
                .iter()
                .any(|w| w.contains("no setpoint")),
            "{:?}",
            r.experiment.warnings
        );

        let bare = temp_file("no-targets.tlog", &synthetic_log(10.0, 30.0));
        let r = run_replay(&load_log(&bare).unwrap(), &spec, &mut |_| {}).unwrap();
        assert_eq!(
            r.commands,
            "none in the log: predicted from the vehicle's own motion"
        );
        assert!(
            r.experiment
                .warnings
                .iter()
                .any(|w| w.contains("no setpoint"))
        );
        let _ = std::fs::remove_file(path);
        let _ = std::fs::remove_file(bare);
    }

    /// The truth at 50 Hz (UCAV_STATE), the engine's samples at 10 Hz (GLOBAL_POSITION_INT):
    /// the offset between the two fields' frames is measured at one instant, so it is zero
    /// here, and `ca`'s error is its own (on this sine, under 1 cm over the paper link's
    /// delays up to 0.6 s). Taking each field's newest sample instead adds the climb times the
    /// difference of their ages, up to 4 m/s × 0.08 s.
    #[test]
    fn the_frame_offset_is_measured_at_one_instant() {
        let path = temp_file("truth.tlog", &synthetic_log_with_truth(10.0, 40.0, 5));
        let log = load_log(&path).unwrap();
        let kinds = vec![PredictorKind::None, PredictorKind::Ca];
        let spec = ReplaySpec::new(LinkProfile::load("paper").unwrap(), kinds);
        let r = run_replay(&log, &spec, &mut |_| {}).unwrap();
        assert_eq!(r.sources.altitude, "UCAV_STATE.altitude_m");
        let ca = r.experiment.errors_of(PredictorKind::Ca).unwrap();
        assert!(ca.altitude_m.rms < 0.01, "{ca:?}");
        assert!(r.experiment.delayed_errors.altitude_m.rms > 0.5);
        let _ = std::fs::remove_file(path);
    }

    #[test]
    fn zero_delay_replay_shows_the_truth_and_a_delay_costs_error() {
        let path = temp_file("sine.tlog", &synthetic_log(10.0, 60.0));
        let log = load_log(&path).unwrap();
        assert!(log.vehicle.contains("QUADROTOR"), "{}", log.vehicle);
        let kinds = vec![PredictorKind::None, PredictorKind::Cv];
        let zero = LinkProfile::load("zero").unwrap();
        let r = run_replay(&log, &ReplaySpec::new(zero, kinds.clone()), &mut |_| {}).unwrap();
        assert_eq!(r.sources.altitude, "GLOBAL_POSITION_INT.alt");
        assert_eq!(r.sources.climb, "GLOBAL_POSITION_INT.vz");
        // Zero delay: the ground holds the newest 10 Hz sample; between samples H moves at most
        // 4 m/s × 0.1 s.
        assert!(r.experiment.delayed_errors.altitude_m.max <= 0.41);
        let paper = LinkProfile::load("paper").unwrap();
        let mut spec = ReplaySpec::new(paper, kinds);
        let out = temp_file("comp.tlog", b"");
        spec.compensated_tlog = Some(out.clone());
        let r2 = run_replay(&log, &spec, &mut |_| {}).unwrap();
        let none = r2.experiment.delayed_errors;
        assert!(none.altitude_m.rms > 2.0 * r.experiment.delayed_errors.altitude_m.rms);
        let cv = r2.experiment.errors_of(PredictorKind::Cv).unwrap();
        assert!(
            cv.altitude_m.rms < 0.5 * none.altitude_m.rms,
            "{cv:?} vs {none:?}"
        );
        assert!(
            r2.experiment
                .warnings
                .iter()
                .any(|w| w.contains("no setpoint"))
        );
        // The compensated tlog is what the engine sent the ground: every downlink frame of the
        // log plus the gateway's UCAV_PREDICTIONs, and it reads back clean.
        let back = crate::replay::tlog::summarize(&out).unwrap();
        assert_eq!(back.stats.records, r2.compensated_records);
        assert_eq!(back.stats.skipped_bytes(), 0);
        assert!(r2.compensated_records > log.records.len() as u64);
        assert_eq!(r2.experiment.trace.predictions.len(), 2);
        let _ = std::fs::remove_file(out);
        let _ = std::fs::remove_file(path);
    }
}
