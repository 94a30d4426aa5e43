//! Monte Carlo campaigns (`ucavlink sweep`): every airframe × link × seed combination flown with
//! all requested predictors on one flight, in parallel on a bounded rayon pool, sliced into shards
//! for batch engines (Slurm arrays, Kubernetes Indexed Jobs) and merged back into one result.
//! Deterministic: rows come out in combination order whatever the thread scheduling.
pub mod aggregate;
pub mod files;
pub mod plot;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::estimate::{EstimatorConfig, PredictorKind};
use crate::link::LinkProfile;
use crate::offline::flight::{FlightSpec, fly};
use crate::offline::result::OfflineError;
use crate::sim::{Airframe, Scenario};

pub use aggregate::{Aggregate, RunRow};

/// The most seeds one campaign takes: a typo like `1..10000000000` must not allocate forever.
pub const MAX_SEEDS: usize = 10_000_000;

/// Why a campaign could not be set up, run, written or merged.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// A `--shard` argument that is not I/N with 0 <= I < N.
    #[error("bad shard '{spec}': {reason} (expected I/N with 0 <= I < N, e.g. 3/8)")]
    BadShard {
        /// The argument as given.
        spec: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A `--seeds` list that does not parse.
    #[error("bad seed list '{spec}': {reason} (expected e.g. 1..1000, 7, or 1..10,20..30)")]
    BadSeeds {
        /// The list as given.
        spec: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A name that would break a runs.csv row.
    #[error("{what} name '{name}' cannot go into runs.csv: it contains a comma, quote or newline")]
    BadName {
        /// What kind of name it is (airframe, link, ...).
        what: &'static str,
        /// The offending name.
        name: String,
    },
    /// No combination to fly; says which list is empty.
    #[error("the campaign is empty: {0}")]
    Empty(String),
    /// One flight failed.
    #[error("run {index} ({airframe}, link {link}, seed {seed}): {source}")]
    Run {
        /// The combination index of the flight.
        index: usize,
        /// Its airframe's name.
        airframe: String,
        /// Its link profile's name.
        link: String,
        /// Its random seed.
        seed: u64,
        /// Why the flight failed.
        source: Box<OfflineError>,
    },
    /// The rayon thread pool could not be built.
    #[error("cannot build a pool of {threads} threads: {message}")]
    Pool {
        /// Threads asked for.
        threads: usize,
        /// rayon's reason.
        message: String,
    },
    /// The io error is the source (anyhow prints the chain), not part of the message.
    #[error("cannot read or write {path}")]
    Io {
        /// The file or directory.
        path: String,
        /// The underlying io error.
        source: std::io::Error,
    },
    /// A campaign file whose contents do not parse.
    #[error("{path}: {message}")]
    Format {
        /// The file.
        path: String,
        /// What does not parse, and where.
        message: String,
    },
    /// A shard of another campaign (its fingerprint differs).
    #[error(
        "{path} belongs to another campaign (fingerprint {found}, expected {expected}): \
         shards merge only when run with the same arguments"
    )]
    MismatchedCampaign {
        /// The shard's `campaign.json`.
        path: String,
        /// The fingerprint of the first shard.
        expected: String,
        /// The fingerprint of this one.
        found: String,
    },
    /// Shards cut into different numbers of slices.
    #[error("{path} is shard {index}/{count} but the others are shards of {expected}")]
    MismatchedShardCount {
        /// The shard's `campaign.json`.
        path: String,
        /// Its shard index.
        index: usize,
        /// Its shard count.
        count: usize,
        /// The shard count of the first shard.
        expected: usize,
    },
    /// Two directories hold the same shard.
    #[error("shard {index}/{count} appears twice: {first} and {second}")]
    DuplicateShard {
        /// The shard index.
        index: usize,
        /// The shard count.
        count: usize,
        /// The first directory holding it.
        first: String,
        /// The second directory holding it.
        second: String,
    },
    /// Some shards are absent from the merge.
    #[error("missing shard(s) {missing:?} of {count}: every shard 0..{count} is needed to merge")]
    MissingShards {
        /// The absent shard indices.
        missing: Vec<usize>,
        /// The shard count.
        count: usize,
    },
    /// Writing a JSON or CSV output failed.
    #[error(transparent)]
    Output(#[from] crate::offline::output::OutputError),
    /// Drawing a figure failed.
    #[error(transparent)]
    Plot(#[from] crate::offline::plot::PlotError),
}

/// Which slice of the combinations this process runs: those with `index % count == self.index`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ShardSpec {
    /// This shard's index, 0 <= index < count.
    pub index: usize,
    /// How many shards the campaign is cut into.
    pub count: usize,
}

impl ShardSpec {
    /// The whole campaign in one process.
    pub const WHOLE: ShardSpec = ShardSpec { index: 0, count: 1 };

    fn new(index: usize, count: usize, spec: &str) -> Result<ShardSpec, SweepError> {
        let bad = |reason: String| SweepError::BadShard {
            spec: spec.to_string(),
            reason,
        };
        if count == 0 {
            return Err(bad("the shard count must be at least 1".into()));
        }
        if index >= count {
            return Err(bad(format!("index {index} is not below the count {count}")));
        }
        Ok(ShardSpec { index, count })
    }

    /// Parses `I/N`.
    pub fn parse(spec: &str) -> Result<ShardSpec, SweepError> {
        let bad = |reason: &str| SweepError::BadShard {
            spec: spec.to_string(),
            reason: reason.to_string(),
        };
        let (i, n) = spec.trim().split_once('/').ok_or_else(|| bad("no '/'"))?;
        let index = i
            .trim()
            .parse()
            .map_err(|_| bad("the index is not a number"))?;
        let count = n
            .trim()
            .parse()
            .map_err(|_| bad("the count is not a number"))?;
        ShardSpec::new(index, count, spec)
    }

    /// The shard to run: `--shard` if given; else Slurm's `SLURM_ARRAY_TASK_ID` (minus
    /// `SLURM_ARRAY_TASK_MIN`, so `--array=1-8` works) of `SLURM_ARRAY_TASK_COUNT`; else
    /// Kubernetes' `JOB_COMPLETION_INDEX` of `count` (`--shard-count`) or
    /// `UCAVLINK_SHARD_COUNT`; else the whole campaign. `env` looks a variable up (tests pass a
    /// map; the CLI passes `std::env::var`).
    pub fn resolve(
        explicit: Option<&str>,
        count: Option<usize>,
        env: &dyn Fn(&str) -> Option<String>,
    ) -> Result<ShardSpec, SweepError> {
        if let Some(spec) = explicit {
            return ShardSpec::parse(spec);
        }
        let number = |name: &str| -> Result<Option<usize>, SweepError> {
            env(name)
                .map(|v| {
                    v.trim().parse::<usize>().map_err(|_| SweepError::BadShard {
                        spec: format!("{name}={v}"),
                        reason: "not a whole number".into(),
                    })
                })
                .transpose()
        };
        if let (Some(id), Some(n)) = (
            number("SLURM_ARRAY_TASK_ID")?,
            number("SLURM_ARRAY_TASK_COUNT")?,
        ) {
            let min = number("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
            let spec = format!("SLURM_ARRAY_TASK_ID={id} (min {min}) of {n}");
            let index = id.checked_sub(min).ok_or_else(|| SweepError::BadShard {
                spec: spec.clone(),
                reason: "the task id is below SLURM_ARRAY_TASK_MIN".into(),
            })?;
            return ShardSpec::new(index, n, &spec);
        }
        if let Some(index) = number("JOB_COMPLETION_INDEX")? {
            let n = match count {
                Some(n) => n,
                None => number("UCAVLINK_SHARD_COUNT")?.ok_or_else(|| SweepError::BadShard {
                    spec: format!("JOB_COMPLETION_INDEX={index}"),
                    reason: "the shard count is unknown: pass --shard-count or set \
                                 UCAVLINK_SHARD_COUNT (the Job's completions)"
                        .into(),
                })?,
            };
            return ShardSpec::new(index, n, &format!("JOB_COMPLETION_INDEX={index} of {n}"));
        }
        Ok(ShardSpec::WHOLE)
    }

    /// Whether this shard flies the combination at `combination_index`.
    pub fn contains(&self, combination_index: usize) -> bool {
        combination_index % self.count == self.index
    }

    /// How many of `total` combinations fall in this shard.
    pub fn size_of(&self, total: usize) -> usize {
        total / self.count + usize::from(total % self.count > self.index)
    }
}

impl std::fmt::Display for ShardSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// Parses `1..1000` (inclusive: 1000 seeds), `7`, or comma-separated lists of both.
pub fn parse_seeds(spec: &str) -> Result<Vec<u64>, SweepError> {
    let bad = |reason: String| SweepError::BadSeeds {
        spec: spec.to_string(),
        reason,
    };
    let number = |s: &str| {
        s.trim()
            .parse::<u64>()
            .map_err(|_| bad(format!("'{}' is not a whole number", s.trim())))
    };
    let mut seeds = Vec::new();
    for part in spec.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let (first, last) = match part.split_once("..") {
            Some((a, b)) => (number(a)?, number(b.trim_start_matches('='))?),
            None => (number(part)?, number(part)?),
        };
        if last < first {
            return Err(bad(format!("{first}..{last} runs backwards")));
        }
        if (last - first) as u128 + seeds.len() as u128 >= MAX_SEEDS as u128 {
            return Err(bad(format!("more than {MAX_SEEDS} seeds")));
        }
        seeds.extend(first..=last);
    }
    if seeds.is_empty() {
        return Err(bad("no seed given".into()));
    }
    let mut sorted = seeds.clone();
    sorted.sort_unstable();
    if let Some(w) = sorted.windows(2).find(|w| w[0] == w[1]) {
        return Err(bad(format!("seed {} is listed twice", w[0])));
    }
    Ok(seeds)
}

/// The seeds in the canonical short form `parse_seeds` reads (`1..1000,2000`).
pub fn format_seeds(seeds: &[u64]) -> String {
    let mut parts = Vec::new();
    let mut i = 0;
    while i < seeds.len() {
        let mut j = i;
        while j + 1 < seeds.len() && seeds[j + 1] == seeds[j] + 1 {
            j += 1;
        }
        parts.push(if j == i {
            seeds[i].to_string()
        } else {
            format!("{}..{}", seeds[i], seeds[j])
        });
        i = j + 1;
    }
    parts.join(",")
}

/// An airframe by built-in name, the one-letter shorthand (`A` = `ucav-a`), or a TOML file.
pub fn load_airframe(name: &str) -> Result<Airframe, crate::sim::SimError> {
    let name = name.trim();
    if name.len() == 1 && name.chars().all(|c| c.is_ascii_alphabetic()) {
        let builtin = format!("ucav-{}", name.to_ascii_lowercase());
        if let Ok(airframe) = Airframe::load(&builtin) {
            return Ok(airframe);
        }
    }
    Airframe::load(name)
}

/// Everything that defines a campaign; the combinations are airframe × link × seed.
#[derive(Debug, Clone)]
pub struct Campaign {
    /// The airframes flown.
    pub airframes: Vec<Airframe>,
    /// The link profiles flown over.
    pub links: Vec<LinkProfile>,
    /// The manoeuvre every flight flies.
    pub scenario: Scenario,
    /// The predictors' parameters.
    pub estimator: EstimatorConfig,
    /// Flown together on every flight, so they share the data.
    pub predictors: Vec<PredictorKind>,
    /// The random seeds (link impairments and sensor noise).
    pub seeds: Vec<u64>,
    /// Flight length in seconds; `None` is the scenario's own length.
    pub duration_s: Option<f64>,
    /// Errors are scored for t ≥ this (3 s; docs/design.md, "Files and commands").
    pub window_start_s: f64,
}

/// One flight of the campaign.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Combination {
    /// Position in the campaign: airframe-major, then link, then seed.
    pub index: usize,
    /// Index into the campaign's airframes.
    pub airframe: usize,
    /// Index into the campaign's links.
    pub link: usize,
    /// The random seed.
    pub seed: u64,
}

/// What identifies a campaign: stored in every shard's `campaign.json`; shards merge only when
/// their fingerprints (the SHA-256 of this, as JSON) agree.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Airframe names, in campaign order.
    pub airframes: Vec<String>,
    /// Link profile names, in campaign order.
    pub links: Vec<String>,
    /// Scenario name.
    pub scenario: String,
    /// Predictor names, in row order.
    pub predictors: Vec<String>,
    /// The seed list as given (e.g. `1..1000`).
    pub seeds: String,
    /// Flight length in seconds; `None` is the scenario's own length.
    pub duration_s: Option<f64>,
    /// Start of the scoring window, in seconds.
    pub window_start_s: f64,
    /// Number of combinations (flights) in the whole campaign.
    pub combinations: usize,
    /// SHA-256 of the loaded airframe, link, scenario and estimator parameters, so two files
    /// with the same name but different contents do not pass for one campaign.
    pub parameters_sha256: String,
    /// Version of ucavlink that ran the campaign.
    pub ucavlink_version: String,
}

fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

impl Manifest {
    /// SHA-256 of the manifest as JSON.
    pub fn fingerprint(&self) -> String {
        sha256_hex(serde_json::to_string(self).unwrap_or_default().as_bytes())
    }
}

impl Campaign {
    /// Checks what the outputs need: at least one of everything, names fit in a CSV field.
    pub fn validate(&self) -> Result<(), SweepError> {
        for (what, empty) in [
            ("no airframe", self.airframes.is_empty()),
            ("no link", self.links.is_empty()),
            ("no predictor", self.predictors.is_empty()),
            ("no seed", self.seeds.is_empty()),
        ] {
            if empty {
                return Err(SweepError::Empty(what.into()));
            }
        }
        let names = self
            .airframes
            .iter()
            .map(|a| ("airframe", a.name()))
            .chain(self.links.iter().map(|l| ("link", l.name.as_str())));
        for (what, name) in names {
            if name.contains([',', '"', '\n', '\r']) {
                return Err(SweepError::BadName {
                    what,
                    name: name.to_string(),
                });
            }
        }
        Ok(())
    }

    /// Number of flights (combinations).
    pub fn len(&self) -> usize {
        self.airframes.len() * self.links.len() * self.seeds.len()
    }

    /// Whether the campaign has no flight.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The combination at `index` (< `len()`).
    pub fn combination(&self, index: usize) -> Combination {
        let seeds = self.seeds.len();
        let per_airframe = self.links.len() * seeds;
        Combination {
            index,
            airframe: index / per_airframe,
            link: (index % per_airframe) / seeds,
            seed: self.seeds[index % seeds],
        }
    }

    /// The rows one flight gives: `none` (the raw delayed stream, always scored) first, then
    /// the predictors in order.
    pub fn row_predictors(&self) -> Vec<PredictorKind> {
        let mut kinds = vec![PredictorKind::None];
        kinds.extend(
            self.predictors
                .iter()
                .copied()
                .filter(|&k| k != PredictorKind::None),
        );
        kinds
    }

    /// The campaign's manifest, as stored in `campaign.json`.
    pub fn manifest(&self) -> Manifest {
        let parameters = format!(
            "{:?}\n{:?}\n{:?}\n{:?}",
            self.airframes, self.links, self.scenario, self.estimator
        );
        Manifest {
            airframes: self
                .airframes
                .iter()
                .map(|a| a.name().to_string())
                .collect(),
            links: self.links.iter().map(|l| l.name.clone()).collect(),
            scenario: self.scenario.name.clone(),
            predictors: self
                .row_predictors()
                .iter()
                .map(|k| k.name().to_string())
                .collect(),
            seeds: format_seeds(&self.seeds),
            duration_s: self.duration_s,
            window_start_s: self.window_start_s,
            combinations: self.len(),
            parameters_sha256: sha256_hex(parameters.as_bytes()),
            ucavlink_version: env!("CARGO_PKG_VERSION").to_string(),
        }
    }

    /// Flies one combination with every predictor; one row per predictor (`row_predictors`).
    pub fn run_one(&self, c: Combination) -> Result<Vec<RunRow>, SweepError> {
        let airframe = &self.airframes[c.airframe];
        let link = &self.links[c.link];
        let spec = FlightSpec {
            airframe: airframe.clone(),
            scenario: self.scenario.clone(),
            link: link.clone(),
            estimator: self.estimator.clone(),
            predictors: self.predictors.clone(),
            sensors: *airframe.sensors(),
            seed: c.seed,
            window_start_s: self.window_start_s,
            // Only the first row is kept: a campaign wants the scores, not the traces.
            record_every: usize::MAX,
            duration_s: self.duration_s,
        };
        let result = fly(&spec, &mut |_| {}).map_err(|source| SweepError::Run {
            index: c.index,
            airframe: airframe.name().to_string(),
            link: link.name.clone(),
            seed: c.seed,
            source: Box::new(source),
        })?;
        Ok(self
            .row_predictors()
            .into_iter()
            .map(|kind| RunRow {
                run: c.index,
                airframe: airframe.name().to_string(),
                link: link.name.clone(),
                seed: c.seed,
                predictor: kind,
                errors: *result.errors_of(kind).unwrap_or(&result.delayed_errors),
            })
            .collect())
    }

    /// Runs the combinations of `shard` on a pool of `threads` (None: one per core), calling
    /// `on_flight_done` after each flight. Rows are in combination order.
    pub fn run(
        &self,
        shard: ShardSpec,
        threads: Option<usize>,
        on_flight_done: &(dyn Fn() + Sync),
    ) -> Result<Vec<RunRow>, SweepError> {
        self.validate()?;
        let threads = threads.unwrap_or(0);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("sweep-{i}"))
            .build()
            .map_err(|e| SweepError::Pool {
                threads,
                message: e.to_string(),
            })?;
        let indices: Vec<usize> = (0..self.len()).filter(|&i| shard.contains(i)).collect();
        let per_run: Vec<Vec<RunRow>> = pool.install(|| {
            indices
                .par_iter()
                .map(|&i| {
                    let rows = self.run_one(self.combination(i));
                    on_flight_done();
                    rows
                })
                .collect::<Result<_, _>>()
        })?;
        Ok(per_run.into_iter().flatten().collect())
    }
}

#[cfg(test)]
mod tests {
    use std::collections::HashMap;

    use super::*;

    #[test]
    fn shard_parse_accepts_i_of_n_and_rejects_the_rest() {
        assert_eq!(
            ShardSpec::parse("3/8").unwrap(),
            ShardSpec { index: 3, count: 8 }
        );
        for bad in ["8/8", "1/0", "3", "a/4", "1/b", "-1/4", ""] {
            assert!(
                matches!(ShardSpec::parse(bad), Err(SweepError::BadShard { .. })),
                "{bad} must be refused"
            );
        }
    }

    #[test]
    fn shards_partition_the_combinations() {
        let total = 37;
        let shards: Vec<ShardSpec> = (0..5).map(|i| ShardSpec { index: i, count: 5 }).collect();
        for i in 0..total {
            assert_eq!(shards.iter().filter(|s| s.contains(i)).count(), 1);
        }
        let sizes: usize = shards.iter().map(|s| s.size_of(total)).sum();
        assert_eq!(sizes, total);
        for s in &shards {
            assert_eq!(
                s.size_of(total),
                (0..total).filter(|&i| s.contains(i)).count()
            );
        }
    }

    fn env_of(pairs: &[(&str, &str)]) -> impl Fn(&str) -> Option<String> {
        let map: HashMap<String, String> = pairs
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        move |k| map.get(k).cloned()
    }

    #[test]
    fn shard_comes_from_slurm_or_kubernetes_when_not_given() {
        let none = env_of(&[]);
        assert_eq!(
            ShardSpec::resolve(None, None, &none).unwrap(),
            ShardSpec::WHOLE
        );
        let slurm = env_of(&[
            ("SLURM_ARRAY_TASK_ID", "5"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
            ("SLURM_ARRAY_TASK_COUNT", "8"),
        ]);
        assert_eq!(
            ShardSpec::resolve(None, None, &slurm).unwrap(),
            ShardSpec { index: 4, count: 8 }
        );
        // --shard wins over the environment.
        assert_eq!(
            ShardSpec::resolve(Some("1/2"), None, &slurm).unwrap(),
            ShardSpec { index: 1, count: 2 }
        );
        let k8s = env_of(&[("JOB_COMPLETION_INDEX", "2")]);
        assert!(
            ShardSpec::resolve(None, None, &k8s).is_err(),
            "count unknown"
        );
        assert_eq!(
            ShardSpec::resolve(None, Some(4), &k8s).unwrap(),
            ShardSpec { index: 2, count: 4 }
        );
        let k8s_env = env_of(&[("JOB_COMPLETION_INDEX", "2"), ("UCAVLINK_SHARD_COUNT", "3")]);
        assert_eq!(
            ShardSpec::resolve(None, None, &k8s_env).unwrap(),
            ShardSpec { index: 2, count: 3 }
        );
        let k8s_bad = env_of(&[("JOB_COMPLETION_INDEX", "3"), ("UCAVLINK_SHARD_COUNT", "3")]);
        assert!(ShardSpec::resolve(None, None, &k8s_bad).is_err());
    }

    #[test]
    fn seeds_parse_inclusive_ranges_and_round_trip() {
        let seeds = parse_seeds("1..1000").unwrap();
        assert_eq!(seeds.len(), 1000);
        assert_eq!((seeds[0], seeds[999]), (1, 1000));
        let mixed = parse_seeds("5, 1..3,10..=11").unwrap();
        assert_eq!(mixed, vec![5, 1, 2, 3, 10, 11]);
        assert_eq!(format_seeds(&mixed), "5,1..3,10..11");
        assert_eq!(parse_seeds(&format_seeds(&mixed)).unwrap(), mixed);
        for bad in ["", "3..1", "x", "1..2,2", "0..99999999999"] {
            assert!(parse_seeds(bad).is_err(), "{bad} must be refused");
        }
    }

    fn small_campaign() -> Campaign {
        Campaign {
            airframes: vec![
                load_airframe("A").unwrap(),
                load_airframe("ucav-b").unwrap(),
            ],
            links: vec![LinkProfile::load("paper").unwrap()],
            scenario: Scenario::load("paper").unwrap(),
            estimator: EstimatorConfig::default(),
            predictors: vec![PredictorKind::Cv, PredictorKind::Smith],
            seeds: vec![4, 9, 11],
            duration_s: Some(4.0),
            window_start_s: 3.0,
        }
    }

    #[test]
    fn combinations_enumerate_airframe_link_seed() {
        let c = small_campaign();
        assert_eq!(c.len(), 6);
        let all: Vec<Combination> = (0..c.len()).map(|i| c.combination(i)).collect();
        assert_eq!((all[0].airframe, all[0].seed), (0, 4));
        assert_eq!((all[2].airframe, all[2].seed), (0, 11));
        assert_eq!((all[3].airframe, all[3].seed), (1, 4));
        assert!(all.iter().all(|x| x.link == 0));
    }

    #[test]
    fn rows_are_in_combination_order_and_match_a_single_flight() {
        let c = small_campaign();
        let rows = c.run(ShardSpec::WHOLE, Some(2), &|| {}).unwrap();
        assert_eq!(rows.len(), c.len() * 3);
        assert!(rows.windows(2).all(|w| w[0].run <= w[1].run));
        assert_eq!(rows[0].predictor, PredictorKind::None);
        // The delayed stream differs between seeds of the random paper link.
        assert_ne!(rows[0].errors, rows[3].errors);
        let again = c.run_one(c.combination(4)).unwrap();
        assert_eq!(&rows[12..15], &again[..]);
    }

    #[test]
    fn the_fingerprint_changes_with_the_parameters() {
        let a = small_campaign();
        let mut b = small_campaign();
        assert_eq!(a.manifest(), b.manifest());
        b.estimator.smith.time_constant_s *= 2.0;
        assert_ne!(
            a.manifest().parameters_sha256,
            b.manifest().parameters_sha256
        );
    }
}
