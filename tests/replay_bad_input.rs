//! `ucavlink replay` on what users bring by mistake: an empty file, a file that is not a tlog,
//! a truncated tlog, a tlog without altitude telemetry. A clear message with the counts of what
//! was read, a non-zero exit where nothing usable was found, never a panic.
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use ucavlink::proto::{Encoder, ucav};
use ucavlink::replay::tlog::TlogWriter;

fn temp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("ucavlink-bad-{}-{name}", std::process::id()))
}

fn replay(log: &Path) -> (Output, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_ucavlink"))
        .args(["replay", log.to_str().unwrap(), "--no-plots"])
        .args(["--out", temp("out").to_str().unwrap()])
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(!text.contains("panicked"), "{text}");
    (out, text)
}

#[test]
fn empty_file() {
    let path = temp("empty.tlog");
    std::fs::write(&path, b"").unwrap();
    let (out, text) = replay(&path);
    assert!(!out.status.success());
    assert!(text.contains("is empty"), "{text}");
    let _ = std::fs::remove_file(path);
}

#[test]
fn not_a_tlog() {
    let path = temp("notes.txt");
    std::fs::write(&path, "these are my flight notes, not a log\n".repeat(50)).unwrap();
    let (out, text) = replay(&path);
    assert!(!out.status.success());
    assert!(
        text.contains("is not a tlog") && text.contains("1850 bytes"),
        "{text}"
    );
    let _ = std::fs::remove_file(path);
}

#[test]
fn missing_file() {
    let (out, text) = replay(&temp("does-not-exist.tlog"));
    assert!(!out.status.success());
    assert!(text.contains("cannot open tlog"), "{text}");
}

fn telemetry_log(seconds: usize) -> Vec<u8> {
    let mut enc = Encoder::new(1, 1);
    let mut w = TlogWriter::new(Vec::new(), "memory");
    for i in 0..seconds * 10 {
        let t = i as f64 / 10.0;
        let gpi = ucav::MavMessage::GLOBAL_POSITION_INT(ucav::GLOBAL_POSITION_INT_DATA {
            alt: (1000.0 * (50.0 + 5.0 * (0.3 * t).sin())) as i32,
            vz: (-100.0 * 1.5 * (0.3 * t).cos()) as i16,
            ..Default::default()
        });
        w.write(1_700_000_000_000_000 + (t * 1e6) as u64, &enc.encode(&gpi))
            .unwrap();
    }
    w.finish().unwrap()
}

#[test]
fn truncated_file_replays_what_it_holds_and_says_so() {
    let bytes = telemetry_log(60);
    let path = temp("cut.tlog");
    std::fs::write(&path, &bytes[..bytes.len() - 7]).unwrap();
    let (out, text) = replay(&path);
    assert!(out.status.success(), "{text}");
    // 600 records written, the last cut: 599 read, the cut bytes counted as skipped.
    assert!(text.contains("599 records"), "{text}");
    assert!(!text.contains(" 0 bytes skipped"), "{text}");
    let _ = std::fs::remove_file(path);
}

#[test]
fn a_log_without_altitude_telemetry_is_refused_with_counts() {
    let mut enc = Encoder::new(1, 1);
    let mut w = TlogWriter::new(Vec::new(), "memory");
    for i in 0..100u64 {
        let hb = ucav::MavMessage::HEARTBEAT(ucav::HEARTBEAT_DATA::default());
        w.write(1_700_000_000_000_000 + i * 1_000_000, &enc.encode(&hb))
            .unwrap();
    }
    let path = temp("heartbeats.tlog");
    std::fs::write(&path, w.finish().unwrap()).unwrap();
    let (out, text) = replay(&path);
    assert!(!out.status.success());
    assert!(
        text.contains("no usable altitude") && text.contains("100 records"),
        "{text}"
    );
    // Too short to score: a clear message too.
    let short = temp("short.tlog");
    std::fs::write(&short, telemetry_log(2)).unwrap();
    let (out, text) = replay(&short);
    assert!(!out.status.success());
    assert!(text.contains("error"), "{text}");
    let _ = std::fs::remove_file(path);
    let _ = std::fs::remove_file(short);
}
