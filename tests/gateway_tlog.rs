//! `ucavlink gateway --tlog DIR` on 127.0.0.1: the real binary serves one Rust UDP client for
//! 5 s with the built-in vehicle and the paper pilot and is stopped with Ctrl-C (SIGINT); both
//! tlogs it writes are read back, by ucavlink's reader and (with `UCAVLINK_PYTHON`, a python
//! with pymavlink) by pymavlink, and must hold exactly the frames the gateway's statistics count
//! on each side.

mod interop_support;

use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use interop_support::{Gateway, python_or_skip};
use ucav::MavMessage;
use ucavlink::proto::{Chunk, Encoder, split, ucav};
use ucavlink::replay::tlog::TlogReader;

/// How long the client is served before the gateway is stopped (Ctrl-C, as a user would).
const SERVED_FOR: Duration = Duration::from_secs(5);

/// The one file in `dir` whose name ends with `suffix`.
fn tlog_ending(dir: &Path, suffix: &str) -> PathBuf {
    let found: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.to_string_lossy().ends_with(suffix))
        .collect();
    assert_eq!(
        found.len(),
        1,
        "one *{suffix} in {}: {found:?}",
        dir.display()
    );
    found[0].clone()
}

/// (records, bad-CRC frames, bad bytes) as ucavlink's reader counts them, and the first and
/// last records' Unix time, s.
fn read_with_ucavlink(path: &Path) -> ((u64, u64, u64), (f64, f64)) {
    let mut reader = TlogReader::open(path).unwrap();
    let mut records = 0u64;
    let mut last_us = 0u64;
    let mut first_us = None;
    for record in reader.by_ref() {
        let record = record.unwrap();
        first_us.get_or_insert(record.timestamp_us);
        assert!(
            record.timestamp_us >= last_us,
            "timestamps go forward in {}",
            path.display()
        );
        last_us = record.timestamp_us;
        records += 1;
    }
    let s = reader.stats();
    assert_eq!(s.records, records);
    let first_s = first_us.unwrap_or(0) as f64 * 1e-6;
    (
        (records, s.bad_crc_frames, s.bad_bytes + s.truncated_bytes),
        (first_s, last_us as f64 * 1e-6),
    )
}

/// Reads a tlog as `mavlogdump.py` does (`mavutil.mavlink_connection`), with the ucav dialect
/// module when `UCAVLINK_PYMAVLINK_DIALECT` names it, else ardupilotmega (ucav ids then come back
/// as pymavlink's UNKNOWN_<id> messages, still one per frame). Prints {messages, unknown, bad}.
const PY_COUNT: &str = r#"
import importlib.util, json, os, sys
os.environ["MAVLINK20"] = "1"
import pymavlink.dialects.v20 as v20
from pymavlink import mavutil
log, module = sys.argv[1], sys.argv[2]
dialect = "ardupilotmega"
if module:
    spec = importlib.util.spec_from_file_location("pymavlink.dialects.v20.ucav", module)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["pymavlink.dialects.v20.ucav"] = mod
    spec.loader.exec_module(mod)
    v20.ucav = mod
    dialect = "ucav"
conn = mavutil.mavlink_connection(log, dialect=dialect, robust_parsing=True)
messages = unknown = bad = 0
while True:
    m = conn.recv_msg()
    if m is None:
        break
    kind = m.get_type()
    if kind == "BAD_DATA":
        bad += 1
        continue
    messages += 1
    unknown += kind.startswith("UNKNOWN")
print(json.dumps({"messages": messages, "unknown": unknown, "bad": bad, "dialect": dialect}))
"#;

fn read_with_pymavlink(python: &Path, path: &Path) -> serde_json::Value {
    let module = std::env::var("UCAVLINK_PYMAVLINK_DIALECT").unwrap_or_default();
    let out = Command::new(python)
        .args(["-c", PY_COUNT])
        .arg(path)
        .arg(&module)
        .output()
        .expect("UCAVLINK_PYTHON runs");
    assert!(
        out.status.success(),
        "pymavlink could not read {}: {}",
        path.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("the count script prints JSON")
}

#[test]
fn gateway_tlogs_hold_every_frame_of_both_sides() {
    // The tlog directory is named before the gateway's scratch directory exists: a sibling.
    let tlog_dir =
        std::env::temp_dir().join(format!("ucavlink-gateway-tlog-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tlog_dir);
    let unix_now_s = || {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_secs_f64()
    };
    let launched_unix_s = unix_now_s();
    let mut gateway = Gateway::start(
        "gateway-tlog",
        &[
            "--gcs",
            "udpin:127.0.0.1:0",
            "--pilot",
            "paper",
            "--duration",
            "30",
            "--tlog",
            tlog_dir.to_str().unwrap(),
        ],
    );
    let gcs: SocketAddr = gateway.gcs_addr(0).parse().expect("socket address");

    // One datagram makes the client served; then it listens until the gateway is stopped.
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let heartbeat = MavMessage::HEARTBEAT(ucav::HEARTBEAT_DATA {
        mavtype: ucav::MavType::MAV_TYPE_GCS,
        autopilot: ucav::MavAutopilot::MAV_AUTOPILOT_INVALID,
        ..Default::default()
    });
    socket
        .send_to(&Encoder::new(255, 190).encode(&heartbeat), gcs)
        .unwrap();
    socket
        .set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    let mut client_frames = 0u64;
    let mut buf = [0u8; 65_536];
    let mut receive = |socket: &UdpSocket| match socket.recv_from(&mut buf) {
        Ok((n, _)) => {
            client_frames += split(&buf[..n])
                .filter(|c| matches!(c, Chunk::Frame(_)))
                .count() as u64;
            true
        }
        Err(_) => false,
    };
    let served = Instant::now();
    while served.elapsed() < SERVED_FOR {
        receive(&socket);
    }
    let report = gateway.stop();
    // What the gateway sent just before it stopped may still wait in the socket's buffer.
    while receive(&socket) {}

    let count = |v: &serde_json::Value| v.as_u64().expect("a counter");
    let sent = count(&report["ground"]["frames_sent"]);
    let received = count(&report["ground"]["frames_received"]);
    let vehicle_in = count(&report["downlink"]["frames_in"]);
    assert_eq!(count(&report["ground"]["vehicle_tap_overflowed"]), 0);
    assert_eq!(count(&report["send_failures"]), 0);
    assert_eq!(received, 1, "the client sent one frame");
    assert!(sent > 100, "the client was served: {sent} frames sent");

    let ground_path = tlog_ending(&tlog_dir, "-ground.tlog");
    let vehicle_path = tlog_ending(&tlog_dir, "-vehicle.tlog");
    let ((ground_records, ground_bad_crc, ground_bad_bytes), ground_span) =
        read_with_ucavlink(&ground_path);
    let ((vehicle_records, vehicle_bad_crc, vehicle_bad_bytes), vehicle_span) =
        read_with_ucavlink(&vehicle_path);
    // The report names the Unix time of gateway time 0, which the tlogs' stamps count from:
    // every record lies in [start, start + elapsed] (what `replay --clock-start-unix` needs).
    let start_s = report["link_clock_start_unix_s"]
        .as_f64()
        .expect("the link clock's start");
    let elapsed_s = report["elapsed_s"].as_f64().expect("elapsed");
    assert!(
        (launched_unix_s..unix_now_s()).contains(&start_s),
        "the gateway started after its launch at {launched_unix_s}: {start_s}"
    );
    for (first_s, last_s) in [ground_span, vehicle_span] {
        assert!(
            start_s <= first_s && last_s <= start_s + elapsed_s + 1e-3,
            "records {first_s}..{last_s} within {start_s} + {elapsed_s} s"
        );
    }
    println!(
        "stats: ground sent {sent} + received {received}, downlink frames_in {vehicle_in}; \
         the client heard {client_frames} frames"
    );
    println!(
        "ucavlink reader: ground {ground_records} records ({ground_bad_crc} bad CRC, \
         {ground_bad_bytes} bad bytes), vehicle {vehicle_records} ({vehicle_bad_crc} bad CRC, \
         {vehicle_bad_bytes} bad bytes)"
    );
    assert_eq!(ground_records, sent + received);
    assert_eq!(vehicle_records, vehicle_in);
    assert_eq!((ground_bad_crc, ground_bad_bytes), (0, 0));
    assert_eq!((vehicle_bad_crc, vehicle_bad_bytes), (0, 0));
    // The client heard what the ground tlog says it was sent (loopback loses nothing).
    assert_eq!(client_frames, sent);

    // Without UCAVLINK_PYTHON, python_or_skip reports this part as skipped.
    if let Some(python) = python_or_skip("gateway_tlog (pymavlink count)") {
        for (path, expected) in [
            (&ground_path, ground_records),
            (&vehicle_path, vehicle_records),
        ] {
            let py = read_with_pymavlink(&python, path);
            println!("pymavlink {}: {py}", path.display());
            assert_eq!(count(&py["messages"]), expected, "{}", path.display());
            assert_eq!(count(&py["bad"]), 0, "{}", path.display());
        }
    }
    let _ = std::fs::remove_dir_all(&tlog_dir);
    let _ = std::fs::remove_dir_all(&gateway.dir);
}
