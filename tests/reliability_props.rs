//! Bounded property tests (CI) for the parsers and the core that take outside input: every
//! config loader on mutated and arbitrary TOML, `GatewayCore::handle_datagram` on arbitrary
//! bytes from arbitrary peers, and the tlog reader on logs whose timestamps go backwards.

use std::net::{IpAddr, Ipv4Addr, SocketAddr};

use proptest::prelude::*;
use ucav::MavMessage;
use ucavlink::estimate::EstimatorConfig;
use ucavlink::gateway::access::MAX_LEARNED_CLIENTS;
use ucavlink::gateway::{
    CoreOptions, Formation, GatewayConfig, GatewayCore, Peer, UdpEndpoint, VehicleSetup,
};
use ucavlink::link::LinkProfile;
use ucavlink::proto::{Encoder, ucav};
use ucavlink::replay::tlog::{TlogReader, TlogWriter};
use ucavlink::sim::{Airframe, Scenario};

const SEEDS: [&str; 6] = [
    include_str!("../configs/ucav-a.toml"),
    include_str!("../configs/paper.toml"),
    include_str!("../configs/estimator.toml"),
    include_str!("../configs/links/lossy.toml"),
    include_str!("../configs/links/wsn.toml"),
    "[gateway]\ngcs = [\"udpin:127.0.0.1:0\"]\nallow = [\"10.0.0.0/8\"]\nclient_rate_fps = 50.0\n",
];

/// Every loader on one text: none may panic; an accepted text is usable.
fn load_everything(text: &str) {
    let _ = Airframe::from_toml_str(text, "prop");
    let _ = Scenario::from_toml_str(text, "prop");
    // Trace files named by a mutated profile are not read (no file system in a property).
    if !text.contains("path") && !text.contains("file") {
        let _ = LinkProfile::from_toml_str(text, "prop", None);
    }
    let _ = EstimatorConfig::from_toml_str(text, "prop");
    if let Ok(c) = GatewayConfig::from_toml_str(text, "prop") {
        let _ = c.predictor_kind();
    }
}

/// A seed config with one line replaced by `replacement`, or a value swapped for `value`.
fn mutated(seed: usize, line: usize, replacement: &str, value: &str) -> String {
    let lines: Vec<&str> = SEEDS[seed % SEEDS.len()].lines().collect();
    let target = line % lines.len().max(1);
    lines
        .iter()
        .enumerate()
        .map(|(i, l)| {
            if i != target {
                l.to_string()
            } else if let Some((key, _)) = l.split_once('=') {
                format!("{key}= {value}")
            } else {
                replacement.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
}

fn value_strategy() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("nan".to_string()),
        Just("inf".to_string()),
        Just("-inf".to_string()),
        Just("-1.0".to_string()),
        Just("0".to_string()),
        Just("1e308".to_string()),
        Just("18446744073709551615".to_string()),
        Just("\"\"".to_string()),
        Just("[]".to_string()),
        Just("{}".to_string()),
        Just("\"/dev/null\"".to_string()),
        any::<f64>().prop_map(|x| format!("{x:?}")),
        any::<i64>().prop_map(|x| x.to_string()),
        "[ -~]{0,24}",
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, .. ProptestConfig::default() })]

    #[test]
    fn config_loaders_never_panic_on_mutated_configs(
        seed in 0usize..SEEDS.len(),
        line in 0usize..64,
        replacement in "[ -~]{0,40}",
        value in value_strategy(),
    ) {
        load_everything(&mutated(seed, line, &replacement, &value));
    }

    #[test]
    fn config_loaders_never_panic_on_arbitrary_text(text in "\\PC{0,400}") {
        load_everything(&text);
    }
}

/// A link with small queues, so the bound is reached.
const SMALL_QUEUES: &str = "[link]\nname = \"small\"\n\
    [uplink]\ndelay = { kind = \"constant\", delay_s = 0.3 }\nqueue_limit = 32\n\
    [downlink]\ndelay = { kind = \"constant\", delay_s = 0.3 }\nqueue_limit = 32\n";

fn core() -> GatewayCore {
    let gcs = vec![
        UdpEndpoint::parse("udpin:127.0.0.1:0").unwrap(),
        UdpEndpoint::parse("udpout:127.0.0.1:9").unwrap(),
    ];
    let link = LinkProfile::from_toml_str(SMALL_QUEUES, "small", None).unwrap();
    let mut options = CoreOptions::new(gcs, VehicleSetup::External { fixed: None }, link);
    options.client_rate_fps = Some(200.0);
    GatewayCore::new(options).unwrap()
}

/// A datagram: garbage, a valid frame, or a valid frame with garbage around it.
fn datagram_strategy() -> impl Strategy<Value = Vec<u8>> {
    let frame =
        (any::<u8>(), any::<f32>(), any::<u32>(), any::<i32>()).prop_map(|(sysid, x, t, alt)| {
            let mut enc = Encoder::new(sysid, 1);
            match t % 3 {
                0 => enc.encode(&MavMessage::UCAV_STATE(ucav::UCAV_STATE_DATA {
                    time_usec: u64::from(t),
                    altitude_m: x,
                    climb_m_s: x,
                    ..Default::default()
                })),
                1 => enc.encode(&MavMessage::GLOBAL_POSITION_INT(
                    ucav::GLOBAL_POSITION_INT_DATA {
                        time_boot_ms: t,
                        alt,
                        vz: (alt % 30_000) as i16,
                        ..Default::default()
                    },
                )),
                _ => enc.encode(&MavMessage::UCAV_ACCEL_COMMAND(
                    ucav::UCAV_ACCEL_COMMAND_DATA {
                        time_usec: u64::from(t),
                        accel_cmd_m_s2: x,
                        target_system: 1,
                        target_component: 1,
                    },
                )),
            }
        });
    prop_oneof![
        proptest::collection::vec(any::<u8>(), 0..300),
        frame.clone(),
        (
            proptest::collection::vec(any::<u8>(), 0..20),
            frame,
            proptest::collection::vec(any::<u8>(), 0..20)
        )
            .prop_map(|(a, f, b)| [a, f, b].concat()),
    ]
}

fn peer_strategy() -> impl Strategy<Value = Peer> {
    (0u8..3, any::<u8>(), any::<u16>()).prop_map(|(kind, host, port)| {
        let addr = SocketAddr::new(IpAddr::V4(Ipv4Addr::new(127, 0, 0, host)), port);
        match kind {
            0 => Peer::Gcs { endpoint: 0, addr },
            1 => Peer::Gcs { endpoint: 1, addr },
            _ => Peer::Vehicle(addr),
        }
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, .. ProptestConfig::default() })]

    #[test]
    fn core_survives_arbitrary_datagrams_from_arbitrary_peers_with_bounded_queues(
        inputs in proptest::collection::vec((0.0f64..0.05, peer_strategy(), datagram_strategy()), 1..300)
    ) {
        let mut core = core();
        let mut now_s = 0.0;
        for (dt, peer, bytes) in inputs {
            now_s += dt;
            core.handle_datagram(now_s, peer, &bytes);
            core.handle_timeout(now_s);
            let mut transmits = 0;
            while let Some(t) = core.poll_transmit() {
                prop_assert!(!t.bytes.is_empty());
                transmits += 1;
            }
            let r = core.report();
            // Each step sends at most both queues' worth (plus the gateway's own messages)
            // to each client: the transmit queue does not build up.
            prop_assert!(transmits <= (2 * 32 + 8) * (r.clients + 1));
            prop_assert!(r.uplink.queue_len <= 32 && r.downlink.queue_len <= 32);
            prop_assert!(r.clients <= MAX_LEARNED_CLIENTS + 1);
            if let Some(deadline) = core.next_deadline_s() {
                prop_assert!(deadline.is_finite());
            }
        }
        // After the link delay everything still queued leaves.
        core.handle_timeout(now_s + 1.0);
        let r = core.report();
        prop_assert_eq!(r.uplink.queue_len + r.downlink.queue_len, 0);
        let a = r.access;
        prop_assert!(a.rejected_samples <= r.downlink.frames_in);
    }

    /// A formation of three routes every uplink frame by its target: to one vehicle, to all
    /// (broadcast), or nowhere (counted), whatever else the datagrams hold; it never panics.
    #[test]
    fn formation_routes_every_frame_by_target_and_survives_garbage(
        inputs in proptest::collection::vec(
            (0.0f64..0.05, proptest::collection::vec(any::<u8>(), 0..4), datagram_strategy()),
            1..80,
        )
    ) {
        let config = GatewayConfig {
            gcs: vec!["udpin:127.0.0.1:0".to_string()],
            count: 3,
            link: "zero".to_string(),
            ..GatewayConfig::default()
        };
        let (options, _) = config.resolve(0.0).unwrap();
        let mut formation = Formation::new(options).unwrap();
        let gcs = Peer::Gcs { endpoint: 0, addr: SocketAddr::from(([127, 0, 0, 1], 5000)) };
        let mut enc = Encoder::new(255, 190);
        let (mut expected_in, mut expected_unroutable) = (0u64, 0u64);
        let mut now_s = 0.0;
        for (dt, targets, noise) in inputs {
            now_s += dt;
            let mut datagram = Vec::new();
            for target in targets {
                datagram.extend(enc.encode(&MavMessage::PARAM_REQUEST_LIST(
                    ucav::PARAM_REQUEST_LIST_DATA { target_system: target, target_component: 0 },
                )));
                match target {
                    0 => expected_in += 3,
                    1..=3 => expected_in += 1,
                    _ => expected_unroutable += 1,
                }
            }
            formation.handle_datagram(now_s, gcs, &datagram);
            // Arbitrary bytes from the same station: whatever they route to is counted too.
            let before = formation.report();
            formation.handle_datagram(now_s, gcs, &noise);
            let after = formation.report();
            expected_in += after.uplink.frames_in - before.uplink.frames_in;
            expected_unroutable += after.unroutable_frames - before.unroutable_frames;
            formation.handle_timeout(now_s);
            while formation.poll_transmit().is_some() {}
        }
        let r = formation.report();
        prop_assert_eq!(r.uplink.frames_in, expected_in);
        prop_assert_eq!(r.unroutable_frames, expected_unroutable);
        prop_assert_eq!(r.vehicles.len(), 3);
        let per_vehicle: u64 = r.vehicles.iter().map(|v| v.report.uplink.frames_in).sum();
        prop_assert_eq!(per_vehicle, r.uplink.frames_in);
    }

    #[test]
    fn tlog_reader_counts_timestamps_that_go_backwards(
        steps in proptest::collection::vec(-5_000_000i64..5_000_000, 1..60)
    ) {
        let frame = Encoder::new(1, 1).encode(&MavMessage::HEARTBEAT(ucav::HEARTBEAT_DATA::default()));
        let mut writer = TlogWriter::new(Vec::new(), "prop");
        let mut t: i64 = 1_700_000_000_000_000;
        let mut backwards = 0u64;
        writer.write(t as u64, &frame).unwrap();
        for step in &steps {
            let next = t + step;
            if next < t {
                backwards += 1;
            }
            t = next;
            writer.write(t as u64, &frame).unwrap();
        }
        let bytes = writer.finish().unwrap();
        let mut reader = TlogReader::new(bytes.as_slice(), "prop");
        let mut records = 0u64;
        while let Some(_record) = reader.next_record().unwrap() {
            records += 1;
        }
        let stats = reader.stats();
        // Every record is read, in file order, and each step back is counted.
        prop_assert_eq!(records, steps.len() as u64 + 1);
        prop_assert_eq!(stats.timestamps_backwards, backwards);
        prop_assert_eq!(stats.skipped_bytes(), 0);
    }
}
