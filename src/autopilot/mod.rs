//! The built-in vehicle's MAVLink behaviour (docs/design.md, "MAVLink"), sans-IO:
//! [`SimAutopilot`] owns a `sim::Vehicle`, is fed time and raw uplink frames, and is polled for raw downlink frames.
//! No sockets, no clock reads: the gateway runs it in real time, tests run it on fake time.
//!
//! API (the gateway codes against it):
//! - `SimAutopilot::new(airframe, AutopilotConfig) -> Result<SimAutopilot, AutopilotError>`:
//!   trims the airframe at `initial_altitude_m` (default the airframe's `h0_m`); the vehicle
//!   boots at `now_s = cfg.boot_time_s` (default 0).
//! - `handle_frame(now_s, frame)`: one raw MAVLink v1/v2 uplink frame (already through the
//!   emulated uplink). Replies (COMMAND_ACK, PARAM_VALUE, ...) are queued at once.
//! - `advance(now_s)`: steps the sim in `sim_dt_s` (1 ms) RK4 steps up to `now_s` and queues
//!   every stream sample due on the way, stamped with its own sim time. Errors once, when the
//!   sim leaves the flight envelope (see "Failure" below).
//! - `poll_transmit() -> Option<Vec<u8>>`: the next downlink frame (MAVLink 2).
//! - `next_deadline_s()`: the `now_s` at which `advance` next has a frame to emit.
//! - `truth()`, `applied_command_m_s2()`, `stats()`, `failure()`, `param(Param)`,
//!   `stream_interval_s(StreamKind)`; `AutopilotConfig::formation_member(sysid)` for N vehicles.
//!
//! Behaviour: HEARTBEAT (MAV_TYPE_FIXED_WING, MAV_AUTOPILOT_GENERIC, armed + manual input +
//! stabilised — the aircraft is airborne — MAV_STATE_ACTIVE, mavlink_version 3) and SYS_STATUS at
//! 1 Hz, VFR_HUD at 10 Hz, SYSTEM_TIME, ATTITUDE, GLOBAL_POSITION_INT, LOCAL_POSITION_NED,
//! ALTITUDE, HIGHRES_IMU and UCAV_STATE at 50 Hz, EXTENDED_SYS_STATE (in air) at 1 Hz,
//! HOME_POSITION (the origin) on request; MAV_CMD_SET_MESSAGE_INTERVAL /
//! GET_MESSAGE_INTERVAL / REQUEST_MESSAGE / REQUEST_AUTOPILOT_CAPABILITIES /
//! REQUEST_PROTOCOL_VERSION / COMPONENT_ARM_DISARM via COMMAND_LONG or COMMAND_INT, every other
//! command ACKed UNSUPPORTED (even ids the dialect does not know); the parameter protocol over
//! [`Param`] (CAS_KQ, CAS_KA, CAS_KI, CAS_KP, CAS_KFF — the live CAS gains — CMD_TIMEOUT_S,
//! MAN_ACC_MAX; REAL32); a mission protocol with zero items; TIMESYNC (tc1 = vehicle ns). Pilot commands
//! (SET_POSITION_TARGET_LOCAL_NED's vertical channel under any type_mask — a position or
//! velocity target flown by altitude and climb loops —, MANUAL_CONTROL x axis with forward nose
//! down, UCAV_ACCEL_COMMAND) set a_yc; one older than `command_timeout_s` falls back to a_yc = 0. Only frames addressed to
//! us (target 0 or ours) are acted on; every frame is counted in [`AutopilotStats`].
//!
//! Sensors (docs/design.md, "Sensors"): the standard telemetry (ATTITUDE, HIGHRES_IMU,
//! GLOBAL_POSITION_INT, LOCAL_POSITION_NED, VFR_HUD, ALTITUDE) reports `cfg.sensors` — by default
//! noisy barometric altitude, climb and specific force, one draw per sample instant shared by
//! every message of it — while UCAV_STATE stays the exact truth. With `SensorConfig::Ideal` the
//! values are exact and every 50 Hz stream but SYSTEM_TIME goes out at every sim step. Within an
//! instant ATTITUDE and HIGHRES_IMU precede the position messages.
//!
//! Failure: when the sim leaves the envelope, `advance` returns `AutopilotError::Envelope` once;
//! the vehicle then stays frozen at its last valid state, sends one STATUSTEXT (EMERGENCY),
//! keeps HEARTBEAT (MAV_STATE_FLIGHT_TERMINATION) and SYS_STATUS going, stops the other
//! streams, and still answers commands and parameters.

mod params;
mod services;
mod streams;
mod telemetry;

use std::collections::{BTreeMap, VecDeque};

use ucavlink_dialect::ucav::{
    ALTITUDE_DATA, ATTITUDE_DATA, AUTOPILOT_VERSION_DATA, COMMAND_ACK_DATA, COMMAND_INT_DATA,
    COMMAND_LONG_DATA, GLOBAL_POSITION_INT_DATA, HEARTBEAT_DATA, HIGHRES_IMU_DATA,
    HighresImuUpdatedFlags, LOCAL_POSITION_NED_DATA, MANUAL_CONTROL_DATA, MESSAGE_INTERVAL_DATA,
    MISSION_ACK_DATA, MISSION_COUNT_DATA, MavAutopilot, MavCmd, MavMessage, MavMissionResult,
    MavMissionType, MavModeFlag, MavParamType, MavProtocolCapability, MavResult, MavSeverity,
    MavState, MavSysStatusSensor, MavSysStatusSensorExtended, MavType, PARAM_VALUE_DATA,
    SET_POSITION_TARGET_LOCAL_NED_DATA, STATUSTEXT_DATA, SYS_STATUS_DATA, SYSTEM_TIME_DATA,
    TIMESYNC_DATA, UCAV_ACCEL_COMMAND_DATA, UCAV_STATE_DATA, VFR_HUD_DATA,
};

pub use params::Param;
pub use streams::StreamKind;

// Deprecated in common.xml but still asked for by ground stations in the field.
#[allow(deprecated)]
use ucavlink_dialect::ucav::PROTOCOL_VERSION_DATA;
use ucavlink_dialect::{Message as _, MessageData as _};

use crate::proto::setpoint::{self, AltitudeFrame, VehicleClass, VerticalSetpoint, setpoint_of};
use crate::proto::{CrcCheck, Encoder, FrameView, check_crc, decode};
use crate::sim::{
    Airframe, SensedState, SensorConfig, SensorModel, SimError, Vehicle, VehicleState,
};
use streams::{StreamTable, TIME_EPS_S};
use telemetry::horizontal_speed_m_s;

/// SET_POSITION_TARGET_LOCAL_NED type mask of an acceleration-only setpoint (docs/design.md,
/// "MAVLink"): position, velocity, yaw and yaw rate ignored, acceleration used, not a force.
pub const ACCEL_ONLY_TYPE_MASK: u16 = 3135;
/// MANUAL_CONTROL axis full scale.
const MANUAL_FULL_SCALE: f64 = 1000.0;
/// Downlink frames held when nobody polls; the oldest are dropped (and counted) beyond this.
const OUTBOX_LIMIT: usize = 4096;
/// Pilot commands held for a time the sim has not reached yet.
const PENDING_COMMANDS_LIMIT: usize = 256;
/// A stream that falls further behind than this (a stalled caller) skips the missed samples
/// instead of emitting them in a burst.
const CATCH_UP_WINDOW_S: f64 = 0.5;
const EARTH_RADIUS_M: f64 = 6_378_137.0;
/// MAVLink protocol version of HEARTBEAT.mavlink_version.
const MAVLINK_VERSION: u8 = 3;

/// How the built-in vehicle presents itself and flies.
#[derive(Debug, Clone, PartialEq)]
pub struct AutopilotConfig {
    /// MAVLink system id (1..=255).
    pub sysid: u8,
    /// MAVLink component id.
    pub compid: u8,
    /// A pilot command older than this falls back to a_yc = 0 (3 s; docs/design.md, "MAVLink").
    pub command_timeout_s: f64,
    /// MANUAL_CONTROL x = ±1000 commands ±this acceleration.
    pub manual_accel_max_m_s2: f64,
    /// Trim altitude; `None` = the airframe's design altitude `h0_m`.
    pub initial_altitude_m: Option<f64>,
    /// The `now_s` at which the vehicle boots (its time since boot is `now_s − boot_time_s`).
    pub boot_time_s: f64,
    /// Unix time at boot in µs for SYSTEM_TIME; 0 = unknown (sent as 0, as MAVLink allows).
    pub unix_time_at_boot_us: u64,
    /// Integration step (1 ms RK4; docs/design.md, "The simulated vehicle").
    pub sim_dt_s: f64,
    /// Where the flight starts; the aircraft flies a straight track from here.
    pub origin_lat_deg: f64,
    /// Longitude of the start, degrees east.
    pub origin_lon_deg: f64,
    /// Track heading, degrees clockwise from north.
    pub heading_deg: f64,
    /// What the standard telemetry reports (docs/design.md, "Sensors"); UCAV_STATE always
    /// carries the exact truth. `Ideal` also emits every 50 Hz stream at every sim step.
    pub sensors: SensorConfig,
    /// Seed of the sensor noise; each system id draws its own noise from it, so a formation
    /// sharing one seed still has independent sensors.
    pub sensor_seed: u64,
}

/// North spacing of formation members' starting points (issue 5's many vehicles).
pub const FORMATION_SPACING_M: f64 = 300.0;

impl AutopilotConfig {
    /// Member `sysid` (1, 2, …) of a formation: the default vehicle with that system id, its
    /// track starting `FORMATION_SPACING_M` north of the previous member's, so a ground station
    /// shows the vehicles side by side instead of on top of each other.
    pub fn formation_member(sysid: u8) -> AutopilotConfig {
        let base = AutopilotConfig::default();
        let offset_m = f64::from(sysid.saturating_sub(1)) * FORMATION_SPACING_M;
        AutopilotConfig {
            sysid,
            origin_lat_deg: base.origin_lat_deg + (offset_m / EARTH_RADIUS_M).to_degrees(),
            ..base
        }
    }
}

impl Default for AutopilotConfig {
    fn default() -> Self {
        AutopilotConfig {
            sysid: 1,
            compid: 1,
            command_timeout_s: 3.0,
            manual_accel_max_m_s2: 5.0,
            initial_altitude_m: None,
            boot_time_s: 0.0,
            unix_time_at_boot_us: 0,
            sim_dt_s: 0.001,
            origin_lat_deg: 47.397742,
            origin_lon_deg: 8.545594,
            heading_deg: 90.0,
            sensors: SensorConfig::default(),
            sensor_seed: 0,
        }
    }
}

/// What can go wrong starting or flying the vehicle.
#[derive(Debug, thiserror::Error)]
pub enum AutopilotError {
    /// A configuration value out of range.
    #[error("vehicle {sysid}: config `{key}` = {value}: {reason}")]
    Config {
        /// The vehicle's MAVLink system id.
        sysid: u8,
        /// The configuration key.
        key: &'static str,
        /// The value given.
        value: f64,
        /// Why it is refused.
        reason: &'static str,
    },
    /// The simulation could not be trimmed or started.
    #[error("vehicle {sysid}: cannot start: {source}")]
    Start {
        /// The vehicle's MAVLink system id.
        sysid: u8,
        /// The simulation's reason.
        #[source]
        source: SimError,
    },
    /// The sim left the flight envelope; the vehicle is frozen at its last valid state.
    #[error(
        "vehicle {sysid} left the flight envelope (frozen, HEARTBEAT now FLIGHT_TERMINATION): {source}"
    )]
    Envelope {
        /// The vehicle's MAVLink system id.
        sysid: u8,
        /// The simulation's reason.
        #[source]
        source: SimError,
    },
}

/// Which message set the pilot command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandSource {
    /// SET_POSITION_TARGET_LOCAL_NED (acceleration setpoint).
    SetPositionTarget,
    /// MANUAL_CONTROL (stick x scaled to the full-scale acceleration).
    ManualControl,
    /// UCAV_ACCEL_COMMAND.
    UcavAccelCommand,
}

/// Counters of everything the autopilot saw and did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct AutopilotStats {
    /// Frames received.
    pub frames_in: u64,
    /// Frames addressed to another system or component.
    pub frames_for_others: u64,
    /// Not a single well-formed frame, bad CRC, or a payload that does not decode.
    pub frames_malformed: u64,
    /// Message ids the dialect does not know.
    pub frames_unknown_id: u64,
    /// Valid frames for us that need no action (GCS HEARTBEAT, REQUEST_DATA_STREAM, ...).
    pub frames_unhandled: u64,
    /// COMMAND_LONG/COMMAND_INT answered ACCEPTED, and answered otherwise.
    pub commands_accepted: u64,
    /// COMMAND_LONG/COMMAND_INT answered other than ACCEPTED.
    pub commands_rejected: u64,
    /// Pilot commands applied, and refused (bad type mask, non-finite value, invalid axis).
    pub pilot_commands_accepted: u64,
    /// Pilot commands refused.
    pub pilot_commands_rejected: u64,
    /// Times a pilot command expired and a_yc fell back to 0.
    pub command_timeouts: u64,
    /// PARAM_SET applied.
    pub params_set: u64,
    /// PARAM_SET with a value outside the parameter's range (answered with the old value).
    pub params_refused: u64,
    /// PARAM_SET / PARAM_REQUEST_READ naming no parameter (not answered, as the protocol says).
    pub params_unknown: u64,
    /// Frames sent.
    pub frames_out: u64,
    /// Bytes sent.
    pub bytes_out: u64,
    /// Frames sent per message id.
    pub frames_out_by_id: BTreeMap<u32, u64>,
    /// Downlink frames dropped because nobody polled.
    pub outbox_dropped: u64,
    /// Stream samples skipped because `advance` was called too late to emit them.
    pub stream_samples_skipped: u64,
    /// Integration steps of the simulation.
    pub sim_steps: u64,
}

#[derive(Debug, Clone, Copy)]
struct PilotCommand {
    /// Vehicle time at which it arrived.
    received_s: f64,
    target: VerticalTarget,
}

/// What a pilot command sets: a_yc itself, or a climb rate or an altitude the autopilot's
/// guidance loops turn into a_yc (docs/design.md, "MAVLink").
#[derive(Debug, Clone, Copy, PartialEq)]
enum VerticalTarget {
    Accel(f64),
    Climb(f64),
    Altitude(f64),
}

/// Guidance gains: a_yc = K_v (V_sp − V_y), and V_sp = K_h (H_sp − H) for an altitude target;
/// slow beside the CAS so that it sees a smooth a_yc.
const CLIMB_LOOP_GAIN_1_S: f64 = 1.0;
const ALTITUDE_LOOP_GAIN_1_S: f64 = 0.3;
/// The climb rate an altitude target is flown at, at most.
const GUIDED_MAX_CLIMB_M_S: f64 = 10.0;

impl VerticalTarget {
    /// a_yc for the state now; guidance is limited to the stick's full-scale acceleration.
    fn accel_m_s2(&self, altitude_m: f64, climb_m_s: f64, max_accel_m_s2: f64) -> f64 {
        let climb_sp = match *self {
            VerticalTarget::Accel(a) => return a,
            VerticalTarget::Climb(v) => v,
            VerticalTarget::Altitude(h) => (ALTITUDE_LOOP_GAIN_1_S * (h - altitude_m))
                .clamp(-GUIDED_MAX_CLIMB_M_S, GUIDED_MAX_CLIMB_M_S),
        };
        (CLIMB_LOOP_GAIN_1_S * (climb_sp - climb_m_s)).clamp(-max_accel_m_s2, max_accel_m_s2)
    }
}

#[derive(Debug, Clone, Copy)]
struct Sender {
    sysid: u8,
    compid: u8,
}

/// The built-in vehicle: the sim plus its MAVLink behaviour. See the module docs.
pub struct SimAutopilot {
    cfg: AutopilotConfig,
    vehicle: Vehicle,
    encoder: Encoder,
    streams: StreamTable,
    sensors: SensorModel,
    outbox: VecDeque<Vec<u8>>,
    stats: AutopilotStats,
    start_altitude_m: f64,
    /// The command in force and the ones received for a time the sim has not reached yet.
    active_command: Option<PilotCommand>,
    pending_commands: VecDeque<PilotCommand>,
    /// Along-track distance flown, m, and the time/horizontal speed it was integrated to.
    track_m: f64,
    track_time_s: f64,
    track_speed_m_s: f64,
    /// Set once the sim left the envelope: the vehicle is frozen.
    failure: Option<String>,
    /// Vehicle time of the last `advance` once frozen (streams keep time without the sim).
    frozen_clock_s: f64,
    due_scratch: Vec<StreamKind>,
}

impl SimAutopilot {
    /// A vehicle of `airframe` trimmed at the configured altitude, or why `cfg` is refused.
    pub fn new(airframe: Airframe, cfg: AutopilotConfig) -> Result<Self, AutopilotError> {
        validate_config(&cfg)?;
        let altitude_m = cfg.initial_altitude_m.unwrap_or_else(|| airframe.h0_m());
        let vehicle =
            Vehicle::trimmed(&airframe, altitude_m).map_err(|source| AutopilotError::Start {
                sysid: cfg.sysid,
                source,
            })?;
        let state = vehicle.state();
        Ok(SimAutopilot {
            encoder: Encoder::new(cfg.sysid, cfg.compid),
            streams: StreamTable::with_defaults(cfg.sensors.is_ideal(), cfg.sim_dt_s),
            sensors: SensorModel::new(&cfg.sensors, sensor_seed(cfg.sensor_seed, cfg.sysid)),
            outbox: VecDeque::new(),
            stats: AutopilotStats::default(),
            start_altitude_m: state.altitude_m,
            active_command: None,
            pending_commands: VecDeque::new(),
            track_m: 0.0,
            track_time_s: state.time_s,
            track_speed_m_s: horizontal_speed_m_s(&state),
            failure: None,
            frozen_clock_s: 0.0,
            due_scratch: Vec::new(),
            vehicle,
            cfg,
        })
    }

    /// The configuration the vehicle runs with.
    pub fn config(&self) -> &AutopilotConfig {
        &self.cfg
    }

    /// Replaces the sensors and their seed (e.g. with the airframe's `[sensors]` table or a
    /// `--sensors` override) and restarts every stream at its default rate for that mode, due
    /// now. Meant for a vehicle not yet advanced: intervals set by MAV_CMD_SET_MESSAGE_INTERVAL
    /// are forgotten.
    pub fn set_sensors(&mut self, sensors: SensorConfig, seed: u64) -> Result<(), AutopilotError> {
        let cfg = AutopilotConfig {
            sensors,
            sensor_seed: seed,
            ..self.cfg.clone()
        };
        validate_config(&cfg)?;
        self.streams = StreamTable::with_defaults(sensors.is_ideal(), cfg.sim_dt_s);
        self.streams.delay_all_to(self.vehicle.time_s());
        self.sensors = SensorModel::new(&sensors, sensor_seed(seed, cfg.sysid));
        self.cfg = cfg;
        Ok(())
    }

    /// The airframe it flies.
    pub fn airframe(&self) -> &Airframe {
        self.vehicle.airframe()
    }

    /// The true state of the vehicle at its current sim time.
    pub fn truth(&self) -> VehicleState {
        self.vehicle.state()
    }

    /// The acceleration command a_yc in force at the vehicle's current sim time.
    pub fn applied_command_m_s2(&self) -> f64 {
        self.command_at(self.vehicle.time_s())
    }

    /// The counters so far.
    pub fn stats(&self) -> &AutopilotStats {
        &self.stats
    }

    /// Why the vehicle is frozen, once it left the envelope.
    pub fn failure(&self) -> Option<&str> {
        self.failure.as_deref()
    }

    /// The interval of a stream, `None` when disabled.
    pub fn stream_interval_s(&self, kind: StreamKind) -> Option<f64> {
        self.streams.interval_s(kind)
    }

    /// The `now_s` at which `advance` next has work (a stream sample due); `f64::INFINITY`
    /// when every stream is disabled.
    pub fn next_deadline_s(&self) -> f64 {
        let Some(due_s) = self.streams.next_due_s() else {
            return f64::INFINITY;
        };
        if self.failure.is_some() {
            return self.cfg.boot_time_s + due_s;
        }
        // Samples are taken at step boundaries: the first one at or after the due time.
        let dt = self.cfg.sim_dt_s;
        self.cfg.boot_time_s + ((due_s / dt) - TIME_EPS_S).ceil().max(0.0) * dt
    }

    /// The next downlink frame, oldest first.
    pub fn poll_transmit(&mut self) -> Option<Vec<u8>> {
        self.outbox.pop_front()
    }

    /// Steps the sim up to `now_s` and queues every stream sample due on the way.
    pub fn advance(&mut self, now_s: f64) -> Result<(), AutopilotError> {
        let now_vehicle_s = now_s - self.cfg.boot_time_s;
        if self.failure.is_some() {
            self.advance_frozen(now_vehicle_s);
            return Ok(());
        }
        let dt = self.cfg.sim_dt_s;
        let target_steps = step_count(now_vehicle_s, dt);
        // The sim only ever takes whole steps: its accumulated time rounds to the step count
        // (flooring it would lose a step to rounding drift, and every stream stamped from the
        // count would then run one step behind the state it carries).
        let mut steps = (self.vehicle.time_s() / dt).round().max(0.0) as u64;
        loop {
            let stop = match self.streams.next_due_s() {
                Some(due_s) => target_steps.min(step_count_ceil(due_s, dt)),
                None => target_steps,
            };
            while steps < stop {
                if let Err(source) = self.step_once(steps as f64 * dt) {
                    return Err(self.fail(source, now_vehicle_s));
                }
                steps += 1;
            }
            let t_s = steps as f64 * dt;
            let due_now = self
                .streams
                .next_due_s()
                .is_some_and(|due_s| due_s <= t_s + TIME_EPS_S);
            if !due_now {
                break;
            }
            self.emit_due(t_s, now_vehicle_s);
            if steps >= target_steps
                && self
                    .streams
                    .next_due_s()
                    .is_none_or(|due_s| due_s > t_s + TIME_EPS_S)
            {
                break;
            }
        }
        Ok(())
    }

    /// One uplink frame, as raw bytes.
    pub fn handle_frame(&mut self, now_s: f64, frame: &[u8]) {
        self.stats.frames_in += 1;
        let Ok(view) = FrameView::new(frame) else {
            self.stats.frames_malformed += 1;
            return;
        };
        match check_crc(&view) {
            CrcCheck::Valid => {}
            CrcCheck::Invalid => {
                self.stats.frames_malformed += 1;
                return;
            }
            CrcCheck::UnknownId => {
                self.stats.frames_unknown_id += 1;
                return;
            }
        }
        let sender = Sender {
            sysid: view.sysid(),
            compid: view.compid(),
        };
        let t_s = now_s - self.cfg.boot_time_s;
        let Some(message) = decode(&view) else {
            let msgid = view.msgid();
            if msgid == COMMAND_LONG_DATA::ID || msgid == COMMAND_INT_DATA::ID {
                // A command id this dialect lacks still deserves an answer (the GCS would retry).
                self.answer_unknown_command(sender, view.payload());
            } else if MavMessage::default_message_from_id(msgid).is_none() {
                // Valid in ArduPilot's dialect, not in ours.
                self.stats.frames_unknown_id += 1;
            } else {
                self.stats.frames_malformed += 1;
            }
            return;
        };
        self.dispatch(t_s, sender, message);
    }

    #[allow(deprecated)] // MISSION_REQUEST: older ground stations still send it.
    fn dispatch(&mut self, t_s: f64, sender: Sender, message: MavMessage) {
        use MavMessage as M;
        if let Some(target_system) = message.target_system_id() {
            let target_component = message.target_component_id().unwrap_or(0);
            if !self.addressed(target_system, target_component) {
                self.stats.frames_for_others += 1;
                return;
            }
        }
        match message {
            M::COMMAND_LONG(d) => {
                let params = [
                    d.param1, d.param2, d.param3, d.param4, d.param5, d.param6, d.param7,
                ];
                self.command(t_s, sender, d.command, params);
            }
            M::COMMAND_INT(d) => {
                let params = [
                    d.param1, d.param2, d.param3, d.param4, d.x as f32, d.y as f32, d.z,
                ];
                self.command(t_s, sender, d.command, params);
            }
            M::PARAM_REQUEST_LIST(_) => {
                for param in Param::ALL {
                    self.send_param(param);
                }
            }
            M::PARAM_REQUEST_READ(d) => {
                let param = if d.param_index >= 0 {
                    Param::from_index(i64::from(d.param_index))
                } else {
                    d.param_id.to_str().ok().and_then(Param::from_name)
                };
                match param {
                    Some(param) => self.send_param(param),
                    None => self.stats.params_unknown += 1,
                }
            }
            M::PARAM_SET(d) => match d.param_id.to_str().ok().and_then(Param::from_name) {
                Some(param) => self.set_param(param, f64::from(d.param_value)),
                None => self.stats.params_unknown += 1,
            },
            M::MISSION_REQUEST_LIST(d) => self.send(&M::MISSION_COUNT(MISSION_COUNT_DATA {
                count: 0,
                target_system: sender.sysid,
                target_component: sender.compid,
                mission_type: d.mission_type,
                opaque_id: 0,
            })),
            // There are no items to hand out.
            M::MISSION_REQUEST_INT(d) => self.mission_ack(
                sender,
                d.mission_type,
                MavMissionResult::MAV_MISSION_INVALID_SEQUENCE,
            ),
            M::MISSION_REQUEST(d) => self.mission_ack(
                sender,
                d.mission_type,
                MavMissionResult::MAV_MISSION_INVALID_SEQUENCE,
            ),
            M::MISSION_COUNT(d) => {
                // Uploading nothing clears the (empty) mission; anything else has no storage.
                let result = if d.count == 0 {
                    MavMissionResult::MAV_MISSION_ACCEPTED
                } else {
                    MavMissionResult::MAV_MISSION_UNSUPPORTED
                };
                self.mission_ack(sender, d.mission_type, result);
            }
            M::MISSION_CLEAR_ALL(d) => self.mission_ack(
                sender,
                d.mission_type,
                MavMissionResult::MAV_MISSION_ACCEPTED,
            ),
            // tc1 = 0 is a request; tc1 != 0 would answer a request we never send.
            M::TIMESYNC(d) if d.tc1 == 0 => self.send(&M::TIMESYNC(TIMESYNC_DATA {
                tc1: (t_s * 1e9).round() as i64,
                ts1: d.ts1,
                target_system: sender.sysid,
                target_component: sender.compid,
            })),
            M::SET_POSITION_TARGET_LOCAL_NED(d) => self.set_position_target(t_s, &d),
            M::MANUAL_CONTROL(d) => self.manual_control(t_s, &d),
            M::UCAV_ACCEL_COMMAND(d) => self.ucav_accel_command(t_s, &d),
            _ => self.stats.frames_unhandled += 1,
        }
    }

    fn addressed(&self, target_system: u8, target_component: u8) -> bool {
        (target_system == 0 || target_system == self.cfg.sysid)
            && (target_component == 0 || target_component == self.cfg.compid)
    }

    // ---- pilot commands ----

    /// The vertical channel under any type_mask (the position, else the velocity, else the
    /// acceleration: `proto::setpoint`'s reading); z is NED from the local origin, the start.
    fn set_position_target(&mut self, t_s: f64, d: &SET_POSITION_TARGET_LOCAL_NED_DATA) {
        let vehicle = setpoint::Vehicle {
            sysid: self.cfg.sysid,
            class: VehicleClass::Aircraft,
        };
        let msg = MavMessage::SET_POSITION_TARGET_LOCAL_NED(d.clone());
        let target = match setpoint_of(&msg, &vehicle).map(|s| s.vertical) {
            Some(VerticalSetpoint::Accel(a)) => VerticalTarget::Accel(a),
            Some(VerticalSetpoint::Climb(v)) => VerticalTarget::Climb(v),
            Some(VerticalSetpoint::Altitude {
                m,
                frame: AltitudeFrame::Local,
            }) => VerticalTarget::Altitude(self.start_altitude_m + m),
            _ => {
                self.stats.pilot_commands_rejected += 1;
                return;
            }
        };
        self.accept_pilot_command(t_s, target, CommandSource::SetPositionTarget);
    }

    /// x is the pitch stick, MAVLink's sense: forward (x > 0) is nose down, a descent.
    fn manual_control(&mut self, t_s: f64, d: &MANUAL_CONTROL_DATA) {
        // INT16_MAX marks an unused axis.
        if d.x == i16::MAX {
            self.stats.pilot_commands_rejected += 1;
            return;
        }
        let stick_back = (-f64::from(d.x) / MANUAL_FULL_SCALE).clamp(-1.0, 1.0);
        let accel_m_s2 = stick_back * self.cfg.manual_accel_max_m_s2;
        self.accept_pilot_command(
            t_s,
            VerticalTarget::Accel(accel_m_s2),
            CommandSource::ManualControl,
        );
    }

    fn ucav_accel_command(&mut self, t_s: f64, d: &UCAV_ACCEL_COMMAND_DATA) {
        self.accept_pilot_command(
            t_s,
            VerticalTarget::Accel(f64::from(d.accel_cmd_m_s2)),
            CommandSource::UcavAccelCommand,
        );
    }

    fn accept_pilot_command(&mut self, t_s: f64, target: VerticalTarget, _source: CommandSource) {
        let value = match target {
            VerticalTarget::Accel(x) | VerticalTarget::Climb(x) | VerticalTarget::Altitude(x) => x,
        };
        if !value.is_finite() {
            self.stats.pilot_commands_rejected += 1;
            return;
        }
        self.stats.pilot_commands_accepted += 1;
        let command = PilotCommand {
            received_s: t_s,
            target,
        };
        if t_s <= self.vehicle.time_s() + TIME_EPS_S {
            self.active_command = Some(command);
        } else {
            // The sim has not reached the arrival time yet: apply it when it does. A flood
            // between two `advance` calls keeps only the newest (the older ones are superseded
            // within a step anyway).
            if self.pending_commands.len() >= PENDING_COMMANDS_LIMIT {
                self.pending_commands.pop_front();
            }
            self.pending_commands.push_back(command);
        }
    }

    /// a_yc at vehicle time `t_s` from the command in force and the state now (0 once the
    /// command is too old).
    fn command_at(&self, t_s: f64) -> f64 {
        match self.active_command {
            Some(c) if t_s - c.received_s <= self.cfg.command_timeout_s => {
                let s = self.vehicle.state();
                c.target
                    .accel_m_s2(s.altitude_m, s.climb_m_s, self.cfg.manual_accel_max_m_s2)
            }
            _ => 0.0,
        }
    }

    // ---- simulation ----

    fn step_once(&mut self, t0_s: f64) -> Result<(), SimError> {
        while let Some(next) = self.pending_commands.front() {
            if next.received_s > t0_s + TIME_EPS_S {
                break;
            }
            self.active_command = self.pending_commands.pop_front();
        }
        if let Some(c) = self.active_command
            && t0_s - c.received_s > self.cfg.command_timeout_s
        {
            self.active_command = None;
            self.stats.command_timeouts += 1;
        }
        let active = self.active_command;
        let timeout_s = self.cfg.command_timeout_s;
        // Guidance runs once per step, on the state at its start.
        let accel_m_s2 = self.command_at(t0_s);
        let command = move |t: f64| match active {
            Some(c) if t - c.received_s <= timeout_s => accel_m_s2,
            _ => 0.0,
        };
        self.vehicle.step(self.cfg.sim_dt_s, &command, &|_| 0.0)?;
        self.stats.sim_steps += 1;
        Ok(())
    }

    fn fail(&mut self, source: SimError, now_vehicle_s: f64) -> AutopilotError {
        let text = source.to_string();
        self.failure = Some(text.clone());
        self.frozen_clock_s = now_vehicle_s.max(self.vehicle.time_s());
        self.send(&MavMessage::STATUSTEXT(STATUSTEXT_DATA {
            severity: MavSeverity::MAV_SEVERITY_EMERGENCY,
            text: truncate_text(&format!("sim envelope exit: {text}"))
                .as_str()
                .into(),
            id: 0,
            chunk_seq: 0,
        }));
        AutopilotError::Envelope {
            sysid: self.cfg.sysid,
            source,
        }
    }

    fn advance_frozen(&mut self, now_vehicle_s: f64) {
        self.frozen_clock_s = self.frozen_clock_s.max(now_vehicle_s);
        let t_s = self.frozen_clock_s;
        while self
            .streams
            .next_due_s()
            .is_some_and(|due_s| due_s <= t_s + TIME_EPS_S)
        {
            self.emit_due(t_s, t_s);
        }
    }

    // ---- telemetry ----

    fn emit_due(&mut self, t_s: f64, now_vehicle_s: f64) {
        let mut due = std::mem::take(&mut self.due_scratch);
        due.clear();
        self.stats.stream_samples_skipped +=
            self.streams.take_due(t_s, CATCH_UP_WINDOW_S, &mut due);
        // Samples older than the catch-up window (a stalled caller) are dropped, not burst.
        if now_vehicle_s - t_s > CATCH_UP_WINDOW_S {
            self.stats.stream_samples_skipped += due.len() as u64;
            self.due_scratch = due;
            return;
        }
        let state = self.vehicle.state();
        self.integrate_track(&state);
        // One draw per instant, shared by every message of it (and only when one reports it).
        let sensed = if due.iter().any(|kind| kind.is_sensed()) && self.failure.is_none() {
            // The step-quantised instant, not the integrator's accumulated time.
            self.sensors.sense(t_s, &state)
        } else {
            SensedState::default()
        };
        for &kind in &due {
            if self.failure.is_some()
                && !matches!(kind, StreamKind::Heartbeat | StreamKind::SysStatus)
            {
                continue;
            }
            let message = self.stream_message(kind, t_s, &state, &sensed);
            self.send(&message);
        }
        self.due_scratch = due;
    }

    // ---- output ----

    fn send(&mut self, message: &MavMessage) {
        let bytes = self.encoder.encode(message);
        self.push_out(message.message_id(), bytes);
    }

    fn push_out(&mut self, msgid: u32, bytes: Vec<u8>) {
        self.stats.frames_out += 1;
        self.stats.bytes_out += bytes.len() as u64;
        *self.stats.frames_out_by_id.entry(msgid).or_default() += 1;
        if self.outbox.len() >= OUTBOX_LIMIT {
            self.outbox.pop_front();
            self.stats.outbox_dropped += 1;
        }
        self.outbox.push_back(bytes);
    }
}

fn validate_config(cfg: &AutopilotConfig) -> Result<(), AutopilotError> {
    let bad = |key, value, reason| AutopilotError::Config {
        sysid: cfg.sysid,
        key,
        value,
        reason,
    };
    if cfg.sysid == 0 {
        return Err(bad("sysid", 0.0, "0 is the broadcast id"));
    }
    let positive = [
        ("command_timeout_s", cfg.command_timeout_s),
        ("manual_accel_max_m_s2", cfg.manual_accel_max_m_s2),
    ];
    for (key, value) in positive {
        if !(value.is_finite() && value > 0.0) {
            return Err(bad(key, value, "must be finite and positive"));
        }
    }
    if !(cfg.sim_dt_s.is_finite() && cfg.sim_dt_s > 0.0 && cfg.sim_dt_s <= 0.01) {
        return Err(bad("sim_dt_s", cfg.sim_dt_s, "must be in (0, 0.01] s"));
    }
    if !cfg.boot_time_s.is_finite() {
        return Err(bad("boot_time_s", cfg.boot_time_s, "must be finite"));
    }
    if cfg.origin_lat_deg.is_nan() || cfg.origin_lat_deg.abs() >= 90.0 {
        return Err(bad(
            "origin_lat_deg",
            cfg.origin_lat_deg,
            "must be inside (-90, 90)",
        ));
    }
    if cfg.origin_lon_deg.is_nan() || cfg.origin_lon_deg.abs() > 180.0 {
        return Err(bad(
            "origin_lon_deg",
            cfg.origin_lon_deg,
            "must be inside [-180, 180]",
        ));
    }
    if !cfg.heading_deg.is_finite() {
        return Err(bad("heading_deg", cfg.heading_deg, "must be finite"));
    }
    if let Some(h) = cfg.initial_altitude_m
        && !h.is_finite()
    {
        return Err(bad("initial_altitude_m", h, "must be finite"));
    }
    cfg.sensors
        .validate("autopilot config")
        .map_err(|source| AutopilotError::Start {
            sysid: cfg.sysid,
            source,
        })?;
    Ok(())
}

/// The sensor model's seed of vehicle `sysid`: the configured seed mixed with the id.
fn sensor_seed(seed: u64, sysid: u8) -> u64 {
    crate::link::rng::SplitMix64::new(seed ^ u64::from(sysid).rotate_right(8)).next_u64()
}

/// Whole steps of `dt` contained in `t_s` (tolerant of floating-point noise).
fn step_count(t_s: f64, dt: f64) -> u64 {
    ((t_s / dt) + TIME_EPS_S).floor().max(0.0) as u64
}

/// The first step boundary at or after `t_s`.
fn step_count_ceil(t_s: f64, dt: f64) -> u64 {
    ((t_s / dt) - TIME_EPS_S).ceil().max(0.0) as u64
}

/// STATUSTEXT holds 50 bytes; cut on a character boundary.
fn truncate_text(text: &str) -> String {
    let mut end = text.len().min(50);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    text[..end].to_string()
}

#[cfg(test)]
mod tests;
