//! A campaign's directory: `campaign.json` (manifest, fingerprint, shard), `runs.csv` (one row
//! per flight and predictor, in combination order), `aggregate.json` and the plots; and the
//! merge of shard directories back into the directory one big run would have written.
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::aggregate::{Aggregate, RunRow};
use super::{Manifest, ShardSpec, SweepError};
use crate::estimate::PredictorKind;
use crate::offline::output::write_json;
use crate::offline::score::{ErrorStat, StateErrors};

/// Name of the manifest file in a campaign directory.
pub const CAMPAIGN_FILE: &str = "campaign.json";
/// Name of the per-flight rows file in a campaign directory.
pub const RUNS_FILE: &str = "runs.csv";
/// Name of the statistics file in a campaign directory.
pub const AGGREGATE_FILE: &str = "aggregate.json";

const RUNS_HEADER: &str =
    "run,airframe,link,seed,predictor,causal,H_rms,H_max,Vy_rms,Vy_max,ay_rms,ay_max";

/// `campaign.json`: which campaign and which slice of it a directory holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CampaignFile {
    /// The campaign's fingerprint (SHA-256 of the manifest).
    pub fingerprint: String,
    /// The campaign's manifest.
    pub manifest: Manifest,
    /// Which slice of the campaign the directory holds.
    pub shard: ShardSpec,
    /// Flights in this shard, and rows in its runs.csv: a truncated shard is caught at merge.
    pub flights: usize,
    /// Rows in the shard's runs.csv (flights × predictors).
    pub rows: usize,
}

impl CampaignFile {
    /// The file for `shard` of the campaign `manifest`.
    pub fn new(manifest: Manifest, shard: ShardSpec) -> CampaignFile {
        let flights = shard.size_of(manifest.combinations);
        CampaignFile {
            fingerprint: manifest.fingerprint(),
            rows: flights * manifest.predictors.len(),
            flights,
            manifest,
            shard,
        }
    }
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> SweepError + '_ {
    move |source| SweepError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// Writes `runs.csv`. Numbers use Rust's shortest round-trip form, so reading and writing them
/// again gives the same bytes.
pub fn write_runs_csv(path: &Path, rows: &[RunRow]) -> Result<(), SweepError> {
    let mut w = BufWriter::new(File::create(path).map_err(io_err(path))?);
    writeln!(w, "{RUNS_HEADER}").map_err(io_err(path))?;
    for r in rows {
        let [h, v, a] = r.errors.as_array();
        writeln!(
            w,
            "{},{},{},{},{},{},{},{},{},{},{},{}",
            r.run,
            r.airframe,
            r.link,
            r.seed,
            r.predictor.name(),
            r.predictor.is_causal(),
            h.rms,
            h.max,
            v.rms,
            v.max,
            a.rms,
            a.max
        )
        .map_err(io_err(path))?;
    }
    w.flush().map_err(io_err(path))
}

/// Reads `runs.csv` as `write_runs_csv` writes it; errors name the file and line.
pub fn read_runs_csv(path: &Path) -> Result<Vec<RunRow>, SweepError> {
    let file = File::open(path).map_err(io_err(path))?;
    let mut rows = Vec::new();
    for (n, line) in BufReader::new(file).lines().enumerate() {
        let line = line.map_err(io_err(path))?;
        let bad = |message: String| SweepError::Format {
            path: format!("{}:{}", path.display(), n + 1),
            message,
        };
        if n == 0 {
            if line != RUNS_HEADER {
                return Err(bad(format!("header is not '{RUNS_HEADER}'")));
            }
            continue;
        }
        let fields: Vec<&str> = line.split(',').collect();
        if fields.len() != 12 {
            return Err(bad(format!("{} fields, expected 12", fields.len())));
        }
        let float = |i: usize| {
            fields[i]
                .parse::<f64>()
                .map_err(|_| bad(format!("field {} '{}' is not a number", i + 1, fields[i])))
        };
        let stat = |i: usize| -> Result<ErrorStat, SweepError> {
            Ok(ErrorStat {
                rms: float(i)?,
                max: float(i + 1)?,
            })
        };
        rows.push(RunRow {
            run: fields[0]
                .parse()
                .map_err(|_| bad(format!("run '{}' is not an index", fields[0])))?,
            airframe: fields[1].to_string(),
            link: fields[2].to_string(),
            seed: fields[3]
                .parse()
                .map_err(|_| bad(format!("seed '{}' is not a number", fields[3])))?,
            predictor: PredictorKind::parse(fields[4]).map_err(|e| bad(e.to_string()))?,
            errors: StateErrors {
                altitude_m: stat(6)?,
                climb_m_s: stat(8)?,
                accel_m_s2: stat(10)?,
            },
        });
    }
    Ok(rows)
}

/// Writes runs.csv, aggregate.json and campaign.json into `dir`; returns the aggregate.
pub fn write_outputs(
    dir: &Path,
    campaign: &CampaignFile,
    rows: &[RunRow],
) -> Result<Aggregate, SweepError> {
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    write_runs_csv(&dir.join(RUNS_FILE), rows)?;
    let aggregate = Aggregate::of(&campaign.fingerprint, &campaign.manifest, rows);
    write_json(&dir.join(AGGREGATE_FILE), &aggregate)?;
    // Last: a directory with campaign.json holds a finished shard, so a merge that polls
    // while shards are still running (the Kubernetes example) never reads half a shard.
    write_json(&dir.join(CAMPAIGN_FILE), campaign)?;
    Ok(aggregate)
}

/// Where a sharded run writes inside `--out`: `shard-I-of-N`.
pub fn shard_dir(out: &Path, shard: ShardSpec) -> PathBuf {
    if shard == ShardSpec::WHOLE {
        out.to_path_buf()
    } else {
        out.join(format!("shard-{}-of-{}", shard.index, shard.count))
    }
}

fn read_campaign_file(dir: &Path) -> Result<CampaignFile, SweepError> {
    let path = dir.join(CAMPAIGN_FILE);
    let text = std::fs::read_to_string(&path).map_err(io_err(&path))?;
    serde_json::from_str(&text).map_err(|e| SweepError::Format {
        path: path.display().to_string(),
        message: e.to_string(),
    })
}

/// The shard directories named by `dirs`: each is one, or holds `shard-*` directories.
pub fn shard_dirs(dirs: &[PathBuf]) -> Result<Vec<PathBuf>, SweepError> {
    let mut found = Vec::new();
    for dir in dirs {
        if dir.join(CAMPAIGN_FILE).exists() {
            found.push(dir.clone());
            continue;
        }
        let mut inner: Vec<PathBuf> = std::fs::read_dir(dir)
            .map_err(io_err(dir))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with("shard-"))
                    && p.join(CAMPAIGN_FILE).exists()
            })
            .collect();
        if inner.is_empty() {
            return Err(SweepError::Format {
                path: dir.display().to_string(),
                message: format!("neither a {CAMPAIGN_FILE} nor shard-* directories"),
            });
        }
        inner.sort();
        found.extend(inner);
    }
    Ok(found)
}

/// Reads shard directories and checks they are exactly the shards of one campaign; returns the
/// campaign.json of the whole and every row in combination order.
pub fn merge(dirs: &[PathBuf]) -> Result<(CampaignFile, Vec<RunRow>), SweepError> {
    let dirs = shard_dirs(dirs)?;
    let mut shards: BTreeMap<usize, (PathBuf, CampaignFile)> = BTreeMap::new();
    let mut first: Option<CampaignFile> = None;
    for dir in dirs {
        let file = read_campaign_file(&dir)?;
        let shown = dir.display().to_string();
        if let Some(f) = &first {
            if file.fingerprint != f.fingerprint || file.manifest != f.manifest {
                return Err(SweepError::MismatchedCampaign {
                    path: shown,
                    expected: f.fingerprint.clone(),
                    found: file.fingerprint,
                });
            }
            if file.shard.count != f.shard.count {
                return Err(SweepError::MismatchedShardCount {
                    path: shown,
                    index: file.shard.index,
                    count: file.shard.count,
                    expected: f.shard.count,
                });
            }
        } else {
            if file.fingerprint != file.manifest.fingerprint() {
                return Err(SweepError::Format {
                    path: shown,
                    message: "the fingerprint does not match the manifest".into(),
                });
            }
            first = Some(file.clone());
        }
        if let Some((other, _)) = shards.get(&file.shard.index) {
            return Err(SweepError::DuplicateShard {
                index: file.shard.index,
                count: file.shard.count,
                first: other.display().to_string(),
                second: shown,
            });
        }
        shards.insert(file.shard.index, (dir, file));
    }
    let Some(first) = first else {
        return Err(SweepError::Empty("no shard directory given".into()));
    };
    let count = first.shard.count;
    let missing: Vec<usize> = (0..count).filter(|i| !shards.contains_key(i)).collect();
    if !missing.is_empty() {
        return Err(SweepError::MissingShards { missing, count });
    }
    let mut rows = Vec::new();
    for (dir, file) in shards.values() {
        let path = dir.join(RUNS_FILE);
        let shard_rows = read_runs_csv(&path)?;
        if shard_rows.len() != file.rows {
            return Err(SweepError::Format {
                path: path.display().to_string(),
                message: format!(
                    "{} rows, but shard {} holds {} (an unfinished or truncated shard?)",
                    shard_rows.len(),
                    file.shard,
                    file.rows
                ),
            });
        }
        if let Some(r) = shard_rows.iter().find(|r| !file.shard.contains(r.run)) {
            return Err(SweepError::Format {
                path: path.display().to_string(),
                message: format!("run {} does not belong to shard {}", r.run, file.shard),
            });
        }
        rows.extend(shard_rows);
    }
    // Stable: the predictor order inside each flight stays as written.
    rows.sort_by_key(|r| r.run);
    Ok((CampaignFile::new(first.manifest, ShardSpec::WHOLE), rows))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(run: usize, predictor: PredictorKind, x: f64) -> RunRow {
        let stat = |rms: f64| ErrorStat {
            rms,
            max: rms * 3.0,
        };
        RunRow {
            run,
            airframe: "UCAV-A".into(),
            link: "paper".into(),
            seed: 1000 + run as u64,
            predictor,
            errors: StateErrors {
                altitude_m: stat(x),
                climb_m_s: stat(x / 7.0),
                accel_m_s2: stat(-0.0),
            },
        }
    }

    #[test]
    fn runs_csv_reads_back_to_the_same_rows_and_bytes() {
        let dir = std::env::temp_dir().join(format!("ucavlink-sweep-csv-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let rows = vec![
            row(0, PredictorKind::None, 0.1 + 0.2),
            row(0, PredictorKind::Learned, 1e-300),
            row(3, PredictorKind::Paper, f64::NAN),
            row(3, PredictorKind::AdaptiveSmith, f64::INFINITY),
        ];
        let (a, b) = (dir.join("a.csv"), dir.join("b.csv"));
        write_runs_csv(&a, &rows).unwrap();
        let back = read_runs_csv(&a).unwrap();
        write_runs_csv(&b, &back).unwrap();
        assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
        assert_eq!(back[1], rows[1]);
        assert!(back[2].errors.altitude_m.rms.is_nan());
        assert!(
            std::fs::read_to_string(&a)
                .unwrap()
                .contains(",paper,false,")
        );

        std::fs::write(&b, "run,seed\n").unwrap();
        assert!(matches!(read_runs_csv(&b), Err(SweepError::Format { .. })));
        let text = std::fs::read_to_string(&a)
            .unwrap()
            .replace("learned", "oracle");
        std::fs::write(&b, text).unwrap();
        let err = read_runs_csv(&b).unwrap_err().to_string();
        assert!(err.contains("b.csv:3"), "names file and line: {err}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
