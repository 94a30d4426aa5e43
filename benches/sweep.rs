//! Throughput of `ucavlink sweep` (issue 5): a campaign of the README's shape (both airframes,
//! the paper link, every causal predictor, 100 s flights) on 1 and on 2 threads; prints flights
//! per second, CPU per flight, the 1 → 2 thread speed-up and the projected time of the
//! 1000-flight campaign, and writes `target/bench/sweep.json`.
//!
//! `cargo bench --bench sweep` (40 flights); `-- --flights 1000 --threads 2` for the full
//! campaign; `--duration S` shortens the flights; `--predictors none` (or a list) changes what
//! each flight carries.
use std::time::Instant;

use ucavlink::estimate::{EstimatorConfig, PredictorKind};
use ucavlink::link::LinkProfile;
use ucavlink::sim::Scenario;
use ucavlink::sweep::{Campaign, ShardSpec, load_airframe};

/// User + system CPU time of the whole process (every worker thread), seconds.
fn process_cpu_s() -> f64 {
    // SAFETY: getrusage fills the struct we own; zeroed is a valid rusage.
    let usage = unsafe {
        let mut usage: libc::rusage = std::mem::zeroed();
        libc::getrusage(libc::RUSAGE_SELF, &mut usage);
        usage
    };
    let seconds = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    seconds(usage.ru_utime) + seconds(usage.ru_stime)
}

fn flag<T: std::str::FromStr>(args: &[String], name: &str) -> Option<T> {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
}

fn campaign(flights: usize, duration_s: f64, predictors: Vec<PredictorKind>) -> Campaign {
    Campaign {
        airframes: vec![
            load_airframe("ucav-a").expect("built-in airframe"),
            load_airframe("ucav-b").expect("built-in airframe"),
        ],
        links: vec![LinkProfile::load("paper").expect("built-in link")],
        scenario: Scenario::load("paper").expect("built-in scenario"),
        estimator: EstimatorConfig::default(),
        predictors,
        seeds: (1..=flights.div_ceil(2) as u64).collect(),
        duration_s: Some(duration_s),
        window_start_s: 3.0,
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let flights: usize = flag(&args, "--flights").unwrap_or(40);
    let duration_s: f64 = flag(&args, "--duration").unwrap_or(100.0);
    let threads: Vec<usize> = flag::<String>(&args, "--threads")
        .map(|t| t.split(',').filter_map(|n| n.trim().parse().ok()).collect())
        .unwrap_or_else(|| vec![1, 2]);
    // `--predictors none` measures the simulation and link alone (the floor of a flight).
    let predictors = match flag::<String>(&args, "--predictors") {
        Some(list) => list
            .split(',')
            .map(|n| PredictorKind::parse(n).expect("a predictor name"))
            .collect(),
        None => PredictorKind::ALL
            .into_iter()
            .filter(|k| k.is_causal())
            .collect(),
    };
    let c = campaign(flights, duration_s, predictors);
    println!(
        "sweep: {} flights (2 airframes × paper link × {} seeds), {} predictors, {duration_s} s each",
        c.len(),
        c.seeds.len(),
        c.predictors.len()
    );
    let mut results = Vec::new();
    let mut reference = None;
    for &n in &threads {
        let (t0, cpu0) = (Instant::now(), process_cpu_s());
        let rows = c
            .run(ShardSpec::WHOLE, Some(n), &|| {})
            .expect("campaign runs");
        let (wall_s, cpu_s) = (t0.elapsed().as_secs_f64(), process_cpu_s() - cpu0);
        // Same rows whatever the thread count.
        match &reference {
            None => reference = Some(rows),
            Some(r) => assert_eq!(r, &rows, "rows differ between thread counts"),
        }
        let per_s = c.len() as f64 / wall_s;
        println!(
            "  {n} thread(s): {wall_s:.1} s wall, {cpu_s:.1} s CPU ({:.3} s CPU/flight): {per_s:.2} flights/s; \
             1000 flights ≈ {:.1} min",
            cpu_s / c.len() as f64,
            1000.0 / per_s / 60.0
        );
        results.push((n, wall_s, cpu_s, per_s));
    }
    let speedup = match (results.first(), results.last()) {
        (Some(a), Some(b)) if results.len() > 1 => b.3 / a.3,
        _ => f64::NAN,
    };
    if speedup.is_finite() {
        println!(
            "  speed-up {} → {} threads: {speedup:.2}x",
            results[0].0,
            results[results.len() - 1].0
        );
    }
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!("  load average during the run: {}", load.trim());
    let json = serde_json::json!({
        "flights": c.len(),
        "duration_s": duration_s,
        "predictors": c.predictors.iter().map(|k| k.name()).collect::<Vec<_>>(),
        "runs": results.iter().map(|(n, wall, cpu, per_s)| serde_json::json!({
            "threads": n, "wall_s": wall, "cpu_s": cpu, "flights_per_s": per_s,
            "projected_1000_flights_min": 1000.0 / per_s / 60.0,
        })).collect::<Vec<_>>(),
        "speedup": if speedup.is_finite() { Some(speedup) } else { None },
        "loadavg": load.trim(),
    });
    let dir = std::path::Path::new("target/bench");
    if std::fs::create_dir_all(dir).is_ok() {
        let _ = std::fs::write(
            dir.join("sweep.json"),
            serde_json::to_string_pretty(&json).unwrap_or_default(),
        );
    }
}
