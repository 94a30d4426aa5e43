//! The estimator's ideal test bench (tests only; labelled ideal): the simulated UCAV flies the
//! scenario's command at 1 kHz, its exact state passes through the paper's delayed-measurement
//! form (docs/design.md, "The link": ȳ(t) = y(s_eff(t))), and every predictor answers "the state
//! now" from that noise-free stream. It checks the predictors against the reference
//! implementation's figures; every product figure comes from the engine ([`super::flight`]).
use crate::estimate::{self, EstimatorConfig, Predictor, PredictorKind, VerticalState};
use crate::link::{DelayedStream, LinkProfile};
use crate::offline::result::{ExperimentResult, OfflineError, Trace};
use crate::offline::score::ErrorAccumulator;
use crate::sim::{Airframe, Scenario, Vehicle, VehicleState};

/// Everything that defines one offline flight.
pub struct ExperimentSpec {
    /// The airframe flown.
    pub airframe: Airframe,
    /// The command u(t) and the flight's length.
    pub scenario: Scenario,
    /// The delayed-measurement link.
    pub link: LinkProfile,
    /// The predictors' parameters.
    pub estimator: EstimatorConfig,
    /// The predictors run (non-causal ones included: this is the ideal bench).
    pub predictors: Vec<PredictorKind>,
    /// Added to every seed of the link profile (0 = the profile's own seeds).
    pub seed: u64,
    /// Errors are scored for t ≥ this (docs/design.md "Files and commands": 3 s, after the observers' transient).
    pub window_start_s: f64,
    /// Keep one trace row every this many integration steps (1 = every step).
    pub record_every: usize,
    /// Overrides the scenario's duration (tests run shortened flights).
    pub duration_s: Option<f64>,
}

pub(crate) fn vertical(state: &VehicleState) -> VerticalState {
    VerticalState {
        altitude_m: state.altitude_m,
        climb_m_s: state.climb_m_s,
        accel_m_s2: state.accel_m_s2,
    }
}

fn with_offset(x: VerticalState, offset: [f64; 3]) -> VerticalState {
    VerticalState {
        altitude_m: x.altitude_m + offset[0],
        climb_m_s: x.climb_m_s + offset[1],
        accel_m_s2: x.accel_m_s2 + offset[2],
    }
}

/// Flies `spec`, calling `progress` with the completed fraction now and then.
pub fn run_experiment(
    spec: &ExperimentSpec,
    progress: &mut dyn FnMut(f64),
) -> Result<ExperimentResult, OfflineError> {
    let dt_s = spec.scenario.dt_s;
    let duration_s = spec.duration_s.unwrap_or(spec.scenario.duration_s);
    if !(dt_s.is_finite() && dt_s > 0.0 && duration_s.is_finite() && duration_s > 0.0) {
        return Err(OfflineError::Invalid(format!(
            "scenario '{}': duration {duration_s} s and step {dt_s} s must be positive",
            spec.scenario.name
        )));
    }
    let record_every = spec.record_every.max(1);
    let steps = (duration_s / dt_s).round() as usize;
    let start_altitude_m = spec.scenario.h_init_m.unwrap_or(spec.airframe.h0_m());
    let mut vehicle = Vehicle::trimmed(&spec.airframe, start_altitude_m)?;
    let mut stream: DelayedStream<3> = DelayedStream::new(spec.link.round_trip_delay(spec.seed)?);
    let max_delay_s = spec.link.max_round_trip_s();

    let initial_truth = vertical(&vehicle.state());
    let initial_estimate = with_offset(initial_truth, spec.scenario.estimator_offset);
    let warnings = estimate::load_warnings(&spec.estimator, initial_estimate);
    let mut predictors: Vec<Box<dyn Predictor>> = spec
        .predictors
        .iter()
        .map(|&kind| estimate::build(kind, &spec.estimator, initial_estimate, max_delay_s))
        .collect::<Result<_, _>>()?;

    let mut trace = Trace {
        predictions: vec![Vec::with_capacity(steps / record_every + 1); predictors.len()],
        diagnostics: vec![Vec::with_capacity(steps / record_every + 1); predictors.len()],
        ..Trace::default()
    };
    let mut delayed_score = ErrorAccumulator::default();
    let mut scores = vec![ErrorAccumulator::default(); predictors.len()];
    let scenario = &spec.scenario;
    // The vehicle's stage times (its own clock, not k dt) and the predictors' k dt: two
    // sets of sine anchors, each following its own closely spaced times.
    let stage_inputs = scenario.stage_inputs();
    let sample_inputs = scenario.stage_inputs();
    let progress_every = (steps / 100).max(1);

    for k in 0..=steps {
        let t_s = k as f64 * dt_s;
        let state = vehicle.state();
        let truth = vertical(&state);
        let u = sample_inputs.command_m_s2(t_s);
        stream.push(t_s, [truth.altitude_m, truth.climb_m_s, truth.accel_m_s2]);
        let sample = stream.delayed(t_s);
        let delayed = VerticalState {
            altitude_m: sample.values[0],
            climb_m_s: sample.values[1],
            accel_m_s2: sample.values[2],
        };
        let scored = t_s >= spec.window_start_s;
        let recorded = k % record_every == 0;
        if scored {
            delayed_score.add(&truth, &delayed);
        }
        for (i, p) in predictors.iter_mut().enumerate() {
            p.advance(t_s);
            p.on_command(t_s, u);
            p.on_sample(sample.sample_time_s, delayed);
            if !p.kind().is_causal() {
                p.on_truth(t_s, truth);
            }
            let predicted = p.predict(t_s);
            if scored {
                scores[i].add(&truth, &predicted);
            }
            if recorded {
                trace.predictions[i].push(predicted);
                trace.diagnostics[i].push(p.diagnostics());
            }
        }
        if recorded {
            trace.t_s.push(t_s);
            trace.command_m_s2.push(u);
            trace.delay_s.push(sample.delay_s);
            trace.truth.push(truth);
            trace.delayed.push(delayed);
            trace.alpha_rad.push(state.alpha_rad);
            trace.elevator_rad.push(state.elevator_rad);
        }
        if k < steps {
            vehicle.step(dt_s, &|t| stage_inputs.command_m_s2(t), &|t| {
                stage_inputs.disturbance_accel_m_s2(t)
            })?;
        }
        if k % progress_every == 0 {
            progress(k as f64 / steps as f64);
        }
    }
    progress(1.0);

    Ok(ExperimentResult {
        airframe: spec.airframe.name().to_string(),
        scenario: spec.scenario.name.clone(),
        link: spec.link.name.clone(),
        duration_s,
        dt_s,
        window_start_s: spec.window_start_s,
        predictors: spec.predictors.clone(),
        delayed_errors: delayed_score.finish(),
        errors: scores.iter().map(ErrorAccumulator::finish).collect(),
        trace,
        warnings,
        integration_steps: steps,
    })
}
