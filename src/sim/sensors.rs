//! The built-in vehicle's sensors (docs/design.md, "Sensors"): what its standard telemetry
//! reports instead of the exact state. Barometric altitude with white noise plus a slow random
//! walk, climb rate with white noise, and IMU specific force with white noise, airframe
//! vibration and a per-seed bias; or, in `Ideal` mode, the exact values.
//!
//! Sans-IO and deterministic: every draw is a pure function of the seed and the sample instant
//! (counter-based SplitMix64), so the values at an instant do not depend on how many streams run
//! or how often the model is asked, and every message of one instant reports the same values.

use serde::{Deserialize, Serialize};

use super::{SimError, VehicleState, check_param};
use crate::link::rng::SplitMix64;

/// How the standard telemetry of the built-in vehicle is sensed. TOML: a `[sensors]` table of
/// [`RealisticSensors`] keys (omitted keys take their defaults), or `sensors = "ideal"` /
/// `sensors = "realistic"`. The default is realistic with the documented defaults.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SensorConfig {
    /// Exact values, and every 50 Hz stream emitted at every sim step.
    Ideal,
    /// Noisy, biased, quantised sensors at the standard stream rates.
    Realistic(RealisticSensors),
}

impl Default for SensorConfig {
    fn default() -> Self {
        SensorConfig::Realistic(RealisticSensors::default())
    }
}

/// The noise of the realistic sensors; every figure is a standard deviation unless it says
/// otherwise.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct RealisticSensors {
    /// Barometric altitude white noise, m.
    pub baro_noise_m: f64,
    /// Barometric drift: a random walk whose σ grows as this × √t, m/√s.
    pub baro_drift_m_per_sqrt_s: f64,
    /// Climb-rate white noise, m/s.
    pub climb_noise_m_s: f64,
    /// Accelerometer white noise per axis, m/s².
    pub imu_noise_m_s2: f64,
    /// Amplitude of the airframe vibration on each accelerometer axis (a sine with a random
    /// phase per axis and seed), m/s².
    pub vibration_m_s2: f64,
    /// Vibration frequency, Hz; the default aliases to 3.5 Hz at 50 Hz sampling.
    pub vibration_hz: f64,
    /// Bound of the accelerometer bias: each axis gets a constant drawn uniformly in ±this per
    /// seed, m/s².
    pub imu_bias_m_s2: f64,
}

impl Default for RealisticSensors {
    fn default() -> Self {
        RealisticSensors {
            baro_noise_m: 0.3,
            baro_drift_m_per_sqrt_s: 0.02,
            climb_noise_m_s: 0.1,
            imu_noise_m_s2: 0.3,
            vibration_m_s2: 0.2,
            vibration_hz: 96.5,
            imu_bias_m_s2: 0.05,
        }
    }
}

impl RealisticSensors {
    /// Every figure finite and non-negative, the vibration frequency positive; errors name
    /// `sensors.KEY` and `origin`.
    pub fn validate(&self, origin: &str) -> Result<(), SimError> {
        let non_negative = |key: &str, v: f64| check_param(origin, key, v, |v| v >= 0.0, ">= 0");
        non_negative("sensors.baro_noise_m", self.baro_noise_m)?;
        non_negative(
            "sensors.baro_drift_m_per_sqrt_s",
            self.baro_drift_m_per_sqrt_s,
        )?;
        non_negative("sensors.climb_noise_m_s", self.climb_noise_m_s)?;
        non_negative("sensors.imu_noise_m_s2", self.imu_noise_m_s2)?;
        non_negative("sensors.vibration_m_s2", self.vibration_m_s2)?;
        check_param(
            origin,
            "sensors.vibration_hz",
            self.vibration_hz,
            |v| v > 0.0,
            "> 0",
        )?;
        non_negative("sensors.imu_bias_m_s2", self.imu_bias_m_s2)?;
        Ok(())
    }
}

impl SensorConfig {
    /// The CLI's `--sensors ideal|realistic` (realistic = the defaults).
    pub fn parse_mode(mode: &str) -> Result<SensorConfig, SimError> {
        match mode {
            "ideal" => Ok(SensorConfig::Ideal),
            "realistic" => Ok(SensorConfig::default()),
            other => Err(SimError::Config {
                origin: "sensors".to_string(),
                message: format!("unknown sensor mode `{other}`: expected `ideal` or `realistic`"),
            }),
        }
    }

    /// Whether the sensors are exact.
    pub fn is_ideal(&self) -> bool {
        matches!(self, SensorConfig::Ideal)
    }

    /// Checks every noise parameter is finite and in range (`origin` names it in errors).
    pub fn validate(&self, origin: &str) -> Result<(), SimError> {
        match self {
            SensorConfig::Ideal => Ok(()),
            SensorConfig::Realistic(noise) => noise.validate(origin),
        }
    }
}

impl<'de> Deserialize<'de> for SensorConfig {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct ModeOrTable;
        impl<'de> serde::de::Visitor<'de> for ModeOrTable {
            type Value = SensorConfig;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("\"ideal\", \"realistic\" or a table of sensor noise figures")
            }
            fn visit_str<E: serde::de::Error>(self, mode: &str) -> Result<SensorConfig, E> {
                SensorConfig::parse_mode(mode).map_err(|_| {
                    E::custom(format!(
                        "unknown sensor mode `{mode}`: expected `ideal` or `realistic`"
                    ))
                })
            }
            // Through the map's own deserializer, so an unknown key is reported by name.
            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                map: A,
            ) -> Result<SensorConfig, A::Error> {
                RealisticSensors::deserialize(serde::de::value::MapAccessDeserializer::new(map))
                    .map(SensorConfig::Realistic)
            }
        }
        d.deserialize_any(ModeOrTable)
    }
}

impl Serialize for SensorConfig {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            SensorConfig::Ideal => s.serialize_str("ideal"),
            SensorConfig::Realistic(noise) => noise.serialize(s),
        }
    }
}

/// What the sensors report at one instant; the standard telemetry is built from this.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SensedState {
    /// When the sensors read, s.
    pub time_s: f64,
    /// Barometric altitude (AMSL), m.
    pub altitude_m: f64,
    /// Climb rate, up positive, m/s.
    pub climb_m_s: f64,
    /// Accelerometer specific force in body axes (forward, right, down), m/s².
    pub specific_force_m_s2: [f64; 3],
    /// Attitude as ATTITUDE reports it, rad.
    pub pitch_rad: f64,
    /// Roll angle as ATTITUDE reports it, rad.
    pub roll_rad: f64,
}

/// Spacing of the barometric random walk's increments: the walk is a pure function of time on
/// this grid, whatever instants it is sampled at.
const DRIFT_GRID_S: f64 = 1e-3;
/// A gap longer than this many grid steps is crossed in one Gaussian increment of the same
/// variance (exact in distribution; keeps a sample after a long pause cheap).
const DRIFT_LUMP_STEPS: u64 = 1_000_000;

/// The sub-streams of one seed, so no two quantities share draws.
#[derive(Debug, Clone, Copy)]
struct StreamSeeds {
    baro: u64,
    drift: u64,
    climb: u64,
    imu: [u64; 3],
}

/// The sensors of one vehicle; see the module docs.
#[derive(Debug, Clone)]
pub struct SensorModel {
    config: SensorConfig,
    seeds: StreamSeeds,
    bias_m_s2: [f64; 3],
    vibration_phase_rad: [f64; 3],
    /// The random walk: its value after `drift_steps` grid steps.
    drift_steps: u64,
    drift_m: f64,
}

impl SensorModel {
    /// The sensors `config` describes, their noise drawn from `seed`.
    pub fn new(config: &SensorConfig, seed: u64) -> SensorModel {
        let mut source = SplitMix64::new(seed);
        let seeds = StreamSeeds {
            baro: source.next_u64(),
            drift: source.next_u64(),
            climb: source.next_u64(),
            imu: [source.next_u64(), source.next_u64(), source.next_u64()],
        };
        let bias_bound = match config {
            SensorConfig::Realistic(noise) => noise.imu_bias_m_s2,
            SensorConfig::Ideal => 0.0,
        };
        let bias_m_s2 = std::array::from_fn(|_| bias_bound * (2.0 * source.next_unit() - 1.0));
        let vibration_phase_rad =
            std::array::from_fn(|_| std::f64::consts::TAU * source.next_unit());
        SensorModel {
            config: *config,
            seeds,
            bias_m_s2,
            vibration_phase_rad,
            drift_steps: 0,
            drift_m: 0.0,
        }
    }

    /// The sensors' configuration.
    pub fn config(&self) -> &SensorConfig {
        &self.config
    }

    /// The accelerometer bias this seed drew, m/s² per body axis (zero when ideal).
    pub fn bias_m_s2(&self) -> [f64; 3] {
        self.bias_m_s2
    }

    /// What the sensors report at `t_s` (vehicle time, s) for the true state `truth`. The same
    /// `t_s` always gives the same noise; the drift only moves forward (an earlier `t_s` than
    /// one already sampled reads the latest drift).
    pub fn sense(&mut self, t_s: f64, truth: &VehicleState) -> SensedState {
        let exact = SensedState {
            time_s: t_s,
            altitude_m: truth.altitude_m,
            climb_m_s: truth.climb_m_s,
            specific_force_m_s2: body_specific_force_m_s2(truth),
            pitch_rad: truth.pitch_rad,
            roll_rad: 0.0,
        };
        let SensorConfig::Realistic(noise) = self.config else {
            return exact;
        };
        let t_s = if t_s.is_finite() { t_s.max(0.0) } else { 0.0 };
        let instant = (t_s * 1e6).round() as u64;
        let drift_m = self.drift_at(t_s, noise.baro_drift_m_per_sqrt_s);
        let omega_t = std::f64::consts::TAU * noise.vibration_hz * t_s;
        let mut force = exact.specific_force_m_s2;
        for (axis, f) in force.iter_mut().enumerate() {
            *f += noise.imu_noise_m_s2 * normal_at(self.seeds.imu[axis], instant)
                + noise.vibration_m_s2 * (omega_t + self.vibration_phase_rad[axis]).sin()
                + self.bias_m_s2[axis];
        }
        SensedState {
            altitude_m: exact.altitude_m
                + drift_m
                + noise.baro_noise_m * normal_at(self.seeds.baro, instant),
            climb_m_s: exact.climb_m_s
                + noise.climb_noise_m_s * normal_at(self.seeds.climb, instant),
            specific_force_m_s2: force,
            ..exact
        }
    }

    /// The random walk at `t_s`, advanced over the grid steps since the last call.
    fn drift_at(&mut self, t_s: f64, sigma_m_per_sqrt_s: f64) -> f64 {
        // A ns of tolerance: an instant a rounding error short of a grid step is on it.
        let target = (t_s / DRIFT_GRID_S + 1e-6).floor() as u64;
        if target <= self.drift_steps {
            return self.drift_m;
        }
        let step_sigma_m = sigma_m_per_sqrt_s * DRIFT_GRID_S.sqrt();
        let gap = target - self.drift_steps;
        if gap > DRIFT_LUMP_STEPS {
            self.drift_m +=
                step_sigma_m * (gap as f64).sqrt() * normal_at(self.seeds.drift, target);
        } else {
            for step in self.drift_steps + 1..=target {
                self.drift_m += step_sigma_m * normal_at(self.seeds.drift, step);
            }
        }
        self.drift_steps = target;
        self.drift_m
    }
}

/// The standard normal deviate number `index` of the counter-based stream `seed` (Box–Muller
/// on two draws; 1 − U is in (0, 1], so the logarithm is finite).
fn normal_at(seed: u64, index: u64) -> f64 {
    let u1 = SplitMix64::unit_at(seed, index.wrapping_mul(2));
    let u2 = SplitMix64::unit_at(seed, index.wrapping_mul(2).wrapping_add(1));
    (-2.0 * (1.0 - u1).ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Accelerometer specific force (forward, right, down) in body axes, built so that what any
/// receiver computes from it — rotate by the reported attitude (pitch θ, wings level) into the
/// earth frame, take the vertical, subtract g — is exactly the model's a_y (docs/design.md,
/// "Sensors"). In the earth frame the force is a_y + g up and, at Eq. 1's constant airspeed
/// along the flight path γ = θ − alpha, −a_y·tan γ horizontally.
pub fn body_specific_force_m_s2(s: &VehicleState) -> [f64; 3] {
    let gamma = s.pitch_rad - s.alpha_rad;
    let up_m_s2 = s.accel_m_s2 + crate::G0_M_S2;
    let forward_earth_m_s2 = -s.accel_m_s2 * gamma.tan();
    let (sin_t, cos_t) = s.pitch_rad.sin_cos();
    let forward = forward_earth_m_s2 * cos_t + up_m_s2 * sin_t;
    let body_up = -forward_earth_m_s2 * sin_t + up_m_s2 * cos_t;
    [forward, 0.0, -body_up]
}

/// The vertical acceleration a_y back from the accelerometer's (forward, down) specific force
/// and the pitch: the earth-frame rotation every receiver of HIGHRES_IMU + ATTITUDE does
/// (`proto::imu` for any vehicle), the inverse of [`body_specific_force_m_s2`]. `-zacc − g`
/// alone is off by the pitch's share of the forward force, ~0.5 m/s² in a steep climb.
pub fn vertical_accel_from_imu_m_s2(forward_m_s2: f64, down_m_s2: f64, pitch_rad: f64) -> f64 {
    let (sin_t, cos_t) = pitch_rad.sin_cos();
    forward_m_s2 * sin_t - down_m_s2 * cos_t - crate::G0_M_S2
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::Airframe;

    /// A level-flight truth at `t_s` with a fixed a_y (so the specific force is known).
    fn truth(t_s: f64) -> VehicleState {
        VehicleState {
            time_s: t_s,
            altitude_m: 8000.0 + 3.0 * t_s,
            climb_m_s: 3.0,
            accel_m_s2: 1.5,
            alpha_rad: 0.05,
            pitch_rad: 0.06,
            airspeed_m_s: 246.0,
            ..VehicleState::default()
        }
    }

    fn quiet() -> RealisticSensors {
        RealisticSensors {
            baro_noise_m: 0.0,
            baro_drift_m_per_sqrt_s: 0.0,
            climb_noise_m_s: 0.0,
            imu_noise_m_s2: 0.0,
            vibration_m_s2: 0.0,
            vibration_hz: 96.5,
            imu_bias_m_s2: 0.0,
        }
    }

    fn std_dev(xs: &[f64]) -> f64 {
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (xs.len() - 1) as f64).sqrt()
    }

    /// The errors of `n` samples 20 ms apart: altitude, climb, and each IMU axis.
    fn errors(config: &SensorConfig, seed: u64, n: usize) -> [Vec<f64>; 5] {
        let mut model = SensorModel::new(config, seed);
        let mut out: [Vec<f64>; 5] = Default::default();
        for k in 0..n {
            let t_s = k as f64 * 0.02;
            let s = truth(t_s);
            let sensed = model.sense(t_s, &s);
            let exact = body_specific_force_m_s2(&s);
            out[0].push(sensed.altitude_m - s.altitude_m);
            out[1].push(sensed.climb_m_s - s.climb_m_s);
            for axis in 0..3 {
                out[2 + axis].push(sensed.specific_force_m_s2[axis] - exact[axis]);
            }
        }
        out
    }

    #[test]
    fn white_noise_has_the_configured_sigma() {
        // Other σ than the defaults, so a hard-wired default would fail.
        let config = SensorConfig::Realistic(RealisticSensors {
            baro_noise_m: 0.7,
            climb_noise_m_s: 0.25,
            imu_noise_m_s2: 0.4,
            ..quiet()
        });
        let n = 20_000;
        let [alt, climb, x, y, z] = errors(&config, 7, n);
        // The σ of a sample σ over n draws is σ/√(2n) ≈ 0.5 %: 3 % is six of those.
        for (name, xs, sigma) in [
            ("baro", &alt, 0.7),
            ("climb", &climb, 0.25),
            ("imu x", &x, 0.4),
            ("imu y", &y, 0.4),
            ("imu z", &z, 0.4),
        ] {
            let measured = std_dev(xs);
            println!("{name}: σ {measured:.4} (configured {sigma})");
            assert!((measured / sigma - 1.0).abs() < 0.03, "{name}: {measured}");
            let mean = xs.iter().sum::<f64>() / n as f64;
            assert!(
                mean.abs() < 4.0 * sigma / (n as f64).sqrt(),
                "{name} mean {mean}"
            );
        }
        // Independent quantities: altitude and climb noise are uncorrelated.
        let cov = alt.iter().zip(&climb).map(|(a, c)| a * c).sum::<f64>() / n as f64;
        assert!((cov / (0.7 * 0.25)).abs() < 0.05, "correlation {cov}");
    }

    #[test]
    fn the_defaults_measure_as_documented() {
        let [alt, climb, x, _, z] = errors(&SensorConfig::default(), 3, 20_000);
        let measured = [std_dev(&alt), std_dev(&climb), std_dev(&x), std_dev(&z)];
        println!(
            "default σ: baro {:.4} m (0.3 + drift), climb {:.4} m/s, imu x {:.4} z {:.4} m/s²",
            measured[0], measured[1], measured[2], measured[3]
        );
        // Vibration adds its power a²/2 to the white noise (not aliased to DC at 50 Hz).
        let imu = (0.3f64.powi(2) + 0.2f64.powi(2) / 2.0).sqrt();
        assert!((measured[1] / 0.1 - 1.0).abs() < 0.03);
        assert!((measured[2] / imu - 1.0).abs() < 0.03, "{}", measured[2]);
        assert!((measured[3] / imu - 1.0).abs() < 0.03, "{}", measured[3]);
        assert!(measured[0] > 0.3 * 0.97, "{}", measured[0]);
    }

    #[test]
    fn drift_grows_like_the_square_root_of_time() {
        let sigma = 0.05;
        let config = SensorConfig::Realistic(RealisticSensors {
            baro_drift_m_per_sqrt_s: sigma,
            ..quiet()
        });
        let times_s = [1.0, 4.0, 16.0];
        let seeds = 600;
        let mut drift: Vec<Vec<f64>> = vec![Vec::new(); times_s.len()];
        for seed in 0..seeds {
            let mut model = SensorModel::new(&config, seed);
            for (i, &t_s) in times_s.iter().enumerate() {
                drift[i].push(model.sense(t_s, &truth(t_s)).altitude_m - truth(t_s).altitude_m);
            }
        }
        // Across 600 walks the sample σ is within ~3 % (1σ) of the truth: allow 12 %.
        for (i, &t_s) in times_s.iter().enumerate() {
            let rms = (drift[i].iter().map(|d| d * d).sum::<f64>() / seeds as f64).sqrt();
            let expected = sigma * t_s.sqrt();
            println!("drift at {t_s} s: rms {rms:.4} m (expected {expected:.4})");
            assert!(
                (rms / expected - 1.0).abs() < 0.12,
                "t {t_s}: {rms} vs {expected}"
            );
        }
        // A random walk, not white noise: successive samples are strongly correlated.
        let corr = drift[1]
            .iter()
            .zip(&drift[2])
            .map(|(a, b)| a * b)
            .sum::<f64>()
            / (drift[1].iter().map(|a| a * a).sum::<f64>()
                * drift[2].iter().map(|b| b * b).sum::<f64>())
            .sqrt();
        // corr(W(4), W(16)) = √(4/16) = 0.5.
        assert!((corr - 0.5).abs() < 0.1, "{corr}");
    }

    #[test]
    fn values_at_an_instant_do_not_depend_on_how_often_it_is_asked() {
        let config = SensorConfig::default();
        let mut every_ms = SensorModel::new(&config, 11);
        let mut every_20_ms = SensorModel::new(&config, 11);
        let mut fine = Vec::new();
        for k in 0..2000 {
            let t_s = k as f64 * 0.001;
            let s = every_ms.sense(t_s, &truth(t_s));
            if k % 20 == 0 {
                fine.push(s);
            }
        }
        for (k, expected) in fine.iter().enumerate() {
            let t_s = k as f64 * 0.02;
            let s = every_20_ms.sense(t_s, &truth(t_s));
            assert_eq!(&s, expected, "t {t_s}");
            // Asked twice at one instant: the same draw.
            assert_eq!(every_20_ms.sense(t_s, &truth(t_s)), s);
        }
    }

    #[test]
    fn seeds_give_reproducible_and_distinct_noise() {
        let config = SensorConfig::default();
        let run = |seed| errors(&config, seed, 200);
        assert_eq!(run(5), run(5));
        let (a, b) = (run(5), run(6));
        for q in 0..5 {
            assert!(a[q].iter().zip(&b[q]).all(|(x, y)| x != y), "quantity {q}");
        }
        let bias = |seed| SensorModel::new(&config, seed).bias_m_s2();
        assert_ne!(bias(5), bias(6));
        for seed in 0..200 {
            assert!(
                bias(seed).iter().all(|b| b.abs() <= 0.05),
                "{:?}",
                bias(seed)
            );
        }
    }

    #[test]
    fn ideal_sensors_report_the_truth() {
        let mut model = SensorModel::new(&SensorConfig::Ideal, 1);
        for k in 0..100 {
            let t_s = k as f64 * 0.001;
            let s = truth(t_s);
            let sensed = model.sense(t_s, &s);
            assert_eq!(sensed.altitude_m, s.altitude_m);
            assert_eq!(sensed.climb_m_s, s.climb_m_s);
            assert_eq!(sensed.pitch_rad, s.pitch_rad);
            assert_eq!(sensed.specific_force_m_s2, body_specific_force_m_s2(&s));
        }
        assert_eq!(model.bias_m_s2(), [0.0; 3]);
    }

    #[test]
    fn specific_force_in_level_flight_is_gravity_plus_a_y() {
        let level = VehicleState {
            accel_m_s2: 2.0,
            airspeed_m_s: 246.0,
            ..VehicleState::default()
        };
        let [x, y, z] = body_specific_force_m_s2(&level);
        assert!(x.abs() < 1e-12 && y == 0.0);
        assert!((z + crate::G0_M_S2 + 2.0).abs() < 1e-12, "{z}");
        // Level path at alpha 0.1 rad: the vertical force tilts forward by the pitch in the body.
        let nose_up = VehicleState {
            alpha_rad: 0.1,
            pitch_rad: 0.1,
            ..level
        };
        let [x, _, z] = body_specific_force_m_s2(&nose_up);
        let up = crate::G0_M_S2 + 2.0;
        assert!((x - up * 0.1f64.sin()).abs() < 1e-12, "{x}");
        assert!((z + up * 0.1f64.cos()).abs() < 1e-12, "{z}");
    }

    #[test]
    fn a_y_comes_back_from_the_imu_pitch_and_climb_of_a_real_flight() {
        let airframe = Airframe::load("ucav-a").unwrap();
        let mut vehicle = crate::sim::Vehicle::trimmed(&airframe, 8000.0).unwrap();
        let (mut worst_exact, mut worst_naive) = (0.0f64, 0.0f64);
        for k in 0..20_000 {
            let u = 3.0 * (0.25 * k as f64 * 1e-3).sin() + 3.0;
            vehicle.step(1e-3, &|_| u, &|_| 0.0).unwrap();
            let s = vehicle.state();
            let [forward, _, down] = body_specific_force_m_s2(&s);
            let a_y = vertical_accel_from_imu_m_s2(forward, down, s.pitch_rad);
            worst_exact = worst_exact.max((a_y - s.accel_m_s2).abs());
            worst_naive = worst_naive.max((-down - crate::G0_M_S2 - s.accel_m_s2).abs());
        }
        println!("a_y from the IMU: worst {worst_exact:.2e} m/s² (-zacc - g: {worst_naive:.2e})");
        assert!(worst_exact < 1e-9, "{worst_exact}");
        // The naive reading is measurably off: the inverse is not a no-op.
        assert!(worst_naive > 100.0 * worst_exact, "{worst_naive}");
    }

    #[test]
    fn modes_parse_and_others_are_refused() {
        assert_eq!(
            SensorConfig::parse_mode("ideal").unwrap(),
            SensorConfig::Ideal
        );
        assert_eq!(
            SensorConfig::parse_mode("realistic").unwrap(),
            SensorConfig::default()
        );
        let msg = SensorConfig::parse_mode("perfect").unwrap_err().to_string();
        assert!(msg.contains("perfect") && msg.contains("ideal"), "{msg}");
    }

    /// The built-in UCAV-A without its `[sensors]` table (the last one in the file).
    fn ucav_a_without_sensors() -> &'static str {
        let text = include_str!("../../configs/ucav-a.toml");
        &text[..text
            .find("[sensors]")
            .expect("ucav-a has a [sensors] table")]
    }

    fn airframe_with(sensors: &str) -> Result<Airframe, SimError> {
        Airframe::from_toml_str(
            &format!("{}{sensors}", ucav_a_without_sensors()),
            "test.toml",
        )
    }

    #[test]
    fn the_airframe_sensors_table_reads_with_defaults_for_omitted_keys() {
        assert_eq!(
            Airframe::load("ucav-a").unwrap().sensors(),
            &SensorConfig::default()
        );
        let a = airframe_with("[sensors]\nbaro_noise_m = 0.5\n").unwrap();
        assert_eq!(
            a.sensors(),
            &SensorConfig::Realistic(RealisticSensors {
                baro_noise_m: 0.5,
                ..RealisticSensors::default()
            })
        );
        // No table at all: realistic defaults.
        assert_eq!(
            airframe_with("").unwrap().sensors(),
            &SensorConfig::default()
        );
        // `sensors = "ideal"` is a top-level key, before the first table.
        let ideal = Airframe::from_toml_str(
            &format!("sensors = \"ideal\"\n{}", ucav_a_without_sensors()),
            "test.toml",
        )
        .unwrap();
        assert_eq!(ideal.sensors(), &SensorConfig::Ideal);
    }

    #[test]
    fn a_typo_or_a_bad_value_in_sensors_is_named() {
        for (table, wanted) in [
            ("baro_nosie_m = 0.5", ["baro_nosie_m", "unknown field"]),
            ("imu_noise_m_s2 = -0.1", ["sensors.imu_noise_m_s2", ">= 0"]),
            ("vibration_hz = 0.0", ["sensors.vibration_hz", "> 0"]),
            ("baro_noise_m = nan", ["sensors.baro_noise_m", "finite"]),
        ] {
            let msg = airframe_with(&format!("[sensors]\n{table}\n"))
                .unwrap_err()
                .to_string();
            assert!(msg.contains("test.toml"), "{msg}");
            assert!(wanted.iter().all(|w| msg.contains(w)), "{msg}");
        }
        let msg = Airframe::from_toml_str(
            &format!("sensors = \"perfect\"\n{}", ucav_a_without_sensors()),
            "test.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(
            msg.contains("perfect") && msg.contains("test.toml"),
            "{msg}"
        );
    }

    #[test]
    fn extreme_but_valid_noise_never_makes_nan() {
        let config = SensorConfig::Realistic(RealisticSensors {
            baro_noise_m: 1e6,
            baro_drift_m_per_sqrt_s: 1e3,
            climb_noise_m_s: 1e6,
            imu_noise_m_s2: 1e6,
            vibration_m_s2: 1e6,
            vibration_hz: 1e9,
            imu_bias_m_s2: 1e6,
        });
        let mut model = SensorModel::new(&config, 0);
        for t_s in [0.0, 1e-3, 5.0, 1e7, f64::NAN, -1.0] {
            let s = model.sense(t_s, &truth(1.0));
            assert!(s.altitude_m.is_finite() && s.climb_m_s.is_finite());
            assert!(s.specific_force_m_s2.iter().all(|f| f.is_finite()));
        }
    }
}
