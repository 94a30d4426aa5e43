//! The two-gateway radio check (docs/design.md, "Vehicle time"): the built-in vehicle → gateway A
//! (`--link paper --compensate off`, playing a radio that announces nothing) → gateway B
//! (`--link zero`, compensating from the delays it estimates from the vehicle's clocks) → a
//! ground station. B's shown error against the vehicle's truth must come within 1.5x of what a
//! single gateway reaches when it injects, and so knows, the delay. In process: two cores on one
//! virtual clock, A's ground-side frames fed into B's vehicle side and back.

use std::net::SocketAddr;

use ucavlink::gateway::core::builtin_vehicle;
use ucavlink::gateway::stats::SampleAgeReport;
use ucavlink::gateway::vehicle_time::DelaySource;
use ucavlink::gateway::{CoreOptions, GatewayCore, Peer, PilotPlan, UdpEndpoint, VehicleSetup};
use ucavlink::link::LinkProfile;
use ucavlink::proto::{self, Chunk};
use ucavlink::sim::Scenario;
use ucavlink_dialect::ucav::{self, MavMessage};

const UNIX_ZERO_S: f64 = 1.7e9;
/// Errors are scored from here on: the clock estimate and the predictor have settled.
const SCORE_FROM_S: f64 = 5.0;
const FLIGHT_S: f64 = 40.0;

fn addr(port: u16) -> SocketAddr {
    SocketAddr::from(([127, 0, 0, 1], port))
}

/// Routing keys only (no socket is opened): where A's ground side, B's vehicle side and the
/// ground station are.
fn a_addr() -> SocketAddr {
    addr(5760)
}
fn b_addr() -> SocketAddr {
    addr(14550)
}
fn ground() -> SocketAddr {
    addr(14560)
}

/// RMS of (shown − true) altitude and climb over the GLOBAL_POSITION_INT a ground station got.
#[derive(Debug, Default, Clone, Copy)]
struct Score {
    samples: u64,
    altitude_sq_m2: f64,
    climb_sq_m2_s2: f64,
}

impl Score {
    /// Scores the vehicle's GLOBAL_POSITION_INT in `datagram`, shown at `now_s`, against the
    /// truth of the vehicle (`truth` is gateway A's, or the single gateway's).
    fn add(&mut self, now_s: f64, datagram: &[u8], truth: &GatewayCore) {
        if now_s < SCORE_FROM_S {
            return;
        }
        for chunk in proto::split(datagram) {
            let Chunk::Frame(frame) = chunk else { continue };
            if frame.compid() != 1 {
                continue;
            }
            let Some(MavMessage::GLOBAL_POSITION_INT(d)) = proto::decode(&frame) else {
                continue;
            };
            let t = truth.truth().expect("the built-in vehicle's truth");
            let present = t.carried_to(truth.vehicle_now_s(now_s));
            let altitude_m = f64::from(d.alt) * 1e-3;
            let climb_m_s = -f64::from(d.vz) * 1e-2;
            self.samples += 1;
            self.altitude_sq_m2 += (altitude_m - present.altitude_m).powi(2);
            self.climb_sq_m2_s2 += (climb_m_s - present.climb_m_s).powi(2);
        }
    }

    fn altitude_rms_m(&self) -> f64 {
        (self.altitude_sq_m2 / self.samples as f64).sqrt()
    }

    fn climb_rms_m_s(&self) -> f64 {
        (self.climb_sq_m2_s2 / self.samples as f64).sqrt()
    }
}

fn pilot() -> PilotPlan {
    PilotPlan::Live(Scenario::load("paper").unwrap())
}

/// The built-in vehicle with its default (realistic) sensors behind `link`.
fn builtin_core(link: &str, gcs: SocketAddr, compensate: bool, pilot: PilotPlan) -> GatewayCore {
    let mut o = CoreOptions::new(
        vec![UdpEndpoint::Out(gcs)],
        VehicleSetup::Builtin(Box::new(builtin_vehicle("ucav-a", UNIX_ZERO_S).unwrap())),
        LinkProfile::load(link).unwrap(),
    );
    o.pilot = pilot;
    o.compensate = compensate;
    o.unix_time_at_zero_s = UNIX_ZERO_S;
    GatewayCore::new(o).unwrap()
}

/// One gateway that injects the paper link's delay, its pilot at the ground station.
fn single(compensate: bool) -> Score {
    let mut core = builtin_core("paper", ground(), compensate, pilot());
    let mut score = Score::default();
    while let Some(t) = core.next_deadline_s().filter(|t| *t <= FLIGHT_S) {
        core.handle_timeout(t);
        while let Some(tx) = core.poll_transmit() {
            score.add(t, &tx.bytes, &core);
        }
    }
    score
}

/// Gateway B in front of gateway A, the pilot at B's ground station (as a pilot flies through
/// a radio). Returns B's score, its sample-age report and the error of its vehicle clock at
/// the end (the built-in vehicle's clock is the virtual clock).
fn chain(ground_unix_error_s: Option<f64>, compensate: bool) -> (Score, SampleAgeReport, f64) {
    let mut a = builtin_core("paper", b_addr(), false, PilotPlan::None);
    let mut o = CoreOptions::new(
        vec![UdpEndpoint::Out(ground())],
        VehicleSetup::External {
            fixed: Some(a_addr()),
        },
        LinkProfile::load("zero").unwrap(),
    );
    o.pilot = pilot();
    o.compensate = compensate;
    // B's Unix clock is 1.5 ms off (NTP-grade); trusted, it is said to be within 2 ms.
    o.unix_time_at_zero_s = UNIX_ZERO_S + 0.0015;
    o.ground_unix_error_s = ground_unix_error_s;
    let mut b = GatewayCore::new(o).unwrap();
    let mut score = Score::default();
    fly_chain(&mut a, &mut b, FLIGHT_S, |t, bytes, a| {
        score.add(t, bytes, a)
    });
    let offset_error_s = b.vehicle_now_s(FLIGHT_S) - a.vehicle_now_s(FLIGHT_S);
    (score, b.sample_age_report(FLIGHT_S), offset_error_s)
}

/// Runs A and B on one virtual clock up to `until_s`, moving frames across the zero-delay hop
/// between them; `ground` gets what B sends its ground station (and A, for its truth).
fn fly_chain(
    a: &mut GatewayCore,
    b: &mut GatewayCore,
    until_s: f64,
    mut ground: impl FnMut(f64, &[u8], &GatewayCore),
) {
    let from_b = Peer::Gcs {
        endpoint: 0,
        addr: b_addr(),
    };
    loop {
        let next = [a.next_deadline_s(), b.next_deadline_s()]
            .into_iter()
            .flatten()
            .min_by(f64::total_cmp);
        let Some(t) = next.filter(|t| *t <= until_s) else {
            break;
        };
        a.handle_timeout(t);
        b.handle_timeout(t);
        // Until nothing is left at this instant.
        loop {
            let mut moved = false;
            while let Some(tx) = a.poll_transmit() {
                moved = true;
                b.handle_datagram(t, Peer::Vehicle(a_addr()), &tx.bytes);
            }
            while let Some(tx) = b.poll_transmit() {
                moved = true;
                match tx.dest {
                    Peer::Vehicle(_) => a.handle_datagram(t, from_b, &tx.bytes),
                    Peer::Gcs { .. } => ground(t, &tx.bytes, a),
                }
            }
            if !moved {
                break;
            }
        }
    }
}

fn print(name: &str, s: &Score) {
    eprintln!(
        "{name:<34} altitude {:.4} m  climb {:.4} m/s  ({} samples)",
        s.altitude_rms_m(),
        s.climb_rms_m_s(),
        s.samples
    );
}

/// The acceptance check: two gateways on one host share a synchronised Unix clock, so B
/// measures each sample's age from the vehicle's SYSTEM_TIME and compensates as well as a
/// gateway that injects the delay itself.
#[test]
fn a_gateway_behind_a_radio_compensates_within_one_and_a_half_of_one_that_knows_the_delay() {
    let known = single(true);
    let off = single(false);
    let (behind, age, offset_error_s) = chain(Some(0.002), true);
    let (behind_off, _, _) = chain(Some(0.002), false);
    print("single gateway, knows the delay", &known);
    print("single gateway, --compensate off", &off);
    print("behind the radio, SYSTEM_TIME", &behind);
    print("behind the radio, --compensate off", &behind_off);
    eprintln!("{age:?}");
    let ratio_alt = behind.altitude_rms_m() / known.altitude_rms_m();
    let ratio_climb = behind.climb_rms_m_s() / known.climb_rms_m_s();
    eprintln!("ratio altitude {ratio_alt:.3}  climb {ratio_climb:.3}");
    assert!(known.samples > 1000 && behind.samples > 1000);
    assert_eq!(age.source, DelaySource::SystemTime);
    let bound_s = age.error_bound_s.unwrap();
    assert!(bound_s < 0.01, "{age:?}");
    assert!((offset_error_s - 0.0015).abs() < 1e-6, "{offset_error_s}");
    assert!(offset_error_s.abs() <= bound_s);
    // The radio's delay is invisible to B's link: forwarding shows the delayed state.
    assert!(behind.altitude_rms_m() * 10.0 < behind_off.altitude_rms_m());
    assert!(ratio_alt <= 1.5, "altitude {ratio_alt}");
    assert!(ratio_climb <= 1.5, "climb {ratio_climb}");
}

/// Without a trusted Unix clock, TIMESYNC: the offset is known to lie in an interval as wide
/// as the link's smallest round trip, which this one-sided link (all of its 0–0.6 s on the
/// downlink) keeps at tens of ms; the midpoint's error stays inside the reported bound.
#[test]
fn timesync_behind_a_radio_keeps_the_clock_within_its_bound() {
    let known = single(true);
    let (behind, age, offset_error_s) = chain(None, true);
    let (behind_off, _, _) = chain(None, false);
    print("single gateway, knows the delay", &known);
    print("behind the radio, TIMESYNC", &behind);
    print("behind the radio, --compensate off", &behind_off);
    eprintln!("{age:?} offset error {offset_error_s:.4} s");
    eprintln!(
        "ratio altitude {:.3}  climb {:.3}",
        behind.altitude_rms_m() / known.altitude_rms_m(),
        behind.climb_rms_m_s() / known.climb_rms_m_s()
    );
    assert_eq!(age.source, DelaySource::Timesync);
    assert!(age.timesync_requests_sent >= 30, "{age:?}");
    let bound_s = age.error_bound_s.unwrap();
    assert!(bound_s > 0.0 && bound_s < 0.1, "{age:?}");
    assert!(
        offset_error_s.abs() <= bound_s,
        "{offset_error_s} vs {bound_s}"
    );
    // The radio's uplink is instant: its estimate is off by the offset's error only.
    assert!(age.uplink_delay_s.unwrap().abs() <= bound_s, "{age:?}");
    assert!(behind.altitude_rms_m() * 10.0 < behind_off.altitude_rms_m());
    assert!(behind.climb_rms_m_s() * 5.0 < behind_off.climb_rms_m_s());
}

/// The vehicle's frames reach B's ground station whatever B sends up: B's TIMESYNC requests
/// are answered by the vehicle, and its UCAV_LINK_STATUS names the source in use.
#[test]
fn link_status_reports_the_estimated_delays() {
    let mut a = builtin_core("paper", b_addr(), false, PilotPlan::None);
    let o = CoreOptions::new(
        vec![UdpEndpoint::Out(ground())],
        VehicleSetup::External {
            fixed: Some(a_addr()),
        },
        LinkProfile::load("zero").unwrap(),
    );
    let mut b = GatewayCore::new(o).unwrap();
    let mut statuses = Vec::new();
    let mut replies = 0;
    fly_chain(&mut a, &mut b, 12.0, |t, bytes, _| {
        for chunk in proto::split(bytes) {
            let Chunk::Frame(f) = chunk else { continue };
            match proto::decode(&f) {
                Some(MavMessage::UCAV_LINK_STATUS(s)) if f.compid() == 240 => {
                    statuses.push((t, s));
                }
                Some(MavMessage::TIMESYNC(d)) if d.tc1 != 0 => replies += 1,
                _ => {}
            }
        }
    });
    assert!(replies >= 10, "the vehicle answered {replies} requests");
    // A's and B's link status both reach the ground; B's is the one that says zero injected.
    let b_status: Vec<_> = statuses
        .iter()
        .filter(|(_, s)| s.delay_source != ucav::UcavDelaySource::UCAV_DELAY_SOURCE_INJECTED)
        .collect();
    let (_, last) = b_status.last().expect("B's UCAV_LINK_STATUS");
    assert_eq!(
        last.delay_source,
        ucav::UcavDelaySource::UCAV_DELAY_SOURCE_TIMESYNC
    );
    assert_eq!(last.downlink_delay_s, 0.0, "B injects nothing");
    // The radio's delay is 0–0.6 s: B's estimate of the newest sample's age is in that range.
    let d = f64::from(last.est_downlink_delay_s);
    let e = f64::from(last.delay_error_s);
    assert!((-e..=0.6 + e).contains(&d), "{last:?}");
    assert!(e > 0.0 && e < 0.3, "{last:?}");
    // A, injecting, says so.
    assert!(statuses.iter().any(|(_, s)| {
        s.delay_source == ucav::UcavDelaySource::UCAV_DELAY_SOURCE_INJECTED
            && s.delay_error_s == 0.0
    }));
}
