//! The causal predictors under realistic sensors (issues 12 and 13): each flies the paper
//! scenario fed only what a ground station receives — the vehicle's 50 Hz telemetry with
//! barometer, climb and IMU noise, quantised like MAVLink fields (mm, cm/s, f32), delayed by
//! the paper link (the newest sample the ground has at each instant) — and the pilot's 50 Hz
//! commands (zero-order hold, known at the time the vehicle applies them). `predict(now)` is
//! scored at 50 Hz against the TRUE state from t = 3 s; E0 is the noisy telemetry of a perfect
//! link (shown with zero delay), the picture a predictor should beat (issue 13).
//!
//! `cargo bench --bench noisy_predictors -- [--seeds 20] [--airframe ucav-a,ucav-b,ucav-c]
//! [--out DIR] [--estimator FILE] [--link NAME|FILE]` prints the median RMS over seeds per airframe, predictor and state, and writes
//! `DIR/noisy_predictors.csv` and `.json` (default DIR: `target/bench`), with each
//! predictor's CPU time per telemetry sample (seed 0's inputs replayed to it alone, best of 3).
mod common;
use common::thread_cpu_s;

use std::collections::VecDeque;
use std::fmt::Write as _;
use std::path::PathBuf;

use ucavlink::estimate::{self, EstimatorConfig, Predictor, PredictorKind, VerticalState};
use ucavlink::link::{DelayedStream, LinkProfile};
use ucavlink::sim::{Airframe, Scenario, SensorModel, Vehicle, vertical_accel_from_imu_m_s2};

/// Telemetry and command rate of the ground station's view, s.
const SAMPLE_INTERVAL_S: f64 = 0.02;
/// Errors are scored from here on (the observers' transient, as `ucavlink sim` scores).
const WINDOW_START_S: f64 = 3.0;

/// The predictors of issue 12 (every causal one), in table order.
fn causal_kinds() -> Vec<PredictorKind> {
    PredictorKind::ALL
        .into_iter()
        .filter(|k| k.is_causal())
        .collect()
}
const STATES: [&str; 3] = ["H", "Vy", "ay"];

/// The built-in vehicle's own sensor model (`sim::sensors`, the airframe's `[sensors]`), read as
/// a ground station decodes it: GLOBAL_POSITION_INT's mm and cm/s, and a_y from HIGHRES_IMU's
/// f32 specific force rotated with ATTITUDE's pitch.
struct Sensors(SensorModel);

impl Sensors {
    fn new(airframe: &Airframe, seed: u64) -> Self {
        Self(SensorModel::new(airframe.sensors(), seed))
    }

    /// The telemetry sample of `vehicle` at `t_s`.
    fn measure(&mut self, t_s: f64, vehicle: &Vehicle) -> VerticalState {
        let sensed = self.0.sense(t_s, &vehicle.state());
        let [forward_m_s2, _, down_m_s2] = sensed.specific_force_m_s2.map(|f| f as f32 as f64);
        VerticalState {
            altitude_m: (sensed.altitude_m * 1e3).round() / 1e3,
            climb_m_s: (sensed.climb_m_s * 1e2).round() / 1e2,
            accel_m_s2: vertical_accel_from_imu_m_s2(
                forward_m_s2,
                down_m_s2,
                sensed.pitch_rad as f32 as f64,
            ),
        }
    }
}

/// Sum of squared errors per state.
#[derive(Clone, Copy, Default)]
struct Squares {
    sum: [f64; 3],
    n: usize,
}

impl Squares {
    fn add(&mut self, truth: &VerticalState, shown: &VerticalState) {
        let e = [
            shown.altitude_m - truth.altitude_m,
            shown.climb_m_s - truth.climb_m_s,
            shown.accel_m_s2 - truth.accel_m_s2,
        ];
        for (s, e) in self.sum.iter_mut().zip(e) {
            *s += e * e;
        }
        self.n += 1;
    }

    fn rms(&self) -> [f64; 3] {
        self.sum.map(|s| (s / self.n.max(1) as f64).sqrt())
    }
}

/// What one predictor is fed and asked, in order (replayed to time it alone).
#[derive(Clone, Copy)]
enum Event {
    Command(f64, f64),
    Sample(f64, VerticalState),
    Predict(f64),
}

/// One flight's outcome: RMS per predictor (order of `causal_kinds()`), E0, and the events.
struct Flight {
    rms: Vec<[f64; 3]>,
    e0: [f64; 3],
    events: Vec<Event>,
    initial: VerticalState,
    samples: usize,
}

/// One paper flight of every predictor built from `cfg`, sensor and link noise from `seed`.
fn fly(
    airframe: &Airframe,
    scenario: &Scenario,
    link: &LinkProfile,
    cfg: &EstimatorConfig,
    seed: u64,
) -> Flight {
    let dt_s = scenario.dt_s;
    let steps = scenario.steps();
    let per_sample = (SAMPLE_INTERVAL_S / dt_s).round() as usize;
    let start_altitude_m = scenario.h_init_m.unwrap_or(airframe.h0_m());
    let mut vehicle = Vehicle::trimmed(airframe, start_altitude_m).expect("trim");
    let mut stream: DelayedStream<3> =
        DelayedStream::new(link.round_trip_delay(seed).expect("built-in link"));
    let mut sensors = Sensors::new(airframe, seed);
    // The ground knows only what it receives: the first telemetry sample is its initial guess.
    let initial = Sensors::new(airframe, seed).measure(0.0, &vehicle);
    let max_delay_s = link.max_round_trip_s();
    let mut predictors: Vec<Box<dyn Predictor>> = causal_kinds()
        .iter()
        .map(|&k| estimate::build(k, cfg, initial, max_delay_s).expect("predictor builds"))
        .collect();
    let mut events = Vec::new();
    let mut fed = 0;
    let mut scores = vec![Squares::default(); predictors.len()];
    let mut e0 = Squares::default();
    // Sent but not yet received: (vehicle time, sample).
    let mut in_flight: VecDeque<(f64, VerticalState)> = VecDeque::new();
    let mut newest_sent = initial;
    let mut command_m_s2 = 0.0;
    let mut samples = 0;
    for k in 0..=steps {
        let t_s = k as f64 * dt_s;
        let truth = vertical(&vehicle);
        let tick = k % per_sample == 0;
        if tick {
            command_m_s2 = scenario.command_m_s2(t_s);
            newest_sent = sensors.measure(t_s, &vehicle);
            in_flight.push_back((t_s, newest_sent));
            samples += 1;
            events.push(Event::Command(t_s, command_m_s2));
        }
        // The link's effective sample time s_eff(t): everything sent by then has arrived.
        stream.push(t_s, [truth.altitude_m, truth.climb_m_s, truth.accel_m_s2]);
        let received_until_s = stream.delayed(t_s).sample_time_s;
        while let Some(&(sent_s, sample)) = in_flight.front() {
            if sent_s > received_until_s + 1e-9 {
                break;
            }
            in_flight.pop_front();
            events.push(Event::Sample(sent_s, sample));
        }
        if tick {
            events.push(Event::Predict(t_s));
        }
        // Every predictor is fed this step's events; the ticks' predictions are scored.
        for (p, score) in predictors.iter_mut().zip(&mut scores) {
            for event in &events[fed..] {
                if let Some(shown) = feed(p.as_mut(), event)
                    && t_s >= WINDOW_START_S
                {
                    score.add(&truth, &shown);
                }
            }
        }
        fed = events.len();
        if tick && t_s >= WINDOW_START_S {
            e0.add(&truth, &newest_sent);
        }
        if k < steps {
            // Zero-order hold: the command sent at the tick acts until the next one.
            let u = command_m_s2;
            vehicle
                .step(dt_s, &|_| u, &|t| scenario.disturbance_accel_m_s2(t))
                .expect("the paper flight stays in the envelope");
        }
    }
    Flight {
        rms: scores.iter().map(Squares::rms).collect(),
        e0: e0.rms(),
        events,
        initial,
        samples,
    }
}

/// Gives `event` to `p`; a prediction is returned.
fn feed(p: &mut dyn Predictor, event: &Event) -> Option<VerticalState> {
    match *event {
        Event::Command(t_s, u) => p.on_command(t_s, u),
        Event::Sample(t_s, x) => p.on_sample(t_s, x),
        Event::Predict(t_s) => return Some(p.predict(t_s)),
    }
    None
}

/// CPU µs per telemetry sample of `kind` alone, replaying `flight`'s events (best of `reps`).
fn us_per_sample(
    kind: PredictorKind,
    cfg: &EstimatorConfig,
    flight: &Flight,
    max_delay_s: f64,
    reps: usize,
) -> f64 {
    (0..reps)
        .map(|_| {
            let mut p = estimate::build(kind, cfg, flight.initial, max_delay_s).expect("builds");
            let c0 = thread_cpu_s();
            let mut sum = 0.0;
            for event in &flight.events {
                if let Some(x) = feed(p.as_mut(), event) {
                    sum += x.accel_m_s2;
                }
            }
            std::hint::black_box(sum);
            (thread_cpu_s() - c0) / flight.samples as f64 * 1e6
        })
        .fold(f64::INFINITY, f64::min)
}

fn vertical(vehicle: &Vehicle) -> VerticalState {
    let s = vehicle.state();
    VerticalState {
        altitude_m: s.altitude_m,
        climb_m_s: s.climb_m_s,
        accel_m_s2: s.accel_m_s2,
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

struct Args {
    seeds: u64,
    airframes: Vec<String>,
    out: PathBuf,
    estimator: EstimatorConfig,
    link: String,
}

fn parse_args() -> Args {
    let mut args = Args {
        seeds: 20,
        airframes: ["ucav-a", "ucav-b", "ucav-c"].map(String::from).to_vec(),
        out: PathBuf::from("target/bench"),
        estimator: EstimatorConfig::default(),
        link: "paper".to_string(),
    };
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        match a.as_str() {
            "--seeds" => {
                args.seeds = it
                    .next()
                    .and_then(|v| v.parse().ok())
                    .expect("--seeds takes a count")
            }
            "--airframe" => {
                args.airframes = it
                    .next()
                    .expect("--airframe takes a list")
                    .split(',')
                    .map(str::to_string)
                    .collect()
            }
            "--estimator" => {
                let file = it.next().expect("--estimator takes a TOML file");
                args.estimator = EstimatorConfig::load(&file).unwrap_or_else(|e| panic!("{e}"))
            }
            "--link" => args.link = it.next().expect("--link takes a link profile"),
            "--out" => args.out = PathBuf::from(it.next().expect("--out takes a directory")),
            // (cargo bench passes --bench to harness = false targets)
            "--bench" => {}
            other => panic!("unknown argument {other}"),
        }
    }
    args
}

/// Per airframe: median RMS per predictor (order of `causal_kinds()`) and of E0, and the CPU µs
/// per telemetry sample per predictor (seed 0's flight replayed).
struct AirframeResult {
    name: String,
    rms: Vec<[f64; 3]>,
    e0: [f64; 3],
    us_per_sample: Vec<f64>,
}

fn main() {
    let args = parse_args();
    let scenario = Scenario::load("paper").expect("built-in scenario");
    let link = LinkProfile::load(&args.link).unwrap_or_else(|e| panic!("{e}"));
    let mut results = Vec::new();
    for name in &args.airframes {
        let airframe = Airframe::load(name).expect("airframe");
        let flights: Vec<Flight> = (0..args.seeds)
            .map(|seed| fly(&airframe, &scenario, &link, &args.estimator, seed))
            .collect();
        let of = |f: &dyn Fn(&Flight) -> f64| median(flights.iter().map(f).collect());
        results.push(AirframeResult {
            name: name.clone(),
            rms: (0..causal_kinds().len())
                .map(|i| std::array::from_fn(|j| of(&|f| f.rms[i][j])))
                .collect(),
            e0: std::array::from_fn(|j| of(&|f| f.e0[j])),
            us_per_sample: causal_kinds()
                .iter()
                .map(|&k| {
                    us_per_sample(k, &args.estimator, &flights[0], link.max_round_trip_s(), 3)
                })
                .collect(),
        });
    }
    let text = table(&results, args.seeds, &args.link);
    print!("{text}");
    std::fs::create_dir_all(&args.out).expect("create --out");
    let csv = args.out.join("noisy_predictors.csv");
    std::fs::write(&csv, to_csv(&results)).expect("write csv");
    let json = args.out.join("noisy_predictors.json");
    std::fs::write(&json, to_json(&results, args.seeds, &args.link)).expect("write json");
    println!("wrote {} and {}", csv.display(), json.display());
}

fn table(results: &[AirframeResult], seeds: u64, link: &str) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "median RMS over {seeds} seeds vs the TRUE state, 50 Hz noisy telemetry, {link} link, t >= {WINDOW_START_S} s"
    );
    let _ = writeln!(
        s,
        "H m / V_y m/s / a_y m/s² (µs CPU per telemetry sample); * = learned beats every other predictor on that state"
    );
    for r in results {
        let _ = writeln!(s, "\n{}", r.name);
        let learned = causal_kinds()
            .iter()
            .position(|&k| k == PredictorKind::Learned);
        for (i, kind) in causal_kinds().iter().enumerate() {
            let marks: Vec<String> = (0..3)
                .map(|j| {
                    let best = learned == Some(i)
                        && (0..causal_kinds().len())
                            .filter(|&o| o != i)
                            .all(|o| r.rms[i][j] < r.rms[o][j]);
                    format!("{:.4}{}", r.rms[i][j], if best { "*" } else { "" })
                })
                .collect();
            let _ = writeln!(
                s,
                "  {:<15} {:>10} / {:>9} / {:>9}   ({:.2} µs)",
                kind.name(),
                marks[0],
                marks[1],
                marks[2],
                r.us_per_sample[i]
            );
        }
        let _ = writeln!(
            s,
            "  {:<15} {:>10.4} / {:>9.4} / {:>9.4}   (noisy telemetry, zero delay)",
            "E0", r.e0[0], r.e0[1], r.e0[2]
        );
        if let Some(l) = learned {
            let below: Vec<&str> = (0..3)
                .filter(|&j| r.rms[l][j] < r.e0[j])
                .map(|j| STATES[j])
                .collect();
            let _ = writeln!(s, "  learned below E0 on: {below:?}");
        }
    }
    s
}

fn to_csv(results: &[AirframeResult]) -> String {
    let mut s = String::from("airframe,predictor,state,median_rms,us_per_sample\n");
    for r in results {
        for (i, kind) in causal_kinds().iter().enumerate() {
            for (j, state) in STATES.iter().enumerate() {
                let _ = writeln!(
                    s,
                    "{},{},{},{:e},{:.3}",
                    r.name,
                    kind.name(),
                    state,
                    r.rms[i][j],
                    r.us_per_sample[i]
                );
            }
        }
        for (j, state) in STATES.iter().enumerate() {
            let _ = writeln!(s, "{},E0,{},{:e},", r.name, state, r.e0[j]);
        }
    }
    s
}

fn to_json(results: &[AirframeResult], seeds: u64, link: &str) -> String {
    let states = |v: &[f64; 3]| serde_json::json!({"H": v[0], "Vy": v[1], "ay": v[2]});
    let airframes: serde_json::Map<String, serde_json::Value> = results
        .iter()
        .map(|r| {
            let predictors: serde_json::Map<String, serde_json::Value> = causal_kinds()
                .iter()
                .enumerate()
                .map(|(i, k)| {
                    (
                        k.name().to_string(),
                        serde_json::json!({
                            "median_rms": states(&r.rms[i]),
                            "us_per_sample": r.us_per_sample[i],
                        }),
                    )
                })
                .collect();
            (
                r.name.clone(),
                serde_json::json!({"predictors": predictors, "E0": states(&r.e0)}),
            )
        })
        .collect();
    let doc = serde_json::json!({
        "scenario": "paper",
        "link": link,
        "seeds": seeds,
        "sample_interval_s": SAMPLE_INTERVAL_S,
        "window_start_s": WINDOW_START_S,
        "statistic": "median over seeds of the RMS error against the true state",
        "airframes": airframes,
    });
    serde_json::to_string_pretty(&doc).expect("json")
}
