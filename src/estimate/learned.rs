//! `learned`, the default causal predictor: a discrete-time linear model of aircraft plus CAS
//! (input u from the setpoint: a_yc itself, or the error of a climb or altitude setpoint;
//! output a_y), identified online by ridge least squares on the time-aligned delayed stream and
//! iterated over the delay window with the buffered setpoints; a hindcast (predicting each
//! newly arrived sample from older data) compares it with the baselines and falls back per
//! state.

use std::collections::VecDeque;

use super::baseline::{
    AdaptiveFirstOrder, ConstantAcceleration, FixedFirstOrder, Hold, Model, Received,
};
use super::config::{EstimatorConfig, LearnedConfig};
use super::least_squares::{MAX_PARAMETERS, RidgeLeastSquares};
use super::stream::{
    AnswerGrid, CommandHistory, CommandWalker, SampleHistory, from_array, is_finite_state, to_array,
};
use super::{Predictor, PredictorDiagnostics, PredictorKind, Setpoint, VerticalState};

/// The model's input u, from the setpoint in force: the setpoint less the state it sets, so
/// that the loops a vehicle closes around it are linear in u. u = a_yc for an acceleration
/// command (and the value of a stick, pitch or thrust: a gain the model learns); u = V_sp − V_y
/// for a climb setpoint; u = H_sp − H for an altitude one (a position loop's K (H_sp − H)).
/// Every lag of u takes the state at the newest step's start: lags of a state would repeat
/// the slopes (V_y's differences are a_y), and fitted against them would turn each setpoint
/// step into a spike. With none sent u = 0 and the model predicts from the vehicle's own
/// motion (docs/design.md, "Estimation").
#[derive(Clone)]
pub(crate) struct SetpointInput {
    /// The setpoint's value from each setpoint's time on (0 before the first).
    value: CommandHistory,
    /// 1 while an altitude (a climb) setpoint is in force, else 0; empty until one is sent,
    /// so acceleration commands take the path they always took.
    altitude_weight: CommandHistory,
    climb_weight: CommandHistory,
    form: Option<std::mem::Discriminant<Setpoint>>,
}

impl SetpointInput {
    fn new() -> Self {
        Self {
            value: CommandHistory::new(),
            altitude_weight: CommandHistory::new(),
            climb_weight: CommandHistory::new(),
            form: None,
        }
    }

    /// Stores a setpoint; true if its form differs from the one before (what was learnt of the
    /// response to one form is no model of the response to another).
    fn push(&mut self, t_s: f64, setpoint: Setpoint) -> bool {
        if !(t_s.is_finite() && setpoint.value().is_finite()) {
            return false;
        }
        self.value.push(t_s, setpoint.value());
        let (w_h, w_v) = match setpoint {
            Setpoint::Altitude(_) => (1.0, 0.0),
            Setpoint::Climb(_) => (0.0, 1.0),
            _ => (0.0, 0.0),
        };
        for (history, w) in [
            (&mut self.altitude_weight, w_h),
            (&mut self.climb_weight, w_v),
        ] {
            if w != 0.0 || !history.pieces().is_empty() {
                history.push(t_s, w);
            }
        }
        let form = Some(std::mem::discriminant(&setpoint));
        let changed = self.form.is_some() && self.form != form;
        self.form = form;
        changed
    }

    fn forget_before(&mut self, t_s: f64) {
        self.value.forget_before(t_s);
        self.altitude_weight.forget_before(t_s);
        self.climb_weight.forget_before(t_s);
    }

    /// Whether u depends on the state anywhere in the kept history.
    fn weighted(&self) -> bool {
        [&self.altitude_weight, &self.climb_weight]
            .iter()
            .any(|h| h.pieces().iter().any(|&(_, w)| w != 0.0))
    }

    /// Mean u over [t0, t1] with the reference state `x` (`weighted`: [`Self::weighted`]).
    fn mean(&self, t0_s: f64, t1_s: f64, x: &VerticalState, weighted: bool) -> f64 {
        let u = self.value.mean(t0_s, t1_s);
        if !weighted {
            return u;
        }
        let (w_h, w_v) = self.weight_means(t0_s, t1_s);
        u - w_h * x.altitude_m - w_v * x.climb_m_s
    }

    /// The mean weights of H and V_y over [t0, t1].
    fn weight_means(&self, t0_s: f64, t1_s: f64) -> (f64, f64) {
        (
            self.altitude_weight.mean(t0_s, t1_s),
            self.climb_weight.mean(t0_s, t1_s),
        )
    }
}

/// u over the forecast's steps: the setpoint's walker, and when u is an error the weights'
/// walkers with the weight means of the steps before the start (newest first).
pub(crate) struct StepInput<'a> {
    value: CommandWalker<'a>,
    weights: Option<StepWeights<'a>>,
}

pub(crate) struct StepWeights<'a> {
    altitude: CommandWalker<'a>,
    climb: CommandWalker<'a>,
    lags: [[f64; MAX_ORDER]; 2],
}

impl<'a> StepInput<'a> {
    #[cfg(test)]
    fn plain(value: CommandWalker<'a>) -> Self {
        Self {
            value,
            weights: None,
        }
    }
}

/// a_y on a grid of step Δ: the slope d_k = (a_k − a_{k−1})/Δ follows
/// d_k = Σ α_i d_{k−i} + γ a_{k−1} + Σ β_j ū_{k−j} + c (+ δ V_y{k−1} under an altitude
/// setpoint), ū_j the mean input over grid step j ([`SetpointInput`], with the state at the
/// step's start).
/// Δ is the configured grid step, coarsened when telemetry is sparser (Δ ≥ interval / gap
/// limit); a change of rate restarts the identification.
#[derive(Clone)]
pub(crate) struct GridModel {
    cfg: LearnedConfig,
    fit: RidgeLeastSquares,
    step_s: f64,
    /// Next grid index to learn from, and the number of updates since the last restart.
    next_k: Option<i64>,
    pub(crate) updates: usize,
    /// Grid points examined so far (identification work, bounded per sample).
    pub(crate) grid_points_visited: u64,
    /// The identification's memory now: `forgetting_time_s`, or `noisy_forgetting_time_s`
    /// while the telemetry filter smooths noisy samples (set by the predictor).
    pub(crate) memory_s: f64,
    /// Recent intervals between samples (their median sets the grid).
    intervals: Vec<f64>,
    /// Whether the telemetry rate was checked once.
    rate_checked: bool,
    last_sample_s: Option<f64>,
    pub(crate) input: SetpointInput,
    /// Under an altitude setpoint the slope also has a term in V_y: the inner climb loop of
    /// a position loop, which noisy altitude differences would carry badly.
    climb_term: bool,
}

/// Beyond this the model's own forecast is not believed (a diverging identified model).
const MAX_FORECAST_ACCEL_M_S2: f64 = 200.0;
/// Largest orders (config validation) and regressor length.
const MAX_ORDER: usize = 8;
const MAX_REGRESSOR: usize = 2 * MAX_ORDER + 2;
const _: () = assert!(MAX_REGRESSOR <= MAX_PARAMETERS);
/// The regressor must leave room for V_y to take the climb term.
const MAX_PLAIN_REGRESSOR_WITH_CLIMB: usize = MAX_REGRESSOR - 1;
/// The identification's shortest memory while u is the error of a climb or altitude setpoint,
/// s: a few of the setpoint steps pilots and autopilots send seconds apart.
const ERROR_INPUT_MEMORY_S: f64 = 8.0;
/// Coarsest grid the model is identified on; sparser telemetry is left to the baselines.
const MAX_GRID_STEP_S: f64 = 0.05;
/// Sample intervals per check of the telemetry rate (the median resists the bursts and
/// stalls a varying delay puts into the stream).
const INTERVALS_PER_REGRID: usize = 31;
/// Intervals before the first check (at 10 Hz the 31 took 3 s, all learnt on the wrong grid).
const FIRST_REGRID_INTERVALS: usize = 7;

impl GridModel {
    pub(crate) fn new(cfg: &EstimatorConfig) -> Self {
        let c = &cfg.learned;
        Self {
            cfg: c.clone(),
            fit: Self::fresh_fit(c, false),
            step_s: c.grid_step_s,
            next_k: None,
            updates: 0,
            grid_points_visited: 0,
            memory_s: c.forgetting_time_s,
            intervals: Vec::with_capacity(INTERVALS_PER_REGRID),
            rate_checked: false,
            last_sample_s: None,
            input: SetpointInput::new(),
            climb_term: false,
        }
    }

    /// A setpoint in force from `t_s`; a new form restarts the identification there: from
    /// `seed`, a model of the same grid told no setpoints, where the regressors match (what it
    /// learnt of the vehicle's own motion holds; only the response to the input is new), else
    /// from scratch.
    pub(crate) fn on_setpoint(&mut self, t_s: f64, setpoint: Setpoint, seed: Option<&GridModel>) {
        let c = &self.cfg;
        let climb_term = matches!(setpoint, Setpoint::Altitude(_))
            && c.accel_order + c.command_order + 2 <= MAX_PLAIN_REGRESSOR_WITH_CLIMB;
        if self.input.push(t_s, setpoint) || climb_term != self.climb_term {
            self.climb_term = climb_term;
            match seed.filter(|m| !climb_term && !m.climb_term && m.step_s == self.step_s) {
                Some(m) => {
                    self.fit = m.fit.clone();
                    self.updates = m.updates;
                    self.next_k = m.next_k;
                }
                None => {
                    self.fit = Self::fresh_fit(&self.cfg, climb_term);
                    self.updates = 0;
                    self.next_k = Some((t_s / self.step_s).ceil() as i64);
                }
            }
        }
    }

    fn fresh_fit(c: &LearnedConfig, climb_term: bool) -> RidgeLeastSquares {
        let n = c.accel_order + 1 + c.command_order + 1 + usize::from(climb_term);
        RidgeLeastSquares::new(n, 1.0 / c.p0, c.ridge)
    }

    /// [slopes…, a_{k−1}, commands…, 1, (V_y{k−1})] in a fixed buffer; returns it and its
    /// length.
    fn regressor(
        &self,
        slopes: &[f64],
        accel_prev: f64,
        commands: &[f64],
        climb_prev: Option<f64>,
    ) -> ([f64; MAX_REGRESSOR], usize) {
        let mut phi = [0.0; MAX_REGRESSOR];
        let (na, nb) = (slopes.len(), commands.len());
        phi[..na].copy_from_slice(slopes);
        phi[na] = accel_prev;
        phi[na + 1..na + 1 + nb].copy_from_slice(commands);
        phi[na + 1 + nb] = 1.0;
        match climb_prev {
            Some(v) => {
                phi[na + nb + 2] = v;
                (phi, na + nb + 3)
            }
            None => (phi, na + nb + 2),
        }
    }

    /// The warm-up is a time, `warmup_updates` steps of the configured grid: on the coarser
    /// grid of sparser telemetry each update spans more of the flight (at 10 Hz, 200 updates
    /// of 40 ms were 8 s of a 20 s flight left to the baselines).
    pub(crate) fn trained(&self) -> bool {
        let warmup_s = self.cfg.warmup_updates as f64 * self.cfg.grid_step_s;
        self.updates as f64 * self.step_s >= warmup_s - 1e-9 && self.step_s <= MAX_GRID_STEP_S
    }

    /// Tracks the telemetry interval; refits the grid (and restarts learning) when it changes.
    fn follow_sample_rate(&mut self, newest_s: f64) {
        if let Some(last) = self.last_sample_s {
            self.intervals.push(newest_s - last);
        }
        self.last_sample_s = Some(newest_s);
        // The first check comes early: until it, learning is on a grid that may be restarted.
        let needed = if self.rate_checked {
            INTERVALS_PER_REGRID
        } else {
            FIRST_REGRID_INTERVALS
        };
        if self.intervals.len() < needed {
            return;
        }
        self.rate_checked = true;
        self.intervals.sort_by(f64::total_cmp);
        let median = self.intervals[needed / 2];
        self.intervals.clear();
        let base = self.cfg.grid_step_s;
        let needed = median / self.cfg.max_sample_gap_steps;
        let wanted = base * (needed / base).ceil().max(1.0);
        if !(0.67..=1.5).contains(&(wanted / self.step_s)) {
            self.step_s = wanted;
            self.fit = Self::fresh_fit(&self.cfg, self.climb_term);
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
        let weighted = self.input.weighted();
        // A climb or altitude setpoint excites the model in steps seconds apart and hardly
        // between them (the error u decays as the vehicle converges): a short memory forgets
        // the response to one step before the next, whose first few samples then set the
        // input gains alone and the forecast bursts (with exact telemetry and the 1.5 s
        // memory, a climb-rate setpoint made the shown climb 1.6x worse than withholding it).
        let memory_s = if weighted {
            self.memory_s.max(ERROR_INPUT_MEMORY_S)
        } else {
            self.memory_s
        };
        let lambda = (-dt / memory_s).exp();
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
                let reference = if weighted {
                    r.samples.at(t_k - dt).unwrap_or_default()
                } else {
                    VerticalState::default()
                };
                for (j, u) in commands.iter_mut().enumerate().take(nb) {
                    let t0 = t_k - (j + 1) as f64 * dt;
                    *u = self.input.mean(t0, t0 + dt, &reference, weighted);
                }
                let climb_prev = self
                    .climb_term
                    .then(|| r.samples.at(t_k - dt).map_or(0.0, |x| x.climb_m_s));
                let (phi, n) = self.regressor(&slopes[..na], accel[1], &commands[..nb], climb_prev);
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
        let (z, input) = self.start_state(r, start_s, &x);
        let (na, nb) = (self.cfg.accel_order, self.cfg.command_order);
        // (compiled for the built-in orders; any other is padded to the largest)
        let forecast = if (na, nb) == DEFAULT_ORDERS {
            forecast::<{ DEFAULT_ORDERS.0 }, { DEFAULT_ORDERS.1 }>
        } else {
            forecast::<MAX_ORDER, MAX_ORDER>
        };
        let climb_gain = if self.climb_term {
            self.fit.theta[na + nb + 2]
        } else {
            0.0
        };
        let forecast = forecast(
            &self.fit.theta,
            climb_gain,
            na,
            nb,
            &z,
            input,
            dt,
            start_s,
            now_s,
        );
        match forecast {
            Some(x) => from_array(&x),
            None => ConstantAcceleration::consistent(dt).propagate(r, start_s, x, now_s),
        }
    }
}

/// The (a_y, command) orders of the built-in configuration (its forecast loop is compiled for
/// them).
const DEFAULT_ORDERS: (usize, usize) = (5, 4);

/// The grid steps of [`GridModel::propagate`] from the start state `z` (orders `na` ≤ NA,
/// `nb` ≤ NB: the coefficients beyond them are 0): d_k = Σ α_i d_{k−1−i} + γ a_{k−1} +
/// Σ β_j ū_{k−j} + c, ū_k the step's input from the forecast's own state, a_y linear over each
/// step (exact kinematics; the last step may be shorter). None if the forecast diverges.
///
/// The forecast is a chain of dependent steps: its length, not its arithmetic, sets the time.
/// So a_{k−1} = a_{k−1−NA} + Δ (d_{k−1} + … + d_{k−NA}) is folded in: d_k = Σ (α_i + γΔ)
/// d_{k−1−i} + γ a_{k−1−NA} + inputs, and only one multiply-add depends on the step before.
#[allow(clippy::too_many_arguments)]
#[inline]
fn forecast<const NA: usize, const NB: usize>(
    theta: &[f64],
    climb_gain: f64,
    na: usize,
    nb: usize,
    z: &GridState,
    mut input: StepInput<'_>,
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
    // Weight means of H and V_y, newest first (an error input's state part).
    let (mut w_h, mut w_v) = ([0.0; NB], [0.0; NB]);
    if let Some(w) = &input.weights {
        w_h[..nb].copy_from_slice(&w.lags[0][..nb]);
        w_v[..nb].copy_from_slice(&w.lags[1][..nb]);
    }
    let mut t = start_s;
    while t < now_s {
        // (shifted by value: the arrays stay in registers)
        let u = input.value.integral_until(t + dt) * inv_dt;
        means = std::array::from_fn(|j| if j == 0 { u } else { means[j - 1] });
        // Everything but the newest slope's term is known a step ahead (the late terms last).
        let mut early = constant + gamma * earlier_accel[NA - 1];
        for j in 0..NB {
            early += beta[j] * means[j];
        }
        if let Some(w) = input.weights.as_mut() {
            let (uh, uv) = (
                w.altitude.integral_until(t + dt) * inv_dt,
                w.climb.integral_until(t + dt) * inv_dt,
            );
            w_h = std::array::from_fn(|j| if j == 0 { uh } else { w_h[j - 1] });
            w_v = std::array::from_fn(|j| if j == 0 { uv } else { w_v[j - 1] });
            for j in 0..NB {
                early -= beta[j] * (w_h[j] * h + w_v[j] * v);
            }
            early += climb_gain * v;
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
    /// the input means of the grid steps before it; and the input's reader from `start_s` on.
    fn start_state(
        &self,
        r: &Received,
        start_s: f64,
        x: &VerticalState,
    ) -> (GridState, StepInput<'_>) {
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
        if self.input.weighted() {
            let mut lags = [[0.0; MAX_ORDER]; 2];
            for j in 0..nb {
                let t0 = start_s - (j + 1) as f64 * dt;
                z[3 + na + j] = self.input.value.mean(t0, t0 + dt);
                (lags[0][j], lags[1][j]) = self.input.weight_means(t0, t0 + dt);
            }
            let input = StepInput {
                value: self.input.value.walker(start_s),
                weights: Some(StepWeights {
                    altitude: self.input.altitude_weight.walker(start_s),
                    climb: self.input.climb_weight.walker(start_s),
                    lags,
                }),
            };
            return (z, input);
        }
        // Oldest first (means over [s − (j+1)Δ, s − jΔ]); the walker ends at `start_s`.
        let mut value = self.input.value.walker(start_s - nb as f64 * dt);
        for j in (0..nb).rev() {
            z[3 + na + j] = value.mean_until(start_s - j as f64 * dt);
        }
        (
            z,
            StepInput {
                value,
                weights: None,
            },
        )
    }
}

/// Kinematic state of the telemetry filter: H, V_y, a_y, jerk, and the IMU's a_y bias.
const FILTER_STATES: usize = 5;
const JERK: usize = 3;
const BIAS: usize = 4;
/// Prior standard deviations of the filter's unmeasured states at its (re)start.
const PRIOR_JERK_M_S3: f64 = 10.0;
const PRIOR_BIAS_M_S2: f64 = 0.05;
/// A sample gap longer than this restarts the filter (its kinematics would be extrapolated
/// across an outage).
const FILTER_MAX_GAP_S: f64 = 1.0;
/// Floor under each channel's noise variance (keeps the gains finite on exact telemetry).
const NOISE_VARIANCE_FLOOR: f64 = 1e-18;
/// Telemetry whose measured noise is below all of these (H m, V_y m/s, a_y m/s²: well under
/// a MAVLink field's quantum) is exact: it passes unfiltered, as the model was built for.
const EXACT_NOISE_STD: [f64; 3] = [1e-4, 1e-5, 1e-4];
/// Telemetry whose measured noise is below all of these (H m, V_y m/s, a_y m/s²) is clean,
/// once [`CLEAN_MIN_NOISE_ESTIMATES`] noise estimates were made: quantised exact telemetry
/// (JSBSim exact, ArduPilot style: 0.3 mm, 2.6 mm/s, 7 mm/s²) is, the σ of the issue "One
/// engine" (0.27 m, 0.08 m/s, 0.39 m/s²) and the built-in vehicle's realistic sensors
/// (0.29 m, 0.10 m/s, 0.28 m/s²) are not.
const CLEAN_NOISE_STD: [f64; 3] = [0.01, 0.01, 0.03];
/// Noise estimates before telemetry can be called clean (none are made on sparse telemetry).
const CLEAN_MIN_NOISE_ESTIMATES: usize = 20;
/// Noise is measured only on telemetry at least this dense: on sparser samples the third
/// difference holds the motion too (it grows with the interval cubed), which a filter would
/// then smooth away as noise. 10 Hz (ArduPilot's usual stream rate) is dense enough: a 5 m/s⁴
/// third derivative of V_y leaves 1e-6 (m/s)² in a 0.1 s third difference, against the 1e-2
/// of a 0.1 m/s noise; the 2.7 Hz of a real log is not.
const NOISE_MAX_INTERVAL_S: f64 = 0.12;
/// Four samples whose shortest interval is below this fraction of the longest are not used
/// for the noise (the combination's weights would hang on one near-duplicate stamp).
const NOISE_MIN_INTERVAL_RATIO: f64 = 0.25;

/// The third divided difference's weights c_i = 1 / Π_{j≠i} (t_i − t_j) for four stamps: Σ
/// c_i y_i is 0 on any quadratic, so on a smooth signal sampled densely it holds the noise
/// alone, of variance σ² Σ c_i² (equal steps: c ∝ (−1, 3, −3, 1), Σ c² ∝ 20). Stamps need
/// not be evenly spaced: a vehicle stamps its 50 Hz stream on its own loop's ticks (16.7 and
/// 25 ms apart on a 120 Hz one), which an equal-step rule would never measure.
fn third_difference_weights(t: [f64; 4]) -> [f64; 4] {
    std::array::from_fn(|i| {
        let product: f64 = (0..4).filter(|&j| j != i).map(|j| t[i] - t[j]).product();
        1.0 / product
    })
}

/// The telemetry filter in front of the learned model: Kalman filters on the kinematic chain
/// H' = V_y, V_y' = a_y, a_y' = j (j driven by white snap), fusing the altitude, climb and IMU
/// a_y samples, with the IMU bias as a slow state (observable through the climb samples).
///
/// Why: real telemetry is noisy (barometer, climb, IMU white noise and vibration); learning the
/// model from the raw samples and starting its forecast at the raw newest sample puts all that
/// noise, differentiated and extrapolated, into the prediction. Each channel's noise variance
/// is not configured but measured from the samples themselves (third divided differences of
/// densely spaced samples), so exact telemetry passes through unchanged and noisier telemetry
/// is smoothed as much as its noise calls for.
///
/// How fast a_y bends is not configured either: a fighter's control augmentation moves it
/// within a tenth of a second, an airliner's autopilot over seconds, and a snap PSD right for
/// one smooths the other too little (the IMU noise passes into the forecast) or too much (a_y
/// lags). A bank of [`SNAP_PSD_DECADES`] filters, one a decade from `filter_snap_psd` down, is
/// kept; the one shown is the one whose state, extrapolated over the delay the predictions bridge,
/// lands nearest the samples that arrive: the start a forecast over that delay needs. (The
/// likelihood of the innovations, the textbook choice, judges one sample interval ahead, not
/// the delay's span: on the JSBSim flights its pick forecast V_y about 10 % worse.)
pub(crate) struct TelemetryFilter {
    bank: [ChainFilter; SNAP_PSD_DECADES],
    /// Per filter: the exponentially weighted sum of its hindcast errors (see
    /// [`Self::score_hindcasts`]), and the sum of the weights (their ratio: the mean).
    score: [f64; SNAP_PSD_DECADES],
    score_weight: f64,
    /// Every filter's output (H, V_y, a_y, jerk) at the recent samples, oldest first.
    past: VecDeque<(f64, [[f64; 4]; SNAP_PSD_DECADES])>,
    chosen: usize,
    noise_time_constant_s: f64,
    t_s: Option<f64>,
    /// The last four raw samples (oldest first) and the noise variance estimate per channel.
    recent: [(f64, [f64; 3]); 4],
    recent_len: usize,
    noise_variance: [f64; 3],
    noise_estimates: usize,
    /// Whether the last sample was filtered (false: exact telemetry, passed as is).
    filtering: bool,
}

/// Filters in the bank: snap PSDs `filter_snap_psd` × 10^−k, k = 0 … (from the built-in UCAV's
/// fast CAS down to a light aircraft's gentle autopilot, 0.1 m²/s⁷ under the default 1e4).
const SNAP_PSD_DECADES: usize = 6;
/// A filter replaces the one shown once its mean hindcast error is this much lower (switching
/// on the scores' scatter would jerk the filtered a_y the model learns from).
const SWITCH_MARGIN: f64 = 0.8;

/// One Kalman filter of the bank, with its snap PSD.
#[derive(Clone)]
struct ChainFilter {
    snap_psd: f64,
    bias_walk_psd: f64,
    x: [f64; FILTER_STATES],
    p: [[f64; FILTER_STATES]; FILTER_STATES],
}

impl ChainFilter {
    fn restart(&mut self, y: [f64; 3], noise_variance: &[f64; 3]) {
        self.x = [y[0], y[1], y[2], 0.0, 0.0];
        self.p = [[0.0; FILTER_STATES]; FILTER_STATES];
        for c in 0..3 {
            self.p[c][c] = noise_variance[c].max(NOISE_VARIANCE_FLOOR);
        }
        self.p[JERK][JERK] = PRIOR_JERK_M_S3 * PRIOR_JERK_M_S3;
        self.p[BIAS][BIAS] = PRIOR_BIAS_M_S2 * PRIOR_BIAS_M_S2;
    }

    /// x ← F x, P ← F P Fᵀ + Q over `dt` (constant jerk; Q of white snap of PSD q: Q_ij =
    /// q dt^(7−i−j) / ((3−i)! (3−j)! (7−i−j)) on the chain, and the bias's random walk).
    fn predict(&mut self, dt: f64) {
        let powers = [1.0, dt, dt * dt / 2.0, dt * dt * dt / 6.0];
        let mut f = [[0.0; FILTER_STATES]; FILTER_STATES];
        for (i, row) in f.iter_mut().enumerate().take(4) {
            row[i..4].copy_from_slice(&powers[..4 - i]);
        }
        f[BIAS][BIAS] = 1.0;
        let x = self.x;
        self.x = std::array::from_fn(|i| (0..FILTER_STATES).map(|j| f[i][j] * x[j]).sum());
        let mut fp = [[0.0; FILTER_STATES]; FILTER_STATES];
        for i in 0..FILTER_STATES {
            for j in 0..FILTER_STATES {
                fp[i][j] = (i..FILTER_STATES).map(|k| f[i][k] * self.p[k][j]).sum();
            }
        }
        const FACTORIAL: [f64; 4] = [1.0, 1.0, 2.0, 6.0];
        for i in 0..FILTER_STATES {
            for j in 0..FILTER_STATES {
                let mut v: f64 = (j..FILTER_STATES).map(|k| fp[i][k] * f[j][k]).sum();
                if i < 4 && j < 4 {
                    let order = (7 - i - j) as i32;
                    v += self.snap_psd * dt.powi(order)
                        / (FACTORIAL[3 - i] * FACTORIAL[3 - j] * order as f64);
                }
                self.p[i][j] = v;
            }
        }
        self.p[BIAS][BIAS] += self.bias_walk_psd * dt;
    }

    /// One scalar measurement y = hᵀx + noise of variance `r`.
    fn update(&mut self, h: &[f64; FILTER_STATES], y: f64, r: f64) {
        let ph: [f64; FILTER_STATES] =
            std::array::from_fn(|i| (0..FILTER_STATES).map(|j| self.p[i][j] * h[j]).sum());
        let s = (0..FILTER_STATES).map(|i| h[i] * ph[i]).sum::<f64>() + r;
        if !(s.is_finite() && s > 0.0) {
            return;
        }
        let innovation = y - (0..FILTER_STATES).map(|i| h[i] * self.x[i]).sum::<f64>();
        for i in 0..FILTER_STATES {
            self.x[i] += ph[i] / s * innovation;
        }
        // P − P h hᵀ P / s, kept symmetric.
        for i in 0..FILTER_STATES {
            for j in 0..=i {
                let v = self.p[i][j] - ph[i] * ph[j] / s;
                self.p[i][j] = v;
                self.p[j][i] = v;
            }
        }
    }

    /// Predicts over `dt` and takes the sample `y` (noise variances `r`).
    fn step(&mut self, dt: f64, y: [f64; 3], r: [f64; 3]) {
        self.predict(dt);
        self.update(&[1.0, 0.0, 0.0, 0.0, 0.0], y[0], r[0]);
        self.update(&[0.0, 1.0, 0.0, 0.0, 0.0], y[1], r[1]);
        self.update(&[0.0, 0.0, 1.0, 0.0, 1.0], y[2], r[2]);
    }
}

impl TelemetryFilter {
    pub(crate) fn new(c: &LearnedConfig) -> Self {
        let filter = |k: usize| ChainFilter {
            snap_psd: c.filter_snap_psd * 10f64.powi(-(k as i32)),
            bias_walk_psd: c.filter_bias_walk_psd,
            x: [0.0; FILTER_STATES],
            p: [[0.0; FILTER_STATES]; FILTER_STATES],
        };
        Self {
            bank: std::array::from_fn(filter),
            score: [0.0; SNAP_PSD_DECADES],
            score_weight: 0.0,
            past: VecDeque::new(),
            chosen: 0,
            noise_time_constant_s: c.noise_time_constant_s,
            t_s: None,
            recent: [(0.0, [0.0; 3]); 4],
            recent_len: 0,
            noise_variance: [0.0; 3],
            noise_estimates: 0,
            filtering: false,
        }
    }

    pub(crate) fn filtering(&self) -> bool {
        self.filtering
    }

    /// Whether the noise measured is within [`CLEAN_NOISE_STD`].
    pub(crate) fn clean(&self) -> bool {
        self.noise_estimates >= CLEAN_MIN_NOISE_ESTIMATES && self.noise_below(CLEAN_NOISE_STD)
    }

    /// Whether every channel's measured noise σ is below `std` (H m, V_y m/s, a_y m/s²).
    fn noise_below(&self, std: [f64; 3]) -> bool {
        (0..3).all(|c| self.noise_variance[c] < std[c].powi(2))
    }

    /// The measured noise standard deviations (H m, V_y m/s, a_y m/s²).
    #[cfg(test)]
    pub(crate) fn noise_std(&self) -> [f64; 3] {
        self.noise_variance.map(f64::sqrt)
    }

    /// The snap PSD of the filter shown, m²/s⁷.
    #[cfg(test)]
    pub(crate) fn snap_psd(&self) -> f64 {
        self.bank[self.chosen].snap_psd
    }

    /// Updates the noise estimate with a raw sample (only densely spaced runs count).
    fn measure_noise(&mut self, t_s: f64, y: [f64; 3]) {
        if self.recent_len == 4 {
            self.recent.rotate_left(1);
            self.recent_len = 3;
        }
        self.recent[self.recent_len] = (t_s, y);
        self.recent_len += 1;
        if self.recent_len < 4 {
            return;
        }
        let r = &self.recent;
        let steps = [r[1].0 - r[0].0, r[2].0 - r[1].0, r[3].0 - r[2].0];
        let (shortest, longest) = steps.iter().fold((f64::INFINITY, 0.0_f64), |(lo, hi), &h| {
            (lo.min(h), hi.max(h))
        });
        if !(longest <= NOISE_MAX_INTERVAL_S && shortest >= NOISE_MIN_INTERVAL_RATIO * longest) {
            return;
        }
        let c = third_difference_weights([r[0].0, r[1].0, r[2].0, r[3].0]);
        let gain: f64 = c.iter().map(|w| w * w).sum();
        if !(gain.is_finite() && gain > 0.0) {
            return;
        }
        // Averaged over the first estimates, then exponentially over the configured time.
        self.noise_estimates += 1;
        let weight = (1.0 / self.noise_estimates as f64)
            .max(1.0 - (-steps[2] / self.noise_time_constant_s).exp());
        for ch in 0..3 {
            let d3: f64 = (0..4).map(|i| c[i] * r[i].1[ch]).sum();
            let v = d3 * d3 / gain;
            self.noise_variance[ch] += weight * (v - self.noise_variance[ch]);
        }
    }

    fn restart(&mut self, t_s: f64, y: [f64; 3]) {
        for f in &mut self.bank {
            f.restart(y, &self.noise_variance);
        }
        self.past.clear();
        self.t_s = Some(t_s);
    }

    /// Scores every filter by its output at about `horizon_s` before the raw sample `y` (at
    /// `t_s`), carried to `t_s` at constant jerk, against `y`: the squared V_y error (the
    /// altitude's carries the barometer's drift, the same for all). The sample's own noise
    /// adds the same to every filter. Then shows the best, if clearly better.
    fn score_hindcasts(&mut self, t_s: f64, y: [f64; 3], horizon_s: f64) {
        let Some(&(t0, outputs)) = self.past.iter().rev().find(|(t, _)| *t <= t_s - horizon_s)
        else {
            return;
        };
        let h = t_s - t0;
        if h > horizon_s + FILTER_MAX_GAP_S {
            return;
        }
        let decay = (-h.max(1e-3) / self.noise_time_constant_s).exp();
        self.score_weight = decay * self.score_weight + 1.0;
        for (score, x) in self.score.iter_mut().zip(outputs) {
            let e = (x[1] + x[2] * h + x[3] * h * h / 2.0 - y[1]).powi(2);
            *score = decay * *score + if e.is_finite() { e } else { f64::MAX };
        }
        let best = (0..SNAP_PSD_DECADES)
            .min_by(|&a, &b| self.score[a].total_cmp(&self.score[b]))
            .unwrap_or(0);
        if self.score[best] < SWITCH_MARGIN * self.score[self.chosen] {
            self.chosen = best;
        }
    }

    /// Filters a raw sample taken at `t_s`; returns the filtered state (H, V_y and the
    /// bias-corrected a_y) at `t_s`. Samples must come in time order (the caller drops older
    /// ones).
    /// `horizon_s`: how far ahead of its newest sample the predictor is typically asked.
    pub(crate) fn filter(
        &mut self,
        t_s: f64,
        raw: &VerticalState,
        horizon_s: f64,
    ) -> VerticalState {
        let y = to_array(raw);
        self.measure_noise(t_s, y);
        let exact = self.noise_below(EXACT_NOISE_STD);
        self.filtering = !exact;
        if exact {
            self.restart(t_s, y);
            return *raw;
        }
        match self.t_s {
            Some(last) if t_s > last && t_s - last <= FILTER_MAX_GAP_S => {
                let dt = t_s - last;
                self.t_s = Some(t_s);
                let r = self.noise_variance.map(|v| v.max(NOISE_VARIANCE_FLOOR));
                for f in &mut self.bank {
                    f.step(dt, y, r);
                }
                if !self.bank.iter().all(|f| f.x.iter().all(|v| v.is_finite())) {
                    self.restart(t_s, y);
                }
                self.score_hindcasts(t_s, y, horizon_s);
            }
            _ => self.restart(t_s, y),
        }
        self.past.push_back((
            t_s,
            self.bank
                .each_ref()
                .map(|f| [f.x[0], f.x[1], f.x[2], f.x[3]]),
        ));
        while self
            .past
            .get(1)
            .is_some_and(|&(t, _)| t < t_s - horizon_s - FILTER_MAX_GAP_S)
        {
            self.past.pop_front();
        }
        let x = &self.bank[self.chosen].x;
        VerticalState {
            altitude_m: x[0],
            climb_m_s: x[1],
            accel_m_s2: x[2],
        }
    }
}

/// The candidates the hindcast compares: the learned model first, then the baselines, then the
/// learned model's twin that is told no setpoints, all on the filtered samples; and apart from
/// them the newest raw sample as is.
const CANDIDATES: usize = 6;
/// The baselines' indices among the candidates.
const BASELINES: std::ops::Range<usize> = 1..5;
/// The fixed first-order CAS model (`smith`) among the baselines: under acceleration commands
/// and a noisy IMU its a_y, mostly the command's response over the delay, beat both the
/// identified first-order model and the learned one's by 15–25 % (JSBSim c172x, ArduPilot-style
/// noisy telemetry, acceleration targets), where a model identified on noisy a_y lags. Climb
/// and a_y only: on the built-in vehicle's realistic paper flight its hindcast picked it for
/// the altitude too, and the shown H was 38 % worse.
const SMITH: usize = 4;
/// The twin told no setpoints, once one of a form other than an acceleration command came: where
/// the model answers a setpoint worse than the twin forecasts the vehicle's own motion, for as
/// long as the hindcast sees (seconds: an identification restarted by a new form, a vehicle
/// whose response it cannot fit), the shown state is no worse than with the setpoint withheld.
/// (It does not catch a forecast that bursts for a few tens of ms: the memory must prevent that.)
const AUTONOMOUS: usize = 5;
/// `chosen` for a state shown as the raw newest sample: filtering did not help it (what the
/// filter took for noise was signal, as on sparse telemetry of a real flight).
const RAW_HOLD: usize = CANDIDATES;
/// The raw sample is shown when its hindcast error is this far below the pick's (a clear
/// sign of harm, not an estimate's scatter: both errors carry the sample noise twice over).
const RAW_HOLD_MARGIN: f64 = 0.5;

/// The hindcast's horizon follows the long ages of the newest sample, not their mean: it rises
/// to a longer age within this time, s, ...
const LONG_AGE_RISE_S: f64 = 0.2;
/// ... and falls to a shorter one within this time, s. A model trusted on errors at short
/// horizons errs where the delay grows (a just-identified model flattens a slow a_y ramp that
/// `ca`'s constant jerk follows), and the long horizons are most of a flight's squared error.
/// (32 JSBSim exact-sensor flights × 8 link seeds, with the guard's `ca` blend: 30 → 23 of 768
/// cells over 1.05 of the best baseline; docs/results.md.)
const LONG_AGE_FALL_S: f64 = 20.0;

/// A trained model is shown only once this many of its hindcasts were scored (discounted as
/// the average is): 0.5 s at the 0.05 s hindcast interval. The first ones after the warm-up
/// are too few to tell a model still settling from a good one (sixteen JSBSim exact-sensor
/// flights, eight link seeds each, replayed: the mean excess of default / best baseline over
/// 1.05 fell from 0.037 to 0.026; 20 gave 0.022 but a geometric mean 4 % worse).
const MIN_MODEL_HINDCASTS: f64 = 10.0;

/// An exponentially weighted average of squared hindcast errors per state that no first value
/// dominates: the weighted sum over the sum of the weights (seeded with the first error, a
/// score restarted when the model is trained kept that one error's weight 0.8 for a second at
/// the 5 s averaging time, and a lucky first hindcast showed a model still settling: JSBSim
/// 737, ArduPilot style, 30° turn, climb 0.056 m/s against `ca`'s 0.010 over 2–4 s).
#[derive(Debug, Clone, Copy, Default)]
struct ErrorAverage {
    sums: [f64; 3],
    /// Sum of the weights: hindcasts scored, discounted as the sums are.
    weight: f64,
}

impl ErrorAverage {
    fn add(&mut self, p: &VerticalState, actual: &VerticalState, alpha: f64) {
        let (p, actual) = (to_array(p), to_array(actual));
        for ((sum, p), actual) in self.sums.iter_mut().zip(p).zip(actual) {
            let e = p - actual;
            let e2 = if e.is_finite() { e * e } else { f64::INFINITY };
            *sum = *sum * (1.0 - alpha) + e2;
        }
        self.weight = self.weight * (1.0 - alpha) + 1.0;
    }

    /// The average per state; NaN before the first error.
    fn mean(&self) -> [f64; 3] {
        if self.weight > 0.0 {
            self.sums.map(|s| s / self.weight)
        } else {
            [f64::NAN; 3]
        }
    }
}

pub(crate) struct LearnedPredictor {
    /// Every sample passes the filter; the history and all models see filtered samples.
    filter: TelemetryFilter,
    received: Received,
    /// The raw samples, and the smoothed squared hindcast errors against them of each
    /// candidate and (last) of the raw sample held: their noise is independent of the older
    /// samples every forecast starts from, so it adds the same to all and leaves the
    /// comparison to the error against the truth.
    raw: SampleHistory,
    raw_target_mse: [ErrorAverage; CANDIDATES + 1],
    grid: GridModel,
    autonomous: Option<Box<GridModel>>,
    adaptive: AdaptiveFirstOrder,
    ca: ConstantAcceleration,
    smith: FixedFirstOrder,
    initial: VerticalState,
    cfg: LearnedConfig,
    /// Smoothed squared hindcast errors per candidate and state.
    hindcast_mse: [ErrorAverage; CANDIDATES],
    last_hindcast_s: f64,
    /// Typical age of the newest sample at the instants of the answer grid (the filter's
    /// horizon), averaged over the last 100 of them (1 s).
    typical_age_s: f64,
    /// The long ages of the newest sample (the hindcast horizon, [`LONG_AGE_FALL_S`]), and the
    /// last instant of the answer grid that moved it: both follow the grid, not the queries,
    /// so the hindcast does not depend on when the predictor is asked.
    long_age_s: f64,
    ages_grid: AnswerGrid,
    last_aged_s: Option<f64>,
    chosen: [usize; 3],
}

impl LearnedPredictor {
    pub(crate) fn new(cfg: &EstimatorConfig, initial: VerticalState, keep_s: f64) -> Self {
        let initial_age_s = ((keep_s - 2.0) / 2.0).max(cfg.learned.grid_step_s);
        Self {
            filter: TelemetryFilter::new(&cfg.learned),
            received: Received::new(keep_s),
            raw: SampleHistory::new(keep_s),
            raw_target_mse: [ErrorAverage::default(); CANDIDATES + 1],
            grid: GridModel::new(cfg),
            autonomous: None,
            adaptive: AdaptiveFirstOrder::new(cfg),
            ca: ConstantAcceleration::consistent(cfg.ca.jerk_window_s),
            smith: FixedFirstOrder::new(cfg.smith.time_constant_s),
            initial,
            cfg: cfg.learned.clone(),
            hindcast_mse: [ErrorAverage::default(); CANDIDATES],
            last_hindcast_s: f64::NEG_INFINITY,
            typical_age_s: initial_age_s,
            long_age_s: initial_age_s,
            ages_grid: AnswerGrid::default(),
            last_aged_s: None,
            // Until the first hindcast: the newest sample as is (a predictor must not harm).
            chosen: [RAW_HOLD; 3],
        }
    }

    fn candidate(&self, i: usize) -> &dyn Model {
        match i {
            0 => &self.grid,
            1 => &self.adaptive,
            2 => &self.ca,
            SMITH => &self.smith,
            AUTONOMOUS => match &self.autonomous {
                Some(m) => m.as_ref(),
                None => &self.grid,
            },
            _ => &Hold,
        }
    }

    /// Whether candidate `i` is a learned model, trained.
    fn trained_model(&self, i: usize) -> bool {
        match i {
            0 => self.grid.trained(),
            AUTONOMOUS => self.autonomous.as_ref().is_some_and(|m| m.trained()),
            _ => false,
        }
    }

    /// The typical and the long ages of the newest sample, at instant `t_s` of the grid.
    fn follow_ages(&mut self, t_s: f64) {
        let Some((s, _)) = self.received.samples.newest() else {
            return;
        };
        let dt = self.last_aged_s.map_or(0.0, |last| (t_s - last).max(0.0));
        self.last_aged_s = Some(t_s);
        let age = (self.received.horizon_end(s, t_s) - s).max(self.cfg.grid_step_s);
        self.typical_age_s += 0.01 * (age - self.typical_age_s);
        let time_constant_s = if age > self.long_age_s {
            LONG_AGE_RISE_S
        } else {
            LONG_AGE_FALL_S
        };
        self.long_age_s += (1.0 - (-dt / time_constant_s).exp()) * (age - self.long_age_s);
    }

    /// `actual` is the filtered sample at `s`, `raw` the sample as received.
    fn hindcast(&mut self, s: f64, actual: VerticalState, raw: VerticalState) {
        // Start from a sample really received (not an interpolated point: on sparse
        // telemetry interpolation would flatter every model) about one long age earlier.
        let r = &self.received;
        let Some((start_s, start)) = r.samples.at_or_before(s - self.long_age_s) else {
            return;
        };
        if r.samples.oldest_time_s().is_none_or(|t| t > start_s - 0.2) {
            return;
        }
        let alpha = 1.0 - (-self.cfg.hindcast_interval_s / self.cfg.hindcast_time_constant_s).exp();
        let Some((_, raw_start)) = self.raw.at_or_before(start_s) else {
            return;
        };
        for i in 0..CANDIDATES {
            if i == AUTONOMOUS && self.autonomous.is_none() {
                continue;
            }
            if i == 0 && !self.grid.trained() {
                // An untrained model's errors say nothing of the trained one's: its score
                // starts afresh once it is trained (a regrid or a new setpoint form restarts
                // it; at 10 Hz its first errors kept it out for 18 s of a 26 s flight).
                self.hindcast_mse[i] = ErrorAverage::default();
                self.raw_target_mse[i] = ErrorAverage::default();
                continue;
            }
            let p = self.candidate(i).propagate(r, start_s, start, s);
            self.hindcast_mse[i].add(&p, &actual, alpha);
            self.raw_target_mse[i].add(&p, &raw, alpha);
        }
        self.raw_target_mse[RAW_HOLD].add(&raw_start, &raw, alpha);
        let mse = self.hindcast_mse.map(|a| a.mean());
        let raw_mse = self.raw_target_mse.map(|a| a.mean());
        for j in 0..3 {
            let best_baseline = BASELINES
                .filter(|&i| i != SMITH || j != 0)
                .min_by(|&a, &b| mse[a][j].total_cmp(&mse[b][j]))
                .unwrap_or(1);
            let best_learned = [0, AUTONOMOUS]
                .into_iter()
                // (an average with that many hindcasts is never NaN)
                .filter(|&i| {
                    self.trained_model(i) && self.hindcast_mse[i].weight >= MIN_MODEL_HINDCASTS
                })
                .min_by(|&a, &b| mse[a][j].total_cmp(&mse[b][j]));
            let pick = best_learned
                .filter(|&i| mse[i][j] <= self.cfg.fallback_ratio * mse[best_baseline][j])
                .unwrap_or(best_baseline);
            self.chosen[j] = if raw_mse[RAW_HOLD][j] < RAW_HOLD_MARGIN * raw_mse[pick][j] {
                RAW_HOLD
            } else {
                pick
            };
        }
    }
}

impl Predictor for LearnedPredictor {
    fn kind(&self) -> PredictorKind {
        PredictorKind::Learned
    }

    fn on_command(&mut self, t_s: f64, accel_cmd_m_s2: f64) {
        self.on_setpoint(t_s, Setpoint::Accel(accel_cmd_m_s2));
    }

    /// The baselines get an acceleration command or none; the model its input. The first
    /// setpoint of another form than an acceleration command makes the model's twin, which
    /// learns on as if no setpoint had been sent ([`AUTONOMOUS`]).
    fn on_setpoint(&mut self, t_s: f64, setpoint: Setpoint) {
        self.received.commands.push(t_s, setpoint.accel_m_s2());
        if self.autonomous.is_none() && !matches!(setpoint, Setpoint::Accel(_)) {
            self.autonomous = Some(Box::new(self.grid.clone()));
        }
        self.grid
            .on_setpoint(t_s, setpoint, self.autonomous.as_deref());
    }

    fn on_sample(&mut self, sample_time_s: f64, raw: VerticalState) {
        let newer = self
            .received
            .samples
            .newest()
            .is_none_or(|(t, _)| sample_time_s > t);
        if !(newer && sample_time_s.is_finite() && is_finite_state(&raw)) {
            return;
        }
        self.raw.push(sample_time_s, raw);
        let sample = self.filter.filter(sample_time_s, &raw, self.typical_age_s);
        // Filtered samples still carry noise (now correlated): a longer memory averages it.
        self.grid.memory_s = if self.filter.filtering() {
            self.cfg.noisy_forgetting_time_s
        } else {
            self.cfg.forgetting_time_s
        };
        if !self.received.push_sample(sample_time_s, sample) {
            return;
        }
        if let Some(oldest) = self.received.samples.oldest_time_s() {
            // (as the received commands are forgotten)
            self.grid.input.forget_before(oldest - 1.0);
        }
        self.grid.observe(&self.received);
        if let Some(twin) = self.autonomous.as_mut() {
            twin.memory_s = self.grid.memory_s;
            if let Some(oldest) = self.received.samples.oldest_time_s() {
                twin.input.forget_before(oldest - 1.0);
            }
            twin.observe(&self.received);
        }
        self.adaptive.observe(&self.received);
        if sample_time_s - self.last_hindcast_s >= self.cfg.hindcast_interval_s {
            self.last_hindcast_s = sample_time_s;
            self.hindcast(sample_time_s, sample, raw);
        }
    }

    fn advance(&mut self, now_s: f64) {
        while let Some(t_s) = self.ages_grid.take_due(now_s) {
            self.follow_ages(t_s);
        }
    }

    fn predict(&mut self, now_s: f64) -> VerticalState {
        self.advance(now_s);
        let Some((s, x)) = self.received.samples.newest() else {
            return self.initial;
        };
        let now_s = self.received.horizon_end(s, now_s);
        let mut out = [0.0; 3];
        let mut done = [false; CANDIDATES + 1];
        for j in 0..3 {
            let i = self.chosen[j];
            if done[i] {
                continue;
            }
            done[i] = true;
            let p = match self.raw.newest() {
                Some((_, raw)) if i == RAW_HOLD => raw,
                _ => self.candidate(i).propagate(&self.received, s, x, now_s),
            };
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

    /// Until the model is trained the hindcast shows a baseline (a regrid or a new setpoint
    /// form starts the warm-up again).
    fn warming_up(&self) -> bool {
        !self.grid.trained()
    }

    fn samples_clean(&self) -> bool {
        self.filter.clean()
    }

    fn diagnostics(&self) -> PredictorDiagnostics {
        PredictorDiagnostics {
            fallback: self.chosen.iter().any(|&i| i != 0 && i != AUTONOMOUS),
            ..self.adaptive.diagnostics()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::{Predictor, build};
    use super::*;

    /// The hindcast's error average is the discounted mean of the errors so far: one large
    /// first error followed by ten exact hindcasts weighs 0.99¹⁰ / Σ 0.99ᵏ (k = 0..10), not
    /// 0.99¹⁰ as an average seeded with it would.
    #[test]
    fn the_error_average_is_not_dominated_by_its_first_error() {
        let exact = VerticalState::default();
        let off = VerticalState {
            altitude_m: 1.0,
            climb_m_s: 2.0,
            accel_m_s2: f64::NAN,
        };
        let mut average = ErrorAverage::default();
        assert!(average.mean().iter().all(|m| m.is_nan()));
        average.add(&off, &exact, 0.01);
        for _ in 0..10 {
            average.add(&exact, &exact, 0.01);
        }
        let weight: f64 = (0..=10).map(|k| 0.99f64.powi(k)).sum();
        let expected = 0.99f64.powi(10) / weight;
        let mean = average.mean();
        assert!(
            (mean[0] - expected).abs() < 1e-12,
            "{mean:?} against {expected}"
        );
        assert!((mean[1] - 4.0 * expected).abs() < 1e-12, "{mean:?}");
        assert_eq!(
            mean[2],
            f64::INFINITY,
            "a non-finite forecast is never picked"
        );
        assert!((average.weight - weight).abs() < 1e-12);
    }

    /// The hindcast horizon follows the long ages of the newest sample: after 5 s of samples
    /// 0.6 s old on arrival, 2 s of samples 0.1 s old keep it above 0.5 s (the mean age falls
    /// below it), and 1.5 s back at 0.6 s (the first 0.5 s bring no newer sample) bring it
    /// within 5 ms of its peak again; how
    /// often it is asked between the samples changes neither.
    #[test]
    fn the_hindcast_horizon_follows_the_long_ages() {
        let cfg = EstimatorConfig::default();
        let mut p = LearnedPredictor::new(&cfg, VerticalState::default(), 2.6);
        let fly_asked = |p: &mut LearnedPredictor, from_s: f64, to_s: f64, age_s: f64, n: u32| {
            let mut t: f64 = from_s + super::super::stream::ANSWER_GRID_S / 2.0;
            while t < to_s - 1e-9 {
                let s = t - age_s;
                p.advance(t);
                p.on_sample(s, VerticalState::default());
                for k in 0..n {
                    p.predict(t + f64::from(k) * 0.0002);
                }
                t += 0.02;
            }
        };
        let fly =
            |p: &mut LearnedPredictor, from_s, to_s, age_s| fly_asked(p, from_s, to_s, age_s, 1);
        // (the samples arrive every 20 ms, half a grid step off its instants: the largest age
        // there is the last instant's before the next arrival)
        let grid_s = super::super::stream::ANSWER_GRID_S;
        let peak_s = 0.6 + 0.02 - grid_s / 2.0;
        fly(&mut p, 1.0, 6.0, 0.6);
        assert!((p.long_age_s - peak_s).abs() < 0.005, "{}", p.long_age_s);
        fly(&mut p, 6.0, 8.0, 0.1);
        assert!(p.long_age_s > 0.5, "{}", p.long_age_s);
        assert!(p.typical_age_s < p.long_age_s - 0.1, "{}", p.typical_age_s);
        fly(&mut p, 8.0, 9.5, 0.6);
        assert!((p.long_age_s - peak_s).abs() < 0.005, "{}", p.long_age_s);
        // Asked 100 times between the samples instead of once: the same horizons.
        let mut dense = LearnedPredictor::new(&cfg, VerticalState::default(), 2.6);
        for (from_s, to_s, age_s) in [(1.0, 6.0, 0.6), (6.0, 8.0, 0.1), (8.0, 9.5, 0.6)] {
            fly_asked(&mut dense, from_s, to_s, age_s, 100);
        }
        // (both to the same instant: the dense queries went past the last sample's)
        p.advance(9.6);
        dense.advance(9.6);
        assert_eq!(dense.long_age_s, p.long_age_s);
        assert_eq!(dense.typical_age_s, p.typical_age_s);
    }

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
            let walker = StepInput::plain(commands.walker(start_s));
            let got = if (na, nb) == (4, 4) {
                forecast::<4, 4>(&theta, 0.0, na, nb, &z, walker, dt, start_s, now_s)
            } else {
                forecast::<MAX_ORDER, MAX_ORDER>(
                    &theta, 0.0, na, nb, &z, walker, dt, start_s, now_s,
                )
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

    /// A level in −1..1 for step `i` (SplitMix64).
    fn level(i: u64) -> f64 {
        2.0 * Normals(i.wrapping_mul(0x9E37_79B9_7F4A_7C15)).uniform() - 1.0
    }

    /// The plant under a climb-rate (altitude) loop a_c = K_v (V_sp − V_y) (V_sp = K_h (H_sp −
    /// H)), the setpoint a tone; the learned predictor's V_y and H RMS with the setpoint given,
    /// and withheld.
    fn run_guided(altitude: bool, given: bool) -> (f64, f64) {
        let cfg = EstimatorConfig::default();
        let mut p = build(PredictorKind::Learned, &cfg, VerticalState::default(), 0.6).unwrap();
        let mut plant = SecondOrder {
            x: VerticalState::default(),
            rate: 0.0,
        };
        let (dt, steps, lag) = (0.001, 60_000, 300);
        let mut history = Vec::with_capacity(steps);
        let (mut sq_v, mut sq_h) = (0.0, 0.0);
        for k in 0..steps {
            let t = k as f64 * dt;
            // Steps to levels no model of the past motion foresees.
            let sp = if altitude {
                15.0 * level((t / 6.0) as u64)
            } else {
                3.0 * level((t / 1.5) as u64)
            };
            if given && k % 100 == 0 {
                let setpoint = if altitude {
                    Setpoint::Altitude(sp)
                } else {
                    Setpoint::Climb(sp)
                };
                p.on_setpoint(t, setpoint);
            }
            history.push(plant.x);
            let s_k = k.saturating_sub(lag);
            p.on_sample(s_k as f64 * dt, history[s_k]);
            let x = p.predict(t);
            if k > steps / 2 {
                sq_v += (x.climb_m_s - plant.x.climb_m_s).powi(2);
                sq_h += (x.altitude_m - plant.x.altitude_m).powi(2);
            }
            let climb_sp = if altitude {
                0.3 * (sp - plant.x.altitude_m)
            } else {
                sp
            };
            plant.step(dt, 1.0 * (climb_sp - plant.x.climb_m_s));
        }
        let n = (steps / 2) as f64;
        ((sq_v / n).sqrt(), (sq_h / n).sqrt())
    }

    #[test]
    fn climb_and_altitude_setpoints_are_learned_as_inputs() {
        for altitude in [false, true] {
            let (on_v, on_h) = run_guided(altitude, true);
            let (off_v, off_h) = run_guided(altitude, false);
            eprintln!("altitude {altitude}: on {on_v} {on_h} off {off_v} {off_h}");
            assert!(on_v < 0.5 * off_v, "V_y: {on_v} vs {off_v} withheld");
            assert!(on_h < 0.5 * off_h, "H: {on_h} vs {off_h} withheld");
        }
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

    /// SplitMix64 normals for the noisy-telemetry tests.
    struct Normals(u64);

    impl Normals {
        fn uniform(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            (((z ^ (z >> 31)) >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        }

        fn next(&mut self) -> f64 {
            let (u1, u2) = (self.uniform(), self.uniform());
            (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
        }
    }

    /// A smooth flight with an analytic chain: a = A sin(ωt), V = −A/ω cos(ωt), H = −A/ω² sin(ωt).
    fn analytic(t: f64) -> VerticalState {
        let (amp, w) = (3.0, 1.5);
        VerticalState {
            altitude_m: 5000.0 - amp / (w * w) * (w * t).sin(),
            climb_m_s: -amp / w * (w * t).cos(),
            accel_m_s2: amp * (w * t).sin(),
        }
    }

    /// Exact telemetry passes the filter unchanged (the model sees what it was built for).
    #[test]
    fn exact_telemetry_passes_the_filter_unchanged() {
        let mut filter = TelemetryFilter::new(&EstimatorConfig::default().learned);
        for k in 0..3000 {
            let t = k as f64 * 0.001;
            let x = analytic(t);
            assert_eq!(filter.filter(t, &x, 0.3), x, "at {t} s");
        }
    }

    /// 50 Hz telemetry with white noise σ = (0.3 m, 0.1 m/s, 0.3 m/s²) and an IMU bias of
    /// 0.05 m/s²: the filter measures the noise, and its output is far nearer the truth than
    /// the samples, bias included.
    #[test]
    fn the_filter_measures_the_noise_and_fuses_it_away() {
        let sigma = [0.3, 0.1, 0.3];
        let bias = 0.05;
        let mut filter = TelemetryFilter::new(&EstimatorConfig::default().learned);
        let mut noise = Normals(7);
        let (mut raw_sq, mut filtered_sq, mut accel_error_sum, mut n) =
            ([0.0; 3], [0.0; 3], 0.0, 0);
        for k in 0..3000 {
            let t = k as f64 * 0.02;
            let truth = to_array(&analytic(t));
            let mut y = truth;
            for c in 0..3 {
                y[c] += sigma[c] * noise.next();
            }
            y[2] += bias;
            let out = to_array(&filter.filter(t, &from_array(&y), 0.3));
            if t >= 20.0 {
                for c in 0..3 {
                    raw_sq[c] += (y[c] - truth[c]).powi(2);
                    filtered_sq[c] += (out[c] - truth[c]).powi(2);
                }
                accel_error_sum += out[2] - truth[2];
                n += 1;
            }
        }
        for c in 0..3 {
            let measured = filter.noise_std()[c];
            assert!(
                (measured / sigma[c] - 1.0).abs() < 0.15,
                "channel {c}: measured σ {measured} vs {}",
                sigma[c]
            );
            let (raw, filtered) = (
                (raw_sq[c] / n as f64).sqrt(),
                (filtered_sq[c] / n as f64).sqrt(),
            );
            // (a_y less: the filter lets it bend fast, and its bias is estimated too)
            let gain = [0.6, 0.6, 0.85][c];
            assert!(
                filtered < gain * raw,
                "channel {c}: filtered RMS {filtered} vs raw {raw}"
            );
        }
        let mean_accel_error = accel_error_sum / n as f64;
        assert!(
            mean_accel_error.abs() < 0.4 * bias,
            "the IMU bias is estimated: mean a_y error {mean_accel_error}"
        );
    }

    /// Noisy telemetry with `amp` sin(`w` t) as a_y, stamped at `stamp(k)`: the filter's
    /// measured σ per channel, its filtered and the raw V_y RMS after 20 s, and the snap PSD
    /// of the filter it shows at the end.
    fn filter_flight(stamp: &dyn Fn(usize) -> f64, amp: f64, w: f64) -> ([f64; 3], f64, f64, f64) {
        let sigma = [0.3, 0.1, 0.3];
        let mut filter = TelemetryFilter::new(&EstimatorConfig::default().learned);
        let mut noise = Normals(11);
        let (mut raw_sq, mut filtered_sq, mut n) = (0.0, 0.0, 0);
        for k in 0.. {
            let t = stamp(k);
            if t > 60.0 {
                break;
            }
            let truth = [
                5000.0 - amp / (w * w) * (w * t).sin(),
                -amp / w * (w * t).cos(),
                amp * (w * t).sin(),
            ];
            let y: [f64; 3] = std::array::from_fn(|c| truth[c] + sigma[c] * noise.next());
            let out = to_array(&filter.filter(t, &from_array(&y), 0.4));
            if t >= 20.0 {
                raw_sq += (y[1] - truth[1]).powi(2);
                filtered_sq += (out[1] - truth[1]).powi(2);
                n += 1;
            }
        }
        let n = n as f64;
        (
            filter.noise_std(),
            (filtered_sq / n).sqrt(),
            (raw_sq / n).sqrt(),
            filter.snap_psd(),
        )
    }

    /// A vehicle stamps its 50 Hz stream on its own 120 Hz loop (steps of 16.7 and 25 ms), or
    /// streams at 10 Hz: the noise is measured on both (an equal-step rule measured neither
    /// and passed the noise through as exact), and the climb comes out well below it.
    #[test]
    fn noise_is_measured_on_irregular_stamps_and_at_ten_hertz() {
        let on_ticks = |k: usize| (k as f64 * 0.02 * 120.0).round() / 120.0;
        let ten_hertz = |k: usize| k as f64 * 0.1;
        for (name, stamp, gain) in [
            (
                "50 Hz on 120 Hz ticks",
                &on_ticks as &dyn Fn(usize) -> f64,
                0.5,
            ),
            ("10 Hz", &ten_hertz, 0.7),
        ] {
            let (measured, filtered, raw, _) = filter_flight(stamp, 1.0, 0.3);
            for (c, sigma) in [0.3, 0.1, 0.3].into_iter().enumerate() {
                assert!(
                    (measured[c] / sigma - 1.0).abs() < 0.15,
                    "{name}: channel {c}: measured σ {} vs {sigma}",
                    measured[c]
                );
            }
            assert!(
                filtered < gain * raw,
                "{name}: filtered V_y RMS {filtered} vs raw {raw}"
            );
        }
    }

    /// Telemetry is clean once enough noise estimates are in and all are within a MAVLink
    /// field's quantisation: exact and quantised (1 mm, 1 cm/s, 0.01 m/s²) samples are, noisy
    /// ones are not, nor is 1 Hz telemetry, on which no noise is measured.
    #[test]
    fn clean_samples_are_told_from_noisy_and_unmeasured_ones() {
        let flight = |period_s: f64, quantum: [f64; 3], sigma: [f64; 3], seconds: f64| {
            let mut filter = TelemetryFilter::new(&EstimatorConfig::default().learned);
            let mut noise = Normals(3);
            let mut clean_after = Vec::new();
            for k in 0..(seconds / period_s) as usize {
                let t = k as f64 * period_s;
                let x = to_array(&analytic(t));
                let y: [f64; 3] = std::array::from_fn(|c| {
                    let v = x[c] + sigma[c] * noise.next();
                    if quantum[c] > 0.0 {
                        (v / quantum[c]).round() * quantum[c]
                    } else {
                        v
                    }
                });
                filter.filter(t, &from_array(&y), 0.3);
                clean_after.push(filter.clean());
            }
            clean_after
        };
        let exact = flight(0.02, [0.0; 3], [0.0; 3], 10.0);
        assert!(!exact[0], "no noise estimate yet");
        assert!(
            exact[exact.len() / 10..].iter().all(|&c| c),
            "exact telemetry"
        );
        let quantised = flight(0.02, [0.001, 0.01, 0.01], [0.0; 3], 10.0);
        assert!(
            quantised[quantised.len() / 2..].iter().all(|&c| c),
            "quantised"
        );
        let noisy = flight(0.02, [0.0; 3], [0.3, 0.1, 0.3], 10.0);
        assert!(noisy.iter().all(|&c| !c), "noisy telemetry");
        let sparse = flight(1.0, [0.0; 3], [0.0; 3], 60.0);
        assert!(sparse.iter().all(|&c| !c), "1 Hz: no noise measured");
    }

    /// The bank shows a filter at least two decades smoother for an airliner-like a_y (1 m/s²
    /// at 0.3 rad/s) than for a fighter-like one (5 m/s² at 4 rad/s).
    #[test]
    fn the_filter_bank_follows_how_fast_a_y_bends() {
        let fifty_hertz = |k: usize| k as f64 * 0.02;
        let (_, _, _, slow) = filter_flight(&fifty_hertz, 1.0, 0.3);
        let (_, _, _, fast) = filter_flight(&fifty_hertz, 5.0, 4.0);
        eprintln!("snap PSD shown: slow {slow}, fast {fast}");
        assert!(
            slow * 100.0 <= fast,
            "slow flight {slow} m²/s⁷ vs fast flight {fast} m²/s⁷"
        );
    }
}
