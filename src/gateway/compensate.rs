//! Ground-side delay compensation: turns the delayed downlink (as released to the ground
//! stations) into timestamped samples and the uplink setpoints (as released to the vehicle)
//! into setpoint events for a causal predictor, and answers "the vertical state now".

use ucavlink_dialect::ucav::MavMessage;

use crate::estimate::{self, EstimatorConfig, Predictor, PredictorKind, Setpoint, VerticalState};
use crate::proto::setpoint::{AltitudeFrame, Vehicle, VehicleClass, VerticalSetpoint, setpoint_of};

use super::GatewayError;
use super::samples::Sample;

/// The built-in vehicle's rule (docs/design.md, "MAVLink"): a command older than this falls
/// back to a_yc = 0.
pub const COMMAND_TIMEOUT_S: f64 = 3.0;

/// The vertical acceleration command a pilot frame addressed to `vehicle_sysid` carries, read
/// the way the built-in vehicle (an aircraft) reads it (docs/design.md, "MAVLink"): an
/// acceleration setpoint under any type_mask, and the pitch stick, MANUAL_CONTROL x = ∓1000
/// (stick back, nose up: +) being ±`manual_max_m_s2`.
pub fn command_of(msg: &MavMessage, vehicle_sysid: u8, manual_max_m_s2: f64) -> Option<f64> {
    let vehicle = Vehicle {
        sysid: vehicle_sysid,
        class: VehicleClass::Aircraft,
    };
    match setpoint_of(msg, &vehicle)?.vertical {
        VerticalSetpoint::Accel(a) => Some(a),
        VerticalSetpoint::Stick(s) => Some(s * manual_max_m_s2),
        _ => None,
    }
}

/// What an altitude setpoint is measured from, as the vehicle's telemetry tells it: home (the
/// MSL altitude of relative_alt's zero) and the local NED origin.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct AltitudeReferences {
    /// The vehicle's home altitude, MSL, m (GLOBAL_POSITION_INT alt − relative_alt), for setpoints relative to home.
    pub home_msl_m: Option<f64>,
    /// The MSL altitude of LOCAL_POSITION_NED's origin, m, for local-frame setpoints.
    pub local_origin_msl_m: Option<f64>,
}

/// The setpoint as the predictors take it (altitudes in the samples' MSL), or None when its
/// reference is not known yet. `builtin_manual_max_m_s2`: the built-in vehicle, which flies a
/// stick as an acceleration command of that full scale.
pub fn predictor_setpoint(
    vertical: VerticalSetpoint,
    refs: &AltitudeReferences,
    builtin_manual_max_m_s2: Option<f64>,
) -> Option<Setpoint> {
    Some(match vertical {
        VerticalSetpoint::Accel(a) => Setpoint::Accel(a),
        VerticalSetpoint::Climb(v) => Setpoint::Climb(v),
        VerticalSetpoint::Altitude { m, frame } => Setpoint::Altitude(
            m + match frame {
                AltitudeFrame::Msl => 0.0,
                AltitudeFrame::Relative => refs.home_msl_m?,
                AltitudeFrame::Local => refs.local_origin_msl_m?,
            },
        ),
        VerticalSetpoint::Stick(s) => match builtin_manual_max_m_s2 {
            Some(max) => Setpoint::Accel(s * max),
            None => Setpoint::Stick(s),
        },
        VerticalSetpoint::Pitch(p) => Setpoint::Pitch(p),
        VerticalSetpoint::Thrust(t) => Setpoint::Thrust(t),
    })
}

/// One predictor and what it has been told, built lazily at the first sample (its initial
/// state is that sample).
struct Slot {
    kind: PredictorKind,
    predictor: Option<Box<dyn Predictor>>,
    /// The setpoint in effect before the predictor existed.
    pending_command: Option<(f64, Setpoint)>,
    /// The last answer: the rewritten messages of one release instant share it.
    cached: Option<(f64, VerticalState)>,
}

impl Slot {
    fn new(kind: PredictorKind) -> Self {
        Self {
            kind,
            predictor: None,
            pending_command: None,
            cached: None,
        }
    }

    fn reset(&mut self) {
        *self = Slot::new(self.kind);
    }

    fn on_setpoint(&mut self, t_s: f64, setpoint: Setpoint) {
        self.cached = None;
        match self.predictor.as_mut() {
            Some(p) => p.on_setpoint(t_s, setpoint),
            None => self.pending_command = Some((t_s, setpoint)),
        }
    }
}

/// The predictors, the command timeout rule and the newest sample.
pub struct Compensator {
    config: EstimatorConfig,
    max_round_trip_s: f64,
    /// `slots[0]` is shown; the rest are compared.
    slots: Vec<Slot>,
    /// Time of the newest command, for the timeout.
    last_command_s: Option<f64>,
    /// `None`: the vehicle is not known to drop old commands (an external vehicle).
    command_timeout_s: Option<f64>,
    newest: Option<Sample>,
    /// The time the predictors were last advanced to (a predictor built later starts there).
    advanced_s: Option<f64>,
    /// Predictors that diverged and were restarted (a non-finite answer).
    restarts: u64,
}

impl Compensator {
    /// `kinds[0]` is shown; every kind must be causal.
    pub fn new(
        kinds: &[PredictorKind],
        config: EstimatorConfig,
        max_round_trip_s: f64,
        command_timeout_s: Option<f64>,
    ) -> Result<Self, GatewayError> {
        if let Some(k) = kinds.iter().find(|k| !k.is_causal()) {
            return Err(GatewayError::NonCausalPredictor(k.name().to_string()));
        }
        let mut slots: Vec<Slot> = Vec::new();
        for &k in kinds {
            if !slots.iter().any(|s| s.kind == k) {
                slots.push(Slot::new(k));
            }
        }
        if slots.is_empty() {
            slots.push(Slot::new(PredictorKind::default_causal()));
        }
        Ok(Self {
            config,
            max_round_trip_s,
            slots,
            last_command_s: None,
            command_timeout_s,
            newest: None,
            advanced_s: None,
            restarts: 0,
        })
    }

    /// The predictor shown.
    pub fn kind(&self) -> PredictorKind {
        self.slots[0].kind
    }

    /// Predictor number `index` of those run (0: the shown one); None past the last. No
    /// allocation: the gateway asks once per predictor per prediction.
    pub fn slot_kind(&self, index: usize) -> Option<PredictorKind> {
        self.slots.get(index).map(|s| s.kind)
    }

    /// An acceleration command the vehicle starts using at `t_s` (vehicle clock).
    pub fn on_command(&mut self, t_s: f64, accel_cmd_m_s2: f64) {
        self.on_setpoint(t_s, Setpoint::Accel(accel_cmd_m_s2));
    }

    /// A setpoint the vehicle starts using at `t_s` (vehicle clock).
    pub fn on_setpoint(&mut self, t_s: f64, setpoint: Setpoint) {
        self.expire_command(t_s);
        self.last_command_s = Some(t_s);
        for slot in &mut self.slots {
            slot.on_setpoint(t_s, setpoint);
        }
    }

    /// Tells the predictors the vehicle dropped a stale command, once, when it happened.
    fn expire_command(&mut self, now_s: f64) {
        if let (Some(t), Some(timeout_s)) = (self.last_command_s, self.command_timeout_s)
            && now_s - t > timeout_s
        {
            self.last_command_s = None;
            self.advance(now_s);
            for slot in &mut self.slots {
                slot.on_setpoint(t + timeout_s, Setpoint::Accel(0.0));
            }
        }
    }

    /// The vehicle's clock jumped (docs/design.md, "Vehicle time"): start over from the next
    /// sample, else every sample would be "old" until the clock caught up.
    pub fn restart(&mut self) {
        self.newest = None;
        self.last_command_s = None;
        self.slots.iter_mut().for_each(Slot::reset);
    }

    /// Time has come to `now_s` (vehicle clock), before what arrives then is given: the
    /// predictors give their own answers up to it (`Predictor::advance`).
    pub fn advance(&mut self, now_s: f64) {
        self.advanced_s = Some(now_s);
        for p in self.slots.iter_mut().filter_map(|s| s.predictor.as_mut()) {
            p.advance(now_s);
        }
    }

    /// Feeds every predictor a sample (the first one builds them, from it).
    pub fn on_sample(&mut self, sample: Sample) -> Result<(), GatewayError> {
        if self.newest.is_some_and(|n| sample.time_s <= n.time_s) {
            return Ok(());
        }
        self.newest = Some(sample);
        for slot in &mut self.slots {
            slot.cached = None;
            if slot.predictor.is_none() {
                let mut p =
                    estimate::build(slot.kind, &self.config, sample.state, self.max_round_trip_s)?;
                if let Some(t) = self.advanced_s {
                    // (its own answers start when it does, not when it is first asked)
                    p.advance(t);
                }
                if let Some((t, setpoint)) = slot.pending_command.take() {
                    p.on_setpoint(t.min(sample.time_s), setpoint);
                }
                slot.predictor = Some(p);
            }
            if let Some(p) = slot.predictor.as_mut() {
                p.on_sample(sample.time_s, sample.state);
            }
        }
        Ok(())
    }

    /// The newest delayed sample received.
    pub fn newest(&self) -> Option<Sample> {
        self.newest
    }

    /// The shown predictor's state at `now_s` (vehicle clock), once a sample has arrived.
    pub fn predict(&mut self, now_s: f64) -> Option<VerticalState> {
        self.predict_slot(0, now_s)
    }

    /// Predictor number `index` (as [`slot_kind`](Self::slot_kind) numbers them) at `now_s`.
    pub fn predict_slot(&mut self, index: usize, now_s: f64) -> Option<VerticalState> {
        self.expire_command(now_s);
        let newest = self.newest?;
        let slot = self.slots.get_mut(index)?;
        if let Some((t, state)) = slot.cached
            && t == now_s
        {
            return Some(state);
        }
        let p = slot.predictor.as_mut()?;
        let state = p.predict(now_s.max(newest.time_s));
        let finite = state.altitude_m.is_finite()
            && state.climb_m_s.is_finite()
            && state.accel_m_s2.is_finite();
        // A diverged predictor must not put NaN on a ground station's screen: show the delayed
        // sample and start the predictor again from the next one.
        let state = if finite {
            state
        } else {
            self.restarts += 1;
            slot.predictor = None;
            newest.state
        };
        slot.cached = Some((now_s, state));
        Some(state)
    }

    /// Whether the shown predictor shows a baseline now.
    pub fn fallback(&self) -> bool {
        self.slots[0]
            .predictor
            .as_ref()
            .is_some_and(|p| p.diagnostics().fallback)
    }

    /// Predictor restarts after a non-finite answer.
    pub fn restarts(&self) -> u64 {
        self.restarts
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ucavlink_dialect::ucav::{
        MANUAL_CONTROL_DATA, PositionTargetTypemask, SET_POSITION_TARGET_LOCAL_NED_DATA,
        UCAV_ACCEL_COMMAND_DATA,
    };

    #[test]
    fn setpoints_reach_the_predictor_in_its_frame() {
        let refs = AltitudeReferences {
            home_msl_m: Some(100.0),
            local_origin_msl_m: Some(250.0),
        };
        let at = |m, frame| VerticalSetpoint::Altitude { m, frame };
        let given = |v| predictor_setpoint(v, &refs, None);
        assert_eq!(
            given(at(50.0, AltitudeFrame::Relative)),
            Some(Setpoint::Altitude(150.0))
        );
        assert_eq!(
            given(at(50.0, AltitudeFrame::Local)),
            Some(Setpoint::Altitude(300.0))
        );
        assert_eq!(
            given(at(50.0, AltitudeFrame::Msl)),
            Some(Setpoint::Altitude(50.0))
        );
        let unknown = AltitudeReferences::default();
        assert_eq!(
            predictor_setpoint(at(50.0, AltitudeFrame::Relative), &unknown, None),
            None,
            "home not known yet"
        );
        assert_eq!(
            given(VerticalSetpoint::Climb(2.0)),
            Some(Setpoint::Climb(2.0))
        );
        // A stick is the built-in vehicle's acceleration command; another vehicle's own input.
        let stick = VerticalSetpoint::Stick(-0.5);
        assert_eq!(given(stick), Some(Setpoint::Stick(-0.5)));
        assert_eq!(
            predictor_setpoint(stick, &refs, Some(4.0)),
            Some(Setpoint::Accel(-2.0))
        );
    }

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
        // Stick back (x < 0) is nose up, a climb.
        let manual = MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
            x: -500,
            ..Default::default()
        });
        assert_eq!(command_of(&manual, 1, 4.0), Some(2.0));
    }
}
