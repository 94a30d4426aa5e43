//! The wrapper `build` puts around every predictor: no non-finite or absurd value reaches the
//! ground station. A non-finite input sample is refused (and counted); a non-finite
//! prediction, or one further from the newest sample than a 3 g manoeuvre could take the
//! aircraft (a diverged model: `rbf` on a real log's 2 Hz telemetry), rebuilds the predictor
//! from the newest finite sample and the commands kept since (a reset, counted), and the
//! delayed value is shown for that query.

use std::collections::VecDeque;

use super::stream::is_finite_state;
use super::{Predictor, PredictorDiagnostics, PredictorKind, Setpoint, VerticalState};

/// The vertical acceleration a prediction may add to the newest sample's own, and the slack
/// above it, before it counts as diverged (a 3 g pull-up is inside it).
const PLAUSIBLE_ACCEL_M_S2: f64 = 30.0;
const PLAUSIBLE_SLACK_M: f64 = 10.0;
const PLAUSIBLE_SLACK_M_S: f64 = 10.0;

/// Could the aircraft be at `predicted` `dt_s` after it was at `from`?
fn plausible(from: &VerticalState, dt_s: f64, predicted: &VerticalState) -> bool {
    let dt = dt_s.abs();
    // Beyond the acceleration the sample itself reports.
    let accel_m_s2 = from.accel_m_s2.abs() + PLAUSIBLE_ACCEL_M_S2;
    let reach_m = from.climb_m_s.abs() * dt + 0.5 * accel_m_s2 * dt * dt + PLAUSIBLE_SLACK_M;
    let reach_m_s = accel_m_s2 * dt + PLAUSIBLE_SLACK_M_S;
    (predicted.altitude_m - from.altitude_m).abs() <= reach_m
        && (predicted.climb_m_s - from.climb_m_s).abs() <= reach_m_s
}

/// Builds a fresh predictor with the given initial state.
pub(crate) type Rebuild = Box<dyn Fn(VerticalState) -> Box<dyn Predictor> + Send>;

pub(crate) struct Finite {
    inner: Box<dyn Predictor>,
    rebuild: Rebuild,
    /// The newest finite sample passed on, and the commands since it, less `keep_s` (what a
    /// rebuilt predictor is fed).
    newest: Option<(f64, VerticalState)>,
    commands: VecDeque<(f64, Setpoint)>,
    keep_s: f64,
    initial: VerticalState,
    resets: u64,
    refused_samples: u64,
}

impl Finite {
    pub(crate) fn new(
        inner: Box<dyn Predictor>,
        rebuild: Rebuild,
        initial: VerticalState,
        keep_s: f64,
    ) -> Self {
        Self {
            inner,
            rebuild,
            newest: None,
            commands: VecDeque::new(),
            keep_s,
            initial: if is_finite_state(&initial) {
                initial
            } else {
                VerticalState::default()
            },
            resets: 0,
            refused_samples: 0,
        }
    }

    /// What the ground station sees while the predictor cannot answer: the delayed value.
    fn delayed(&self) -> VerticalState {
        self.newest.map_or(self.initial, |(_, x)| x)
    }

    /// Drops commands before `t_s`, keeping the one in effect there.
    fn forget_commands_before(&mut self, t_s: f64) {
        while self.commands.get(1).is_some_and(|&(t, _)| t <= t_s) {
            self.commands.pop_front();
        }
    }

    fn reset(&mut self) {
        self.resets += 1;
        let start = self.delayed();
        let mut fresh = (self.rebuild)(start);
        for &(t, setpoint) in &self.commands {
            fresh.on_setpoint(t, setpoint);
        }
        if let Some((s, x)) = self.newest {
            fresh.on_sample(s, x);
        }
        self.inner = fresh;
    }
}

impl Predictor for Finite {
    fn kind(&self) -> PredictorKind {
        self.inner.kind()
    }

    fn on_command(&mut self, t_s: f64, accel_cmd_m_s2: f64) {
        self.on_setpoint(t_s, Setpoint::Accel(accel_cmd_m_s2));
    }

    fn on_setpoint(&mut self, t_s: f64, setpoint: Setpoint) {
        if t_s.is_finite() && setpoint.value().is_finite() {
            // (a command for an earlier time rewrites what follows it, as in the histories)
            while self.commands.back().is_some_and(|&(t, _)| t >= t_s) {
                self.commands.pop_back();
            }
            self.commands.push_back((t_s, setpoint));
            let horizon = self.newest.map_or(t_s, |(s, _)| s) - self.keep_s;
            self.forget_commands_before(horizon);
        }
        self.inner.on_setpoint(t_s, setpoint);
    }

    fn on_sample(&mut self, sample_time_s: f64, sample: VerticalState) {
        if !(sample_time_s.is_finite() && is_finite_state(&sample)) {
            self.refused_samples += 1;
            return;
        }
        if self.newest.is_none_or(|(t, _)| sample_time_s > t) {
            self.newest = Some((sample_time_s, sample));
            self.forget_commands_before(sample_time_s - self.keep_s);
        }
        self.inner.on_sample(sample_time_s, sample);
    }

    fn on_truth(&mut self, t_s: f64, truth: VerticalState) {
        if t_s.is_finite() && is_finite_state(&truth) {
            self.inner.on_truth(t_s, truth);
        }
    }

    fn advance(&mut self, now_s: f64) {
        self.inner.advance(now_s);
    }

    fn predict(&mut self, now_s: f64) -> VerticalState {
        let predicted = self.inner.predict(now_s);
        let believable = match self.newest {
            Some((t, x)) => plausible(&x, now_s - t, &predicted),
            None => true,
        };
        if is_finite_state(&predicted) && believable {
            return predicted;
        }
        self.reset();
        self.delayed()
    }

    fn diagnostics(&self) -> PredictorDiagnostics {
        PredictorDiagnostics {
            resets: self.resets,
            refused_samples: self.refused_samples,
            ..self.inner.diagnostics()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::{EstimatorConfig, PredictorKind, build, rbf};
    use super::*;

    /// 20 Hz telemetry of a coarse (1 m steps), noisy altitude with jumps of tens of metres;
    /// climb and acceleration from its differences, as a log with a poor altitude source
    /// gives them. Returns (sample time, sample) at each 1 ms query step, 0.3 s late.
    fn coarse_jumpy_stream(seconds: f64) -> Vec<(f64, VerticalState)> {
        let mut rng = 0x2545_f491_4f6c_dd1du64;
        let mut uniform = move || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            (rng >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let (period_s, delay_s) = (0.05, 0.3);
        let mut samples: Vec<(f64, VerticalState)> = Vec::new();
        let (mut previous_h, mut previous_v) = (100.0, 0.0);
        for k in 0..(seconds / period_s) as usize {
            let t = k as f64 * period_s;
            let jump = if k % 37 == 0 { 60.0 * uniform() } else { 0.0 };
            let h = (100.0 + 5.0 * (0.3 * t).sin() + 3.0 * uniform() + jump).round();
            let v = (h - previous_h) / period_s;
            let a = (v - previous_v) / period_s;
            (previous_h, previous_v) = (h, v);
            samples.push((
                t,
                VerticalState {
                    altitude_m: h,
                    climb_m_s: v,
                    accel_m_s2: a,
                },
            ));
        }
        let steps = (seconds / 0.001) as usize;
        let mut newest = 0;
        (0..steps)
            .map(|k| {
                let t = k as f64 * 0.001;
                while newest + 1 < samples.len() && samples[newest + 1].0 <= t - delay_s {
                    newest += 1;
                }
                samples[newest]
            })
            .collect()
    }

    #[test]
    fn a_diverging_rbf_is_reset_and_never_shows_a_non_finite_value() {
        let cfg = EstimatorConfig::default();
        let stream = coarse_jumpy_stream(30.0);
        let x0 = stream[0].1;
        let mut bare = rbf::CausalRbf::new(&cfg, x0, 2.6);
        let mut wrapped = build(PredictorKind::Rbf, &cfg, x0, 0.6).unwrap();
        let mut bare_non_finite = 0;
        for (k, &(s, sample)) in stream.iter().enumerate() {
            let t = k as f64 * 0.001;
            for p in [&mut bare as &mut dyn Predictor, wrapped.as_mut()] {
                p.on_command(t, 0.0);
                p.on_sample(s, sample);
            }
            bare_non_finite += usize::from(!is_finite_state(&bare.predict(t)));
            let shown = wrapped.predict(t);
            assert!(is_finite_state(&shown), "t {t}: {shown:?}");
        }
        assert!(bare_non_finite > 0, "the stream no longer breaks rbf");
        let resets = wrapped.diagnostics().resets;
        assert!(resets > 0, "{resets} resets");
    }

    #[test]
    fn a_prediction_no_aircraft_could_reach_is_a_divergence() {
        let from = VerticalState {
            altitude_m: 1000.0,
            climb_m_s: 20.0,
            accel_m_s2: 0.0,
        };
        // 0.5 s on at 20 m/s with a 3 g pull: within reach.
        let pull_up = VerticalState {
            altitude_m: 1000.0 + 20.0 * 0.5 + 0.5 * 29.0 * 0.25,
            climb_m_s: 20.0 + 29.0 * 0.5,
            accel_m_s2: 29.0,
        };
        assert!(plausible(&from, 0.5, &pull_up));
        for diverged in [
            VerticalState {
                altitude_m: 1000.0 + 35.0,
                ..from
            },
            VerticalState {
                climb_m_s: 20.0 - 26.0,
                ..from
            },
        ] {
            assert!(!plausible(&from, 0.5, &diverged), "{diverged:?}");
        }
        // Through the wrapper: a model that runs away 1 km is reset, the delayed value shown.
        struct RunsAway;
        impl Predictor for RunsAway {
            fn kind(&self) -> PredictorKind {
                PredictorKind::Rbf
            }
            fn on_command(&mut self, _: f64, _: f64) {}
            fn on_sample(&mut self, _: f64, _: VerticalState) {}
            fn predict(&mut self, _: f64) -> VerticalState {
                VerticalState {
                    altitude_m: 2000.0,
                    climb_m_s: 0.0,
                    accel_m_s2: 0.0,
                }
            }
        }
        let mut p = Finite::new(
            Box::new(RunsAway),
            Box::new(|_| Box::new(RunsAway)),
            from,
            1.0,
        );
        p.on_sample(10.0, from);
        assert_eq!(p.predict(10.3), from);
        assert_eq!(p.diagnostics().resets, 1);
    }

    /// A predictor that answers NaN once: the wrapper shows the delayed value, rebuilds it
    /// from that sample (with the commands kept), and refuses a NaN sample.
    #[test]
    fn an_injected_nan_resets_from_the_newest_finite_sample() {
        struct NanOnce {
            newest: VerticalState,
            nan_at_s: Option<f64>,
            commands: usize,
        }
        impl Predictor for NanOnce {
            fn kind(&self) -> PredictorKind {
                PredictorKind::Cv
            }
            fn on_command(&mut self, _: f64, _: f64) {
                self.commands += 1;
            }
            fn on_sample(&mut self, _: f64, s: VerticalState) {
                self.newest = s;
            }
            fn predict(&mut self, now_s: f64) -> VerticalState {
                if self.nan_at_s.is_some_and(|t| now_s >= t) {
                    return VerticalState {
                        climb_m_s: f64::NAN,
                        ..self.newest
                    };
                }
                VerticalState {
                    altitude_m: self.newest.altitude_m + 1.0,
                    ..self.newest
                }
            }
        }
        let commands_seen = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
        let seen = commands_seen.clone();
        let rebuild: Rebuild = Box::new(move |start| {
            // The rebuilt predictor answers finitely; record how many commands it was fed.
            let seen = seen.clone();
            struct Counting(NanOnce, std::sync::Arc<std::sync::atomic::AtomicUsize>);
            impl Predictor for Counting {
                fn kind(&self) -> PredictorKind {
                    self.0.kind()
                }
                fn on_command(&mut self, t: f64, u: f64) {
                    self.1.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    self.0.on_command(t, u);
                }
                fn on_sample(&mut self, t: f64, s: VerticalState) {
                    self.0.on_sample(t, s);
                }
                fn predict(&mut self, now_s: f64) -> VerticalState {
                    self.0.predict(now_s)
                }
            }
            let fresh = NanOnce {
                newest: start,
                nan_at_s: None,
                commands: 0,
            };
            Box::new(Counting(fresh, seen))
        });
        let inner = NanOnce {
            newest: VerticalState::default(),
            nan_at_s: Some(5.0),
            commands: 0,
        };
        let mut p = Finite::new(Box::new(inner), rebuild, VerticalState::default(), 1.0);
        let sample = |h: f64| VerticalState {
            altitude_m: h,
            climb_m_s: 0.5,
            accel_m_s2: 0.0,
        };
        for k in 0..100 {
            let t = k as f64 * 0.1;
            p.on_command(t, 1.0);
            p.on_sample(t - 0.3, sample(t));
            if k == 60 {
                p.on_sample(
                    t - 0.25,
                    VerticalState {
                        altitude_m: f64::NAN,
                        ..sample(t)
                    },
                );
            }
            let shown = p.predict(t);
            assert!(is_finite_state(&shown), "t {t}: {shown:?}");
            if k == 50 {
                // The first NaN: the delayed value, then the rebuilt predictor's answer.
                assert_eq!(shown, sample(t));
                assert_eq!(
                    p.predict(t),
                    VerticalState {
                        altitude_m: t + 1.0,
                        ..sample(t)
                    }
                );
            }
        }
        let d = p.diagnostics();
        assert_eq!((d.resets, d.refused_samples), (1, 1));
        // Commands since the newest sample less `keep_s` (1 s at 10 Hz: about 14), then new ones.
        let fed = commands_seen.load(std::sync::atomic::Ordering::Relaxed);
        assert!((10 + 49..=20 + 49).contains(&fed), "{fed} commands");
    }
}
