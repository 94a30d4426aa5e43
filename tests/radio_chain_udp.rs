//! The two-gateway radio check over real UDP (docs/design.md, "Vehicle time"): `ucavlink
//! gateway` A (built-in vehicle, `--link paper --compensate off`) plays a radio in front of
//! `ucavlink gateway` B (`--vehicle udpout:` A, `--link zero`, compensating, the pilot at its
//! ground side), on 127.0.0.1 with ephemeral ports, beside single gateways on the paper link
//! (compensating, and not). A Rust ground station scores the GLOBAL_POSITION_INT it gets
//! against the vehicle's truth (UCAV_STATE) at the present vehicle time, which SYSTEM_TIME ties
//! to this host's Unix clock.

mod interop_support;
use interop_support::Gateway;
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use ucav::MavMessage;
use ucavlink::proto::{self, Chunk, Encoder, ucav};

const DURATION_S: f64 = 25.0;
const SCORE_FROM_S: f64 = 5.0;

/// `ucavlink gateway ARGS` with one `udpin:` ground-station endpoint, bounded in time; the
/// address of that endpoint.
fn start_gateway(tag: &str, extra: &[&str]) -> (Gateway, SocketAddr) {
    let duration = DURATION_S.to_string();
    let mut args = vec!["--gcs", "udpin:127.0.0.1:0", "--duration", &duration];
    args.extend_from_slice(extra);
    let gateway = Gateway::start(tag, &args);
    let gcs = gateway.gcs_addr(0).parse().expect("socket address");
    (gateway, gcs)
}

fn unix_now_s() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .expect("after 1970")
        .as_secs_f64()
}

/// What the ground station heard: shown GLOBAL_POSITION_INT (arrival Unix time, altitude,
/// climb), the truth (vehicle time, altitude, climb), Unix − boot from SYSTEM_TIME.
#[derive(Default)]
struct Heard {
    shown: Vec<(f64, f64, f64)>,
    truth: Vec<(f64, f64, f64)>,
    unix_minus_boot_s: Option<f64>,
}

/// Listens at a ground station of the gateway at `gcs` until it stops.
fn listen(gcs: SocketAddr) -> Heard {
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    socket
        .set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let mut enc = Encoder::new(255, 190);
    let heartbeat = enc.encode(&MavMessage::HEARTBEAT(ucav::HEARTBEAT_DATA::default()));
    let mut heard = Heard::default();
    let started = Instant::now();
    let mut last_heartbeat: Option<Instant> = None;
    let mut buf = [0u8; 2048];
    while started.elapsed().as_secs_f64() < DURATION_S + 1.0 {
        if last_heartbeat.is_none_or(|t| t.elapsed() > Duration::from_secs(1)) {
            socket.send_to(&heartbeat, gcs).unwrap();
            last_heartbeat = Some(Instant::now());
        }
        let Ok((n, _)) = socket.recv_from(&mut buf) else {
            continue;
        };
        let unix_s = unix_now_s();
        for chunk in proto::split(&buf[..n]) {
            let Chunk::Frame(f) = chunk else { continue };
            if f.compid() != 1 {
                continue;
            }
            match proto::decode(&f) {
                Some(MavMessage::GLOBAL_POSITION_INT(d)) => {
                    heard
                        .shown
                        .push((unix_s, f64::from(d.alt) * 1e-3, -f64::from(d.vz) * 1e-2))
                }
                Some(MavMessage::UCAV_STATE(d)) => heard.truth.push((
                    d.time_usec as f64 * 1e-6,
                    f64::from(d.altitude_m),
                    f64::from(d.climb_m_s),
                )),
                Some(MavMessage::SYSTEM_TIME(d)) if d.time_unix_usec > 0 => {
                    // time_boot_ms is floored: the smallest difference is the closest.
                    let v = d.time_unix_usec as f64 * 1e-6 - f64::from(d.time_boot_ms) * 1e-3;
                    heard.unix_minus_boot_s = Some(heard.unix_minus_boot_s.map_or(v, |o| o.min(v)));
                }
                _ => {}
            }
        }
    }
    heard
}

/// RMS (altitude m, climb m/s) of what was shown against the truth at the present.
fn score(heard: &Heard) -> (f64, f64, usize) {
    let offset_s = heard.unix_minus_boot_s.expect("SYSTEM_TIME heard");
    let mut truth = heard.truth.clone();
    truth.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (mut sum_h, mut sum_v, mut n) = (0.0, 0.0, 0usize);
    for &(unix_s, altitude_m, climb_m_s) in &heard.shown {
        let t = unix_s - offset_s;
        if t < SCORE_FROM_S {
            continue;
        }
        let i = truth.partition_point(|s| s.0 <= t);
        if i == 0 || i == truth.len() {
            continue;
        }
        let (a, b) = (truth[i - 1], truth[i]);
        let w = (t - a.0) / (b.0 - a.0);
        sum_h += (altitude_m - (a.1 + w * (b.1 - a.1))).powi(2);
        sum_v += (climb_m_s - (a.2 + w * (b.2 - a.2))).powi(2);
        n += 1;
    }
    assert!(n > 200, "{n} scored samples");
    ((sum_h / n as f64).sqrt(), (sum_v / n as f64).sqrt(), n)
}

fn print(name: &str, (altitude_m, climb_m_s, n): (f64, f64, usize)) {
    eprintln!("{name:<24} altitude {altitude_m:.4} m  climb {climb_m_s:.4} m/s  ({n})");
}

#[test]
fn a_gateway_behind_a_gateway_radio_compensates_from_the_vehicle_clocks() {
    let single = ["--link", "paper", "--pilot", "paper", "--compensate"];
    let (_on, on_gcs) = start_gateway("chain-single-on", &[&single[..], &["on"]].concat());
    let (_off, off_gcs) = start_gateway("chain-single-off", &[&single[..], &["off"]].concat());
    // Two radios, each a gateway in front of one that compensates: the second trusts this
    // host's (shared) Unix clock.
    let radio = ["--link", "paper", "--pilot", "none", "--compensate", "off"];
    let (_a, a_gcs) = start_gateway("chain-radio-a", &radio);
    let (_a2, a2_gcs) = start_gateway("chain-radio-a2", &radio);
    let (vehicle, vehicle2) = (format!("udpout:{a_gcs}"), format!("udpout:{a2_gcs}"));
    let behind = ["--link", "zero", "--pilot", "paper", "--vehicle"];
    let (mut b, b_gcs) = start_gateway("chain-b", &[&behind[..], &[vehicle.as_str()]].concat());
    let synced_args = [vehicle2.as_str(), "--unix-clock-error", "0.002"];
    let (mut b2, b2_gcs) = start_gateway("chain-b2", &[&behind[..], &synced_args[..]].concat());
    let heard = std::thread::scope(|s| {
        let runs: Vec<_> = [on_gcs, off_gcs, b_gcs, b2_gcs]
            .into_iter()
            .map(|gcs| s.spawn(move || listen(gcs)))
            .collect();
        runs.into_iter()
            .map(|r| score(&r.join().unwrap()))
            .collect::<Vec<_>>()
    });
    let [on, off, behind, synced] = heard[..] else {
        unreachable!("four runs")
    };
    print("single, knows the delay", on);
    print("single, compensate off", off);
    print("behind, TIMESYNC", behind);
    print("behind, SYSTEM_TIME", synced);
    eprintln!(
        "behind/known: TIMESYNC altitude {:.3} climb {:.3}; SYSTEM_TIME altitude {:.3} climb {:.3}",
        behind.0 / on.0,
        behind.1 / on.1,
        synced.0 / on.0,
        synced.1 / on.1
    );
    let age = b.stop()["sample_age"].clone();
    eprintln!("B sample_age {age}");
    assert_eq!(age["source"], "timesync", "{age}");
    let bound_s = age["error_bound_s"].as_f64().unwrap();
    assert!(bound_s > 0.0 && bound_s < 0.1, "{age}");
    // B sees none of the radio's delay on its own link, yet removes most of it.
    assert!(behind.0 * 4.0 < off.0, "altitude {behind:?} vs off {off:?}");
    assert!(behind.1 * 2.0 < off.1, "climb {behind:?} vs off {off:?}");
    assert_eq!(b2.stop()["sample_age"]["source"], "system-time");
    // The acceptance check: within 1.5x of a gateway that knows the delay.
    assert!(synced.0 <= 1.5 * on.0, "altitude {synced:?} vs {on:?}");
    assert!(synced.1 <= 1.5 * on.1, "climb {synced:?} vs {on:?}");
}
