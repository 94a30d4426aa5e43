//! The paper's adaptive RBF neural-network observer (Eqs. 24, 33, 34) and the two predictors
//! built on it: the causal `rbf` (observer on the delayed stream, learned model integrated over
//! the delay window, Eq. 36's K correction from delayed data) and the non-causal `paper` (Eq. 36).

use std::collections::VecDeque;

use super::baseline::{MAX_FILTER_GAP_S, Received};
use super::config::{BasisKind, EstimatorConfig, RbfConfig, SignMode};
use super::fast::{CommandCursor, UniformGaussians};
use super::stream::{count_at_or_before, from_array, lerp_state, to_array};
use super::{Predictor, PredictorDiagnostics, PredictorKind, VerticalState};

/// Below this, a basis counts as inactive (every Gaussian has underflowed).
pub(crate) const INACTIVE_BASIS_THRESHOLD: f64 = 1e-12;

/// Gaussian basis Φ_j(ξ) = exp(−‖ξ − η_j‖² / (2σ²)) (Eq. 6).
#[derive(Debug, Clone)]
pub(crate) struct Basis {
    kind: BasisKind,
    centres: Vec<[f64; 3]>,
    inv_two_sigma2: f64,
    /// The normalised basis on equally spaced a_y centres: the fast recurrence.
    uniform: Option<UniformGaussians>,
}

/// exp(x) is exactly 0 in f64 below this (the smallest subnormal is about e^−744.4).
const EXP_UNDERFLOW_ARG: f64 = -746.0;

impl Basis {
    pub(crate) fn new(cfg: &RbfConfig, kind: BasisKind) -> Self {
        let (centres, width): (Vec<[f64; 3]>, f64) = match kind {
            BasisKind::Paper => (
                cfg.paper_centres_h_m
                    .iter()
                    .zip(&cfg.paper_centres_vy_m_s)
                    .zip(&cfg.paper_centres_ay_m_s2)
                    .map(|((&h, &v), &a)| [h, v, a])
                    .collect(),
                cfg.paper_width,
            ),
            BasisKind::Normalised => (
                cfg.normalised_centres_m_s2
                    .iter()
                    .map(|&a| [0.0, 0.0, a])
                    .collect(),
                cfg.normalised_width_m_s2,
            ),
        };
        let inv_two_sigma2 = 1.0 / (2.0 * width * width);
        let uniform = match kind {
            BasisKind::Normalised => {
                let a: Vec<f64> = centres.iter().map(|c| c[2]).collect();
                UniformGaussians::detect(&a, inv_two_sigma2)
            }
            BasisKind::Paper => None,
        };
        Self {
            kind,
            centres,
            inv_two_sigma2,
            uniform,
        }
    }

    pub(crate) fn len(&self) -> usize {
        self.centres.len()
    }

    pub(crate) fn eval(&self, x: &[f64; 3], out: &mut [f64]) {
        if let Some(uniform) = &self.uniform {
            let n = out.len().min(self.centres.len());
            uniform.eval(x[2], &mut out[..n]);
            return;
        }
        let gaussian = |arg: f64| {
            if arg < EXP_UNDERFLOW_ARG {
                0.0
            } else {
                arg.exp()
            }
        };
        if out.len() > MAX_NEURONS {
            for (o, c) in out.iter_mut().zip(&self.centres) {
                *o = gaussian(-self.distance2(x, c) * self.inv_two_sigma2);
            }
            return;
        }
        let mut args = [0.0; MAX_NEURONS];
        let mut peak = f64::NEG_INFINITY;
        for ((a, c), _) in args.iter_mut().zip(&self.centres).zip(out.iter()) {
            *a = -self.distance2(x, c) * self.inv_two_sigma2;
            peak = peak.max(*a);
        }
        // The paper's basis far from its centres: every Gaussian is exactly 0, no exp at all
        // (checked first: a per-neuron branch may be compiled into an unconditional exp).
        if peak < EXP_UNDERFLOW_ARG {
            out.iter_mut().for_each(|o| *o = 0.0);
            return;
        }
        for (o, &arg) in out.iter_mut().zip(&args) {
            *o = gaussian(arg);
        }
    }

    /// The distance from `x` to the nearest centre (in the basis's own metric).
    fn nearest_centre_distance(&self, x: &[f64; 3]) -> f64 {
        self.centres
            .iter()
            .map(|c| self.distance2(x, c))
            .fold(f64::INFINITY, f64::min)
            .sqrt()
    }

    /// True when every Gaussian is exactly 0 (exp underflows, with a margin for rounding)
    /// at every point within `radius` of a point `nearest` away from the nearest centre.
    fn zero_within(&self, nearest: f64, radius: f64) -> bool {
        let r = nearest - radius;
        r > 0.0 && r * r * self.inv_two_sigma2 > -EXP_UNDERFLOW_ARG + 4.0
    }

    fn distance2(&self, x: &[f64; 3], c: &[f64; 3]) -> f64 {
        match self.kind {
            BasisKind::Paper => {
                (x[0] - c[0]).powi(2) + (x[1] - c[1]).powi(2) + (x[2] - c[2]).powi(2)
            }
            BasisKind::Normalised => (x[2] - c[2]).powi(2),
        }
    }

    /// [`Basis::eval`] at `x` given the values `from_phi` at `from` (an RK4 stage near the
    /// step start): on a_y alone, φ_j(a + ε) = φ_j(a) exp(p_j ε − k ε²), p_j = −2k (a − c_j),
    /// the exp by its series while every argument is below 1e-2 (truncation under 1e-18).
    pub(crate) fn eval_near(
        &self,
        x: &[f64; 3],
        from: &[f64; 3],
        from_phi: &[f64],
        out: &mut [f64],
    ) {
        if self.kind == BasisKind::Normalised {
            let k = self.inv_two_sigma2;
            let eps = x[2] - from[2];
            let n = out.len().min(from_phi.len());
            let mut args = [0.0; MAX_NEURONS];
            let mut small = true;
            for j in 0..n {
                let z = (-2.0 * k * (from[2] - self.centres[j][2]) - k * eps) * eps;
                small &= z.abs() <= 1e-2;
                args[j] = z;
            }
            if small {
                for j in 0..n {
                    let z = args[j];
                    let series = 1.0
                        + z * (1.0
                            + z * (0.5
                                + z * (1.0 / 6.0
                                    + z * (1.0 / 24.0 + z * (1.0 / 120.0 + z / 720.0)))));
                    out[j] = from_phi[j] * series;
                }
                return;
            }
        }
        self.eval(x, out);
    }

    pub(crate) fn peak_activation(&self, x: &VerticalState) -> f64 {
        let mut phi = vec![0.0; self.len()];
        self.eval(&to_array(x), &mut phi);
        phi.into_iter().fold(0.0, f64::max)
    }
}

/// Most neurons any configured basis may have (fixed-size state for RK4).
const MAX_NEURONS: usize = 16;
/// State: x̂ (3), then W1, W2 and the filtered regressor Φ̄, n entries each, packed (W1 at 3,
/// W2 at 3 + n, Φ̄ at 3 + 2n): only the first 3 + 3n entries are used.
const OBS_DIM: usize = 3 + 3 * MAX_NEURONS;

/// Sliding-term weight s(ỹ) so that v_i = −D_i s (Eq. 33).
fn sliding(mode: SignMode, y_err: f64, boundary_layer: f64) -> f64 {
    match mode {
        SignMode::BoundaryLayer => (y_err / boundary_layer).clamp(-1.0, 1.0),
        SignMode::StepAverage | SignMode::Sampled => {
            if y_err > 0.0 {
                1.0
            } else if y_err < 0.0 {
                -1.0
            } else {
                0.0
            }
        }
    }
}

/// The adaptive RBF observer of Eq. 24 with the adaptive law of Eq. 34.
#[derive(Debug, Clone)]
pub(crate) struct Observer {
    cfg: RbfConfig,
    basis: Basis,
    n: usize,
    state: [f64; OBS_DIM],
    /// Step-averaged −v1 − v2 of the last step, and its smoothed value for the forward model.
    sliding_step_avg: f64,
    sliding_smoothed: f64,
    /// −v1 − v2 sampled at the start of the last step (the trap's value).
    sliding_sampled: f64,
    /// x̂ after the last step: f̂, ĝ there are the diagnostics (evaluated when asked for).
    diagnosed_at: Option<[f64; 3]>,
    /// The step length and smoothing weight of the last step (h is usually constant).
    smoothing: (f64, f64),
}

/// What one observer step integrates with: per RK4 stage the measurement and the command.
struct StepInputs {
    h: f64,
    y: [[f64; 3]; 4],
    u: [f64; 4],
    fixed: Option<f64>,
}

/// Smoothing time of the sliding term handed to the forward model.
const SLIDING_SMOOTHING_S: f64 = 0.1;

impl Observer {
    pub(crate) fn new(cfg: &RbfConfig, basis: BasisKind, initial: VerticalState) -> Self {
        let basis = Basis::new(cfg, basis);
        let n = basis.len().min(MAX_NEURONS);
        let mut state = [0.0; OBS_DIM];
        state[..3].copy_from_slice(&to_array(&initial));
        Self {
            cfg: cfg.clone(),
            basis,
            n,
            state,
            sliding_step_avg: 0.0,
            sliding_smoothed: 0.0,
            sliding_sampled: 0.0,
            diagnosed_at: None,
            smoothing: (f64::NAN, 0.0),
        }
    }

    fn weights(&self) -> (&[f64], &[f64]) {
        let n = self.n;
        (&self.state[3..3 + n], &self.state[3 + n..3 + 2 * n])
    }

    /// f̂(x) and ĝ(x) of Eq. 18 with the current weights.
    pub(crate) fn f_g(&self, x: &[f64; 3]) -> (f64, f64) {
        let mut phi = [0.0; MAX_NEURONS];
        self.basis.eval(x, &mut phi[..self.n]);
        let (w1, w2) = self.weights();
        let f = w1.iter().zip(&phi).map(|(w, p)| w * p).sum();
        let g = w2.iter().zip(&phi).map(|(w, p)| w * p).sum();
        (f, g)
    }

    /// f̂ and ĝ near a_y = `a` as quartic polynomials in ε = a_y − a (coefficients of ε⁰…ε⁴),
    /// for the basis on a_y alone (None for the paper's 3-D basis). With p_j = −2k (a − c_j),
    /// exp(−k (a + ε − c_j)²) = e_j exp(p_j ε − k ε²), expanded to ε⁴.
    pub(crate) fn f_g_expansion(&self, a: f64) -> Option<([f64; 5], [f64; 5])> {
        if self.basis.kind != BasisKind::Normalised {
            return None;
        }
        let n = self.n;
        let mut phi = [0.0; MAX_NEURONS];
        self.basis.eval(&[0.0, 0.0, a], &mut phi[..n]);
        let k = self.basis.inv_two_sigma2;
        let (w1, w2) = self.weights();
        let (mut f, mut g) = ([0.0; 5], [0.0; 5]);
        for j in 0..n {
            let p = -2.0 * k * (a - self.basis.centres[j][2]);
            let p2 = p * p;
            let terms = [
                1.0,
                p,
                (p2 - 2.0 * k) / 2.0,
                (p2 * p - 6.0 * k * p) / 6.0,
                (p2 * p2 - 12.0 * k * p2 + 12.0 * k * k) / 24.0,
            ];
            for (m, t) in terms.iter().enumerate() {
                f[m] += w1[j] * phi[j] * t;
                g[m] += w2[j] * phi[j] * t;
            }
        }
        Some((f, g))
    }

    /// The slope the forward model adds for the sliding term (the trap: the sampled value).
    pub(crate) fn forward_sliding(&self) -> f64 {
        match self.cfg.sign_mode {
            SignMode::Sampled => self.sliding_sampled,
            SignMode::BoundaryLayer | SignMode::StepAverage => self.sliding_smoothed,
        }
    }

    /// Derivative of the observer state into `d` (its first 3 + 3n entries, or x̂'s alone
    /// without `neurons`) at RK4 stage `stage` of `inputs` (the measurement, the command, the
    /// sampled sliding weight of the trap mode). Returns this stage's −v1 − v2.
    fn derivative(
        &self,
        s: &[f64; OBS_DIM],
        phi: &[f64; MAX_NEURONS],
        inputs: &StepInputs,
        stage: usize,
        neurons: bool,
        d: &mut [f64; OBS_DIM],
    ) -> f64 {
        let (y, u, fixed_sliding) = (&inputs.y[stage], inputs.u[stage], inputs.fixed);
        let c = &self.cfg;
        let n = self.n;
        let x = [s[0], s[1], s[2]];
        let w1 = &s[3..3 + n];
        let w2 = &s[3 + n..3 + 2 * n];
        let phi_f = &s[3 + 2 * n..3 + 3 * n];
        let f_hat: f64 = w1.iter().zip(phi).map(|(w, p)| w * p).sum();
        let g_hat: f64 = w2.iter().zip(phi).map(|(w, p)| w * p).sum();
        let y_err = y[2] - x[2]; // the scalar ỹ of Eqs. 33–34 is the a_y channel
        let sl = fixed_sliding.unwrap_or_else(|| sliding(c.sign_mode, y_err, c.boundary_layer));
        let minus_v = (c.d1 + c.d2) * sl; // −v1 − v2, Eq. 33
        // Eq. 24
        d[0] = x[1] + c.gamma[0] * (y[0] - x[0]);
        d[1] = x[2] + c.gamma[1] * (y[1] - x[1]);
        d[2] = f_hat + g_hat * u + minus_v + c.gamma[2] * y_err;
        if !neurons {
            return minus_v;
        }
        let (leak1, leak2) = (c.kappa * c.f1 * y_err.abs(), c.kappa * c.f2 * y_err.abs());
        let (gain1, gain2) = (c.f1 * y_err, c.f2 * y_err * u);
        for j in 0..n {
            // Eq. 34 with the regressor filtered by L⁻¹(s) = 1/(s + p)
            d[3 + j] = gain1 * phi_f[j] - leak1 * w1[j];
            d[3 + n + j] = gain2 * phi_f[j] - leak2 * w2[j];
            d[3 + 2 * n + j] = -c.regressor_filter_pole * phi_f[j] + phi[j];
        }
        minus_v
    }

    /// The RK4 step over the first `dim` entries of the state (3: x̂ alone, valid only while
    /// the network is dormant; None if a Gaussian is not 0 then). Returns the next state and
    /// each stage's −v1 − v2.
    fn rk4(&self, inp: &StepInputs, dim: usize, next: &mut [f64; OBS_DIM]) -> Option<[f64; 4]> {
        let n = self.n;
        let h = inp.h;
        let s0 = &self.state;
        let x0 = [s0[0], s0[1], s0[2]];
        // The current stage's derivative and the running k1 + 2 k2 + 2 k3 + k4 (summed in
        // that order, as the formula reads).
        let mut k = [0.0; OBS_DIM];
        let mut sum = [0.0; OBS_DIM];
        let mut stage = *s0;
        let mut m = [0.0; 4];
        // The basis at the step start, then at each stage from it (the stages are close).
        let mut phi0 = [0.0; MAX_NEURONS];
        // A dormant network far from every centre: the stages (closer to x̂ than that
        // distance allows a Gaussian to appear) need no evaluation.
        let nearest = if dim == 3 {
            self.basis.nearest_centre_distance(&x0)
        } else {
            0.0
        };
        if !self.basis.zero_within(nearest, 0.0) {
            self.basis.eval(&x0, &mut phi0[..n]);
        }
        let mut phi = phi0;
        let weights = [0.0, 0.5, 0.5, 1.0];
        for i in 0..4 {
            if i > 0 {
                let step = weights[i] * h;
                for e in 0..dim {
                    stage[e] = s0[e] + step * k[e];
                }
                let x = [stage[0], stage[1], stage[2]];
                // (the L1 norm bounds the distance moved without a square root)
                let moved = (x[0] - x0[0]).abs() + (x[1] - x0[1]).abs() + (x[2] - x0[2]).abs();
                if !self.basis.zero_within(nearest, moved) {
                    self.basis.eval_near(&x, &x0, &phi0[..n], &mut phi[..n]);
                }
            }
            if dim == 3 && phi[..n].iter().any(|&p| p != 0.0) {
                return None;
            }
            m[i] = self.derivative(&stage, &phi, inp, i, dim > 3, &mut k);
            if i == 0 {
                sum[..dim].copy_from_slice(&k[..dim]);
            } else {
                let factor = if i == 3 { 1.0 } else { 2.0 };
                for e in 0..dim {
                    sum[e] += factor * k[e];
                }
            }
        }
        for e in 0..dim {
            next[e] = s0[e] + h / 6.0 * sum[e];
        }
        Some(m)
    }

    /// One RK4 step of length `h`; `y0`/`y1` the measurement at the step's ends (linear between),
    /// `u_at` the command at a time offset into the step.
    pub(crate) fn step(
        &mut self,
        h: f64,
        y0: &[f64; 3],
        y1: &[f64; 3],
        mut u_at: impl FnMut(f64) -> f64,
    ) {
        let y_mid = [
            0.5 * (y0[0] + y1[0]),
            0.5 * (y0[1] + y1[1]),
            0.5 * (y0[2] + y1[2]),
        ];
        let fixed = (self.cfg.sign_mode == SignMode::Sampled)
            .then(|| sliding(SignMode::Sampled, y0[2] - self.state[2], 1.0));
        let inputs = StepInputs {
            h,
            y: [*y0, y_mid, y_mid, *y1],
            u: [u_at(0.0), u_at(h / 2.0), u_at(h / 2.0), u_at(h)],
            fixed,
        };
        // Only x̂ and the n entries of W1, W2, Φ̄ move; the rest stay exactly 0. A network
        // with every entry 0 whose Gaussians are all 0 at every stage (the paper's basis far
        // from its centres) stays exactly 0: then only x̂ needs integrating.
        let dim = 3 + 3 * self.n;
        let dormant = self.state[3..dim].iter().all(|&v| v == 0.0);
        let mut next = self.state;
        let m = match dormant.then(|| self.rk4(&inputs, 3, &mut next)).flatten() {
            Some(m) => m,
            None => match self.rk4(&inputs, dim, &mut next) {
                Some(m) => m,
                None => return,
            },
        };
        let (m1, m2, m3, m4) = (m[0], m[1], m[2], m[3]);
        if next[..dim].iter().all(|v| v.is_finite()) {
            self.state[..dim].copy_from_slice(&next[..dim]);
        }
        self.sliding_sampled = m1;
        self.sliding_step_avg = (m1 + 2.0 * m2 + 2.0 * m3 + m4) / 6.0;
        // (h repeats up to the rounding of the step's end times)
        if (self.smoothing.0 - h).abs() > 1e-9 * h || self.smoothing.0.is_nan() {
            self.smoothing = (h, 1.0 - (-h / SLIDING_SMOOTHING_S).exp());
        }
        let w = self.smoothing.1;
        self.sliding_smoothed += w * (self.sliding_step_avg - self.sliding_smoothed);
        self.diagnosed_at = Some([self.state[0], self.state[1], self.state[2]]);
    }

    pub(crate) fn diagnostics(&self) -> PredictorDiagnostics {
        let (f_hat, g_hat) = self.diagnosed_at.map_or((0.0, 0.0), |x| self.f_g(&x));
        PredictorDiagnostics {
            f_hat,
            g_hat,
            fallback: false,
        }
    }
}

/// How far a_y may move from the point f̂, ĝ were expanded about in the forward model.
const EXPANSION_RADIUS_M_S2: f64 = 0.1;

/// `rbf`: the observer runs on the delayed stream with time-aligned commands; the prediction
/// integrates its learned model a_y' = f̂ + ĝ u − v̄ from the newest sample over the delay
/// window, plus the K correction of Eq. 36 computed from delayed data only.
pub(crate) struct CausalRbf {
    received: Received,
    observer: Observer,
    observed_until: Option<(f64, VerticalState)>,
    k: [f64; 3],
    obs_step_s: f64,
    step_s: f64,
    initial: VerticalState,
    /// The K correction (integrated) and the predictor's own outputs, for x̂(t − τ).
    correction: [f64; 3],
    outputs: VecDeque<(f64, VerticalState)>,
    keep_s: f64,
}

impl CausalRbf {
    pub(crate) fn new(cfg: &EstimatorConfig, initial: VerticalState, keep_s: f64) -> Self {
        Self {
            received: Received::new(keep_s),
            observer: Observer::new(&cfg.rbf, cfg.rbf.basis, initial),
            observed_until: None,
            k: cfg.rbf.k,
            obs_step_s: cfg.rbf.observer_step_s,
            step_s: cfg.integration_step_s,
            initial,
            correction: [0.0; 3],
            outputs: VecDeque::new(),
            keep_s,
        }
    }

    fn output_at(&self, t_s: f64) -> Option<VerticalState> {
        let (t_first, _) = *self.outputs.front()?;
        if t_s < t_first {
            return None;
        }
        let i = count_at_or_before(&self.outputs, t_s);
        if i >= self.outputs.len() {
            return self.outputs.back().map(|&(_, x)| x);
        }
        let (t0, x0) = self.outputs[i - 1];
        let (t1, x1) = self.outputs[i];
        Some(lerp_state(&x0, &x1, (t_s - t0) / (t1 - t0)))
    }
}

impl Predictor for CausalRbf {
    fn kind(&self) -> PredictorKind {
        PredictorKind::Rbf
    }

    fn on_command(&mut self, t_s: f64, accel_cmd_m_s2: f64) {
        self.received.commands.push(t_s, accel_cmd_m_s2);
    }

    fn on_sample(&mut self, sample_time_s: f64, sample: VerticalState) {
        if !self.received.push_sample(sample_time_s, sample) {
            return;
        }
        let Some((t0, y0)) = self
            .observed_until
            .filter(|&(t0, _)| sample_time_s - t0 <= MAX_FILTER_GAP_S)
        else {
            // After a long outage the observer restarts at the sample; the first sample only
            // starts the clock (the observer begins at the configured initial estimate).
            if self.observed_until.is_some() {
                self.observer.state[..3].copy_from_slice(&to_array(&sample));
            }
            self.observed_until = Some((sample_time_s, sample));
            return;
        };
        // Observer in sample time: y linear between samples, u aligned with the sample times.
        let span = sample_time_s - t0;
        let n = (span / self.obs_step_s).ceil().max(1.0) as usize;
        let h = span / n as f64;
        let (a0, a1) = (to_array(&y0), to_array(&sample));
        let mut commands = CommandCursor::new(&self.received.commands);
        for i in 0..n {
            let w0 = i as f64 / n as f64;
            let w1 = (i + 1) as f64 / n as f64;
            let lerp = |w: f64| {
                [
                    a0[0] + w * (a1[0] - a0[0]),
                    a0[1] + w * (a1[1] - a0[1]),
                    a0[2] + w * (a1[2] - a0[2]),
                ]
            };
            let t_start = t0 + i as f64 * h;
            self.observer
                .step(h, &lerp(w0), &lerp(w1), |dt| commands.at(t_start + dt));
        }
        self.observed_until = Some((sample_time_s, sample));
    }

    fn predict(&mut self, now_s: f64) -> VerticalState {
        let Some((s, sample)) = self.received.samples.newest() else {
            return self.initial;
        };
        let now_s = self.received.horizon_end(s, now_s);
        let obs = &self.observer;
        let sliding = obs.forward_sliding();
        let commands = &self.received.commands;
        // The learned a_y' = f̂(x) + ĝ(x) u − v̄, f̂ and ĝ taken at each step's start (they vary
        // slowly; a quarter of the Gaussians of RK4), exact kinematics within the step.
        let span = now_s - s;
        let n = (span / self.step_s).ceil().max(1.0);
        let h = span / n;
        let mut x = to_array(&sample);
        let mut walker = commands.walker(s);
        // f̂, ĝ from their quartic expansion about a reference a_y, renewed when a_y leaves
        // its radius (error ~(|p| ε)⁵/120 relative: below 1e-6 at ε ≤ 0.1 m/s²).
        let mut expansion: Option<(f64, [f64; 5], [f64; 5])> = None;
        let (h2, h3) = (h * h / 2.0, h * h * h / 6.0);
        // Inside the radius a_y is carried as a_ref + e: the step-to-step chain is then
        // e → quartic → e (the rest hangs off it).
        let mut e: f64 = 0.0;
        for _ in 0..n as usize {
            let u = walker.mean_over(h);
            let jerk = match expansion {
                Some((_, ef, eg)) if e.abs() <= EXPANSION_RADIUS_M_S2 => {
                    // f̂ + ĝ u − v̄ as one quartic (coefficients off the chain), Estrin form.
                    let c: [f64; 5] = std::array::from_fn(|m| ef[m] + eg[m] * u);
                    let e2 = e * e;
                    ((c[0] + sliding) + c[1] * e) + e2 * ((c[2] + c[3] * e) + e2 * c[4])
                }
                _ => {
                    let (f, g) = match obs.f_g_expansion(x[2]) {
                        Some((ef, eg)) => {
                            expansion = Some((x[2], ef, eg));
                            e = 0.0;
                            (ef[0], eg[0])
                        }
                        None => obs.f_g(&x),
                    };
                    f + g * u + sliding
                }
            };
            x[0] += x[1] * h + x[2] * h2 + jerk * h3;
            x[1] += x[2] * h + jerk * h2;
            match expansion {
                Some((a_ref, _, _)) => {
                    e += jerk * h;
                    x[2] = a_ref + e;
                }
                None => x[2] += jerk * h,
            }
        }
        let forward = from_array(&x);
        // Eq. 36's K (ȳ − x̂(t − τ)) with x̂ the predictor's own earlier output for time s.
        if let (Some(past), Some(&(t_last, _))) = (self.output_at(s), self.outputs.back()) {
            let dt = (now_s - t_last).max(0.0);
            let err = [
                sample.altitude_m - past.altitude_m,
                sample.climb_m_s - past.climb_m_s,
                sample.accel_m_s2 - past.accel_m_s2,
            ];
            for i in 0..3 {
                self.correction[i] += dt * self.k[i] * err[i];
            }
        }
        let out = VerticalState {
            altitude_m: forward.altitude_m + self.correction[0],
            climb_m_s: forward.climb_m_s + self.correction[1],
            accel_m_s2: forward.accel_m_s2 + self.correction[2],
        };
        if self.outputs.back().is_none_or(|&(t, _)| now_s > t) {
            self.outputs.push_back((now_s, out));
        }
        while self
            .outputs
            .front()
            .is_some_and(|&(t, _)| now_s - t > self.keep_s)
        {
            self.outputs.pop_front();
        }
        out
    }

    fn diagnostics(&self) -> PredictorDiagnostics {
        self.observer.diagnostics()
    }
}

/// `paper` (non-causal): Eq. 36 as printed. The observer sees the undelayed y; the predictor
/// state integrates A x̂ + b χ̂ + K (ȳ − x̂(t − τ)), χ̂ = f̂ + ĝ u − v1 − v2 + Γ3 (y − x̂3) of
/// Eq. 35 as the observer computes it.
pub(crate) struct PaperPredictor {
    observer: Observer,
    commands: super::stream::CommandHistory,
    state: [f64; 3],
    initial: VerticalState,
    truth: Option<(f64, VerticalState)>,
    newest_sample: Option<(f64, VerticalState)>,
    history: VecDeque<(f64, [f64; 3])>,
    cfg: RbfConfig,
    keep_s: f64,
}

impl PaperPredictor {
    pub(crate) fn new(cfg: &EstimatorConfig, initial: VerticalState) -> Self {
        let rbf = RbfConfig {
            sign_mode: cfg.paper.sign_mode,
            ..cfg.rbf.clone()
        };
        Self {
            observer: Observer::new(&rbf, cfg.paper.basis, initial),
            commands: super::stream::CommandHistory::new(),
            state: to_array(&initial),
            initial,
            truth: None,
            newest_sample: None,
            history: VecDeque::new(),
            keep_s: 5.0,
            cfg: rbf,
        }
    }

    /// x̂(t) from the stored history; before it starts, the initial value (pre-history).
    fn delayed_state(&self, t_s: f64) -> [f64; 3] {
        let Some(&(t_first, x_first)) = self.history.front() else {
            return self.state;
        };
        if t_s <= t_first {
            return if t_first <= 1e-12 {
                to_array(&self.initial)
            } else {
                x_first
            };
        }
        let i = count_at_or_before(&self.history, t_s);
        if i >= self.history.len() {
            return self.state;
        }
        let (t0, x0) = self.history[i - 1];
        let (t1, x1) = self.history[i];
        let w = (t_s - t0) / (t1 - t0);
        [
            x0[0] + w * (x1[0] - x0[0]),
            x0[1] + w * (x1[1] - x0[1]),
            x0[2] + w * (x1[2] - x0[2]),
        ]
    }

    fn advance(&mut self, t0: f64, y0: VerticalState, t1: f64, y1: VerticalState) {
        let span = t1 - t0;
        let n = (span / self.cfg.observer_step_s).ceil().max(1.0) as usize;
        let h = span / n as f64;
        let (a0, a1) = (to_array(&y0), to_array(&y1));
        let lerp = |w: f64| {
            [
                a0[0] + w * (a1[0] - a0[0]),
                a0[1] + w * (a1[1] - a0[1]),
                a0[2] + w * (a1[2] - a0[2]),
            ]
        };
        let mut commands = CommandCursor::new(&self.commands);
        for i in 0..n {
            let ts = t0 + i as f64 * h;
            let (ys, ye) = (lerp(i as f64 / n as f64), lerp((i + 1) as f64 / n as f64));
            // K (ȳ − x̂(t − τ)) held over the step (Eq. 36).
            let k = match self.newest_sample {
                Some((s, bar)) => {
                    let past = self.delayed_state(s);
                    let bar = to_array(&bar);
                    [
                        self.cfg.k[0] * (bar[0] - past[0]),
                        self.cfg.k[1] * (bar[1] - past[1]),
                        self.cfg.k[2] * (bar[2] - past[2]),
                    ]
                }
                None => [0.0; 3],
            };
            // χ̂ of Eq. 35 is the observer's own a_y slope (f̂ + ĝ u − v1 − v2 + Γ3 ỹ), taken
            // as its step average.
            let before = self.observer.state[2];
            self.observer.step(h, &ys, &ye, |dt| commands.at(ts + dt));
            let chi = (self.observer.state[2] - before) / h;
            // Exact over the step: a_y moves linearly with slope χ̂ + K3 (…).
            let x = self.state;
            let jerk = chi + k[2];
            let next = [
                x[0] + (x[1] + k[0]) * h + (x[2] + k[1]) * h * h / 2.0 + jerk * h.powi(3) / 6.0,
                x[1] + (x[2] + k[1]) * h + jerk * h * h / 2.0,
                x[2] + jerk * h,
            ];
            if next.iter().all(|v| v.is_finite()) {
                self.state = next;
            }
            self.history.push_back((ts + h, self.state));
        }
        while self
            .history
            .front()
            .is_some_and(|&(t, _)| t1 - t > self.keep_s)
        {
            self.history.pop_front();
        }
    }
}

impl Predictor for PaperPredictor {
    fn kind(&self) -> PredictorKind {
        PredictorKind::Paper
    }

    fn on_command(&mut self, t_s: f64, accel_cmd_m_s2: f64) {
        self.commands.push(t_s, accel_cmd_m_s2);
        self.commands.forget_before(t_s - 1.0);
    }

    fn on_sample(&mut self, sample_time_s: f64, sample: VerticalState) {
        if self.newest_sample.is_none_or(|(s, _)| sample_time_s > s) {
            self.newest_sample = Some((sample_time_s, sample));
        }
    }

    fn on_truth(&mut self, t_s: f64, truth: VerticalState) {
        match self.truth {
            None => {
                self.history.push_back((t_s, self.state));
                self.truth = Some((t_s, truth));
            }
            Some((t0, y0)) if t_s > t0 => {
                self.advance(t0, y0, t_s, truth);
                self.truth = Some((t_s, truth));
            }
            Some(_) => {}
        }
    }

    fn predict(&mut self, _now_s: f64) -> VerticalState {
        from_array(&self.state)
    }

    fn diagnostics(&self) -> PredictorDiagnostics {
        self.observer.diagnostics()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_basis_underflows_at_8000_m_and_normalised_does_not() {
        let cfg = EstimatorConfig::default();
        let x = VerticalState {
            altitude_m: 8000.0,
            climb_m_s: 0.0,
            accel_m_s2: 0.0,
        };
        assert_eq!(
            Basis::new(&cfg.rbf, BasisKind::Paper).peak_activation(&x),
            0.0
        );
        assert!(Basis::new(&cfg.rbf, BasisKind::Normalised).peak_activation(&x) > 0.5);
    }

    /// The stage basis from the step start's values equals the direct Gaussians to rounding
    /// (small offsets: the series) and falls back to them for large offsets and the paper basis.
    #[test]
    fn basis_near_a_point_equals_the_direct_gaussians() {
        let cfg = EstimatorConfig::default();
        for kind in [BasisKind::Normalised, BasisKind::Paper] {
            let basis = Basis::new(&cfg.rbf, kind);
            let n = basis.len();
            for (from, eps) in [(0.3, 1e-4), (-5.9, -3e-3), (2.0, 0.02), (7.5, 0.8)] {
                let x0 = [10.0, -1.0, from];
                let x = [10.1, -1.0, from + eps];
                let (mut phi0, mut near, mut direct) = ([0.0; 7], [0.0; 7], [0.0; 7]);
                basis.eval(&x0, &mut phi0[..n]);
                basis.eval_near(&x, &x0, &phi0[..n], &mut near[..n]);
                basis.eval(&x, &mut direct[..n]);
                for j in 0..n {
                    assert!(
                        (near[j] - direct[j]).abs() <= 1e-14 * direct[j] + 1e-300,
                        "{kind:?} a {from} eps {eps} j {j}: {} vs {}",
                        near[j],
                        direct[j]
                    );
                }
            }
        }
    }

    /// The x̂-only step of a dormant network (zero weights, every Gaussian 0: the paper's
    /// basis at 8000 m) equals the full step bit for bit; near the centres it is refused.
    #[test]
    fn dormant_network_step_equals_the_full_step() {
        let cfg = EstimatorConfig::default();
        let inputs = StepInputs {
            h: 0.001,
            y: [
                [8000.2, 0.4, 0.3],
                [8000.2, 0.4, 0.35],
                [8000.2, 0.4, 0.35],
                [8000.3, 0.4, 0.4],
            ],
            u: [1.0, 1.1, 1.1, 1.2],
            fixed: None,
        };
        let far = VerticalState {
            altitude_m: 8000.0,
            climb_m_s: 0.5,
            accel_m_s2: 0.1,
        };
        let obs = Observer::new(&cfg.rbf, BasisKind::Paper, far);
        let dim = 3 + 3 * obs.n;
        let (mut x_only, mut full) = (obs.state, obs.state);
        let m_only = obs
            .rk4(&inputs, 3, &mut x_only)
            .expect("dormant far from the centres");
        let m_full = obs.rk4(&inputs, dim, &mut full).unwrap();
        assert_eq!(x_only[..dim], full[..dim]);
        assert_eq!(m_only, m_full);
        let near = Observer::new(&cfg.rbf, BasisKind::Paper, VerticalState::default());
        let mut inputs = inputs;
        inputs.y = [[0.0; 3]; 4];
        let mut next = near.state;
        assert!(near.rk4(&inputs, 3, &mut next).is_none());
    }

    /// The quartic expansion of f̂, ĝ used by `rbf`'s forward model matches the Gaussians
    /// within its radius (error ~ ε⁵) and is exact at its centre.
    #[test]
    fn f_g_expansion_matches_the_basis_within_its_radius() {
        let cfg = EstimatorConfig::default();
        let mut obs = Observer::new(&cfg.rbf, BasisKind::Normalised, VerticalState::default());
        let n = obs.n;
        for j in 0..n {
            obs.state[3 + j] = 0.7 * j as f64 - 2.0;
            obs.state[3 + n + j] = 1.5 - 0.3 * j as f64;
        }
        for a in [-7.0, -2.3, 0.0, 0.4, 3.9] {
            let (ef, eg) = obs.f_g_expansion(a).unwrap();
            for eps in [
                -EXPANSION_RADIUS_M_S2,
                -0.03,
                0.0,
                0.05,
                EXPANSION_RADIUS_M_S2,
            ] {
                let (f, g) = obs.f_g(&[0.0, 0.0, a + eps]);
                let poly = |c: &[f64; 5]| (0..5).map(|m| c[m] * eps.powi(m as i32)).sum::<f64>();
                let tol = 1e-6 * (1.0 + f.abs() + g.abs());
                assert!(
                    (poly(&ef) - f).abs() < tol,
                    "a {a} eps {eps}: {} vs {f}",
                    poly(&ef)
                );
                assert!(
                    (poly(&eg) - g).abs() < tol,
                    "a {a} eps {eps}: {} vs {g}",
                    poly(&eg)
                );
            }
        }
        let paper = Observer::new(&cfg.rbf, BasisKind::Paper, VerticalState::default());
        assert!(paper.f_g_expansion(0.0).is_none());
    }

    /// Observer fed an exact plant a_y' = f + g u: it tracks, and the learned f̂ + ĝ u follows.
    #[test]
    fn observer_tracks_a_known_plant() {
        let cfg = EstimatorConfig::default();
        let mut obs = Observer::new(&cfg.rbf, BasisKind::Normalised, VerticalState::default());
        let (dt, mut x) = (0.001, [0.0f64; 3]);
        let u = |t: f64| 2.0 * (0.5 * t).sin();
        let mut worst: f64 = 0.0;
        for k in 0..20_000 {
            let t = k as f64 * dt;
            let rate = 2.0 * (u(t) - x[2]);
            let next = [x[0] + dt * x[1], x[1] + dt * x[2], x[2] + dt * rate];
            obs.step(dt, &x, &next, |h| u(t + h));
            x = next;
            if t > 10.0 {
                worst = worst.max((obs.state[2] - x[2]).abs());
            }
        }
        assert!(worst < 0.01, "{worst}");
    }

    /// First-order plant a' = 2 (u − a), 1 ms steps, constant delay: (a_y RMS over the second
    /// half, mean a_y error) of a predictor built from `cfg`.
    fn run_first_order(cfg: &EstimatorConfig, kind: PredictorKind, delay_s: f64) -> (f64, f64) {
        let mut p = super::super::build(kind, cfg, VerticalState::default(), 0.6).unwrap();
        let dt = 0.001;
        let steps = 40_000;
        let lag = (delay_s / dt).round() as usize;
        let mut x = VerticalState::default();
        let mut history = Vec::with_capacity(steps);
        let (mut sq, mut sum) = (0.0, 0.0);
        for k in 0..steps {
            let t = k as f64 * dt;
            let u = 2.0 * (0.5 * t).sin() + 1.0;
            history.push(x);
            let s = k.saturating_sub(lag);
            p.on_command(t, u);
            p.on_sample(s as f64 * dt, history[s]);
            p.on_truth(t, x);
            let e = p.predict(t).accel_m_s2 - x.accel_m_s2;
            if k > steps / 2 {
                sq += e * e;
                sum += e;
            }
            let rate = 2.0 * (u - x.accel_m_s2);
            x.altitude_m += dt * x.climb_m_s + dt * dt / 2.0 * x.accel_m_s2;
            x.climb_m_s += dt * x.accel_m_s2 + dt * dt / 2.0 * rate;
            x.accel_m_s2 += dt * rate;
        }
        let n = (steps - steps / 2 - 1) as f64;
        ((sq / n).sqrt(), sum / n)
    }

    /// SPEC 4 trap: sign(ỹ) sampled at the step start and reused in the forward model throws
    /// the prediction off by up to (D1 + D2)·τ; the boundary layer does not.
    #[test]
    fn sampled_sign_biases_the_forward_prediction_and_the_boundary_layer_does_not() {
        let mut cfg = EstimatorConfig::default();
        let (rms_layer, bias_layer) = run_first_order(&cfg, PredictorKind::Rbf, 0.4);
        cfg.rbf.sign_mode = SignMode::Sampled;
        let (rms_sampled, _) = run_first_order(&cfg, PredictorKind::Rbf, 0.4);
        let (rms_none, _) = run_first_order(&cfg, PredictorKind::None, 0.4);
        assert!(
            rms_sampled > 2.0 * rms_layer,
            "sampled {rms_sampled} vs layer {rms_layer}"
        );
        // The sampled sign flips every step: the forward model carries ±(D1 + D2) over τ.
        assert!(
            rms_sampled > 0.25 * (cfg.rbf.d1 + cfg.rbf.d2) * 0.4,
            "{rms_sampled}"
        );
        assert!(bias_layer.abs() < 0.05, "{bias_layer}");
        assert!(
            rms_layer < rms_none,
            "boundary layer {rms_layer} vs none {rms_none}"
        );
    }

    /// The non-causal `paper` form (observer on the undelayed y) converges: near-zero errors.
    #[test]
    fn paper_predictor_errors_converge_to_near_zero() {
        let cfg = EstimatorConfig::default();
        let (rms_paper, _) = run_first_order(&cfg, PredictorKind::Paper, 0.4);
        let (rms_none, _) = run_first_order(&cfg, PredictorKind::None, 0.4);
        assert!(
            rms_paper < 0.03 * rms_none,
            "paper {rms_paper} vs none {rms_none}"
        );
    }
}
