//! Ground-side delay compensation: turns the delayed downlink (as released to the ground
//! stations) into timestamped samples and the uplink commands (as released to the vehicle) into
//! command events for a causal predictor, and answers "the vertical state now".

use ucavlink_dialect::ucav::MavMessage;

use crate::G0_M_S2;
use crate::autopilot::ACCEL_ONLY_TYPE_MASK;
use crate::estimate::{self, EstimatorConfig, Predictor, PredictorKind, VerticalState};

use super::GatewayError;

/// The autopilot's rule (SPEC 5): a command older than this falls back to a_yc = 0.
pub const COMMAND_TIMEOUT_S: f64 = 3.0;
/// Without a UCAV_STATE or IMU message for this long, the other sources are used.
const SOURCE_FRESH_S: f64 = 1.0;

/// A vertical-state measurement the vehicle made at `time_s` (vehicle clock).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub time_s: f64,
    pub state: VerticalState,
}

/// Picks the best source of each sample: the built-in vehicle's UCAV_STATE carries H, V_y and
/// a_y in float; an external autopilot gives GLOBAL_POSITION_INT (mm, cm/s) and an IMU.
#[derive(Debug, Clone, Default)]
pub struct SampleAssembler {
    last_full_state_s: Option<f64>,
    /// (vehicle time, a_y) from the newest IMU message.
    last_imu_accel: Option<(f64, f64)>,
}

impl SampleAssembler {
    /// The sample a decoded downlink message carries, if any.
    pub fn sample(&mut self, msg: &MavMessage) -> Option<Sample> {
        match msg {
            MavMessage::UCAV_STATE(d) => {
                let time_s = d.time_usec as f64 * 1e-6;
                self.last_full_state_s = Some(time_s);
                Some(Sample {
                    time_s,
                    state: VerticalState {
                        altitude_m: f64::from(d.altitude_m),
                        climb_m_s: f64::from(d.climb_m_s),
                        accel_m_s2: f64::from(d.accel_m_s2),
                    },
                })
            }
            MavMessage::HIGHRES_IMU(d) => {
                // Body z specific force is −(a_y + g) in level flight (positive down).
                let t = d.time_usec as f64 * 1e-6;
                self.last_imu_accel = Some((t, -f64::from(d.zacc) - G0_M_S2));
                None
            }
            MavMessage::GLOBAL_POSITION_INT(d) => {
                let time_s = f64::from(d.time_boot_ms) * 1e-3;
                if self
                    .last_full_state_s
                    .is_some_and(|t| (time_s - t).abs() < SOURCE_FRESH_S)
                {
                    return None;
                }
                let accel_m_s2 = match self.last_imu_accel {
                    Some((t, a)) if (time_s - t).abs() < SOURCE_FRESH_S => a,
                    _ => 0.0,
                };
                Some(Sample {
                    time_s,
                    state: VerticalState {
                        altitude_m: f64::from(d.alt) * 1e-3,
                        climb_m_s: -f64::from(d.vz) * 1e-2,
                        accel_m_s2,
                    },
                })
            }
            _ => None,
        }
    }
}

/// The vertical acceleration command a pilot frame addressed to `vehicle_sysid` carries
/// (SPEC 5), with the built-in vehicle's rules; MANUAL_CONTROL x = ±1000 is ±`manual_max_m_s2`.
pub fn command_of(msg: &MavMessage, vehicle_sysid: u8, manual_max_m_s2: f64) -> Option<f64> {
    let addressed = |target: u8| target == 0 || target == vehicle_sysid;
    match msg {
        MavMessage::UCAV_ACCEL_COMMAND(d) if addressed(d.target_system) => {
            Some(f64::from(d.accel_cmd_m_s2))
        }
        // Acceleration only; NED z is down, a_yc is up.
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(d)
            if addressed(d.target_system) && d.type_mask.bits() == ACCEL_ONLY_TYPE_MASK =>
        {
            Some(-f64::from(d.afz))
        }
        // INT16_MAX marks an unused axis.
        MavMessage::MANUAL_CONTROL(d) if addressed(d.target) && d.x != i16::MAX => {
            Some((f64::from(d.x) / 1000.0).clamp(-1.0, 1.0) * manual_max_m_s2)
        }
        _ => None,
    }
}

/// A vehicle clock going back further than this is a reboot, s.
const REBOOT_JUMP_S: f64 = 1.0;

/// The predictor and what it has been told, built lazily at the first sample (its initial
/// state is that sample).
pub struct Compensator {
    kind: PredictorKind,
    config: EstimatorConfig,
    max_round_trip_s: f64,
    predictor: Option<Box<dyn Predictor>>,
    /// The command in effect before the predictor existed.
    pending_command: Option<(f64, f64)>,
    /// Time of the newest command, for the 3 s timeout.
    last_command_s: Option<f64>,
    newest: Option<Sample>,
    /// The last answer: the four rewritten messages of one release instant share it.
    cached: Option<(f64, VerticalState)>,
}

impl Compensator {
    pub fn new(
        kind: PredictorKind,
        config: EstimatorConfig,
        max_round_trip_s: f64,
    ) -> Result<Self, GatewayError> {
        if !kind.is_causal() {
            return Err(GatewayError::NonCausalPredictor(kind.name().to_string()));
        }
        Ok(Self {
            kind,
            config,
            max_round_trip_s,
            predictor: None,
            pending_command: None,
            last_command_s: None,
            newest: None,
            cached: None,
        })
    }

    pub fn kind(&self) -> PredictorKind {
        self.kind
    }

    /// A command the vehicle starts using at `t_s` (vehicle clock).
    pub fn on_command(&mut self, t_s: f64, accel_cmd_m_s2: f64) {
        self.expire_command(t_s);
        self.cached = None;
        self.last_command_s = Some(t_s);
        match self.predictor.as_mut() {
            Some(p) => p.on_command(t_s, accel_cmd_m_s2),
            None => self.pending_command = Some((t_s, accel_cmd_m_s2)),
        }
    }

    /// Tells the predictor the vehicle dropped a stale command, once, when it happened.
    fn expire_command(&mut self, now_s: f64) {
        if let Some(t) = self.last_command_s
            && now_s - t > COMMAND_TIMEOUT_S
        {
            self.last_command_s = None;
            self.cached = None;
            let at = t + COMMAND_TIMEOUT_S;
            match self.predictor.as_mut() {
                Some(p) => p.on_command(at, 0.0),
                None => self.pending_command = Some((at, 0.0)),
            }
        }
    }

    pub fn on_sample(&mut self, sample: Sample) -> Result<(), GatewayError> {
        // The vehicle's clock went back by more than a second: it rebooted. Start over from
        // this sample (else every sample would be "old" until the clock caught up).
        if self
            .newest
            .is_some_and(|n| sample.time_s < n.time_s - REBOOT_JUMP_S)
        {
            self.newest = None;
            self.predictor = None;
            self.pending_command = None;
            self.last_command_s = None;
        }
        if self.newest.is_some_and(|n| sample.time_s <= n.time_s) {
            return Ok(());
        }
        self.newest = Some(sample);
        self.cached = None;
        if self.predictor.is_none() {
            let mut p =
                estimate::build(self.kind, &self.config, sample.state, self.max_round_trip_s)?;
            if let Some((t, u)) = self.pending_command.take() {
                p.on_command(t.min(sample.time_s), u);
            }
            self.predictor = Some(p);
        }
        if let Some(p) = self.predictor.as_mut() {
            p.on_sample(sample.time_s, sample.state);
        }
        Ok(())
    }

    /// The newest delayed sample received.
    pub fn newest(&self) -> Option<Sample> {
        self.newest
    }

    /// The predicted state at `now_s` (vehicle clock), once a sample has arrived.
    pub fn predict(&mut self, now_s: f64) -> Option<VerticalState> {
        self.expire_command(now_s);
        let newest = self.newest?;
        if let Some((t, state)) = self.cached
            && t == now_s
        {
            return Some(state);
        }
        let p = self.predictor.as_mut()?;
        let state = p.predict(now_s.max(newest.time_s));
        let finite = state.altitude_m.is_finite()
            && state.climb_m_s.is_finite()
            && state.accel_m_s2.is_finite();
        // A diverged predictor must not put NaN on a ground station's screen.
        let state = if finite { state } else { newest.state };
        self.cached = Some((now_s, state));
        Some(state)
    }

    pub fn fallback(&self) -> bool {
        self.predictor
            .as_ref()
            .is_some_and(|p| p.diagnostics().fallback)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ucavlink_dialect::ucav::{
        GLOBAL_POSITION_INT_DATA, MANUAL_CONTROL_DATA, PositionTargetTypemask,
        SET_POSITION_TARGET_LOCAL_NED_DATA, UCAV_ACCEL_COMMAND_DATA, UCAV_STATE_DATA,
    };

    #[test]
    fn commands_from_all_three_messages() {
        let ucav = MavMessage::UCAV_ACCEL_COMMAND(UCAV_ACCEL_COMMAND_DATA {
            accel_cmd_m_s2: 2.5,
            target_system: 1,
            ..Default::default()
        });
        assert_eq!(command_of(&ucav, 1, 5.0), Some(2.5));
        assert_eq!(command_of(&ucav, 2, 5.0), None, "another vehicle's");
        let sp = MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
            type_mask: PositionTargetTypemask::from_bits_truncate(3135),
            afz: 1.5,
            ..Default::default()
        });
        assert_eq!(command_of(&sp, 1, 5.0), Some(-1.5));
        let other_mask =
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
                type_mask: PositionTargetTypemask::from_bits_truncate(0),
                afz: 1.5,
                ..Default::default()
            });
        assert_eq!(command_of(&other_mask, 1, 5.0), None);
        let manual = MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
            x: -500,
            ..Default::default()
        });
        assert_eq!(command_of(&manual, 1, 4.0), Some(-2.0));
    }

    #[test]
    fn ucav_state_is_preferred_over_global_position() {
        let mut a = SampleAssembler::default();
        let gpi = MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
            time_boot_ms: 1500,
            alt: 8_000_250,
            vz: -150,
            ..Default::default()
        });
        let s = a.sample(&gpi).unwrap();
        assert_eq!(s.time_s, 1.5);
        assert!((s.state.altitude_m - 8000.25).abs() < 1e-9);
        assert!((s.state.climb_m_s - 1.5).abs() < 1e-12);
        let st = MavMessage::UCAV_STATE(UCAV_STATE_DATA {
            time_usec: 1_520_000,
            altitude_m: 8000.5,
            climb_m_s: 1.25,
            accel_m_s2: 0.5,
            ..Default::default()
        });
        let s = a.sample(&st).unwrap();
        assert_eq!(s.time_s, 1.52);
        assert_eq!(s.state.accel_m_s2, 0.5);
        // Once UCAV_STATE flows, GLOBAL_POSITION_INT is not a second, coarser source.
        assert_eq!(a.sample(&gpi), None);
    }
}
