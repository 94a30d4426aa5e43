//! Setpoints through the engine (docs/design.md, "MAVLink"): the built-in vehicle flown by a
//! ground station with climb-rate and altitude targets across the paper link; the shown error
//! with the setpoints given to the predictor against the same flight with them withheld.
use ucavlink::estimate::Setpoint;
use ucavlink::gateway::compensate::command_of;
use ucavlink::gateway::core::builtin_vehicle;
use ucavlink::gateway::stats::ShownError;
use ucavlink::gateway::{CoreOptions, GatewayCore, Peer, UdpEndpoint, VehicleSetup};
use ucavlink::link::LinkProfile;
use ucavlink::proto::Encoder;
use ucavlink::sim::SensorConfig;
use ucavlink_dialect::ucav::{
    COMMAND_INT_DATA, COMMAND_LONG_DATA, GLOBAL_POSITION_INT_DATA, HEARTBEAT_DATA,
    MANUAL_CONTROL_DATA, MISSION_ACK_DATA, MISSION_CLEAR_ALL_DATA, MISSION_COUNT_DATA,
    MISSION_CURRENT_DATA, MISSION_ITEM_INT_DATA, MISSION_ITEM_REACHED_DATA, MavAutopilot, MavCmd,
    MavFrame, MavMessage, MavMissionResult, MavModeFlag, MavType, PositionTargetTypemask,
    RC_CHANNELS_OVERRIDE_DATA, SET_ATTITUDE_TARGET_DATA, SET_POSITION_TARGET_LOCAL_NED_DATA,
};

const GCS: &str = "127.0.0.1:14550";
/// The ground station's command rate, Hz.
const COMMAND_RATE_HZ: f64 = 10.0;

/// x, y, z and vx, vy ignored, vz given; every acceleration and yaw ignored.
const VELOCITY_MASK: u16 = 0b1101_1100_0111;
/// x, y, z given; every velocity, acceleration and yaw ignored.
const POSITION_MASK: u16 = 0b1101_1111_1000;

fn target(type_mask: u16, z: f32, vz: f32) -> MavMessage {
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        z,
        vz,
        type_mask: PositionTargetTypemask::from_bits_retain(type_mask),
        target_system: 1,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        ..Default::default()
    })
}

/// A level in −1..1 for step `i` (SplitMix64): setpoints no model of the past motion foresees.
fn level(i: u64) -> f64 {
    let mut z = i.wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    2.0 * ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64 - 1.0
}

/// Climb rates held for 2 s each, within ±2 m/s up.
fn climb_profile(t_s: f64) -> MavMessage {
    let climb = 2.0 * level((t_s / 2.0) as u64);
    target(VELOCITY_MASK, 0.0, -climb as f32)
}

/// Altitudes held for 6 s each, within ±10 m of the start.
fn altitude_profile(t_s: f64) -> MavMessage {
    let altitude = 10.0 * level((t_s / 6.0) as u64);
    target(POSITION_MASK, -altitude as f32, 0.0)
}

/// The built-in UCAV-A flown for `duration_s` by a ground station sending `profile` at 10 Hz
/// over the paper link, compensating; `setpoints`: whether the predictor is given them.
fn flight(
    profile: fn(f64) -> MavMessage,
    setpoints: bool,
    sensors: SensorConfig,
    duration_s: f64,
) -> ShownError {
    let gcs = GCS.parse().unwrap();
    let mut vehicle = builtin_vehicle("ucav-a", 1.7e9).unwrap();
    vehicle.set_sensors(sensors, 7).unwrap();
    let mut o = CoreOptions::new(
        vec![UdpEndpoint::Out(gcs)],
        VehicleSetup::Builtin(Box::new(vehicle)),
        LinkProfile::load("paper").unwrap(),
    );
    o.setpoints = setpoints;
    let mut core = GatewayCore::new(o).unwrap();
    let client = Peer::Gcs {
        endpoint: 0,
        addr: gcs,
    };
    let mut encoder = Encoder::new(255, 190);
    let mut next_command_s = 0.0;
    loop {
        let deadline = core.next_deadline_s().unwrap_or(f64::INFINITY);
        let t = deadline.min(next_command_s);
        if t > duration_s {
            break;
        }
        if t == next_command_s {
            core.handle_datagram(t, client, &encoder.encode(&profile(t)));
            next_command_s += 1.0 / COMMAND_RATE_HZ;
        } else {
            core.handle_timeout(t);
        }
        while core.poll_transmit().is_some() {}
    }
    assert!(
        core.builtin_failure().is_none(),
        "the vehicle stayed flying"
    );
    core.report()
        .shown_error
        .expect("truth known for the built-in vehicle")
}

/// The errors with and without the setpoints, and the delayed telemetry's.
fn compare(profile: fn(f64) -> MavMessage, sensors: SensorConfig) -> (ShownError, ShownError) {
    let (on, off) = std::thread::scope(|s| {
        let on = s.spawn(|| flight(profile, true, sensors, 60.0));
        let off = s.spawn(|| flight(profile, false, sensors, 60.0));
        (on.join().unwrap(), off.join().unwrap())
    });
    eprintln!(
        "wired: H {:.4} m, V_y {:.4} m/s; withheld: H {:.4} m, V_y {:.4} m/s; \
         delayed: H {:.4} m, V_y {:.4} m/s",
        on.compensated_altitude_rms_m,
        on.compensated_climb_rms_m_s,
        off.compensated_altitude_rms_m,
        off.compensated_climb_rms_m_s,
        on.delayed_altitude_rms_m,
        on.delayed_climb_rms_m_s
    );
    (on, off)
}

/// The climb is what a setpoint foretells (measured, noisy: climb ×0.58 for a climb-rate
/// setpoint, ×0.71 for an altitude one; with four a_y terms in the model ×0.53 and ×0.68, the
/// same error with the setpoint, but the vehicle's own motion forecast less well without it);
/// the altitude error stays at the noisy telemetry's floor and must not grow (measured ×0.96,
/// ×0.94).
fn assert_setpoint_helps(on: &ShownError, off: &ShownError) {
    assert!(
        on.compensated_climb_rms_m_s < 0.75 * off.compensated_climb_rms_m_s,
        "climb {} vs {} withheld",
        on.compensated_climb_rms_m_s,
        off.compensated_climb_rms_m_s
    );
    assert!(
        on.compensated_altitude_rms_m < off.compensated_altitude_rms_m,
        "altitude {} vs {} withheld",
        on.compensated_altitude_rms_m,
        off.compensated_altitude_rms_m
    );
    // Both far better than the delayed telemetry, whatever the predictor is told.
    for e in [on, off] {
        assert!(e.compensated_climb_rms_m_s < 0.7 * e.delayed_climb_rms_m_s);
    }
}

/// Exact sensors (1 kHz, no noise) and the realistic default (noisy altitude, climb and IMU).
fn sensors() -> [(&'static str, SensorConfig); 2] {
    [
        ("exact", SensorConfig::Ideal),
        ("noisy", SensorConfig::default()),
    ]
}

#[test]
fn a_climb_rate_setpoint_improves_the_shown_climb() {
    for (name, sensors) in sensors() {
        eprint!("{name}: ");
        let (on, off) = compare(climb_profile, sensors);
        assert_setpoint_helps(&on, &off);
    }
}

#[test]
fn an_altitude_setpoint_improves_the_shown_climb() {
    for (name, sensors) in sensors() {
        eprint!("{name}: ");
        let (on, off) = compare(altitude_profile, sensors);
        assert_setpoint_helps(&on, &off);
    }
}

/// Climb-rate and altitude targets in turn, 6 s each: every change of form restarts the
/// identification of the response.
fn mixed_profile(t_s: f64) -> MavMessage {
    if ((t_s / 6.0) as u64).is_multiple_of(2) {
        altitude_profile(t_s)
    } else {
        climb_profile(t_s)
    }
}

/// Each change of form restarts the identification of the response, from the twin told no
/// setpoints (measured, exact: altitude ×0.80, climb ×0.76 of withholding; noisy: climb
/// ×0.92, and the altitude at the filtered telemetry's floor in both, 0.177 m, ×1.001): never
/// worse than withholding by more than that floor's 1 %.
#[test]
fn changing_the_setpoint_form_does_not_harm() {
    for (name, sensors) in sensors() {
        eprint!("{name}: ");
        let (on, off) = compare(mixed_profile, sensors);
        let pairs = [
            (on.compensated_climb_rms_m_s, off.compensated_climb_rms_m_s),
            (
                on.compensated_altitude_rms_m,
                off.compensated_altitude_rms_m,
            ),
        ];
        for (state, (on, off)) in ["climb", "altitude"].iter().zip(pairs) {
            assert!(on <= 1.01 * off, "{name} {state}: {on} vs {off} withheld");
        }
    }
}

/// MANUAL_CONTROL x is MAVLink's pitch stick: forward (x > 0) is nose down. The built-in
/// vehicle flies it so, and the predictor is told the same acceleration.
#[test]
fn the_pitch_stick_means_the_same_to_the_vehicle_and_the_predictor() {
    let gcs = GCS.parse().unwrap();
    let client = Peer::Gcs {
        endpoint: 0,
        addr: gcs,
    };
    let mut encoder = Encoder::new(255, 190);
    for x in [600i16, -1000] {
        let o = CoreOptions::new(
            vec![UdpEndpoint::Out(gcs)],
            VehicleSetup::Builtin(Box::new(builtin_vehicle("ucav-a", 1.7e9).unwrap())),
            LinkProfile::load("zero").unwrap(),
        );
        let mut core = GatewayCore::new(o).unwrap();
        let msg = MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
            x,
            target: 1,
            ..Default::default()
        });
        core.handle_datagram(1.0, client, &encoder.encode(&msg));
        core.handle_timeout(1.5);
        let flown = core.builtin_command_m_s2().unwrap();
        let told = command_of(&msg, 1, 5.0).unwrap();
        assert_eq!(flown, told, "x = {x}");
        assert_eq!(flown.signum(), -f64::from(x).signum(), "x = {x}: {flown}");
    }
}

// ---- every command form, through the engine with an external vehicle the test plays ----

/// The vehicle's clock: its boot was this long before the gateway's time 0, s.
const VEHICLE_CLOCK_AHEAD_S: f64 = 100.0;
/// Where the vehicle's GLOBAL_POSITION_INT puts it: alt − relative_alt is home.
const HOME_MSL_M: f64 = 100.0;
const RELATIVE_ALT_M: f64 = 50.0;

/// A gateway on the paper link in front of an external vehicle (system 1) that the test plays:
/// the vehicle streams GLOBAL_POSITION_INT at 10 Hz and says what it is told to say; the
/// ground station sends what a test gives it.
struct External {
    core: GatewayCore,
    gcs: Encoder,
    vehicle: Encoder,
    t_s: f64,
}

impl External {
    fn new() -> Self {
        let o = CoreOptions::new(
            vec![UdpEndpoint::Out(GCS.parse().unwrap())],
            VehicleSetup::External { fixed: None },
            LinkProfile::load("paper").unwrap(),
        );
        let mut e = External {
            core: GatewayCore::new(o).unwrap(),
            gcs: Encoder::new(255, 190),
            vehicle: Encoder::new(1, 1),
            t_s: 0.0,
        };
        e.vehicle_says(&heartbeat(MavType::MAV_TYPE_FIXED_WING, FBWA));
        e.run(1.0);
        e
    }

    fn vehicle_says(&mut self, msg: &MavMessage) {
        let bytes = self.vehicle.encode(msg);
        self.core
            .handle_datagram(self.t_s, Peer::Vehicle(VEHICLE.parse().unwrap()), &bytes);
    }

    fn gcs_says(&mut self, msg: &MavMessage) {
        let bytes = self.gcs.encode(msg);
        let client = Peer::Gcs {
            endpoint: 0,
            addr: GCS.parse().unwrap(),
        };
        self.core.handle_datagram(self.t_s, client, &bytes);
        self.run(0.0);
    }

    /// Runs the gateway for `duration_s` (past the link's 0.6 s to see what the vehicle said),
    /// the vehicle streaming its position.
    fn run(&mut self, duration_s: f64) {
        let end_s = self.t_s + duration_s;
        loop {
            let next_sample_s = ((self.t_s * 10.0).floor() + 1.0) / 10.0;
            let deadline = self.core.next_deadline_s().unwrap_or(f64::INFINITY);
            let t = deadline.min(next_sample_s);
            if t > end_s {
                break;
            }
            self.t_s = t;
            if t == next_sample_s {
                let position = position((t + VEHICLE_CLOCK_AHEAD_S) * 1e3);
                self.vehicle_says(&position);
            } else {
                self.core.handle_timeout(t);
            }
            while self.core.poll_transmit().is_some() {}
        }
        self.t_s = end_s;
    }

    /// The setpoint the predictors hold now.
    fn told(&self) -> Option<Setpoint> {
        self.core.told_setpoint().map(|(_, s)| s)
    }

    /// The altitude (MSL) the predictors were told, m.
    fn told_altitude_m(&self) -> Option<f64> {
        match self.told()? {
            Setpoint::Altitude(m) => Some(m),
            other => panic!("not an altitude: {other:?}"),
        }
    }

    /// A command from the ground station: the predictors are told it on the vehicle's clock
    /// as it reaches the vehicle (the paper link's uplink is instant).
    fn command(&mut self, msg: &MavMessage) -> Option<Setpoint> {
        self.run(0.05);
        let sent_s = self.t_s;
        self.gcs_says(msg);
        let (t_s, setpoint) = self.core.told_setpoint()?;
        let vehicle_s = sent_s + VEHICLE_CLOCK_AHEAD_S;
        (t_s > vehicle_s - 0.01).then_some(())?;
        assert!(t_s < vehicle_s + 0.01, "told at {t_s}, sent at {vehicle_s}");
        Some(setpoint)
    }
}

const VEHICLE: &str = "127.0.0.1:14560";
/// ArduPlane's FBWA and AUTO custom modes.
const FBWA: u32 = 5;
const AUTO: u32 = 10;

fn heartbeat(mavtype: MavType, custom_mode: u32) -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
        mavtype,
        custom_mode,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        ..Default::default()
    })
}

fn position(time_boot_ms: f64) -> MavMessage {
    MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
        time_boot_ms: time_boot_ms as u32,
        alt: ((HOME_MSL_M + RELATIVE_ALT_M) * 1e3) as i32,
        relative_alt: (RELATIVE_ALT_M * 1e3) as i32,
        ..Default::default()
    })
}

#[allow(deprecated)] // The _INT frames are what ground stations send.
const RELATIVE_INT: MavFrame = MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT;

fn mission_item(seq: u16, z: f32) -> MavMessage {
    MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
        seq,
        command: MavCmd::MAV_CMD_NAV_WAYPOINT,
        z,
        frame: RELATIVE_INT,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    })
}

fn mission_current(seq: u16) -> MavMessage {
    MavMessage::MISSION_CURRENT(MISSION_CURRENT_DATA {
        seq,
        ..Default::default()
    })
}

fn mission_ack() -> MavMessage {
    MavMessage::MISSION_ACK(MISSION_ACK_DATA {
        target_system: 255,
        target_component: 190,
        mavtype: MavMissionResult::MAV_MISSION_ACCEPTED,
        ..Default::default()
    })
}

/// A ground station uploads waypoints at 60, 90 and 120 m above home (MISSION_COUNT, then
/// MISSION_ITEM_INT each), the vehicle accepts; returns the gateway, the vehicle flying the
/// mission in AUTO at item 0.
fn flying_a_mission() -> External {
    let mut e = External::new();
    e.gcs_says(&MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: 3,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    }));
    for (seq, z) in [(0, 60.0), (1, 90.0), (2, 120.0)] {
        e.gcs_says(&mission_item(seq, z));
    }
    e.vehicle_says(&mission_ack());
    e.vehicle_says(&mission_current(0));
    e.run(1.0);
    assert_eq!(e.told(), None, "a mission outside AUTO is no setpoint");
    // The ground station asks for AUTO; the vehicle's HEARTBEAT says it is in it.
    e.gcs_says(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        command: MavCmd::MAV_CMD_DO_SET_MODE,
        param1: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as f32,
        param2: AUTO as f32,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    }));
    e.vehicle_says(&heartbeat(MavType::MAV_TYPE_FIXED_WING, AUTO));
    e.run(1.0);
    e
}

/// The altitude the predictors are told follows MISSION_CURRENT and MISSION_ITEM_REACHED,
/// from the frame the items name (relative: above the home GLOBAL_POSITION_INT gives).
#[test]
fn a_mission_in_auto_tells_the_predictors_each_item_altitude() {
    let mut e = flying_a_mission();
    assert_eq!(e.told_altitude_m(), Some(HOME_MSL_M + 60.0));
    e.vehicle_says(&MavMessage::MISSION_ITEM_REACHED(
        MISSION_ITEM_REACHED_DATA { seq: 0 },
    ));
    e.run(1.0);
    assert_eq!(e.told_altitude_m(), Some(HOME_MSL_M + 90.0), "reached 0");
    e.vehicle_says(&mission_current(2));
    e.run(1.0);
    assert_eq!(e.told_altitude_m(), Some(HOME_MSL_M + 120.0), "current 2");
}

/// The mission's end leaves no stale altitude target: the last item reached, AUTO left, or
/// the mission cleared.
#[test]
fn the_end_of_a_mission_ends_its_altitude_target() {
    let reached_last = MavMessage::MISSION_ITEM_REACHED(MISSION_ITEM_REACHED_DATA { seq: 2 });
    let ends: [(&str, Vec<(bool, MavMessage)>); 3] = [
        (
            "the last item reached",
            // (the vehicle goes on naming the last item: still the end)
            vec![
                (false, mission_current(2)),
                (false, reached_last),
                (false, mission_current(2)),
            ],
        ),
        (
            "AUTO left",
            vec![(false, heartbeat(MavType::MAV_TYPE_FIXED_WING, FBWA))],
        ),
        (
            "the mission cleared",
            vec![
                (
                    true,
                    MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA {
                        target_system: 1,
                        target_component: 1,
                        ..Default::default()
                    }),
                ),
                (false, mission_ack()),
            ],
        ),
    ];
    for (name, messages) in ends {
        let mut e = flying_a_mission();
        assert!(e.told().is_some(), "{name}: flying the mission");
        for (from_gcs, msg) in &messages {
            if *from_gcs {
                e.gcs_says(msg);
            } else {
                e.vehicle_says(msg);
            }
        }
        e.run(1.0);
        assert_eq!(e.told(), None, "{name}");
    }
}

/// COMMAND_LONG DO_CHANGE_ALTITUDE (param2 its frame), COMMAND_INT DO_REPOSITION (z in the
/// frame the command names) and COMMAND_LONG DO_REPOSITION (param7 MSL).
#[test]
fn altitude_commands_tell_the_predictors_the_altitude() {
    let mut e = External::new();
    let long = |command, param1, param2, param7| {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command,
            param1,
            param2,
            param7,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        })
    };
    let relative = MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT as u32 as f32;
    let change = long(MavCmd::MAV_CMD_DO_CHANGE_ALTITUDE, 80.0, relative, 0.0);
    assert_eq!(
        e.command(&change),
        Some(Setpoint::Altitude(HOME_MSL_M + 80.0))
    );
    let reposition = MavMessage::COMMAND_INT(COMMAND_INT_DATA {
        command: MavCmd::MAV_CMD_DO_REPOSITION,
        frame: RELATIVE_INT,
        param1: -1.0,
        z: 65.0,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    });
    assert_eq!(
        e.command(&reposition),
        Some(Setpoint::Altitude(HOME_MSL_M + 65.0))
    );
    let msl = long(MavCmd::MAV_CMD_DO_REPOSITION, -1.0, 0.0, 420.0);
    assert_eq!(e.command(&msl), Some(Setpoint::Altitude(420.0)));
    // Another system's command is not this vehicle's.
    let mut other = change.clone();
    if let MavMessage::COMMAND_LONG(d) = &mut other {
        d.target_system = 2;
    }
    assert_eq!(e.command(&other), None);
}

fn manual(x: i16, z: i16) -> MavMessage {
    MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
        x,
        z,
        target: 1,
        ..Default::default()
    })
}

fn rc(chan2_raw: u16, chan3_raw: u16) -> MavMessage {
    MavMessage::RC_CHANNELS_OVERRIDE(RC_CHANNELS_OVERRIDE_DATA {
        chan2_raw,
        chan3_raw,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    })
}

fn attitude(pitch_rad: f64, thrust: f32) -> MavMessage {
    let q = [(pitch_rad / 2.0).cos(), 0.0, (pitch_rad / 2.0).sin(), 0.0].map(|c| c as f32);
    MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
        q,
        thrust,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    })
}

/// An aircraft climbs by pitch: MANUAL_CONTROL x (forward: nose down), RC channel 2, an
/// attitude target's pitch. Its HEARTBEAT saying QUADROTOR makes z the stick (throttle, 500
/// the neutral), channel 3 and the thrust what counts, and x nothing.
#[test]
fn sticks_overrides_and_attitude_targets_per_vehicle_type() {
    let mut e = External::new();
    assert_eq!(e.command(&manual(600, 900)), Some(Setpoint::Stick(-0.6)));
    assert_eq!(e.command(&rc(1750, 1100)), Some(Setpoint::Stick(0.5)));
    let pitch = 10f64.to_radians();
    // (apart from the stick by more than the time an attitude target goes beside another)
    e.run(1.5);
    let Some(Setpoint::Pitch(p)) = e.command(&attitude(pitch, 0.3)) else {
        panic!("an aircraft's attitude target is its pitch");
    };
    assert!((p - pitch).abs() < 1e-6, "{p}");
    e.vehicle_says(&heartbeat(MavType::MAV_TYPE_QUADROTOR, 0));
    e.run(1.0);
    assert_eq!(e.command(&manual(600, 750)), Some(Setpoint::Stick(0.5)));
    assert_eq!(
        e.command(&manual(600, i16::MAX)),
        None,
        "x is not a multirotor's"
    );
    assert_eq!(e.command(&rc(1750, 1900)), Some(Setpoint::Stick(0.8)));
    e.run(1.5);
    assert_eq!(
        e.command(&attitude(pitch, 0.75)),
        Some(Setpoint::Thrust(0.75))
    );
}

/// A pitch target sent beside a velocity target (a turn's bank with it) does not replace it:
/// the vehicle flies the velocity vertically.
#[test]
fn an_attitude_target_beside_a_velocity_target_does_not_replace_it() {
    let mut e = External::new();
    assert_eq!(
        e.command(&target(VELOCITY_MASK, 0.0, -1.5)),
        Some(Setpoint::Climb(1.5))
    );
    e.run(0.2);
    assert_eq!(e.command(&attitude(0.1, 0.5)), None);
    assert_eq!(e.told(), Some(Setpoint::Climb(1.5)));
}
