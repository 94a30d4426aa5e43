//! The gateway's data path over 127.0.0.1 with ephemeral ports: release timing on a constant
//! delay that must never stall (issue 14), and a captured log played as the vehicle
//! (`--vehicle tlog:FILE --speed X`) arriving in order at the log's pace.

mod interop_support;
use interop_support::Gateway;
use interop_support::timer_probe::TimerProbes;

use std::net::UdpSocket;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use ucavlink::proto::{self, Chunk, Encoder, ucav};
use ucavlink::replay::tlog::TlogReader;

/// The gateway's own messages (UCAV_LINK_STATUS, UCAV_PREDICTION) come from this component.
const GATEWAY_COMPID: u8 = 240;

/// Collects every frame a socket receives, with its arrival time, until `done` is set.
fn collect_frames(
    socket: UdpSocket,
    done: Arc<AtomicBool>,
) -> std::thread::JoinHandle<Vec<(Instant, Vec<u8>)>> {
    socket
        .set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    std::thread::spawn(move || {
        let mut frames = Vec::new();
        let mut buf = [0u8; 65536];
        while !done.load(Ordering::SeqCst) {
            let Ok(n) = socket.recv(&mut buf) else {
                continue;
            };
            let at = Instant::now();
            for chunk in proto::split(&buf[..n]) {
                if let Chunk::Frame(f) = chunk
                    && f.compid() != GATEWAY_COMPID
                {
                    frames.push((at, f.bytes().to_vec()));
                }
            }
        }
        frames
    })
}

fn constant_link_file(dir: &std::path::Path, delay_s: f64) -> PathBuf {
    let path = dir.join("constant.toml");
    let toml = format!(
        "[link]\nname = \"constant\"\ndescription = \"test: constant delay each way\"\n\
         [uplink]\ndelay = {{ kind = \"constant\", delay_s = {delay_s} }}\n\
         [downlink]\ndelay = {{ kind = \"constant\", delay_s = {delay_s} }}\n"
    );
    std::fs::write(&path, toml).unwrap();
    path
}

/// 1k frames/s from an external vehicle through a constant 50 ms link for 60 s: no frame
/// leaves more than 20 ms later than the machine itself wakes a sleeping thread. A release
/// thread stalled behind a preempted writer moved the maximum by 60 ms and more. On this
/// shared virtual machine a pinned real-time thread doing nothing but sleep to 1 ms deadlines
/// wakes up to ~20 ms late now and then with no load at all (docs/benchmarks.md, "Release
/// timing"), so an absolute 20 ms bound fails on the machine, not on the gateway: the
/// bound is 20 ms plus the worst lateness of timer probes running alongside, summed over the
/// CPUs (`interop_support::timer_probe`; the loop may meet a hiccup on each CPU in turn: CI
/// once saw 78.6 ms against a single probe's 44.2 ms on a host taking 41 % steal), which a
/// stall of the gateway's own loop does not move.
/// The assertion is on the gateway's own measure (send time − due time of every frame); the
/// end-to-end figure is printed only, as it also holds this test's own threads' scheduling
/// (286 ms once at load 17 on 2 cores while the gateway's maximum was 3.8 ms).
#[test]
fn constant_50_ms_link_at_1k_frames_per_s_for_60_s_never_releases_20_ms_late() {
    const DELAY_S: f64 = 0.050;
    const RATE_HZ: u64 = 1000;
    const RUN_S: u64 = 60;
    const LATE_LIMIT_S: f64 = 0.020;
    let dir = interop_support::scratch_dir("datapath-link");
    let link = constant_link_file(&dir, DELAY_S);
    let sink = UdpSocket::bind("127.0.0.1:0").unwrap();
    let sink_addr = sink.local_addr().unwrap();
    let mut gateway = Gateway::start(
        "datapath-stall",
        &[
            "--vehicle",
            "udpin:127.0.0.1:0",
            "--gcs",
            &format!("udpout:{sink_addr}"),
            "--link",
            link.to_str().unwrap(),
            "--compensate",
            "off",
            "--duration",
            &(RUN_S + 30).to_string(),
        ],
    );
    let vehicle_port: u16 = gateway.ready["vehicle"]["local"]
        .as_str()
        .and_then(|s| s.rsplit(':').next())
        .and_then(|p| p.parse().ok())
        .expect("vehicle port in the ready file");
    let origin = Instant::now();
    let done = Arc::new(AtomicBool::new(false));
    let receiver = collect_frames(sink, done.clone());
    let probes = TimerProbes::start();

    // The vehicle: TIMESYNC frames carrying their sequence number and send time.
    let vehicle = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut enc = Encoder::new(1, 1);
    let mut sent = 0u64;
    let start = Instant::now();
    while sent < RATE_HZ * RUN_S {
        let due =
            ((start.elapsed().as_secs_f64() * RATE_HZ as f64) as u64 + 1).min(RATE_HZ * RUN_S);
        while sent < due {
            let ns = origin.elapsed().as_nanos() as i64;
            let frame = enc.encode(&ucav::MavMessage::TIMESYNC(ucav::TIMESYNC_DATA {
                tc1: sent as i64,
                ts1: ns,
                ..Default::default()
            }));
            vehicle
                .send_to(&frame, ("127.0.0.1", vehicle_port))
                .unwrap();
            sent += 1;
        }
        std::thread::sleep(Duration::from_micros(500));
    }
    std::thread::sleep(Duration::from_secs_f64(DELAY_S + 0.5));
    done.store(true, Ordering::SeqCst);
    let frames = receiver.join().unwrap();
    let probe_max_s = probes.stop_summed_worst_lateness_s();
    let stats = gateway.stop();

    let mut late_max_s = f64::NEG_INFINITY;
    let mut seqs = Vec::new();
    for (at, bytes) in &frames {
        let view = proto::FrameView::new(bytes).unwrap();
        if let Some(ucav::MavMessage::TIMESYNC(t)) = proto::decode(&view) {
            let sent_s = t.ts1 as f64 * 1e-9;
            let arrived_s = at.duration_since(origin).as_secs_f64();
            late_max_s = late_max_s.max(arrived_s - sent_s - DELAY_S);
            seqs.push(t.tc1);
        }
    }
    let release_max_s = stats["release_error"]["max_s"].as_f64().unwrap();
    let release_p99_s = stats["release_error"]["p99_s"].as_f64().unwrap();
    println!(
        "{} of {sent} frames arrived; end to end − {DELAY_S} s: max {:.2} ms; gateway release \
         error p99 {:.3} ms, max {:.3} ms; timer probes' worst lateness summed over the CPUs {:.3} ms",
        seqs.len(),
        late_max_s * 1e3,
        release_p99_s * 1e3,
        release_max_s * 1e3,
        probe_max_s * 1e3
    );
    assert!(
        seqs.len() as u64 >= sent * 99 / 100,
        "{} of {sent}",
        seqs.len()
    );
    assert!(
        seqs.windows(2).all(|w| w[0] < w[1]),
        "FIFO on a constant delay"
    );
    // Never early: the link holds every frame its full delay.
    assert!(late_max_s > -0.001, "frames left early: {late_max_s}");
    assert!(
        release_max_s <= LATE_LIMIT_S + probe_max_s,
        "the gateway released a frame {:.1} ms late, while sleeping threads woke at worst \
         {:.1} ms late (summed over the CPUs)",
        release_max_s * 1e3,
        probe_max_s * 1e3
    );
}

fn real_log() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/arducopter-flight-v1.tlog")
}

/// The log's frames that are not from a ground station (sysid 255), with log seconds.
fn log_vehicle_frames() -> Vec<(f64, Vec<u8>)> {
    let mut reader = TlogReader::open(&real_log()).unwrap();
    let mut first = None;
    let mut frames = Vec::new();
    while let Some(r) = reader.next_record().unwrap() {
        let t0 = *first.get_or_insert(r.timestamp_us);
        if r.frame.sysid() != 255 {
            let t_s = r.timestamp_us.saturating_sub(t0) as f64 * 1e-6;
            frames.push((t_s, r.frame.bytes().to_vec()));
        }
    }
    frames
}

/// `--vehicle tlog:LOG --speed 20`: a plain UDP client receives the log's vehicle frames
/// through the gateway byte-exact, in order, each about (log time / 20) after the first; what
/// it sends the vehicle is dropped and counted.
#[test]
fn a_log_played_as_the_vehicle_arrives_in_order_at_its_pace_times_speed() {
    const SPEED: f64 = 20.0;
    const RUN_S: f64 = 4.0;
    let client = UdpSocket::bind("127.0.0.1:0").unwrap();
    let client_addr = client.local_addr().unwrap();
    let mut gateway = Gateway::start(
        "datapath-tlog",
        &[
            "--vehicle",
            &format!("tlog:{}", real_log().display()),
            "--speed",
            &SPEED.to_string(),
            "--gcs",
            &format!("udpout:{client_addr}"),
            "--link",
            "zero",
            "--compensate",
            "off",
            "--duration",
            &RUN_S.to_string(),
        ],
    );
    let gcs = gateway.gcs_addr(0);
    let done = Arc::new(AtomicBool::new(false));
    let receiver = collect_frames(client.try_clone().unwrap(), done.clone());
    // Commands for the vehicle: the log cannot take them.
    let mut enc = Encoder::new(255, 190);
    for _ in 0..5 {
        let cmd = enc.encode(&ucav::MavMessage::COMMAND_LONG(ucav::COMMAND_LONG_DATA {
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }));
        client.send_to(&cmd, &gcs).unwrap();
        std::thread::sleep(Duration::from_millis(100));
    }
    std::thread::sleep(Duration::from_secs_f64(RUN_S + 0.5));
    done.store(true, Ordering::SeqCst);
    let received = receiver.join().unwrap();
    let stats = gateway.stop();

    let expected = log_vehicle_frames();
    // Frames sent before the client's socket was read are still in its buffer: none is lost.
    assert!(
        received.len() > 500,
        "only {} frames in {RUN_S} s at {SPEED}x",
        received.len()
    );
    let n = received.len().min(expected.len());
    for (i, ((_, got), (_, want))) in received.iter().zip(&expected).enumerate().take(n) {
        assert_eq!(got, want, "frame {i} differs (in order, byte-exact)");
    }
    // Pace: arrival − first arrival ≈ (log time − first log time) / speed. The run covers
    // about RUN_S × SPEED seconds of log.
    let (t0, log0) = (received[0].0, expected[0].0);
    let mut worst_s: f64 = 0.0;
    for ((at, _), (log_s, _)) in received.iter().zip(&expected) {
        let want_s = (log_s - log0) / SPEED;
        worst_s = worst_s.max((at.duration_since(t0).as_secs_f64() - want_s).abs());
    }
    let last_log_s = expected[n - 1].0 - log0;
    println!(
        "{n} frames, {last_log_s:.1} s of log in {RUN_S} s; worst pace error {:.1} ms",
        worst_s * 1e3
    );
    assert!(worst_s < 0.25, "pace error {worst_s:.3} s");
    assert!(
        (last_log_s / SPEED - RUN_S).abs() < 1.0,
        "{last_log_s:.1} s of log in {RUN_S} s at {SPEED}x"
    );
    let log = &stats["vehicle_log"];
    assert_eq!(log["frames_fed"].as_u64(), Some(n as u64), "{log}");
    assert!(
        log["uplink_frames_dropped"].as_u64().unwrap_or(0) >= 5,
        "uplink to a log is dropped and counted: {log}"
    );
    assert_eq!(stats["send_failures"].as_u64(), Some(0));
}
