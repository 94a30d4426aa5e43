//! Setpoints through the engine (docs/design.md, "MAVLink"): the built-in vehicle flown by a
//! ground station with climb-rate and altitude targets across the paper link; the shown error
//! with the setpoints given to the predictor against the same flight with them withheld.
use ucavlink::gateway::compensate::command_of;
use ucavlink::gateway::core::builtin_vehicle;
use ucavlink::gateway::stats::ShownError;
use ucavlink::gateway::{CoreOptions, GatewayCore, Peer, UdpEndpoint, VehicleSetup};
use ucavlink::link::LinkProfile;
use ucavlink::proto::Encoder;
use ucavlink::sim::SensorConfig;
use ucavlink_dialect::ucav::{
    MANUAL_CONTROL_DATA, MavFrame, MavMessage, PositionTargetTypemask,
    SET_POSITION_TARGET_LOCAL_NED_DATA,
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

/// The climb is what a setpoint foretells (measured: climb ×0.53 for a climb-rate setpoint,
/// ×0.61 for an altitude one); the altitude error stays at the noisy telemetry's floor and
/// must not grow (measured ×0.96, ×0.94).
fn assert_setpoint_helps(on: &ShownError, off: &ShownError) {
    assert!(
        on.compensated_climb_rms_m_s < 0.7 * off.compensated_climb_rms_m_s,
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
