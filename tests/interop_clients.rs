//! Real ground-station software against the gateway over 127.0.0.1 (ephemeral ports): MAVProxy
//! from PyPI and MAVSDK (the 4.x wheel, in-process libcmavsdk).

mod interop_support;

use interop_support::{num, python_or_skip, run_against_gateway};

/// The built-in vehicle flown by the paper's pilot, one udpin endpoint for the client.
const GATEWAY_ARGS: &[&str] = &[
    "--gcs",
    "udpin:127.0.0.1:0",
    "--pilot",
    "paper",
    "--duration",
    "60",
];

/// MAVProxy connects, detects vehicle 1:1, fetches its parameters, and its own telemetry log
/// holds the vehicle's heartbeats (with a mode) and positions.
#[test]
fn mavproxy_connects_and_shows_the_vehicle() {
    let Some(python) = python_or_skip("mavproxy_connects_and_shows_the_vehicle") else {
        return;
    };
    let (r, _) = run_against_gateway(
        &python,
        "mavproxy",
        GATEWAY_ARGS,
        "mavproxy_gcs.py",
        &[
            "--master",
            "udpout:{gcs}",
            "--workdir",
            "{dir}/mavproxy",
            "--seconds",
            "10",
        ],
    );
    println!("MAVProxy: {r}");
    assert_eq!(r["exited_early"], false, "MAVProxy exited by itself: {r}");
    assert_eq!(r["detected_vehicle"], serde_json::json!([1, 1]), "{r}");
    assert!(num(&r, &["tlog_counts", "HEARTBEAT"]) >= 3.0, "{r}");
    assert!(
        num(&r, &["tlog_counts", "GLOBAL_POSITION_INT"]) >= 100.0,
        "{r}"
    );
    let modes = r["modes"].as_array().map_or(0, Vec::len);
    assert!(modes >= 1, "no mode decoded from the heartbeats: {r}");
    // Parameters: MAVProxy fetched the vehicle's whole list and said so.
    let params = num(&r, &["distinct_params"]);
    assert!(params >= 1.0, "{r}");
    assert_eq!(num(&r, &["received_parameters_line"]), params, "{r}");
    let alt = num(&r, &["altitude_last_m"]);
    assert!((-500.0..20_000.0).contains(&alt), "altitude {alt}");
}

/// MAVSDK discovers the autopilot through the gateway and streams its position.
#[test]
fn mavsdk_discovers_the_vehicle_and_reads_position_telemetry() {
    let Some(python) = python_or_skip("mavsdk_discovers_the_vehicle") else {
        return;
    };
    let (r, _) = run_against_gateway(
        &python,
        "mavsdk",
        GATEWAY_ARGS,
        "mavsdk_telemetry.py",
        &["--url", "udpout://{gcs}", "--seconds", "4"],
    );
    println!("MAVSDK: {r}");
    assert_eq!(num(&r, &["system_id"]), 1.0);
    assert_eq!(r["is_connected"], true, "{r}");
    assert!(num(&r, &["position_rate_hz"]) >= 10.0, "{r}");
    let (first, last) = (
        num(&r, &["altitude_first_m"]),
        num(&r, &["altitude_last_m"]),
    );
    assert!((-500.0..20_000.0).contains(&last), "altitude {last}");
    // The paper pilot climbs the aircraft: MAVSDK sees the altitude move.
    assert!(
        num(&r, &["altitude_max_m"]) - num(&r, &["altitude_min_m"]) > 0.5,
        "altitude did not move: {first} → {last}"
    );
}
