//! Error statistics of an estimate against the truth: RMS and maximum absolute error per state
//! over a scoring window (docs/design.md "Files and commands": `errors.<predictor>.{H,Vy,ay}.{rms,max}`).
use serde::Serialize;

use crate::estimate::VerticalState;

/// RMS and maximum absolute error of one state. NaN when an estimate was not finite, so a
/// broken predictor cannot look good.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ErrorStat {
    /// Root-mean-square error over the window.
    pub rms: f64,
    /// Largest absolute error over the window.
    pub max: f64,
}

/// Errors of the three states of the paper's universal model (Eq. 2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StateErrors {
    /// Altitude error, m.
    #[serde(rename = "H")]
    pub altitude_m: ErrorStat,
    /// Climb-rate error, m/s.
    #[serde(rename = "Vy")]
    pub climb_m_s: ErrorStat,
    /// Vertical-acceleration error, m/s².
    #[serde(rename = "ay")]
    pub accel_m_s2: ErrorStat,
}

impl StateErrors {
    /// The three statistics in state order H, V_y, a_y.
    pub fn as_array(&self) -> [ErrorStat; 3] {
        [self.altitude_m, self.climb_m_s, self.accel_m_s2]
    }
}

/// Accumulates squared and absolute errors sample by sample.
#[derive(Debug, Clone, Default)]
pub struct ErrorAccumulator {
    sum_sq: [f64; 3],
    max_abs: [f64; 3],
    samples: usize,
    non_finite: bool,
}

fn components(s: &VerticalState) -> [f64; 3] {
    [s.altitude_m, s.climb_m_s, s.accel_m_s2]
}

impl ErrorAccumulator {
    /// Adds one sample's error of `estimate` against `truth`.
    pub fn add(&mut self, truth: &VerticalState, estimate: &VerticalState) {
        let (t, e) = (components(truth), components(estimate));
        for i in 0..3 {
            let err = e[i] - t[i];
            if !err.is_finite() {
                self.non_finite = true;
                continue;
            }
            self.sum_sq[i] += err * err;
            self.max_abs[i] = self.max_abs[i].max(err.abs());
        }
        self.samples += 1;
    }

    /// Samples added so far.
    pub fn samples(&self) -> usize {
        self.samples
    }

    /// The RMS and max errors of the samples added (NaN if any was non-finite or none added).
    pub fn finish(&self) -> StateErrors {
        let stat = |i: usize| {
            if self.non_finite || self.samples == 0 {
                ErrorStat {
                    rms: f64::NAN,
                    max: f64::NAN,
                }
            } else {
                ErrorStat {
                    rms: (self.sum_sq[i] / self.samples as f64).sqrt(),
                    max: self.max_abs[i],
                }
            }
        };
        StateErrors {
            altitude_m: stat(0),
            climb_m_s: stat(1),
            accel_m_s2: stat(2),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vs(h: f64, v: f64, a: f64) -> VerticalState {
        VerticalState {
            altitude_m: h,
            climb_m_s: v,
            accel_m_s2: a,
        }
    }

    #[test]
    fn rms_and_max_of_a_known_error_sequence() {
        let mut acc = ErrorAccumulator::default();
        // errors 3 and 4 on H: rms = sqrt((9 + 16) / 2), max 4
        acc.add(&vs(0.0, 0.0, 0.0), &vs(3.0, -1.0, 0.0));
        acc.add(&vs(10.0, 0.0, 0.0), &vs(6.0, 1.0, 0.0));
        let e = acc.finish();
        assert!((e.altitude_m.rms - (12.5f64).sqrt()).abs() < 1e-12);
        assert_eq!(e.altitude_m.max, 4.0);
        assert_eq!(e.climb_m_s.rms, 1.0);
        assert_eq!(e.accel_m_s2.max, 0.0);
    }

    #[test]
    fn a_non_finite_estimate_poisons_the_score() {
        let mut acc = ErrorAccumulator::default();
        acc.add(&vs(0.0, 0.0, 0.0), &vs(f64::NAN, 0.0, 0.0));
        assert!(acc.finish().altitude_m.rms.is_nan());
        assert!(ErrorAccumulator::default().finish().climb_m_s.rms.is_nan());
    }
}
