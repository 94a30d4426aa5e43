//! The baseline predictors of docs/design.md "Estimation": `none`, `cv`, `ca`, `smith` (fixed first-order CAS model)
//! and `adaptive-smith` (first-order model identified online by RLS), each a [`Model`] that
//! propagates a start state over the delay window; [`ModelPredictor`] wraps one as a predictor.

use super::config::{AdaptiveSmithConfig, EstimatorConfig};
use super::least_squares::Rls;
use super::smith_form::{FirstOrderModel, SmithForecast, propagate_exact};
use super::stream::{CommandHistory, SampleHistory, steps_of_at_most};
use super::{Predictor, PredictorDiagnostics, PredictorKind, VerticalState};

/// What a causal predictor has received: samples and commands.
#[derive(Debug, Clone)]
pub(crate) struct Received {
    pub(crate) samples: SampleHistory,
    pub(crate) commands: CommandHistory,
    max_horizon_s: f64,
}

impl Received {
    /// Keeps `keep_s` of samples; predictions extrapolate at most that far past the newest
    /// sample (stale telemetry is held there, not extrapolated without bound).
    pub(crate) fn new(keep_s: f64) -> Self {
        Self {
            samples: SampleHistory::new(keep_s),
            commands: CommandHistory::new(),
            max_horizon_s: keep_s,
        }
    }

    /// The time a prediction for `now_s` is made for, given the newest sample time `s`.
    pub(crate) fn horizon_end(&self, s: f64, now_s: f64) -> f64 {
        now_s.clamp(s, s + self.max_horizon_s)
    }

    /// Stores a sample and forgets commands older than the history; false if not newer.
    pub(crate) fn push_sample(&mut self, t_s: f64, sample: VerticalState) -> bool {
        let fresh = self.samples.push(t_s, sample);
        if fresh && let Some(oldest) = self.samples.oldest_time_s() {
            self.commands.forget_before(oldest - 1.0);
        }
        fresh
    }
}

/// A model that turns the state at `start_s` into the state at `now_s`.
pub(crate) trait Model: Send {
    /// Called after each new sample is stored (identification happens here).
    fn observe(&mut self, _received: &Received) {}
    fn propagate(
        &self,
        received: &Received,
        start_s: f64,
        start: VerticalState,
        now_s: f64,
    ) -> VerticalState;
    /// The linear first-order model forecasts may use in Smith form (same result as
    /// `propagate`, without the walk over the window), if the model is one (adaptive models
    /// hold their parameters for a while of sample time).
    fn first_order(&self) -> Option<FirstOrderModel> {
        None
    }
    fn diagnostics(&self) -> PredictorDiagnostics {
        PredictorDiagnostics::default()
    }
}

/// `none`: the newest sample as is.
pub(crate) struct Hold;

impl Model for Hold {
    fn propagate(&self, _: &Received, _: f64, start: VerticalState, _: f64) -> VerticalState {
        start
    }
}

/// `cv`: constant climb rate over the sample's age.
pub(crate) struct ConstantVelocity;

impl Model for ConstantVelocity {
    fn propagate(&self, _: &Received, start_s: f64, x: VerticalState, now_s: f64) -> VerticalState {
        let age = (now_s - start_s).max(0.0);
        VerticalState {
            altitude_m: x.altitude_m + x.climb_m_s * age,
            ..x
        }
    }
}

/// `ca`: constant acceleration plus the jerk of a backward difference of a_y.
pub(crate) struct ConstantAcceleration {
    pub(crate) jerk_window_s: f64,
    /// Whether H takes the jerk too ([`Self::consistent`]); the `ca` baseline's does not.
    pub(crate) jerk_in_altitude: bool,
}

impl ConstantAcceleration {
    /// The `ca` baseline, as the reference implementation: the jerk in V_y and a_y, not in H.
    pub(crate) fn reference(jerk_window_s: f64) -> Self {
        Self {
            jerk_window_s,
            jerk_in_altitude: false,
        }
    }

    /// Constant jerk with H the integral of its V_y (+ j τ³/6), as the default predictor's own
    /// candidates use it: when a_y bends, the reference's H misses j τ³/6, 36 mm at
    /// j = −1 m/s³ over 0.6 s, which rbf's integrated model does not (JSBSim c172x, exact
    /// sensors: the default showed the reference's H and lost to rbf by up to 2.7x; sixteen
    /// flights replayed with eight link seeds, default / best baseline over 1.05 in 40 of 384
    /// cells instead of 59, largest 1.46 instead of 2.71: docs/results.md).
    pub(crate) fn consistent(jerk_window_s: f64) -> Self {
        Self {
            jerk_window_s,
            jerk_in_altitude: true,
        }
    }
}

impl Model for ConstantAcceleration {
    fn propagate(&self, r: &Received, start_s: f64, x: VerticalState, now_s: f64) -> VerticalState {
        let age = (now_s - start_s).max(0.0);
        let jerk = match r.samples.oldest_time_s() {
            Some(oldest) if start_s - oldest > 0.0 => {
                let window = self.jerk_window_s.min(start_s - oldest);
                let earlier = r.samples.at(start_s - window).unwrap_or(x);
                (x.accel_m_s2 - earlier.accel_m_s2) / window
            }
            _ => 0.0,
        };
        // The reference implementation keeps the jerk term out of H (docs/design.md "Estimation").
        let jerk_h = if self.jerk_in_altitude { jerk } else { 0.0 };
        VerticalState {
            altitude_m: x.altitude_m
                + x.climb_m_s * age
                + x.accel_m_s2 * age * age / 2.0
                + jerk_h * age * age * age / 6.0,
            climb_m_s: x.climb_m_s + x.accel_m_s2 * age + jerk * age * age / 2.0,
            accel_m_s2: x.accel_m_s2 + jerk * age,
        }
    }
}

/// `smith`: a_y' = (u − a_y)/T solved exactly with the buffered (piecewise-constant)
/// commands (more accurate than the RK4 at h ≤ 10 ms of docs/design.md "Estimation", to which it converges).
pub(crate) struct FixedFirstOrder {
    model: FirstOrderModel,
}

impl FixedFirstOrder {
    pub(crate) fn new(time_constant_s: f64) -> Self {
        Self {
            model: FirstOrderModel {
                c: 1.0 / time_constant_s,
                u_offset: 0.0,
            },
        }
    }
}

impl Model for FixedFirstOrder {
    fn propagate(&self, r: &Received, start_s: f64, x: VerticalState, now_s: f64) -> VerticalState {
        propagate_exact(self.model, x, start_s, now_s, &r.commands)
    }

    fn first_order(&self) -> Option<FirstOrderModel> {
        Some(self.model)
    }
}

/// `adaptive-smith`: a_y' = c (u − a_y) + b with (c, b) from RLS on the state-variable-filtered
/// delayed stream (filter w/(s + w)), commands aligned with the samples' vehicle times.
pub(crate) struct AdaptiveFirstOrder {
    cfg: AdaptiveSmithConfig,
    step_s: f64,
    rls: Rls,
    /// The parameters the Smith-form forecast runs with, and the sample time they were taken.
    forecast_model: Option<(FirstOrderModel, f64)>,
    /// Time up to which the filters have run, and the filtered a_y and u there.
    filtered_until_s: Option<f64>,
    accel_f: f64,
    command_f: f64,
    /// (h, exp(−w h), forgetting factor) of the last filter step length.
    step_factors: (f64, f64, f64),
}

impl AdaptiveFirstOrder {
    pub(crate) fn new(cfg: &EstimatorConfig) -> Self {
        let a = &cfg.adaptive_smith;
        Self {
            cfg: a.clone(),
            step_s: cfg.integration_step_s,
            rls: Rls::new(&a.theta0, &a.p0),
            forecast_model: None,
            filtered_until_s: None,
            accel_f: 0.0,
            command_f: 0.0,
            step_factors: (f64::NAN, 0.0, 0.0),
        }
    }

    /// The identified (c, b), c clipped to [c_min, c_max].
    pub(crate) fn parameters(&self) -> (f64, f64) {
        (
            self.rls.theta[0].clamp(self.cfg.c_min, self.cfg.c_max),
            self.rls.theta[1],
        )
    }

    /// a_y' = c (u − a_y) + b as c (u + b/c − a_y).
    fn model(&self) -> FirstOrderModel {
        let (c, b) = self.parameters();
        FirstOrderModel { c, u_offset: b / c }
    }
}

/// The forecast keeps the identified parameters this long (sample time) before taking the
/// current ones: each change rebuilds its trajectory over the delay window, and RLS with a
/// 20 s memory moves them by a negligible amount in this time.
const FORECAST_PARAMETER_HOLD_S: f64 = 0.05;

/// Longest sample gap the identification filters integrate across.
pub(crate) const MAX_FILTER_GAP_S: f64 = 2.0;

/// Exact response of x' = w (in − x) over `h` when `in` moves linearly from `in0` to `in1`.
/// `decay` = exp(−w h).
fn filter_step(x0: f64, in0: f64, in1: f64, w: f64, h: f64, decay: f64) -> f64 {
    let lag = (in1 - in0) / h / w;
    in1 - lag + (x0 - in0 + lag) * decay
}

impl Model for AdaptiveFirstOrder {
    fn observe(&mut self, r: &Received) {
        self.identify(r);
        // The forecast's parameters follow the samples, not the forecasts asked.
        if let Some((t_new, _)) = r.samples.newest() {
            let held = self.forecast_model.is_some_and(|(_, since)| {
                (0.0..FORECAST_PARAMETER_HOLD_S).contains(&(t_new - since))
            });
            if !held {
                self.forecast_model = Some((self.model(), t_new));
            }
        }
    }

    fn propagate(&self, r: &Received, start_s: f64, x: VerticalState, now_s: f64) -> VerticalState {
        propagate_exact(self.model(), x, start_s, now_s, &r.commands)
    }

    fn first_order(&self) -> Option<FirstOrderModel> {
        Some(
            self.forecast_model
                .map_or_else(|| self.model(), |(model, _)| model),
        )
    }

    fn diagnostics(&self) -> PredictorDiagnostics {
        let (c, b) = self.parameters();
        // In the paper's terms χ = f + g u: f = b − c a_y (shown at a_y = 0), g = c.
        PredictorDiagnostics {
            f_hat: b,
            g_hat: c,
            ..PredictorDiagnostics::default()
        }
    }
}

impl AdaptiveFirstOrder {
    /// Runs the identification filters and RLS up to the newest sample.
    fn identify(&mut self, r: &Received) {
        let Some((t_new, _)) = r.samples.newest() else {
            return;
        };
        let w = self.cfg.filter_rad_s;
        // After a telemetry gap longer than the filter's memory, restart it at the new sample
        // (integrating across an hour-long outage would be work without information).
        let restart = self
            .filtered_until_s
            .is_none_or(|t| t_new - t > MAX_FILTER_GAP_S);
        let (Some(mut t), false) = (self.filtered_until_s, restart) else {
            let x = r.samples.at(t_new).unwrap_or_default();
            self.accel_f = x.accel_m_s2;
            self.command_f = r.commands.at(t_new);
            self.filtered_until_s = Some(t_new);
            return;
        };
        let n = steps_of_at_most(t_new - t, self.step_s);
        let h = (t_new - t) / n;
        // One step from the previous sample to this one (the usual case): both ends are samples.
        let adjacent = n == 1.0 && r.samples.previous_time_s() == Some(t);
        // (h repeats up to the rounding of the sample times)
        if (self.step_factors.0 - h).abs() > 1e-12 * h || self.step_factors.0.is_nan() {
            self.step_factors = (h, (-w * h).exp(), (-h / self.cfg.forgetting_time_s).exp());
        }
        let (_, decay, lambda) = self.step_factors;
        for _ in 0..n as usize {
            let (a0, a1) = match (adjacent, r.samples.previous(), r.samples.newest()) {
                (true, Some((_, x0)), Some((_, x1))) => (x0.accel_m_s2, x1.accel_m_s2),
                _ => (
                    r.samples.at(t).map_or(0.0, |x| x.accel_m_s2),
                    r.samples.at(t + h).map_or(0.0, |x| x.accel_m_s2),
                ),
            };
            let u = r.commands.mean(t, t + h);
            self.accel_f = filter_step(self.accel_f, a0, a1, w, h, decay);
            self.command_f = filter_step(self.command_f, u, u, w, h, decay);
            t += h;
            // Filtered derivative: (w/(s+w)) s a = w (a − a_f).
            let target = w * (a1 - self.accel_f);
            let phi = [self.command_f - self.accel_f, 1.0];
            self.rls.update(&phi, target, lambda);
            self.rls.theta[0] = self.rls.theta[0].clamp(self.cfg.c_min, self.cfg.c_max);
        }
        self.filtered_until_s = Some(t_new);
    }
}

/// A predictor that propagates the newest sample with one model.
pub(crate) struct ModelPredictor<M: Model> {
    kind: PredictorKind,
    received: Received,
    model: M,
    /// The Smith form of the model, when it is a linear first-order one.
    smith: SmithForecast,
    initial: VerticalState,
}

impl<M: Model> ModelPredictor<M> {
    pub(crate) fn new(kind: PredictorKind, model: M, initial: VerticalState, keep_s: f64) -> Self {
        Self {
            kind,
            received: Received::new(keep_s),
            model,
            smith: SmithForecast::default(),
            initial,
        }
    }
}

impl<M: Model> Predictor for ModelPredictor<M> {
    fn kind(&self) -> PredictorKind {
        self.kind
    }

    fn on_command(&mut self, t_s: f64, accel_cmd_m_s2: f64) {
        self.smith.on_command(t_s);
        self.received.commands.push(t_s, accel_cmd_m_s2);
    }

    fn on_sample(&mut self, sample_time_s: f64, sample: VerticalState) {
        if self.received.push_sample(sample_time_s, sample) {
            self.model.observe(&self.received);
            if let Some(model) = self.model.first_order() {
                let commands = &self.received.commands;
                self.smith.on_sample(model, sample_time_s, sample, commands);
            }
        }
    }

    fn predict(&mut self, now_s: f64) -> VerticalState {
        match self.received.samples.newest() {
            Some((s, x)) => {
                let end = self.received.horizon_end(s, now_s);
                let r = &self.received;
                match self.model.first_order() {
                    Some(model) => self.smith.forecast(model, s, x, end, &r.commands),
                    None => self.model.propagate(r, s, x, end),
                }
            }
            None => self.initial,
        }
    }

    fn diagnostics(&self) -> PredictorDiagnostics {
        self.model.diagnostics()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> EstimatorConfig {
        EstimatorConfig::default()
    }

    fn predictor(kind: PredictorKind) -> Box<dyn Predictor> {
        super::super::build(kind, &cfg(), VerticalState::default(), 0.6).unwrap()
    }

    /// Feeds a plant given as closed-form state and command with a constant delay.
    fn run(
        p: &mut dyn Predictor,
        truth: impl Fn(f64) -> VerticalState,
        command: impl Fn(f64) -> f64,
        delay_s: f64,
        duration_s: f64,
    ) -> f64 {
        let dt = 0.001;
        let mut worst: f64 = 0.0;
        for k in 0..(duration_s / dt) as usize {
            let t = k as f64 * dt;
            p.on_command(t, command(t));
            let s = (t - delay_s).max(0.0);
            p.on_sample(s, truth(s));
            let x = p.predict(t);
            if t > duration_s / 2.0 {
                let e = truth(t);
                worst = worst
                    .max((x.altitude_m - e.altitude_m).abs())
                    .max((x.climb_m_s - e.climb_m_s).abs())
                    .max((x.accel_m_s2 - e.accel_m_s2).abs());
            }
        }
        worst
    }

    fn cubic(t: f64) -> VerticalState {
        // Constant jerk 0.3 m/s³.
        VerticalState {
            altitude_m: 1000.0 + 5.0 * t + 0.5 * t * t + 0.05 * t.powi(3),
            climb_m_s: 5.0 + t + 0.15 * t * t,
            accel_m_s2: 1.0 + 0.3 * t,
        }
    }

    #[test]
    fn zero_delay_prediction_is_the_sample() {
        for kind in [
            PredictorKind::None,
            PredictorKind::Cv,
            PredictorKind::Ca,
            PredictorKind::Smith,
            PredictorKind::AdaptiveSmith,
        ] {
            let worst = run(predictor(kind).as_mut(), cubic, |t| t.sin(), 0.0, 2.0);
            assert!(worst < 1e-9, "{kind:?}: {worst}");
        }
    }

    #[test]
    fn ca_is_exact_on_a_constant_acceleration_plant() {
        let parabola = |t: f64| VerticalState {
            altitude_m: 1000.0 + 5.0 * t + 0.75 * t * t,
            climb_m_s: 5.0 + 1.5 * t,
            accel_m_s2: 1.5,
        };
        let worst = run(
            predictor(PredictorKind::Ca).as_mut(),
            parabola,
            |_| 0.0,
            0.4,
            3.0,
        );
        assert!(worst < 1e-9, "{worst}");
        // With constant jerk only H misses, by j τ³/6 (the jerk term stays out of H).
        let worst = run(
            predictor(PredictorKind::Ca).as_mut(),
            cubic,
            |_| 0.0,
            0.4,
            3.0,
        );
        assert!((worst - 0.3 * 0.4f64.powi(3) / 6.0).abs() < 1e-6, "{worst}");
        let none = run(
            predictor(PredictorKind::None).as_mut(),
            cubic,
            |_| 0.0,
            0.4,
            3.0,
        );
        assert!(none > 1.0);
    }

    #[test]
    fn consistent_constant_jerk_is_exact_on_a_constant_jerk_plant() {
        let consistent = || {
            ModelPredictor::new(
                PredictorKind::Ca,
                ConstantAcceleration::consistent(cfg().ca.jerk_window_s),
                VerticalState::default(),
                0.6,
            )
        };
        let worst = run(&mut consistent(), cubic, |_| 0.0, 0.4, 3.0);
        assert!(worst < 1e-9, "{worst}");
        // On a constant acceleration it is the reference (the jerk is 0).
        let parabola = |t: f64| VerticalState {
            altitude_m: 1000.0 + 5.0 * t + 0.75 * t * t,
            climb_m_s: 5.0 + 1.5 * t,
            accel_m_s2: 1.5,
        };
        let worst = run(&mut consistent(), parabola, |_| 0.0, 0.4, 3.0);
        assert!(worst < 1e-9, "{worst}");
    }

    /// a_y' = (u − a_y)/T with u = 2 from t = 0 and a_y(0) = 0: a_y = 2 (1 − e^{−t/T}).
    fn first_order(t_const: f64) -> impl Fn(f64) -> VerticalState {
        move |t: f64| {
            let e = (-t / t_const).exp();
            VerticalState {
                altitude_m: 2.0 * (t * t / 2.0 - t_const * t + t_const * t_const * (1.0 - e)),
                climb_m_s: 2.0 * (t - t_const * (1.0 - e)),
                accel_m_s2: 2.0 * (1.0 - e),
            }
        }
    }

    #[test]
    fn smith_is_exact_on_its_own_plant() {
        let worst = run(
            predictor(PredictorKind::Smith).as_mut(),
            first_order(0.5),
            |_| 2.0,
            0.3,
            4.0,
        );
        assert!(worst < 1e-7, "{worst}");
    }

    #[test]
    fn adaptive_smith_converges_to_the_plant_time_constant() {
        let t_const = 0.25;
        let mut model = AdaptiveFirstOrder::new(&cfg());
        let mut received = Received::new(5.0);
        // A rich command: a_y' = (u − a_y)/T integrated finely.
        let (mut a, dt) = (0.0, 0.001);
        let u = |t: f64| 2.0 * (0.7 * t).sin() + (2.3 * t).sin();
        for k in 0..40_000 {
            let t = k as f64 * dt;
            received.commands.push(t, u(t));
            received.push_sample(
                t,
                VerticalState {
                    accel_m_s2: a,
                    ..Default::default()
                },
            );
            model.observe(&received);
            a += dt * (u(t) - a) / t_const;
        }
        let (c, b) = model.parameters();
        assert!((c - 1.0 / t_const).abs() < 0.1, "c = {c}");
        assert!(b.abs() < 0.05, "b = {b}");
    }

    /// `smith` through the Predictor interface at gateway-like times (irregular telemetry,
    /// late and out-of-order samples, commands at their own rate, a clock jump back, an hour
    /// of silence) answers what the direct integration from the newest sample answers.
    #[test]
    fn smith_form_predictor_matches_direct_integration_at_irregular_times() {
        let cfg = cfg();
        let mut p = predictor(PredictorKind::Smith);
        let mut direct = Received::new(2.6);
        let model = FixedFirstOrder::new(cfg.smith.time_constant_s);
        // A deterministic irregular schedule from a linear congruential sequence.
        let mut seed: u64 = 12345;
        let mut next = move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let (mut t, mut worst) = (0.0, 0.0f64);
        for k in 0..4000 {
            t += 0.002 + 0.03 * next();
            if k == 2500 {
                t += 3600.0;
            }
            if next() < 0.6 {
                let u = 3.0 * (0.4 * t).sin();
                p.on_command(t, u);
                direct.commands.push(t, u);
            }
            if next() < 0.7 {
                let s = t - 0.1 - 0.4 * next();
                let x = cubic(s);
                p.on_sample(s, x);
                direct.push_sample(s, x);
            }
            // Mostly now, sometimes a little back (a clock stepping back), sometimes ahead.
            let now = t + 0.05 * (next() - 0.3);
            let fast = p.predict(now);
            let expect = match direct.samples.newest() {
                Some((s, x)) => model.propagate(&direct, s, x, direct.horizon_end(s, now)),
                None => VerticalState::default(),
            };
            for (a, b) in [
                (fast.altitude_m, expect.altitude_m),
                (fast.climb_m_s, expect.climb_m_s),
                (fast.accel_m_s2, expect.accel_m_s2),
            ] {
                worst = worst.max((a - b).abs() / (1.0 + b.abs()));
            }
        }
        assert!(worst < 1e-9, "largest relative difference {worst}");
    }

    #[test]
    fn stale_telemetry_is_held_at_the_horizon_not_extrapolated_forever() {
        for kind in super::super::PredictorKind::ALL
            .into_iter()
            .filter(|k| k.is_causal())
        {
            let mut p = predictor(kind);
            run(p.as_mut(), cubic, |t| t.sin(), 0.2, 2.0);
            // The newest sample is at 1.8 s; the horizon is 0.6 + 2 s past it.
            let far = p.predict(3600.0);
            let edge = p.predict(1.8 + 2.6);
            assert_eq!(far, edge, "{kind:?}");
            assert!(far.altitude_m.is_finite());
        }
    }

    #[test]
    fn an_hour_long_outage_restarts_the_filters_instead_of_integrating_across() {
        for kind in [
            PredictorKind::AdaptiveSmith,
            PredictorKind::Rbf,
            PredictorKind::Learned,
        ] {
            let mut p = predictor(kind);
            run(p.as_mut(), cubic, |t| t.sin(), 0.2, 2.0);
            p.on_command(3602.0, 0.5);
            p.on_sample(3600.0, cubic(3600.0));
            let x = p.predict(3600.2);
            assert!(
                x.altitude_m.is_finite() && x.accel_m_s2.is_finite(),
                "{kind:?}"
            );
        }
    }
}
