//! The acceleration step response at the design point (docs/design.md, "The simulated vehicle";
//! paper Fig. 3): rise time 10–90 %, overshoot, and the steady chatter the backlash limit cycle
//! leaves, with the sampled a_y trace for plots.

use super::{Airframe, SimError, Vehicle};

/// The step of paper Fig. 3 (docs/design.md, "The simulated vehicle"), and a run long enough for
/// the integrator to settle and the chatter window (second half) to be steady.
pub const STEP_COMMAND_M_S2: f64 = 5.0;
/// Length of the step-response run, s.
pub const STEP_DURATION_S: f64 = 10.0;

/// Integration step of the measurement (1 ms RK4; docs/design.md, "The simulated vehicle").
const DT_S: f64 = 0.001;
/// The trace keeps every 10th step (100 Hz).
const TRACE_DECIMATION: usize = 10;
/// Chatter is measured over this final fraction of the run.
const CHATTER_WINDOW_FRACTION: f64 = 0.5;

/// The step response of an airframe's a_y to a commanded acceleration step (paper Fig. 3).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct StepResponse {
    /// The airframe's name.
    pub airframe: String,
    /// The trim altitude, m.
    pub altitude_m: f64,
    /// The airspeed, m/s.
    pub airspeed_m_s: f64,
    /// The commanded step, m/s².
    pub step_m_s2: f64,
    /// The length of the run, s.
    pub duration_s: f64,
    /// Time from 10 % to 90 % of the step (first crossings, interpolated).
    pub rise_time_s: f64,
    /// (max a_y − step)/step, in percent (0 when it never exceeds the step).
    pub overshoot_pct: f64,
    /// max − min of a_y over the last part of the run.
    pub chatter_peak_to_peak_m_s2: f64,
    /// Start of the chatter window.
    pub chatter_window_start_s: f64,
    /// Mean a_y over the chatter window.
    pub steady_mean_m_s2: f64,
    /// Times of the 100 Hz trace, s.
    pub trace_time_s: Vec<f64>,
    /// a_y at each trace time, m/s².
    pub trace_accel_m_s2: Vec<f64>,
}

/// Flies a `step_m_s2` acceleration step (at t = 0, no disturbance) for `duration_s` from trim
/// at the airframe's design point (h0_m, v0_m_s).
pub fn step_response(
    airframe: &Airframe,
    step_m_s2: f64,
    duration_s: f64,
) -> Result<StepResponse, SimError> {
    if !(step_m_s2.is_finite() && step_m_s2 != 0.0) {
        return Err(SimError::InvalidArgument {
            name: "step_m_s2",
            value: step_m_s2,
            reason: "the step must be finite and non-zero",
        });
    }
    if !(duration_s.is_finite() && duration_s >= 100.0 * DT_S) {
        return Err(SimError::InvalidArgument {
            name: "duration_s",
            value: duration_s,
            reason: "the run must be finite and at least 0.1 s",
        });
    }
    let mut vehicle = Vehicle::trimmed(airframe, airframe.h0_m())?;
    let steps = (duration_s / DT_S).round() as usize;
    let mut time_s = Vec::with_capacity(steps + 1);
    let mut accel = Vec::with_capacity(steps + 1);
    time_s.push(0.0);
    accel.push(vehicle.state().accel_m_s2);
    for k in 1..=steps {
        vehicle.step(DT_S, &|_| step_m_s2, &|_| 0.0)?;
        time_s.push(k as f64 * DT_S);
        accel.push(vehicle.state().accel_m_s2);
    }

    // Work on the response normalised by the step, so a negative step measures the same.
    let fraction: Vec<f64> = accel.iter().map(|a| a / step_m_s2).collect();
    let crossing = |level: f64| -> Option<f64> {
        let k = fraction.iter().position(|&f| f >= level)?;
        if k == 0 {
            return Some(0.0);
        }
        let (f0, f1) = (fraction[k - 1], fraction[k]);
        Some(time_s[k - 1] + (level - f0) / (f1 - f0) * DT_S)
    };
    let rise_time_s = match (crossing(0.1), crossing(0.9)) {
        (Some(t10), Some(t90)) => t90 - t10,
        _ => f64::NAN, // never reached 90 %: reported as NaN, not a number one could trust
    };
    let peak = fraction.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let window_start = ((1.0 - CHATTER_WINDOW_FRACTION) * steps as f64) as usize;
    let window = &accel[window_start..];
    let max = window.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let min = window.iter().copied().fold(f64::INFINITY, f64::min);

    Ok(StepResponse {
        airframe: airframe.name().to_string(),
        altitude_m: airframe.h0_m(),
        airspeed_m_s: airframe.v0_m_s(),
        step_m_s2,
        duration_s: steps as f64 * DT_S,
        rise_time_s,
        overshoot_pct: 100.0 * (peak - 1.0).max(0.0),
        chatter_peak_to_peak_m_s2: max - min,
        chatter_window_start_s: time_s[window_start],
        steady_mean_m_s2: window.iter().sum::<f64>() / window.len() as f64,
        trace_time_s: time_s.iter().step_by(TRACE_DECIMATION).copied().collect(),
        trace_accel_m_s2: accel.iter().step_by(TRACE_DECIMATION).copied().collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_figures_match_the_paper() {
        let a = step_response(
            &Airframe::load("ucav-a").unwrap(),
            STEP_COMMAND_M_S2,
            STEP_DURATION_S,
        )
        .unwrap();
        let b = step_response(
            &Airframe::load("ucav-b").unwrap(),
            STEP_COMMAND_M_S2,
            STEP_DURATION_S,
        )
        .unwrap();
        eprintln!(
            "A rise {:.4} s overshoot {:.2} % chatter {:.4}; B rise {:.4} s overshoot {:.2} % chatter {:.4}",
            a.rise_time_s,
            a.overshoot_pct,
            a.chatter_peak_to_peak_m_s2,
            b.rise_time_s,
            b.overshoot_pct,
            b.chatter_peak_to_peak_m_s2
        );
        assert!(
            (a.rise_time_s - 0.90).abs() < 0.09,
            "A rise {}",
            a.rise_time_s
        );
        assert!(
            (b.rise_time_s - 0.49).abs() < 0.049,
            "B rise {}",
            b.rise_time_s
        );
        assert!(b.chatter_peak_to_peak_m_s2 > a.chatter_peak_to_peak_m_s2);
        assert!((a.steady_mean_m_s2 - 5.0).abs() < 0.2);
        assert_eq!(a.trace_time_s.len(), a.trace_accel_m_s2.len());
        assert_eq!(a.trace_time_s.len(), 1001);
    }

    #[test]
    fn ucav_c_step_is_stable_and_reasonable() {
        let c = step_response(&Airframe::load("ucav-c").unwrap(), 5.0, 10.0).unwrap();
        assert!(
            (0.4..=1.2).contains(&c.rise_time_s),
            "C rise {}",
            c.rise_time_s
        );
        assert!(c.overshoot_pct < 15.0, "C overshoot {}", c.overshoot_pct);
        assert!((c.steady_mean_m_s2 - 5.0).abs() < 0.1);
        assert!(c.chatter_peak_to_peak_m_s2 < 0.5);
    }

    #[test]
    fn negative_step_measures_the_same_way() {
        let a = Airframe::load("ucav-a").unwrap();
        let down = step_response(&a, -2.0, 6.0).unwrap();
        assert!(
            (0.5..1.5).contains(&down.rise_time_s),
            "{}",
            down.rise_time_s
        );
        assert!((down.steady_mean_m_s2 + 2.0).abs() < 0.1);
    }

    #[test]
    fn bad_arguments_are_errors() {
        let a = Airframe::load("ucav-a").unwrap();
        assert!(step_response(&a, 0.0, 5.0).is_err());
        assert!(step_response(&a, 5.0, f64::NAN).is_err());
    }
}
