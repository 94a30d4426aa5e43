//! One offline flight through the engine (docs/design.md, "The engine"): the built-in vehicle
//! and the gateway core on a virtual clock, no sockets, as fast as the CPU allows. The
//! scenario's command u(t) is flown by the core's virtual pilot through the uplink; the
//! vehicle's standard telemetry crosses the emulated downlink; what the core transmits to the
//! ground side (UCAV_PREDICTION, one per predictor) is decoded and scored against the
//! vehicle-side truth tap, which never feeds a predictor.
//! Deterministic: the same spec gives the same numbers; no clock is read.

use std::net::{Ipv4Addr, SocketAddr};

use ucavlink_dialect::ucav;

use crate::autopilot::{AutopilotConfig, SimAutopilot};
use crate::estimate::{self, EstimatorConfig, PredictorKind, VerticalState};
use crate::gateway::{CoreOptions, GatewayCore, PilotPlan, UdpEndpoint, VehicleSetup};
use crate::link::LinkProfile;
use crate::offline::ground::{self, GroundScorer, Instant};
use crate::offline::result::{ExperimentResult, OfflineError};
use crate::sim::{Airframe, Scenario, SensorConfig};

/// The ground station the offline driver plays (never a socket: only a routing key).
const GROUND: SocketAddr = SocketAddr::new(std::net::IpAddr::V4(Ipv4Addr::LOCALHOST), 14550);

/// Everything that defines one flight.
#[derive(Debug, Clone)]
pub struct FlightSpec {
    /// The airframe flown.
    pub airframe: Airframe,
    /// The pilot's command u(t) and the flight's length.
    pub scenario: Scenario,
    /// The emulated link.
    pub link: LinkProfile,
    /// The predictors' parameters.
    pub estimator: EstimatorConfig,
    /// Causal predictors; the first is the one shown (it rewrites the telemetry).
    pub predictors: Vec<PredictorKind>,
    /// The vehicle's sensors (the airframe's `[sensors]` unless overridden).
    pub sensors: SensorConfig,
    /// Seeds the link and the sensors (added to the link profile's own seeds).
    pub seed: u64,
    /// Errors are scored for t ≥ this.
    pub window_start_s: f64,
    /// Keep one trace row every this many prediction instants (1 = every one).
    pub record_every: usize,
    /// Overrides the scenario's duration.
    pub duration_s: Option<f64>,
}

impl FlightSpec {
    /// The paper's scenario and link around `airframe`, with the airframe's own sensors.
    pub fn paper(airframe: Airframe, predictors: Vec<PredictorKind>) -> Result<Self, OfflineError> {
        Ok(Self {
            sensors: *airframe.sensors(),
            airframe,
            scenario: Scenario::load("paper")?,
            link: LinkProfile::load("paper")?,
            estimator: EstimatorConfig::default(),
            predictors,
            seed: 0,
            window_start_s: 3.0,
            record_every: 1,
            duration_s: None,
        })
    }

    /// Pilot and scoring rate: the telemetry's (50 Hz), or every sim step with ideal sensors.
    pub fn rate_hz(&self) -> f64 {
        match self.sensors {
            SensorConfig::Ideal => 1.0 / self.scenario.dt_s,
            SensorConfig::Realistic(_) => crate::gateway::core::PILOT_RATE_HZ,
        }
    }
}

/// Flies `spec`, calling `progress` with the completed fraction now and then.
pub fn fly(
    spec: &FlightSpec,
    progress: &mut dyn FnMut(f64),
) -> Result<ExperimentResult, OfflineError> {
    let duration_s = spec.duration_s.unwrap_or(spec.scenario.duration_s);
    let dt_s = spec.scenario.dt_s;
    if !(dt_s.is_finite() && dt_s > 0.0 && duration_s.is_finite() && duration_s > 0.0) {
        return Err(OfflineError::Invalid(format!(
            "scenario '{}': duration {duration_s} s and step {dt_s} s must be positive",
            spec.scenario.name
        )));
    }
    if let Some(k) = spec.predictors.iter().find(|k| !k.is_causal()) {
        return Err(OfflineError::Invalid(format!(
            "predictor '{}' is not causal: the engine never gives a predictor the true state",
            k.name()
        )));
    }
    let predictors: Vec<PredictorKind> = if spec.predictors.is_empty() {
        vec![PredictorKind::default_causal()]
    } else {
        spec.predictors.clone()
    };
    let start_altitude_m = spec.scenario.h_init_m.unwrap_or(spec.airframe.h0_m());
    let vehicle = SimAutopilot::new(
        spec.airframe.clone(),
        AutopilotConfig {
            initial_altitude_m: Some(start_altitude_m),
            sim_dt_s: dt_s,
            sensors: spec.sensors,
            sensor_seed: spec.seed,
            ..AutopilotConfig::default()
        },
    )
    .map_err(|e| OfflineError::Invalid(format!("built-in vehicle: {e}")))?;
    let initial = vertical(&vehicle.truth());
    let warnings = estimate::load_warnings(&spec.estimator, initial);

    let rate_hz = spec.rate_hz();
    let mut options = CoreOptions::new(
        vec![UdpEndpoint::Out(GROUND)],
        VehicleSetup::Builtin(Box::new(vehicle)),
        spec.link.clone(),
    );
    options.seed = spec.seed;
    options.predictor = predictors[0];
    options.compare = predictors[1..].to_vec();
    options.estimator = spec.estimator.clone();
    options.pilot = PilotPlan::Scenario {
        scenario: spec.scenario.clone(),
        rate_hz,
    };
    options.prediction_rate_hz = rate_hz;
    options.link_status_rate_hz = 0.0;
    options.stats_log_interval_s = 0.0;
    options.log_ground_stations = false;
    let mut core =
        GatewayCore::new(options).map_err(|e| OfflineError::Invalid(format!("engine: {e}")))?;

    let mut ground = GroundRecorder::new(&predictors, spec.window_start_s, spec.record_every);
    let progress_every_s = duration_s / 100.0;
    let mut next_progress_s = 0.0;
    while let Some(t) = core.next_deadline_s() {
        if t > duration_s + 1e-9 {
            break;
        }
        core.handle_timeout(t);
        if let Some(why) = core.builtin_failure() {
            return Err(OfflineError::Invalid(format!(
                "the vehicle left the flight envelope at t = {t:.3} s: {why}"
            )));
        }
        while let Some(tx) = core.poll_transmit() {
            ground.receive(&core, t, &tx.bytes);
        }
        if t >= next_progress_s {
            progress((t / duration_s).min(1.0));
            next_progress_s += progress_every_s;
        }
    }
    progress(1.0);
    Ok(ground.finish(spec, &predictors, duration_s, rate_hz, warnings))
}

fn vertical(s: &crate::sim::VehicleState) -> VerticalState {
    VerticalState {
        altitude_m: s.altitude_m,
        climb_m_s: s.climb_m_s,
        accel_m_s2: s.accel_m_s2,
    }
}

/// The offline ground station: the shared scorer, fed the built-in vehicle's truth tap.
struct GroundRecorder {
    scorer: GroundScorer,
}

impl GroundRecorder {
    fn new(predictors: &[PredictorKind], window_start_s: f64, record_every: usize) -> Self {
        Self {
            scorer: GroundScorer::new(predictors, window_start_s, record_every),
        }
    }

    fn receive(&mut self, core: &GatewayCore, now_s: f64, datagram: &[u8]) {
        for p in ground::predictions(datagram) {
            if self.scorer.is_new_instant(now_s) {
                self.start_row(core, now_s, &p);
            }
            self.scorer.add(now_s, &p);
        }
    }

    /// A new prediction instant: the truth at the vehicle's present, the delayed sample shown.
    fn start_row(&mut self, core: &GatewayCore, now_s: f64, p: &ucav::UCAV_PREDICTION_DATA) {
        let vehicle_now_s = core.vehicle_now_s(now_s);
        let truth = core
            .truth()
            .map_or(VerticalState::default(), |t| t.carried_to(vehicle_now_s));
        let kept = self.scorer.start(
            now_s,
            Instant {
                t_s: vehicle_now_s,
                command_m_s2: core.builtin_command_m_s2().unwrap_or(f64::NAN),
                sample_age_s: f64::from(p.sample_age_s),
                truth: Some(truth),
                delayed: Some(ground::delayed_of(p)),
                shift: Some(VerticalState::default()),
            },
        );
        if kept {
            let state = core.builtin_truth();
            let tr = &mut self.scorer.trace;
            tr.alpha_rad
                .push(state.as_ref().map_or(f64::NAN, |s| s.alpha_rad));
            tr.elevator_rad
                .push(state.as_ref().map_or(f64::NAN, |s| s.elevator_rad));
        }
    }

    fn finish(
        self,
        spec: &FlightSpec,
        predictors: &[PredictorKind],
        duration_s: f64,
        rate_hz: f64,
        warnings: Vec<String>,
    ) -> ExperimentResult {
        let (delayed_errors, errors, trace) = self.scorer.finish();
        ExperimentResult {
            airframe: spec.airframe.name().to_string(),
            scenario: spec.scenario.name.clone(),
            link: spec.link.name.clone(),
            duration_s,
            dt_s: 1.0 / rate_hz,
            window_start_s: spec.window_start_s,
            predictors: predictors.to_vec(),
            delayed_errors,
            errors,
            trace,
            warnings,
            integration_steps: (duration_s / spec.scenario.dt_s).round() as usize,
        }
    }
}
