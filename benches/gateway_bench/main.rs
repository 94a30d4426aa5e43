//! Gateway benchmarks (`cargo bench --bench gateway_bench`): throughput with < 1 % loss, CPU per
//! frame, added latency, delay-release error, reordering, and the cost of the built-in vehicle,
//! each beside a plain tokio UDP forwarder and bare loopback measured in the same run. Prints a
//! table and writes JSON (`--json FILE`, default `target/bench/gateway_bench.json`).
//!
//! Options after `--`: `--quick` (shorter runs),
//! `--only timers,rates,release,forwarder,gateway,vehicle,formation` (`rates`: the forwarder
//! and the gateway with compensation off and on, interleaved at each of [`RATES`]; `release`:
//! the release error on a constant 50 ms link, also part of `gateway`), `--vehicles N` (the formation's size,
//! default 50), `--json FILE`. Run without `--bench` (as `cargo test` does) it only checks itself briefly.

mod clock;
mod formation;
mod forwarder;
mod load;
mod targets;
#[path = "../../tests/interop_support/timer_probe.rs"]
mod timer_probe;
mod timers;

use std::collections::BTreeMap;
use std::time::Duration;

use serde_json::{Value, json};

use load::{LoadSpec, Sink, percentile};
use targets::{LinkChoice, Target, TargetKind};

/// Rates tried for the highest rate with < 1 % loss, in frames per second.
const SWEEP_RATES: [f64; 9] = [10e3, 25e3, 50e3, 100e3, 150e3, 200e3, 250e3, 300e3, 400e3];
const LOSS_LIMIT_PCT: f64 = 1.0;
/// Rates at which the forwarder and the gateway are compared side by side, frames/s.
const RATES: [f64; 4] = [10e3, 50e3, 100e3, 200e3];
/// The constant delay of the release-error runs (one direction).
const CONSTANT_DELAY_MS: f64 = 50.0;

struct Options {
    quick: bool,
    /// Size of the formation measured (issue 5: 50).
    vehicles: usize,
    only: Option<Vec<String>>,
    json_path: String,
}

impl Options {
    fn parse(args: &[String]) -> Result<Self, String> {
        let mut options = Self {
            quick: false,
            vehicles: 50,
            only: None,
            json_path: "target/bench/gateway_bench.json".to_string(),
        };
        let mut it = args.iter();
        while let Some(arg) = it.next() {
            match arg.as_str() {
                "--bench" => {}
                "--quick" => options.quick = true,
                "--only" => {
                    let list = it.next().ok_or("--only needs a list")?;
                    options.only = Some(list.split(',').map(str::to_string).collect());
                }
                "--vehicles" => {
                    let n = it.next().ok_or("--vehicles needs a number")?;
                    options.vehicles = n.parse().map_err(|_| format!("--vehicles {n:?}"))?;
                }
                "--json" => options.json_path = it.next().ok_or("--json needs a file")?.clone(),
                other => return Err(format!("unknown argument {other:?}")),
            }
        }
        Ok(options)
    }

    fn wants(&self, part: &str) -> bool {
        self.only
            .as_ref()
            .is_none_or(|only| only.iter().any(|p| p == part))
    }

    fn run_s(&self) -> f64 {
        if self.quick { 0.5 } else { 1.0 }
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.first().map(String::as_str) == Some("--forwarder") {
        std::process::exit(forwarder_child(&args[1..]));
    }
    if !args.iter().any(|a| a == "--bench") {
        std::process::exit(self_check());
    }
    let options = match Options::parse(&args) {
        Ok(o) => o,
        Err(e) => {
            eprintln!("gateway_bench: {e}");
            std::process::exit(2);
        }
    };
    match run(&options) {
        Ok(()) => {}
        Err(e) => {
            eprintln!("gateway_bench: {e}");
            std::process::exit(1);
        }
    }
}

/// `--forwarder LISTEN TO READY_FILE`: the baseline, as a child process.
fn forwarder_child(args: &[String]) -> i32 {
    let parsed = (|| {
        let listen = args.first()?.parse().ok()?;
        let to = args.get(1)?.parse().ok()?;
        Some((listen, to, args.get(2)?.clone()))
    })();
    let Some((listen, to, ready)) = parsed else {
        eprintln!("usage: gateway_bench --forwarder LISTEN TO READY_FILE");
        return 2;
    };
    match forwarder::run(listen, to, &ready) {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("forwarder: {e}");
            1
        }
    }
}

/// What `cargo test --all-targets` runs: the frame codec and one short forwarder run, no timing.
fn self_check() -> i32 {
    let mut frame = [0u8; load::LOAD_FRAME_LEN];
    load::encode_load_frame(7, 0x1234_5678_9abc, 42_000, &mut frame);
    // An independent decode: the crate's parser must see a MEMORY_VECT with a valid CRC.
    use mavlink::Message;
    use mavlink::dialects::ardupilotmega::MavMessage;
    let payload_end = frame.len() - 2;
    let crc = mavlink::calculate_crc(&frame[1..payload_end], MavMessage::extra_crc(249));
    let crc_ok = frame[payload_end..] == crc.to_le_bytes();
    let parsed = MavMessage::parse(mavlink::MavlinkVersion::V2, 249, &frame[10..payload_end]);
    let mut seen = Vec::new();
    load::decode_load_frames(&[&frame[..], &[0x55], &frame[..]].concat(), |r, s, t| {
        seen.push((r, s, t))
    });
    let codec_ok = crc_ok
        && frame[5] == load::LOAD_SYSID
        && matches!(parsed, Ok(MavMessage::MEMORY_VECT(_)))
        && seen == vec![(7, 0x1234_5678_9abc, 42_000); 2];
    let forwarded = Sink::bind().and_then(|sink| {
        let target = Target::start(TargetKind::Forwarder, sink.addr())?;
        let spec = LoadSpec {
            rate_per_s: 2000.0,
            duration_s: 0.25,
        };
        let report = measure(&sink, &target, 1, spec, Duration::from_millis(200))?;
        Ok(report.unique)
    });
    match (codec_ok, forwarded) {
        (true, Ok(n)) if n > 0 => {
            println!("gateway_bench self-check: codec ok, forwarder carried {n}/500 frames");
            println!("(run the benchmarks with `cargo bench --bench gateway_bench`)");
            0
        }
        (codec_ok, result) => {
            eprintln!("gateway_bench self-check failed: codec ok {codec_ok}, forwarder {result:?}");
            1
        }
    }
}

/// One load run's figures.
#[derive(Clone, Debug)]
struct RunFigures {
    rate_per_s: f64,
    sent: u64,
    achieved_send_rate: f64,
    unique: u64,
    duplicates: u64,
    loss_pct: f64,
    reordered_pct: f64,
    latency_p50_us: f64,
    latency_p99_us: f64,
    latency_max_us: f64,
    cpu_us_per_frame: Option<f64>,
}

impl RunFigures {
    fn to_json(&self) -> Value {
        json!({
            "rate_per_s": self.rate_per_s, "sent": self.sent,
            "achieved_send_rate_per_s": self.achieved_send_rate.round(),
            "received_unique": self.unique, "duplicates": self.duplicates,
            "loss_pct": self.loss_pct, "reordered_pct": self.reordered_pct,
            "latency_p50_us": self.latency_p50_us, "latency_p99_us": self.latency_p99_us,
            "latency_max_us": self.latency_max_us, "cpu_us_per_frame": self.cpu_us_per_frame,
        })
    }
}

fn measure(
    sink: &Sink,
    target: &Target,
    run_id: u16,
    spec: LoadSpec,
    drain: Duration,
) -> std::io::Result<RunFigures> {
    let sender = load::bind_loopback_large_buffers()?;
    let run = sink.start_run(run_id, spec.frame_count())?;
    let cpu_before = target.usage().map(|u| u.cpu_s);
    let achieved = load::send_paced(&sender, target.ingress, run_id, spec);
    let report = run.finish(drain);
    let cpu_after = target.usage().map(|u| u.cpu_s);
    let mut lat = report.latencies_ns.clone();
    lat.sort_unstable();
    let us = |p: f64| percentile(&lat, p).map_or(f64::NAN, |ns| ns as f64 / 1e3);
    let sent = spec.frame_count();
    Ok(RunFigures {
        rate_per_s: spec.rate_per_s,
        sent,
        achieved_send_rate: achieved,
        unique: report.unique,
        duplicates: report.received - report.unique,
        loss_pct: 100.0 * (sent - report.unique.min(sent)) as f64 / sent.max(1) as f64,
        reordered_pct: 100.0 * report.reordered as f64 / report.received.max(1) as f64,
        latency_p50_us: us(50.0),
        latency_p99_us: us(99.0),
        latency_max_us: us(100.0),
        cpu_us_per_frame: match (cpu_before, cpu_after) {
            (Some(b), Some(a)) if report.unique > 0 => Some((a - b) * 1e6 / report.unique as f64),
            _ => None,
        },
    })
}

/// Sweeps [`SWEEP_RATES`] upward until loss reaches the limit; returns every run and the
/// highest rate under the limit.
fn sweep(
    sink: &Sink,
    target: &Target,
    run_id: &mut u16,
    run_s: f64,
    drain: Duration,
) -> std::io::Result<(Vec<RunFigures>, Option<f64>)> {
    let mut runs = Vec::new();
    let mut best = None;
    for rate in SWEEP_RATES {
        *run_id += 1;
        let spec = LoadSpec {
            rate_per_s: rate,
            duration_s: run_s,
        };
        let fig = measure(sink, target, *run_id, spec, drain)?;
        eprintln!(
            "  {:<28} {:>7.0}/s sent {:>7.0}/s  loss {:6.2} %",
            target.name, rate, fig.achieved_send_rate, fig.loss_pct
        );
        let pass = fig.loss_pct < LOSS_LIMIT_PCT && fig.achieved_send_rate > 0.9 * rate;
        runs.push(fig);
        if !pass {
            break;
        }
        best = Some(rate);
    }
    Ok((runs, best))
}

fn run(options: &Options) -> Result<(), String> {
    let io = |e: std::io::Error| e.to_string();
    let mut results = serde_json::Map::new();
    let mut timer_table = Table::default();
    let mut table = Table::default();
    let run_s = options.run_s();
    let mut run_id = 0u16;

    if options.wants("timers") {
        eprintln!("timers: release lateness of three schedulers, constant {CONSTANT_DELAY_MS} ms");
        let mut out = Vec::new();
        for rate in [1e3, 10e3] {
            let spec = LoadSpec {
                rate_per_s: rate,
                duration_s: 2.0 * run_s,
            };
            let delay_ns = (CONSTANT_DELAY_MS * 1e6) as u64;
            for report in [
                timers::dedicated_thread(spec, delay_ns, false),
                timers::dedicated_thread(spec, delay_ns, true),
                timers::tokio_one_queue(spec, delay_ns),
                timers::tokio_spawn_per_packet(spec, delay_ns),
            ] {
                let mut late = report.lateness_ns.clone();
                late.sort_unstable();
                let us = |p| percentile(&late, p).map_or(f64::NAN, |ns| ns as f64 / 1e3);
                let reordered_pct = 100.0 * report.reordered as f64 / late.len().max(1) as f64;
                let label = format!("{:.0}k/s", rate / 1e3);
                timer_table.set(
                    &format!("timer lateness p50/p99 µs, {label}"),
                    report.scheduler,
                    format!("{:.0} / {:.0}", us(50.0), us(99.0)),
                );
                timer_table.set(
                    &format!("timer reordered %, {label}"),
                    report.scheduler,
                    format!("{reordered_pct:.1}"),
                );
                out.push(json!({
                    "scheduler": report.scheduler, "rate_per_s": rate,
                    "delay_ms": report.delay_ms, "releases": late.len(),
                    "lateness_p50_us": us(50.0), "lateness_p99_us": us(99.0),
                    "lateness_max_us": us(100.0), "reordered_pct": reordered_pct,
                }));
            }
        }
        results.insert("timers".into(), Value::Array(out));
    }

    if options.wants("rates") {
        results.insert(
            "rates".into(),
            compare_at_rates(&mut table, &mut run_id, 2.0 * run_s)?,
        );
    }

    let mut kinds = Vec::new();
    if options.wants("forwarder") {
        kinds.push(TargetKind::Direct);
        kinds.push(TargetKind::Forwarder);
    }
    if options.wants("gateway") {
        kinds.push(TargetKind::Gateway(targets::LinkChoice::Zero));
        kinds.push(TargetKind::Gateway(targets::LinkChoice::Paper));
    }
    let mut baseline_p50_us = None;
    for kind in kinds {
        let sink = Sink::bind().map_err(io)?;
        let target = Target::start(kind, sink.addr()).map_err(io)?;
        let column = target.name.clone();
        eprintln!("{column}: sweep");
        let drain = Duration::from_millis(200) + kind.max_delay();
        let (runs, best) = sweep(&sink, &target, &mut run_id, run_s, drain).map_err(io)?;
        table.set(
            "highest rate with < 1 % loss (frames/s)",
            &column,
            best.map_or("< 10k".into(), |r| format!("{:.0}k", r / 1e3)),
        );
        // CPU per frame at a rate every target carries.
        run_id += 1;
        let cpu_run = measure(
            &sink,
            &target,
            run_id,
            LoadSpec {
                rate_per_s: 50e3,
                duration_s: 2.0 * run_s,
            },
            drain,
        )
        .map_err(io)?;
        if let Some(cpu) = cpu_run.cpu_us_per_frame {
            table.set("CPU per frame at 50k/s (µs)", &column, format!("{cpu:.2}"));
        }
        let mut entry = json!({
            "sweep": runs.iter().map(RunFigures::to_json).collect::<Vec<_>>(),
            "highest_rate_under_1pct_loss": best,
            "cpu_run_50k": cpu_run.to_json(),
        });
        if kind.max_delay().is_zero() {
            run_id += 1;
            let lat = measure(
                &sink,
                &target,
                run_id,
                LoadSpec {
                    rate_per_s: 10e3,
                    duration_s: 2.0 * run_s,
                },
                drain,
            )
            .map_err(io)?;
            let added = match (kind, baseline_p50_us) {
                (TargetKind::Direct, _) | (_, None) => String::new(),
                (_, Some(base)) => format!(" (+{:.0})", lat.latency_p50_us - base),
            };
            if kind == TargetKind::Direct {
                baseline_p50_us = Some(lat.latency_p50_us);
            }
            table.set(
                "latency p50/p99 at 10k/s, zero delay (µs)",
                &column,
                format!(
                    "{:.0} / {:.0}{added}",
                    lat.latency_p50_us, lat.latency_p99_us
                ),
            );
            entry["latency_10k"] = lat.to_json();
        }
        if let TargetKind::Gateway(_) = kind {
            entry["gateway_stats"] = target.stop_and_read_stats();
        }
        results.insert(column, entry);
    }

    if options.wants("gateway") || options.wants("release") {
        let mut out = Vec::new();
        for rate in [1e3, 10e3] {
            let sink = Sink::bind().map_err(io)?;
            let kind = TargetKind::Gateway(targets::LinkChoice::Constant);
            let target = Target::start(kind, sink.addr()).map_err(io)?;
            run_id += 1;
            let spec = LoadSpec {
                rate_per_s: rate,
                duration_s: 2.0 * run_s,
            };
            let label = format!("{:.0}k/s", rate / 1e3);
            let drain = Duration::from_millis(200) + kind.max_delay();
            // The machine's own timer lateness over the same run: a release maximum that
            // matches it is the machine's, not the gateway's (docs/benchmarks.md).
            let probes = timer_probe::TimerProbes::start();
            let fig = measure(&sink, &target, run_id, spec, drain).map_err(io)?;
            let machine_late_us = probes.stop_worst_lateness_s() * 1e6;
            table.set(
                &format!("a pinned sleeping thread's worst wake-up lateness at {label} (µs)"),
                &target.name,
                format!("{machine_late_us:.0}"),
            );
            let delay_us = CONSTANT_DELAY_MS * 1e3;
            table.set(
                &format!("external latency − {CONSTANT_DELAY_MS} ms p50/p99 at {label} (µs)"),
                &target.name,
                format!(
                    "{:.0} / {:.0}",
                    fig.latency_p50_us - delay_us,
                    fig.latency_p99_us - delay_us
                ),
            );
            table.set(
                &format!("reordered at {label}, constant delay (%)"),
                &target.name,
                format!("{:.2}", fig.reordered_pct),
            );
            let stats = target.stop_and_read_stats();
            let release = targets::release_error_summary(&stats);
            if let Some((p50, p99, max)) = release {
                table.set(
                    &format!("release error p50/p99/max at {label} (gateway stats, µs)"),
                    &target.name,
                    format!("{p50:.0} / {p99:.0} / {max:.0}"),
                );
            }
            out.push(json!({
                "rate_per_s": rate, "delay_ms": CONSTANT_DELAY_MS, "run": fig.to_json(),
                "gateway_stats": stats, "machine_timer_worst_lateness_us": machine_late_us,
            }));
        }
        results.insert("constant_delay".into(), Value::Array(out));
    }

    if options.wants("vehicle") {
        let sink = Sink::bind().map_err(io)?;
        let window_s = if options.quick { 5.0 } else { 10.0 };
        let target = Target::start(TargetKind::BuiltInVehicle, sink.addr()).map_err(io)?;
        run_id += 1;
        let run = sink.start_run(run_id, 0).map_err(io)?;
        // Let it start up, then measure a steady window.
        std::thread::sleep(Duration::from_secs(2));
        let before = target.usage();
        std::thread::sleep(Duration::from_secs_f64(window_s));
        let after = target.usage();
        let report = run.finish(Duration::ZERO);
        if let (Some(b), Some(a)) = (before, after) {
            let cpu_pct = 100.0 * (a.cpu_s - b.cpu_s) / window_s;
            table.set(
                "built-in vehicle, default rates: CPU % / peak RSS MiB",
                &target.name,
                format!("{cpu_pct:.1} / {:.1}", a.peak_rss_kib as f64 / 1024.0),
            );
            results.insert(
                "builtin_vehicle".into(),
                json!({
                    "window_s": window_s, "cpu_pct_of_one_core": cpu_pct,
                    "peak_rss_kib": a.peak_rss_kib,
                    "frames_received_per_s": report.all_frames as f64 / (window_s + 2.0),
                    "gateway_stats": target.stop_and_read_stats(),
                }),
            );
        }
    }

    if options.wants("formation") {
        let (warmup_s, window_s) = if options.quick {
            (3.0, 8.0)
        } else {
            (5.0, 30.0)
        };
        let mut runs = Vec::new();
        for (vehicles, link) in [
            (1, LinkChoice::Paper),
            (options.vehicles, LinkChoice::Paper),
            (options.vehicles, LinkChoice::Zero),
        ] {
            let run = formation::measure(vehicles, link, warmup_s, window_s).map_err(io)?;
            let column = format!("{vehicles} vehicle(s), {link:?} link");
            let h = &run.heartbeats;
            for (metric, value) in [
                (
                    "formation: CPU % of one core / peak RSS MiB",
                    format!(
                        "{:.1} / {:.1}",
                        run.cpu_pct_of_one_core,
                        run.peak_rss_kib as f64 / 1024.0
                    ),
                ),
                (
                    "formation: frames/s to the ground station",
                    format!("{:.0}", run.frames_per_s),
                ),
                (
                    "formation: sysids heard / fewest heartbeats per vehicle",
                    format!("{} / {}", h.sysids_heard, h.fewest_per_vehicle),
                ),
                (
                    "formation: heartbeat longest gap (s)",
                    format!("{:.3}", h.longest_gap_s),
                ),
                (
                    "formation: heartbeat |interval − 1 s| p99 / max (ms)",
                    format!(
                        "{:.2} / {:.2}",
                        h.interval_error_p99_ms, h.interval_error_max_ms
                    ),
                ),
                (
                    "formation: release error p50/p99 (gateway stats, µs)",
                    format!("{:.0} / {:.0}", run.release_p50_us, run.release_p99_us),
                ),
                (
                    "formation: worst vehicle's own release error p99 (µs)",
                    run.worst_vehicle_release_p99_us
                        .map_or_else(|| "–".to_string(), |p| format!("{p:.0}")),
                ),
            ] {
                table.set(metric, &column, value);
            }
            runs.push(run);
        }
        // Per vehicle: what the formation costs beyond the one-vehicle gateway.
        let (one, many) = (&runs[0], &runs[1]);
        let extra = (many.vehicles - 1).max(1) as f64;
        let cpu_per_vehicle = (many.cpu_pct_of_one_core - one.cpu_pct_of_one_core) / extra;
        let rss_per_vehicle_kib = (many.peak_rss_kib as f64 - one.peak_rss_kib as f64) / extra;
        println!(
            "\nformation: per added vehicle {cpu_per_vehicle:.2} % of a core, \
             {rss_per_vehicle_kib:.0} KiB peak RSS ({} vehicles vs 1, paper link)",
            many.vehicles
        );
        results.insert(
            "formation".into(),
            json!({
                "runs": runs.iter().map(formation::FormationRun::to_json).collect::<Vec<_>>(),
                "cpu_pct_per_added_vehicle": cpu_per_vehicle,
                "peak_rss_kib_per_added_vehicle": rss_per_vehicle_kib,
                "gateway_stats_of_largest_paper_run": runs[1].stats,
            }),
        );
    }

    timer_table.print();
    table.print();
    let doc = json!({
        "benchmark": "gateway_bench", "quick": options.quick,
        "machine": machine_note(), "results": results,
    });
    if let Some(dir) = std::path::Path::new(&options.json_path).parent() {
        std::fs::create_dir_all(dir).map_err(io)?;
    }
    let text = serde_json::to_string_pretty(&doc).map_err(|e| e.to_string())?;
    std::fs::write(&options.json_path, text).map_err(io)?;
    println!("\nwritten: {}", options.json_path);
    Ok(())
}

/// The forwarder, mavlink-router where `UCAVLINK_MAVLINK_ROUTER` names it, and the gateway
/// (zero delay, compensation off and on) at each of [`RATES`],
/// interleaved (each rate runs every target in turn, so machine noise hits all alike):
/// CPU per frame, latency added over bare loopback at the same rate, loss.
fn compare_at_rates(table: &mut Table, run_id: &mut u16, run_s: f64) -> Result<Value, String> {
    let io = |e: std::io::Error| e.to_string();
    let router = targets::mavlink_router().map(|_| TargetKind::MavlinkRouter);
    let kinds = [TargetKind::Direct, TargetKind::Forwarder]
        .into_iter()
        .chain(router)
        .chain([
            TargetKind::Gateway(LinkChoice::Zero),
            TargetKind::GatewayCompensated(LinkChoice::Zero),
        ]);
    let mut running = Vec::new();
    for kind in kinds {
        let sink = Sink::bind().map_err(io)?;
        let target = Target::start(kind, sink.addr()).map_err(io)?;
        running.push((kind, sink, target));
    }
    let mut out = Vec::new();
    for rate in RATES {
        let label = format!("{:.0}k/s", rate / 1e3);
        eprintln!("rates: {label}");
        let mut direct = None;
        for (kind, sink, target) in &running {
            *run_id += 1;
            let spec = LoadSpec {
                rate_per_s: rate,
                duration_s: run_s,
            };
            let fig =
                measure(sink, target, *run_id, spec, Duration::from_millis(200)).map_err(io)?;
            if *kind == TargetKind::Direct {
                direct = Some((fig.latency_p50_us, fig.latency_p99_us));
            }
            let (base50, base99) = direct.unwrap_or((f64::NAN, f64::NAN));
            let added = (fig.latency_p50_us - base50, fig.latency_p99_us - base99);
            if *kind != TargetKind::Direct {
                if let Some(cpu) = fig.cpu_us_per_frame {
                    table.set(
                        &format!("CPU per frame at {label} (µs)"),
                        &target.name,
                        format!("{cpu:.2}"),
                    );
                }
                table.set(
                    &format!("added latency p50/p99 at {label} (µs)"),
                    &target.name,
                    format!("{:.0} / {:.0}", added.0, added.1),
                );
            }
            table.set(
                &format!("loss at {label} (%)"),
                &target.name,
                format!("{:.2}", fig.loss_pct),
            );
            let mut entry = fig.to_json();
            entry["target"] = json!(target.name);
            entry["added_latency_p50_us"] = json!(added.0);
            entry["added_latency_p99_us"] = json!(added.1);
            out.push(entry);
        }
    }
    Ok(Value::Array(out))
}

/// Rows of metrics, columns in the order they were first filled.
#[derive(Default)]
struct Table {
    columns: Vec<String>,
    rows: Vec<(String, BTreeMap<String, String>)>,
}

impl Table {
    fn set(&mut self, metric: &str, column: &str, value: String) {
        if !self.columns.iter().any(|c| c == column) {
            self.columns.push(column.to_string());
        }
        match self.rows.iter_mut().find(|(m, _)| m == metric) {
            Some((_, cells)) => {
                cells.insert(column.to_string(), value);
            }
            None => self.rows.push((
                metric.to_string(),
                BTreeMap::from([(column.to_string(), value)]),
            )),
        }
    }

    fn print(&self) {
        if self.rows.is_empty() {
            return;
        }
        let metric_w = self.rows.iter().map(|(m, _)| m.chars().count()).max();
        let metric_w = metric_w.unwrap_or(6).max(6);
        let widths: Vec<usize> = self
            .columns
            .iter()
            .map(|c| {
                self.rows
                    .iter()
                    .filter_map(|(_, cells)| cells.get(c))
                    .map(|v| v.chars().count())
                    .chain([c.chars().count()])
                    .max()
                    .unwrap_or(4)
            })
            .collect();
        let line = |first: &str, cells: Vec<&str>| {
            let mut s = format!("| {first:<metric_w$} |");
            for (cell, w) in cells.iter().zip(&widths) {
                s += &format!(" {cell:>w$} |");
            }
            s
        };
        println!();
        println!(
            "{}",
            line("metric", self.columns.iter().map(String::as_str).collect())
        );
        let rule: Vec<String> = widths.iter().map(|w| "-".repeat(*w)).collect();
        println!(
            "{}",
            line(
                &"-".repeat(metric_w),
                rule.iter().map(String::as_str).collect()
            )
        );
        for (metric, cells) in &self.rows {
            let row = self
                .columns
                .iter()
                .map(|c| cells.get(c).map_or("", String::as_str))
                .collect();
            println!("{}", line(metric, row));
        }
    }
}

fn machine_note() -> Value {
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    json!({ "cores": cores, "loadavg": load.trim() })
}
