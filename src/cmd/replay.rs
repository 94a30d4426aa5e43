//! `ucavlink replay LOG`: offline scoring of every predictor on a captured log. (A paced live
//! replay to ground stations is `ucavlink gateway --vehicle tlog:LOG --speed X`.)
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};

use ucavlink::estimate::{EstimatorConfig, PredictorKind};
use ucavlink::link::LinkProfile;
use ucavlink::offline::output::{self, Summary};
use ucavlink::replay::score::{self, ReplayResult, ReplaySpec};

use super::sim::parse_predictors;

#[derive(clap::Args, Debug)]
pub struct ReplayArgs {
    /// The tlog to replay.
    pub log: PathBuf,
    /// Link profile: built-in name (paper, zero, wsn, lossy) or a TOML file.
    #[arg(long, default_value = "paper")]
    pub link: String,
    /// A predictor name, a comma-separated list, or `all` (offline scoring).
    #[arg(long, default_value = "all")]
    pub predictor: String,
    /// Estimator parameters (TOML); the built-in ones by default.
    #[arg(long)]
    pub estimator: Option<PathBuf>,
    /// Output directory (offline scoring).
    #[arg(long, default_value = "out/replay")]
    pub out: PathBuf,
    /// Added to every seed of the link profile.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The ground station's query interval, s (offline scoring).
    #[arg(long, default_value_t = 0.02)]
    pub query_step: f64,
    /// Start the replay's clock (the emulated link's delay sequence, the scoring window) at this
    /// Unix time, s, instead of the log's first record: a live gateway's start, to replay its
    /// flight on the delay sequence it flew (not after the first record).
    #[arg(long, value_name = "UNIX_S")]
    pub clock_start_unix: Option<f64>,
    /// Score only the instants between these two Unix times, s: a live ground station's
    /// window (tools/jsbsim_bridge records the one it scored), to score what it scored.
    #[arg(long, value_name = "FROM,UNTIL", value_delimiter = ',')]
    pub score_window_unix: Option<Vec<f64>>,
    /// Skip the PNG plots.
    #[arg(long)]
    pub no_plots: bool,
}

pub fn run(args: ReplayArgs) -> Result<()> {
    let link = LinkProfile::load(&args.link)?;
    let estimator = match &args.estimator {
        Some(path) => EstimatorConfig::load(&path.to_string_lossy())?,
        None => EstimatorConfig::default(),
    };
    let predictors = parse_predictors(&args.predictor)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create output directory {}", args.out.display()))?;
    let started = Instant::now();
    let clock_start_us = match args.clock_start_unix {
        Some(s) if s.is_finite() && s >= 0.0 => Some((s * 1e6).round() as u64),
        Some(s) => anyhow::bail!("--clock-start-unix {s}: not a Unix time"),
        None => None,
    };
    let log = score::load_log_from(&args.log, clock_start_us)?;
    let mut spec = ReplaySpec::new(link, predictors);
    spec.estimator = estimator;
    spec.seed = args.seed;
    spec.query_step_s = args.query_step;
    spec.compensated_tlog = Some(args.out.join("compensated.tlog"));
    if let Some(window) = &args.score_window_unix {
        // (the replay's clock counts from the log's first timestamp, or the one given)
        let first_s = log.first_timestamp_us as f64 * 1e-6;
        match window.as_slice() {
            &[from, until] => spec.score_window_s = Some((from - first_s, until - first_s)),
            _ => anyhow::bail!("--score-window-unix wants FROM,UNTIL"),
        }
    }
    let bar = progress_bar(log.duration_s());
    let result = score::run_replay(&log, &spec, &mut |f| bar.set_position((f * 1000.0) as u64))?;
    let wall_s = started.elapsed().as_secs_f64();
    bar.finish_and_clear();
    print_report(&result, wall_s);
    write_outputs(&args, &result)
}

fn print_report(result: &ReplayResult, wall_s: f64) {
    let e = &result.experiment;
    let s = &result.tlog_stats;
    println!(
        "{}: {} records ({} bad-CRC frames, {} bytes skipped), vehicle {}, {:.1} s",
        e.scenario,
        result.records,
        s.bad_crc_frames,
        s.skipped_bytes(),
        e.airframe,
        e.duration_s
    );
    print!("{}", result.sources.text());
    println!("pilot commands: {}", result.commands);
    for w in &e.warnings {
        eprintln!("warning: {w}");
    }
    print!("{}", output::error_table(e));
    let default = PredictorKind::default_causal();
    if e.errors_of(default).is_some() {
        let line: Vec<String> = result
            .improvement_pct(default)
            .iter()
            .map(|(state, pct)| format!("{state} {pct:+.1} %"))
            .collect();
        println!(
            "default predictor `{default}` vs none (RMS improvement): {}",
            line.join(", ")
        );
    }
    println!(
        "replayed {:.1} s of log in {:.3} s ({:.0}x real time), {} queries scored",
        e.duration_s,
        wall_s,
        e.duration_s / wall_s.max(1e-9),
        result.scored_queries
    );
}

fn write_outputs(args: &ReplayArgs, result: &ReplayResult) -> Result<()> {
    #[derive(serde::Serialize)]
    struct ReplaySummary<'a> {
        #[serde(flatten)]
        sim: Summary,
        replay: score::ReplayReport<'a>,
    }
    let e = &result.experiment;
    output::write_trace_csv(&args.out.join("trace.csv"), e)?;
    output::write_json(
        &args.out.join("summary.json"),
        &ReplaySummary {
            sim: Summary::new(e, args.seed, None),
            replay: result.report(),
        },
    )?;
    let mut written = vec![
        args.out.join("trace.csv"),
        args.out.join("summary.json"),
        args.out.join("compensated.tlog"),
    ];
    if !args.no_plots {
        written.extend(ucavlink::replay::score::write_replay_plots(
            &args.out, result,
        )?);
    }
    for p in written {
        println!("wrote {}", p.display());
    }
    Ok(())
}

fn progress_bar(log_duration_s: f64) -> indicatif::ProgressBar {
    // Short logs finish before a bar would be read.
    if log_duration_s < 60.0 {
        return indicatif::ProgressBar::hidden();
    }
    super::sim::progress_bar("replaying")
}
