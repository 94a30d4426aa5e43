//! The campaign's statistics: one row per (flight, predictor), and their distribution per
//! airframe × link × predictor × state (median, p95, max of the RMS and of the max error), plus
//! one overall distribution per predictor. Computed from the rows alone, so a merge of shards
//! and one big run give the same numbers.
use serde::Serialize;

use crate::estimate::PredictorKind;
use crate::offline::score::StateErrors;

/// One predictor's scores on one flight.
#[derive(Debug, Clone, PartialEq)]
pub struct RunRow {
    /// The combination index (airframe-major, then link, then seed).
    pub run: usize,
    /// Airframe name.
    pub airframe: String,
    /// Link profile name.
    pub link: String,
    /// Random seed of the flight.
    pub seed: u64,
    /// The predictor scored.
    pub predictor: PredictorKind,
    /// Its RMS and max errors per state.
    pub errors: StateErrors,
}

/// Median, 95th percentile and maximum of one statistic over a group's flights. A non-finite
/// value (a predictor that blew up) sorts above every number: it shows in `max` (JSON null),
/// and in the quantiles once it is that common, so a broken predictor cannot look good.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Distribution {
    /// Median over the flights (type-7 quantile).
    pub median: f64,
    /// 95th percentile over the flights (type-7 quantile).
    pub p95: f64,
    /// Largest value; NaN (JSON null) if any is non-finite.
    pub max: f64,
    /// How many flights gave a non-finite value.
    pub non_finite: usize,
}

/// The distributions of a state's RMS and max error.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StatDistribution {
    /// Distribution of the per-flight RMS error.
    pub rms: Distribution,
    /// Distribution of the per-flight max error.
    pub max: Distribution,
}

/// The error distributions of the three predicted states.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StateDistributions {
    /// Altitude error distributions, in metres.
    #[serde(rename = "H")]
    pub altitude_m: StatDistribution,
    /// Climb-rate error distributions, in m/s.
    #[serde(rename = "Vy")]
    pub climb_m_s: StatDistribution,
    /// Vertical-acceleration error distributions, in m/s².
    #[serde(rename = "ay")]
    pub accel_m_s2: StatDistribution,
}

/// One group: an airframe × link × predictor, or a predictor over everything (`"all"`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Group {
    /// Airframe name, or `"all"`.
    pub airframe: String,
    /// Link profile name, or `"all"`.
    pub link: String,
    /// Predictor name.
    pub predictor: String,
    /// Whether the predictor uses only past data (so could run live).
    pub causal: bool,
    /// Flights in the group.
    pub count: usize,
    /// The group's error distributions per state.
    pub errors: StateDistributions,
}

/// `aggregate.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Aggregate {
    /// The campaign's fingerprint (SHA-256 of the manifest).
    pub fingerprint: String,
    /// The campaign's manifest.
    pub manifest: super::Manifest,
    /// Flights scored.
    pub flights: usize,
    /// Per airframe × link × predictor.
    pub groups: Vec<Group>,
    /// Per predictor over every airframe and link.
    pub overall: Vec<Group>,
}

/// Sorts with non-finite values last (NaN, +inf above every number; −inf is not an error).
fn sorted(values: &mut [f64]) {
    values.sort_by(|a, b| match (a.is_finite(), b.is_finite()) {
        (true, true) => a.total_cmp(b),
        (true, false) => std::cmp::Ordering::Less,
        (false, true) => std::cmp::Ordering::Greater,
        (false, false) => std::cmp::Ordering::Equal,
    });
}

/// The `q` quantile of sorted `values`, interpolated linearly between order statistics
/// (Hyndman & Fan type 7, numpy's default); NaN when it touches a non-finite value.
fn quantile(values: &[f64], q: f64) -> f64 {
    match values.len() {
        0 => f64::NAN,
        1 => values[0],
        n => {
            let pos = q * (n - 1) as f64;
            let lo = pos.floor() as usize;
            let hi = (lo + 1).min(n - 1);
            let (a, b) = (values[lo], values[hi]);
            if !(a.is_finite() && b.is_finite()) {
                return f64::NAN;
            }
            a + (b - a) * (pos - lo as f64)
        }
    }
}

impl Distribution {
    /// The distribution of `values` (in any order; non-finite ones counted).
    pub fn of(mut values: Vec<f64>) -> Distribution {
        sorted(&mut values);
        let non_finite = values.iter().filter(|v| !v.is_finite()).count();
        Distribution {
            median: quantile(&values, 0.5),
            p95: quantile(&values, 0.95),
            max: if non_finite > 0 {
                f64::NAN
            } else {
                values.last().copied().unwrap_or(f64::NAN)
            },
            non_finite,
        }
    }
}

fn distributions(rows: &[&RunRow]) -> StateDistributions {
    let stat = |state: usize| {
        let pick = |max: bool| {
            Distribution::of(
                rows.iter()
                    .map(|r| {
                        let s = r.errors.as_array()[state];
                        if max { s.max } else { s.rms }
                    })
                    .collect(),
            )
        };
        StatDistribution {
            rms: pick(false),
            max: pick(true),
        }
    };
    StateDistributions {
        altitude_m: stat(0),
        climb_m_s: stat(1),
        accel_m_s2: stat(2),
    }
}

/// Groups `rows` by `key`, in the order keys first appear.
fn grouped<K: PartialEq>(rows: &[RunRow], key: impl Fn(&RunRow) -> K) -> Vec<(K, Vec<&RunRow>)> {
    let mut groups: Vec<(K, Vec<&RunRow>)> = Vec::new();
    for row in rows {
        let k = key(row);
        match groups.iter_mut().find(|(g, _)| *g == k) {
            Some((_, members)) => members.push(row),
            None => groups.push((k, vec![row])),
        }
    }
    groups
}

impl Aggregate {
    /// The statistics of `rows` (in combination order, as `Campaign::run` and the merge give).
    pub fn of(fingerprint: &str, manifest: &super::Manifest, rows: &[RunRow]) -> Aggregate {
        let group = |airframe: &str, link: &str, kind: PredictorKind, members: &[&RunRow]| Group {
            airframe: airframe.to_string(),
            link: link.to_string(),
            predictor: kind.name().to_string(),
            causal: kind.is_causal(),
            count: members.len(),
            errors: distributions(members),
        };
        let groups = grouped(rows, |r| (r.airframe.clone(), r.link.clone(), r.predictor))
            .into_iter()
            .map(|((a, l, k), m)| group(&a, &l, k, &m))
            .collect();
        let overall = grouped(rows, |r| r.predictor)
            .into_iter()
            .map(|(k, m)| group("all", "all", k, &m))
            .collect();
        let mut flights: Vec<usize> = rows.iter().map(|r| r.run).collect();
        flights.dedup();
        Aggregate {
            fingerprint: fingerprint.to_string(),
            manifest: manifest.clone(),
            flights: flights.len(),
            groups,
            overall,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_of_a_known_sample() {
        let d = Distribution::of((1..=101).rev().map(f64::from).collect());
        assert_eq!(d.median, 51.0);
        assert_eq!(d.p95, 96.0);
        assert_eq!(d.max, 101.0);
        assert_eq!(d.non_finite, 0);
        // Between order statistics: [1, 2, 3, 4] → median 2.5, p95 at position 2.85.
        let d = Distribution::of(vec![4.0, 1.0, 3.0, 2.0]);
        assert_eq!(d.median, 2.5);
        assert!((d.p95 - 3.85).abs() < 1e-12);
    }

    #[test]
    fn a_non_finite_score_shows_in_max_and_common_ones_in_the_quantiles() {
        let mut values: Vec<f64> = (0..99).map(f64::from).collect();
        values.push(f64::NAN);
        let d = Distribution::of(values.clone());
        assert!(d.max.is_nan());
        assert_eq!(d.non_finite, 1);
        assert!(d.median.is_finite() && d.p95.is_finite());
        values.extend([f64::NAN; 10]);
        let d = Distribution::of(values);
        assert!(d.p95.is_nan());
        assert!(d.median.is_finite());
    }
}
