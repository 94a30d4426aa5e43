//! A pymavlink ground station in front of a 50-vehicle formation (`gateway --vehicle sim:ucav-a
//! --count 50`, issue 5): it detects every vehicle by HEARTBEAT, gets each one's
//! UCAV_PREDICTION, and a request addressed to one sysid is answered by that vehicle only.

mod interop_support;

use interop_support::{python_or_skip, run_against_gateway};

#[test]
fn pymavlink_sees_all_fifty_sysids() {
    let Some(python) = python_or_skip("pymavlink_sees_all_fifty_sysids") else {
        return;
    };
    let (result, stats) = run_against_gateway(
        &python,
        "formation",
        &[
            "--vehicle",
            "sim:ucav-a",
            "--count",
            "50",
            "--pilot",
            "paper",
            "--link",
            "paper",
            "--gcs",
            "udpin:127.0.0.1:0",
            "--duration",
            "90",
        ],
        "formation_gcs.py",
        &[
            "--url",
            "udpout:{gcs}",
            "--count",
            "50",
            "--ask",
            "17",
            "--listen",
            "40",
        ],
    );
    let all: Vec<u64> = (1..=50).collect();
    let list = |key: &str| -> Vec<u64> {
        result[key]
            .as_array()
            .unwrap_or_else(|| panic!("no {key} in {result}"))
            .iter()
            .filter_map(serde_json::Value::as_u64)
            .collect()
    };
    println!(
        "pymavlink heard all 50 by HEARTBEAT, the last first heard after {} s, {} messages",
        result["last_first_heard_s"], result["messages"]
    );
    assert_eq!(list("heartbeat_sysids"), all, "{result}");
    assert_eq!(list("prediction_sysids"), all, "{result}");
    assert_eq!(list("param_answer_sysids"), vec![17], "{result}");
    let vehicles = stats["vehicles"]
        .as_array()
        .expect("per-vehicle statistics");
    assert_eq!(vehicles.len(), 50);
    assert_eq!(stats["unroutable_frames"], 0);
    println!(
        "gateway: release error p99 {:.0} µs over {} frames, {} clients",
        stats["release_error"]["p99_s"].as_f64().unwrap_or(f64::NAN) * 1e6,
        stats["release_error"]["count"],
        stats["clients"]
    );
}
