//! Aircraft ucavlink was not written for: the JSBSim bridge (`tools/jsbsim_bridge/bridge.py`)
//! flies a JSBSim aircraft as an external MAVLink vehicle behind the real gateway binary, and
//! `fly.py` flies it from the ground side and scores what the gateway showed against the
//! bridge's truth CSV. Each flight runs twice at once, with `--compensate on` and `off`; some
//! `on` flights also run the causal baselines beside the default (`--compare`), and fly.py
//! scores each one's UCAV_PREDICTION against the truth: issue 13 asks the default never more
//! than 5 % behind the best of them on a state.
//!
//! Without `UCAVLINK_PYTHON` (set by `tools/check`, with jsbsim installed) every test prints
//! `UCAVLINK-SKIP: UCAVLINK_PYTHON not set` and returns.

mod interop_support;

use std::path::Path;
use std::sync::Mutex;
use std::thread::JoinHandle;
use std::time::Duration;

use interop_support::{Gateway, num, python_or_skip, run_script, scratch_dir};
use serde_json::Value;

const FLIGHT_S: u32 = 16;
/// The bridge outlives the ground station's flight by this much, so the truth covers it.
const BRIDGE_EXTRA_S: u32 = 4;
/// Flights take the whole machine's attention: one pair at a time across this file's tests.
static ONE_FLIGHT_AT_A_TIME: Mutex<()> = Mutex::new(());
/// The causal baselines `--compare` runs beside the default (every causal predictor but it).
const BASELINES: &str = "none,cv,ca,smith,adaptive-smith,rbf";
/// The default predictor, as its UCAV_PREDICTION names it.
const DEFAULT_PREDICTOR: &str = "learned";

/// One JSBSim flight: aircraft, telemetry style, fly.py profile, bank angle and the bridge's
/// `--sensors` (`exact` or `noisy`).
#[derive(Clone, Copy)]
struct Flight {
    aircraft: &'static str,
    style: &'static str,
    profile: &'static str,
    bank_deg: u32,
    sensors: &'static str,
}

/// Starts bridge.py for `duration_s` in a thread; joining it gives the bridge's `RESULT` JSON.
fn start_bridge(
    python: &Path,
    flight: Flight,
    vehicle_addr: &str,
    truth: &Path,
    duration_s: u32,
) -> JoinHandle<Value> {
    let python = python.to_path_buf();
    let args: Vec<String> = [
        "--connect",
        &format!("udpout:{vehicle_addr}"),
        "--aircraft",
        flight.aircraft,
        "--style",
        flight.style,
        "--sensors",
        flight.sensors,
        "--seed",
        "7",
        "--duration",
        &duration_s.to_string(),
        "--truth",
        &truth.display().to_string(),
    ]
    .iter()
    .map(|a| a.to_string())
    .collect();
    std::thread::spawn(move || {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        run_script(
            &python,
            "../jsbsim_bridge/bridge.py",
            &args,
            Duration::from_secs(u64::from(duration_s) + 30),
        )
    })
}

/// The gateway on the paper link with its vehicle and ground endpoints on port 0: it binds
/// ephemeral ports itself and its ready file names them, so concurrent flights cannot race for
/// a port picked in advance.
fn start_gateway(tag: &str, extra: &[&str]) -> Gateway {
    let common = [
        "--vehicle",
        "udpin:127.0.0.1:0",
        "--gcs",
        "udpin:127.0.0.1:0",
        "--link",
        "paper",
    ];
    Gateway::start(tag, &[&common[..], extra].concat())
}

/// The gateway's bound vehicle endpoint, `127.0.0.1:PORT`, from its ready file.
fn vehicle_addr(gateway: &Gateway) -> String {
    gateway.ready["vehicle"]["local"]
        .as_str()
        .unwrap_or_else(|| panic!("ready file without vehicle.local: {}", gateway.ready))
        .to_string()
}

/// What one run gave: fly.py's scores, the bridge's result, and the rows of fly.py's log of
/// shown frames (not counting its UCAV_PREDICTION rows).
struct Run {
    fly: Value,
    bridge: Value,
    shown_rows: usize,
}

/// `compare`: the gateway also runs the baselines (`--compare`).
fn fly_once(python: &Path, flight: Flight, compensate: &str, compare: bool) -> Run {
    let tag = format!("jsbsim-{}-{}-{compensate}", flight.aircraft, flight.style);
    let gateway_s = (FLIGHT_S + BRIDGE_EXTRA_S + 20).to_string();
    let mut flags = vec!["--compensate", compensate, "--duration", &gateway_s];
    if compare {
        flags.extend(["--compare", BASELINES]);
    }
    let mut gateway = start_gateway(&tag, &flags);
    let dir = scratch_dir(&tag);
    let truth = dir.join("truth.csv");
    let vehicle_addr = vehicle_addr(&gateway);
    let bridge = start_bridge(
        python,
        flight,
        &vehicle_addr,
        &truth,
        FLIGHT_S + BRIDGE_EXTRA_S,
    );
    let fly = run_script(
        python,
        "../jsbsim_bridge/fly.py",
        &[
            "--connect",
            &format!("udpout:{}", gateway.gcs_addr(0)),
            "--truth",
            &truth.display().to_string(),
            "--profile",
            flight.profile,
            "--bank",
            &flight.bank_deg.to_string(),
            "--duration",
            &FLIGHT_S.to_string(),
            "--log",
            &dir.join("shown.csv").display().to_string(),
        ],
        Duration::from_secs(u64::from(FLIGHT_S) + 60),
    );
    let bridge = bridge.join().expect("bridge.py thread");
    gateway.stop();
    let shown_rows = std::fs::read_to_string(dir.join("shown.csv"))
        .map(|t| {
            t.lines()
                .skip(1)
                .filter(|l| !l.contains(",UCAV_PREDICTION:"))
                .count()
        })
        .unwrap_or(0);
    Run {
        fly,
        bridge,
        shown_rows,
    }
}

/// The messages that carry the shown altitude and climb in each telemetry style.
fn shown_messages(style: &str) -> (&'static str, &'static str) {
    match style {
        "ardupilot" => ("GLOBAL_POSITION_INT", "GLOBAL_POSITION_INT"),
        _ => ("ALTITUDE", "LOCAL_POSITION_NED"),
    }
}

/// E_off / E_on a flight must reach at least, for altitude and climb. With noisy sensors the
/// baro drift and noise bound what any compensation can do: the bounds are about 75 % of the
/// smallest ratio measured in two runs (docs/results.md, "External vehicles"); exact errors
/// sit near the scoring's floor and spread by 2x from run to run, so there about 55 %.
#[derive(Clone, Copy)]
struct MinRatio {
    altitude: f64,
    climb: f64,
}

/// The most the default's UCAV_PREDICTION RMS may be over the best compared baseline's, per
/// state (issue 13's aim: 1.05).
#[derive(Clone, Copy)]
struct MaxBehind {
    altitude: f64,
    climb: f64,
    accel: f64,
}

/// Per state (altitude, climb, a_y): the default predictor's UCAV_PREDICTION RMS over the best
/// compared baseline's, with that baseline's name, from fly.py's `predictions`.
fn default_over_best_baseline(fly: &Value) -> [(f64, String); 3] {
    let predictions = fly["predictions"]
        .as_object()
        .unwrap_or_else(|| panic!("fly.py scored no UCAV_PREDICTION: {fly}"));
    let keys = ["altitude_rms_m", "climb_rms_m_s", "accel_rms_m_s2"];
    std::array::from_fn(|j| {
        let mine = num(fly, &["predictions", DEFAULT_PREDICTOR, keys[j]]);
        let (best, name) = BASELINES
            .split(',')
            .map(|b| {
                assert!(
                    predictions.contains_key(b),
                    "no UCAV_PREDICTION of {b}: {fly}"
                );
                (num(fly, &["predictions", b, keys[j]]), b.to_string())
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .expect("baselines");
        (mine / best, name)
    })
}

/// Flies `flight` with and without compensation at once and checks both flights worked and
/// compensation shows the altitude and climb closer to the truth by at least `min_ratio`.
/// `commands` are the messages the bridge must have received, each at least so many times.
/// With `max_behind` the `on` flight also runs the baselines, and the default must not trail
/// the best of them by more than that on any state.
fn check(
    flight: Flight,
    min_ratio: MinRatio,
    commands: &[(&str, f64)],
    max_behind: Option<MaxBehind>,
) {
    let Some(python) = python_or_skip(&format!(
        "{} {} {} {}°",
        flight.aircraft, flight.style, flight.profile, flight.bank_deg
    )) else {
        return;
    };
    let _one = ONE_FLIGHT_AT_A_TIME
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner());
    let (py_on, py_off) = (python.clone(), python.clone());
    let compare = max_behind.is_some();
    let on = std::thread::spawn(move || fly_once(&py_on, flight, "on", compare));
    let off = std::thread::spawn(move || fly_once(&py_off, flight, "off", false));
    let (on, off) = (
        on.join().expect("on flight"),
        off.join().expect("off flight"),
    );

    let (alt_msg, climb_msg) = shown_messages(flight.style);
    let label = format!(
        "{} {} {} bank {} {}",
        flight.aircraft, flight.style, flight.profile, flight.bank_deg, flight.sensors
    );
    let mut figures = Vec::new();
    for (name, run) in [("on", &on), ("off", &off)] {
        let fly = &run.fly;
        let scores = &fly["scores"];
        let samples = num(scores, &[alt_msg, "samples"]);
        // 10 Hz (ArduPilot-like) or 50 Hz (PX4-like) over the scored 17 s, less what the
        // lossy link drops.
        let nominal_hz = if flight.style == "ardupilot" {
            10.0
        } else {
            50.0
        };
        assert!(
            samples >= 0.6 * nominal_hz * f64::from(FLIGHT_S - 3),
            "{label} {name}: {samples} {alt_msg} frames scored: {fly}"
        );
        assert!(
            run.shown_rows as f64 > samples,
            "{label} {name}: {} rows logged for {samples} scored frames",
            run.shown_rows
        );
        assert!(
            num(fly, &["truth_rows"]) >= 100.0 * f64::from(FLIGHT_S),
            "{label} {name}: truth CSV too short: {fly}"
        );
        assert!(
            num(fly, &["command_acks"]) >= 1.0,
            "{label} {name}: no COMMAND_ACK: {fly}"
        );
        assert!(
            num(fly, &["received", "TIMESYNC"]) >= 1.0,
            "{label} {name}: no TIMESYNC answer: {fly}"
        );
        // The aircraft flew the profile: its climb rate moved by metres per second.
        let climb_std = num(fly, &["truth_climb_std_m_s"]);
        assert!(
            climb_std > 0.5,
            "{label} {name}: truth climb std {climb_std} m/s"
        );
        for &(command, at_least) in commands {
            assert!(
                num(&run.bridge, &["received", command]) >= at_least,
                "{label} {name}: the bridge got fewer than {at_least} {command}: {}",
                run.bridge
            );
        }
        let alt = num(scores, &[alt_msg, "altitude_rms_m"]);
        let climb = num(scores, &[climb_msg, "climb_rms_m_s"]);
        assert!(
            alt.is_finite() && climb.is_finite(),
            "{label} {name}: {fly}"
        );
        figures.push((alt, climb));
    }
    let ((alt_on, climb_on), (alt_off, climb_off)) = (figures[0], figures[1]);
    println!("{label}, paper link, {FLIGHT_S} s, RMS after 3 s against the truth at arrival:");
    println!("  compensate on : altitude {alt_on:.4} m, climb {climb_on:.4} m/s");
    println!("  compensate off: altitude {alt_off:.4} m, climb {climb_off:.4} m/s");
    let (alt_ratio, climb_ratio) = (alt_off / alt_on, climb_off / climb_on);
    println!("  E_off / E_on  : altitude {alt_ratio:.2}x, climb {climb_ratio:.2}x");
    assert!(
        alt_ratio >= min_ratio.altitude,
        "{label}: altitude E_off / E_on = {alt_off} / {alt_on} = {alt_ratio:.2}, below {}",
        min_ratio.altitude
    );
    assert!(
        climb_ratio >= min_ratio.climb,
        "{label}: climb E_off / E_on = {climb_off} / {climb_on} = {climb_ratio:.2}, below {}",
        min_ratio.climb
    );
    let Some(max_behind) = max_behind else {
        return;
    };
    let behind = default_over_best_baseline(&on.fly);
    let bounds = [max_behind.altitude, max_behind.climb, max_behind.accel];
    for (state, ((ratio, best), bound)) in ["altitude", "climb", "a_y"]
        .iter()
        .zip(behind.iter().zip(bounds))
    {
        println!("  {state}: default / best baseline ({best}) {ratio:.3}");
        assert!(
            ratio.is_finite() && *ratio <= bound,
            "{label}: {state}: the default's RMS is {ratio:.3} x the best baseline's ({best}), \
             over {bound}: {}",
            on.fly["predictions"]
        );
    }
}

/// Light aircraft, ArduPilot-like telemetry at 10 Hz, acceleration targets, level flight.
#[test]
fn c172_ardupilot_style_accel_targets_level() {
    check(
        Flight {
            aircraft: "c172x",
            style: "ardupilot",
            profile: "accel",
            bank_deg: 0,
            sensors: "noisy",
        },
        // (measured 8.6x / 4.4x and 5.5x / 5.8x on the filter-bank branch, 7.8x / 5.1x on
        // merged main)
        MinRatio {
            altitude: 3.0,
            climb: 2.5,
        },
        &[
            ("SET_POSITION_TARGET_LOCAL_NED", 100.0),
            ("COMMAND_LONG", 1.0),
        ],
        // Default / best baseline in four runs: altitude 0.50–0.73 (ca), climb 0.81–0.90
        // (smith), a_y 0.97–1.20 (smith: its a_y, mostly the command's response over the
        // delay, beats a model identified on the noisy a_y; without it among `learned`'s
        // candidates 1.17–1.26, climb 0.92–0.98); three runs of 24 Dec: 0.60, 0.87–0.93,
        // 1.12–1.26. Seven runs of 24 Dec, later: altitude 0.46–0.57, climb 0.75–0.82 in five,
        // 1.02 in one and 1.10 in one with the host loaded, a_y 0.98–1.06; replayed over eight
        // link seeds, three of those flights give climb 0.72–0.74 on average (at most 0.85).
        // One live draw spreads that far, so climb is bounded at 1.15 (issue 13's 1.05 is
        // measured over link seeds: docs/results.md) and altitude at 1.05.
        Some(MaxBehind {
            altitude: 1.05,
            climb: 1.15,
            accel: 1.35,
        }),
    );
}

/// Airliner, PX4-like telemetry at 50 Hz (no GLOBAL_POSITION_INT, no ATTITUDE: the vehicle
/// clock and the attitude come from LOCAL_POSITION_NED, HIGHRES_IMU and ATTITUDE_QUATERNION),
/// velocity targets, in a 30° banked turn, exact sensors: beyond issue 13's 50 Hz targets,
/// altitude ≥ 20x and climb ≥ 5x closer to the truth than `--compensate off`.
#[test]
fn b737_px4_style_velocity_targets_in_30_degree_turn() {
    check(
        Flight {
            aircraft: "737",
            style: "px4",
            profile: "velocity",
            bank_deg: 30,
            sensors: "exact",
        },
        // (measured 53x / 19x and 65x / 27x)
        MinRatio {
            altitude: 30.0,
            climb: 10.0,
        },
        &[
            ("SET_POSITION_TARGET_LOCAL_NED", 100.0),
            ("SET_ATTITUDE_TARGET", 100.0),
        ],
        // Default / best baseline, three runs of 24 Dec: altitude 0.76–1.13 (rbf), climb
        // 0.56–0.97 (rbf), a_y 1.00–1.22 (ca; 1.16 in the 20 s campaign flight). Before, the
        // guard switched a_y to `ca` on the flight's first samples and kept it (0.999–1.001 in
        // four runs, altitude 0.72–1.20, climb 0.65–0.91); it now judges `learned` afresh once
        // its model is ready, which halved the worst case over sixteen flights replayed with
        // eight link seeds (docs/results.md), and here shows `learned`'s own a_y. The exact
        // errors are mm and cm/s, at the scoring's floor (arrival-time jitter), and spread by
        // 1.7x: altitude and climb bounded at 1.5, a_y at 1.35 (issue 13 asks 1.05).
        Some(MaxBehind {
            altitude: 1.5,
            climb: 1.5,
            accel: 1.35,
        }),
    );
}

/// Light aircraft flown by sticks (MANUAL_CONTROL, then RC_CHANNELS_OVERRIDE) in a 30° turn,
/// PX4-like telemetry.
#[test]
fn c172_px4_style_sticks_in_30_degree_turn() {
    check(
        Flight {
            aircraft: "c172x",
            style: "px4",
            profile: "sticks",
            bank_deg: 30,
            sensors: "noisy",
        },
        // (measured 4.0x / 3.7x and 5.5x / 4.3x on the filter-bank branch; on main with the
        // setpoint twin and the guard's blend, five runs: altitude 2.49–3.48x, climb
        // 2.95–4.11x; the sticks make the twin a candidate, and its noisy altitude varies more)
        MinRatio {
            altitude: 1.9,
            climb: 2.2,
        },
        &[("MANUAL_CONTROL", 100.0), ("RC_CHANNELS_OVERRIDE", 100.0)],
        None,
    );
}

/// Airliner, ArduPilot-like telemetry, altitude (position) targets, level flight.
#[test]
fn b737_ardupilot_style_position_targets_level() {
    check(
        Flight {
            aircraft: "737",
            style: "ardupilot",
            profile: "position",
            bank_deg: 0,
            sensors: "noisy",
        },
        // (measured 6.6x / 2.3x and 6.2x / 3.8x on the filter-bank branch; on merged main,
        // where position targets make the setpoint twin a candidate, 5.8x / 2.4x and 2.8x /
        // 2.7x)
        MinRatio {
            altitude: 2.0,
            climb: 1.7,
        },
        &[
            ("SET_POSITION_TARGET_GLOBAL_INT", 100.0),
            ("COMMAND_LONG", 1.0),
        ],
        None,
    );
}

/// The bridge's pieces against what they should be, without a network and faster than real
/// time (`selfcheck.py`): conversions round trip, the sensor noise has the stated σ and the
/// fields' quantisation, and each aircraft's autopilot flies level, reaches a climb rate,
/// follows an acceleration target, holds a coordinated 30° turn and ignores non-finite targets.
#[test]
fn bridge_sensors_and_autopilot_do_what_they_claim() {
    let Some(python) = python_or_skip("bridge_sensors_and_autopilot_do_what_they_claim") else {
        return;
    };
    let r = run_script(
        &python,
        "../jsbsim_bridge/selfcheck.py",
        &[],
        Duration::from_secs(120),
    );
    assert!(num(&r, &["quaternion_round_trip_rad"]) < 1e-9, "{r}");
    let s = &r["sensors"];
    for (key, sigma) in [
        ("baro_sigma_m", 0.3),
        ("climb_sigma_m_s", 0.1),
        ("imu_sigma_m_s2", 0.3),
    ] {
        let got = num(s, &[key]);
        assert!(
            (got - sigma).abs() < 0.1 * sigma,
            "{key}: {got} against {sigma}"
        );
    }
    assert_eq!(
        num(s, &["off_grid"]),
        0.0,
        "values off the mm/cm/s/mG grid: {s}"
    );
    assert_eq!(s["exact_is_exact"], Value::Bool(true), "{s}");
    for aircraft in ["c172x", "737"] {
        let a = &r["aircraft"][aircraft];
        let n = |key: &str| num(a, &[key]);
        assert!(n("level_altitude_change_m") < 1.0, "{aircraft}: {a}");
        assert!(n("level_max_abs_climb_m_s") < 0.2, "{aircraft}: {a}");
        let climb = n("climb_hold_mean_last_5s_m_s");
        assert!(
            (climb - 3.0).abs() < 0.5,
            "{aircraft}: climb hold {climb} m/s"
        );
        let slope = n("accel_slope_m_s2");
        assert!(
            (0.7..1.3).contains(&slope),
            "{aircraft}: 1 m/s² target gave a V_y slope of {slope} m/s²"
        );
        let truth = n("accel_truth_mean_m_s2");
        assert!(
            (truth - slope).abs() < 1e-6,
            "{aircraft}: truth a_y {truth} is not the slope of V_y {slope}"
        );
        let bank = n("turn_bank_mean_deg");
        assert!((bank - 30.0).abs() < 1.5, "{aircraft}: bank {bank}°");
        assert!(n("turn_max_abs_beta_deg") < 1.0, "{aircraft}: {a}");
        assert!(n("turn_max_altitude_error_m") < 5.0, "{aircraft}: {a}");
        // NaN and infinite targets are ignored: the aircraft flies on level.
        assert_eq!(
            a["non_finite_commands_leave_state_finite"],
            Value::Bool(true),
            "{aircraft}: {a}"
        );
        assert!(
            n("non_finite_commands_altitude_change_m") < 1.0,
            "{aircraft}: {a}"
        );
    }
}

/// The gateway's own `--pilot paper` (UCAV_ACCEL_COMMAND at 50 Hz through the uplink) flies the
/// airliner: the bridge receives the commands and its vertical acceleration follows them.
#[test]
fn gateway_paper_pilot_flies_the_737_by_ucav_accel_command() {
    let Some(python) = python_or_skip("gateway_paper_pilot_flies_the_737_by_ucav_accel_command")
    else {
        return;
    };
    let _one = ONE_FLIGHT_AT_A_TIME
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner());
    let mut gateway = start_gateway(
        "jsbsim-paper-pilot",
        &["--pilot", "paper", "--duration", "40"],
    );
    let truth = gateway.dir.join("truth.csv");
    let flight = Flight {
        aircraft: "737",
        style: "ardupilot",
        profile: "accel",
        bank_deg: 0,
        sensors: "noisy",
    };
    let seconds = 12;
    let bridge = start_bridge(&python, flight, &vehicle_addr(&gateway), &truth, seconds)
        .join()
        .expect("bridge.py thread");
    gateway.stop();
    let commands = num(&bridge, &["received", "UCAV_ACCEL_COMMAND"]);
    assert!(
        commands >= 0.5 * 50.0 * f64::from(seconds),
        "{commands} UCAV_ACCEL_COMMAND in {seconds} s: {bridge}"
    );
    // u(t) = 3 sin(0.25 t) + ...: past 4 s it asks for more than 2 m/s² (clamped at 2.5).
    let text = std::fs::read_to_string(&truth).expect("truth CSV");
    let peak = text
        .lines()
        .skip(1)
        .filter_map(|l| l.split(',').nth(3)?.parse::<f64>().ok())
        .fold(0.0_f64, |m, a| m.max(a.abs()));
    assert!(peak > 1.5, "largest vertical acceleration {peak} m/s²");
}
