//! The ground-side virtual pilot: a ground station of the gateway's own that flies the
//! scenario's command u(t) as UCAV_ACCEL_COMMAND through the uplink, like any ground station.
//!
//! Two plans: `Live` (`gateway --pilot paper`) adds a weak altitude hold on the telemetry the
//! pilot sees, so it can fly for hours; `Scenario` (what `ucavlink sim` drives) flies the
//! scenario open loop, as the paper does.

use ucavlink_dialect::ucav::{self, MavMessage};

use crate::estimate::VerticalState;
use crate::proto::Encoder;
use crate::sim::Scenario;

/// The virtual pilot speaks as a ground station (sysid 255, MAV_COMP_ID_MISSIONPLANNER).
pub const PILOT_SYSID: u8 = 255;
/// The virtual pilot's MAVLink component id (MAV_COMP_ID_MISSIONPLANNER).
pub const PILOT_COMPID: u8 = 190;
/// The live pilot's command rate.
pub const PILOT_RATE_HZ: f64 = 50.0;

/// Altitude-hold gains of the live pilot (see [`PilotPlan::Live`]).
const HOLD_CLIMB_GAIN_PER_S: f64 = 0.1;
const HOLD_ALTITUDE_GAIN_PER_S2: f64 = 0.002;

/// Who flies the vehicle from the ground side.
#[derive(Debug, Clone, Default)]
pub enum PilotPlan {
    /// No virtual pilot: the ground stations fly the vehicle.
    #[default]
    None,
    /// The scenario's u(t) minus a weak altitude hold on the telemetry the pilot sees:
    /// u = u(t) − K_V·V_y − K_H·(H − H_ref), ω_n ≈ 0.045 rad/s, ζ ≈ 1.1. The paper's command
    /// alone climbs without bound (its 100 s scenario ends near 13.7 km from 8 km; left running,
    /// UCAV-A reaches the 20 km ISA ceiling at t ≈ 115 s); the hold bounds the slow
    /// 3 sin(0.01 t) excursion to ≈ ±1.5 km and leaves the 0.25 rad/s part nearly untouched.
    Live(Scenario),
    /// The scenario's u(t), open loop, at `rate_hz`.
    Scenario {
        /// The scenario flown.
        scenario: Scenario,
        /// Command rate, Hz.
        rate_hz: f64,
    },
}

/// The pilot's state: the next command time and what it has sent.
pub struct Pilot {
    scenario: Scenario,
    hold: bool,
    period_s: f64,
    next_s: f64,
    encoder: Encoder,
    sent: u64,
    /// Altitude the live pilot holds on average: the first altitude seen.
    reference_altitude_m: Option<f64>,
}

impl Pilot {
    /// The pilot of `plan`; `None` when the plan has no pilot.
    pub fn new(plan: PilotPlan) -> Option<Self> {
        let (scenario, hold, rate_hz) = match plan {
            PilotPlan::None => return None,
            PilotPlan::Live(scenario) => (scenario, true, PILOT_RATE_HZ),
            PilotPlan::Scenario { scenario, rate_hz } => (scenario, false, rate_hz),
        };
        Some(Self {
            scenario,
            hold,
            period_s: 1.0 / rate_hz.max(1e-3),
            next_s: 0.0,
            encoder: Encoder::new(PILOT_SYSID, PILOT_COMPID),
            sent: 0,
            reference_altitude_m: None,
        })
    }

    /// When the next command is due (gateway clock).
    pub fn next_s(&self) -> f64 {
        self.next_s
    }

    /// Commands sent so far.
    pub fn commands_sent(&self) -> u64 {
        self.sent
    }

    /// The command for [t, t + period): a zero-order hold of the continuous u(t), sampled at
    /// the middle of the interval (its error against u(t) is then second order in the period).
    fn command_m_s2(&mut self, t_s: f64, seen: Option<VerticalState>) -> f64 {
        let u = self.scenario.command_m_s2(t_s + 0.5 * self.period_s);
        let Some(seen) = seen.filter(|_| self.hold) else {
            return u;
        };
        let reference = *self.reference_altitude_m.get_or_insert(seen.altitude_m);
        u - HOLD_CLIMB_GAIN_PER_S * seen.climb_m_s
            - HOLD_ALTITUDE_GAIN_PER_S2 * (seen.altitude_m - reference)
    }

    /// Every command due at `now_s` for vehicle `target_system`, encoded by `encode` (which
    /// signs when the gateway has a key); `seen` is the newest telemetry the pilot has.
    pub fn due_commands(
        &mut self,
        now_s: f64,
        target_system: u8,
        seen: Option<VerticalState>,
        mut encode: impl FnMut(&mut Encoder, &MavMessage) -> Vec<u8>,
    ) -> Vec<Vec<u8>> {
        let mut frames = Vec::new();
        while self.next_s <= now_s {
            let t = self.next_s;
            let msg = MavMessage::UCAV_ACCEL_COMMAND(ucav::UCAV_ACCEL_COMMAND_DATA {
                time_usec: (t * 1e6) as u64,
                accel_cmd_m_s2: self.command_m_s2(t, seen) as f32,
                target_system,
                target_component: 1,
            });
            frames.push(encode(&mut self.encoder, &msg));
            self.sent += 1;
            self.next_s = next_tick(t, self.period_s, now_s);
        }
        frames
    }
}

/// The next time of a periodic timer that fired at `last`: one period on, or `now` plus one
/// period when it fell behind (no burst of catch-up ticks).
pub fn next_tick(last: f64, period: f64, now: f64) -> f64 {
    let next = last + period;
    if next <= now { now + period } else { next }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::proto::{FrameView, decode};

    fn decoded(frames: &[Vec<u8>]) -> Vec<(u64, f32)> {
        frames
            .iter()
            .map(|f| match decode(&FrameView::new(f).unwrap()) {
                Some(MavMessage::UCAV_ACCEL_COMMAND(d)) => (d.time_usec, d.accel_cmd_m_s2),
                other => panic!("not a command: {other:?}"),
            })
            .collect()
    }

    #[test]
    fn scenario_pilot_sends_the_mid_interval_command_at_its_rate() {
        let scenario = Scenario::load("paper").unwrap();
        let mut pilot = Pilot::new(PilotPlan::Scenario {
            scenario: scenario.clone(),
            rate_hz: 50.0,
        })
        .unwrap();
        let mut frames = Vec::new();
        while pilot.next_s() <= 0.1 + 1e-9 {
            let now = pilot.next_s();
            frames.extend(pilot.due_commands(now, 1, None, |e, m| e.encode(m)));
        }
        let got = decoded(&frames);
        assert_eq!(got.len(), 6, "0, 20, ..., 100 ms");
        for (k, (t_us, u)) in got.iter().enumerate() {
            let t = k as f64 * 0.02;
            assert!((*t_us as f64 - t * 1e6).abs() <= 1.0);
            let want = scenario.command_m_s2(*t_us as f64 * 1e-6 + 0.01) as f32;
            assert_eq!(*u, want, "command {k}");
        }
        assert!((pilot.next_s() - 0.12).abs() < 1e-9);
        assert_eq!(pilot.commands_sent(), 6);
        // A caller that fell behind gets one command, not a burst of missed ones.
        assert_eq!(
            pilot.due_commands(1.0, 1, None, |e, m| e.encode(m)).len(),
            1
        );
        assert!((pilot.next_s() - 1.02).abs() < 1e-9);
    }

    #[test]
    fn live_pilot_holds_altitude_on_what_it_sees() {
        let scenario = Scenario::load("paper").unwrap();
        let mut pilot = Pilot::new(PilotPlan::Live(scenario.clone())).unwrap();
        let level = VerticalState {
            altitude_m: 8000.0,
            ..Default::default()
        };
        let first = decoded(&pilot.due_commands(0.0, 1, Some(level), |e, m| e.encode(m)));
        let high = VerticalState {
            altitude_m: 8100.0,
            climb_m_s: 10.0,
            accel_m_s2: 0.0,
        };
        let second = decoded(&pilot.due_commands(0.02, 1, Some(high), |e, m| e.encode(m)));
        let paper = scenario.command_m_s2(0.03);
        // 100 m above the reference and climbing at 10 m/s: the hold pushes down.
        let want = paper - HOLD_CLIMB_GAIN_PER_S * 10.0 - HOLD_ALTITUDE_GAIN_PER_S2 * 100.0;
        assert!((f64::from(second[0].1) - want).abs() < 1e-6);
        assert!((f64::from(first[0].1) - scenario.command_m_s2(0.01)).abs() < 1e-6);
        assert!(Pilot::new(PilotPlan::None).is_none());
    }
}
