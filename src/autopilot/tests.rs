//! Behaviour of the built-in vehicle on fake time: streams, commands, parameters, missions,
//! TIMESYNC, pilot commands and their timeout, addressing, garbage, envelope exit, two vehicles.

#![allow(deprecated)] // MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: what MAVProxy sends.

use super::*;
use ucavlink_dialect::ucav::{
    HOME_POSITION_DATA, MISSION_REQUEST_INT_DATA, MISSION_REQUEST_LIST_DATA,
    PARAM_REQUEST_LIST_DATA, PARAM_REQUEST_READ_DATA, PARAM_SET_DATA, PositionTargetTypemask,
};

const GCS_SYSID: u8 = 255;
const GCS_COMPID: u8 = 190;

/// A ground station: encodes uplink frames and decodes what the vehicle sends.
struct Gcs {
    encoder: Encoder,
}

impl Gcs {
    fn new() -> Gcs {
        Gcs {
            encoder: Encoder::new(GCS_SYSID, GCS_COMPID),
        }
    }
    fn frame(&mut self, message: MavMessage) -> Vec<u8> {
        self.encoder.encode(&message)
    }
    fn accel_command(&mut self, target: u8, accel_cmd_m_s2: f32) -> Vec<u8> {
        self.frame(MavMessage::UCAV_ACCEL_COMMAND(UCAV_ACCEL_COMMAND_DATA {
            time_usec: 0,
            accel_cmd_m_s2,
            target_system: target,
            target_component: 1,
        }))
    }
    fn command_long(&mut self, target: u8, command: MavCmd, p: [f32; 7]) -> Vec<u8> {
        self.frame(MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: p[0],
            param2: p[1],
            param3: p[2],
            param4: p[3],
            param5: p[4],
            param6: p[5],
            param7: p[6],
            command,
            target_system: target,
            target_component: 1,
            confirmation: 0,
        }))
    }
}

/// A received downlink frame and the `now_s` at which it was polled.
#[derive(Debug, Clone)]
struct Received {
    now_s: f64,
    sysid: u8,
    compid: u8,
    message: MavMessage,
}

fn decode_all(ap: &mut SimAutopilot, now_s: f64, out: &mut Vec<Received>) {
    while let Some(bytes) = ap.poll_transmit() {
        let frame = FrameView::new(&bytes).expect("the vehicle sends whole frames");
        out.push(Received {
            now_s,
            sysid: frame.sysid(),
            compid: frame.compid(),
            message: decode(&frame).expect("the vehicle sends valid, decodable frames"),
        });
    }
}

/// Runs the vehicle the way the gateway does (wake at each deadline) up to `until_s`.
fn run_until(ap: &mut SimAutopilot, until_s: f64, out: &mut Vec<Received>) {
    loop {
        let deadline_s = ap.next_deadline_s();
        if deadline_s > until_s {
            break;
        }
        ap.advance(deadline_s).expect("stays in the envelope");
        decode_all(ap, deadline_s, out);
    }
    ap.advance(until_s).expect("stays in the envelope");
    decode_all(ap, until_s, out);
}

/// Delivers one uplink frame at `now_s` (after bringing the vehicle up to `now_s`).
fn deliver(ap: &mut SimAutopilot, now_s: f64, frame: &[u8], out: &mut Vec<Received>) {
    run_until(ap, now_s, out);
    ap.handle_frame(now_s, frame);
    decode_all(ap, now_s, out);
}

fn vehicle(sysid: u8) -> SimAutopilot {
    vehicle_with(sysid, SensorConfig::default())
}

/// A vehicle whose telemetry is exact (where exactness is what a test checks).
fn ideal_vehicle(sysid: u8) -> SimAutopilot {
    vehicle_with(sysid, SensorConfig::Ideal)
}

fn vehicle_with(sysid: u8, sensors: SensorConfig) -> SimAutopilot {
    let airframe = Airframe::load("ucav-a").expect("built-in airframe");
    let cfg = AutopilotConfig {
        sysid,
        initial_altitude_m: Some(8000.0),
        sensors,
        ..AutopilotConfig::default()
    };
    SimAutopilot::new(airframe, cfg).expect("trims at 8000 m")
}

fn count_id(out: &[Received], msgid: u32) -> usize {
    out.iter()
        .filter(|r| r.message.message_id() == msgid)
        .count()
}

fn acks(out: &[Received]) -> Vec<COMMAND_ACK_DATA> {
    out.iter()
        .filter_map(|r| match &r.message {
            MavMessage::COMMAND_ACK(d) => Some(d.clone()),
            _ => None,
        })
        .collect()
}

fn ucav_states(out: &[Received]) -> Vec<UCAV_STATE_DATA> {
    out.iter()
        .filter_map(|r| match &r.message {
            MavMessage::UCAV_STATE(d) => Some(d.clone()),
            _ => None,
        })
        .collect()
}

#[test]
fn heartbeat_is_explicit_and_once_per_second() {
    let mut ap = vehicle(1);
    let mut out = Vec::new();
    run_until(&mut ap, 10.0, &mut out);
    let beats: Vec<&Received> = out
        .iter()
        .filter(|r| matches!(r.message, MavMessage::HEARTBEAT(_)))
        .collect();
    assert_eq!(beats.len(), 11, "t = 0, 1, ..., 10 s");
    for (i, beat) in beats.iter().enumerate() {
        assert!(
            (beat.now_s - i as f64).abs() < 1e-9,
            "beat {i} at {}",
            beat.now_s
        );
        assert_eq!((beat.sysid, beat.compid), (1, 1));
        let MavMessage::HEARTBEAT(d) = &beat.message else {
            unreachable!()
        };
        assert_eq!(d.mavtype, MavType::MAV_TYPE_FIXED_WING);
        assert_eq!(d.autopilot, MavAutopilot::MAV_AUTOPILOT_GENERIC);
        assert_eq!(d.system_status, MavState::MAV_STATE_ACTIVE);
        assert_eq!(d.mavlink_version, 3);
        assert_eq!(d.custom_mode, 0);
        assert!(
            d.base_mode
                .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
        );
        assert!(!d.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_HIL_ENABLED));
    }
}

#[test]
fn streams_run_at_their_default_rates_for_ten_seconds() {
    let mut ap = vehicle(1);
    let mut out = Vec::new();
    // [0, 10) s: stop half a step before the samples at t = 10 s.
    run_until(&mut ap, 9.9995, &mut out);
    for kind in StreamKind::ALL {
        let expected = kind
            .default_interval_s()
            .map_or(0, |interval_s| (10.0 / interval_s).round() as usize);
        assert_eq!(count_id(&out, kind.msgid()), expected, "{kind:?}");
    }
    // Each UCAV_STATE is stamped with its own sim time, exactly 20 ms apart.
    let states = ucav_states(&out);
    for pair in states.windows(2) {
        assert_eq!(pair[1].time_usec - pair[0].time_usec, 20_000);
    }
    assert_eq!(ap.stats().frames_out as usize, out.len());
    assert_eq!(ap.stats().sim_steps, 9999);
}

#[test]
fn ideal_streams_carry_the_exact_vertical_state() {
    let mut ap = ideal_vehicle(1);
    let mut gcs = Gcs::new();
    let mut out = Vec::new();
    let cmd = gcs.accel_command(1, 2.0);
    deliver(&mut ap, 0.5, &cmd, &mut out);
    out.clear();
    run_until(&mut ap, 2.0, &mut out);
    let truth = ap.truth();
    let last = |id: u32| {
        out.iter()
            .rev()
            .find(|r| r.message.message_id() == id)
            .map(|r| r.message.clone())
            .expect("streamed")
    };
    let MavMessage::GLOBAL_POSITION_INT(g) = last(GLOBAL_POSITION_INT_DATA::ID) else {
        unreachable!()
    };
    assert!((f64::from(g.alt) / 1e3 - truth.altitude_m).abs() < 0.01);
    assert!((f64::from(g.relative_alt) / 1e3 - (truth.altitude_m - 8000.0)).abs() < 0.01);
    assert!(truth.climb_m_s > 0.5, "climbing after 1.5 s at 2 m/s²");
    assert_eq!(
        g.vz,
        (-truth.climb_m_s * 100.0).round() as i16,
        "vz is positive down"
    );
    assert_eq!(g.hdg, 9000);
    assert!(
        g.lon > (8.545594 * 1e7) as i32,
        "flies east from the origin"
    );
    let MavMessage::LOCAL_POSITION_NED(l) = last(LOCAL_POSITION_NED_DATA::ID) else {
        unreachable!()
    };
    assert!((f64::from(l.z) + (truth.altitude_m - 8000.0)).abs() < 0.01);
    assert!((f64::from(l.vz) + truth.climb_m_s).abs() < 1e-3);
    assert!(l.y > 300.0, "2 s at about 246 m/s east");
    let MavMessage::VFR_HUD(v) = last(VFR_HUD_DATA::ID) else {
        unreachable!()
    };
    assert!((f64::from(v.alt) - truth.altitude_m).abs() < 0.01);
    assert!((f64::from(v.climb) - truth.climb_m_s).abs() < 1e-3);
    assert!(v.groundspeed <= v.airspeed && v.groundspeed > 0.99 * v.airspeed);
    let MavMessage::ALTITUDE(a) = last(ALTITUDE_DATA::ID) else {
        unreachable!()
    };
    assert!((f64::from(a.altitude_amsl) - truth.altitude_m).abs() < 0.01);
    let MavMessage::HIGHRES_IMU(imu) = last(HIGHRES_IMU_DATA::ID) else {
        unreachable!()
    };
    assert!(
        (f64::from(-imu.zacc) - (truth.accel_m_s2 + crate::G0_M_S2)).abs() < 0.2,
        "zacc {} vs a_y {}",
        imu.zacc,
        truth.accel_m_s2
    );
    // ISA at about 8000 m: 356.5 hPa, −37 °C.
    assert!(
        (imu.abs_pressure - 356.5).abs() < 2.0,
        "{}",
        imu.abs_pressure
    );
    assert!((imu.temperature + 36.9).abs() < 0.5, "{}", imu.temperature);
}

#[test]
fn set_message_interval_changes_disables_and_restores_a_stream() {
    let mut ap = vehicle(1);
    let mut gcs = Gcs::new();
    let mut out = Vec::new();
    let attitude = ATTITUDE_DATA::ID as f32;
    let set = |gcs: &mut Gcs, interval_us: f32| {
        gcs.command_long(
            1,
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            [attitude, interval_us, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
    };
    deliver(&mut ap, 1.0, &set(&mut gcs, 100_000.0), &mut out);
    let ack = acks(&out);
    assert_eq!(ack.len(), 1);
    assert_eq!(ack[0].command, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL);
    assert_eq!(ack[0].result, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(
        (ack[0].target_system, ack[0].target_component),
        (GCS_SYSID, GCS_COMPID)
    );
    out.clear();
    run_until(&mut ap, 5.9995, &mut out);
    assert_eq!(count_id(&out, ATTITUDE_DATA::ID), 49, "10 Hz over (1, 6) s");
    assert_eq!(
        count_id(&out, UCAV_STATE_DATA::ID),
        249,
        "others unchanged (1.02 … 5.98 s)"
    );

    deliver(&mut ap, 6.0, &set(&mut gcs, -1.0), &mut out);
    out.clear();
    run_until(&mut ap, 8.0, &mut out);
    assert_eq!(count_id(&out, ATTITUDE_DATA::ID), 0, "disabled");
    assert_eq!(ap.stream_interval_s(StreamKind::Attitude), None);

    deliver(&mut ap, 8.0, &set(&mut gcs, 0.0), &mut out);
    assert_eq!(ap.stream_interval_s(StreamKind::Attitude), Some(0.02));

    // A message we cannot stream is refused.
    out.clear();
    let bogus = gcs.command_long(
        1,
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [9999.0, 1000.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    deliver(&mut ap, 8.5, &bogus, &mut out);
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_DENIED);
}

#[test]
fn commands_are_acknowledged_as_they_deserve() {
    let mut ap = vehicle(1);
    let mut gcs = Gcs::new();
    let mut out = Vec::new();
    let request_version = gcs.command_long(
        1,
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        [
            AUTOPILOT_VERSION_DATA::ID as f32,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
        ],
    );
    deliver(&mut ap, 0.3, &request_version, &mut out);
    let ack = acks(&out);
    assert_eq!(ack[0].command, MavCmd::MAV_CMD_REQUEST_MESSAGE);
    assert_eq!(ack[0].result, MavResult::MAV_RESULT_ACCEPTED);
    let versions: Vec<&AUTOPILOT_VERSION_DATA> = out
        .iter()
        .filter_map(|r| match &r.message {
            MavMessage::AUTOPILOT_VERSION(d) => Some(d),
            _ => None,
        })
        .collect();
    assert_eq!(versions.len(), 1);
    let caps = versions[0].capabilities;
    assert!(caps.contains(MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2));
    assert!(caps.contains(MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST));
    assert!(caps.contains(MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_COMMAND_INT));

    out.clear();
    let capabilities = gcs.command_long(
        1,
        MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    deliver(&mut ap, 0.4, &capabilities, &mut out);
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(count_id(&out, AUTOPILOT_VERSION_DATA::ID), 1);

    // One-shot of a stream message, and of something we do not have.
    out.clear();
    let one_shot = gcs.command_long(
        1,
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        [UCAV_STATE_DATA::ID as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    ap.handle_frame(0.4, &one_shot);
    decode_all(&mut ap, 0.4, &mut out);
    assert_eq!(count_id(&out, UCAV_STATE_DATA::ID), 1);
    out.clear();
    let missing = gcs.command_long(
        1,
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        [12_345.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    ap.handle_frame(0.4, &missing);
    decode_all(&mut ap, 0.4, &mut out);
    assert_eq!(acks(&out)[0].result, MavResult::MAV_RESULT_DENIED);

    // A command we do not implement, by COMMAND_INT too.
    out.clear();
    let takeoff = gcs.command_long(1, MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0; 7]);
    ap.handle_frame(0.5, &takeoff);
    let int = gcs.frame(MavMessage::COMMAND_INT(COMMAND_INT_DATA {
        command: MavCmd::MAV_CMD_DO_REPOSITION,
        target_system: 1,
        target_component: 1,
        ..COMMAND_INT_DATA::default()
    }));
    ap.handle_frame(0.5, &int);
    // Disarming in flight is refused, arming is a no-op.
    let disarm = gcs.command_long(1, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.0; 7]);
    ap.handle_frame(0.5, &disarm);
    decode_all(&mut ap, 0.5, &mut out);
    let results: Vec<MavResult> = acks(&out).iter().map(|a| a.result).collect();
    assert_eq!(
        results,
        [
            MavResult::MAV_RESULT_UNSUPPORTED,
            MavResult::MAV_RESULT_UNSUPPORTED,
            MavResult::MAV_RESULT_DENIED
        ]
    );
    assert_eq!(acks(&out)[1].command, MavCmd::MAV_CMD_DO_REPOSITION);
}

#[test]
fn a_command_id_the_dialect_lacks_is_still_acknowledged() {
    let mut ap = vehicle(1);
    let mut gcs = Gcs::new();
    let mut frame = gcs.command_long(1, MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0; 7]);
    // Rewrite the command field (payload offset 28) to an id no dialect here defines.
    let unknown_cmd: u16 = 65_000;
    frame[10 + 28..10 + 30].copy_from_slice(&unknown_cmd.to_le_bytes());
    assert!(crate::proto::fix_crc(&mut frame));
    ap.handle_frame(0.0, &frame);
    let bytes = ap.poll_transmit().expect("an ACK");
    let ack = FrameView::new(&bytes).unwrap();
    assert_eq!(check_crc(&ack), CrcCheck::Valid);
    assert_eq!(ack.msgid(), COMMAND_ACK_DATA::ID);
    assert_eq!(
        &ack.payload()[..3],
        &[0xe8, 0xfd, MavResult::MAV_RESULT_UNSUPPORTED as u8]
    );
    assert_eq!(ap.stats().commands_rejected, 1);
    assert_eq!(ap.stats().frames_malformed, 0);
}

fn param_values(out: &[Received]) -> Vec<PARAM_VALUE_DATA> {
    out.iter()
        .filter_map(|r| match &r.message {
            MavMessage::PARAM_VALUE(d) => Some(d.clone()),
            _ => None,
        })
        .collect()
}

fn param_set(gcs: &mut Gcs, name: &str, value: f32) -> Vec<u8> {
    gcs.frame(MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: value,
        target_system: 1,
        target_component: 1,
        param_id: name.into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    }))
}

#[test]
fn parameter_protocol_lists_reads_and_sets() {
    let mut ap = vehicle(1);
    let mut gcs = Gcs::new();
    let mut out = Vec::new();
    let list = gcs.frame(MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
        target_system: 1,
        target_component: 0,
    }));
    ap.handle_frame(0.0, &list);
    decode_all(&mut ap, 0.0, &mut out);
    let values = param_values(&out);
    assert_eq!(values.len(), Param::ALL.len());
    for (i, v) in values.iter().enumerate() {
        assert_eq!(usize::from(v.param_index), i);
        assert_eq!(usize::from(v.param_count), Param::ALL.len());
        assert_eq!(v.param_type, MavParamType::MAV_PARAM_TYPE_REAL32);
    }
    let kq_default = ap.param(Param::CasKq);
    assert_eq!(values[0].param_id.to_str().unwrap(), "CAS_KQ");
    assert_eq!(values[0].param_value, kq_default as f32);
    assert_eq!(values[5].param_value, 3.0, "command timeout");

    // PARAM_SET changes the live gain and answers with the new value.
    out.clear();
    ap.handle_frame(0.0, &param_set(&mut gcs, "CAS_KQ", 2.5));
    decode_all(&mut ap, 0.0, &mut out);
    let answer = param_values(&out);
    assert_eq!(answer.len(), 1);
    assert_eq!(answer[0].param_value, 2.5);
    assert_eq!(ap.param(Param::CasKq), 2.5);
    assert_eq!(ap.vehicle.airframe().cas_gains().kq, 2.5);

    // An unknown name changes nothing and is not answered; a bad value answers the old one.
    out.clear();
    ap.handle_frame(0.0, &param_set(&mut gcs, "NO_SUCH_PARAM", 1.0));
    decode_all(&mut ap, 0.0, &mut out);
    assert!(out.is_empty());
    assert_eq!(ap.stats().params_unknown, 1);
    ap.handle_frame(0.0, &param_set(&mut gcs, "CMD_TIMEOUT_S", -1.0));
    decode_all(&mut ap, 0.0, &mut out);
    assert_eq!(param_values(&out)[0].param_value, 3.0);
    assert_eq!(ap.config().command_timeout_s, 3.0);
    assert_eq!(ap.stats().params_refused, 1);

    // Read by name and by index.
    out.clear();
    let by_name = gcs.frame(MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system: 1,
        target_component: 1,
        param_id: "MAN_ACC_MAX".into(),
    }));
    let by_index = gcs.frame(MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: 0,
        target_system: 1,
        target_component: 1,
        param_id: "".into(),
    }));
    ap.handle_frame(0.0, &by_name);
    ap.handle_frame(0.0, &by_index);
    decode_all(&mut ap, 0.0, &mut out);
    let read = param_values(&out);
    assert_eq!(read[0].param_id.to_str().unwrap(), "MAN_ACC_MAX");
    assert_eq!(read[1].param_value, 2.5);
}

#[test]
fn mission_list_is_empty() {
    let mut ap = vehicle(1);
    let mut gcs = Gcs::new();
    let mut out = Vec::new();
    let list = gcs.frame(MavMessage::MISSION_REQUEST_LIST(
        MISSION_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_FENCE,
        },
    ));
    ap.handle_frame(0.0, &list);
    let item = gcs.frame(MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
        seq: 0,
        target_system: 1,
        target_component: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
    }));
    ap.handle_frame(0.0, &item);
    decode_all(&mut ap, 0.0, &mut out);
    let MavMessage::MISSION_COUNT(count) = &out[0].message else {
        panic!("expected MISSION_COUNT, got {:?}", out[0].message)
    };
    assert_eq!(count.count, 0);
    assert_eq!(count.mission_type, MavMissionType::MAV_MISSION_TYPE_FENCE);
    assert_eq!(
        (count.target_system, count.target_component),
        (GCS_SYSID, GCS_COMPID)
    );
    let MavMessage::MISSION_ACK(ack) = &out[1].message else {
        panic!("expected MISSION_ACK")
    };
    assert_eq!(ack.mavtype, MavMissionResult::MAV_MISSION_INVALID_SEQUENCE);
}

/// A broadcast TIMESYNC request stamped `ts1`.
fn timesync_request(gcs: &mut Gcs, ts1: i64) -> Vec<u8> {
    gcs.frame(MavMessage::TIMESYNC(TIMESYNC_DATA {
        tc1: 0,
        ts1,
        target_system: 0,
        target_component: 0,
    }))
}

#[test]
fn timesync_request_is_answered_with_vehicle_time() {
    let mut ap = vehicle(1);
    let mut gcs = Gcs::new();
    let mut out = Vec::new();
    let request = timesync_request(&mut gcs, 123_456_789);
    deliver(&mut ap, 2.5, &request, &mut out);
    let replies: Vec<&TIMESYNC_DATA> = out
        .iter()
        .filter_map(|r| match &r.message {
            MavMessage::TIMESYNC(d) => Some(d),
            _ => None,
        })
        .collect();
    assert_eq!(replies.len(), 1);
    assert_eq!(replies[0].tc1, 2_500_000_000);
    assert_eq!(replies[0].ts1, 123_456_789);
    assert_eq!(replies[0].target_system, GCS_SYSID);
    // A reply (tc1 != 0) is not answered.
    out.clear();
    let reply = gcs.frame(MavMessage::TIMESYNC(TIMESYNC_DATA {
        tc1: 5,
        ts1: 6,
        target_system: 1,
        target_component: 1,
    }));
    ap.handle_frame(2.5, &reply);
    decode_all(&mut ap, 2.5, &mut out);
    assert!(out.is_empty());
}

/// As the far end of a radio: SYSTEM_TIME gives Unix time on the same boot clock as the
/// telemetry's stamps and TIMESYNC's tc1, so a gateway can tie the three together.
#[test]
fn system_time_and_timesync_share_the_telemetry_clock() {
    let airframe = Airframe::load("ucav-a").expect("built-in airframe");
    let unix_at_boot_us = 1_700_000_000_250_000u64;
    let cfg = AutopilotConfig {
        boot_time_s: 0.5,
        unix_time_at_boot_us: unix_at_boot_us,
        initial_altitude_m: Some(8000.0),
        ..AutopilotConfig::default()
    };
    let mut ap = SimAutopilot::new(airframe, cfg).expect("trims");
    let mut out = Vec::new();
    run_until(&mut ap, 3.0, &mut out);
    let mut gcs = Gcs::new();
    let request = timesync_request(&mut gcs, 42);
    deliver(&mut ap, 3.25, &request, &mut out);
    let mut system_times = 0;
    for d in out.iter().filter_map(|r| match &r.message {
        MavMessage::SYSTEM_TIME(d) => Some(d),
        _ => None,
    }) {
        system_times += 1;
        let boot_us = u64::from(d.time_boot_ms) * 1000;
        // Unix − boot is the boot instant, to the millisecond time_boot_ms keeps.
        let at_boot_us = d.time_unix_usec - boot_us;
        assert!(at_boot_us.abs_diff(unix_at_boot_us) < 1000, "{d:?}");
    }
    assert!(system_times >= 2, "SYSTEM_TIME streams: {system_times}");
    let reply = out
        .iter()
        .find_map(|r| match &r.message {
            MavMessage::TIMESYNC(d) if d.ts1 == 42 => Some((r.now_s, d.tc1)),
            _ => None,
        })
        .expect("answered");
    // tc1 is the boot clock (gateway time − boot time) when the request arrived.
    assert_eq!(reply.1, 2_750_000_000);
    let newest_gpi_ms = out
        .iter()
        .filter_map(|r| match &r.message {
            MavMessage::GLOBAL_POSITION_INT(d) => Some(d.time_boot_ms),
            _ => None,
        })
        .max()
        .unwrap();
    assert!((2700..=2750).contains(&newest_gpi_ms), "{newest_gpi_ms}");
}

/// Sends one pilot command at t = 1 s, then checks the applied command and the response.
fn pilot_command_moves_the_aircraft(frame: Vec<u8>, expected_m_s2: f64) {
    let mut ap = vehicle(1);
    let mut out = Vec::new();
    deliver(&mut ap, 1.0, &frame, &mut out);
    assert_eq!(ap.stats().pilot_commands_accepted, 1);
    run_until(&mut ap, 1.002, &mut out);
    assert!((ap.applied_command_m_s2() - expected_m_s2).abs() < 1e-6);
    out.clear();
    run_until(&mut ap, 3.0, &mut out);
    let states = ucav_states(&out);
    assert!(
        states
            .iter()
            .all(|s| (f64::from(s.applied_accel_cmd_m_s2) - expected_m_s2).abs() < 1e-6)
    );
    // The CAS tracks the command within about a second (rise time ≈ 0.9 s; docs/design.md,
    // "The simulated vehicle").
    let after_1_2_s: Vec<f64> = states
        .iter()
        .filter(|s| s.time_usec >= 2_200_000)
        .map(|s| f64::from(s.accel_m_s2))
        .collect();
    assert!(!after_1_2_s.is_empty());
    for a in after_1_2_s {
        assert!(
            (a - expected_m_s2).abs() < 0.2 * expected_m_s2.abs(),
            "a_y = {a} tracking {expected_m_s2}"
        );
    }
}

#[test]
fn set_position_target_acceleration_commands_the_cas() {
    let mut gcs = Gcs::new();
    let frame = gcs.frame(MavMessage::SET_POSITION_TARGET_LOCAL_NED(
        SET_POSITION_TARGET_LOCAL_NED_DATA {
            afz: -3.0,
            type_mask: PositionTargetTypemask::from_bits_retain(ACCEL_ONLY_TYPE_MASK),
            target_system: 1,
            target_component: 1,
            coordinate_frame: ucavlink_dialect::ucav::MavFrame::MAV_FRAME_LOCAL_NED,
            ..SET_POSITION_TARGET_LOCAL_NED_DATA::default()
        },
    ));
    pilot_command_moves_the_aircraft(frame, 3.0);
}

#[test]
fn manual_control_x_axis_commands_the_cas() {
    let mut gcs = Gcs::new();
    // x = 600 of 1000 at the default 5 m/s² full scale; forward (x > 0) is nose down.
    let frame = gcs.frame(MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
        x: 600,
        target: 1,
        ..MANUAL_CONTROL_DATA::default()
    }));
    pilot_command_moves_the_aircraft(frame, -3.0);
}

/// Runs the vehicle to `until_s` with `frame` resent every 0.1 s from t = 1 s; returns the
/// truth at the end.
fn fly_guided(frame: &[u8], until_s: f64) -> crate::sim::VehicleState {
    let mut ap = vehicle(1);
    let mut out = Vec::new();
    let mut t = 1.0;
    while t < until_s {
        deliver(&mut ap, t, frame, &mut out);
        t += 0.1;
        run_until(&mut ap, t, &mut out);
        out.clear();
    }
    ap.truth()
}

#[test]
fn a_velocity_target_is_flown_as_a_climb_rate() {
    let mut gcs = Gcs::new();
    let z = PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Z_IGNORE;
    // Every other axis ignored but vz: NED vz = −4 is a 4 m/s climb.
    let mask = PositionTargetTypemask::from_bits_retain(0b1101_1111_1111) | z;
    let frame = gcs.frame(MavMessage::SET_POSITION_TARGET_LOCAL_NED(
        SET_POSITION_TARGET_LOCAL_NED_DATA {
            vz: -4.0,
            type_mask: mask & !PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VZ_IGNORE,
            target_system: 1,
            target_component: 1,
            coordinate_frame: ucavlink_dialect::ucav::MavFrame::MAV_FRAME_LOCAL_NED,
            ..SET_POSITION_TARGET_LOCAL_NED_DATA::default()
        },
    ));
    let s = fly_guided(&frame, 15.0);
    assert!((s.climb_m_s - 4.0).abs() < 0.2, "climb {}", s.climb_m_s);
}

#[test]
fn a_position_target_is_flown_to_its_altitude() {
    let mut gcs = Gcs::new();
    let start_m = vehicle(1).truth().altitude_m;
    // x, y, z given (the rest ignored): z = −30 m NED is 30 m above the local origin.
    let frame = gcs.frame(MavMessage::SET_POSITION_TARGET_LOCAL_NED(
        SET_POSITION_TARGET_LOCAL_NED_DATA {
            z: -30.0,
            type_mask: PositionTargetTypemask::from_bits_retain(0b1111_1111_1000),
            target_system: 1,
            target_component: 1,
            coordinate_frame: ucavlink_dialect::ucav::MavFrame::MAV_FRAME_LOCAL_NED,
            ..SET_POSITION_TARGET_LOCAL_NED_DATA::default()
        },
    ));
    let s = fly_guided(&frame, 40.0);
    let above_m = s.altitude_m - start_m;
    assert!((above_m - 30.0).abs() < 1.0, "{above_m} m above the start");
    assert!(s.climb_m_s.abs() < 0.5, "settled: climb {}", s.climb_m_s);
}

#[test]
fn ucav_accel_command_commands_the_cas() {
    let mut gcs = Gcs::new();
    let frame = gcs.accel_command(1, -3.0);
    pilot_command_moves_the_aircraft(frame, -3.0);
}

#[test]
fn pilot_commands_from_mavlink1_ground_stations_work_too() {
    let mut ap = vehicle(1);
    let mut gcs = Gcs::new();
    let v1 = gcs
        .encoder
        .encode_v1(&MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
            x: -1000,
            target: 1,
            ..MANUAL_CONTROL_DATA::default()
        }))
        .unwrap();
    assert_eq!(v1[0], crate::proto::STX_V1);
    ap.handle_frame(0.0, &v1);
    ap.advance(0.01).unwrap();
    // Full stick back: full nose up.
    assert_eq!(ap.applied_command_m_s2(), 5.0);
}

#[test]
fn bad_pilot_commands_are_refused() {
    let mut ap = vehicle(1);
    let mut gcs = Gcs::new();
    let position = gcs.frame(MavMessage::SET_POSITION_TARGET_LOCAL_NED(
        SET_POSITION_TARGET_LOCAL_NED_DATA {
            z: -100.0,
            afz: -3.0,
            type_mask: PositionTargetTypemask::from_bits_retain(0b1111_1111_1000),
            target_system: 1,
            target_component: 1,
            ..SET_POSITION_TARGET_LOCAL_NED_DATA::default()
        },
    ));
    let unused_axis = gcs.frame(MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
        x: i16::MAX,
        target: 1,
        ..MANUAL_CONTROL_DATA::default()
    }));
    let not_finite = gcs.accel_command(1, f32::NAN);
    for frame in [position, unused_axis, not_finite] {
        ap.handle_frame(0.0, &frame);
    }
    ap.advance(0.5).unwrap();
    assert_eq!(ap.stats().pilot_commands_rejected, 3);
    assert_eq!(ap.applied_command_m_s2(), 0.0);
}

#[test]
fn a_stale_command_falls_back_to_zero_after_the_timeout() {
    let mut ap = vehicle(1);
    let mut gcs = Gcs::new();
    let mut out = Vec::new();
    let command = |gcs: &mut Gcs| gcs.accel_command(1, 2.0);
    deliver(&mut ap, 1.0, &command(&mut gcs), &mut out);
    run_until(&mut ap, 3.9, &mut out);
    assert_eq!(ap.applied_command_m_s2(), 2.0);
    // Refreshed at 3.9 s: alive until 6.9 s.
    deliver(&mut ap, 3.9, &command(&mut gcs), &mut out);
    run_until(&mut ap, 6.85, &mut out);
    assert_eq!(ap.applied_command_m_s2(), 2.0);
    assert_eq!(ap.stats().command_timeouts, 0);
    out.clear();
    run_until(&mut ap, 7.5, &mut out);
    assert_eq!(ap.applied_command_m_s2(), 0.0);
    assert_eq!(ap.stats().command_timeouts, 1);
    let last = ucav_states(&out).pop().unwrap();
    assert_eq!(last.applied_accel_cmd_m_s2, 0.0);
    // The first sample past 6.9 s already shows the fallback.
    let first_after = ucav_states(&out)
        .into_iter()
        .find(|s| s.time_usec > 6_900_000 + 1000)
        .unwrap();
    assert_eq!(first_after.applied_accel_cmd_m_s2, 0.0);
}

#[test]
fn frames_for_another_system_are_ignored() {
    let mut ap = vehicle(1);
    let mut gcs = Gcs::new();
    let mut out = Vec::new();
    let for_two = [
        gcs.accel_command(2, 3.0),
        gcs.command_long(2, MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, [1.0; 7]),
        gcs.frame(MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
            target_system: 2,
            target_component: 1,
        })),
        // Our system, another component.
        gcs.frame(MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 154,
        })),
    ];
    for frame in &for_two {
        ap.handle_frame(0.0, frame);
    }
    decode_all(&mut ap, 0.0, &mut out);
    assert!(out.is_empty(), "{out:?}");
    assert_eq!(ap.stats().frames_for_others, 4);
    ap.advance(0.1).unwrap();
    assert_eq!(ap.applied_command_m_s2(), 0.0);
}

#[test]
fn garbage_is_counted_and_never_panics() {
    let mut ap = vehicle(1);
    let mut gcs = Gcs::new();
    let good = gcs.frame(MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
        target_system: 1,
        target_component: 1,
    }));
    let mut bad_crc = good.clone();
    bad_crc[10] ^= 0xff;
    let mut unknown_id = good.clone();
    unknown_id[7..10].copy_from_slice(&[0x11, 0x22, 0x33]);
    let inputs: Vec<Vec<u8>> = vec![
        vec![],
        vec![0xfd],
        vec![0xfe, 0xff, 0, 0],
        b"hello, vehicle".to_vec(),
        good[..good.len() - 1].to_vec(),
        [good.as_slice(), &[0u8]].concat(),
        bad_crc,
        unknown_id,
    ];
    for input in &inputs {
        ap.handle_frame(0.0, input);
    }
    assert_eq!(ap.stats().frames_in, inputs.len() as u64);
    assert_eq!(ap.stats().frames_unknown_id, 1);
    assert_eq!(ap.stats().frames_malformed, inputs.len() as u64 - 1);
    assert!(ap.poll_transmit().is_none());
    // Pseudo-random bytes (a fixed LCG), with valid start bytes sprinkled in.
    let mut x: u64 = 0x2545_f491_4f6c_dd1d;
    for len in 0..2000usize {
        let bytes: Vec<u8> = (0..len % 300)
            .map(|i| {
                x = x.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
                if i == 0 {
                    [0xfd, 0xfe][len % 2]
                } else {
                    (x >> 33) as u8
                }
            })
            .collect();
        ap.handle_frame(0.0, &bytes);
    }
    ap.advance(1.0).unwrap();
}

#[test]
fn leaving_the_envelope_is_an_error_once_and_leaves_a_defined_vehicle() {
    let mut ap = vehicle(1);
    let mut gcs = Gcs::new();
    let mut out = Vec::new();
    let absurd = gcs.accel_command(1, 400.0);
    deliver(&mut ap, 0.1, &absurd, &mut out);
    let mut error = None;
    let mut t = 0.1;
    while t < 3.0 && error.is_none() {
        t += 0.01;
        if let Err(e) = ap.advance(t) {
            error = Some(e);
        }
    }
    let error = error.expect("a 400 m/s² command leaves the envelope within 3 s");
    assert!(
        matches!(error, AutopilotError::Envelope { sysid: 1, .. }),
        "{error}"
    );
    assert!(ap.failure().is_some());
    let frozen = ap.truth();
    assert!(frozen.altitude_m.is_finite() && frozen.alpha_rad.is_finite());
    out.clear();
    decode_all(&mut ap, t, &mut out);
    assert!(
        out.iter()
            .any(|r| matches!(r.message, MavMessage::STATUSTEXT(_)))
    );
    // Afterwards: no more errors, heartbeats say FLIGHT_TERMINATION, the sim stays put.
    out.clear();
    let frozen_until = t + 3.0;
    while ap.next_deadline_s() <= frozen_until {
        let deadline = ap.next_deadline_s();
        ap.advance(deadline)
            .expect("only the transition is an error");
        decode_all(&mut ap, deadline, &mut out);
    }
    assert_eq!(ap.truth(), frozen);
    let beats: Vec<&HEARTBEAT_DATA> = out
        .iter()
        .filter_map(|r| match &r.message {
            MavMessage::HEARTBEAT(d) => Some(d),
            _ => None,
        })
        .collect();
    assert_eq!(beats.len(), 3);
    assert!(
        beats
            .iter()
            .all(|b| b.system_status == MavState::MAV_STATE_FLIGHT_TERMINATION)
    );
    assert_eq!(count_id(&out, UCAV_STATE_DATA::ID), 0);
    // Still answers parameters.
    out.clear();
    let list = gcs.frame(MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
        target_system: 1,
        target_component: 1,
    }));
    ap.handle_frame(frozen_until, &list);
    decode_all(&mut ap, frozen_until, &mut out);
    assert_eq!(param_values(&out).len(), Param::ALL.len());
}

#[test]
fn bad_configs_are_refused_with_the_key() {
    let airframe = Airframe::load("ucav-a").unwrap();
    let cases = [
        AutopilotConfig {
            sysid: 0,
            ..AutopilotConfig::default()
        },
        AutopilotConfig {
            command_timeout_s: f64::NAN,
            ..AutopilotConfig::default()
        },
        AutopilotConfig {
            sim_dt_s: 0.0,
            ..AutopilotConfig::default()
        },
    ];
    for (cfg, key) in cases
        .into_iter()
        .zip(["sysid", "command_timeout_s", "sim_dt_s"])
    {
        let err = SimAutopilot::new(airframe.clone(), cfg).err().unwrap();
        assert!(err.to_string().contains(key), "{err}");
    }
    let too_high = AutopilotConfig {
        initial_altitude_m: Some(30_000.0),
        ..AutopilotConfig::default()
    };
    let err = SimAutopilot::new(airframe, too_high).err().unwrap();
    assert!(matches!(err, AutopilotError::Start { .. }), "{err}");
}

#[test]
fn two_vehicles_have_disjoint_streams_and_commands() {
    let mut one = vehicle(1);
    let mut two = vehicle(2);
    let mut gcs = Gcs::new();
    let command = gcs.accel_command(2, 3.0);
    let (mut out_one, mut out_two) = (Vec::new(), Vec::new());
    // Both vehicles see every uplink frame, as on a shared link.
    deliver(&mut one, 0.5, &command, &mut out_one);
    deliver(&mut two, 0.5, &command, &mut out_two);
    run_until(&mut one, 3.0, &mut out_one);
    run_until(&mut two, 3.0, &mut out_two);
    assert!(out_one.iter().all(|r| r.sysid == 1));
    assert!(out_two.iter().all(|r| r.sysid == 2));
    assert_eq!(out_one.len(), out_two.len());
    assert_eq!(one.applied_command_m_s2(), 0.0);
    assert_eq!(two.applied_command_m_s2(), 3.0);
    assert!(two.truth().altitude_m > one.truth().altitude_m + 1.0);
}

#[test]
fn home_position_on_request_and_in_air_state() {
    let mut ap = vehicle(1);
    let mut gcs = Gcs::new();
    let mut out = Vec::new();
    run_until(&mut ap, 2.0, &mut out);
    assert_eq!(count_id(&out, HOME_POSITION_DATA::ID), 0, "off by default");
    assert!(out.iter().any(|r| matches!(
        &r.message,
        MavMessage::EXTENDED_SYS_STATE(d)
            if d.landed_state == ucavlink_dialect::ucav::MavLandedState::MAV_LANDED_STATE_IN_AIR
    )));
    out.clear();
    let request = gcs.command_long(
        1,
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        [HOME_POSITION_DATA::ID as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    ap.handle_frame(2.0, &request);
    decode_all(&mut ap, 2.0, &mut out);
    let home = out
        .iter()
        .find_map(|r| match &r.message {
            MavMessage::HOME_POSITION(d) => Some(d.clone()),
            _ => None,
        })
        .expect("HOME_POSITION after the ACK");
    assert_eq!(home.latitude, 473_977_420);
    assert_eq!(home.altitude, 8_000_000);
}

#[test]
fn a_stalled_caller_gets_no_burst_of_stale_samples() {
    let mut ap = vehicle(1);
    let mut out = Vec::new();
    run_until(&mut ap, 1.0, &mut out);
    out.clear();
    // Nobody called for 3 s: the sim catches up every step, only the last 0.5 s is sent.
    ap.advance(4.0).unwrap();
    decode_all(&mut ap, 4.0, &mut out);
    assert_eq!(ap.stats().sim_steps, 4000);
    let states = ucav_states(&out);
    assert_eq!(states.len(), 26, "3.50 … 4.00 s at 50 Hz");
    assert!(states[0].time_usec >= 3_500_000);
    assert!(ap.stats().stream_samples_skipped > 0);
}

#[test]
fn formation_members_start_apart_with_their_own_ids() {
    let airframe = Airframe::load("ucav-a").unwrap();
    let mut positions = Vec::new();
    for sysid in [1u8, 2, 3] {
        let cfg = AutopilotConfig::formation_member(sysid);
        assert_eq!(cfg.sysid, sysid);
        let mut ap = SimAutopilot::new(airframe.clone(), cfg).unwrap();
        let mut out = Vec::new();
        run_until(&mut ap, 0.0, &mut out);
        let gpi = out
            .iter()
            .find_map(|r| match &r.message {
                MavMessage::GLOBAL_POSITION_INT(d) => Some(d.clone()),
                _ => None,
            })
            .unwrap();
        positions.push(gpi.lat);
    }
    // 300 m of latitude is about 26 960 units of 1e-7 degree.
    for pair in positions.windows(2) {
        let north_m = f64::from(pair[1] - pair[0]) * 1e-7_f64.to_radians() * 6_378_137.0;
        assert!((north_m - FORMATION_SPACING_M).abs() < 0.5, "{north_m}");
    }
}

// ---- sensors ----

/// Every downlink frame's raw bytes over [0, `until_s`].
fn raw_frames(ap: &mut SimAutopilot, until_s: f64) -> Vec<Vec<u8>> {
    let mut frames = Vec::new();
    loop {
        let deadline_s = ap.next_deadline_s();
        if deadline_s > until_s {
            break;
        }
        ap.advance(deadline_s).expect("stays in the envelope");
        while let Some(bytes) = ap.poll_transmit() {
            frames.push(bytes);
        }
    }
    frames
}

fn seeded_vehicle(seed: u64) -> SimAutopilot {
    let airframe = Airframe::load("ucav-a").expect("built-in airframe");
    let cfg = AutopilotConfig {
        initial_altitude_m: Some(8000.0),
        sensor_seed: seed,
        ..AutopilotConfig::default()
    };
    SimAutopilot::new(airframe, cfg).expect("trims at 8000 m")
}

#[test]
fn same_sensor_seed_same_bytes_other_seed_other_bytes() {
    let a = raw_frames(&mut seeded_vehicle(42), 1.0);
    assert_eq!(a, raw_frames(&mut seeded_vehicle(42), 1.0));
    let b = raw_frames(&mut seeded_vehicle(43), 1.0);
    assert_eq!(a.len(), b.len());
    assert_ne!(a, b);
    // Only the sensed messages differ: UCAV_STATE, the truth, is the same frame for frame.
    let truth_frames = |frames: &[Vec<u8>]| {
        frames
            .iter()
            .filter(|f| FrameView::new(f).unwrap().msgid() == UCAV_STATE_DATA::ID)
            .cloned()
            .collect::<Vec<_>>()
    };
    assert_eq!(truth_frames(&a), truth_frames(&b));
}

#[test]
fn ideal_sensors_emit_the_exact_telemetry_at_every_step() {
    let mut ap = ideal_vehicle(1);
    let mut gcs = Gcs::new();
    let mut out = Vec::new();
    deliver(&mut ap, 0.2, &gcs.accel_command(1, 2.0), &mut out);
    out.clear();
    // (0.2, 1.2) s: stop half a step before the samples at 1.2 s.
    run_until(&mut ap, 1.1995, &mut out);
    for kind in StreamKind::ALL {
        let per_s = match kind {
            StreamKind::SystemTime => 50,
            kind if kind.default_interval_s() == Some(0.02) => 1000,
            kind => kind
                .default_interval_s()
                .map_or(0, |interval_s| (1.0 / interval_s).round() as usize),
        };
        let n = count_id(&out, kind.msgid());
        // One second's worth, give or take the sample at the window's edge.
        assert!(n.abs_diff(per_s) <= 1, "{kind:?}: {n} vs {per_s}");
    }
    assert_eq!(
        ap.stream_interval_s(StreamKind::GlobalPositionInt),
        Some(0.001)
    );
    // Each position message carries the truth of its own step, to the field's resolution.
    let mut truth_by_us = BTreeMap::new();
    for r in &out {
        if let MavMessage::UCAV_STATE(d) = &r.message {
            truth_by_us.insert(d.time_usec, d.clone());
        }
    }
    let mut checked = 0;
    for r in &out {
        match &r.message {
            MavMessage::GLOBAL_POSITION_INT(g) => {
                let truth = &truth_by_us[&(u64::from(g.time_boot_ms) * 1000)];
                assert!((f64::from(g.alt) / 1e3 - f64::from(truth.altitude_m)).abs() < 2e-3);
                assert_eq!(g.vz, (-f64::from(truth.climb_m_s) * 100.0).round() as i16);
                checked += 1;
            }
            MavMessage::LOCAL_POSITION_NED(l) => {
                let truth = &truth_by_us[&(u64::from(l.time_boot_ms) * 1000)];
                assert!((f64::from(l.vz) + f64::from(truth.climb_m_s)).abs() < 1e-5);
            }
            MavMessage::HIGHRES_IMU(imu) => {
                let truth = &truth_by_us[&imu.time_usec];
                assert_eq!(imu.pressure_alt, truth.altitude_m);
            }
            _ => {}
        }
    }
    assert!(checked >= 999, "{checked}");
}

#[test]
fn imu_and_attitude_go_out_before_the_position_messages_of_their_instant() {
    for mut ap in [vehicle(1), ideal_vehicle(1)] {
        let mut out = Vec::new();
        run_until(&mut ap, 0.5, &mut out);
        // The instant each message reports, µs, and whether it is IMU/attitude.
        let mut seen_position_at_us = None;
        let mut checked = 0;
        for r in &out {
            let (t_us, is_imu) = match &r.message {
                MavMessage::ATTITUDE(d) => (u64::from(d.time_boot_ms) * 1000, true),
                MavMessage::HIGHRES_IMU(d) => (d.time_usec, true),
                MavMessage::GLOBAL_POSITION_INT(d) => (u64::from(d.time_boot_ms) * 1000, false),
                MavMessage::LOCAL_POSITION_NED(d) => (u64::from(d.time_boot_ms) * 1000, false),
                MavMessage::ALTITUDE(d) => (d.time_usec, false),
                _ => continue,
            };
            if is_imu {
                assert_ne!(
                    seen_position_at_us,
                    Some(t_us),
                    "IMU after position at {t_us}"
                );
            } else {
                seen_position_at_us = Some(t_us);
                checked += 1;
            }
        }
        assert!(checked > 50);
    }
}

#[test]
fn realistic_messages_of_one_instant_agree_and_carry_noise() {
    let mut ap = vehicle(1);
    let mut out = Vec::new();
    run_until(&mut ap, 10.0, &mut out);
    let start_m = 8000.0;
    let mut residuals_m = Vec::new();
    let mut truth_alt_m = 0.0;
    let mut instant_alt_m: Option<f64> = None;
    let mut instant_climb_m_s: Option<f64> = None;
    let agree = |alt_m: f64, tolerance_m: f64, instant: &mut Option<f64>| match instant {
        Some(first) => assert!((alt_m - *first).abs() < tolerance_m, "{alt_m} vs {first}"),
        None => *instant = Some(alt_m),
    };
    for r in &out {
        match &r.message {
            // HIGHRES_IMU is the first sensed altitude of each instant: start afresh.
            MavMessage::HIGHRES_IMU(imu) => {
                instant_alt_m = Some(f64::from(imu.pressure_alt));
                instant_climb_m_s = None;
            }
            MavMessage::GLOBAL_POSITION_INT(g) => {
                agree(f64::from(g.alt) / 1e3, 1e-3, &mut instant_alt_m);
                agree(
                    f64::from(g.relative_alt) / 1e3 + start_m,
                    2e-3,
                    &mut instant_alt_m,
                );
                agree(-f64::from(g.vz) / 100.0, 0.006, &mut instant_climb_m_s);
            }
            MavMessage::LOCAL_POSITION_NED(l) => {
                agree(start_m - f64::from(l.z), 2e-3, &mut instant_alt_m);
                agree(-f64::from(l.vz), 0.006, &mut instant_climb_m_s);
            }
            MavMessage::VFR_HUD(v) => {
                agree(f64::from(v.alt), 2e-3, &mut instant_alt_m);
                agree(f64::from(v.climb), 0.006, &mut instant_climb_m_s);
            }
            MavMessage::ALTITUDE(a) => {
                agree(f64::from(a.altitude_amsl), 2e-3, &mut instant_alt_m);
                agree(
                    f64::from(a.altitude_relative) + start_m,
                    2e-3,
                    &mut instant_alt_m,
                );
                truth_alt_m = f64::NAN; // UCAV_STATE follows: the truth of this instant
            }
            MavMessage::UCAV_STATE(s) if truth_alt_m.is_nan() => {
                truth_alt_m = f64::from(s.altitude_m);
                if let Some(alt_m) = instant_alt_m {
                    residuals_m.push(alt_m - truth_alt_m);
                }
            }
            _ => {}
        }
    }
    // 0, 0.02, …, 10 s.
    assert_eq!(residuals_m.len(), 501);
    let rms = (residuals_m.iter().map(|r| r * r).sum::<f64>() / 501.0).sqrt();
    // 0.3 m white noise plus a 10 s drift of σ 0.06 m.
    assert!(rms > 0.2 && rms < 0.5, "altitude noise rms {rms}");
}

#[test]
fn set_sensors_switches_an_unstarted_vehicle_to_ideal() {
    let mut ap = vehicle(1);
    ap.set_sensors(SensorConfig::Ideal, 0).unwrap();
    assert_eq!(ap.stream_interval_s(StreamKind::Altitude), Some(0.001));
    assert_eq!(ap.stream_interval_s(StreamKind::VfrHud), Some(0.1));
    let mut out = Vec::new();
    run_until(&mut ap, 0.0095, &mut out);
    assert_eq!(count_id(&out, ALTITUDE_DATA::ID), 10);
    let bad = SensorConfig::Realistic(crate::sim::RealisticSensors {
        baro_noise_m: f64::NAN,
        ..Default::default()
    });
    let msg = ap.set_sensors(bad, 0).unwrap_err().to_string();
    assert!(msg.contains("baro_noise_m"), "{msg}");
}
