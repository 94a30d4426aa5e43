//! `ucavlink sweep`: a Monte Carlo campaign over airframes × links × seeds on all cores (or one
//! shard of it, for Slurm arrays and Kubernetes Indexed Jobs), and `ucavlink sweep merge`.
use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};

use ucavlink::estimate::{EstimatorConfig, PredictorKind};
use ucavlink::link::LinkProfile;
use ucavlink::sim::Scenario;
use ucavlink::sweep::files::{self, CampaignFile};
use ucavlink::sweep::{self, Aggregate, Campaign, RunRow, ShardSpec};

#[derive(clap::Args, Debug)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct SweepArgs {
    #[command(subcommand)]
    pub action: Option<SweepAction>,
    #[command(flatten)]
    pub campaign: CampaignArgs,
}

#[derive(clap::Subcommand, Debug)]
pub enum SweepAction {
    /// Combine shard directories (or directories holding shard-* directories) into the output
    /// one unsharded run would have written.
    Merge(MergeArgs),
}

#[derive(clap::Args, Debug)]
pub struct MergeArgs {
    /// Shard directories, or directories holding shard-I-of-N directories.
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Skip the PNG plots.
    #[arg(long)]
    pub no_plots: bool,
}

#[derive(clap::Args, Debug)]
pub struct CampaignArgs {
    /// Airframes, comma-separated: built-in names (ucav-a or A, ucav-b or B, ucav-c) or TOML files.
    #[arg(long, default_value = "ucav-a,ucav-b")]
    pub airframe: String,
    /// Link profiles, comma-separated: built-in names (paper, zero, wsn, lossy) or TOML files.
    #[arg(long, default_value = "paper")]
    pub link: String,
    /// Predictors flown on every flight: `all`, `causal` (all but paper) or a comma-separated list.
    #[arg(long, default_value = "all")]
    pub predictor: String,
    /// Seeds added to the link profile's seeds: `1..1000` (inclusive), `7`, `1..10,20..30`.
    #[arg(long, required = true)]
    pub seeds: Option<String>,
    /// Scenario: built-in name (paper, step) or a TOML file.
    #[arg(long, default_value = "paper")]
    pub scenario: String,
    /// Estimator parameters (TOML); the paper's by default.
    #[arg(long)]
    pub estimator: Option<PathBuf>,
    /// Flight length, seconds (the scenario's by default).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Output directory (a shard writes into its shard-I-of-N directory inside it).
    #[arg(long, required = true)]
    pub out: Option<PathBuf>,
    /// Worker threads (default: one per core).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Run only the combinations with index % N == I. Without it, the shard comes from
    /// SLURM_ARRAY_TASK_ID/SLURM_ARRAY_TASK_COUNT or JOB_COMPLETION_INDEX.
    #[arg(long)]
    pub shard: Option<String>,
    /// The shard count that goes with Kubernetes' JOB_COMPLETION_INDEX (or UCAVLINK_SHARD_COUNT).
    #[arg(long)]
    pub shard_count: Option<usize>,
    /// Skip the PNG plots (shards never plot; the merge does).
    #[arg(long)]
    pub no_plots: bool,
}

pub fn run(args: SweepArgs) -> Result<()> {
    match args.action {
        Some(SweepAction::Merge(m)) => run_merge(m),
        None => run_campaign(args.campaign),
    }
}

fn list(text: &str) -> impl Iterator<Item = &str> {
    text.split(',').map(str::trim).filter(|s| !s.is_empty())
}

fn parse_predictors(text: &str) -> Result<Vec<PredictorKind>> {
    if text.trim() == "causal" {
        return Ok(PredictorKind::ALL
            .into_iter()
            .filter(|k| k.is_causal())
            .collect());
    }
    super::sim::parse_predictors(text)
}

/// The campaign the flags describe.
pub fn campaign_of(args: &CampaignArgs) -> Result<Campaign> {
    let airframes = list(&args.airframe)
        .map(|a| sweep::load_airframe(a).with_context(|| format!("--airframe {a}")))
        .collect::<Result<_>>()?;
    let links = list(&args.link)
        .map(|l| LinkProfile::load(l).with_context(|| format!("--link {l}")))
        .collect::<Result<_>>()?;
    let estimator = match &args.estimator {
        Some(path) => EstimatorConfig::load(&path.to_string_lossy())?,
        None => EstimatorConfig::default(),
    };
    let campaign = Campaign {
        airframes,
        links,
        scenario: Scenario::load(&args.scenario)?,
        estimator,
        predictors: parse_predictors(&args.predictor)?,
        seeds: sweep::parse_seeds(args.seeds.as_deref().unwrap_or_default())?,
        duration_s: args.duration,
        window_start_s: 3.0,
    };
    campaign.validate()?;
    Ok(campaign)
}

fn progress_bar(flights: usize) -> indicatif::ProgressBar {
    if !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(flights as u64);
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{spinner} flights [{bar:40}] {pos}/{len} {elapsed} (eta {eta})",
    ) {
        bar.set_style(style);
    }
    bar
}

fn run_campaign(args: CampaignArgs) -> Result<()> {
    let campaign = campaign_of(&args)?;
    let env = |name: &str| std::env::var(name).ok();
    let shard = ShardSpec::resolve(args.shard.as_deref(), args.shard_count, &env)?;
    let out = files::shard_dir(args.out.as_deref().unwrap_or("out/sweep".as_ref()), shard);
    let file = CampaignFile::new(campaign.manifest(), shard);
    std::fs::create_dir_all(&out)
        .with_context(|| format!("cannot create output directory {}", out.display()))?;
    eprintln!(
        "campaign {}: {} flights ({} airframe(s) × {} link(s) × {} seed(s)), shard {shard}: {} flights",
        file.fingerprint.get(..12).unwrap_or(&file.fingerprint),
        campaign.len(),
        campaign.airframes.len(),
        campaign.links.len(),
        campaign.seeds.len(),
        file.flights
    );
    let bar = progress_bar(file.flights);
    let started = Instant::now();
    let rows = campaign.run(shard, args.threads, &|| bar.inc(1))?;
    let wall_s = started.elapsed().as_secs_f64();
    bar.finish_and_clear();
    let plots = !args.no_plots && shard == ShardSpec::WHOLE;
    let aggregate = write(&out, &file, &rows, plots)?;
    print_table(&aggregate);
    println!(
        "{} flights in {wall_s:.1} s: {:.2} flights/s",
        file.flights,
        file.flights as f64 / wall_s.max(1e-9)
    );
    Ok(())
}

fn write(
    out: &std::path::Path,
    file: &CampaignFile,
    rows: &[RunRow],
    plots: bool,
) -> Result<Aggregate> {
    let aggregate = files::write_outputs(out, file, rows)?;
    for name in [
        files::CAMPAIGN_FILE,
        files::RUNS_FILE,
        files::AGGREGATE_FILE,
    ] {
        println!("wrote {}", out.join(name).display());
    }
    if plots {
        for p in sweep::plot::write_plots(out, rows)? {
            println!("wrote {}", p.display());
        }
    }
    Ok(aggregate)
}

fn print_table(aggregate: &Aggregate) {
    println!(
        "{:<16} {:>7}  {:>22}  {:>22}  {:>22}",
        "predictor",
        "flights",
        "H RMS med/p95 [m]",
        "Vy RMS med/p95 [m/s]",
        "ay RMS med/p95 [m/s2]"
    );
    for g in &aggregate.overall {
        let e = &g.errors;
        let cell = |d: &sweep::aggregate::Distribution| format!("{:.4} / {:.4}", d.median, d.p95);
        println!(
            "{:<16} {:>7}  {:>22}  {:>22}  {:>22}{}",
            g.predictor,
            g.count,
            cell(&e.altitude_m.rms),
            cell(&e.climb_m_s.rms),
            cell(&e.accel_m_s2.rms),
            if g.causal { "" } else { "  (not causal)" }
        );
    }
}

fn run_merge(args: MergeArgs) -> Result<()> {
    let (file, rows) = files::merge(&args.dirs)?;
    let aggregate = write(&args.out, &file, &rows, !args.no_plots)?;
    print_table(&aggregate);
    println!(
        "merged {} flights of campaign {}",
        file.flights,
        file.fingerprint.get(..12).unwrap_or(&file.fingerprint)
    );
    Ok(())
}
