//! `GatewayCore`: the engine (docs/design.md, "The engine"), quinn-proto style. It routes: the
//! client table, one link `Direction` per direction, the vehicle (built in, or an external
//! address), signing, and the compensation that rewrites what the ground stations see. Fed
//! `(now, peer, datagram)`, polled for `Transmit`s and for its next deadline; it never reads a
//! clock and owns no socket. The live gateway, `sim`, `replay` and `sweep` all drive it.
//!
//! The concerns it delegates to: [`super::samples`] (telemetry → samples), [`super::compensate`]
//! (the predictors), [`super::vehicle_time`] (the vehicle's clock), [`super::pilot`] (the
//! virtual pilot), [`super::truth`] (the truth tap and shown-error score), [`super::access`]
//! (who may talk, what is sane), [`super::clients`] (the ground stations).

use std::collections::VecDeque;
use std::net::SocketAddr;

use tracing::{debug, info, warn};
use ucavlink_dialect::MessageData;
use ucavlink_dialect::ucav::{self, MavMessage};

use crate::autopilot::{AutopilotConfig, SimAutopilot};
use crate::estimate::{EstimatorConfig, PredictorKind, Setpoint, VerticalState};
use crate::link::stats::DelayHistogram;
use crate::link::{Direction, LinkProfile, PushOutcome, Released};
use crate::proto::imu;
use crate::proto::rewrite::{self, VerticalTarget};
use crate::proto::setpoint::{SetpointTracker, VerticalSetpoint};
use crate::proto::signing::{Signer, SigningKey, SigningVerifier};
use crate::proto::{self, Chunk, CrcCheck, Encoder, FrameView};

use super::GatewayError;
use super::access::{self, AccessControl, AccessReport, Cidr, SampleGate};
use super::clients::{ClientEvent, ClientTable};
use super::compensate::{AltitudeReferences, Compensator, predictor_setpoint};
use super::endpoint::UdpEndpoint;
use super::pilot::{Pilot, PilotPlan, next_tick};
use super::samples::{Sample, SampleAssembler, SampleSourceReport, is_altitude_step};
use super::stats::{
    DirectionCounters, DirectionReport, GatewayReport, GroundCounters, SampleAgeReport,
};
use super::truth::{SCORE_FROM_S, ShownErrorAcc, TruthSample};
use super::vehicle_time::{DelaySource, ExternalClock};
pub use super::vehicles::{builtin_member, builtin_vehicle, formation_boot_offset_s};
use crate::proto::timesync::{ClockMethod, LinkClockConfig};

/// The gateway's own MAVLink component (MAV_COMP_ID_UDP_BRIDGE).
pub const GATEWAY_COMPID: u8 = 240;
pub use super::pilot::{PILOT_COMPID, PILOT_RATE_HZ, PILOT_SYSID};
/// An attitude target within this of another setpoint form goes beside it (s).
const ATTITUDE_BESIDE_S: f64 = 1.0;
/// Link id the gateway signs with.
const SIGNING_LINK_ID: u8 = 0;

/// Who a datagram came from, or where one goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Peer {
    /// A ground station at `addr`, talking to GCS endpoint (socket) number `endpoint`.
    Gcs {
        /// The GCS endpoint (socket) number.
        endpoint: usize,
        /// The ground station's address.
        addr: SocketAddr,
    },
    /// The external vehicle.
    Vehicle(SocketAddr),
}

/// A datagram the shell must send now.
#[derive(Debug, Clone, PartialEq)]
pub struct Transmit {
    /// Where it goes.
    pub dest: Peer,
    /// The datagram.
    pub bytes: Vec<u8>,
    /// When the core wanted it on the wire (gateway clock); the shell measures its lateness.
    pub requested_s: f64,
    /// The vehicle (sysid) whose link this left: a formation's lateness is told per vehicle.
    pub vehicle_sysid: u8,
}

/// Where the vehicle is, resolved.
pub enum VehicleSetup {
    /// The built-in simulated UCAV, advanced in the core's time.
    Builtin(Box<SimAutopilot>),
    /// An external vehicle: a fixed address (`udpout:`) or learned from its datagrams (`udpin:`).
    External {
        /// The vehicle's address (`udpout:`), or `None` to learn it (`udpin:`).
        fixed: Option<SocketAddr>,
    },
}

/// Everything the core needs, loaded.
pub struct CoreOptions {
    /// The ground-station endpoints (sockets), in order.
    pub gcs: Vec<UdpEndpoint>,
    /// The vehicle: built in or external.
    pub vehicle: VehicleSetup,
    /// The emulated link.
    pub link: LinkProfile,
    /// Added to the link profile's seeds.
    pub seed: u64,
    /// The predictor shown (it rewrites the telemetry).
    pub predictor: PredictorKind,
    /// Predictors run alongside for comparison, each in its own UCAV_PREDICTION.
    pub compare: Vec<PredictorKind>,
    /// The predictors' parameters.
    pub estimator: EstimatorConfig,
    /// Rewrite the telemetry with the prediction (false: forward it untouched).
    pub compensate: bool,
    /// Feed the predictors the setpoints sent to the vehicle (false: none, u = 0; a
    /// comparison's baseline).
    pub setpoints: bool,
    /// The virtual pilot, if any.
    pub pilot: PilotPlan,
    /// MAVLink 2 signing key: rejects unsigned uplink frames and signs what the gateway sends.
    pub signing_key: Option<SigningKey>,
    /// Unix time at gateway time 0 (signing timestamps, the report's link clock start).
    pub unix_time_at_zero_s: f64,
    /// A ground station silent this long is forgotten, s.
    pub client_timeout_s: f64,
    /// UCAV_PREDICTION messages per second (0: none).
    pub prediction_rate_hz: f64,
    /// UCAV_LINK_STATUS messages per second (0: none).
    pub link_status_rate_hz: f64,
    /// Seconds between statistics log lines (0: none).
    pub stats_log_interval_s: f64,
    /// `--allow`: address blocks a `udpin:` ground station must be in (empty: any).
    pub allow: Vec<Cidr>,
    /// `--client-rate`: uplink frames/s one ground station may send (token bucket).
    pub client_rate_fps: Option<f64>,
    /// Sample age beyond which telemetry is stale and prediction holds; `None`: the link's
    /// largest round trip + 1 s.
    pub stale_horizon_s: Option<f64>,
    /// Log ground stations joining, moving and expiring (a formation logs them once, from
    /// its first vehicle).
    pub log_ground_stations: bool,
    /// How far the gateway's Unix clock may be from true time, s, when it is synchronised (NTP,
    /// GPS): then an external vehicle's SYSTEM_TIME measures sample ages directly. `None`: not
    /// trusted, TIMESYNC is used (docs/design.md, "Vehicle time").
    pub ground_unix_error_s: Option<f64>,
}

impl CoreOptions {
    /// The defaults of `ucavlink gateway` around an already chosen vehicle and link.
    pub fn new(gcs: Vec<UdpEndpoint>, vehicle: VehicleSetup, link: LinkProfile) -> Self {
        Self {
            gcs,
            vehicle,
            link,
            seed: 0,
            predictor: PredictorKind::default_causal(),
            compare: Vec::new(),
            estimator: EstimatorConfig::default(),
            compensate: true,
            setpoints: true,
            pilot: PilotPlan::None,
            signing_key: None,
            unix_time_at_zero_s: 0.0,
            client_timeout_s: super::DEFAULT_CLIENT_TIMEOUT_S,
            prediction_rate_hz: 10.0,
            link_status_rate_hz: 2.0,
            stats_log_interval_s: 10.0,
            allow: Vec::new(),
            client_rate_fps: None,
            stale_horizon_s: None,
            log_ground_stations: true,
            ground_unix_error_s: None,
        }
    }
}

/// Where a frame in a link queue came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Origin {
    /// A ground station.
    Gcs,
    /// The gateway's virtual pilot.
    Pilot,
    /// The external vehicle.
    Vehicle,
    /// The built-in vehicle (signed with the gateway's key, when it has one).
    Builtin,
    /// The gateway itself (its TIMESYNC requests).
    Gateway,
}

enum Vehicle {
    Builtin(Box<SimAutopilot>),
    External {
        addr: Option<SocketAddr>,
        /// Vehicle clock − gateway clock: fitted at ingress, or estimated from the vehicle's
        /// clocks when the gateway injects no delay.
        clock: Box<ExternalClock>,
    },
}

/// The sans-IO engine (docs/design.md, "The engine"): fed time and datagrams, polled for transmits and its next deadline.
pub struct GatewayCore {
    now_s: f64,
    unix_time_at_zero_s: f64,
    clients: ClientTable,
    uplink: Direction<Origin>,
    downlink: Direction<Origin>,
    up: DirectionCounters,
    down: DirectionCounters,
    vehicle: Vehicle,
    vehicle_sysid: u8,
    /// MANUAL_CONTROL full-scale acceleration of the vehicle (the built-in one's rule).
    manual_accel_max_m_s2: f64,
    compensate: bool,
    compensator: Compensator,
    /// The vehicle's commands and missions as they reach it (docs/design.md, "MAVLink"), and
    /// whether the predictors get them.
    setpoints: SetpointTracker,
    use_setpoints: bool,
    /// The MSL altitude of relative_alt's zero (GLOBAL_POSITION_INT alt − relative_alt).
    home_msl_m: Option<f64>,
    /// The AUTO mission's altitude last given to the predictors.
    mission_setpoint: Option<VerticalSetpoint>,
    /// What the predictors were last told and from when (vehicle clock), and whether it is the
    /// mission's altitude.
    told_setpoint: Option<(f64, Setpoint)>,
    mission_told: bool,
    /// When a setpoint other than an attitude target was last given (vehicle clock).
    last_direct_setpoint_s: Option<f64>,
    samples: SampleAssembler,
    /// Released sample-only frames (IMU, ATTITUDE) not yet fed to the predictor.
    /// IMU frames sent on before the predictor learns from them, each with the predictors'
    /// clock when it arrived.
    deferred_samples: Vec<(f64, Vec<u8>)>,
    /// The newest truth an external vehicle sent (UCAV_STATE, at ingress), for scoring only.
    external_truth: Option<TruthSample>,
    verifier: Option<SigningVerifier>,
    signer: Option<Signer>,
    gateway_encoder: Encoder,
    pilot: Option<Pilot>,
    prediction_tick: Ticker,
    link_status_tick: Ticker,
    stats_log_tick: Ticker,
    predictions_emitted: u64,
    link_status_emitted: u64,
    shown: ShownErrorAcc,
    transmits: VecDeque<Transmit>,
    access: AccessControl,
    sample_gate: SampleGate,
    stale_horizon_s: f64,
    /// `--tlog`: the vehicle's frames as they entered the downlink, for the shell to record.
    vehicle_tap: Option<VehicleTap>,
    ground: GroundCounters,
    log_ground_stations: bool,
}

/// A bounded queue of (gateway time, frame) the shell drains after every call; bounded so a
/// shell that stops draining cannot grow it without limit (what overflows is counted).
struct VehicleTap {
    frames: VecDeque<(f64, Vec<u8>)>,
    capacity: usize,
    overflowed: u64,
}

impl GatewayCore {
    /// An engine for `options`; fails on an invalid option.
    pub fn new(options: CoreOptions) -> Result<Self, GatewayError> {
        let mut clients = ClientTable::new(options.client_timeout_s);
        for (index, endpoint) in options.gcs.iter().enumerate() {
            if let UdpEndpoint::Out(peer) = endpoint {
                clients.add_fixed(index, *peer);
            }
        }
        let uplink = Direction::new(&options.link.uplink, options.seed)?;
        let downlink = Direction::new(&options.link.downlink, options.seed.wrapping_add(1))?;
        let guarded = options
            .gcs
            .iter()
            .map(|e| matches!(e, UdpEndpoint::In(_)))
            .collect();
        let access = AccessControl::new(options.allow.clone(), guarded, options.client_rate_fps);
        let stale_horizon_s = options
            .stale_horizon_s
            .unwrap_or(uplink.max_delay_s() + downlink.max_delay_s() + 1.0);
        let pilot = Pilot::new(options.pilot);
        let mut manual_accel_max_m_s2 = AutopilotConfig::default().manual_accel_max_m_s2;
        let command_timeout_s = match &options.vehicle {
            VehicleSetup::Builtin(ap) => Some(ap.config().command_timeout_s),
            VehicleSetup::External { .. } => None,
        };
        let mut kinds = vec![options.predictor];
        kinds.extend(options.compare.iter().copied());
        let compensator = Compensator::new(
            &kinds,
            options.estimator.clone(),
            options.link.max_round_trip_s(),
            command_timeout_s,
        )?;
        let (vehicle, vehicle_sysid) = match options.vehicle {
            VehicleSetup::Builtin(ap) => {
                manual_accel_max_m_s2 = ap.config().manual_accel_max_m_s2;
                let sysid = ap.config().sysid;
                (Vehicle::Builtin(ap), sysid)
            }
            VehicleSetup::External { fixed } => {
                // No emulated delay: whatever delay there is lies in front of the gateway.
                let estimate = options.link.max_round_trip_s() <= 0.0;
                let config = LinkClockConfig {
                    unix_clock_error_s: options.ground_unix_error_s,
                    // A minute of exchanges and stamps: on a link whose delay varies, the
                    // fastest of them bound the offset narrowly; drift is allowed for.
                    timesync_window: 60,
                    min_filter_window_s: 60.0,
                    ..LinkClockConfig::default()
                };
                let clock = Box::new(ExternalClock::new(estimate, config));
                (Vehicle::External { addr: fixed, clock }, 1)
            }
        };
        let period = |hz: f64| if hz > 0.0 { 1.0 / hz } else { f64::INFINITY };
        let stats_period_s = if options.stats_log_interval_s > 0.0 {
            options.stats_log_interval_s
        } else {
            f64::INFINITY
        };
        Ok(Self {
            now_s: 0.0,
            unix_time_at_zero_s: options.unix_time_at_zero_s,
            clients,
            uplink,
            downlink,
            up: DirectionCounters::default(),
            down: DirectionCounters::default(),
            vehicle,
            vehicle_sysid,
            manual_accel_max_m_s2,
            compensate: options.compensate,
            compensator,
            setpoints: SetpointTracker::new(vehicle_sysid),
            use_setpoints: options.setpoints,
            home_msl_m: None,
            mission_setpoint: None,
            told_setpoint: None,
            mission_told: false,
            last_direct_setpoint_s: None,
            samples: SampleAssembler::default(),
            deferred_samples: Vec::new(),
            external_truth: None,
            verifier: options.signing_key.clone().map(SigningVerifier::new),
            signer: options.signing_key.map(|k| Signer::new(k, SIGNING_LINK_ID)),
            gateway_encoder: Encoder::new(vehicle_sysid, GATEWAY_COMPID),
            pilot,
            prediction_tick: Ticker::new(period(options.prediction_rate_hz), 0.0),
            link_status_tick: Ticker::new(period(options.link_status_rate_hz), 0.0),
            stats_log_tick: Ticker::new(stats_period_s, stats_period_s),
            predictions_emitted: 0,
            link_status_emitted: 0,
            shown: ShownErrorAcc::default(),
            transmits: VecDeque::new(),
            access,
            sample_gate: SampleGate::new(),
            stale_horizon_s,
            vehicle_tap: None,
            ground: GroundCounters::default(),
            log_ground_stations: options.log_ground_stations,
        })
    }

    /// Time only moves forward: a datagram stamped slightly before the last timer is taken now.
    fn advance_clock(&mut self, now_s: f64) -> f64 {
        if now_s > self.now_s {
            self.now_s = now_s;
        }
        self.now_s
    }

    fn unix_s(&self, now_s: f64) -> f64 {
        self.unix_time_at_zero_s + now_s
    }

    /// The vehicle's clock now.
    fn vehicle_time_s(&self, now_s: f64) -> f64 {
        match &self.vehicle {
            // The built-in vehicle's sim clock is the gateway clock, from its boot on.
            Vehicle::Builtin(ap) => now_s - ap.config().boot_time_s,
            Vehicle::External { clock, .. } => now_s + clock.offset_s().unwrap_or(0.0),
        }
    }

    /// A datagram from a ground station or the external vehicle.
    ///
    /// `received_s` is when the datagram arrived; it may lie just before releases the core has
    /// already made (the shell sends what is due before it hands over what came meanwhile), and
    /// the link delay counts from it.
    pub fn handle_datagram(&mut self, received_s: f64, from: Peer, datagram: &[u8]) {
        let now_s = self.advance_clock(received_s);
        let entry_s = received_s;
        match from {
            Peer::Gcs { endpoint, addr } => self.gcs_ingress(entry_s, endpoint, addr, datagram),
            Peer::Vehicle(addr) => {
                if let Vehicle::External { addr: known, .. } = &mut self.vehicle {
                    if *known != Some(addr) {
                        info!(vehicle = %addr, "vehicle heard");
                    }
                    *known = Some(addr);
                    self.vehicle_ingress(entry_s, datagram, Origin::Vehicle);
                } else {
                    debug!(%addr, "datagram for an external vehicle while the vehicle is built in");
                }
            }
        }
        // A zero-delay link releases at once.
        self.handle_timeout(now_s);
    }

    fn gcs_ingress(&mut self, now_s: f64, endpoint: usize, addr: SocketAddr, datagram: &[u8]) {
        self.up.datagrams_in += 1;
        // Counted as the ground tlog records them: every frame that arrived, admitted or not.
        self.ground.frames_received += count_frames(datagram);
        if !self.admit_gcs_datagram(endpoint, addr) {
            return;
        }
        let mut mav_id = None;
        for chunk in proto::split(datagram) {
            let frame = match chunk {
                Chunk::Frame(f) if !self.access.admit_frame(now_s, addr) => {
                    debug!(%addr, msgid = f.msgid(), "uplink frame over the client rate");
                    continue;
                }
                Chunk::Frame(f) => f,
                Chunk::Garbage(g) => {
                    self.up.garbage_bytes += g.len() as u64;
                    continue;
                }
                Chunk::Truncated(_) => {
                    self.up.truncated_frames += 1;
                    continue;
                }
            };
            match proto::check_crc(&frame) {
                CrcCheck::Invalid => {
                    self.up.crc_failures += 1;
                    continue;
                }
                CrcCheck::UnknownId => self.up.unknown_ids_forwarded += 1,
                CrcCheck::Valid => {}
            }
            mav_id.get_or_insert((frame.sysid(), frame.compid()));
            if let Some(verifier) = self.verifier.as_mut()
                && let Err(why) = verifier.verify(&frame, self.unix_time_at_zero_s + now_s)
            {
                self.up.signing_rejections += 1;
                debug!(%addr, msgid = frame.msgid(), %why, "uplink frame refused by signing");
                continue;
            }
            self.push_uplink(now_s, frame.bytes().to_vec(), Origin::Gcs);
        }
        let event = self.clients.heard(now_s, endpoint, addr, mav_id);
        match event.filter(|_| self.log_ground_stations) {
            Some(ClientEvent::Joined(a)) => info!(client = %a, endpoint, "ground station joined"),
            Some(ClientEvent::Moved { from, to }) => {
                info!(%from, %to, endpoint, "ground station changed port: followed")
            }
            _ => {}
        }
    }

    fn push_uplink(&mut self, now_s: f64, frame: Vec<u8>, tag: Origin) {
        if self.sheds(true, &frame) {
            return;
        }
        self.up.frames_in += 1;
        self.uplink.push(now_s, frame, tag);
        self.up.max_queue_len = self.up.max_queue_len.max(self.uplink.queue_len());
    }

    /// Frames from the vehicle enter the downlink (after the CRC check).
    fn vehicle_ingress(&mut self, now_s: f64, datagram: &[u8], tag: Origin) {
        self.down.datagrams_in += 1;
        for chunk in proto::split(datagram) {
            let frame = match chunk {
                Chunk::Frame(f) => f,
                Chunk::Garbage(g) => {
                    self.down.garbage_bytes += g.len() as u64;
                    continue;
                }
                Chunk::Truncated(_) => {
                    self.down.truncated_frames += 1;
                    continue;
                }
            };
            match proto::check_crc(&frame) {
                CrcCheck::Invalid => {
                    self.down.crc_failures += 1;
                    continue;
                }
                CrcCheck::UnknownId => self.down.unknown_ids_forwarded += 1,
                CrcCheck::Valid => self.observe_vehicle_clock(now_s, &frame),
            }
            if self.sheds(false, frame.bytes()) {
                continue;
            }
            self.down.frames_in += 1;
            if let Some(tap) = self.vehicle_tap.as_mut() {
                if tap.frames.len() < tap.capacity {
                    tap.frames.push_back((now_s, frame.bytes().to_vec()));
                } else {
                    tap.overflowed += 1;
                }
            }
            if let PushOutcome::Dropped(reason) =
                self.downlink.push(now_s, frame.bytes().to_vec(), tag)
            {
                debug!(?reason, "downlink frame dropped by the link");
            }
            self.down.max_queue_len = self.down.max_queue_len.max(self.downlink.queue_len());
        }
    }

    fn observe_vehicle_clock(&mut self, now_s: f64, frame: &FrameView) {
        let Vehicle::External { clock, .. } = &mut self.vehicle else {
            return;
        };
        let id = frame.msgid();
        // Every stamped stream, not one style's: a PX4-style vehicle sends neither
        // GLOBAL_POSITION_INT nor ATTITUDE.
        if !(clock.reads(id) || id == ucav::UCAV_STATE_DATA::ID) {
            return;
        }
        let Some(msg) = proto::decode(frame) else {
            return;
        };
        if let MavMessage::UCAV_STATE(_) = msg {
            // The truth channel of an instrumented vehicle: scoring only.
            self.external_truth = TruthSample::from_message(&msg);
            return;
        }
        clock.observe(now_s, self.unix_time_at_zero_s + now_s, &msg);
        let position = matches!(
            msg,
            MavMessage::GLOBAL_POSITION_INT(_) | MavMessage::ATTITUDE(_)
        );
        if position && frame.compid() == 1 {
            self.vehicle_sysid = frame.sysid();
            self.gateway_encoder.sysid = frame.sysid();
            self.setpoints.set_vehicle_sysid(frame.sysid());
        }
    }

    /// Runs everything due at `now_s`: the built-in vehicle, the pilot, link releases,
    /// emissions, client expiry.
    pub fn handle_timeout(&mut self, now_s: f64) {
        let now_s = self.advance_clock(now_s);
        // Releases first: they are what must leave on time; then what the vehicle and the
        // pilot produce now (released at once on a zero-delay link).
        self.release_due(now_s);
        self.run_builtin_vehicle(now_s);
        self.run_pilot(now_s);
        self.send_timesync(now_s);
        self.release_due(now_s);
        self.apply_deferred_samples();
        if self.prediction_tick.due(now_s) {
            self.emit_prediction(now_s);
        }
        if self.link_status_tick.due(now_s) {
            self.emit_link_status(now_s);
        }
        if self.stats_log_tick.due(now_s) {
            self.log_stats(now_s);
        }
        if self.clients.next_expiry_s().is_some_and(|t| t < now_s) {
            for event in self.clients.expire(now_s) {
                if let ClientEvent::Expired(a) = event
                    && self.log_ground_stations
                {
                    info!(client = %a, "ground station idle: expired");
                }
            }
        }
    }

    /// Releases the one frame due first at `now_s`, if any (the time-critical part of
    /// `handle_timeout`): the shell sends each before the next is processed.
    pub fn release_next(&mut self, now_s: f64) -> bool {
        let now_s = self.advance_clock(now_s);
        let up = self.uplink.next_release_s().filter(|t| *t <= now_s);
        let down = self.downlink.next_release_s().filter(|t| *t <= now_s);
        match (up, down) {
            (None, None) => return false,
            (Some(u), Some(d)) if d < u => self.release_downlink(now_s),
            (Some(_), _) => self.release_uplink(now_s),
            (None, Some(_)) => self.release_downlink(now_s),
        }
        true
    }

    /// Everything due on both directions, in release-time order.
    fn release_due(&mut self, now_s: f64) {
        while self.release_next(now_s) {}
    }

    fn run_builtin_vehicle(&mut self, now_s: f64) {
        let Vehicle::Builtin(ap) = &mut self.vehicle else {
            return;
        };
        if let Err(e) = ap.advance(now_s) {
            warn!(error = %e, "built-in vehicle stopped");
        }
        self.drain_builtin(now_s);
    }

    fn drain_builtin(&mut self, now_s: f64) {
        let mut frames = Vec::new();
        if let Vehicle::Builtin(ap) = &mut self.vehicle {
            while let Some(frame) = ap.poll_transmit() {
                frames.push(frame);
            }
        }
        for frame in frames {
            self.vehicle_ingress(now_s, &frame, Origin::Builtin);
        }
    }

    fn run_pilot(&mut self, now_s: f64) {
        let seen = self.compensator.newest().map(|s| s.state);
        let Some(pilot) = self.pilot.as_mut() else {
            return;
        };
        let signer = &mut self.signer;
        let unix_s = self.unix_time_at_zero_s + now_s;
        let frames = pilot.due_commands(
            now_s,
            self.vehicle_sysid,
            seen,
            |encoder, msg| match signer.as_mut() {
                Some(signer) => encoder.encode_signed(msg, signer, unix_s),
                None => encoder.encode(msg),
            },
        );
        for frame in frames {
            self.push_uplink(now_s, frame, Origin::Pilot);
        }
    }

    /// A TIMESYNC request up the link when one is due, answered as ArduPilot and PX4 do
    /// (tc1 = their clock, ts1 echoed), once the vehicle's address is known.
    fn send_timesync(&mut self, now_s: f64) {
        let Vehicle::External {
            addr: Some(_),
            clock,
        } = &mut self.vehicle
        else {
            return;
        };
        let Some(mut request) = clock.poll_request(now_s) else {
            return;
        };
        if let MavMessage::TIMESYNC(d) = &mut request {
            d.target_system = self.vehicle_sysid;
        }
        let frame = self.encode_gateway_message(now_s, &request);
        self.push_uplink(now_s, frame, Origin::Gateway);
    }

    /// How long an uplink frame takes beyond the gateway's own link (0 when it injects the
    /// delay), s.
    fn uplink_beyond_s(&self) -> f64 {
        match &self.vehicle {
            Vehicle::External { clock, .. } => clock.uplink_beyond_s(),
            Vehicle::Builtin(_) => 0.0,
        }
    }

    fn release_uplink(&mut self, now_s: f64) {
        let Some(released) = self.uplink.pop_due(now_s) else {
            return;
        };
        self.up.frames_out += 1;
        let Released {
            frame,
            requested_release_s,
            corrupted,
            ..
        } = released;
        if let Ok(view) = released_view(&frame, corrupted)
            && let Some(msg) = proto::decode(&view)
            && let Some(setpoint) = self.setpoints.on_uplink(&msg)
            && self.vehicle_flies(&msg)
        {
            // The vehicle starts using the setpoint when it arrives: now, or after the radio's
            // uplink delay the TIMESYNC exchange measured.
            let t = self.vehicle_time_s(requested_release_s) + self.uplink_beyond_s();
            if self.give_setpoint(t, setpoint.vertical) {
                self.mission_told = false;
            }
        }
        match &mut self.vehicle {
            Vehicle::Builtin(ap) => {
                ap.handle_frame(now_s, &frame);
                self.drain_builtin(now_s);
            }
            Vehicle::External {
                addr: Some(addr), ..
            } => {
                let dest = Peer::Vehicle(*addr);
                self.transmits.push_back(Transmit {
                    dest,
                    bytes: frame,
                    requested_s: requested_release_s,
                    vehicle_sysid: self.vehicle_sysid,
                });
            }
            Vehicle::External { addr: None, .. } => {
                debug!("uplink frame dropped: the vehicle has not been heard yet");
            }
        }
    }

    fn release_downlink(&mut self, now_s: f64) {
        let Some(released) = self.downlink.pop_due(now_s) else {
            return;
        };
        let requested_s = released.requested_release_s;
        self.follow_vehicle_modes(&released);
        let bytes = self.process_downlink(now_s, released);
        self.down.frames_out += 1;
        self.send_to_clients(bytes, requested_s);
    }

    /// Feeds the predictor with a released downlink frame and rewrites it when compensating.
    fn process_downlink(&mut self, now_s: f64, released: Released<Origin>) -> Vec<u8> {
        let Released {
            frame,
            tag,
            corrupted,
            ..
        } = released;
        let Ok(view) = released_view(&frame, corrupted) else {
            return frame;
        };
        match proto::check_crc(&view) {
            CrcCheck::Invalid => {
                // Corrupted by the emulated link: the ground station sees the CRC failure.
                self.down.corrupted_released += 1;
                return frame;
            }
            CrcCheck::UnknownId => return frame,
            CrcCheck::Valid => {}
        }
        let msgid = view.msgid();
        if imu::is_imu_input(msgid) {
            // Sent as it is: the predictor learns from it after the send, before it is next
            // asked (the release of the frames behind it is not held up by its update).
            let at_s = self.predictor_time_s(now_s);
            self.deferred_samples.push((at_s, frame.clone()));
        } else if rewrite::is_vertical_message(msgid)
            && let Some(msg) = proto::decode(&view)
        {
            self.predictors_at(now_s);
            self.observe(&msg);
            if let Some(bytes) = self.rewrite(now_s, &view, &msg) {
                return bytes;
            }
        }
        self.sign_builtin(now_s, &view, tag).unwrap_or(frame)
    }

    /// Whether the vehicle follows the setpoint `msg` carries: the built-in one flies only its
    /// pilot commands (docs/design.md, "MAVLink"); an external vehicle is taken to fly them all.
    fn vehicle_flies(&self, msg: &MavMessage) -> bool {
        match self.vehicle {
            Vehicle::Builtin(_) => matches!(
                msg,
                MavMessage::UCAV_ACCEL_COMMAND(_)
                    | MavMessage::SET_POSITION_TARGET_LOCAL_NED(_)
                    | MavMessage::MANUAL_CONTROL(_)
            ),
            Vehicle::External { .. } => true,
        }
    }

    /// A setpoint in force at the vehicle from `t_s` (vehicle clock), to the predictors; true if
    /// they were told it.
    fn give_setpoint(&mut self, t_s: f64, vertical: VerticalSetpoint) -> bool {
        // An attitude target sent beside a position, velocity or acceleration target (a bank
        // for a turn) does not replace it: the vehicle flies the other one vertically.
        if matches!(
            vertical,
            VerticalSetpoint::Pitch(_) | VerticalSetpoint::Thrust(_)
        ) {
            if self
                .last_direct_setpoint_s
                .is_some_and(|last| t_s - last < ATTITUDE_BESIDE_S)
            {
                return false;
            }
        } else {
            self.last_direct_setpoint_s = Some(t_s);
        }
        let refs = AltitudeReferences {
            home_msl_m: self.home_msl_m,
            local_origin_msl_m: self.samples.local_origin_m(),
        };
        let builtin_manual =
            matches!(self.vehicle, Vehicle::Builtin(_)).then_some(self.manual_accel_max_m_s2);
        if self.use_setpoints
            && let Some(setpoint) = predictor_setpoint(vertical, &refs, builtin_manual)
        {
            self.predictors_at(self.now_s);
            self.compensator.on_setpoint(t_s, setpoint);
            self.told_setpoint = Some((t_s, setpoint));
            return true;
        }
        false
    }

    /// The mission's altitude no longer holds from `t_s` (its end, AUTO left, the mission
    /// cleared): the vehicle flies on by its own choice (loiter, return, sticks the gateway does
    /// not see), so the predictors are told no setpoint, u = 0, and predict from its own
    /// motion (docs/design.md, "Estimation").
    fn end_mission_setpoint(&mut self, t_s: f64) {
        self.mission_told = false;
        self.told_setpoint = None;
        self.predictors_at(self.now_s);
        self.compensator.on_setpoint(t_s, Setpoint::Accel(0.0));
    }

    /// The setpoint the predictors were last told and from when (vehicle clock, s); None before
    /// any and once a mission's altitude ended.
    pub fn told_setpoint(&self) -> Option<(f64, Setpoint)> {
        self.told_setpoint
    }

    /// The vehicle's type, mode and mission as the ground learns them; in AUTO, a new mission
    /// item's altitude is a setpoint from when the vehicle sent the news.
    fn follow_vehicle_modes(&mut self, released: &Released<Origin>) {
        let Ok(view) = released_view(&released.frame, released.corrupted) else {
            return;
        };
        let id = view.msgid();
        if !(id == ucav::HEARTBEAT_DATA::ID
            || id == ucav::MISSION_CURRENT_DATA::ID
            || id == ucav::MISSION_ACK_DATA::ID
            || id == ucav::MISSION_COUNT_DATA::ID
            || id == ucav::MISSION_ITEM_INT_DATA::ID
            || id == ucav::MISSION_ITEM_REACHED_DATA::ID)
        {
            return;
        }
        let Some(msg) = proto::decode(&view) else {
            return;
        };
        self.setpoints.on_downlink(view.sysid(), &msg);
        let mission = self.setpoints.mission_setpoint().map(|s| s.vertical);
        if mission != self.mission_setpoint {
            self.mission_setpoint = mission;
            let t = self.vehicle_time_s(released.entered_s);
            match mission {
                Some(vertical) if self.give_setpoint(t, vertical) => self.mission_told = true,
                None if self.mission_told => self.end_mission_setpoint(t),
                _ => {}
            }
        }
    }

    /// What a released downlink message tells the predictor.
    fn observe(&mut self, msg: &MavMessage) {
        if let MavMessage::GLOBAL_POSITION_INT(d) = msg {
            let home_m = (f64::from(d.alt) - f64::from(d.relative_alt)) * 1e-3;
            self.home_msl_m = Some(home_m).filter(|h| h.is_finite());
        }
        let Some(sample) = self.samples.sample(msg) else {
            return;
        };
        if !self.admit_sample(&sample) {
            return;
        }
        if sample.altitude_step {
            // A new altitude reference (a GPS fix, an origin reset): a model of the old one
            // would predict a climb that never happened.
            info!(
                time_s = sample.time_s,
                "altitude reference stepped: prediction restarts"
            );
            self.compensator.restart();
        }
        if let Err(e) = self.compensator.on_sample(sample) {
            warn!(error = %e, "predictor failed");
        }
    }

    /// Brings the predictors to gateway time `now_s`, before what arrives then is given: the
    /// frames deferred so far, then their own answers up to it.
    fn predictors_at(&mut self, now_s: f64) {
        self.apply_deferred_samples();
        self.compensator.advance(self.predictor_time_s(now_s));
    }

    /// Feeds the predictor the frames released (and sent) since it was last asked, in order.
    fn apply_deferred_samples(&mut self) {
        for (at_s, frame) in std::mem::take(&mut self.deferred_samples) {
            if let Ok(view) = FrameView::new(&frame)
                && let Some(msg) = proto::decode(&view)
            {
                self.compensator.advance(at_s);
                self.observe(&msg);
            }
        }
    }

    /// The frame with the predicted present state, or `None` to send it as it is.
    fn rewrite(&mut self, now_s: f64, view: &FrameView, msg: &MavMessage) -> Option<Vec<u8>> {
        let vehicle_now = self.vehicle_time_s(now_s);
        let predicted = self
            .compensator
            .predict(self.held_at_horizon(vehicle_now))?;
        if let MavMessage::GLOBAL_POSITION_INT(d) = msg
            && now_s >= SCORE_FROM_S
            && let Some(truth) = self.truth()
        {
            let truth = truth.carried_to(vehicle_now);
            let raw = (f64::from(d.alt) * 1e-3, -f64::from(d.vz) * 1e-2);
            let shown = if self.compensate {
                (predicted.altitude_m, predicted.climb_m_s)
            } else {
                raw
            };
            self.shown.add(raw, shown, &truth);
        }
        if !self.compensate {
            return None;
        }
        // A field in another frame than the prediction's (its vehicle has just moved its
        // reference) would be moved by the frames' difference: it goes as it is.
        if let (Some(own_m), Some(newest)) = (
            self.samples.altitude_in_sample_frame_m(msg),
            self.compensator.newest(),
        ) && is_altitude_step(
            own_m,
            newest.state.climb_m_s,
            vehicle_now - newest.time_s,
            predicted.altitude_m,
        ) {
            self.samples.count_off_frame();
            return None;
        }
        let target = VerticalTarget {
            altitude_m: predicted.altitude_m,
            climb_m_s: predicted.climb_m_s,
            conventions: self.samples.conventions(),
        };
        let unix = self.unix_s(now_s);
        let out = rewrite::rewrite_vertical(view, &target, self.signer.as_mut().map(|s| (s, unix)));
        if out.is_some() {
            self.down.frames_rewritten += 1;
        }
        out
    }

    /// The built-in vehicle is part of the gateway: with a key, what it sends is signed.
    fn sign_builtin(&mut self, now_s: f64, view: &FrameView, tag: Origin) -> Option<Vec<u8>> {
        if tag != Origin::Builtin || view.is_signed() {
            return None;
        }
        let unix = self.unix_s(now_s);
        self.signer.as_mut()?.sign(view, unix).ok()
    }

    fn send_to_clients(&mut self, bytes: Vec<u8>, requested_s: f64) {
        let clients = self.clients.clients();
        let Some((last, rest)) = clients.split_last() else {
            return;
        };
        // As the ground tlog splits it: a frame the link corrupted may split differently.
        self.ground.frames_sent += count_frames(&bytes);
        for c in rest {
            self.transmits.push_back(Transmit {
                dest: Peer::Gcs {
                    endpoint: c.endpoint,
                    addr: c.addr,
                },
                bytes: bytes.clone(),
                requested_s,
                vehicle_sysid: self.vehicle_sysid,
            });
        }
        self.transmits.push_back(Transmit {
            dest: Peer::Gcs {
                endpoint: last.endpoint,
                addr: last.addr,
            },
            bytes,
            requested_s,
            vehicle_sysid: self.vehicle_sysid,
        });
    }

    fn encode_gateway_message(&mut self, now_s: f64, msg: &MavMessage) -> Vec<u8> {
        let unix = self.unix_s(now_s);
        match self.signer.as_mut() {
            Some(signer) => self.gateway_encoder.encode_signed(msg, signer, unix),
            None => self.gateway_encoder.encode(msg),
        }
    }

    /// One UCAV_PREDICTION per predictor run (the shown one first).
    fn emit_prediction(&mut self, now_s: f64) {
        self.apply_deferred_samples();
        let vehicle_now = self.vehicle_time_s(now_s);
        let Some(newest) = self.compensator.newest() else {
            return;
        };
        let at_s = self.held_at_horizon(vehicle_now);
        let age_s = vehicle_now - newest.time_s;
        let Sample { state: delayed, .. } = newest;
        for index in 0.. {
            let Some(kind) = self.compensator.slot_kind(index) else {
                break;
            };
            let Some(predicted) = self.compensator.predict_slot(index, at_s) else {
                continue;
            };
            let mut flags = 0u8;
            if age_s > self.stale_horizon_s {
                flags |= ucav::UcavPredictionFlags::UCAV_PREDICTION_FLAGS_STALE.bits();
            }
            if index == 0 && self.compensator.fallback() {
                flags |= ucav::UcavPredictionFlags::UCAV_PREDICTION_FLAGS_FALLBACK.bits();
            }
            let msg = MavMessage::UCAV_PREDICTION(ucav::UCAV_PREDICTION_DATA {
                time_usec: (now_s.max(0.0) * 1e6) as u64,
                delayed_altitude_m: delayed.altitude_m as f32,
                delayed_climb_m_s: delayed.climb_m_s as f32,
                delayed_accel_m_s2: delayed.accel_m_s2 as f32,
                predicted_altitude_m: predicted.altitude_m as f32,
                predicted_climb_m_s: predicted.climb_m_s as f32,
                predicted_accel_m_s2: predicted.accel_m_s2 as f32,
                sample_age_s: age_s as f32,
                target_system: self.vehicle_sysid,
                predictor: predictor_enum(kind),
                flags: ucav::UcavPredictionFlags::from_bits_truncate(flags),
            });
            let bytes = self.encode_gateway_message(now_s, &msg);
            self.predictions_emitted += 1;
            self.send_to_clients(bytes, now_s);
        }
    }

    fn emit_link_status(&mut self, now_s: f64) {
        let up = self.uplink.stats();
        let down = self.downlink.stats();
        let loss_pct = |lost: u64, total: u64| {
            if total == 0 {
                0.0
            } else {
                100.0 * lost as f32 / total as f32
            }
        };
        let horizon_s = self.stale_horizon_s;
        let stale = self
            .compensator
            .newest()
            .is_none_or(|n| self.vehicle_time_s(now_s) - n.time_s > horizon_s);
        let age = self.sample_age_report(now_s);
        let msg = MavMessage::UCAV_LINK_STATUS(ucav::UCAV_LINK_STATUS_DATA {
            time_usec: (now_s.max(0.0) * 1e6) as u64,
            uplink_delay_s: self.uplink.current_delay_s(now_s) as f32,
            downlink_delay_s: self.downlink.current_delay_s(now_s) as f32,
            uplink_loss: loss_pct(up.dropped.loss, up.frames_in),
            downlink_loss: loss_pct(down.dropped.loss, down.frames_in),
            uplink_frames: self.up.frames_in as u32,
            downlink_frames: self.down.frames_in as u32,
            dropped_frames: (up.dropped.total() + down.dropped.total()) as u32,
            crc_errors: (self.up.crc_failures + self.down.crc_failures) as u32,
            signing_rejections: self.up.signing_rejections as u32,
            uplink_queue: self.uplink.queue_len().min(u16::MAX as usize) as u16,
            downlink_queue: self.downlink.queue_len().min(u16::MAX as usize) as u16,
            stale: u8::from(stale),
            delay_source: age.source.to_dialect(),
            est_downlink_delay_s: age.downlink_delay_s.unwrap_or(f64::NAN) as f32,
            est_uplink_delay_s: age.uplink_delay_s.unwrap_or(f64::NAN) as f32,
            delay_error_s: age.error_bound_s.unwrap_or(f64::NAN) as f32,
        });
        let bytes = self.encode_gateway_message(now_s, &msg);
        self.link_status_emitted += 1;
        self.send_to_clients(bytes, now_s);
    }

    fn log_stats(&self, now_s: f64) {
        for (name, counters, dir) in [
            ("uplink", &self.up, &self.uplink),
            ("downlink", &self.down, &self.downlink),
        ] {
            let s = dir.stats();
            let delay = s.delay.summary();
            info!(
                t_s = format_args!("{now_s:.1}"),
                vehicle = self.vehicle_sysid,
                direction = name,
                frames_in = counters.frames_in,
                frames_out = counters.frames_out,
                lost = s.dropped.loss,
                crc_failures = counters.crc_failures,
                unknown_ids = counters.unknown_ids_forwarded,
                signing_rejections = counters.signing_rejections,
                queue = dir.queue_len(),
                delay_p50_ms = format_args!("{:.1}", delay.p50_s * 1e3),
                delay_p99_ms = format_args!("{:.1}", delay.p99_s * 1e3),
                "link statistics"
            );
        }
        let age = self.sample_age_report(now_s);
        if age.source != DelaySource::Injected {
            let ms = |s: Option<f64>| s.map(|s| format!("{:.1}", s * 1e3));
            info!(
                source = ?age.source,
                downlink_delay_ms = ?ms(age.downlink_delay_s),
                uplink_delay_ms = ?ms(age.uplink_delay_s),
                error_bound_ms = ?ms(age.error_bound_s),
                "delays estimated from the vehicle's clocks"
            );
        }
        if let Some(e) = self.shown.report() {
            info!(
                compensate = self.compensate,
                shown_altitude_rms_m = format_args!("{:.3}", e.compensated_altitude_rms_m),
                delayed_altitude_rms_m = format_args!("{:.3}", e.delayed_altitude_rms_m),
                shown_climb_rms_m_s = format_args!("{:.3}", e.compensated_climb_rms_m_s),
                delayed_climb_rms_m_s = format_args!("{:.3}", e.delayed_climb_rms_m_s),
                "GLOBAL_POSITION_INT as shown vs the built-in vehicle's truth"
            );
        }
    }

    /// The next datagram to send, if any.
    pub fn poll_transmit(&mut self) -> Option<Transmit> {
        self.transmits.pop_front()
    }

    /// Keeps the vehicle's frames as they reach the gateway (before the link) for
    /// [`poll_vehicle_frame`](Self::poll_vehicle_frame), at most `capacity` undrained.
    pub fn enable_vehicle_tap(&mut self, capacity: usize) {
        self.vehicle_tap = Some(VehicleTap {
            frames: VecDeque::new(),
            capacity,
            overflowed: 0,
        });
    }

    /// The next vehicle frame (gateway time it arrived, raw bytes) the tap holds.
    pub fn poll_vehicle_frame(&mut self) -> Option<(f64, Vec<u8>)> {
        self.vehicle_tap.as_mut()?.frames.pop_front()
    }

    /// When `handle_timeout` must next be called (gateway clock).
    pub fn next_deadline_s(&self) -> Option<f64> {
        let builtin = match &self.vehicle {
            Vehicle::Builtin(ap) => Some(ap.next_deadline_s()).filter(|t| t.is_finite()),
            Vehicle::External { .. } => None,
        };
        [
            builtin,
            self.uplink.next_release_s(),
            self.downlink.next_release_s(),
            self.pilot.as_ref().map(Pilot::next_s),
            self.timesync_due_s(),
            Some(self.prediction_tick.next_s),
            Some(self.link_status_tick.next_s),
            Some(self.stats_log_tick.next_s),
            self.clients.next_expiry_s(),
        ]
        .into_iter()
        .flatten()
        .filter(|t| t.is_finite())
        .min_by(f64::total_cmp)
    }

    /// When the next TIMESYNC request is due, once there is a vehicle to send it to.
    fn timesync_due_s(&self) -> Option<f64> {
        match &self.vehicle {
            Vehicle::External {
                addr: Some(_),
                clock,
            } => clock.poll_timeout().map(|t| t.max(self.now_s)),
            _ => None,
        }
    }

    /// When the next frame is due out of either link direction (gateway clock).
    pub fn next_release_s(&self) -> Option<f64> {
        match (self.uplink.next_release_s(), self.downlink.next_release_s()) {
            (Some(u), Some(d)) => Some(u.min(d)),
            (u, d) => u.or(d),
        }
    }

    /// The vehicle's MAVLink system id (the built-in one's, or the one the external vehicle
    /// speaks with).
    pub fn vehicle_sysid(&self) -> u8 {
        self.vehicle_sysid
    }

    /// The injected-delay histograms of the uplink and the downlink (a formation merges them).
    pub fn delay_histograms(&self) -> (&DelayHistogram, &DelayHistogram) {
        (&self.uplink.stats().delay, &self.downlink.stats().delay)
    }

    /// The ground-station peers served now.
    pub fn clients(&self) -> &ClientTable {
        &self.clients
    }

    /// The built-in vehicle's true state, when the vehicle is built in.
    pub fn builtin_truth(&self) -> Option<crate::sim::VehicleState> {
        match &self.vehicle {
            Vehicle::Builtin(ap) => Some(ap.truth()),
            Vehicle::External { .. } => None,
        }
    }

    /// The vehicle's true vertical state, from the vehicle side (the built-in vehicle's
    /// simulator, or an external vehicle's UCAV_STATE): scoring only, never the predictor's.
    pub fn truth(&self) -> Option<TruthSample> {
        match &self.vehicle {
            Vehicle::Builtin(ap) => {
                let s = ap.truth();
                Some(TruthSample {
                    time_s: s.time_s,
                    state: VerticalState {
                        altitude_m: s.altitude_m,
                        climb_m_s: s.climb_m_s,
                        accel_m_s2: s.accel_m_s2,
                    },
                })
            }
            Vehicle::External { .. } => self.external_truth,
        }
    }

    /// Why the built-in vehicle stopped (it left the flight envelope), if it did.
    pub fn builtin_failure(&self) -> Option<String> {
        match &self.vehicle {
            Vehicle::Builtin(ap) => ap.failure().map(str::to_string),
            Vehicle::External { .. } => None,
        }
    }

    /// The acceleration command the built-in vehicle flies now (its truth side).
    pub fn builtin_command_m_s2(&self) -> Option<f64> {
        match &self.vehicle {
            Vehicle::Builtin(ap) => Some(ap.applied_command_m_s2()),
            Vehicle::External { .. } => None,
        }
    }

    /// The vehicle's clock at gateway time `now_s` (what predictions are made for).
    pub fn vehicle_now_s(&self, now_s: f64) -> f64 {
        self.vehicle_time_s(now_s)
    }

    /// Which telemetry the samples came from.
    pub fn sample_sources(&self) -> SampleSourceReport {
        self.samples.report()
    }

    /// The telemetry sample assembly: which source the predictor reads, and its frames.
    pub fn samples(&self) -> &SampleAssembler {
        &self.samples
    }

    /// Predictor restarts after a non-finite answer.
    pub fn predictor_restarts(&self) -> u64 {
        self.compensator.restarts()
    }

    /// How sample ages are known, and the delays (injected or estimated) now.
    pub fn sample_age_report(&self, now_s: f64) -> SampleAgeReport {
        let (source, estimate, requests) = match &self.vehicle {
            Vehicle::Builtin(_) => (DelaySource::Injected, None, 0),
            Vehicle::External { clock, .. } => {
                (clock.source(), clock.estimate(), clock.requests_sent())
            }
        };
        let (downlink_delay_s, uplink_delay_s, error_bound_s) = match (source, estimate) {
            (DelaySource::Injected, _) => (
                Some(self.downlink.current_delay_s(now_s)),
                Some(self.uplink.current_delay_s(now_s)),
                Some(0.0),
            ),
            (_, Some(e)) => (
                Some(e.downlink_delay_s),
                e.uplink_delay_s,
                Some(e.error_bound_s),
            ),
            (_, None) => (None, None, None),
        };
        SampleAgeReport {
            source,
            downlink_delay_s,
            uplink_delay_s,
            error_bound_s,
            reads_low_by_minimum_delay: estimate
                .is_some_and(|e| e.method == ClockMethod::MinFilter),
            timesync_requests_sent: requests,
        }
    }

    /// The statistics so far; `release_error` is the shell's to fill.
    pub fn report(&self) -> GatewayReport {
        let direction = |c: &DirectionCounters, d: &Direction<Origin>| {
            let s = d.stats();
            DirectionReport {
                datagrams_in: c.datagrams_in,
                frames_in: c.frames_in,
                frames_out: c.frames_out,
                dropped_by_loss: s.dropped.loss,
                dropped_other: s.dropped.queue_full + s.dropped.rate,
                dropped_queue_full: s.dropped.queue_full,
                corrupted: s.corrupted,
                duplicated: s.duplicated,
                crc_failures: c.crc_failures,
                unknown_ids_forwarded: c.unknown_ids_forwarded,
                garbage_bytes: c.garbage_bytes,
                truncated_frames: c.truncated_frames,
                signing_rejections: c.signing_rejections,
                frames_rewritten: c.frames_rewritten,
                queue_len: d.queue_len(),
                max_queue_len: c.max_queue_len.max(s.queue_peak),
                delay: s.delay.summary(),
            }
        };
        GatewayReport {
            elapsed_s: self.now_s,
            link_clock_start_unix_s: self.unix_time_at_zero_s,
            uplink: direction(&self.up, &self.uplink),
            downlink: direction(&self.down, &self.downlink),
            release_error: None,
            timer_wake_error: None,
            send_failures: 0,
            ingress_dropped_datagrams: 0,
            access: self.access.report,
            clients: self.clients.clients().len(),
            predictor: self.compensator.kind().name().to_string(),
            compensate: self.compensate,
            predictions_emitted: self.predictions_emitted,
            link_status_emitted: self.link_status_emitted,
            pilot_commands_sent: self.pilot.as_ref().map_or(0, Pilot::commands_sent),
            shown_error: self.shown.report(),
            sample_age: self.sample_age_report(self.now_s),
            ground: GroundCounters {
                vehicle_tap_overflowed: self.vehicle_tap.as_ref().map_or(0, |t| t.overflowed),
                ..self.ground
            },
            unroutable_frames: 0,
            vehicles: Vec::new(),
        }
    }
}

/// Access control and telemetry sanity (the policies live in `access`).
impl GatewayCore {
    /// The allow-list and the client-table bound, before a ground station's datagram is read.
    fn admit_gcs_datagram(&mut self, endpoint: usize, addr: SocketAddr) -> bool {
        if !self.access.admit_datagram(endpoint, addr) {
            debug!(%addr, "datagram from outside the allow-list refused");
            return false;
        }
        let clients = self.clients.clients();
        let known = clients
            .iter()
            .any(|c| c.endpoint == endpoint && c.addr == addr);
        let learned = clients.iter().filter(|c| !c.fixed).count();
        if !known && !self.access.admit_new_client(learned) {
            debug!(%addr, "client table full: new ground station refused");
            return false;
        }
        true
    }

    /// A telemetry sample passes the sanity gate, or is counted and kept from the predictor.
    fn admit_sample(&mut self, sample: &Sample) -> bool {
        if let Some(jump) = self
            .sample_gate
            .accept(self.now_s, sample.time_s, &sample.state)
        {
            if jump.restarts() {
                info!(
                    ?jump,
                    time_s = sample.time_s,
                    "vehicle clock jumped: prediction restarts"
                );
                self.compensator.restart();
                self.samples.restart();
            }
            return true;
        }
        self.access.report.rejected_samples += 1;
        debug!(time_s = sample.time_s, state = ?sample.state, "absurd telemetry sample rejected");
        false
    }

    /// The predictors' clock at gateway time `now_s`: the vehicle's, held at the stale horizon
    /// (what they are asked for, and how far their own answers go).
    fn predictor_time_s(&self, now_s: f64) -> f64 {
        self.held_at_horizon(self.vehicle_time_s(now_s))
    }

    /// The time to predict for: no further than the stale horizon past the newest sample
    /// (a silent vehicle is held, not extrapolated without end).
    fn held_at_horizon(&self, vehicle_now_s: f64) -> f64 {
        self.compensator.newest().map_or(vehicle_now_s, |n| {
            vehicle_now_s.min(n.time_s + self.stale_horizon_s)
        })
    }

    /// Whether `frame` is shed at the door of the (nearly full) uplink or downlink queue.
    fn sheds(&mut self, uplink: bool, frame: &[u8]) -> bool {
        let direction = if uplink { &self.uplink } else { &self.downlink };
        let msgid = FrameView::new(frame).ok().map(|v| v.msgid());
        if !access::sheds(direction.queue_len(), direction.queue_limit(), msgid) {
            return false;
        }
        self.access.report.load_shed_frames += 1;
        true
    }

    /// What access control and the sanity gate refused so far.
    pub fn access_report(&self) -> AccessReport {
        self.access.report
    }
}

/// The frames `proto::split` finds in a datagram, whatever their CRC (as a tlog records them).
/// A periodic duty of the core (UCAV_PREDICTION, UCAV_LINK_STATUS, the statistics log): due
/// at `next_s`, then every `period_s`, without bunching up after a gap ([`next_tick`]).
struct Ticker {
    period_s: f64,
    next_s: f64,
}

impl Ticker {
    fn new(period_s: f64, first_s: f64) -> Self {
        Self {
            period_s,
            next_s: first_s,
        }
    }

    /// Whether the duty is due at `now_s`; when it is, the next one is scheduled.
    fn due(&mut self, now_s: f64) -> bool {
        if now_s < self.next_s {
            return false;
        }
        self.next_s = next_tick(self.next_s, self.period_s, now_s);
        true
    }
}

/// A view of a frame the link released. Only CRC-valid frames and frames of unknown ids enter
/// either direction (`vehicle_ingress`, `gcs_ingress`; the gateway's own are encoded here), so
/// unless the link corrupted it the check made at the door holds and is not repeated.
fn released_view(frame: &[u8], corrupted: bool) -> Result<FrameView<'_>, proto::FrameError> {
    if corrupted {
        FrameView::new(frame)
    } else {
        FrameView::checked_before(frame)
    }
}

fn count_frames(datagram: &[u8]) -> u64 {
    proto::split(datagram)
        .filter(|c| matches!(c, Chunk::Frame(_)))
        .count() as u64
}

/// The dialect's UCAV_PREDICTOR value of a predictor (its `id()`).
fn predictor_enum(kind: PredictorKind) -> ucav::UcavPredictor {
    use ucav::UcavPredictor as P;
    [
        P::UCAV_PREDICTOR_NONE,
        P::UCAV_PREDICTOR_CV,
        P::UCAV_PREDICTOR_CA,
        P::UCAV_PREDICTOR_SMITH,
        P::UCAV_PREDICTOR_ADAPTIVE_SMITH,
        P::UCAV_PREDICTOR_RBF,
        P::UCAV_PREDICTOR_PAPER,
        P::UCAV_PREDICTOR_LEARNED,
    ]
    .into_iter()
    .find(|p| *p as u8 == kind.id())
    .unwrap_or(P::UCAV_PREDICTOR_NONE)
}

#[cfg(test)]
mod tests {
    use super::super::stats::ShownError;
    use super::*;
    use crate::proto::signing::SigningKey;

    const VEHICLE: &str = "127.0.0.1:5760";
    const GCS_OUT: &str = "127.0.0.1:14550";
    const UNIX_ZERO_S: f64 = 1.7e9;

    fn addr(s: &str) -> SocketAddr {
        s.parse().unwrap()
    }

    fn constant_link(up_s: f64, down_s: f64) -> LinkProfile {
        let text = format!(
            "[link]\nname = \"test\"\n[uplink]\ndelay = {{ kind = \"constant\", delay_s = {up_s} }}\n\
             [downlink]\ndelay = {{ kind = \"constant\", delay_s = {down_s} }}\n"
        );
        LinkProfile::from_toml_str(&text, "test link", None).unwrap()
    }

    /// An external vehicle at a fixed address, one fixed GCS (`udpout:`) and one `udpin:`.
    fn external_core(link: LinkProfile, key: Option<SigningKey>) -> GatewayCore {
        let mut o = CoreOptions::new(
            vec![
                UdpEndpoint::Out(addr(GCS_OUT)),
                UdpEndpoint::In(addr("127.0.0.1:14551")),
            ],
            VehicleSetup::External {
                fixed: Some(addr(VEHICLE)),
            },
            link,
        );
        o.signing_key = key;
        o.unix_time_at_zero_s = UNIX_ZERO_S;
        GatewayCore::new(o).unwrap()
    }

    fn builtin_core(link: &str, compensate: bool) -> GatewayCore {
        let mut o = CoreOptions::new(
            vec![UdpEndpoint::Out(addr(GCS_OUT))],
            VehicleSetup::Builtin(Box::new(builtin_vehicle("ucav-a", UNIX_ZERO_S).unwrap())),
            LinkProfile::load(link).unwrap(),
        );
        o.pilot = PilotPlan::Live(crate::sim::Scenario::load("paper").unwrap());
        o.compensate = compensate;
        GatewayCore::new(o).unwrap()
    }

    /// Runs the fake clock from deadline to deadline up to `until_s`, collecting transmits.
    fn run_until(core: &mut GatewayCore, until_s: f64, out: &mut Vec<Transmit>) {
        let mut last = f64::NEG_INFINITY;
        let mut repeats = 0;
        while let Some(t) = core.next_deadline_s() {
            if t > until_s {
                break;
            }
            repeats = if t <= last { repeats + 1 } else { 0 };
            assert!(repeats < 10_000, "deadline stuck at {t}");
            last = t;
            core.handle_timeout(t);
            out.extend(std::iter::from_fn(|| core.poll_transmit()));
        }
    }

    fn drain(core: &mut GatewayCore) -> Vec<Transmit> {
        std::iter::from_fn(|| core.poll_transmit()).collect()
    }

    fn heartbeat(enc: &mut Encoder) -> Vec<u8> {
        enc.encode(&MavMessage::HEARTBEAT(ucav::HEARTBEAT_DATA::default()))
    }

    fn accel_command(u: f32) -> MavMessage {
        MavMessage::UCAV_ACCEL_COMMAND(ucav::UCAV_ACCEL_COMMAND_DATA {
            time_usec: 0,
            accel_cmd_m_s2: u,
            target_system: 1,
            target_component: 1,
        })
    }

    /// Frames to `dest` that came from component `compid` (the gateway's own are 240).
    fn frames_to(out: &[Transmit], dest: Peer, compid: u8) -> Vec<Vec<u8>> {
        out.iter()
            .filter(|t| t.dest == dest)
            .filter(|t| FrameView::new(&t.bytes).is_ok_and(|f| f.compid() == compid))
            .map(|t| t.bytes.clone())
            .collect()
    }

    fn gcs_out() -> Peer {
        Peer::Gcs {
            endpoint: 0,
            addr: addr(GCS_OUT),
        }
    }

    /// UCAV_PREDICTION names the predictor that made it: the default `learned` first, then
    /// each compared one (it once reported `learned` as NONE).
    #[test]
    fn each_prediction_names_its_predictor() {
        let mut o = CoreOptions::new(
            vec![UdpEndpoint::Out(addr(GCS_OUT))],
            VehicleSetup::Builtin(Box::new(builtin_vehicle("ucav-a", UNIX_ZERO_S).unwrap())),
            LinkProfile::load("paper").unwrap(),
        );
        o.compare = vec![PredictorKind::Cv];
        let mut core = GatewayCore::new(o).unwrap();
        let mut out = Vec::new();
        run_until(&mut core, 3.0, &mut out);
        let named: Vec<ucav::UcavPredictor> = frames_to(&out, gcs_out(), GATEWAY_COMPID)
            .iter()
            .filter_map(|f| match proto::decode(&FrameView::new(f).unwrap()) {
                Some(MavMessage::UCAV_PREDICTION(p)) => Some(p.predictor),
                _ => None,
            })
            .collect();
        assert!(named.len() >= 20, "{}", named.len());
        assert_eq!(named[0], ucav::UcavPredictor::UCAV_PREDICTOR_LEARNED);
        assert_eq!(named[1], ucav::UcavPredictor::UCAV_PREDICTOR_CV);
        let learned = named
            .iter()
            .filter(|p| **p == ucav::UcavPredictor::UCAV_PREDICTOR_LEARNED)
            .count();
        assert_eq!(2 * learned, named.len());
    }

    #[test]
    fn downlink_released_fifo_at_entry_plus_delay() {
        let delay_s = 0.05;
        let mut core = external_core(constant_link(0.0, delay_s), None);
        let mut enc = Encoder::new(1, 1);
        let mut out = Vec::new();
        let mut sent = Vec::new();
        for k in 0..100 {
            let t = 0.013 + k as f64 * 0.007; // several frames in flight at once
            run_until(&mut core, t, &mut out);
            let frame = heartbeat(&mut enc);
            sent.push((t, frame.clone()));
            core.handle_datagram(t, Peer::Vehicle(addr(VEHICLE)), &frame);
            out.extend(drain(&mut core));
        }
        run_until(&mut core, 10.0, &mut out);
        let released: Vec<&Transmit> = out
            .iter()
            .filter(|t| t.dest == gcs_out())
            .filter(|t| FrameView::new(&t.bytes).is_ok_and(|f| f.compid() == 1))
            .collect();
        assert_eq!(released.len(), sent.len());
        for ((t_in, frame), tx) in sent.iter().zip(&released) {
            assert_eq!(&tx.bytes, frame, "byte-exact and in order");
            assert!((tx.requested_s - (t_in + delay_s)).abs() < 1e-9);
        }
        let r = core.report();
        assert_eq!(r.downlink.frames_in, 100);
        assert_eq!(r.downlink.frames_out, 100);
        assert!((r.downlink.delay.p50_s - delay_s).abs() < 0.02 * delay_s);
    }

    /// TIMESYNC requests from component 240 to the vehicle, with their ground times (ts1).
    fn timesync_requests(out: &[Transmit]) -> Vec<i64> {
        frames_to(out, Peer::Vehicle(addr(VEHICLE)), GATEWAY_COMPID)
            .iter()
            .filter_map(|f| match proto::decode(&FrameView::new(f).unwrap()) {
                Some(MavMessage::TIMESYNC(d)) if d.tc1 == 0 => Some(d.ts1),
                _ => None,
            })
            .collect()
    }

    /// Behind a link it does not emulate the gateway asks the vehicle's clock (1 Hz TIMESYNC)
    /// and ages samples by the answer; injecting the delay, it asks nothing.
    #[test]
    fn timesync_sets_the_vehicle_clock_when_no_delay_is_injected() {
        let mut injecting = external_core(constant_link(0.0, 0.05), None);
        let mut out = Vec::new();
        run_until(&mut injecting, 3.5, &mut out);
        assert!(timesync_requests(&out).is_empty());
        assert_eq!(injecting.report().sample_age.source, DelaySource::Injected);

        let mut core = external_core(constant_link(0.0, 0.0), None);
        let mut out = Vec::new();
        run_until(&mut core, 3.5, &mut out);
        let requests = timesync_requests(&out);
        assert_eq!(
            requests,
            vec![0, 1_000_000_000, 2_000_000_000, 3_000_000_000]
        );
        assert_eq!(core.report().sample_age.source, DelaySource::Unknown);
        // A radio in front: 40 ms up, 200 ms down; the vehicle's clock is ground + 100 s.
        let (up_s, down_s, offset_s) = (0.04, 0.2, 100.0);
        let mut veh = Encoder::new(1, 1);
        for &ts1 in &requests {
            let sent_s = ts1 as f64 * 1e-9;
            let reply = veh.encode(&MavMessage::TIMESYNC(ucav::TIMESYNC_DATA {
                tc1: ((sent_s + up_s + offset_s) * 1e9) as i64,
                ts1,
                target_system: 1,
                target_component: GATEWAY_COMPID,
            }));
            core.handle_datagram(sent_s + up_s + down_s, Peer::Vehicle(addr(VEHICLE)), &reply);
        }
        let age = core.report().sample_age;
        assert_eq!(age.source, DelaySource::Timesync);
        let bound_s = age.error_bound_s.unwrap();
        // Half the round trip, and the offset within it: the 40/200 split is not observable.
        assert!((bound_s - 0.12).abs() < 1e-3, "{age:?}");
        let error_s = core.vehicle_now_s(4.0) - (4.0 + offset_s);
        assert!((error_s + 0.08).abs() < 1e-3, "{error_s}");
        assert!((age.uplink_delay_s.unwrap() - (up_s + 0.08)).abs() < 1e-3);
        // The vehicle's telemetry, 200 ms old on arrival, tightens nothing (no faster stamp),
        // and UCAV_LINK_STATUS says what is in use.
        let mut out = Vec::new();
        run_until(&mut core, 4.6, &mut out);
        let status = frames_to(&out, gcs_out(), GATEWAY_COMPID)
            .iter()
            .filter_map(|f| match proto::decode(&FrameView::new(f).unwrap()) {
                Some(MavMessage::UCAV_LINK_STATUS(d)) => Some(d),
                _ => None,
            })
            .next_back()
            .expect("UCAV_LINK_STATUS at 2 Hz");
        assert_eq!(
            status.delay_source,
            ucav::UcavDelaySource::UCAV_DELAY_SOURCE_TIMESYNC
        );
        assert!((f64::from(status.delay_error_s) - 0.12).abs() < 1e-3);
        assert!((f64::from(status.est_uplink_delay_s) - 0.12).abs() < 1e-3);
    }

    #[test]
    fn zero_delay_forwards_at_once() {
        let mut core = external_core(constant_link(0.0, 0.0), None);
        let frame = heartbeat(&mut Encoder::new(1, 1));
        core.handle_datagram(1.0, Peer::Vehicle(addr(VEHICLE)), &frame);
        let out = drain(&mut core);
        assert_eq!(frames_to(&out, gcs_out(), 1), vec![frame]);
    }

    /// A periodic duty fires once per period, and after a gap once, not once per missed period.
    #[test]
    fn a_ticker_fires_each_period_and_once_after_a_gap() {
        let mut tick = Ticker::new(0.1, 0.0);
        let fired: Vec<bool> = [0.0, 0.05, 0.1, 0.1, 0.2]
            .iter()
            .map(|&t| tick.due(t))
            .collect();
        assert_eq!(fired, [true, false, true, false, true]);
        assert!(tick.due(5.0));
        assert!(!tick.due(5.05));
        assert!((tick.next_s - 5.1).abs() < 1e-12);
        let mut never = Ticker::new(f64::INFINITY, f64::INFINITY);
        assert!(!never.due(1e9));
    }

    /// A frame the emulated link corrupts reaches the ground as it is, counted, and is neither
    /// learned from nor rewritten (the release trusts the ingress check only for frames the
    /// link left alone).
    #[test]
    fn a_frame_the_link_corrupts_is_released_as_corrupted_and_not_learned_from() {
        for p in [0.0, 1.0] {
            let text = format!(
                "[link]\nname = \"test\"\n[uplink]\ndelay = {{ kind = \"constant\", delay_s = 0.0 }}\n\
                 [downlink]\ndelay = {{ kind = \"constant\", delay_s = 0.05 }}\n\
                 impairments = [{{ kind = \"corrupt\", p = {p:.1}, seed = 5 }}]\n"
            );
            let link = LinkProfile::from_toml_str(&text, "corrupting link", None).unwrap();
            let mut core = external_core(link, None);
            let mut enc = Encoder::new(1, 1);
            let mut out = Vec::new();
            let mut sent = Vec::new();
            for k in 0..200 {
                let t = 0.5 + k as f64 * 0.02;
                run_until(&mut core, t, &mut out);
                let frame = enc.encode(&MavMessage::GLOBAL_POSITION_INT(
                    ucav::GLOBAL_POSITION_INT_DATA {
                        time_boot_ms: (t * 1000.0) as u32,
                        alt: 100_000 + k * 10,
                        relative_alt: k * 10,
                        vz: -50,
                        ..Default::default()
                    },
                ));
                sent.push(frame.clone());
                core.handle_datagram(t, Peer::Vehicle(addr(VEHICLE)), &frame);
            }
            run_until(&mut core, 8.0, &mut out);
            let received = frames_to(&out, gcs_out(), 1);
            assert_eq!(received.len(), sent.len());
            let r = core.report();
            if p == 0.0 {
                // The control: the same stream, left alone by the link, is learned and rewritten.
                assert_eq!(r.downlink.corrupted, 0);
                assert!(r.downlink.frames_rewritten > 100, "{r:?}");
                continue;
            }
            for (got, original) in received.iter().zip(&sent) {
                assert_ne!(got, original);
                let view = FrameView::new(got).unwrap();
                assert_eq!(proto::check_crc(&view), CrcCheck::Invalid);
            }
            assert_eq!(r.downlink.corrupted, 200);
            assert_eq!(r.downlink.frames_rewritten, 0);
        }
    }

    #[test]
    fn corrupted_frame_counted_not_forwarded_unknown_and_v1_byte_exact() {
        let mut core = external_core(constant_link(0.0, 0.0), None);
        let mut enc = Encoder::new(1, 1);
        let mut bad = heartbeat(&mut enc);
        bad[12] ^= 0x5A; // payload byte: CRC no longer matches
        // An id no dialect knows (0xABCDE): no CRC extra, forwarded as it is.
        let mut unknown = vec![
            0xFD, 3, 0, 0, 7, 1, 1, 0xDE, 0xBC, 0x0A, 1, 2, 3, 0x34, 0x12,
        ];
        let v1 = enc
            .encode_v1(&MavMessage::HEARTBEAT(ucav::HEARTBEAT_DATA::default()))
            .unwrap();
        let signed = {
            let mut signer = Signer::new(SigningKey::from_passphrase("vehicle"), 3);
            enc.encode_signed(&accel_command(0.0), &mut signer, UNIX_ZERO_S)
        };
        let mut datagram = bad.clone();
        datagram.append(&mut unknown.clone());
        datagram.extend_from_slice(&v1);
        datagram.extend_from_slice(&signed);
        core.handle_datagram(0.5, Peer::Vehicle(addr(VEHICLE)), &datagram);
        let out = frames_to(&drain(&mut core), gcs_out(), 1);
        assert_eq!(out, vec![unknown.split_off(0), v1, signed]);
        let r = core.report();
        assert_eq!(r.downlink.crc_failures, 1);
        assert_eq!(r.downlink.unknown_ids_forwarded, 1);
        assert_eq!(r.downlink.frames_in, 3);
    }

    #[test]
    fn signing_rejects_unsigned_wrong_key_and_replayed_uplink() {
        let key = SigningKey::from_passphrase("correct horse");
        let mut core = external_core(constant_link(0.0, 0.0), Some(key.clone()));
        let client = Peer::Gcs {
            endpoint: 1,
            addr: addr("127.0.0.1:40000"),
        };
        let mut enc = Encoder::new(255, 190);
        let mut good_signer = Signer::new(key, 1);
        let mut bad_signer = Signer::new(SigningKey::from_passphrase("wrong"), 1);
        let t0 = UNIX_ZERO_S + 1.0;
        let good = enc.encode_signed(&accel_command(1.0), &mut good_signer, t0);
        let unsigned = enc.encode(&accel_command(2.0));
        let wrong = enc.encode_signed(&accel_command(3.0), &mut bad_signer, t0 + 0.1);
        for (t, frame) in [(1.0, &good), (1.1, &unsigned), (1.2, &wrong), (1.3, &good)] {
            core.handle_datagram(t, client, frame);
        }
        let to_vehicle = frames_to(&drain(&mut core), Peer::Vehicle(addr(VEHICLE)), 190);
        assert_eq!(to_vehicle, vec![good]);
        assert_eq!(core.report().uplink.signing_rejections, 3);
    }

    #[test]
    fn emitted_frames_are_signed_with_a_key() {
        let key = SigningKey::from_passphrase("k");
        let mut core = external_core(constant_link(0.0, 0.0), Some(key.clone()));
        let mut out = Vec::new();
        run_until(&mut core, 1.0, &mut out);
        let own = frames_to(&out, gcs_out(), GATEWAY_COMPID);
        assert!(!own.is_empty(), "UCAV_LINK_STATUS at 2 Hz");
        let mut verifier = SigningVerifier::new(key);
        for f in &own {
            let view = FrameView::new(f).unwrap();
            assert!(verifier.verify(&view, UNIX_ZERO_S + 1.0).is_ok());
        }
    }

    /// With a key, everything the ground station gets from the built-in vehicle and the gateway
    /// is signed, rewritten frames included, and the signed pilot commands fly the vehicle.
    #[test]
    fn builtin_vehicle_with_a_key_signs_everything_it_sends() {
        let key = SigningKey::from_passphrase("k");
        let mut o = CoreOptions::new(
            vec![UdpEndpoint::Out(addr(GCS_OUT))],
            VehicleSetup::Builtin(Box::new(builtin_vehicle("ucav-a", UNIX_ZERO_S).unwrap())),
            LinkProfile::load("paper").unwrap(),
        );
        o.pilot = PilotPlan::Live(crate::sim::Scenario::load("paper").unwrap());
        o.signing_key = Some(key.clone());
        o.unix_time_at_zero_s = UNIX_ZERO_S;
        let mut core = GatewayCore::new(o).unwrap();
        let mut out = Vec::new();
        run_until(&mut core, 5.0, &mut out);
        let mut verifier = SigningVerifier::new(key);
        let mut rewritten_seen = 0;
        for t in out.iter().filter(|t| t.dest == gcs_out()) {
            let view = FrameView::new(&t.bytes).unwrap();
            assert!(
                verifier.verify(&view, UNIX_ZERO_S + 5.0).is_ok(),
                "msgid {} from {}/{}",
                view.msgid(),
                view.sysid(),
                view.compid()
            );
            rewritten_seen += usize::from(view.msgid() == ucav::GLOBAL_POSITION_INT_DATA::ID);
        }
        assert!(rewritten_seen > 100);
        assert!(core.report().downlink.frames_rewritten > 100);
        let truth = core.builtin_truth().unwrap();
        assert!(
            truth.applied_command_m_s2 != 0.0,
            "signed pilot commands were accepted"
        );
    }

    /// The paper's command alone climbs out of the atmosphere in ~2 minutes; the virtual
    /// pilot's altitude hold keeps the built-in vehicle flying for as long as the gateway runs.
    #[test]
    fn paper_pilot_keeps_the_vehicle_in_the_envelope_for_minutes() {
        let mut core = builtin_core("paper", true);
        let start_m = core.builtin_truth().unwrap().altitude_m;
        let (mut lowest, mut highest) = (start_m, start_m);
        let mut out = Vec::new();
        for tenth in 1..=36 {
            run_until(&mut core, tenth as f64 * 10.0, &mut out);
            out.clear();
            let truth = core.builtin_truth().unwrap();
            lowest = lowest.min(truth.altitude_m);
            highest = highest.max(truth.altitude_m);
        }
        assert!(
            highest - start_m < 2500.0 && start_m - lowest < 2500.0,
            "altitude stayed within ±2.5 km of {start_m}: {lowest}..{highest}"
        );
        // Still flying: the vehicle did not freeze at an envelope exit.
        let before = core.builtin_truth().unwrap().time_s;
        run_until(&mut core, 370.0, &mut out);
        assert!(core.builtin_truth().unwrap().time_s > before + 9.0);
    }

    #[test]
    fn two_clients_served_and_one_expiring_leaves_the_other() {
        let mut core = external_core(constant_link(0.0, 0.0), None);
        let a = Peer::Gcs {
            endpoint: 1,
            addr: addr("127.0.0.1:40000"),
        };
        let b = Peer::Gcs {
            endpoint: 1,
            addr: addr("127.0.0.1:40001"),
        };
        let mut enc_a = Encoder::new(255, 190);
        let mut enc_b = Encoder::new(254, 190);
        let mut veh = Encoder::new(1, 1);
        let mut out = Vec::new();
        for k in 0..60 {
            let t = f64::from(k);
            if k < 5 {
                core.handle_datagram(t, a, &heartbeat(&mut enc_a));
            }
            core.handle_datagram(t + 0.1, b, &heartbeat(&mut enc_b));
            core.handle_datagram(t + 0.2, Peer::Vehicle(addr(VEHICLE)), &heartbeat(&mut veh));
            out.extend(drain(&mut core));
            run_until(&mut core, t + 0.9, &mut out);
        }
        let early = |p: Peer| {
            out.iter()
                .filter(|t| t.dest == p && t.requested_s < 4.5)
                .filter(|t| FrameView::new(&t.bytes).is_ok_and(|f| f.compid() == 1))
                .count()
        };
        let late = |p: Peer| {
            out.iter()
                .filter(|t| t.dest == p && t.requested_s > 40.0)
                .filter(|t| FrameView::new(&t.bytes).is_ok_and(|f| f.compid() == 1))
                .count()
        };
        assert_eq!(early(a), 5);
        assert_eq!(early(b), 5);
        assert_eq!(late(a), 0, "a expired after 30 s of silence");
        assert_eq!(late(b), 20, "b unaffected");
        assert_eq!(late(gcs_out()), 20, "udpout: peer never expires");
    }

    #[test]
    fn vehicle_tap_holds_raw_ingress_frames_and_ground_counters_match_the_traffic() {
        let mut core = external_core(constant_link(0.0, 0.05), None);
        core.enable_vehicle_tap(3);
        let mut veh = Encoder::new(1, 1);
        let mut sent = Vec::new();
        for k in 0..5 {
            let frame = heartbeat(&mut veh);
            let mut datagram = frame.clone();
            if k == 2 {
                // A bad CRC: refused at ingress, so neither in frames_in nor in the tap.
                let last = datagram.len() - 1;
                datagram[last] ^= 0xff;
            } else {
                sent.push(frame);
            }
            core.handle_datagram(0.1 * f64::from(k), Peer::Vehicle(addr(VEHICLE)), &datagram);
        }
        // A ground station's datagram: one good frame and one with a bad CRC.
        let mut gcs = Encoder::new(255, 190);
        let mut datagram = heartbeat(&mut gcs);
        let mut bad = heartbeat(&mut gcs);
        let last = bad.len() - 1;
        bad[last] ^= 0xff;
        datagram.extend_from_slice(&bad);
        let client = Peer::Gcs {
            endpoint: 1,
            addr: addr("127.0.0.1:40000"),
        };
        core.handle_datagram(0.45, client, &datagram);
        let mut out = drain(&mut core);
        run_until(&mut core, 2.0, &mut out);

        let tapped: Vec<(f64, Vec<u8>)> =
            std::iter::from_fn(|| core.poll_vehicle_frame()).collect();
        assert_eq!(tapped.len(), 3, "the tap holds at most its capacity");
        for (k, (t, frame)) in tapped.iter().enumerate() {
            assert_eq!(frame, &sent[k], "byte-exact, in order");
            assert!(*t <= 0.4);
        }
        let r = core.report();
        assert_eq!(r.downlink.frames_in, 4);
        assert_eq!(r.ground.vehicle_tap_overflowed, 1);
        assert_eq!(r.ground.frames_received, 2, "every frame, whatever its CRC");
        // The udpout: peer gets every frame sent to ground stations; the second client only
        // those after it joined, counted once however many got them.
        let to_fixed = out.iter().filter(|t| t.dest == gcs_out()).count() as u64;
        assert_eq!(r.ground.frames_sent, to_fixed);
        assert!(out.iter().any(|t| t.dest == client));
    }

    #[test]
    fn uplink_commands_reach_the_builtin_vehicle_and_the_predictor() {
        let mut core = builtin_core("zero", true);
        // No pilot here: one command from a ground station.
        core.pilot = None;
        let client = Peer::Gcs {
            endpoint: 0,
            addr: addr(GCS_OUT),
        };
        let mut out = Vec::new();
        run_until(&mut core, 1.0, &mut out);
        let frame = Encoder::new(255, 190).encode(&accel_command(4.0));
        core.handle_datagram(1.0, client, &frame);
        run_until(&mut core, 2.0, &mut out);
        let truth = core.builtin_truth().unwrap();
        assert_eq!(truth.applied_command_m_s2, 4.0);
        assert!(
            truth.accel_m_s2 > 2.0,
            "the CAS follows: a_y = {}",
            truth.accel_m_s2
        );
    }

    /// The built-in UCAV-A flown by the paper's pilot for 20 s with `sensors`, through `link`:
    /// GLOBAL_POSITION_INT as shown against the truth.
    fn shown_error(link: &str, compensate: bool, sensors: crate::sim::SensorConfig) -> ShownError {
        let mut core = builtin_core(link, compensate);
        if let Vehicle::Builtin(ap) = &mut core.vehicle {
            ap.set_sensors(sensors, 0).unwrap();
        }
        let mut out = Vec::new();
        run_until(&mut core, 20.0, &mut out);
        let r = core.report();
        assert!(r.predictions_emitted >= 190 && r.pilot_commands_sent >= 999);
        let e = r.shown_error.expect("truth known for the built-in vehicle");
        assert!(e.samples > 500, "{}", e.samples);
        e
    }

    /// Realistic sensors (docs/design.md, "Sensors"): compensation removes at least 90 % of
    /// what the paper link's delay adds to the error of the noisy telemetry,
    /// E_on − E0 ≤ 0.1 (E_off − E0), on altitude and climb (E0: the same telemetry over a
    /// zero-delay link).
    #[test]
    fn compensation_removes_nine_tenths_of_what_the_delay_adds_under_noise() {
        let realistic = crate::sim::SensorConfig::default();
        let e0 = shown_error("zero", false, realistic);
        let off = shown_error("paper", false, realistic);
        let on = shown_error("paper", true, realistic);
        eprintln!("E0 {e0:?}\nE_off {off:?}\nE_on {on:?}");
        let (h0, h_off, h_on) = (
            e0.delayed_altitude_rms_m,
            off.delayed_altitude_rms_m,
            on.compensated_altitude_rms_m,
        );
        let (v0, v_off, v_on) = (
            e0.delayed_climb_rms_m_s,
            off.delayed_climb_rms_m_s,
            on.compensated_climb_rms_m_s,
        );
        assert!(
            h_on - h0 <= 0.1 * (h_off - h0),
            "altitude: E0 {h0} E_off {h_off} E_on {h_on}"
        );
        assert!(
            v_on - v0 <= 0.1 * (v_off - v0),
            "climb: E0 {v0} E_off {v_off} E_on {v_on}"
        );
    }

    /// Ideal sensors: the compensated altitude stays ≥ 100x closer to the truth than the
    /// delayed one, climb ≥ 10x.
    #[test]
    fn compensation_beats_the_delayed_stream_with_ideal_sensors() {
        let e = shown_error("paper", true, crate::sim::SensorConfig::Ideal);
        assert!(
            e.compensated_altitude_rms_m * 100.0 < e.delayed_altitude_rms_m,
            "altitude: {} vs {}",
            e.compensated_altitude_rms_m,
            e.delayed_altitude_rms_m
        );
        assert!(
            e.compensated_climb_rms_m_s * 10.0 < e.delayed_climb_rms_m_s,
            "climb: {} vs {}",
            e.compensated_climb_rms_m_s,
            e.delayed_climb_rms_m_s
        );
    }

    #[test]
    fn compensate_off_forwards_the_vehicle_bytes_untouched() {
        let mut core = builtin_core("paper", false);
        let mut out = Vec::new();
        run_until(&mut core, 5.0, &mut out);
        let r = core.report();
        assert_eq!(r.downlink.frames_rewritten, 0);
        let e = r.shown_error.unwrap();
        assert_eq!(e.compensated_altitude_rms_m, e.delayed_altitude_rms_m);
        // Shown altitude is the delayed one: tens of metres off during the manoeuvre.
        assert!(e.delayed_altitude_rms_m > 1.0, "{e:?}");
    }
}
