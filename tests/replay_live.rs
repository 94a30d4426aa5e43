//! Live replay over loopback: 10 s of the real log at speed 20 through the `zero` link to a
//! UDP socket here; every downlink frame of the window arrives, byte-exact.
use std::net::UdpSocket;
use std::path::PathBuf;
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use ucavlink::replay::tlog::TlogReader;

const START_S: f64 = 590.0;
const END_S: f64 = 600.0;

fn real_log() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/arducopter-flight-v1.tlog")
}

/// The frames of the window that are not from a ground station (sysid 255), in log order.
fn expected_frames() -> Vec<Vec<u8>> {
    let mut reader = TlogReader::open(&real_log()).unwrap();
    let mut first = None;
    let mut frames = Vec::new();
    while let Some(r) = reader.next_record().unwrap() {
        let t0 = *first.get_or_insert(r.timestamp_us);
        let t = (r.timestamp_us as f64 - t0 as f64) * 1e-6;
        if (START_S..END_S).contains(&t) && r.frame.sysid() != 255 {
            frames.push(r.frame.bytes().to_vec());
        }
    }
    frames
}

#[test]
fn ten_seconds_at_speed_20_arrive_complete_and_byte_exact() {
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    socket
        .set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let port = socket.local_addr().unwrap().port();
    // The replay runs to its end (`output` waits) while a thread collects what arrives.
    let done = Arc::new(AtomicBool::new(false));
    let receiver = {
        let (socket, done) = (socket.try_clone().unwrap(), done.clone());
        std::thread::spawn(move || {
            let mut received = Vec::new();
            let mut buf = [0u8; 2048];
            loop {
                match socket.recv_from(&mut buf) {
                    Ok((n, _)) => received.push(buf[..n].to_vec()),
                    Err(_) if done.load(Ordering::SeqCst) => return received,
                    Err(_) => {}
                }
            }
        })
    };
    let started = Instant::now();
    let run = Command::new(env!("CARGO_BIN_EXE_ucavlink"))
        .args(["replay", real_log().to_str().unwrap()])
        .args(["--to", &format!("udpout:127.0.0.1:{port}")])
        .args(["--speed", "20", "--link", "zero"])
        .args(["--start", &START_S.to_string(), "--end", &END_S.to_string()])
        .output()
        .unwrap();
    done.store(true, Ordering::SeqCst);
    let received = receiver.join().unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    // 10 s of log at speed 20: about half a second.
    eprintln!("replay took {:.2} s", started.elapsed().as_secs_f64());
    let expected = expected_frames();
    assert!(
        expected.len() > 300,
        "window holds {} frames",
        expected.len()
    );
    assert_eq!(received.len(), expected.len());
    assert_eq!(received, expected, "frames are sent byte-exact, in order");
}

#[test]
fn bad_endpoint_or_speed_fails_cleanly() {
    for args in [
        vec!["--to", "tcp:127.0.0.1:1"],
        vec!["--to", "udpout:127.0.0.1:9", "--speed", "0"],
        vec!["--to", "udpout:127.0.0.1:9", "--start", "50", "--end", "10"],
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_ucavlink"))
            .args(["replay", real_log().to_str().unwrap()])
            .args(&args)
            .output()
            .unwrap();
        assert!(!out.status.success(), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("error") && !err.contains("panicked"), "{err}");
    }
}
