//! `learned`, the default causal predictor: a discrete-time linear model of aircraft plus CAS
//! (input u = a_yc, output a_y), identified online by ridge least squares on the time-aligned
//! delayed stream and iterated over the delay window with the buffered commands; a hindcast
//! (predicting each newly arrived sample from older data) compares it with the baselines and
//! falls back per state.

use super::baseline::{AdaptiveFirstOrder, ConstantAcceleration, Hold, Model, Received};
use super::config::{EstimatorConfig, LearnedConfig};
use super::least_squares::{MAX_PARAMETERS, RidgeLeastSquares};
use super::stream::{CommandWalker, from_array, to_array};
use super::{Predictor, PredictorDiagnostics, PredictorKind, VerticalState};

/// a_y on a grid of step Δ: the slope d_k = (a_k − a_{k−1})/Δ follows
/// d_k = Σ α_i d_{k−i} + γ a_{k−1} + Σ β_j ū_{k−j} + c, ū_j the mean command over grid step j.
/// Δ is the configured grid step, coarsened when telemetry is sparser (Δ ≥ interval / gap
/// limit); a change of rate restarts the identification.
pub(crate) struct GridModel {
    cfg: LearnedConfig,
    fit: RidgeLeastSquares,
    step_s: f64,
    /// Next grid index to learn from, and the number of updates since the last restart.
    next_k: Option<i64>,
    pub(crate) updates: usize,
    /// Grid points examined so far (identification work, bounded per sample).
    pub(crate) grid_points_visited: u64,
    /// Recent intervals between samples (their median sets the grid).
    intervals: Vec<f64>,
    last_sample_s: Option<f64>,
}

/// Beyond this the model's own forecast is not believed (a diverging identified model).
const MAX_FORECAST_ACCEL_M_S2: f64 = 200.0;
/// Largest orders (config validation) and regressor length.
const MAX_ORDER: usize = 8;
const MAX_REGRESSOR: usize = 2 * MAX_ORDER + 2;
const _: () = assert!(MAX_REGRESSOR <= MAX_PARAMETERS);
/// Coarsest grid the model is identified on; sparser telemetry is left to the baselines.
const MAX_GRID_STEP_S: f64 = 0.05;
/// Sample intervals per check of the telemetry rate (the median resists the bursts and
/// stalls a varying delay puts into the stream).
const INTERVALS_PER_REGRID: usize = 31;

impl GridModel {
    pub(crate) fn new(cfg: &EstimatorConfig) -> Self {
        let c = &cfg.learned;
        Self {
            cfg: c.clone(),
            fit: Self::fresh_fit(c),
            step_s: c.grid_step_s,
            next_k: None,
            updates: 0,
            grid_points_visited: 0,
            intervals: Vec::with_capacity(INTERVALS_PER_REGRID),
            last_sample_s: None,
        }
    }

    fn fresh_fit(c: &LearnedConfig) -> RidgeLeastSquares {
        RidgeLeastSquares::new(c.accel_order + 1 + c.command_order + 1, 1.0 / c.p0, c.ridge)
    }

    /// [slopes…, a_{k−1}, commands…, 1] in a fixed buffer; returns it and its length.
    fn regressor(
        &self,
        slopes: &[f64],
        accel_prev: f64,
        commands: &[f64],
    ) -> ([f64; MAX_REGRESSOR], usize) {
        let mut phi = [0.0; MAX_REGRESSOR];
        let (na, nb) = (slopes.len(), commands.len());
        phi[..na].copy_from_slice(slopes);
        phi[na] = accel_prev;
        phi[na + 1..na + 1 + nb].copy_from_slice(commands);
        phi[na + 1 + nb] = 1.0;
        (phi, na + nb + 2)
    }

    pub(crate) fn trained(&self) -> bool {
        self.updates >= self.cfg.warmup_updates && self.step_s <= MAX_GRID_STEP_S
    }

    /// Tracks the telemetry interval; refits the grid (and restarts learning) when it changes.
    fn follow_sample_rate(&mut self, newest_s: f64) {
        if let Some(last) = self.last_sample_s {
            self.intervals.push(newest_s - last);
        }
        self.last_sample_s = Some(newest_s);
        if self.intervals.len() < INTERVALS_PER_REGRID {
            return;
        }
        self.intervals.sort_by(f64::total_cmp);
        let median = self.intervals[INTERVALS_PER_REGRID / 2];
        self.intervals.clear();
        let base = self.cfg.grid_step_s;
        let needed = median / self.cfg.max_sample_gap_steps;
        let wanted = base * (needed / base).ceil().max(1.0);
        if !(0.67..=1.5).contains(&(wanted / self.step_s)) {
            self.step_s = wanted;
            self.fit = Self::fresh_fit(&self.cfg);
            self.updates = 0;
            self.next_k = None;
        }
    }
}

impl Model for GridModel {
    fn observe(&mut self, r: &Received) {
        let (Some((newest, _)), Some(oldest)) = (r.samples.newest(), r.samples.oldest_time_s())
        else {
            return;
        };
        self.follow_sample_rate(newest);
        let dt = self.step_s;
        if dt > MAX_GRID_STEP_S {
            return;
        }
        let (na, nb) = (self.cfg.accel_order, self.cfg.command_order);
        let lookback = (na.max(nb) + 1) as f64 * dt;
        let first_k = ((oldest + lookback) / dt).ceil() as i64;
        let mut k = self.next_k.unwrap_or(first_k).max(first_k);
        let lambda = (-dt / self.cfg.forgetting_time_s).exp();
        // (with a little slack: telemetry exactly at the limit counts as dense)
        let max_gap = self.cfg.max_sample_gap_steps * dt * (1.0 + 1e-6);
        // No grid point inside a gap wider than `max_gap` is dense: skip the gap instead of
        // walking it (a vehicle clock that leaps a day ahead is 8.6 million 10 ms points).
        if let Some(previous) = r.samples.previous_time_s()
            && newest - previous > max_gap
        {
            k = k.max((newest / dt).floor() as i64);
        }
        while (k as f64) * dt <= newest {
            self.grid_points_visited += 1;
            let t_k = k as f64 * dt;
            // Only densely sampled stretches teach the model (no interpolated gaps).
            let dense =
                (0..=na + 1).all(|j| r.samples.gap_around_s(t_k - j as f64 * dt) <= max_gap);
            if dense {
                let mut accel = [0.0; MAX_ORDER + 2];
                for (j, a) in accel.iter_mut().enumerate().take(na + 2) {
                    *a = r
                        .samples
                        .at(t_k - j as f64 * dt)
                        .map_or(0.0, |x| x.accel_m_s2);
                }
                let slope = |j: usize| (accel[j] - accel[j + 1]) / dt;
                let mut slopes = [0.0; MAX_ORDER];
                for (j, d) in slopes.iter_mut().enumerate().take(na) {
                    *d = slope(j + 1);
                }
                let mut commands = [0.0; MAX_ORDER];
                for (j, u) in commands.iter_mut().enumerate().take(nb) {
                    *u = r
                        .commands
                        .mean(t_k - (j + 1) as f64 * dt, t_k - j as f64 * dt);
                }
                let (phi, n) = self.regressor(&slopes[..na], accel[1], &commands[..nb]);
                self.fit.update(&phi[..n], slope(0), lambda);
                self.updates += 1;
            }
            k += 1;
        }
        self.next_k = Some(k);
    }

    fn propagate(&self, r: &Received, start_s: f64, x: VerticalState, now_s: f64) -> VerticalState {
        if now_s - start_s <= 0.0 {
            return x;
        }
        let dt = self.step_s;
        let nb = self.cfg.command_order;
        let mut walker = r.commands.walker(start_s - nb as f64 * dt);
        let z = self.start_state(r, start_s, &x, &mut walker);
        let (na, nb) = (self.cfg.accel_order, self.cfg.command_order);
        // (compiled for the built-in orders; any other is padded to the largest)
        let forecast = if (na, nb) == (DEFAULT_ORDER, DEFAULT_ORDER) {
            forecast::<DEFAULT_ORDER, DEFAULT_ORDER>
        } else {
            forecast::<MAX_ORDER, MAX_ORDER>
        };
        let forecast = forecast(&self.fit.theta, na, nb, &z, walker, dt, start_s, now_s);
        match forecast {
            Some(x) => from_array(&x),
            None => ConstantAcceleration { jerk_window_s: dt }.propagate(r, start_s, x, now_s),
        }
    }
}

/// The orders of the built-in configuration (its forecast loop is compiled for them).
const DEFAULT_ORDER: usize = 4;

/// The grid steps of [`GridModel::propagate`] from the start state `z` (orders `na` ≤ NA,
/// `nb` ≤ NB: the coefficients beyond them are 0): d_k = Σ α_i d_{k−1−i} + γ a_{k−1} +
/// Σ β_j ū_{k−j} + c, a_y linear over each step (exact kinematics; the last step may be
/// shorter). None if the forecast diverges.
///
/// The forecast is a chain of dependent steps: its length, not its arithmetic, sets the time.
/// So a_{k−1} = a_{k−1−NA} + Δ (d_{k−1} + … + d_{k−NA}) is folded in: d_k = Σ (α_i + γΔ)
/// d_{k−1−i} + γ a_{k−1−NA} + inputs, and only one multiply-add depends on the step before.
#[allow(clippy::too_many_arguments)]
#[inline]
fn forecast<const NA: usize, const NB: usize>(
    theta: &[f64],
    na: usize,
    nb: usize,
    z: &GridState,
    mut walker: CommandWalker<'_>,
    dt: f64,
    start_s: f64,
    now_s: f64,
) -> Option<[f64; 3]> {
    let gamma = theta[na];
    let mut folded = [gamma * dt; NA];
    for (k, alpha) in folded.iter_mut().zip(&theta[..na]) {
        *k += alpha;
    }
    let mut beta = [0.0; NB];
    beta[..nb].copy_from_slice(&theta[na + 1..na + 1 + nb]);
    let constant = theta[na + 1 + nb];
    let (mut h, mut v, mut a) = (z[0], z[1], z[2]);
    // Slopes and command means, newest first (beyond the orders: 0, with 0 coefficients).
    let (mut slopes, mut means) = ([0.0; NA], [0.0; NB]);
    slopes[..na].copy_from_slice(&z[3..3 + na]);
    means[..nb].copy_from_slice(&z[3 + na..3 + na + nb]);
    // a_{k−2} … a_{k−1−NA}, newest first, consistent with the slopes.
    let mut earlier_accel = [0.0; NA];
    let mut back = a;
    for (e, d) in earlier_accel.iter_mut().zip(&slopes) {
        back -= d * dt;
        *e = back;
    }
    let (inv_dt, half_dt2, sixth_dt3) = (1.0 / dt, dt * dt / 2.0, dt.powi(3) / 6.0);
    let mut t = start_s;
    while t < now_s {
        // (shifted by value: the arrays stay in registers)
        let u = walker.integral_until(t + dt) * inv_dt;
        means = std::array::from_fn(|j| if j == 0 { u } else { means[j - 1] });
        // Everything but the newest slope's term is known a step ahead (the late terms last).
        let mut early = constant + gamma * earlier_accel[NA - 1];
        for j in 0..NB {
            early += beta[j] * means[j];
        }
        for i in (1..NA).rev() {
            early += folded[i] * slopes[i];
        }
        let d = folded[0] * slopes[0] + early;
        let remaining = now_s - t;
        if remaining < dt {
            let (h2, h3) = (remaining * remaining / 2.0, remaining.powi(3) / 6.0);
            h += v * remaining + a * h2 + d * h3;
            v += a * remaining + d * h2;
            a += d * remaining;
            break;
        }
        h += v * dt + a * half_dt2 + d * sixth_dt3;
        v += a * dt + d * half_dt2;
        earlier_accel = std::array::from_fn(|i| if i == 0 { a } else { earlier_accel[i - 1] });
        a += d * dt;
        slopes = std::array::from_fn(|i| if i == 0 { d } else { slopes[i - 1] });
        t += dt;
        if !(a.is_finite() && a.abs() < MAX_FORECAST_ACCEL_M_S2) {
            return None;
        }
    }
    (a.is_finite() && a.abs() < MAX_FORECAST_ACCEL_M_S2).then_some([h, v, a])
}

/// The forecast state z = [H, V_y, a_y, slopes d (newest first), command means (newest
/// first)]; one grid step is linear in z and the step's command mean.
type GridState = [f64; 3 + 2 * MAX_ORDER];

impl GridModel {
    /// z at `start_s`: the sample's state, the slopes of the interpolated history before it and
    /// (if `with_commands`) the command means of the grid steps before it.
    fn start_state(
        &self,
        r: &Received,
        start_s: f64,
        x: &VerticalState,
        commands: &mut CommandWalker<'_>,
    ) -> GridState {
        let dt = self.step_s;
        let (na, nb) = (self.cfg.accel_order, self.cfg.command_order);
        let mut z = [0.0; 3 + 2 * MAX_ORDER];
        z[..3].copy_from_slice(&to_array(x));
        let mut earlier = [0.0; MAX_ORDER];
        r.samples
            .accel_back_from(start_s, dt, &mut earlier[..na], x.accel_m_s2);
        let mut later = x.accel_m_s2;
        for j in 0..na {
            z[3 + j] = (later - earlier[j]) / dt;
            later = earlier[j];
        }
        // Oldest first (means over [s − (j+1)Δ, s − jΔ]); the walker ends at `start_s`.
        for j in (0..nb).rev() {
            z[3 + na + j] = commands.mean_until(start_s - j as f64 * dt);
        }
        z
    }
}

/// The candidates the hindcast compares: the learned model first, then the baselines.
const CANDIDATES: usize = 4;

pub(crate) struct LearnedPredictor {
    received: Received,
    grid: GridModel,
    adaptive: AdaptiveFirstOrder,
    ca: ConstantAcceleration,
    initial: VerticalState,
    cfg: LearnedConfig,
    /// Smoothed squared hindcast errors per candidate and state; None until the first hindcast.
    hindcast_mse: Option<[[f64; 3]; CANDIDATES]>,
    last_hindcast_s: f64,
    /// Typical age of the newest sample when predictions are asked for (the hindcast horizon).
    typical_age_s: f64,
    chosen: [usize; 3],
}

impl LearnedPredictor {
    pub(crate) fn new(cfg: &EstimatorConfig, initial: VerticalState, keep_s: f64) -> Self {
        Self {
            received: Received::new(keep_s),
            grid: GridModel::new(cfg),
            adaptive: AdaptiveFirstOrder::new(cfg),
            ca: ConstantAcceleration {
                jerk_window_s: cfg.ca.jerk_window_s,
            },
            initial,
            cfg: cfg.learned.clone(),
            hindcast_mse: None,
            last_hindcast_s: f64::NEG_INFINITY,
            typical_age_s: ((keep_s - 2.0) / 2.0).max(cfg.learned.grid_step_s),
            // Until the first hindcast: the newest sample as is (a predictor must not harm).
            chosen: [CANDIDATES - 1; 3],
        }
    }

    fn candidate(&self, i: usize) -> &dyn Model {
        match i {
            0 => &self.grid,
            1 => &self.adaptive,
            2 => &self.ca,
            _ => &Hold,
        }
    }

    fn hindcast(&mut self, s: f64, actual: VerticalState) {
        // Start from a sample really received (not an interpolated point: on sparse
        // telemetry interpolation would flatter every model) about one typical age earlier.
        let r = &self.received;
        let Some((start_s, start)) = r.samples.at_or_before(s - self.typical_age_s) else {
            return;
        };
        if r.samples.oldest_time_s().is_none_or(|t| t > start_s - 0.2) {
            return;
        }
        let alpha = 1.0 - (-self.cfg.hindcast_interval_s / self.cfg.hindcast_time_constant_s).exp();
        let mut mse = self.hindcast_mse.unwrap_or([[f64::NAN; 3]; CANDIDATES]);
        for (i, row) in mse.iter_mut().enumerate() {
            let p = self.candidate(i).propagate(r, start_s, start, s);
            let e = [
                p.altitude_m - actual.altitude_m,
                p.climb_m_s - actual.climb_m_s,
                p.accel_m_s2 - actual.accel_m_s2,
            ];
            for j in 0..3 {
                let e2 = if e[j].is_finite() {
                    e[j] * e[j]
                } else {
                    f64::INFINITY
                };
                row[j] = if row[j].is_nan() {
                    e2
                } else {
                    row[j] + alpha * (e2 - row[j])
                };
            }
        }
        self.hindcast_mse = Some(mse);
        for j in 0..3 {
            let best_baseline = (1..CANDIDATES)
                .min_by(|&a, &b| mse[a][j].total_cmp(&mse[b][j]))
                .unwrap_or(1);
            let learned_ok =
                self.grid.trained() && mse[0][j] <= self.cfg.fallback_ratio * mse[best_baseline][j];
            self.chosen[j] = if learned_ok { 0 } else { best_baseline };
        }
    }
}

impl Predictor for LearnedPredictor {
    fn kind(&self) -> PredictorKind {
        PredictorKind::Learned
    }

    fn on_command(&mut self, t_s: f64, accel_cmd_m_s2: f64) {
        self.received.commands.push(t_s, accel_cmd_m_s2);
    }

    fn on_sample(&mut self, sample_time_s: f64, sample: VerticalState) {
        if !self.received.push_sample(sample_time_s, sample) {
            return;
        }
        self.grid.observe(&self.received);
        self.adaptive.observe(&self.received);
        if sample_time_s - self.last_hindcast_s >= self.cfg.hindcast_interval_s {
            self.last_hindcast_s = sample_time_s;
            self.hindcast(sample_time_s, sample);
        }
    }

    fn predict(&mut self, now_s: f64) -> VerticalState {
        let Some((s, x)) = self.received.samples.newest() else {
            return self.initial;
        };
        let now_s = self.received.horizon_end(s, now_s);
        let age = now_s - s;
        self.typical_age_s += 0.01 * (age.max(self.cfg.grid_step_s) - self.typical_age_s);
        let mut out = [0.0; 3];
        let mut done = [false; CANDIDATES];
        for j in 0..3 {
            let i = self.chosen[j];
            if done[i] {
                continue;
            }
            done[i] = true;
            let p = self.candidate(i).propagate(&self.received, s, x, now_s);
            for (k, value) in [p.altitude_m, p.climb_m_s, p.accel_m_s2]
                .into_iter()
                .enumerate()
            {
                if self.chosen[k] == i {
                    out[k] = value;
                }
            }
        }
        VerticalState {
            altitude_m: out[0],
            climb_m_s: out[1],
            accel_m_s2: out[2],
        }
    }

    fn diagnostics(&self) -> PredictorDiagnostics {
        PredictorDiagnostics {
            fallback: self.chosen.iter().any(|&i| i != 0),
            ..self.adaptive.diagnostics()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::{Predictor, build};
    use super::*;

    /// The forecast loop folds a_{k−1} into the slopes; against the grid step written out
    /// (d = θ·[slopes, a, commands, 1], then a += Δ d), for the compiled orders and the padded
    /// general path, over a window ending mid-step.
    #[test]
    fn folded_forecast_equals_the_plain_grid_recurrence() {
        let mut commands = super::super::stream::CommandHistory::new();
        for k in 0..2000 {
            let t = k as f64 * 0.001;
            commands.push(
                t,
                2.0 * (3.0 * t).sin() + if k % 300 < 150 { 1.0 } else { -1.0 },
            );
        }
        let (dt, start_s, now_s) = (0.01, 1.2003, 1.6471);
        for (na, nb) in [(4, 4), (2, 3), (8, 8)] {
            let theta: Vec<f64> = (0..na + nb + 2)
                .map(|i| 0.9 * (-(i as f64)).exp() * if i % 2 == 0 { 1.0 } else { -0.5 })
                .collect();
            let mut z = [0.0; 3 + 2 * MAX_ORDER];
            z[..3].copy_from_slice(&[8000.0, 3.0, 0.7]);
            for j in 0..na {
                z[3 + j] = 0.3 - 0.1 * j as f64;
            }
            for j in 0..nb {
                z[3 + na + j] = 1.0 + 0.2 * j as f64;
            }
            let walker = commands.walker(start_s);
            let got = if (na, nb) == (4, 4) {
                forecast::<4, 4>(&theta, na, nb, &z, walker, dt, start_s, now_s)
            } else {
                forecast::<MAX_ORDER, MAX_ORDER>(&theta, na, nb, &z, walker, dt, start_s, now_s)
            }
            .expect("a stable model does not diverge");
            // The plain recurrence.
            let (mut h, mut v, mut a) = (z[0], z[1], z[2]);
            let mut slopes: Vec<f64> = z[3..3 + na].to_vec();
            let mut means: Vec<f64> = z[3 + na..3 + na + nb].to_vec();
            let mut t = start_s;
            while t < now_s {
                means.insert(0, commands.mean(t, t + dt));
                means.truncate(nb);
                let d = (0..na).map(|i| theta[i] * slopes[i]).sum::<f64>()
                    + theta[na] * a
                    + (0..nb).map(|j| theta[na + 1 + j] * means[j]).sum::<f64>()
                    + theta[na + 1 + nb];
                let step = dt.min(now_s - t);
                h += v * step + a * step * step / 2.0 + d * step.powi(3) / 6.0;
                v += a * step + d * step * step / 2.0;
                a += d * step;
                slopes.insert(0, d);
                slopes.truncate(na);
                t += dt;
            }
            for (g, e) in got.iter().zip([h, v, a]) {
                assert!(
                    (g - e).abs() <= 1e-10 * e.abs().max(1.0),
                    "orders {na},{nb}: {g} vs {e}"
                );
            }
        }
    }

    /// The identification depends on the data, not on its last bit: the paper flight fed with
    /// a_y and with a_y × (1 + 1e-12) gives the same predictions to 1e-6 m/s². (The former
    /// covariance-form RLS failed this: its forecasts parted by up to 0.1 m/s² after ~11 s.)
    #[test]
    fn predictions_do_not_depend_on_rounding_of_the_input() {
        use crate::link::LinkProfile;
        use crate::offline::run::{ExperimentSpec, run_experiment};
        use crate::sim::{Airframe, Scenario};
        let spec = ExperimentSpec {
            airframe: Airframe::load("ucav-a").unwrap(),
            scenario: Scenario::load("paper").unwrap(),
            link: LinkProfile::load("paper").unwrap(),
            estimator: EstimatorConfig::default(),
            predictors: vec![],
            seed: 0,
            window_start_s: 3.0,
            record_every: 1,
            duration_s: Some(25.0),
        };
        let flight = run_experiment(&spec, &mut |_| {}).unwrap();
        let tr = &flight.trace;
        let keep_s = spec.link.max_round_trip_s();
        let scales = [1.0, 1.0 + 1e-12];
        let mut twins: Vec<Box<dyn Predictor>> = scales
            .iter()
            .map(|_| build(PredictorKind::Learned, &spec.estimator, tr.truth[0], keep_s).unwrap())
            .collect();
        let (mut newest, mut largest_gap, mut trusted) = (f64::NEG_INFINITY, 0.0_f64, false);
        for k in 0..tr.t_s.len() {
            let t = tr.t_s[k];
            newest = newest.max(t - tr.delay_s[k]);
            let mut predicted = [0.0; 2];
            for (i, (p, scale)) in twins.iter_mut().zip(scales).enumerate() {
                let mut sample = tr.delayed[k];
                sample.accel_m_s2 *= scale;
                p.on_command(t, tr.command_m_s2[k]);
                p.on_sample(newest, sample);
                predicted[i] = p.predict(t).accel_m_s2;
            }
            largest_gap = largest_gap.max((predicted[0] - predicted[1]).abs());
            trusted |= !twins[0].diagnostics().fallback;
        }
        assert!(trusted, "the learned model was in use");
        assert!(
            largest_gap < 1e-6,
            "predictions parted by {largest_gap} m/s²"
        );
    }

    /// Second-order plant a'' = ω² (u − a) − 2ζω a', exact enough at 0.1 ms sub-steps.
    struct SecondOrder {
        x: VerticalState,
        rate: f64,
    }

    impl SecondOrder {
        fn step(&mut self, dt: f64, u: f64) {
            let (w, zeta) = (4.0, 0.6);
            for _ in 0..10 {
                let h = dt / 10.0;
                let acc = w * w * (u - self.x.accel_m_s2) - 2.0 * zeta * w * self.rate;
                self.x.altitude_m += h * self.x.climb_m_s + h * h / 2.0 * self.x.accel_m_s2;
                self.x.climb_m_s += h * self.x.accel_m_s2 + h * h / 2.0 * self.rate;
                self.x.accel_m_s2 += h * self.rate;
                self.rate += h * acc;
            }
        }
    }

    /// Runs `kinds` on the plant with a constant delay and samples every `sample_every` steps;
    /// returns each predictor's a_y RMS over the second half, and the last diagnostics.
    fn run(kinds: &[PredictorKind], delay_s: f64, sample_every: usize) -> Vec<(f64, bool)> {
        let cfg = EstimatorConfig::default();
        let mut predictors: Vec<Box<dyn Predictor>> = kinds
            .iter()
            .map(|&k| build(k, &cfg, VerticalState::default(), 0.6).unwrap())
            .collect();
        let mut plant = SecondOrder {
            x: VerticalState::default(),
            rate: 0.0,
        };
        let dt = 0.001;
        let steps = 60_000;
        let lag = (delay_s / dt).round() as usize;
        let mut history = Vec::with_capacity(steps);
        let mut sq = vec![0.0; kinds.len()];
        for k in 0..steps {
            let t = k as f64 * dt;
            let u = 2.0 * (0.9 * t).sin() + 1.5 * (0.23 * t).sin();
            history.push(plant.x);
            let s_k = k.saturating_sub(lag) / sample_every * sample_every;
            for p in predictors.iter_mut() {
                p.on_command(t, u);
                p.on_sample(s_k as f64 * dt, history[s_k]);
            }
            for (p, e) in predictors.iter_mut().zip(sq.iter_mut()) {
                let x = p.predict(t);
                if k > steps / 2 {
                    *e += (x.accel_m_s2 - plant.x.accel_m_s2).powi(2);
                }
            }
            plant.step(dt, u);
        }
        predictors
            .iter()
            .zip(sq)
            .map(|(p, e)| ((e / (steps / 2) as f64).sqrt(), p.diagnostics().fallback))
            .collect()
    }

    #[test]
    fn learned_model_identifies_a_linear_second_order_plant() {
        let r = run(
            &[PredictorKind::Learned, PredictorKind::AdaptiveSmith],
            0.3,
            1,
        );
        let (learned, fallback) = r[0];
        let (adaptive, _) = r[1];
        assert!(
            !fallback,
            "the learned model should be trusted on its own model class"
        );
        assert!(learned < 1e-3, "learned a_y RMS {learned}");
        assert!(
            learned < 0.1 * adaptive,
            "learned {learned} vs adaptive-smith {adaptive}"
        );
    }

    #[test]
    fn twenty_hertz_telemetry_is_learned_on_a_coarser_grid() {
        let r = run(
            &[PredictorKind::Learned, PredictorKind::AdaptiveSmith],
            0.3,
            50,
        );
        let (learned, _) = r[0];
        let (adaptive, _) = r[1];
        assert!(
            learned < 0.5 * adaptive,
            "learned {learned} vs adaptive-smith {adaptive}"
        );
    }

    /// A sample a day ahead (a leaping vehicle clock) costs one step, not a walk across the
    /// day: the grid resumes at the new sample and dense samples after it still teach.
    #[test]
    fn a_clock_leap_skips_the_gap_instead_of_walking_it() {
        let cfg = EstimatorConfig::default();
        let mut model = GridModel::new(&cfg);
        let mut received = Received::new(2.6);
        let sample = |a: f64| VerticalState {
            accel_m_s2: a,
            ..VerticalState::default()
        };
        for k in 0..200 {
            let t = k as f64 * 0.001;
            received.commands.push(t, 1.0);
            received.push_sample(t, sample((3.0 * t).sin()));
            model.observe(&received);
        }
        let day_s = 86_400.0;
        let visited = model.grid_points_visited;
        received.push_sample(day_s, sample(0.0));
        model.observe(&received);
        assert!(
            model.grid_points_visited - visited < 10,
            "{} grid points walked for one sample",
            model.grid_points_visited - visited
        );
        let resumed_k = model.next_k.unwrap();
        assert!(
            (resumed_k as f64) * model.step_s >= day_s - 1.0,
            "the grid jumped to the new sample: next point at {} s",
            resumed_k as f64 * model.step_s
        );
        let before = model.updates;
        for k in 1..200 {
            let t = day_s + k as f64 * 0.001;
            received.push_sample(t, sample((3.0 * t).sin()));
            model.observe(&received);
        }
        assert!(
            model.updates > before,
            "dense samples after the leap still teach"
        );
    }

    #[test]
    fn sparse_telemetry_falls_back_and_does_not_harm() {
        // 4 Hz samples: too sparse to identify on a 10 ms grid.
        let r = run(&[PredictorKind::Learned, PredictorKind::None], 0.3, 250);
        let (learned, fallback) = r[0];
        let (none, _) = r[1];
        assert!(fallback, "no model can be learned from 4 Hz samples");
        assert!(learned < none, "learned {learned} vs none {none}");
    }
}
