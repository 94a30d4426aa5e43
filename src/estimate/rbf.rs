//! The paper's adaptive RBF neural-network observer (Eqs. 24, 33, 34) and the two predictors
//! built on it: the causal `rbf` (observer on the delayed stream, learned model integrated over
//! the delay window, Eq. 36's K correction from delayed data) and the non-causal `paper` (Eq. 36).

use std::collections::VecDeque;

use super::baseline::{MAX_FILTER_GAP_S, Received};
use super::config::{BasisKind, EstimatorConfig, RbfConfig, SignMode};
use super::history::TimeCursor;
use super::stream::{
    AnswerGrid, CommandCursor, from_array, lerp_state, steps_of_at_most, to_array,
};
use super::{Predictor, PredictorDiagnostics, PredictorKind, VerticalState};

/// Below this, a basis counts as inactive (every Gaussian has underflowed).
pub(crate) const INACTIVE_BASIS_THRESHOLD: f64 = 1e-12;

/// Gaussian basis Φ_j(ξ) = exp(−‖ξ − η_j‖² / (2σ²)) (Eq. 6).
#[derive(Debug, Clone)]
pub(crate) struct Basis {
    kind: BasisKind,
    centres: Vec<[f64; 3]>,
    inv_two_sigma2: f64,
    /// The a_y coordinate of each centre, padded with the last one (fixed-size stage loops).
    centre_a: [f64; MAX_NEURONS],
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
        let last_a = centres.last().map_or(0.0, |c| c[2]);
        let centre_a = std::array::from_fn(|j| centres.get(j).map_or(last_a, |c| c[2]));
        Self {
            kind,
            centres,
            inv_two_sigma2,
            centre_a,
        }
    }

    pub(crate) fn len(&self) -> usize {
        self.centres.len()
    }

    pub(crate) fn eval(&self, x: &[f64; 3], out: &mut [f64]) {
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
        // Only the Gaussians that do not underflow (the paper's centres lie thousands of
        // metres apart: one at most; far from them none), listed first so that no exp is
        // computed for the others (a per-neuron branch may be compiled into an unconditional
        // exp). A NaN point has none (as far from every centre).
        let (mut args, mut live, mut count) = ([0.0; MAX_NEURONS], [0; MAX_NEURONS], 0);
        for (j, ((a, c), o)) in args
            .iter_mut()
            .zip(&self.centres)
            .zip(out.iter_mut())
            .enumerate()
        {
            *a = -self.distance2(x, c) * self.inv_two_sigma2;
            *o = 0.0;
            live[count] = j;
            count += usize::from(*a >= EXP_UNDERFLOW_ARG);
        }
        for &j in &live[..count] {
            out[j] = args[j].exp();
        }
    }

    /// The distance from `x` to the nearest centre (in the basis's own metric).
    fn nearest_centre_distance(&self, x: &[f64; 3]) -> f64 {
        self.centres
            .iter()
            .map(|c| self.distance2(x, c))
            // (NaN is passed over as by f64::min, without its extra instructions)
            .fold(f64::INFINITY, |m, d| if d < m { d } else { m })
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

    /// True when the Gaussians can all underflow in flight (the paper's 3-D basis).
    fn can_underflow(&self) -> bool {
        self.kind == BasisKind::Paper
    }

    pub(crate) fn peak_activation(&self, x: &VerticalState) -> f64 {
        let mut phi = vec![0.0; self.len()];
        self.eval(&to_array(x), &mut phi);
        phi.into_iter().fold(0.0, f64::max)
    }
}

/// Most neurons any configured basis may have (fixed-size state for RK4).
const MAX_NEURONS: usize = 16;

/// The network part of the observer state: the weights W1, W2 of Eq. 34 and the filtered
/// regressor Φ̄, one entry per neuron; entries past the basis's neuron count stay exactly 0.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Network<const N: usize> {
    w1: [f64; N],
    w2: [f64; N],
    filtered: [f64; N],
}

impl<const N: usize> Network<N> {
    const ZERO: Self = Self {
        w1: [0.0; N],
        w2: [0.0; N],
        filtered: [0.0; N],
    };

    /// The first N entries of a larger network.
    fn head<const M: usize>(big: &Network<M>) -> Self {
        Self {
            w1: std::array::from_fn(|j| big.w1[j]),
            w2: std::array::from_fn(|j| big.w2[j]),
            filtered: std::array::from_fn(|j| big.filtered[j]),
        }
    }

    fn store_into<const M: usize>(&self, big: &mut Network<M>) {
        big.w1[..N].copy_from_slice(&self.w1);
        big.w2[..N].copy_from_slice(&self.w2);
        big.filtered[..N].copy_from_slice(&self.filtered);
    }

    /// self + step · k, entry by entry.
    fn plus(&self, step: f64, k: &Self) -> Self {
        Self {
            w1: std::array::from_fn(|j| self.w1[j] + step * k.w1[j]),
            w2: std::array::from_fn(|j| self.w2[j] + step * k.w2[j]),
            filtered: std::array::from_fn(|j| self.filtered[j] + step * k.filtered[j]),
        }
    }

    /// self += factor · k, entry by entry.
    fn add_scaled(&mut self, factor: f64, k: &Self) {
        for j in 0..N {
            self.w1[j] += factor * k.w1[j];
            self.w2[j] += factor * k.w2[j];
            self.filtered[j] += factor * k.filtered[j];
        }
    }

    /// (every entry finite, every entry 0) of the first `n` neurons, without branches.
    fn finite_and_zero(&self, n: usize) -> (bool, bool) {
        let (mut finite, mut zero) = (true, true);
        for j in 0..n.min(N) {
            let (a, b, c) = (self.w1[j], self.w2[j], self.filtered[j]);
            finite &= a.is_finite() & b.is_finite() & c.is_finite();
            zero &= (a == 0.0) & (b == 0.0) & (c == 0.0);
        }
        (finite, zero)
    }
}

/// Σ a_j b_j, summed in four interleaved partial sums (a shorter dependency chain).
fn dot<const N: usize>(a: &[f64; N], b: &[f64; N]) -> f64 {
    let mut partial = [0.0; 4];
    for j in 0..N {
        partial[j % 4] += a[j] * b[j];
    }
    (partial[0] + partial[1]) + (partial[2] + partial[3])
}

/// The L1 distance, an upper bound of the Euclidean one (no square root).
fn l1_distance(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    (a[0] - b[0]).abs() + (a[1] - b[1]).abs() + (a[2] - b[2]).abs()
}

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
    /// x̂ of Eq. 24.
    x: [f64; 3],
    net: Network<MAX_NEURONS>,
    /// Every entry of `net` is 0: with every Gaussian 0 it stays so (a dormant network).
    net_zero: bool,
    /// A point and its distance to the nearest centre, for a basis that underflows: less the
    /// distance moved since, a lower bound of the nearest-centre distance.
    far_ball: Option<([f64; 3], f64)>,
    /// The step without the basis while every Gaussian is 0 (off: the full step always, for
    /// the tests).
    fast_paths: bool,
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

/// What one observer step integrates with: per RK4 stage the measurement, and the sampled
/// sliding weight of the trap mode.
struct StepInputs {
    h: f64,
    y: [[f64; 3]; 4],
    fixed: Option<f64>,
}

/// A step's outcome: x̂ and the network after it, each stage's −v1 − v2 and ỹ.
type NetworkStep<const N: usize> = ([f64; 3], Network<N>, [f64; 4], [f64; 4]);

/// Smoothing time of the sliding term handed to the forward model.
const SLIDING_SMOOTHING_S: f64 = 0.1;

/// RK4's 1/6 (a multiplication where a division would wait on the dependency chain).
const SIXTH: f64 = 1.0 / 6.0;

/// RK4 stages 2–4 start this many steps h from the step start along the previous derivative.
const STAGE_OFFSET: [f64; 3] = [0.5, 0.5, 1.0];

/// A far point's nearest-centre bound is renewed when this close to the underflow distance
/// (in the basis's own metric; an RK4 stage moves far less).
const FAR_BALL_SLACK: f64 = 1.0;

/// x̂' of Eq. 24 at `x` with the measurement `y`, f̂ + ĝ u and the sliding weight (`fixed`: the
/// trap's sampled one); returns it with −v1 − v2 (Eq. 33) and the scalar ỹ of Eqs. 33–34
/// (the a_y channel).
fn x_derivative(
    c: &RbfConfig,
    x: &[f64; 3],
    y: &[f64; 3],
    f_g_u: f64,
    fixed: Option<f64>,
) -> ([f64; 3], f64, f64) {
    let y_err = y[2] - x[2];
    let sl = fixed.unwrap_or_else(|| sliding(c.sign_mode, y_err, c.boundary_layer));
    let minus_v = (c.d1 + c.d2) * sl;
    let d = [
        x[1] + c.gamma[0] * (y[0] - x[0]),
        x[2] + c.gamma[1] * (y[1] - x[1]),
        f_g_u + minus_v + c.gamma[2] * y_err,
    ];
    (d, minus_v, y_err)
}

/// The network's derivative (Eq. 34, the regressor filtered by L⁻¹(s) = 1/(s + p)) given the
/// basis `phi` at the stage, ỹ and the command.
fn network_derivative<const N: usize>(
    c: &RbfConfig,
    net: &Network<N>,
    phi: &[f64; N],
    y_err: f64,
    u: f64,
) -> Network<N> {
    let (leak1, leak2) = (c.kappa * c.f1 * y_err.abs(), c.kappa * c.f2 * y_err.abs());
    let (gain1, gain2) = (c.f1 * y_err, c.f2 * y_err * u);
    let pole = c.regressor_filter_pole;
    Network {
        w1: std::array::from_fn(|j| gain1 * net.filtered[j] - leak1 * net.w1[j]),
        w2: std::array::from_fn(|j| gain2 * net.filtered[j] - leak2 * net.w2[j]),
        filtered: std::array::from_fn(|j| -pole * net.filtered[j] + phi[j]),
    }
}

impl Observer {
    pub(crate) fn new(cfg: &RbfConfig, basis: BasisKind, initial: VerticalState) -> Self {
        let basis = Basis::new(cfg, basis);
        let n = basis.len().min(MAX_NEURONS);
        Self {
            cfg: cfg.clone(),
            basis,
            n,
            x: to_array(&initial),
            net: Network::ZERO,
            net_zero: true,
            far_ball: None,
            fast_paths: true,
            sliding_step_avg: 0.0,
            sliding_smoothed: 0.0,
            sliding_sampled: 0.0,
            diagnosed_at: None,
            smoothing: (f64::NAN, 0.0),
        }
    }

    /// f̂(x) and ĝ(x) of Eq. 18 with the current weights.
    pub(crate) fn f_g(&self, x: &[f64; 3]) -> (f64, f64) {
        let mut phi = [0.0; MAX_NEURONS];
        self.basis.eval(x, &mut phi[..self.n]);
        (dot(&self.net.w1, &phi), dot(&self.net.w2, &phi))
    }

    /// f̂ and ĝ near a_y = `a` as quartic polynomials in ε = a_y − a (coefficients of ε⁰…ε⁴),
    /// for the basis on a_y alone (None for the paper's 3-D basis). With p_j = −2k (a − c_j),
    /// exp(−k (a + ε − c_j)²) = e_j exp(p_j ε − k ε²), expanded to ε⁴.
    fn f_g_expansion(&self, a: f64) -> Option<([f64; 5], [f64; 5])> {
        if self.basis.kind != BasisKind::Normalised {
            return None;
        }
        let n = self.n;
        let mut phi = [0.0; MAX_NEURONS];
        self.basis.eval(&[0.0, 0.0, a], &mut phi[..n]);
        let k = self.basis.inv_two_sigma2;
        let (mut f, mut g) = ([0.0; 5], [0.0; 5]);
        for j in 0..n {
            let p = -2.0 * k * (a - self.basis.centre_a[j]);
            let p2 = p * p;
            let terms = [
                1.0,
                p,
                (p2 - 2.0 * k) / 2.0,
                (p2 * p - 6.0 * k * p) / 6.0,
                (p2 * p2 - 12.0 * k * p2 + 12.0 * k * k) / 24.0,
            ];
            let (wf, wg) = (self.net.w1[j] * phi[j], self.net.w2[j] * phi[j]);
            for (m, t) in terms.iter().enumerate() {
                f[m] += wf * t;
                g[m] += wg * t;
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

    /// A lower bound of the distance from x̂ to the nearest centre, for a basis that can
    /// underflow (None otherwise): from the last point where it was computed, renewed there
    /// when the bound comes near the underflow distance.
    fn far_bound(&mut self) -> Option<f64> {
        if !self.basis.can_underflow() {
            return None;
        }
        if let Some((point, distance)) = self.far_ball {
            let bound = distance - l1_distance(&self.x, &point);
            if self.basis.zero_within(bound, FAR_BALL_SLACK) {
                return Some(bound);
            }
        }
        let distance = self.basis.nearest_centre_distance(&self.x);
        self.far_ball = Some((self.x, distance));
        Some(distance)
    }

    /// The RK4 step of x̂ alone while every Gaussian is 0 at every stage (`far`: a lower bound
    /// of the nearest-centre distance at x̂): f̂ + ĝ u is then 0 whatever the weights, so this
    /// is the full step's x̂ to the bit. None if a stage may come near a centre. Returns x̂
    /// after the step, each stage's −v1 − v2 and ỹ.
    fn rk4_dormant(&self, inp: &StepInputs, far: f64) -> Option<([f64; 3], [f64; 4], [f64; 4])> {
        if !self.basis.zero_within(far, 0.0) {
            return None;
        }
        let (c, h, x0) = (&self.cfg, inp.h, self.x);
        let (mut stage, mut sum, mut m, mut y_err) = (x0, [0.0; 3], [0.0; 4], [0.0; 4]);
        for i in 0..4 {
            // (0 is what f̂ + ĝ u sums to with every Gaussian 0)
            let (k, minus_v, err) = x_derivative(c, &stage, &inp.y[i], 0.0, inp.fixed);
            (m[i], y_err[i]) = (minus_v, err);
            // k1 + 2 k2 + 2 k3 + k4, summed in that order, as the formula reads
            if i == 0 {
                sum = k;
            } else {
                let factor = if i == 3 { 1.0 } else { 2.0 };
                for e in 0..3 {
                    sum[e] += factor * k[e];
                }
            }
            if i < 3 {
                let step = STAGE_OFFSET[i] * h;
                stage = std::array::from_fn(|e| x0[e] + step * k[e]);
                if !self.basis.zero_within(far, l1_distance(&stage, &x0)) {
                    return None;
                }
            }
        }
        Some((
            std::array::from_fn(|e| x0[e] + h * SIXTH * sum[e]),
            m,
            y_err,
        ))
    }

    /// The RK4 step of the network (Eq. 34) while every Gaussian is 0 at every stage, given
    /// each stage's ỹ and command: linear in each neuron's (w, φ̄) with the same coefficients
    /// for every neuron, so the step is w1 ↦ a1 w1 + b1 φ̄, w2 ↦ a2 w2 + b2 φ̄, φ̄ ↦ c φ̄ (the
    /// coefficients by RK4 on the unit vectors). Returns the network after the step.
    fn network_without_basis<const N: usize>(
        &self,
        h: f64,
        y_err: &[f64; 4],
        u: &[f64; 4],
    ) -> Network<N> {
        let c = &self.cfg;
        let pole = c.regressor_filter_pole;
        // One neuron's RK4 step on (w, φ̄) with gain g_i φ̄ − leak_i w, as the coefficients of
        // (w, φ̄) at the start: (a, b) of w after the step, c of φ̄.
        let coefficients = |gain: [f64; 4], leak: [f64; 4]| {
            let (w0, f0) = ([1.0, 0.0], [0.0, 1.0]);
            let (mut w, mut f, mut sum_w, mut sum_f) = (w0, f0, [0.0; 2], [0.0; 2]);
            for i in 0..4 {
                let kw: [f64; 2] = std::array::from_fn(|e| gain[i] * f[e] - leak[i] * w[e]);
                let kf: [f64; 2] = std::array::from_fn(|e| -pole * f[e]);
                let factor = match i {
                    0 | 3 => 1.0,
                    _ => 2.0,
                };
                for e in 0..2 {
                    sum_w[e] += factor * kw[e];
                    sum_f[e] += factor * kf[e];
                }
                if i < 3 {
                    let step = STAGE_OFFSET[i] * h;
                    w = std::array::from_fn(|e| w0[e] + step * kw[e]);
                    f = std::array::from_fn(|e| f0[e] + step * kf[e]);
                }
            }
            (
                w0[0] + h * SIXTH * sum_w[0],
                h * SIXTH * sum_w[1],
                f0[1] + h * SIXTH * sum_f[1],
            )
        };
        let leak = |f: f64| y_err.map(|e| c.kappa * f * e.abs());
        let (a1, b1, decay) = coefficients(y_err.map(|e| c.f1 * e), leak(c.f1));
        let gain2 = std::array::from_fn(|i| c.f2 * y_err[i] * u[i]);
        let (a2, b2, _) = coefficients(gain2, leak(c.f2));
        // (the entries past n are 0 and stay so)
        let net = Network::<N>::head(&self.net);
        Network {
            w1: std::array::from_fn(|j| a1 * net.w1[j] + b1 * net.filtered[j]),
            w2: std::array::from_fn(|j| a2 * net.w2[j] + b2 * net.filtered[j]),
            filtered: net.filtered.map(|f| decay * f),
        }
    }

    /// The RK4 step of x̂ and a network `net0` of N neurons, commands `u` per stage, the basis
    /// from `basis_at` (None: at x̂; else at a stage and the L1 distance it moved from x̂;
    /// returning None aborts the step). Returns the state after the step, each stage's
    /// −v1 − v2 and ỹ.
    fn rk4_network<const N: usize>(
        &self,
        inp: &StepInputs,
        u: &[f64; 4],
        net0: Network<N>,
        mut basis_at: impl FnMut(Option<(&[f64; 3], f64)>) -> Option<[f64; N]>,
    ) -> Option<NetworkStep<N>> {
        let (c, h, x0) = (&self.cfg, inp.h, self.x);
        let (mut xs, mut ns, mut phi) = (x0, net0, basis_at(None)?);
        let (mut sum_x, mut sum_net, mut m, mut errs) =
            ([0.0; 3], Network::ZERO, [0.0; 4], [0.0; 4]);
        for i in 0..4 {
            let f_g_u = dot(&ns.w1, &phi) + dot(&ns.w2, &phi) * u[i];
            let (kx, minus_v, y_err) = x_derivative(c, &xs, &inp.y[i], f_g_u, inp.fixed);
            let k_net = network_derivative(c, &ns, &phi, y_err, u[i]);
            (m[i], errs[i]) = (minus_v, y_err);
            if i == 0 {
                (sum_x, sum_net) = (kx, k_net);
            } else {
                let factor = if i == 3 { 1.0 } else { 2.0 };
                for e in 0..3 {
                    sum_x[e] += factor * kx[e];
                }
                sum_net.add_scaled(factor, &k_net);
            }
            if i < 3 {
                let step = STAGE_OFFSET[i] * h;
                xs = std::array::from_fn(|e| x0[e] + step * kx[e]);
                ns = net0.plus(step, &k_net);
                // (the L1 norm bounds the distance moved without a square root)
                phi = basis_at(Some((&xs, l1_distance(&xs, &x0))))?;
            }
        }
        let x = std::array::from_fn(|e| x0[e] + h * SIXTH * sum_x[e]);
        Some((x, net0.plus(h * SIXTH, &sum_net), m, errs))
    }

    /// The full RK4 step on x̂ and the first N neurons (N ≥ n; the rest stay 0), commands `u`
    /// per stage; `far` as for [`Observer::rk4_dormant`], if the basis can underflow. Returns
    /// the state after the step and each stage's −v1 − v2.
    fn rk4_full<const N: usize>(
        &self,
        inp: &StepInputs,
        u: &[f64; 4],
        far: Option<f64>,
    ) -> ([f64; 3], Network<N>, [f64; 4]) {
        let (x0, n) = (self.x, self.n.min(N));
        // Gaussians that are exactly 0 need no evaluation (a stage within `moved` of x̂).
        let zero_at = |moved: f64| far.is_some_and(|d| self.basis.zero_within(d, moved));
        let basis_at = |stage: Option<(&[f64; 3], f64)>| {
            let mut phi = [0.0; N];
            let (x, moved) = stage.unwrap_or((&x0, 0.0));
            if !zero_at(moved) {
                self.basis.eval(x, &mut phi[..n]);
            }
            Some(phi)
        };
        let net0 = Network::<N>::head(&self.net);
        // (never None: every stage is evaluated; NaN would leave the state as it is)
        let full = self.rk4_network(inp, u, net0, basis_at);
        full.map_or(([f64::NAN; 3], net0, [0.0; 4]), |(x, net, m, _)| {
            (x, net, m)
        })
    }

    /// Stores a step's state if it is finite.
    fn commit<const N: usize>(&mut self, x: [f64; 3], net: &Network<N>) {
        let (finite, zero) = net.finite_and_zero(self.n);
        if finite && x.iter().all(|v| v.is_finite()) {
            self.x = x;
            net.store_into(&mut self.net);
            self.net_zero = zero;
        }
    }

    /// The step on x̂ and the first N neurons (N ≥ n): without the basis while every Gaussian
    /// is 0 (a dormant network stays exactly 0: no command is read), else the full step.
    /// Returns each stage's −v1 − v2.
    fn step_sized<const N: usize>(
        &mut self,
        inputs: &StepInputs,
        far: Option<f64>,
        commands: &mut impl FnMut() -> [f64; 4],
    ) -> [f64; 4] {
        let basis_zero = match far {
            Some(far) if self.fast_paths => self.rk4_dormant(inputs, far),
            _ => None,
        };
        if let Some((x, m, y_err)) = basis_zero {
            if !self.net_zero {
                let net = self.network_without_basis::<N>(inputs.h, &y_err, &commands());
                self.commit(x, &net);
            } else if x.iter().all(|v| v.is_finite()) {
                self.x = x;
            }
            return m;
        }
        let u = commands();
        let (x, net, m) = self.rk4_full::<N>(inputs, &u, far);
        self.commit(x, &net);
        m
    }

    /// One RK4 step of length `h`; `y0`/`y1` the measurement at the step's ends (linear between),
    /// `u_at` the command at a time offset into the step (not read by a dormant network).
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
            .then(|| sliding(SignMode::Sampled, y0[2] - self.x[2], 1.0));
        let inputs = StepInputs {
            h,
            y: [*y0, y_mid, y_mid, *y1],
            fixed,
        };
        let far = self.far_bound();
        let mut commands = || {
            let (u0, u_mid) = (u_at(0.0), u_at(h / 2.0));
            [u0, u_mid, u_mid, u_at(h)]
        };
        // Sized for the configured neurons (7 by default), the rest 0.
        let m = if self.n <= 8 {
            self.step_sized::<8>(&inputs, far, &mut commands)
        } else {
            self.step_sized::<MAX_NEURONS>(&inputs, far, &mut commands)
        };
        let (m1, m2, m3, m4) = (m[0], m[1], m[2], m[3]);
        self.sliding_sampled = m1;
        self.sliding_step_avg = (m1 + 2.0 * m2 + 2.0 * m3 + m4) * SIXTH;
        // (h repeats up to the rounding of the step's end times)
        if (self.smoothing.0 - h).abs() > 1e-9 * h || self.smoothing.0.is_nan() {
            self.smoothing = (h, 1.0 - (-h / SLIDING_SMOOTHING_S).exp());
        }
        let w = self.smoothing.1;
        self.sliding_smoothed += w * (self.sliding_step_avg - self.sliding_smoothed);
        self.diagnosed_at = Some(self.x);
    }

    pub(crate) fn diagnostics(&self) -> PredictorDiagnostics {
        let (f_hat, g_hat) = self.diagnosed_at.map_or((0.0, 0.0), |x| self.f_g(&x));
        PredictorDiagnostics {
            f_hat,
            g_hat,
            ..PredictorDiagnostics::default()
        }
    }
}

/// How far a_y may move from the point f̂, ĝ were expanded about in the forward model.
const EXPANSION_RADIUS_M_S2: f64 = 0.1;

/// Forecast steps whose command means are read ahead at once.
const FORECAST_CHUNK: usize = 64;

/// One forward-model step inside the expansion radius of f̂, ĝ about `a_ref`, as the map
/// e ↦ e + h (f̂ + ĝ u − v̄)(a_ref + e): a quartic in e whose coefficients are affine in the
/// step's command, h (and v̄, and the 1 of e) folded in. The step-to-step dependency is then
/// one polynomial; the coefficients hang off it.
struct ForwardQuartic {
    a_ref: f64,
    /// e ↦ Σ (base_m + per_u_m u) e^m.
    base: [f64; 5],
    per_u: [f64; 5],
}

impl ForwardQuartic {
    /// f̂, ĝ expanded about `a_ref` (their ε⁰…ε⁴ coefficients), step `h`, sliding slope `sliding`.
    fn new(a_ref: f64, f: &[f64; 5], g: &[f64; 5], h: f64, sliding: f64) -> Self {
        let mut base: [f64; 5] = std::array::from_fn(|m| h * f[m]);
        base[0] += h * sliding;
        base[1] += 1.0;
        Self {
            a_ref,
            base,
            per_u: std::array::from_fn(|m| h * g[m]),
        }
    }

    /// e after one step from `e` with the step's mean command `u` (Estrin's form).
    fn step(&self, e: f64, u: f64) -> f64 {
        let d: [f64; 5] = std::array::from_fn(|m| self.base[m] + self.per_u[m] * u);
        let e2 = e * e;
        ((d[0] + d[1] * e) + e2 * (d[2] + d[3] * e)) + (e2 * e2) * d[4]
    }
}

/// `rbf`: the observer runs on the delayed stream with time-aligned commands; the prediction
/// integrates its learned model a_y' = f̂ + ĝ u − v̄ from the newest sample over the delay
/// window, plus the K correction of Eq. 36 computed from delayed data only.
pub(crate) struct CausalRbf {
    received: Received,
    observer: Observer,
    observed_until: Option<(f64, VerticalState)>,
    /// Where the observer's last command lookup was (its next one is just after).
    command_hint: TimeCursor,
    k: [f64; 3],
    obs_step_s: f64,
    step_s: f64,
    initial: VerticalState,
    /// The K correction (integrated) and the predictor's own outputs, for x̂(t − τ): both on
    /// the instants of its answer grid, not at the queries (an answer does not depend on
    /// which were asked before).
    correction: [f64; 3],
    outputs: VecDeque<(f64, VerticalState)>,
    output_cursor: TimeCursor,
    answer_grid: AnswerGrid,
    keep_s: f64,
}

impl CausalRbf {
    pub(crate) fn new(cfg: &EstimatorConfig, initial: VerticalState, keep_s: f64) -> Self {
        Self {
            received: Received::new(keep_s),
            observer: Observer::new(&cfg.rbf, cfg.rbf.basis, initial),
            observed_until: None,
            command_hint: TimeCursor::new(),
            k: cfg.rbf.k,
            obs_step_s: cfg.rbf.observer_step_s,
            step_s: cfg.integration_step_s,
            initial,
            correction: [0.0; 3],
            outputs: VecDeque::new(),
            output_cursor: TimeCursor::new(),
            answer_grid: AnswerGrid::default(),
            keep_s,
        }
    }

    /// The output at `t_s` of the answer grid: Eq. 36's K (ȳ − x̂(t − τ)) integrated up to
    /// it, with x̂ the predictor's own earlier output for the newest sample's time.
    fn answer_itself(&mut self, t_s: f64) {
        let Some((s, sample)) = self.received.samples.newest() else {
            return;
        };
        let now_s = self.received.horizon_end(s, t_s);
        let t_last = self.outputs.back().map(|&(t, _)| t);
        if let (Some(past), Some(t_last)) = (self.output_at(s), t_last) {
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
        let out = self.corrected(s, &sample, now_s);
        if self.outputs.back().is_none_or(|&(t, _)| now_s > t) {
            self.outputs.push_back((now_s, out));
        }
        while self
            .outputs
            .front()
            .is_some_and(|&(t, _)| now_s - t > self.keep_s)
        {
            self.outputs.pop_front();
            self.output_cursor.dropped_front(1);
        }
    }

    /// The forward forecast from the sample `sample` at `s` to `now_s`, plus the correction.
    fn corrected(&mut self, s: f64, sample: &VerticalState, now_s: f64) -> VerticalState {
        let forward = from_array(&self.forecast(s, sample, now_s));
        VerticalState {
            altitude_m: forward.altitude_m + self.correction[0],
            climb_m_s: forward.climb_m_s + self.correction[1],
            accel_m_s2: forward.accel_m_s2 + self.correction[2],
        }
    }

    /// The predictor's own output for time `t_s` (linear between outputs, the newest after
    /// them), None before them.
    fn output_at(&mut self, t_s: f64) -> Option<VerticalState> {
        let (t_first, _) = *self.outputs.front()?;
        if t_s < t_first {
            return None;
        }
        let i = self.output_cursor.count_at_or_before(&self.outputs, t_s);
        if i >= self.outputs.len() {
            return self.outputs.back().map(|&(_, x)| x);
        }
        let (t0, x0) = self.outputs[i - 1];
        let (t1, x1) = self.outputs[i];
        Some(lerp_state(&x0, &x1, (t_s - t0) / (t1 - t0)))
    }

    /// The learned a_y' = f̂(x) + ĝ(x) u − v̄ integrated from the newest sample (`start` at
    /// `s`) to `now_s` in equal steps of at most the integration step, f̂ and ĝ at each step's
    /// start (they vary slowly; a quarter of the Gaussians of RK4), exact kinematics within
    /// the step, u each step's mean command.
    fn forecast(&self, s: f64, start: &VerticalState, now_s: f64) -> [f64; 3] {
        let obs = &self.observer;
        let sliding = obs.forward_sliding();
        let span = now_s - s;
        let n = steps_of_at_most(span, self.step_s);
        let h = span / n;
        let (h_2, h2_2, h2_6) = (h / 2.0, h * h / 2.0, h * h / 6.0);
        let mut x = to_array(start);
        let mut walker = self.received.commands.walker(s);
        // f̂, ĝ from their quartic expansion about a reference a_y, renewed when a_y leaves
        // its radius (error ~(|p| ε)⁵/120 relative: below 1e-6 at ε ≤ 0.1 m/s²); inside it a_y
        // is carried as a_ref + e.
        let mut quartic: Option<ForwardQuartic> = None;
        let mut e: f64 = 0.0;
        // The step means first, a chunk at a time: the integration loop then makes no calls
        // (a call would spill its state to memory every step).
        let mut means = [0.0; FORECAST_CHUNK];
        let mut left = n as usize;
        while left > 0 {
            let chunk = left.min(FORECAST_CHUNK);
            left -= chunk;
            walker.fill_means(h, &mut means[..chunk]);
            let mut j = 0;
            while j < chunk {
                if quartic.is_none() || e.abs() > EXPANSION_RADIUS_M_S2 || e.is_nan() {
                    quartic = obs
                        .f_g_expansion(x[2])
                        .map(|(f, g)| ForwardQuartic::new(x[2], &f, &g, h, sliding));
                    e = 0.0;
                }
                // H and V_y over a step with a_y's increment (jerk · h) known.
                let kinematics = |x: &mut [f64; 3], increment: f64| {
                    x[0] += x[1] * h + x[2] * h2_2 + increment * h2_6;
                    x[1] += x[2] * h + increment * h_2;
                };
                let Some(q) = &quartic else {
                    // A basis without the expansion: f̂, ĝ evaluated at every step.
                    let (f, g) = obs.f_g(&x);
                    let increment = (f + g * means[j] + sliding) * h;
                    kinematics(&mut x, increment);
                    x[2] += increment;
                    j += 1;
                    continue;
                };
                // Steps inside the radius, with no call: the state stays in registers.
                while j < chunk {
                    let next = q.step(e, means[j]);
                    let increment = next - e;
                    e = next;
                    kinematics(&mut x, increment);
                    x[2] = q.a_ref + e;
                    j += 1;
                    if e.abs() > EXPANSION_RADIUS_M_S2 || e.is_nan() {
                        break;
                    }
                }
            }
        }
        x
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
                self.observer.x = to_array(&sample);
            }
            self.observed_until = Some((sample_time_s, sample));
            return;
        };
        // Observer in sample time: y linear between samples, u aligned with the sample times.
        let span = sample_time_s - t0;
        let n = steps_of_at_most(span, self.obs_step_s) as usize;
        let h = span / n as f64;
        let (a0, a1) = (to_array(&y0), to_array(&sample));
        let lerp = |w: f64| {
            [
                a0[0] + w * (a1[0] - a0[0]),
                a0[1] + w * (a1[1] - a0[1]),
                a0[2] + w * (a1[2] - a0[2]),
            ]
        };
        let mut commands = CommandCursor::resume(&self.received.commands, self.command_hint);
        let mut y_start = lerp(0.0);
        for i in 0..n {
            let y_end = lerp((i + 1) as f64 / n as f64);
            let t_start = t0 + i as f64 * h;
            self.observer
                .step(h, &y_start, &y_end, |dt| commands.at(t_start + dt));
            y_start = y_end;
        }
        self.command_hint = commands.hint();
        self.observed_until = Some((sample_time_s, sample));
    }

    fn advance(&mut self, now_s: f64) {
        while let Some(t_s) = self.answer_grid.take_due(now_s) {
            self.answer_itself(t_s);
        }
    }

    fn predict(&mut self, now_s: f64) -> VerticalState {
        self.advance(now_s);
        let Some((s, sample)) = self.received.samples.newest() else {
            return self.initial;
        };
        let now_s = self.received.horizon_end(s, now_s);
        self.corrected(s, &sample, now_s)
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
    /// Where the observer's last command lookup was.
    command_hint: TimeCursor,
    state: [f64; 3],
    initial: VerticalState,
    truth: Option<(f64, VerticalState)>,
    newest_sample: Option<(f64, VerticalState)>,
    history: StateHistory,
    cfg: RbfConfig,
    keep_s: f64,
}

/// The predictor's past states, oldest first, read at the (mostly increasing) sample times.
struct StateHistory {
    states: VecDeque<(f64, [f64; 3])>,
    cursor: TimeCursor,
}

impl StateHistory {
    /// The state at `t_s`, linear between entries; `current` after them, before them the
    /// first (or `initial` for a history that starts at 0: the pre-history).
    fn at(&mut self, t_s: f64, current: [f64; 3], initial: &VerticalState) -> [f64; 3] {
        let Some(&(t_first, x_first)) = self.states.front() else {
            return current;
        };
        if t_s <= t_first {
            return if t_first <= 1e-12 {
                to_array(initial)
            } else {
                x_first
            };
        }
        let i = self.cursor.count_at_or_before(&self.states, t_s);
        if i >= self.states.len() {
            return current;
        }
        let (t0, x0) = self.states[i - 1];
        let (t1, x1) = self.states[i];
        let w = (t_s - t0) / (t1 - t0);
        [
            x0[0] + w * (x1[0] - x0[0]),
            x0[1] + w * (x1[1] - x0[1]),
            x0[2] + w * (x1[2] - x0[2]),
        ]
    }

    /// Drops the entries more than `keep_s` before `t_s`.
    fn forget_before(&mut self, t_s: f64, keep_s: f64) {
        while self.states.front().is_some_and(|&(t, _)| t_s - t > keep_s) {
            self.states.pop_front();
            self.cursor.dropped_front(1);
        }
    }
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
            command_hint: TimeCursor::new(),
            state: to_array(&initial),
            initial,
            truth: None,
            newest_sample: None,
            history: StateHistory {
                states: VecDeque::new(),
                cursor: TimeCursor::new(),
            },
            keep_s: 5.0,
            cfg: rbf,
        }
    }

    fn advance(&mut self, t0: f64, y0: VerticalState, t1: f64, y1: VerticalState) {
        let span = t1 - t0;
        let n = steps_of_at_most(span, self.cfg.observer_step_s) as usize;
        let h = span / n as f64;
        let (a0, a1) = (to_array(&y0), to_array(&y1));
        let lerp = |w: f64| {
            [
                a0[0] + w * (a1[0] - a0[0]),
                a0[1] + w * (a1[1] - a0[1]),
                a0[2] + w * (a1[2] - a0[2]),
            ]
        };
        let mut commands = CommandCursor::resume(&self.commands, self.command_hint);
        let (h2_2, h3_6, inv_h) = (h * h / 2.0, h.powi(3) * SIXTH, 1.0 / h);
        let mut ys = lerp(0.0);
        for i in 0..n {
            let ts = t0 + i as f64 * h;
            let ye = lerp((i + 1) as f64 / n as f64);
            // K (ȳ − x̂(t − τ)) held over the step (Eq. 36).
            let k = match self.newest_sample {
                Some((s, bar)) => {
                    let past = self.history.at(s, self.state, &self.initial);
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
            let before = self.observer.x[2];
            self.observer.step(h, &ys, &ye, |dt| commands.at(ts + dt));
            let chi = (self.observer.x[2] - before) * inv_h;
            // Exact over the step: a_y moves linearly with slope χ̂ + K3 (…).
            let x = self.state;
            let jerk = chi + k[2];
            let next = [
                x[0] + (x[1] + k[0]) * h + (x[2] + k[1]) * h2_2 + jerk * h3_6,
                x[1] + (x[2] + k[1]) * h + jerk * h2_2,
                x[2] + jerk * h,
            ];
            if next.iter().all(|v| v.is_finite()) {
                self.state = next;
            }
            self.history.states.push_back((ts + h, self.state));
            ys = ye;
        }
        self.command_hint = commands.hint();
        self.history.forget_before(t1, self.keep_s);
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
                self.history.states.push_back((t_s, self.state));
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

    fn step_inputs(y: [[f64; 3]; 4]) -> StepInputs {
        StepInputs {
            h: 0.001,
            y,
            fixed: None,
        }
    }

    /// The x̂-only step of a dormant network (zero weights, every Gaussian 0: the paper's
    /// basis at 8000 m) equals the full step bit for bit; near the centres it is refused.
    #[test]
    fn dormant_network_step_equals_the_full_step() {
        let cfg = EstimatorConfig::default();
        let inputs = step_inputs([
            [8000.2, 0.4, 0.3],
            [8000.2, 0.4, 0.35],
            [8000.2, 0.4, 0.35],
            [8000.3, 0.4, 0.4],
        ]);
        let u = [1.0, 1.1, 1.1, 1.2];
        let far = VerticalState {
            altitude_m: 8000.0,
            climb_m_s: 0.5,
            accel_m_s2: 0.1,
        };
        let mut obs = Observer::new(&cfg.rbf, BasisKind::Paper, far);
        let bound = obs.far_bound().expect("the paper basis underflows");
        let (x_only, m_only, _) = obs
            .rk4_dormant(&inputs, bound)
            .expect("dormant far from the centres");
        let (x_full, net, m_full) = obs.rk4_full::<8>(&inputs, &u, Some(bound));
        let (x_general, _, m_general) = obs.rk4_full::<8>(&inputs, &u, None);
        assert_eq!(x_only, x_full);
        assert_eq!(x_only, x_general);
        assert_eq!(net, Network::ZERO);
        assert_eq!(m_only, m_full);
        assert_eq!(m_only, m_general);
        let mut near = Observer::new(&cfg.rbf, BasisKind::Paper, VerticalState::default());
        let bound = near.far_bound().unwrap();
        assert!(
            near.rk4_dormant(&step_inputs([[0.0; 3]; 4]), bound)
                .is_none()
        );
    }

    /// The full step sized for 8 neurons equals the one sized for 16 (padding stays 0).
    #[test]
    fn full_step_does_not_depend_on_its_padding() {
        let cfg = EstimatorConfig::default();
        let mut obs = Observer::new(&cfg.rbf, BasisKind::Normalised, VerticalState::default());
        for j in 0..obs.n {
            obs.net.w1[j] = 0.3 * j as f64 - 1.0;
            obs.net.w2[j] = 0.8 - 0.1 * j as f64;
            obs.net.filtered[j] = 0.05 * j as f64;
        }
        let inputs = step_inputs([
            [1.0, 0.2, 0.4],
            [1.0, 0.2, 0.45],
            [1.0, 0.2, 0.45],
            [1.0, 0.2, 0.5],
        ]);
        let u = [0.7, 0.8, 0.8, 0.9];
        let (x8, net8, m8) = obs.rk4_full::<8>(&inputs, &u, None);
        let (x16, net16, m16) = obs.rk4_full::<MAX_NEURONS>(&inputs, &u, None);
        assert_eq!(x8, x16);
        assert_eq!(m8, m16);
        assert_eq!(Network::<8>::head(&net16), net8);
        assert!(
            [&net16.w1, &net16.w2, &net16.filtered]
                .iter()
                .all(|a| a[8..].iter().all(|&v| v == 0.0))
        );
        assert!(net8.w1.iter().any(|&w| w != obs.net.w1[0]));
    }

    /// The quartic expansion of f̂, ĝ used by `rbf`'s forward model matches the Gaussians
    /// within its radius (error ~ ε⁵) and is exact at its centre.
    #[test]
    fn f_g_expansion_matches_the_basis_within_its_radius() {
        let cfg = EstimatorConfig::default();
        let mut obs = Observer::new(&cfg.rbf, BasisKind::Normalised, VerticalState::default());
        let n = obs.n;
        for j in 0..n {
            obs.net.w1[j] = 0.7 * j as f64 - 2.0;
            obs.net.w2[j] = 1.5 - 0.3 * j as f64;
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

    /// A synthetic flight past a centre of the paper's basis: H descends through
    /// 7400 → 5900 m at 60 m/s (the Gaussians underflow, then not, then again), a_y a slow
    /// sine; command u(t) = a_y(t + 0.3 s).
    fn flight_past_a_centre(t: f64) -> (VerticalState, f64) {
        let a = |t: f64| 0.5 * (0.8 * t).sin();
        let x = VerticalState {
            altitude_m: 7400.0 - 60.0 * t + 0.5 / 0.64 * (0.8 * t).sin() - 0.5 / 0.8 * t,
            climb_m_s: -60.0 - 0.5 / 0.8 * (0.8 * t).cos() + 0.5 / 0.8,
            accel_m_s2: a(t),
        };
        (x, a(t + 0.3) + 0.2)
    }

    fn assert_close(a: &VerticalState, b: &VerticalState, what: &str) {
        for (p, q) in to_array(a).iter().zip(&to_array(b)) {
            assert!(
                (p - q).abs() <= 1e-12 * q.abs().max(1.0),
                "{what}: {a:?} vs {b:?}"
            );
        }
    }

    /// `paper` with the steps for Gaussians that are all 0 (x̂ alone while the network is
    /// dormant, then the network's linear decay once awake) equals the full step on a flight
    /// that wakes the network and leaves the centres again, with a 0.4 s gap in the truth.
    #[test]
    fn paper_steps_without_the_basis_equal_the_full_step_through_the_transitions() {
        let cfg = EstimatorConfig::default();
        let (start, _) = flight_past_a_centre(0.0);
        let mut fast = PaperPredictor::new(&cfg, start);
        let mut general = PaperPredictor::new(&cfg, start);
        general.observer.fast_paths = false;
        let (mut woke_at, mut slept_at) = (None, None);
        for k in 0..25_000 {
            let t = k as f64 * 0.001;
            let (x, u) = flight_past_a_centre(t);
            let (sample, _) = flight_past_a_centre((t - 0.3).max(0.0));
            for p in [&mut fast, &mut general] {
                p.on_command(t, u);
                p.on_sample((t - 0.3).max(0.0), sample);
                if !(9000..9400).contains(&k) {
                    p.on_truth(t, x);
                }
            }
            assert_close(&fast.predict(t), &general.predict(t), &format!("t {t}"));
            let obs = &fast.observer;
            let far = obs.basis.nearest_centre_distance(&obs.x);
            if woke_at.is_none() && !obs.net_zero {
                woke_at = Some(t);
            }
            if woke_at.is_some() && slept_at.is_none() && obs.basis.zero_within(far, 1.0) {
                slept_at = Some(t);
            }
        }
        let (woke_at, slept_at) = (woke_at.expect("wakes"), slept_at.expect("sleeps"));
        assert!(1.0 < woke_at && woke_at + 5.0 < slept_at && slept_at < 24.0);
        let (a, b) = (&fast.observer.net, &general.observer.net);
        assert!(a.w1.iter().any(|&w| w != 0.0));
        for (p, q) in [(&a.w1, &b.w1), (&a.w2, &b.w2), (&a.filtered, &b.filtered)] {
            for (p, q) in p.iter().zip(q) {
                assert!((p - q).abs() <= 1e-12 * q.abs(), "{p} vs {q}");
            }
        }
    }

    /// The old forecast loop (f̂, ĝ's quartic evaluated, then the kinematics with the jerk),
    /// the reference for [`CausalRbf::forecast`].
    fn forecast_reference(p: &CausalRbf, s: f64, sample: &VerticalState, now_s: f64) -> [f64; 3] {
        let obs = &p.observer;
        let sliding = obs.forward_sliding();
        let span = now_s - s;
        let n = steps_of_at_most(span, p.step_s);
        let h = span / n;
        let mut x = to_array(sample);
        let mut walker = p.received.commands.walker(s);
        let mut expansion: Option<(f64, [f64; 5], [f64; 5])> = None;
        let (h2, h3) = (h * h / 2.0, h * h * h / 6.0);
        let mut e: f64 = 0.0;
        let mut means = vec![0.0; n as usize];
        walker.fill_means(h, &mut means);
        for u in means {
            let jerk = match expansion {
                Some((_, ef, eg)) if e.abs() <= EXPANSION_RADIUS_M_S2 => {
                    let c: [f64; 5] = std::array::from_fn(|m| ef[m] + eg[m] * u);
                    (0..5).map(|m| c[m] * e.powi(m as i32)).sum::<f64>() + sliding
                }
                _ => {
                    let (ef, eg) = obs.f_g_expansion(x[2]).unwrap();
                    expansion = Some((x[2], ef, eg));
                    e = 0.0;
                    ef[0] + eg[0] * u + sliding
                }
            };
            x[0] += x[1] * h + x[2] * h2 + jerk * h3;
            x[1] += x[2] * h + jerk * h2;
            e += jerk * h;
            x[2] = expansion.map_or(x[2], |(a_ref, _, _)| a_ref + e);
        }
        x
    }

    /// `rbf`'s forecast equals the reference loop on a flight with a varying delay and an
    /// outage long enough to restart the observer.
    #[test]
    fn rbf_forecast_equals_the_reference_loop() {
        let cfg = EstimatorConfig::default();
        let (start, _) = flight_past_a_centre(0.0);
        let mut p = CausalRbf::new(&cfg, start, 0.6);
        let mut forecasts = 0;
        for k in 0..12_000 {
            let t = k as f64 * 0.001;
            let (_, u) = flight_past_a_centre(t);
            p.on_command(t, u);
            // 0.1–0.5 s of delay, changing every 0.5 s; nothing new in 4–6.5 s (restart).
            let delay = 0.1 + 0.4 * ((k / 500) % 5) as f64 / 4.0;
            let s = (t - delay).max(0.0);
            if !(4.0..6.5).contains(&t) {
                p.on_sample(s, flight_past_a_centre(s).0);
            }
            if let Some((s, sample)) = p.received.samples.newest() {
                let now = p.received.horizon_end(s, t);
                let fast = from_array(&p.forecast(s, &sample, now));
                let reference = from_array(&forecast_reference(&p, s, &sample, now));
                assert_close(&fast, &reference, &format!("t {t}"));
                forecasts += 1;
            }
            p.predict(t);
        }
        assert!(forecasts > 10_000);
        assert!(p.observer.net.w1.iter().any(|&w| w != 0.0));
    }

    /// A span a few ulps over a whole number of steps (a difference of sample times) takes
    /// that number of steps; anything longer takes one more.
    #[test]
    fn step_count_ignores_rounding_of_the_span() {
        let (t0, t1) = (0.299, 0.3);
        assert!((t1 - t0) / 0.001 > 1.0, "the case this is about");
        assert_eq!(steps_of_at_most(t1 - t0, 0.001), 1.0);
        assert_eq!(steps_of_at_most(3.0 * 0.01 + 1e-17, 0.01), 3.0);
        assert_eq!(steps_of_at_most(0.0011, 0.001), 2.0);
        assert_eq!(steps_of_at_most(0.0, 0.001), 1.0);
        assert_eq!(steps_of_at_most(0.35, 0.01), 35.0);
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
                worst = worst.max((obs.x[2] - x[2]).abs());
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

    /// docs/design.md "Estimation" trap: sign(ỹ) sampled at the step start and reused in the forward model throws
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
