//! Speed of the offline simulation (issue 2): the whole paper scenario (100 s at 1 kHz, truth
//! plus every predictor, one airframe) as a multiple of real time, and the per-sample cost of
//! each predictor, measured against a truth-only run in the same process.
//!
//! `cargo bench --bench paper_scenario` (add `-- --quick` for one repetition). Prints a table
//! and writes `target/bench/paper_scenario.json`. `-- --rms [DIR]` prints the RMS table instead
//! (and its change against earlier `sim --out DIR/<airframe>` runs); `-- --profile NAME[,NAME…]`
//! runs truth plus those predictors (for a profiler); `-- --only NAME` times one predictor alone, fed a
//! recorded flight.
mod common;
use common::thread_cpu_s;

use ucavlink::estimate::{EstimatorConfig, PredictorKind};
use ucavlink::link::LinkProfile;
use ucavlink::offline::run::{ExperimentSpec, run_experiment};
use ucavlink::sim::{Airframe, Scenario};

fn spec(airframe: &str, predictors: Vec<PredictorKind>) -> ExperimentSpec {
    ExperimentSpec {
        airframe: Airframe::load(airframe).expect("built-in airframe"),
        scenario: Scenario::load("paper").expect("built-in scenario"),
        link: LinkProfile::load("paper").expect("built-in link"),
        estimator: EstimatorConfig::default(),
        predictors,
        seed: 0,
        window_start_s: 3.0,
        // Keep the trace small: the benchmark measures computation, not memory traffic.
        record_every: 1000,
        duration_s: None,
    }
}

/// Best thread CPU time of `reps` runs, seconds.
fn time_run(s: &ExperimentSpec, reps: usize) -> f64 {
    (0..reps)
        .map(|_| {
            let c0 = thread_cpu_s();
            let r = run_experiment(s, &mut |_| {}).expect("paper scenario runs");
            std::hint::black_box(&r);
            thread_cpu_s() - c0
        })
        .fold(f64::INFINITY, f64::min)
}

/// µs per 1 ms sample of `kind` alone, fed the inputs of a recorded paper flight (the newest
/// sample time s_eff(t_k) = max(s_eff(t_{k−1}), t_k − τ_d(t_k)) rebuilt from the trace).
fn predictor_only_us(airframe: &str, kind: PredictorKind, reps: usize) -> f64 {
    let mut s = spec(airframe, vec![]);
    s.record_every = 1;
    let flight = run_experiment(&s, &mut |_| {}).expect("paper scenario runs");
    let tr = &flight.trace;
    let mut sample_times = Vec::with_capacity(tr.t_s.len());
    let mut newest = f64::NEG_INFINITY;
    for (t, d) in tr.t_s.iter().zip(&tr.delay_s) {
        newest = newest.max(t - d);
        sample_times.push(newest);
    }
    let initial = tr.truth[0];
    let max_delay_s = s.link.max_round_trip_s();
    (0..reps)
        .map(|_| {
            let mut p = ucavlink::estimate::build(kind, &s.estimator, initial, max_delay_s)
                .expect("predictor builds");
            let c0 = thread_cpu_s();
            let mut sum = 0.0;
            for (k, (&t, &s)) in tr.t_s.iter().zip(&sample_times).enumerate() {
                p.on_command(t, tr.command_m_s2[k]);
                p.on_sample(s, tr.delayed[k]);
                if !kind.is_causal() {
                    p.on_truth(t, tr.truth[k]);
                }
                sum += p.predict(t).accel_m_s2;
            }
            std::hint::black_box(sum);
            (thread_cpu_s() - c0) / tr.t_s.len() as f64 * 1e6
        })
        .fold(f64::INFINITY, f64::min)
}

/// `--rms [DIR]`: the RMS table of every predictor on ucav-a/b/c (the behaviour an
/// optimisation must keep); with DIR (the `--out` of earlier `sim --airframe X` runs, one
/// subdirectory per airframe, or of `--rms-save DIR`), each RMS's change against
/// DIR/X/summary.json in %. `--rms-save DIR` writes those files.
fn rms_table(before_dir: Option<&str>, save_dir: Option<&str>) {
    let mut worst_pct: f64 = 0.0;
    for airframe in ["ucav-a", "ucav-b", "ucav-c"] {
        let r = run_experiment(&spec(airframe, PredictorKind::ALL.to_vec()), &mut |_| {})
            .expect("paper scenario runs");
        let before: Option<serde_json::Value> = before_dir.and_then(|d| {
            let text = std::fs::read_to_string(format!("{d}/{airframe}/summary.json")).ok()?;
            serde_json::from_str(&text).ok()
        });
        if let Some(dir) = save_dir {
            let errors: serde_json::Map<String, serde_json::Value> = r
                .predictors
                .iter()
                .zip(&r.errors)
                .map(|(k, e)| (k.name().to_string(), serde_json::json!(e)))
                .collect();
            let path = format!("{dir}/{airframe}");
            let _ = std::fs::create_dir_all(&path);
            let _ = std::fs::write(
                format!("{path}/summary.json"),
                serde_json::json!({ "errors": errors }).to_string(),
            );
        }
        println!("{airframe}: RMS H [m], Vy [m/s], ay [m/s2] (change vs before, %)");
        for (kind, e) in r.predictors.iter().zip(&r.errors) {
            let mut line = format!("  {:<16}", kind.name());
            for (state, stat) in ["H", "Vy", "ay"].iter().zip(e.as_array()) {
                let old = before
                    .as_ref()
                    .and_then(|b| b["errors"][kind.name()][*state]["rms"].as_f64());
                match old {
                    Some(old) => {
                        let pct = (stat.rms - old) / old * 100.0;
                        worst_pct = worst_pct.max(pct);
                        line += &format!(" {:>10.4e} ({pct:+.3})", stat.rms);
                    }
                    None => line += &format!(" {:>10.4e}", stat.rms),
                }
            }
            println!("{line}");
        }
    }
    if before_dir.is_some() {
        println!("largest RMS increase: {worst_pct:+.3} %");
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let value_of = |flag: &str| {
        let i = args.iter().position(|a| a == flag)?;
        Some(args.get(i + 1).filter(|a| !a.starts_with("--")).cloned())
    };
    let (compare, save) = (value_of("--rms"), value_of("--rms-save"));
    if compare.is_some() || save.is_some() {
        rms_table(compare.flatten().as_deref(), save.flatten().as_deref());
        return;
    }
    // `--profile NAME[,NAME…]`: truth plus those predictors, five times (for `perf record`,
    // or to time a subset).
    if let Some(Some(names)) = value_of("--profile") {
        let kinds = names
            .split(',')
            .map(|n| PredictorKind::parse(n).expect("a predictor name"))
            .collect();
        let seconds = time_run(&spec("ucav-a", kinds), 5);
        println!(
            "{names}: {:.1} ms ({:.0}x real time; truth + {names}, best of 5)",
            seconds * 1e3,
            100.0 / seconds
        );
        return;
    }
    // `--only NAME`: one predictor fed the recorded flight, without the truth simulation
    // (a quicker, steadier measure of its own cost while optimising it).
    if let Some(Some(name)) = value_of("--only") {
        let kind = PredictorKind::parse(&name).expect("a predictor name");
        for airframe in ["ucav-a", "ucav-b"] {
            let us = predictor_only_us(airframe, kind, 9);
            println!("{airframe}: {name} alone {us:.3} us/sample (best of 9)");
        }
        return;
    }
    // `cargo test --all-targets` runs bench binaries without `--bench`: a smoke run only.
    if !args.iter().any(|a| a == "--bench") {
        let mut smoke = spec("ucav-a", PredictorKind::ALL.to_vec());
        smoke.duration_s = Some(2.0);
        let r = run_experiment(&smoke, &mut |_| {}).expect("paper scenario runs");
        assert_eq!(r.errors.len(), PredictorKind::ALL.len());
        println!("paper_scenario: smoke run ok (use `cargo bench --bench paper_scenario`)");
        return;
    }
    let quick = args.iter().any(|a| a == "--quick");
    let reps = if quick { 1 } else { 5 };
    let mut rows = Vec::new();
    println!("paper scenario, 100 s at 1 kHz, thread CPU time (best of {reps})");
    for airframe in ["ucav-a", "ucav-b"] {
        let truth_only = time_run(&spec(airframe, vec![]), reps);
        let all = time_run(&spec(airframe, PredictorKind::ALL.to_vec()), reps);
        let steps = 100_000.0;
        println!(
            "{airframe}: truth only {:.1} ms ({:.0}x real time); truth + all {} predictors {:.1} ms ({:.0}x real time)",
            truth_only * 1e3,
            100.0 / truth_only,
            PredictorKind::ALL.len(),
            all * 1e3,
            100.0 / all
        );
        for kind in PredictorKind::ALL.iter().copied() {
            let with = time_run(&spec(airframe, vec![kind]), reps);
            let per_sample_us = (with - truth_only).max(0.0) / steps * 1e6;
            println!(
                "  {:<16} {:>8.3} us/sample  ({:.2}x the truth-only run)",
                kind.name(),
                per_sample_us,
                with / truth_only
            );
            rows.push(serde_json::json!({
                "airframe": airframe, "predictor": kind.name(),
                "per_sample_us": per_sample_us, "ratio_vs_truth_only": with / truth_only,
                "default": kind == PredictorKind::default_causal(),
            }));
        }
        rows.push(serde_json::json!({
            "airframe": airframe, "truth_only_s": truth_only, "all_predictors_s": all,
            "real_time_factor_all": 100.0 / all, "real_time_factor_truth_only": 100.0 / truth_only,
        }));
    }
    let dir = std::path::Path::new("target/bench");
    if std::fs::create_dir_all(dir).is_ok() {
        let _ = std::fs::write(
            dir.join("paper_scenario.json"),
            serde_json::to_string_pretty(&rows).unwrap_or_default(),
        );
    }
}
