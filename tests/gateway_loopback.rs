//! The real `ucavlink gateway` binary on 127.0.0.1 with ephemeral ports: a Rust UDP client
//! hears the built-in vehicle's HEARTBEAT, flies it with UCAV_ACCEL_COMMAND and sees
//! UCAV_STATE's applied command follow; the statistics are written on exit.

mod interop_support;
use interop_support::{receive_until, scratch_dir};
use std::net::{SocketAddr, UdpSocket};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use ucav::MavMessage;
use ucavlink::proto::{Encoder, ucav};

/// Kills the gateway if the test fails half-way.
struct Gateway(Child);

impl Drop for Gateway {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn start_gateway(dir: &Path, extra: &[&str]) -> (Gateway, serde_json::Value) {
    std::fs::create_dir_all(dir).unwrap();
    let ready = dir.join("ready.json");
    let child = Command::new(env!("CARGO_BIN_EXE_ucavlink"))
        .arg("gateway")
        .args(["--ready-file", ready.to_str().unwrap()])
        .args(["--stats", dir.join("stats.json").to_str().unwrap()])
        .args(extra)
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("start ucavlink");
    let gateway = Gateway(child);
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        if let Ok(text) = std::fs::read_to_string(&ready) {
            let v: serde_json::Value = serde_json::from_str(&text).expect("ready file is JSON");
            return (gateway, v);
        }
        assert!(Instant::now() < deadline, "no ready file after 20 s");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn gcs_addr(ready: &serde_json::Value) -> SocketAddr {
    ready["gcs"][0]["local"]
        .as_str()
        .expect("gcs[0].local")
        .parse()
        .expect("socket address")
}

#[test]
fn heartbeat_within_2_s_and_commands_are_followed() {
    let dir = scratch_dir("loopback");
    let (mut gateway, ready) = start_gateway(
        &dir,
        &[
            "--gcs",
            "udpin:127.0.0.1:0",
            "--link",
            "paper",
            "--duration",
            "12",
        ],
    );
    let gcs = gcs_addr(&ready);
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut enc = Encoder::new(255, 190);
    let heartbeat = MavMessage::HEARTBEAT(ucav::HEARTBEAT_DATA {
        mavtype: ucav::MavType::MAV_TYPE_GCS,
        autopilot: ucav::MavAutopilot::MAV_AUTOPILOT_INVALID,
        ..Default::default()
    });
    let started = Instant::now();
    socket.send_to(&enc.encode(&heartbeat), gcs).unwrap();
    let mut heard = None;
    receive_until(
        &socket,
        started + Duration::from_secs(2),
        |sys, comp, msg| {
            if sys == 1 && comp == 1 && matches!(msg, MavMessage::HEARTBEAT(_)) {
                heard = Some(started.elapsed());
                return false;
            }
            true
        },
    );
    let heard = heard.expect("a vehicle HEARTBEAT within 2 s");
    eprintln!(
        "vehicle HEARTBEAT after {:.0} ms",
        heard.as_secs_f64() * 1e3
    );

    // Fly: a_yc = 2 m/s² at 10 Hz for 4 s; UCAV_STATE must report it applied.
    let command = MavMessage::UCAV_ACCEL_COMMAND(ucav::UCAV_ACCEL_COMMAND_DATA {
        time_usec: 0,
        accel_cmd_m_s2: 2.0,
        target_system: 1,
        target_component: 1,
    });
    let flying = Instant::now();
    let mut next_send = flying;
    let mut followed_after = None;
    let mut max_accel = f32::NEG_INFINITY;
    receive_until(&socket, flying + Duration::from_secs(4), |_, _, msg| {
        if Instant::now() >= next_send {
            socket.send_to(&enc.encode(&command), gcs).unwrap();
            next_send += Duration::from_millis(100);
        }
        if let MavMessage::UCAV_STATE(s) = msg {
            if s.applied_accel_cmd_m_s2 == 2.0 && followed_after.is_none() {
                followed_after = Some(flying.elapsed());
            }
            if followed_after.is_some() {
                max_accel = max_accel.max(s.accel_m_s2);
            }
        }
        true
    });
    let followed_after = followed_after.expect("UCAV_STATE shows the applied command");
    eprintln!(
        "command applied, seen after {:.0} ms; a_y reached {max_accel:.2} m/s²",
        followed_after.as_secs_f64() * 1e3
    );
    // Up 0 s + down ≤ 0.6 s on the paper link, plus the 50 Hz stream period.
    assert!(followed_after < Duration::from_millis(1500));
    assert!(
        max_accel > 1.0,
        "the CAS tracks the command: a_y {max_accel}"
    );

    // SIGTERM-free clean exit at --duration, statistics flushed.
    let status = gateway.0.wait().unwrap();
    assert!(status.success(), "{status:?}");
    let stats: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("stats.json")).unwrap()).unwrap();
    eprintln!(
        "release error p50 {:.1} µs p99 {:.1} µs",
        stats["release_error"]["p50_s"].as_f64().unwrap() * 1e6,
        stats["release_error"]["p99_s"].as_f64().unwrap() * 1e6
    );
    assert!(stats["uplink"]["frames_in"].as_u64().unwrap() >= 30);
    assert!(stats["downlink"]["frames_out"].as_u64().unwrap() > 100);
    let _ = std::fs::remove_dir_all(&dir);
}

/// An external vehicle: gateway A flies the built-in UCAV with the paper pilot and sends its
/// telemetry (zero delay, no messages of its own) to gateway B's `udpin:` vehicle endpoint; B
/// puts the paper link in between, estimates the vehicle clock from time_boot_ms, compensates,
/// serves a `udpin:` client and records a tlog.
#[test]
fn external_vehicle_through_a_second_gateway() {
    let dir = scratch_dir("external");
    let (mut b, ready_b) = start_gateway(
        &dir.join("b"),
        &[
            "--vehicle",
            "udpin:127.0.0.1:0",
            "--gcs",
            "udpin:127.0.0.1:0",
            "--link",
            "paper",
            "--duration",
            "10",
            "--tlog",
            dir.join("tlog").to_str().unwrap(),
        ],
    );
    let b_vehicle = ready_b["vehicle"]["local"].as_str().unwrap().to_string();
    let a_config = dir.join("a.toml");
    std::fs::write(
        &a_config,
        "[gateway]\nprediction_rate_hz = 0.0\nlink_status_rate_hz = 0.0\n",
    )
    .unwrap();
    let b_gcs = gcs_addr(&ready_b);
    let a_gcs = format!("udpout:{b_vehicle}");
    let (_a, _) = start_gateway(
        &dir.join("a"),
        &[
            "--config",
            a_config.to_str().unwrap(),
            "--gcs",
            &a_gcs,
            "--link",
            "zero",
            "--pilot",
            "paper",
            "--duration",
            "10",
        ],
    );
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut enc = Encoder::new(255, 190);
    socket
        .send_to(
            &enc.encode(&MavMessage::HEARTBEAT(ucav::HEARTBEAT_DATA::default())),
            b_gcs,
        )
        .unwrap();
    let mut ages = Vec::new();
    let mut heartbeats = 0;
    let mut last_ping = Instant::now();
    receive_until(
        &socket,
        Instant::now() + Duration::from_secs(6),
        |sys, comp, msg| {
            if last_ping.elapsed() > Duration::from_secs(1) {
                last_ping = Instant::now();
                let hb = MavMessage::HEARTBEAT(ucav::HEARTBEAT_DATA::default());
                let _ = socket.send_to(&enc.encode(&hb), b_gcs);
            }
            match msg {
                MavMessage::HEARTBEAT(_) if sys == 1 && comp == 1 => heartbeats += 1,
                MavMessage::UCAV_PREDICTION(p) if comp == 240 => ages.push(p.sample_age_s),
                _ => {}
            }
            true
        },
    );
    assert!(
        heartbeats >= 3,
        "vehicle heartbeats through B: {heartbeats}"
    );
    assert!(
        ages.len() > 20,
        "B's UCAV_PREDICTION at 10 Hz: {}",
        ages.len()
    );
    // The age of the newest sample is the downlink delay (≤ 0.6 s) plus a stream period: the
    // vehicle clock (started later than B's) was estimated, or the ages would be off by the
    // difference of the start times.
    let late = &ages[ages.len() / 2..];
    assert!(
        late.iter().all(|a| (-0.01..0.7).contains(a)),
        "sample ages {late:?}"
    );
    let status = b.0.wait().unwrap();
    assert!(status.success());
    let stats: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("b/stats.json")).unwrap()).unwrap();
    assert!(stats["downlink"]["frames_rewritten"].as_u64().unwrap() > 100);
    // Two tlogs: the ground side (…-ground.tlog) and the vehicle side (…-vehicle.tlog).
    let mut tlogs: Vec<_> = std::fs::read_dir(dir.join("tlog"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    tlogs.sort();
    assert_eq!(tlogs.len(), 2, "{tlogs:?}");
    for (path, side) in tlogs.iter().zip(["-ground.tlog", "-vehicle.tlog"]) {
        assert!(path.to_string_lossy().ends_with(side), "{}", path.display());
        let tlog_len = std::fs::metadata(path).unwrap().len();
        assert!(tlog_len > 10_000, "{} of {tlog_len} bytes", path.display());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A formation: `--vehicle sim:ucav-a --count 8` behind one `udpin:` endpoint. A Rust ground
/// station hears every sysid's HEARTBEAT and UCAV_PREDICTION; a command addressed to vehicle 3
/// is flown by vehicle 3 only; the statistics list every vehicle.
#[test]
fn formation_of_eight_serves_every_sysid_and_routes_by_target() {
    const N: u8 = 8;
    let dir = scratch_dir("formation");
    let (mut gateway, ready) = start_gateway(
        &dir,
        &[
            "--vehicle",
            "sim:ucav-a",
            "--count",
            &N.to_string(),
            "--gcs",
            "udpin:127.0.0.1:0",
            "--link",
            "paper",
            "--duration",
            "9",
        ],
    );
    let gcs = gcs_addr(&ready);
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut enc = Encoder::new(255, 190);
    let heartbeat = MavMessage::HEARTBEAT(ucav::HEARTBEAT_DATA::default());
    socket.send_to(&enc.encode(&heartbeat), gcs).unwrap();
    let command = MavMessage::UCAV_ACCEL_COMMAND(ucav::UCAV_ACCEL_COMMAND_DATA {
        time_usec: 0,
        accel_cmd_m_s2: 2.0,
        target_system: 3,
        target_component: 1,
    });
    let mut heartbeats = [0u32; N as usize + 1];
    let mut predictions = [0u32; N as usize + 1];
    let mut applied = [false; N as usize + 1];
    let start = Instant::now();
    let mut next_send = start;
    receive_until(&socket, start + Duration::from_secs(5), |sys, comp, msg| {
        if Instant::now() >= next_send {
            socket.send_to(&enc.encode(&command), gcs).unwrap();
            socket.send_to(&enc.encode(&heartbeat), gcs).unwrap();
            next_send += Duration::from_millis(100);
        }
        let Some(i) = (1..=N).contains(&sys).then_some(sys as usize) else {
            return true;
        };
        match msg {
            MavMessage::HEARTBEAT(_) if comp == 1 => heartbeats[i] += 1,
            MavMessage::UCAV_PREDICTION(p) if comp == 240 && p.target_system == sys => {
                predictions[i] += 1
            }
            MavMessage::UCAV_STATE(s) if s.applied_accel_cmd_m_s2 == 2.0 => applied[i] = true,
            _ => {}
        }
        true
    });
    eprintln!("heartbeats {heartbeats:?} predictions {predictions:?}");
    // Frames released together (a backlog the paper link lets go when its delay drops) share
    // datagrams: never more than 1400 bytes, never a frame cut across two.
    let (mut datagrams, mut frames, mut largest, mut broken) = (0u32, 0u32, 0usize, 0u32);
    let mut buf = [0u8; 65536];
    let until = Instant::now() + Duration::from_secs(2);
    socket
        .set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    while Instant::now() < until {
        let Ok((n, _)) = socket.recv_from(&mut buf) else {
            continue;
        };
        datagrams += 1;
        largest = largest.max(n);
        for chunk in ucavlink::proto::split(&buf[..n]) {
            match chunk {
                ucavlink::proto::Chunk::Frame(_) => frames += 1,
                _ => broken += 1,
            }
        }
    }
    eprintln!("{frames} frames in {datagrams} datagrams, largest {largest} bytes");
    assert_eq!(broken, 0);
    assert!(largest <= 1400, "{largest}");
    assert!(frames > datagrams, "{frames} frames, {datagrams} datagrams");
    for sysid in 1..=N as usize {
        assert!(heartbeats[sysid] >= 3, "sysid {sysid}: {heartbeats:?}");
        assert!(predictions[sysid] >= 20, "sysid {sysid}: {predictions:?}");
        assert_eq!(applied[sysid], sysid == 3, "sysid {sysid}: {applied:?}");
    }
    let status = gateway.0.wait().unwrap();
    assert!(status.success(), "{status:?}");
    let stats: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("stats.json")).unwrap()).unwrap();
    let vehicles = stats["vehicles"]
        .as_array()
        .expect("per-vehicle statistics");
    let sysids: Vec<u64> = vehicles
        .iter()
        .map(|v| v["sysid"].as_u64().unwrap())
        .collect();
    assert_eq!(sysids, (1..=u64::from(N)).collect::<Vec<_>>());
    let per_vehicle: u64 = vehicles
        .iter()
        .map(|v| v["downlink"]["frames_out"].as_u64().unwrap())
        .sum();
    assert_eq!(
        stats["downlink"]["frames_out"].as_u64().unwrap(),
        per_vehicle
    );
    // The shell times every vehicle's releases on its own as well.
    let timed: u64 = vehicles
        .iter()
        .map(|v| {
            v["release_error"]["count"]
                .as_u64()
                .expect("per-vehicle release error")
        })
        .sum();
    assert_eq!(timed, stats["release_error"]["count"].as_u64().unwrap());
    // Vehicle 3 got the commands; the others only the heartbeats (broadcast).
    let uplink = |i: usize| vehicles[i]["uplink"]["frames_in"].as_u64().unwrap();
    let others: Vec<u64> = (0..N as usize).filter(|&i| i != 2).map(uplink).collect();
    assert!(others.iter().all(|&n| n == others[0]), "{others:?}");
    assert!(uplink(2) >= others[0] + 40, "{} vs {others:?}", uplink(2));
    let _ = std::fs::remove_dir_all(&dir);
}
