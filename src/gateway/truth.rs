//! The truth tap: what the ground stations are shown, scored against the vehicle's true state.
//! The truth comes from the vehicle side — the built-in vehicle's simulator, or the UCAV_STATE
//! an instrumented external vehicle sends — and is never an input of the predictor.

use ucavlink_dialect::ucav::MavMessage;

use crate::estimate::VerticalState;

use super::stats::ShownError;

/// The shown-error figures skip the start-up transient (docs/design.md, "Estimation": scored
/// from t = 3 s).
pub const SCORE_FROM_S: f64 = 3.0;

/// The true vertical state at `time_s` (vehicle clock).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthSample {
    /// Vehicle time of the sample, s.
    pub time_s: f64,
    /// The true vertical state.
    pub state: VerticalState,
}

impl TruthSample {
    /// The truth carried to `t_s` along its own climb and acceleration (the simulator stands at
    /// its last step, up to one step back; an external vehicle's UCAV_STATE up to a period back).
    pub fn carried_to(&self, t_s: f64) -> VerticalState {
        let dt = (t_s - self.time_s).max(0.0);
        let s = &self.state;
        VerticalState {
            altitude_m: s.altitude_m + s.climb_m_s * dt + 0.5 * s.accel_m_s2 * dt * dt,
            climb_m_s: s.climb_m_s + s.accel_m_s2 * dt,
            accel_m_s2: s.accel_m_s2,
        }
    }

    /// The truth an external vehicle's UCAV_STATE carries (f32 fields).
    pub fn from_message(msg: &MavMessage) -> Option<TruthSample> {
        let MavMessage::UCAV_STATE(d) = msg else {
            return None;
        };
        let state = VerticalState {
            altitude_m: f64::from(d.altitude_m),
            climb_m_s: f64::from(d.climb_m_s),
            accel_m_s2: f64::from(d.accel_m_s2),
        };
        let finite = state.altitude_m.is_finite()
            && state.climb_m_s.is_finite()
            && state.accel_m_s2.is_finite();
        finite.then_some(TruthSample {
            time_s: d.time_usec as f64 * 1e-6,
            state,
        })
    }
}

/// Squared errors of GLOBAL_POSITION_INT as shown (and as the vehicle sent it) against the truth.
#[derive(Debug, Clone, Default)]
pub struct ShownErrorAcc {
    n: u64,
    shown_h2: f64,
    shown_v2: f64,
    raw_h2: f64,
    raw_v2: f64,
}

impl ShownErrorAcc {
    /// One GLOBAL_POSITION_INT released to the ground: what the vehicle sent (`raw`), what the
    /// ground stations were shown, and the truth at that instant.
    pub fn add(&mut self, raw: (f64, f64), shown: (f64, f64), truth: &VerticalState) {
        self.n += 1;
        self.shown_h2 += (shown.0 - truth.altitude_m).powi(2);
        self.shown_v2 += (shown.1 - truth.climb_m_s).powi(2);
        self.raw_h2 += (raw.0 - truth.altitude_m).powi(2);
        self.raw_v2 += (raw.1 - truth.climb_m_s).powi(2);
    }

    /// The RMS errors so far; `None` before the first sample.
    pub fn report(&self) -> Option<ShownError> {
        (self.n > 0).then(|| {
            let rms = |s: f64| (s / self.n as f64).sqrt();
            ShownError {
                samples: self.n,
                compensated_altitude_rms_m: rms(self.shown_h2),
                compensated_climb_rms_m_s: rms(self.shown_v2),
                delayed_altitude_rms_m: rms(self.raw_h2),
                delayed_climb_rms_m_s: rms(self.raw_v2),
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn truth_is_carried_along_a_parabola() {
        let t = TruthSample {
            time_s: 1.0,
            state: VerticalState {
                altitude_m: 100.0,
                climb_m_s: 2.0,
                accel_m_s2: 4.0,
            },
        };
        let s = t.carried_to(1.5);
        assert!((s.altitude_m - (100.0 + 1.0 + 0.5)).abs() < 1e-12);
        assert!((s.climb_m_s - 4.0).abs() < 1e-12);
        // Never carried backwards.
        assert_eq!(t.carried_to(0.5), t.state);
    }

    #[test]
    fn shown_error_is_the_rms_of_each_column() {
        let mut acc = ShownErrorAcc::default();
        assert!(acc.report().is_none());
        let truth = VerticalState::default();
        acc.add((3.0, 0.0), (0.0, 1.0), &truth);
        acc.add((-3.0, 0.0), (0.0, -1.0), &truth);
        let r = acc.report().unwrap();
        assert_eq!(r.samples, 2);
        assert!((r.delayed_altitude_rms_m - 3.0).abs() < 1e-12);
        assert!((r.compensated_climb_rms_m_s - 1.0).abs() < 1e-12);
        assert_eq!(r.compensated_altitude_rms_m, 0.0);
    }
}
