//! Vertical setpoints from every command form pilots and autopilots use (acceleration, position
//! and velocity targets under any type_mask, attitude targets, sticks, RC overrides, altitude
//! commands), and [`SetpointTracker`], which follows missions and the flight mode to answer the
//! altitude an AUTO vehicle is flying to (docs/design.md, "MAVLink").

use ucavlink_dialect::ucav::{
    AttitudeTargetTypemask, HEARTBEAT_DATA, MavAutopilot, MavCmd, MavFrame, MavMessage,
    MavMissionResult, MavMissionType, MavModeFlag, MavType, MissionState, PositionTargetTypemask,
};

/// What an altitude is measured from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum AltitudeFrame {
    /// Above mean sea level.
    Msl,
    /// Above the home position.
    Relative,
    /// Above the local NED origin (−z).
    Local,
}

/// The vertical channel a command drives, in the units and sense named (up is positive).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum VerticalSetpoint {
    /// Vertical acceleration, m/s² up.
    Accel(f64),
    /// Climb rate, m/s up.
    Climb(f64),
    /// Altitude, m, in the frame the command names.
    Altitude {
        /// The altitude, m.
        m: f64,
        /// What it is measured from.
        frame: AltitudeFrame,
    },
    /// Pitch attitude, rad, nose up.
    Pitch(f64),
    /// Normalised thrust, 0..1.
    Thrust(f64),
    /// Vertical stick, −1..1: +1 full nose-up (aircraft pitch) or full climb (multirotor
    /// throttle, 0 = the neutral mid stick).
    Stick(f64),
}

impl VerticalSetpoint {
    /// The form, in a word: `accel`, `climb`, `altitude`, `pitch`, `thrust` or `stick`.
    pub fn form(&self) -> &'static str {
        match self {
            VerticalSetpoint::Accel(_) => "accel",
            VerticalSetpoint::Climb(_) => "climb",
            VerticalSetpoint::Altitude { .. } => "altitude",
            VerticalSetpoint::Pitch(_) => "pitch",
            VerticalSetpoint::Thrust(_) => "thrust",
            VerticalSetpoint::Stick(_) => "stick",
        }
    }
}

/// A setpoint and the system it is addressed to (0: broadcast).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Setpoint {
    /// The system the command is addressed to (0: broadcast).
    pub target_system: u8,
    /// Its vertical channel.
    pub vertical: VerticalSetpoint,
}

/// How a vehicle turns sticks and attitude into height: by pitch (aircraft) or by thrust
/// (multirotors, helicopters).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum VehicleClass {
    /// A fixed-wing aircraft: MANUAL_CONTROL x is pitch.
    Aircraft,
    /// A multirotor or helicopter: MANUAL_CONTROL z is thrust.
    Multirotor,
}

impl VehicleClass {
    /// The class of a HEARTBEAT type.
    pub fn of(mav_type: MavType) -> Self {
        use MavType::*;
        match mav_type {
            MAV_TYPE_QUADROTOR
            | MAV_TYPE_COAXIAL
            | MAV_TYPE_HELICOPTER
            | MAV_TYPE_HEXAROTOR
            | MAV_TYPE_OCTOROTOR
            | MAV_TYPE_TRICOPTER
            | MAV_TYPE_DODECAROTOR
            | MAV_TYPE_DECAROTOR
            | MAV_TYPE_GENERIC_MULTIROTOR => VehicleClass::Multirotor,
            _ => VehicleClass::Aircraft,
        }
    }
}

/// The vehicle commands are read for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Vehicle {
    /// The vehicle's system id.
    pub sysid: u8,
    /// What kind of vehicle it is (from its HEARTBEAT).
    pub class: VehicleClass,
}

/// RC PWM at neutral and the half range, µs.
const PWM_MID_US: f64 = 1500.0;
const PWM_HALF_RANGE_US: f64 = 500.0;
/// MANUAL_CONTROL full scale, and the throttle (z) neutral a multirotor holds height at.
const MANUAL_FULL_SCALE: f64 = 1000.0;
const MANUAL_THROTTLE_NEUTRAL: f64 = 500.0;
/// Command ids below this are NAV commands (MAV_CMD_NAV_LAST): they set where the vehicle flies.
const NAV_CMD_LAST: u32 = MavCmd::MAV_CMD_NAV_LAST as u32;

/// The vertical setpoint a pilot or GCS message addressed to `vehicle` carries: the channel the
/// vehicle would follow. Messages for another system, and released or unused axes, give None.
pub fn setpoint_of(msg: &MavMessage, vehicle: &Vehicle) -> Option<Setpoint> {
    let (target_system, vertical) = match msg {
        MavMessage::UCAV_ACCEL_COMMAND(d) => (
            d.target_system,
            Some(VerticalSetpoint::Accel(f64::from(d.accel_cmd_m_s2))),
        ),
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(d) => {
            let altitude = match d.coordinate_frame {
                // Offset and body frames make z relative to where the vehicle is now.
                MavFrame::MAV_FRAME_LOCAL_NED => Some((-f64::from(d.z), AltitudeFrame::Local)),
                _ => None,
            };
            (
                d.target_system,
                position_target(d.type_mask, altitude, d.coordinate_frame, d.vz, d.afz),
            )
        }
        MavMessage::SET_POSITION_TARGET_GLOBAL_INT(d) => {
            let altitude = altitude_frame(d.coordinate_frame as u32).map(|f| (f64::from(d.alt), f));
            (
                d.target_system,
                position_target(d.type_mask, altitude, d.coordinate_frame, d.vz, d.afz),
            )
        }
        MavMessage::SET_ATTITUDE_TARGET(d) => {
            use AttitudeTargetTypemask as A;
            let has = |flag| d.type_mask.contains(flag);
            let vertical = match vehicle.class {
                VehicleClass::Aircraft if !has(A::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE) => {
                    pitch_of_quaternion(d.q.map(f64::from)).map(VerticalSetpoint::Pitch)
                }
                VehicleClass::Multirotor if !has(A::ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE) => {
                    // thrust_body is FRD: upward thrust is −z.
                    let thrust = if has(A::ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET) {
                        -d.thrust_body[2]
                    } else {
                        d.thrust
                    };
                    Some(VerticalSetpoint::Thrust(f64::from(thrust).clamp(0.0, 1.0)))
                }
                _ => None,
            };
            (d.target_system, vertical)
        }
        MavMessage::MANUAL_CONTROL(d) => {
            // INT16_MAX marks an unused axis. x is the pitch stick, positive forward (nose
            // down); z the throttle, 0..1000.
            let vertical = match vehicle.class {
                VehicleClass::Aircraft => {
                    (d.x != i16::MAX).then(|| -f64::from(d.x) / MANUAL_FULL_SCALE)
                }
                VehicleClass::Multirotor => (d.z != i16::MAX).then(|| {
                    (f64::from(d.z) - MANUAL_THROTTLE_NEUTRAL)
                        / (MANUAL_FULL_SCALE - MANUAL_THROTTLE_NEUTRAL)
                }),
            };
            (
                d.target,
                vertical.map(|s| VerticalSetpoint::Stick(s.clamp(-1.0, 1.0))),
            )
        }
        MavMessage::RC_CHANNELS_OVERRIDE(d) => {
            // Channel 2 pitch (high PWM: nose up), channel 3 throttle; 0 and UINT16_MAX hand
            // the channel back to the radio.
            let pwm = match vehicle.class {
                VehicleClass::Aircraft => d.chan2_raw,
                VehicleClass::Multirotor => d.chan3_raw,
            };
            let vertical = (pwm != 0 && pwm != u16::MAX).then(|| {
                VerticalSetpoint::Stick(
                    ((f64::from(pwm) - PWM_MID_US) / PWM_HALF_RANGE_US).clamp(-1.0, 1.0),
                )
            });
            (d.target_system, vertical)
        }
        MavMessage::COMMAND_LONG(d) => {
            let vertical = match d.command {
                MavCmd::MAV_CMD_DO_CHANGE_ALTITUDE => change_altitude(d.param1, d.param2),
                // COMMAND_LONG has no frame field: param7 is MSL.
                MavCmd::MAV_CMD_DO_REPOSITION => altitude(d.param7, Some(AltitudeFrame::Msl)),
                _ => None,
            };
            (d.target_system, vertical)
        }
        MavMessage::COMMAND_INT(d) => {
            let vertical = match d.command {
                MavCmd::MAV_CMD_DO_CHANGE_ALTITUDE => change_altitude(d.param1, d.param2),
                MavCmd::MAV_CMD_DO_REPOSITION => altitude(d.z, altitude_frame(d.frame as u32)),
                _ => None,
            };
            (d.target_system, vertical)
        }
        // ArduPilot's guided "fly to": a mission item with current = 2, outside any upload.
        MavMessage::MISSION_ITEM_INT(d) if d.current == 2 => (
            d.target_system,
            altitude(d.z, altitude_frame(d.frame as u32)),
        ),
        _ => return None,
    };
    let addressed = target_system == 0 || target_system == vehicle.sysid;
    let vertical = vertical.filter(|v| addressed && is_finite(v))?;
    Some(Setpoint {
        target_system,
        vertical,
    })
}

fn is_finite(v: &VerticalSetpoint) -> bool {
    use VerticalSetpoint::*;
    match *v {
        Accel(x) | Climb(x) | Pitch(x) | Thrust(x) | Stick(x) | Altitude { m: x, .. } => {
            x.is_finite()
        }
    }
}

/// The frame of an altitude given with a MAV_FRAME number; None for terrain and local frames,
/// whose altitude needs a terrain model or an origin.
#[allow(deprecated)] // The _INT frames are superseded, yet what autopilots and GCSs still send.
fn altitude_frame(frame: u32) -> Option<AltitudeFrame> {
    const MSL: [MavFrame; 2] = [MavFrame::MAV_FRAME_GLOBAL, MavFrame::MAV_FRAME_GLOBAL_INT];
    const RELATIVE: [MavFrame; 2] = [
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    ];
    if MSL.iter().any(|&f| f as u32 == frame) {
        Some(AltitudeFrame::Msl)
    } else if RELATIVE.iter().any(|&f| f as u32 == frame) {
        Some(AltitudeFrame::Relative)
    } else {
        None
    }
}

/// An altitude setpoint; NaN means "keep the current altitude" in MAVLink commands.
fn altitude(m: f32, frame: Option<AltitudeFrame>) -> Option<VerticalSetpoint> {
    let m = f64::from(m);
    frame
        .filter(|_| m.is_finite())
        .map(|frame| VerticalSetpoint::Altitude { m, frame })
}

/// MAV_CMD_DO_CHANGE_ALTITUDE: param1 the altitude, param2 its MAV_FRAME.
fn change_altitude(param1: f32, param2: f32) -> Option<VerticalSetpoint> {
    let frame = (param2 >= 0.0 && param2.fract() == 0.0).then_some(param2 as u32)?;
    altitude(param1, altitude_frame(frame))
}

/// Is the frame's z axis down (NED), up (ENU/FLU), or not earth-vertical (FRD body frames)?
fn up_sign(frame: MavFrame) -> Option<f64> {
    use MavFrame::*;
    match frame {
        MAV_FRAME_LOCAL_ENU | MAV_FRAME_LOCAL_FLU => Some(1.0),
        MAV_FRAME_BODY_FRD | MAV_FRAME_LOCAL_FRD => None,
        _ => Some(-1.0),
    }
}

/// The vertical channel of a position target: the position if not ignored, else the velocity,
/// else the acceleration (a force — FORCE_SET — is not an acceleration we can use).
fn position_target(
    mask: PositionTargetTypemask,
    altitude: Option<(f64, AltitudeFrame)>,
    frame: MavFrame,
    vz: f32,
    afz: f32,
) -> Option<VerticalSetpoint> {
    use PositionTargetTypemask as M;
    if !mask.contains(M::POSITION_TARGET_TYPEMASK_Z_IGNORE) {
        return altitude.map(|(m, frame)| VerticalSetpoint::Altitude { m, frame });
    }
    let up = up_sign(frame)?;
    if !mask.contains(M::POSITION_TARGET_TYPEMASK_VZ_IGNORE) {
        Some(VerticalSetpoint::Climb(up * f64::from(vz)))
    } else if !mask.contains(M::POSITION_TARGET_TYPEMASK_AZ_IGNORE)
        && !mask.contains(M::POSITION_TARGET_TYPEMASK_FORCE_SET)
    {
        Some(VerticalSetpoint::Accel(up * f64::from(afz)))
    } else {
        None
    }
}

/// Pitch (rad, nose up) of a body→NED quaternion (w, x, y, z).
fn pitch_of_quaternion(q: [f64; 4]) -> Option<f64> {
    let norm2: f64 = q.iter().map(|c| c * c).sum();
    if norm2.is_nan() || norm2 <= 1e-12 {
        return None;
    }
    let [w, x, y, z] = q;
    Some((2.0 * (w * y - x * z) / norm2).clamp(-1.0, 1.0).asin())
}

/// What a mission item does to the altitude target.
#[derive(Clone, Copy, Debug, PartialEq)]
enum ItemAltitude {
    Sets(f64, AltitudeFrame),
    /// A NAV item whose altitude we cannot name (RTL, terrain frames): the target is unknown.
    Unknown,
    /// A DO/condition item: the previous NAV item's altitude holds.
    Keeps,
}

impl ItemAltitude {
    fn of(command: MavCmd, frame: u32, param1: f32, z: f32) -> Self {
        use MavCmd::*;
        let known = |m: f32| match altitude(m, altitude_frame(frame)) {
            Some(VerticalSetpoint::Altitude { m, frame }) => ItemAltitude::Sets(m, frame),
            _ => ItemAltitude::Unknown,
        };
        match command {
            MAV_CMD_DO_CHANGE_ALTITUDE => known(param1),
            MAV_CMD_NAV_WAYPOINT
            | MAV_CMD_NAV_LOITER_UNLIM
            | MAV_CMD_NAV_LOITER_TURNS
            | MAV_CMD_NAV_LOITER_TIME
            | MAV_CMD_NAV_LAND
            | MAV_CMD_NAV_TAKEOFF
            | MAV_CMD_NAV_LOITER_TO_ALT
            | MAV_CMD_NAV_SPLINE_WAYPOINT
            | MAV_CMD_NAV_VTOL_TAKEOFF
            | MAV_CMD_NAV_VTOL_LAND => known(z),
            c if (c as u32) < NAV_CMD_LAST => ItemAltitude::Unknown,
            _ => ItemAltitude::Keeps,
        }
    }
}

/// A mission being transferred: `count` items by sequence number.
#[derive(Clone, Debug, Default)]
struct Transfer {
    items: Vec<Option<ItemAltitude>>,
}

impl Transfer {
    fn new(count: u16) -> Self {
        Self {
            items: vec![None; usize::from(count)],
        }
    }
    fn put(&mut self, seq: u16, item: ItemAltitude) {
        if let Some(slot) = self.items.get_mut(usize::from(seq)) {
            *slot = Some(item);
        }
    }
    fn complete(&self) -> Option<Vec<ItemAltitude>> {
        self.items.iter().copied().collect()
    }
}

/// Follows what the vehicle is told and what it reports: direct commands on the uplink, mission
/// uploads (committed when the vehicle accepts them) and downloads, the current item (from
/// MISSION_CURRENT and MISSION_ITEM_REACHED), the mission's end and whether the vehicle is in
/// AUTO, to answer the altitude a mission is flying to.
#[derive(Clone, Debug)]
pub struct SetpointTracker {
    vehicle: Vehicle,
    mission: Vec<ItemAltitude>,
    upload: Option<Transfer>,
    download: Option<Transfer>,
    clear_pending: bool,
    current_seq: Option<u16>,
    /// The last item was reached (or the vehicle says the mission is complete): what the
    /// vehicle flies next is its own choice (loiter, RTL), not an item's altitude.
    finished: bool,
    auto: bool,
}

impl SetpointTracker {
    /// Tracks `vehicle_sysid`, taken for an aircraft until its HEARTBEAT says otherwise.
    pub fn new(vehicle_sysid: u8) -> Self {
        Self {
            vehicle: Vehicle {
                sysid: vehicle_sysid,
                class: VehicleClass::Aircraft,
            },
            mission: Vec::new(),
            upload: None,
            download: None,
            clear_pending: false,
            current_seq: None,
            finished: false,
            auto: false,
        }
    }

    /// The vehicle as last heard.
    pub fn vehicle(&self) -> Vehicle {
        self.vehicle
    }

    /// The vehicle speaks with another system id (an external vehicle, once heard).
    pub fn set_vehicle_sysid(&mut self, sysid: u8) {
        self.vehicle.sysid = sysid;
    }

    /// Whether the vehicle flies a mission (AUTO).
    pub fn in_auto(&self) -> bool {
        self.auto
    }

    fn is_mission(&self, target: u8, mission_type: MavMissionType) -> bool {
        (target == 0 || target == self.vehicle.sysid)
            && mission_type == MavMissionType::MAV_MISSION_TYPE_MISSION
    }

    /// Feeds a message going to the vehicle; answers the setpoint it carries, if any.
    pub fn on_uplink(&mut self, msg: &MavMessage) -> Option<Setpoint> {
        match msg {
            MavMessage::MISSION_COUNT(d) if self.is_mission(d.target_system, d.mission_type) => {
                self.upload = Some(Transfer::new(d.count));
            }
            MavMessage::MISSION_ITEM_INT(d)
                if d.current != 2 && self.is_mission(d.target_system, d.mission_type) =>
            {
                let item = ItemAltitude::of(d.command, d.frame as u32, d.param1, d.z);
                if let Some(u) = self.upload.as_mut() {
                    u.put(d.seq, item);
                }
            }
            #[allow(deprecated)] // Superseded by MISSION_ITEM_INT; older GCSs still upload it.
            MavMessage::MISSION_ITEM(d) if self.is_mission(d.target_system, d.mission_type) => {
                let item = ItemAltitude::of(d.command, d.frame as u32, d.param1, d.z);
                if let Some(u) = self.upload.as_mut() {
                    u.put(d.seq, item);
                }
            }
            MavMessage::MISSION_CLEAR_ALL(d)
                if self.is_mission(d.target_system, d.mission_type) =>
            {
                self.clear_pending = true;
            }
            _ => {}
        }
        setpoint_of(msg, &self.vehicle)
    }

    /// Feeds a message from `sender_sysid` on the way to the ground stations.
    pub fn on_downlink(&mut self, sender_sysid: u8, msg: &MavMessage) {
        if sender_sysid != self.vehicle.sysid {
            return;
        }
        let mission = MavMissionType::MAV_MISSION_TYPE_MISSION;
        match msg {
            // Components other than the flight controller (cameras, gimbals) say INVALID.
            MavMessage::HEARTBEAT(d) if d.autopilot != MavAutopilot::MAV_AUTOPILOT_INVALID => {
                self.vehicle.class = VehicleClass::of(d.mavtype);
                self.auto = is_auto(d);
            }
            MavMessage::MISSION_CURRENT(d) => {
                match d.mission_state {
                    MissionState::MISSION_STATE_COMPLETE => self.finished = true,
                    MissionState::MISSION_STATE_NO_MISSION => self.mission.clear(),
                    // (older autopilots say nothing of the state: a new item is progress)
                    _ if self.current_seq != Some(d.seq) => self.finished = false,
                    _ => {}
                }
                // UINT16_MAX: no mission on the vehicle.
                if d.total == u16::MAX {
                    self.mission.clear();
                }
                self.current_seq = Some(d.seq);
            }
            MavMessage::MISSION_ITEM_REACHED(d) => {
                // Reached: on to the next item (the MISSION_CURRENT that follows says so, or
                // names a jump's target), or the end.
                if usize::from(d.seq) + 1 >= self.mission.len() {
                    self.finished = true;
                    self.current_seq = Some(d.seq);
                } else {
                    self.current_seq = Some(d.seq + 1);
                }
            }
            MavMessage::MISSION_ACK(d) if d.mission_type == mission => {
                let accepted = d.mavtype == MavMissionResult::MAV_MISSION_ACCEPTED;
                if let Some(items) = self.upload.take().and_then(|u| u.complete())
                    && accepted
                {
                    self.commit(items);
                } else if self.clear_pending && accepted {
                    self.mission.clear();
                }
                self.clear_pending = false;
            }
            // A ground station downloading the mission shows us the vehicle's own copy.
            MavMessage::MISSION_COUNT(d) if d.mission_type == mission => {
                self.download = Some(Transfer::new(d.count));
            }
            MavMessage::MISSION_ITEM_INT(d) if d.mission_type == mission => {
                if let Some(t) = self.download.as_mut() {
                    t.put(
                        d.seq,
                        ItemAltitude::of(d.command, d.frame as u32, d.param1, d.z),
                    );
                    if let Some(items) = t.complete() {
                        self.commit(items);
                        self.download = None;
                    }
                }
            }
            _ => {}
        }
    }

    /// A mission the vehicle holds now (uploaded and accepted, or downloaded).
    fn commit(&mut self, items: Vec<ItemAltitude>) {
        self.mission = items;
        self.finished = false;
    }

    /// In AUTO, the altitude of the active mission item (or of the NAV item before it); None
    /// outside AUTO, once the mission is finished or cleared, and for items without one.
    pub fn mission_setpoint(&self) -> Option<Setpoint> {
        if !self.auto || self.finished {
            return None;
        }
        let seq = usize::from(self.current_seq?);
        let active = self.mission.get(..=seq)?.iter().rev();
        for item in active {
            match *item {
                ItemAltitude::Sets(m, frame) => {
                    return Some(Setpoint {
                        target_system: self.vehicle.sysid,
                        vertical: VerticalSetpoint::Altitude { m, frame },
                    });
                }
                ItemAltitude::Unknown => return None,
                ItemAltitude::Keeps => {}
            }
        }
        None
    }
}

/// ArduPilot's AUTO custom modes: Plane and Rover 10, Copter and Sub 3.
const ARDUPILOT_AUTO_FIXED_WING: u32 = 10;
const ARDUPILOT_AUTO_COPTER: u32 = 3;
/// PX4's custom_mode: main mode in byte 2, sub mode in byte 3; AUTO = 4, AUTO_MISSION = 4.
const PX4_MAIN_MODE_AUTO: u32 = 4;
const PX4_SUB_MODE_AUTO_MISSION: u32 = 4;

/// Is the vehicle flying its mission? ArduPilot never sets MAV_MODE_FLAG_AUTO_ENABLED, so its
/// and PX4's custom modes are read; other autopilots by the flag.
fn is_auto(hb: &HEARTBEAT_DATA) -> bool {
    match hb.autopilot {
        MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA => {
            let auto = match VehicleClass::of(hb.mavtype) {
                VehicleClass::Multirotor => ARDUPILOT_AUTO_COPTER,
                VehicleClass::Aircraft if hb.mavtype == MavType::MAV_TYPE_SUBMARINE => {
                    ARDUPILOT_AUTO_COPTER
                }
                VehicleClass::Aircraft => ARDUPILOT_AUTO_FIXED_WING,
            };
            hb.custom_mode == auto
        }
        MavAutopilot::MAV_AUTOPILOT_PX4 => {
            (hb.custom_mode >> 16) & 0xFF == PX4_MAIN_MODE_AUTO
                && (hb.custom_mode >> 24) & 0xFF == PX4_SUB_MODE_AUTO_MISSION
        }
        _ => hb
            .base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_AUTO_ENABLED),
    }
}

#[cfg(test)]
#[allow(deprecated)] // The _INT frames real senders use.
mod tests {
    use super::*;
    use VerticalSetpoint::*;
    use ucavlink_dialect::ucav::{
        COMMAND_INT_DATA, COMMAND_LONG_DATA, MANUAL_CONTROL_DATA, MISSION_ACK_DATA,
        MISSION_CLEAR_ALL_DATA, MISSION_COUNT_DATA, MISSION_CURRENT_DATA, MISSION_ITEM_INT_DATA,
        MISSION_ITEM_REACHED_DATA, RC_CHANNELS_OVERRIDE_DATA, SET_ATTITUDE_TARGET_DATA,
        SET_POSITION_TARGET_GLOBAL_INT_DATA, SET_POSITION_TARGET_LOCAL_NED_DATA,
        UCAV_ACCEL_COMMAND_DATA,
    };

    const PLANE: Vehicle = Vehicle {
        sysid: 1,
        class: VehicleClass::Aircraft,
    };
    const COPTER: Vehicle = Vehicle {
        sysid: 1,
        class: VehicleClass::Multirotor,
    };

    fn vertical(msg: &MavMessage, vehicle: &Vehicle) -> Option<VerticalSetpoint> {
        setpoint_of(msg, vehicle).map(|s| s.vertical)
    }

    fn mask(ignore: &[PositionTargetTypemask]) -> PositionTargetTypemask {
        ignore
            .iter()
            .fold(PositionTargetTypemask::empty(), |m, &f| m | f)
    }

    fn local(type_mask: PositionTargetTypemask, frame: MavFrame) -> MavMessage {
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
            z: -120.0,
            vz: -2.0,
            afz: 0.75,
            type_mask,
            target_system: 1,
            coordinate_frame: frame,
            ..Default::default()
        })
    }

    #[test]
    fn acceleration_command_is_addressed() {
        let cmd = |target_system| {
            MavMessage::UCAV_ACCEL_COMMAND(UCAV_ACCEL_COMMAND_DATA {
                accel_cmd_m_s2: 2.5,
                target_system,
                ..Default::default()
            })
        };
        let s = setpoint_of(&cmd(1), &PLANE).unwrap();
        assert_eq!((s.target_system, s.vertical), (1, Accel(2.5)));
        assert_eq!(vertical(&cmd(0), &PLANE), Some(Accel(2.5)), "broadcast");
        assert_eq!(vertical(&cmd(2), &PLANE), None, "another vehicle's");
    }

    #[test]
    fn local_position_target_follows_the_type_mask() {
        use PositionTargetTypemask as M;
        let xy = [
            M::POSITION_TARGET_TYPEMASK_X_IGNORE,
            M::POSITION_TARGET_TYPEMASK_Y_IGNORE,
        ];
        let z = M::POSITION_TARGET_TYPEMASK_Z_IGNORE;
        let vz = M::POSITION_TARGET_TYPEMASK_VZ_IGNORE;
        let az = M::POSITION_TARGET_TYPEMASK_AZ_IGNORE;
        let ned = MavFrame::MAV_FRAME_LOCAL_NED;
        // Every channel given: the position wins (NED z down: −120 m is 120 m up).
        let altitude = Altitude {
            m: 120.0,
            frame: AltitudeFrame::Local,
        };
        assert_eq!(vertical(&local(mask(&xy), ned), &PLANE), Some(altitude));
        assert_eq!(vertical(&local(mask(&[z]), ned), &PLANE), Some(Climb(2.0)));
        assert_eq!(
            vertical(&local(mask(&[z, vz]), ned), &PLANE),
            Some(Accel(-0.75))
        );
        assert_eq!(vertical(&local(mask(&[z, vz, az]), ned), &PLANE), None);
        let force = mask(&[z, vz, M::POSITION_TARGET_TYPEMASK_FORCE_SET]);
        assert_eq!(vertical(&local(force, ned), &PLANE), None, "a force");
        // The acceleration-only mask ucavlink's pilots send.
        let accel_only = PositionTargetTypemask::from_bits_truncate(3135);
        assert_eq!(
            vertical(&local(accel_only, ned), &PLANE),
            Some(Accel(-0.75))
        );
        // An offset frame's z is not an altitude; its velocity still is a climb rate.
        let offset = MavFrame::MAV_FRAME_BODY_OFFSET_NED;
        assert_eq!(vertical(&local(mask(&xy), offset), &PLANE), None);
        assert_eq!(
            vertical(&local(mask(&[z]), offset), &PLANE),
            Some(Climb(2.0))
        );
        // ENU is z up; FRD body axes are not vertical at all.
        let enu = MavFrame::MAV_FRAME_LOCAL_ENU;
        assert_eq!(vertical(&local(mask(&[z]), enu), &PLANE), Some(Climb(-2.0)));
        let frd = MavFrame::MAV_FRAME_BODY_FRD;
        assert_eq!(vertical(&local(mask(&[z]), frd), &PLANE), None);
    }

    #[test]
    fn global_position_target_frames() {
        use PositionTargetTypemask as M;
        let global = |frame, type_mask| {
            MavMessage::SET_POSITION_TARGET_GLOBAL_INT(SET_POSITION_TARGET_GLOBAL_INT_DATA {
                alt: 350.0,
                vz: 1.5,
                afz: -3.0,
                type_mask,
                coordinate_frame: frame,
                ..Default::default()
            })
        };
        let none = PositionTargetTypemask::empty();
        let rel = MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT;
        let at = |frame| Some(Altitude { m: 350.0, frame });
        assert_eq!(
            vertical(&global(rel, none), &PLANE),
            at(AltitudeFrame::Relative)
        );
        let msl = MavFrame::MAV_FRAME_GLOBAL_INT;
        assert_eq!(vertical(&global(msl, none), &PLANE), at(AltitudeFrame::Msl));
        let terrain = MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT_INT;
        assert_eq!(vertical(&global(terrain, none), &PLANE), None);
        let z = M::POSITION_TARGET_TYPEMASK_Z_IGNORE;
        assert_eq!(vertical(&global(msl, z), &PLANE), Some(Climb(-1.5)));
        let vz = M::POSITION_TARGET_TYPEMASK_VZ_IGNORE;
        assert_eq!(vertical(&global(msl, z | vz), &PLANE), Some(Accel(3.0)));
    }

    #[test]
    fn attitude_target_gives_pitch_or_thrust() {
        let pitch = 10f64.to_radians();
        let q = [(pitch / 2.0).cos(), 0.0, (pitch / 2.0).sin(), 0.0].map(|c| c as f32);
        let target = |type_mask| {
            MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
                q,
                thrust: 0.5,
                thrust_body: [0.0, 0.0, -0.45],
                type_mask,
                ..Default::default()
            })
        };
        use AttitudeTargetTypemask as A;
        let all = A::empty();
        let Some(Pitch(p)) = vertical(&target(all), &PLANE) else {
            panic!("an aircraft follows the pitch");
        };
        assert!((p - pitch).abs() < 1e-6, "{p}");
        assert_eq!(vertical(&target(all), &COPTER), Some(Thrust(0.5)));
        let body = A::ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET;
        let Some(Thrust(t)) = vertical(&target(body), &COPTER) else {
            panic!("thrust_body");
        };
        assert!((t - 0.45).abs() < 1e-6);
        let no_attitude = A::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE;
        assert_eq!(vertical(&target(no_attitude), &PLANE), None);
        let no_throttle = A::ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE;
        assert_eq!(vertical(&target(no_throttle), &COPTER), None);
        let zero_q = MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA::default());
        assert_eq!(vertical(&zero_q, &PLANE), None, "an invalid quaternion");
    }

    #[test]
    fn manual_control_per_vehicle_type() {
        let manual = |x, z| {
            MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
                x,
                z,
                target: 1,
                ..Default::default()
            })
        };
        // Stick forward is nose down.
        assert_eq!(vertical(&manual(500, 0), &PLANE), Some(Stick(-0.5)));
        assert_eq!(vertical(&manual(-1000, 0), &PLANE), Some(Stick(1.0)));
        assert_eq!(vertical(&manual(i16::MAX, 0), &PLANE), None, "x unused");
        // Throttle 500 is the neutral, height-holding stick.
        assert_eq!(vertical(&manual(0, 750), &COPTER), Some(Stick(0.5)));
        assert_eq!(vertical(&manual(0, 500), &COPTER), Some(Stick(0.0)));
        assert_eq!(vertical(&manual(0, 0), &COPTER), Some(Stick(-1.0)));
        assert_eq!(vertical(&manual(300, i16::MAX), &COPTER), None, "z unused");
    }

    #[test]
    fn rc_override_and_released_channels() {
        let rc = |chan2_raw, chan3_raw| {
            MavMessage::RC_CHANNELS_OVERRIDE(RC_CHANNELS_OVERRIDE_DATA {
                chan2_raw,
                chan3_raw,
                target_system: 1,
                ..Default::default()
            })
        };
        assert_eq!(vertical(&rc(1750, 1100), &PLANE), Some(Stick(0.5)));
        assert_eq!(vertical(&rc(1250, 1900), &COPTER), Some(Stick(0.8)));
        assert_eq!(vertical(&rc(2300, 0), &PLANE), Some(Stick(1.0)), "clamped");
        for released in [0, u16::MAX] {
            assert_eq!(vertical(&rc(released, 1500), &PLANE), None);
            assert_eq!(vertical(&rc(1500, released), &COPTER), None);
        }
    }

    #[test]
    fn altitude_commands() {
        let long = |command, param1, param2, param7, target_system| {
            MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                command,
                param1,
                param2,
                param7,
                target_system,
                ..Default::default()
            })
        };
        let change = MavCmd::MAV_CMD_DO_CHANGE_ALTITUDE;
        let rel = MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT as u32 as f32;
        let relative = |m| {
            Some(Altitude {
                m,
                frame: AltitudeFrame::Relative,
            })
        };
        assert_eq!(
            vertical(&long(change, 80.0, rel, 0.0, 1), &PLANE),
            relative(80.0)
        );
        assert_eq!(vertical(&long(change, 80.0, rel, 0.0, 3), &PLANE), None);
        assert_eq!(
            vertical(&long(change, 80.0, 10.0, 0.0, 1), &PLANE),
            None,
            "terrain"
        );
        let reposition = MavCmd::MAV_CMD_DO_REPOSITION;
        assert_eq!(
            vertical(&long(reposition, -1.0, 0.0, 420.0, 1), &PLANE),
            Some(Altitude {
                m: 420.0,
                frame: AltitudeFrame::Msl
            })
        );
        assert_eq!(
            vertical(&long(reposition, -1.0, 0.0, f32::NAN, 1), &PLANE),
            None
        );
        let int = |command, frame, param1, param2, z| {
            MavMessage::COMMAND_INT(COMMAND_INT_DATA {
                command,
                frame,
                param1,
                param2,
                z,
                target_system: 1,
                ..Default::default()
            })
        };
        let rel_int = MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT;
        assert_eq!(
            vertical(&int(reposition, rel_int, 0.0, 0.0, 65.0), &PLANE),
            relative(65.0)
        );
        assert_eq!(
            vertical(&int(change, rel_int, 90.0, rel, 0.0), &PLANE),
            relative(90.0)
        );
        let other = MavCmd::MAV_CMD_DO_CHANGE_SPEED;
        assert_eq!(vertical(&int(other, rel_int, 90.0, rel, 0.0), &PLANE), None);
    }

    fn item(seq: u16, command: MavCmd, z: f32) -> MavMessage {
        MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
            seq,
            command,
            z,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            target_system: 1,
            ..Default::default()
        })
    }

    fn heartbeat(autopilot: MavAutopilot, mavtype: MavType, custom_mode: u32) -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            autopilot,
            mavtype,
            custom_mode,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            ..Default::default()
        })
    }

    fn ack(result: MavMissionResult) -> MavMessage {
        MavMessage::MISSION_ACK(MISSION_ACK_DATA {
            mavtype: result,
            ..Default::default()
        })
    }

    fn current(seq: u16) -> MavMessage {
        MavMessage::MISSION_CURRENT(MISSION_CURRENT_DATA {
            seq,
            ..Default::default()
        })
    }

    fn upload(t: &mut SetpointTracker, items: &[MavMessage]) {
        t.on_uplink(&MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: items.len() as u16,
            target_system: 1,
            ..Default::default()
        }));
        for i in items {
            assert_eq!(t.on_uplink(i), None, "an upload is no direct command");
        }
    }

    fn plan() -> Vec<MavMessage> {
        use MavCmd::*;
        vec![
            item(0, MAV_CMD_NAV_WAYPOINT, 0.0),
            item(1, MAV_CMD_NAV_TAKEOFF, 50.0),
            item(2, MAV_CMD_DO_CHANGE_SPEED, 0.0),
            item(3, MAV_CMD_NAV_WAYPOINT, 120.0),
            item(4, MAV_CMD_NAV_RETURN_TO_LAUNCH, 0.0),
        ]
    }

    #[test]
    fn mission_altitude_in_auto() {
        let ap = MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA;
        let plane = MavType::MAV_TYPE_FIXED_WING;
        let mut t = SetpointTracker::new(1);
        upload(&mut t, &plan());
        t.on_downlink(1, &ack(MavMissionResult::MAV_MISSION_ACCEPTED));
        t.on_downlink(1, &current(2));
        assert_eq!(t.mission_setpoint(), None, "not in AUTO yet");
        // ArduPlane AUTO is custom mode 10.
        t.on_downlink(1, &heartbeat(ap, plane, 10));
        assert!(t.in_auto());
        let alt = |m| {
            Some(Altitude {
                m,
                frame: AltitudeFrame::Relative,
            })
        };
        // Item 2 changes the speed: the takeoff's altitude still holds.
        assert_eq!(t.mission_setpoint().map(|s| s.vertical), alt(50.0));
        t.on_downlink(1, &current(3));
        assert_eq!(t.mission_setpoint().map(|s| s.vertical), alt(120.0));
        t.on_downlink(1, &current(4));
        assert_eq!(
            t.mission_setpoint(),
            None,
            "RTL's altitude is the vehicle's own"
        );
        t.on_downlink(1, &current(3));
        // Another system's heartbeat changes nothing; FBWA (5) leaves AUTO.
        t.on_downlink(2, &heartbeat(ap, plane, 5));
        assert!(t.mission_setpoint().is_some());
        t.on_downlink(1, &heartbeat(ap, plane, 5));
        assert_eq!(t.mission_setpoint(), None);
        // A camera's heartbeat is not the flight controller's.
        let camera = heartbeat(
            MavAutopilot::MAV_AUTOPILOT_INVALID,
            MavType::MAV_TYPE_CAMERA,
            0,
        );
        t.on_downlink(1, &camera);
        assert_eq!(t.vehicle().class, VehicleClass::Aircraft);
    }

    /// A plan of waypoints only: 0 at 50 m, 1 at 80 m, 2 at 110 m.
    fn waypoints() -> Vec<MavMessage> {
        (0..3)
            .map(|i| item(i, MavCmd::MAV_CMD_NAV_WAYPOINT, 50.0 + 30.0 * f32::from(i)))
            .collect()
    }

    fn flying(items: &[MavMessage]) -> SetpointTracker {
        let mut t = SetpointTracker::new(1);
        let ap = MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA;
        t.on_downlink(1, &heartbeat(ap, MavType::MAV_TYPE_FIXED_WING, 10));
        upload(&mut t, items);
        t.on_downlink(1, &ack(MavMissionResult::MAV_MISSION_ACCEPTED));
        t.on_downlink(1, &current(0));
        t
    }

    fn altitude_m(t: &SetpointTracker) -> Option<f64> {
        match t.mission_setpoint()?.vertical {
            Altitude { m, .. } => Some(m),
            _ => None,
        }
    }

    fn reached(seq: u16) -> MavMessage {
        MavMessage::MISSION_ITEM_REACHED(MISSION_ITEM_REACHED_DATA { seq })
    }

    #[test]
    fn reaching_an_item_moves_on_and_reaching_the_last_ends_the_mission() {
        let mut t = flying(&waypoints());
        assert_eq!(altitude_m(&t), Some(50.0));
        t.on_downlink(1, &reached(0));
        assert_eq!(altitude_m(&t), Some(80.0), "on to item 1");
        t.on_downlink(1, &current(1));
        assert_eq!(altitude_m(&t), Some(80.0));
        t.on_downlink(1, &reached(2));
        assert_eq!(altitude_m(&t), None, "the last item reached");
        // The vehicle keeps announcing the last item: still the end, not its altitude.
        t.on_downlink(1, &current(2));
        assert_eq!(altitude_m(&t), None);
        // A new item announced (the mission restarted) is progress again.
        t.on_downlink(1, &current(0));
        assert_eq!(altitude_m(&t), Some(50.0));
        // So is a new mission, accepted (flown from the item the vehicle last named).
        t.on_downlink(1, &reached(2));
        upload(&mut t, &waypoints());
        t.on_downlink(1, &ack(MavMissionResult::MAV_MISSION_ACCEPTED));
        assert_eq!(altitude_m(&t), Some(110.0));
    }

    #[test]
    fn the_vehicle_says_its_mission_is_complete_or_gone() {
        let state = |seq, total, mission_state| {
            MavMessage::MISSION_CURRENT(MISSION_CURRENT_DATA {
                seq,
                total,
                mission_state,
                ..Default::default()
            })
        };
        let mut t = flying(&waypoints());
        t.on_downlink(1, &state(1, 3, MissionState::MISSION_STATE_ACTIVE));
        assert_eq!(altitude_m(&t), Some(80.0));
        t.on_downlink(1, &state(1, 3, MissionState::MISSION_STATE_COMPLETE));
        assert_eq!(altitude_m(&t), None, "complete");
        let mut t = flying(&waypoints());
        t.on_downlink(1, &state(1, 0, MissionState::MISSION_STATE_NO_MISSION));
        assert_eq!(altitude_m(&t), None, "no mission");
        let mut t = flying(&waypoints());
        t.on_downlink(1, &state(1, u16::MAX, MissionState::MISSION_STATE_UNKNOWN));
        assert_eq!(altitude_m(&t), None, "total UINT16_MAX: no mission");
        // An empty upload, accepted, is a cleared mission too.
        let mut t = flying(&waypoints());
        upload(&mut t, &[]);
        t.on_downlink(1, &ack(MavMissionResult::MAV_MISSION_ACCEPTED));
        assert_eq!(altitude_m(&t), None);
    }

    #[test]
    fn an_accepted_clear_empties_the_mission() {
        let ap = MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA;
        let mut t = SetpointTracker::new(1);
        t.on_downlink(1, &heartbeat(ap, MavType::MAV_TYPE_FIXED_WING, 10));
        t.on_downlink(1, &current(3));
        upload(&mut t, &plan());
        t.on_downlink(1, &ack(MavMissionResult::MAV_MISSION_ACCEPTED));
        assert!(t.mission_setpoint().is_some());
        let clear = MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA {
            target_system: 1,
            ..Default::default()
        });
        t.on_uplink(&clear);
        t.on_downlink(1, &ack(MavMissionResult::MAV_MISSION_DENIED));
        assert!(t.mission_setpoint().is_some(), "a refused clear keeps it");
        t.on_uplink(&clear);
        t.on_downlink(1, &ack(MavMissionResult::MAV_MISSION_ACCEPTED));
        assert_eq!(t.mission_setpoint(), None);
    }

    #[test]
    fn rejected_or_incomplete_uploads_are_not_the_mission() {
        let ap = MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA;
        let mut t = SetpointTracker::new(1);
        // ArduCopter AUTO is custom mode 3, and a quadrotor is a multirotor.
        t.on_downlink(1, &heartbeat(ap, MavType::MAV_TYPE_QUADROTOR, 3));
        assert_eq!(t.vehicle().class, VehicleClass::Multirotor);
        t.on_downlink(1, &current(1));
        upload(&mut t, &plan());
        t.on_downlink(1, &ack(MavMissionResult::MAV_MISSION_NO_SPACE));
        assert_eq!(t.mission_setpoint(), None, "rejected");
        t.on_uplink(&MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: 5,
            target_system: 1,
            ..Default::default()
        }));
        for i in &plan()[..3] {
            t.on_uplink(i);
        }
        t.on_downlink(1, &ack(MavMissionResult::MAV_MISSION_ACCEPTED));
        assert_eq!(t.mission_setpoint(), None, "items missing");
        // A ground station's download shows the vehicle's mission.
        t.on_downlink(
            1,
            &MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                count: 5,
                ..Default::default()
            }),
        );
        for i in plan() {
            t.on_downlink(1, &i);
        }
        let alt = Altitude {
            m: 50.0,
            frame: AltitudeFrame::Relative,
        };
        assert_eq!(t.mission_setpoint().map(|s| s.vertical), Some(alt));
    }

    #[test]
    fn px4_and_generic_auto_modes() {
        let px4 = MavAutopilot::MAV_AUTOPILOT_PX4;
        let plane = MavType::MAV_TYPE_FIXED_WING;
        let mode = |main: u32, sub: u32| (main << 16) | (sub << 24);
        let mut t = SetpointTracker::new(1);
        t.on_downlink(1, &heartbeat(px4, plane, mode(4, 4)));
        assert!(t.in_auto(), "AUTO.MISSION");
        t.on_downlink(1, &heartbeat(px4, plane, mode(4, 3)));
        assert!(!t.in_auto(), "AUTO.LOITER");
        let mut hb = HEARTBEAT_DATA {
            autopilot: MavAutopilot::MAV_AUTOPILOT_GENERIC,
            base_mode: MavModeFlag::MAV_MODE_FLAG_AUTO_ENABLED,
            ..Default::default()
        };
        t.on_downlink(1, &MavMessage::HEARTBEAT(hb.clone()));
        assert!(t.in_auto());
        hb.base_mode = MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED;
        t.on_downlink(1, &MavMessage::HEARTBEAT(hb));
        assert!(!t.in_auto());
    }

    #[test]
    fn tracker_answers_direct_commands_and_guided_goto() {
        let mut t = SetpointTracker::new(1);
        let mut goto = MISSION_ITEM_INT_DATA {
            current: 2,
            z: 75.0,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            target_system: 1,
            ..Default::default()
        };
        let alt = Altitude {
            m: 75.0,
            frame: AltitudeFrame::Relative,
        };
        let got = t.on_uplink(&MavMessage::MISSION_ITEM_INT(goto.clone()));
        assert_eq!(got.map(|s| s.vertical), Some(alt));
        goto.target_system = 9;
        assert_eq!(t.on_uplink(&MavMessage::MISSION_ITEM_INT(goto)), None);
    }
}
