use super::rewrite::{FieldConventions, VerticalTarget, rewrite_vertical};
use super::signing::{Rejection, Signer, SigningKey, SigningVerifier};
use super::*;
use proptest::prelude::*;
use ucavlink_dialect::MessageData;

/// Unix time used by signing tests (2026-01-01).
const T0: f64 = 1_767_225_600.0;

fn heartbeat() -> ucav::MavMessage {
    ucav::MavMessage::HEARTBEAT(ucav::HEARTBEAT_DATA {
        custom_mode: 7,
        mavtype: ucav::MavType::MAV_TYPE_FIXED_WING,
        autopilot: ucav::MavAutopilot::MAV_AUTOPILOT_GENERIC,
        base_mode: ucav::MavModeFlag::empty(),
        system_status: ucav::MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

fn global_position(alt_mm: i32, rel_mm: i32, vz_cm_s: i16) -> ucav::MavMessage {
    ucav::MavMessage::GLOBAL_POSITION_INT(ucav::GLOBAL_POSITION_INT_DATA {
        time_boot_ms: 123_456,
        lat: 473_977_420,
        lon: 85_455_940,
        alt: alt_mm,
        relative_alt: rel_mm,
        vx: 120,
        vy: -45,
        vz: vz_cm_s,
        hdg: 27_000,
    })
}

fn frames_of(data: &[u8]) -> Vec<&[u8]> {
    split(data)
        .filter_map(|c| match c {
            Chunk::Frame(f) => Some(f.bytes()),
            _ => None,
        })
        .collect()
}

/// A v2 frame with an id no dialect of ours has (its CRC cannot be checked).
fn unknown_id_frame() -> Vec<u8> {
    let mut f = vec![STX_V2, 3, 0, 0, 9, 1, 1, 0x56, 0x34, 0x12, 1, 2, 3];
    f.extend_from_slice(&[0xAB, 0xCD]);
    f
}

#[test]
fn encoded_frames_decode_with_their_header() {
    let mut enc = Encoder::new(1, 1);
    enc.seq = 250;
    let bytes = enc.encode(&global_position(8_000_000, 7_000_000, -250));
    let view = FrameView::new(&bytes).expect("one frame");
    assert_eq!(view.version(), Version::V2);
    assert_eq!((view.seq(), view.sysid(), view.compid()), (250, 1, 1));
    assert_eq!(view.msgid(), 33);
    assert_eq!(check_crc(&view), CrcCheck::Valid);
    assert!(!view.is_signed());
    assert_eq!(
        decode(&view),
        Some(global_position(8_000_000, 7_000_000, -250))
    );
    assert_eq!(enc.seq, 251);

    let v1 = enc.encode_v1(&heartbeat()).expect("id 0 fits v1");
    let view = FrameView::new(&v1).expect("one frame");
    assert_eq!(view.version(), Version::V1);
    assert_eq!(view.seq(), 251);
    assert_eq!(check_crc(&view), CrcCheck::Valid);
    assert_eq!(decode(&view), Some(heartbeat()));
    assert!(decode_ardupilot(&view).is_some());
}

#[test]
fn v1_refuses_large_ids() {
    let mut enc = Encoder::new(1, 1);
    let msg = ucav::MavMessage::UCAV_ACCEL_COMMAND(ucav::UCAV_ACCEL_COMMAND_DATA::default());
    assert!(matches!(
        enc.encode_v1(&msg),
        Err(EncodeError::IdTooLargeForV1 { .. })
    ));
}

#[test]
fn several_frames_per_datagram_v1_and_v2() {
    let mut enc = Encoder::new(1, 1);
    let a = enc.encode(&heartbeat());
    let b = enc.encode_v1(&global_position(1, 2, 3)).unwrap();
    let c = unknown_id_frame();
    let d = enc.encode(&global_position(4, 5, 6));
    let datagram = [a.clone(), b.clone(), c.clone(), d.clone()].concat();
    let chunks: Vec<_> = split(&datagram).collect();
    assert_eq!(chunks.len(), 4);
    assert_eq!(frames_of(&datagram), vec![&a[..], &b[..], &c[..], &d[..]]);
    let Chunk::Frame(unknown) = chunks[2] else {
        panic!("unknown id must be a frame: {chunks:?}")
    };
    assert_eq!(check_crc(&unknown), CrcCheck::UnknownId);
    assert_eq!(unknown.msgid(), 0x123456);
}

#[test]
fn garbage_between_frames_is_reported_and_skipped() {
    let mut enc = Encoder::new(1, 1);
    let a = enc.encode(&heartbeat());
    let b = enc.encode(&heartbeat());
    let datagram = [&b"noise"[..], &a, &[0x00, 0x11], &b, &b"tail"[..]].concat();
    let chunks: Vec<_> = split(&datagram).collect();
    assert_eq!(
        chunks,
        vec![
            Chunk::Garbage(b"noise"),
            Chunk::Frame(FrameView::new(&a).unwrap()),
            Chunk::Garbage(&[0x00, 0x11]),
            Chunk::Frame(FrameView::new(&b).unwrap()),
            Chunk::Garbage(b"tail"),
        ]
    );
}

#[test]
fn truncated_tail_is_reported() {
    let mut enc = Encoder::new(1, 1);
    let a = enc.encode(&heartbeat());
    let b = enc.encode(&global_position(1, 2, 3));
    let datagram = [&a[..], &b[..b.len() - 3]].concat();
    let chunks: Vec<_> = split(&datagram).collect();
    assert_eq!(chunks.len(), 2);
    assert!(matches!(chunks[0], Chunk::Frame(_)));
    assert_eq!(chunks[1], Chunk::Truncated(&b[..b.len() - 3]));
    // A lone start byte is a truncated frame too.
    assert_eq!(
        split(&[STX_V2]).collect::<Vec<_>>(),
        vec![Chunk::Truncated(&[STX_V2])]
    );
}

#[test]
fn false_start_byte_does_not_swallow_the_next_frame() {
    let mut enc = Encoder::new(1, 1);
    let a = enc.encode(&global_position(1, 2, 3));
    // 0xFD with length 200 would run past `a`; 0xFE with a small length overlaps it.
    for noise in [
        vec![0x10, STX_V2, 200, 0, 0],
        vec![STX_V1, 4, 1, 1, 1, 0, 0xEE],
    ] {
        let datagram = [&noise[..], &a].concat();
        assert_eq!(frames_of(&datagram), vec![&a[..]], "noise {noise:02x?}");
        let garbage: usize = split(&datagram)
            .map(|c| match c {
                Chunk::Garbage(g) => g.len(),
                _ => 0,
            })
            .sum();
        assert_eq!(garbage, noise.len());
    }
}

/// The checksum is CRC-16/MCRF4XX: its catalogue check value (of "123456789") is 0x6F91,
/// and it agrees with the `mavlink` crate's on frames of every length.
#[test]
fn frame_crc_is_crc16_mcrf4xx_and_agrees_with_the_mavlink_crate() {
    assert_eq!(frame_crc(b"12345678", b'9'), 0x6F91);
    let mut bytes = Vec::new();
    let mut x: u32 = 12345;
    for len in 0..300 {
        for extra in [0u8, 50, 255] {
            assert_eq!(
                frame_crc(&bytes, extra),
                mavlink::calculate_crc(&bytes, extra),
                "{len} bytes, extra {extra}"
            );
        }
        x = x.wrapping_mul(1_103_515_245).wrapping_add(12345);
        bytes.push((x >> 16) as u8);
    }
}

#[test]
fn corrupted_frame_is_a_frame_with_a_bad_crc() {
    let mut enc = Encoder::new(1, 1);
    let mut a = enc.encode(&global_position(1, 2, 3));
    a[14] ^= 0x40;
    let chunks: Vec<_> = split(&a).collect();
    assert_eq!(chunks.len(), 1);
    let Chunk::Frame(f) = chunks[0] else {
        panic!("{chunks:?}")
    };
    assert_eq!(check_crc(&f), CrcCheck::Invalid);
    assert_eq!(decode(&f), None);
}

#[test]
fn fix_crc_repairs_an_edited_frame() {
    let mut enc = Encoder::new(1, 1);
    let mut a = enc.encode(&heartbeat());
    a[4] = 77; // new sequence number
    assert_eq!(check_crc(&FrameView::new(&a).unwrap()), CrcCheck::Invalid);
    assert!(fix_crc(&mut a));
    assert_eq!(check_crc(&FrameView::new(&a).unwrap()), CrcCheck::Valid);
    assert!(!fix_crc(&mut unknown_id_frame()));
}

fn key() -> SigningKey {
    SigningKey::from_passphrase("ucavlink test")
}

#[test]
fn sign_then_verify() {
    let mut signer = Signer::new(key(), 3);
    let mut enc = Encoder::new(255, 190);
    let mut verifier = SigningVerifier::new(key());
    let a = enc.encode_signed(&heartbeat(), &mut signer, T0);
    let b = enc.encode_signed(&heartbeat(), &mut signer, T0); // same time: timestamp still rises
    for bytes in [&a, &b] {
        let view = FrameView::new(bytes).unwrap();
        assert!(view.is_signed());
        assert_eq!(view.signature().unwrap()[0], 3);
        assert_eq!(check_crc(&view), CrcCheck::Valid);
        assert_eq!(decode(&view), Some(heartbeat()));
        assert_eq!(verifier.verify(&view, T0), Ok(()));
    }
    assert_eq!(verifier.counts().accepted, 2);
}

fn view(bytes: &[u8]) -> FrameView<'_> {
    FrameView::new(bytes).expect("one frame")
}

#[test]
fn verifier_rejects_wrong_key_replay_unsigned_and_stale() {
    let mut enc = Encoder::new(255, 190);
    let mut good = Signer::new(key(), 0);
    let mut wrong = Signer::new(SigningKey::from_passphrase("other"), 0);
    let mut verifier = SigningVerifier::new(key());

    let signed = enc.encode_signed(&heartbeat(), &mut good, T0);
    let forged = enc.encode_signed(&heartbeat(), &mut wrong, T0);
    let unsigned = enc.encode(&heartbeat());
    let v1 = enc.encode_v1(&heartbeat()).unwrap();

    assert_eq!(verifier.verify(&view(&signed), T0), Ok(()));
    assert_eq!(
        verifier.verify(&view(&signed), T0),
        Err(Rejection::Replayed)
    );
    assert_eq!(
        verifier.verify(&view(&forged), T0),
        Err(Rejection::BadSignature)
    );
    assert_eq!(
        verifier.verify(&view(&unsigned), T0),
        Err(Rejection::Unsigned)
    );
    assert_eq!(verifier.verify(&view(&v1), T0), Err(Rejection::Unsigned));
    // A tampered payload breaks the signature even with a fixed CRC.
    let mut tampered = signed.clone();
    tampered[12] ^= 1;
    let body = tampered.len() - SIGNATURE_LEN;
    let extra = crc_extra(0).unwrap();
    let crc = frame_crc(&tampered[1..body - 2], extra);
    tampered[body - 2..body].copy_from_slice(&crc.to_le_bytes());
    assert_eq!(
        verifier.verify(&view(&tampered), T0),
        Err(Rejection::BadSignature)
    );
    // A new stream (other link id) signed two minutes ago is outside the window.
    let mut old_link = Signer::new(key(), 9);
    let old = enc.encode_signed(&heartbeat(), &mut old_link, T0 - 120.0);
    assert_eq!(verifier.verify(&view(&old), T0), Err(Rejection::Stale));

    let c = verifier.counts();
    assert_eq!(
        (c.accepted, c.replayed, c.bad_signature, c.unsigned, c.stale),
        (1, 1, 2, 2, 1)
    );
}

#[test]
fn keys_load_from_hex_raw_and_passphrase() {
    let dir = std::env::temp_dir().join(format!("ucavlink-key-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let raw: [u8; 32] = core::array::from_fn(|i| i as u8 * 7);
    let hex: String = raw.iter().map(|b| format!("{b:02x}")).collect();
    std::fs::write(dir.join("raw.key"), raw).unwrap();
    std::fs::write(dir.join("hex.key"), format!("{hex}\n")).unwrap();
    std::fs::write(dir.join("bad.key"), "short").unwrap();
    let expected = SigningKey::from_bytes(raw);
    assert_eq!(
        SigningKey::from_file(&dir.join("raw.key")).unwrap(),
        expected
    );
    assert_eq!(
        SigningKey::from_file(&dir.join("hex.key")).unwrap(),
        expected
    );
    let err = SigningKey::from_file(&dir.join("bad.key")).unwrap_err();
    assert!(err.to_string().contains("bad.key"), "{err}");
    assert!(SigningKey::from_file(&dir.join("missing.key")).is_err());
    // MAVProxy: key = SHA-256(passphrase); SHA-256("abc") is a published test vector.
    assert_eq!(
        SigningKey::from_passphrase("abc"),
        SigningKey::from_hex("ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad")
            .unwrap()
    );
    std::fs::remove_dir_all(&dir).ok();
}

fn target(altitude_m: f64, climb_m_s: f64) -> VerticalTarget {
    VerticalTarget {
        altitude_m,
        climb_m_s,
        conventions: FieldConventions {
            local_origin_altitude_m: Some(7_900.0),
            vfr_hud_alt_offset_m: Some(0.0),
            ..FieldConventions::default()
        },
    }
}

#[test]
fn rewrite_global_position_int_round_trip() {
    let mut enc = Encoder::new(1, 1);
    enc.seq = 42;
    let original = enc.encode(&global_position(8_000_000, 7_500_000, 250));
    let view = FrameView::new(&original).unwrap();
    let out = rewrite_vertical(&view, &target(8_012.345, 3.21), None).expect("rewritten");
    let new = FrameView::new(&out).unwrap();
    assert_eq!(check_crc(&new), CrcCheck::Valid);
    assert_eq!((new.seq(), new.sysid(), new.compid()), (42, 1, 1));
    let Some(ucav::MavMessage::GLOBAL_POSITION_INT(d)) = decode(&new) else {
        panic!("not decoded")
    };
    assert_eq!(d.alt, 8_012_345);
    assert_eq!(d.relative_alt, 7_512_345, "keeps its offset from alt");
    assert_eq!(d.vz, -321, "cm/s, positive down");
    let ucav::MavMessage::GLOBAL_POSITION_INT(o) = global_position(0, 0, 0) else {
        unreachable!()
    };
    assert_eq!(
        (d.time_boot_ms, d.lat, d.lon, d.vx, d.vy, d.hdg),
        (o.time_boot_ms, o.lat, o.lon, o.vx, o.vy, o.hdg)
    );
}

/// Each field keeps the meaning it has on this vehicle: VFR_HUD.alt relative to home stays
/// relative, a climb field sent with the wrong sign comes back with the wrong sign, and
/// without a learned offset VFR_HUD.alt is left as sent.
#[test]
fn rewrite_keeps_each_fields_own_frame_and_sign() {
    let mut enc = Encoder::new(1, 1);
    let hud = enc.encode(&ucav::MavMessage::VFR_HUD(ucav::VFR_HUD_DATA {
        alt: 15.0,
        climb: -1.0,
        ..Default::default()
    }));
    let gpi = enc.encode(&global_position(600_000, 15_000, 100));
    let conventions = FieldConventions {
        vfr_hud_alt_offset_m: Some(-584.0),
        vfr_hud_climb_flipped: true,
        global_vz_flipped: true,
        ..FieldConventions::default()
    };
    let t = VerticalTarget {
        altitude_m: 601.5,
        climb_m_s: 2.5,
        conventions,
    };
    let out = rewrite_vertical(&FrameView::new(&hud).unwrap(), &t, None).unwrap();
    let Some(ucav::MavMessage::VFR_HUD(n)) = decode(&FrameView::new(&out).unwrap()) else {
        panic!("not decoded")
    };
    assert_eq!((n.alt, n.climb), (17.5, -2.5));
    let out = rewrite_vertical(&FrameView::new(&gpi).unwrap(), &t, None).unwrap();
    let Some(ucav::MavMessage::GLOBAL_POSITION_INT(d)) = decode(&FrameView::new(&out).unwrap())
    else {
        panic!("not decoded")
    };
    assert_eq!((d.alt, d.relative_alt, d.vz), (601_500, 16_500, 250));
    let unknown = VerticalTarget {
        conventions: FieldConventions::default(),
        ..t
    };
    let out = rewrite_vertical(&FrameView::new(&hud).unwrap(), &unknown, None).unwrap();
    let Some(ucav::MavMessage::VFR_HUD(n)) = decode(&FrameView::new(&out).unwrap()) else {
        panic!("not decoded")
    };
    assert_eq!((n.alt, n.climb), (15.0, 2.5));
}

#[test]
fn rewrite_vfr_hud_local_and_altitude() {
    let mut enc = Encoder::new(1, 1);
    let hud = ucav::MavMessage::VFR_HUD(ucav::VFR_HUD_DATA {
        airspeed: 246.0,
        groundspeed: 240.0,
        alt: 7_990.0,
        climb: -1.0,
        heading: 90,
        throttle: 55,
    });
    let local = ucav::MavMessage::LOCAL_POSITION_NED(ucav::LOCAL_POSITION_NED_DATA {
        time_boot_ms: 5,
        x: 10.0,
        y: -20.0,
        z: -90.0,
        vx: 246.0,
        vy: 1.0,
        vz: 1.0,
    });
    let alt = ucav::MavMessage::ALTITUDE(ucav::ALTITUDE_DATA {
        time_usec: 99,
        altitude_monotonic: 7_991.0,
        altitude_amsl: 7_990.0,
        altitude_local: 90.0,
        altitude_relative: 85.0,
        altitude_terrain: -1_500.0, // unknown: must stay
        bottom_clearance: 40.0,
    });
    let t = target(8_000.0, 2.5);
    for msg in [hud, local, alt] {
        let bytes = enc.encode(&msg);
        let out = rewrite_vertical(&FrameView::new(&bytes).unwrap(), &t, None).unwrap();
        let decoded = decode(&FrameView::new(&out).unwrap()).expect("valid CRC");
        match (msg, decoded) {
            (ucav::MavMessage::VFR_HUD(o), ucav::MavMessage::VFR_HUD(n)) => {
                assert_eq!((n.alt, n.climb), (8_000.0, 2.5));
                assert_eq!(
                    (n.airspeed, n.groundspeed, n.heading, n.throttle),
                    (o.airspeed, o.groundspeed, o.heading, o.throttle)
                );
            }
            (ucav::MavMessage::LOCAL_POSITION_NED(o), ucav::MavMessage::LOCAL_POSITION_NED(n)) => {
                assert_eq!((n.z, n.vz), (-100.0, -2.5));
                assert_eq!((n.x, n.y, n.vx, n.vy), (o.x, o.y, o.vx, o.vy));
            }
            (ucav::MavMessage::ALTITUDE(o), ucav::MavMessage::ALTITUDE(n)) => {
                assert_eq!(n.altitude_amsl, 8_000.0);
                assert_eq!(n.altitude_monotonic, 8_001.0);
                assert_eq!(n.altitude_local, 100.0);
                assert_eq!(n.altitude_relative, 95.0);
                assert_eq!(n.altitude_terrain, o.altitude_terrain);
                assert_eq!(n.bottom_clearance, 50.0);
                assert_eq!(n.time_usec, o.time_usec);
            }
            other => panic!("message changed kind: {other:?}"),
        }
    }
}

#[test]
fn rewrite_keeps_v1_and_truncation_and_resigns() {
    let mut enc = Encoder::new(1, 1);
    // v1 keeps its full length.
    let v1 = enc.encode_v1(&global_position(1_000, 0, 0)).unwrap();
    let out = rewrite_vertical(&FrameView::new(&v1).unwrap(), &target(10.0, 0.0), None).unwrap();
    let view = FrameView::new(&out).unwrap();
    assert_eq!((view.version(), view.payload_len()), (Version::V1, 28));
    assert_eq!(check_crc(&view), CrcCheck::Valid);

    // v2: trailing zeros after the rewrite are cut; here vz becomes 0 and hdg is 0.
    let msg = ucav::MavMessage::GLOBAL_POSITION_INT(ucav::GLOBAL_POSITION_INT_DATA {
        alt: 5,
        vz: 7,
        ..Default::default()
    });
    let v2 = enc.encode(&msg);
    assert_eq!(
        FrameView::new(&v2).unwrap().payload_len(),
        25,
        "vz's high byte is zero"
    );
    let out = rewrite_vertical(&FrameView::new(&v2).unwrap(), &target(1.0, 0.0), None).unwrap();
    let view = FrameView::new(&out).unwrap();
    assert_eq!(
        view.payload_len(),
        18,
        "relative_alt = 995 = 0x03E3 at offset 16 is the last non-zero field"
    );
    let Some(ucav::MavMessage::GLOBAL_POSITION_INT(d)) = decode(&view) else {
        panic!()
    };
    assert_eq!((d.alt, d.relative_alt, d.vz), (1_000, 995, 0));

    // Signed in, re-signed out with the gateway's signer; without a signer, unsigned out.
    let mut vehicle = Signer::new(key(), 1);
    let signed = enc.encode_signed(&global_position(1, 2, 3), &mut vehicle, T0);
    let signed_view = FrameView::new(&signed).unwrap();
    let mut gateway = Signer::new(key(), 7);
    let out = rewrite_vertical(&signed_view, &target(2.0, 1.0), Some((&mut gateway, T0)));
    let out = out.unwrap();
    let mut verifier = SigningVerifier::new(key());
    let view = FrameView::new(&out).unwrap();
    assert_eq!(verifier.verify(&view, T0), Ok(()));
    assert_eq!(view.signature().unwrap()[0], 7);
    let stripped = rewrite_vertical(&signed_view, &target(2.0, 1.0), None).unwrap();
    let view = FrameView::new(&stripped).unwrap();
    assert!(!view.is_signed());
    assert_eq!(check_crc(&view), CrcCheck::Valid);
}

#[test]
fn rewrite_refuses_other_messages_bad_crc_and_nan() {
    let mut enc = Encoder::new(1, 1);
    let hb = enc.encode(&heartbeat());
    assert!(rewrite_vertical(&FrameView::new(&hb).unwrap(), &target(1.0, 1.0), None).is_none());
    let mut gpi = enc.encode(&global_position(1, 2, 3));
    let view = FrameView::new(&gpi).unwrap();
    assert!(rewrite_vertical(&view, &target(f64::NAN, 1.0), None).is_none());
    let last = gpi.len() - 1;
    gpi[last] ^= 0xFF;
    assert!(rewrite_vertical(&FrameView::new(&gpi).unwrap(), &target(1.0, 1.0), None).is_none());
}

/// A finite but absurd prediction (what a ground station commanding 1e30 m/s² makes of it)
/// saturates every field instead of overflowing (a proptest of the formation found this).
#[test]
fn rewrite_saturates_absurd_altitudes_and_climbs() {
    let mut enc = Encoder::new(1, 1);
    for (h, v) in [(1e30, -1e30), (-1e30, 1e30), (f64::MAX, f64::MIN)] {
        let gpi = enc.encode(&global_position(i32::MIN, i32::MAX, 3));
        let out = rewrite_vertical(&FrameView::new(&gpi).unwrap(), &target(h, v), None).unwrap();
        let Some(ucav::MavMessage::GLOBAL_POSITION_INT(d)) = decode(&FrameView::new(&out).unwrap())
        else {
            panic!("not decoded")
        };
        // vz points down: a climb of −1e30 m/s is the largest vz.
        let (alt, vz) = if h > 0.0 {
            (i32::MAX, i16::MAX)
        } else {
            (i32::MIN, i16::MIN)
        };
        assert_eq!((d.alt, d.vz), (alt, vz));
    }
}

/// Valid frames of several kinds for the property tests.
fn sample_frames() -> Vec<Vec<u8>> {
    let mut enc = Encoder::new(1, 1);
    let mut signer = Signer::new(key(), 0);
    vec![
        enc.encode(&heartbeat()),
        enc.encode_v1(&heartbeat()).unwrap(),
        enc.encode(&global_position(8_000_000, 100, -3)),
        enc.encode_v1(&global_position(8_000_000, 100, -3)).unwrap(),
        enc.encode_signed(&global_position(1, 2, 3), &mut signer, T0),
        enc.encode(&ucav::MavMessage::UCAV_STATE(ucav::UCAV_STATE_DATA {
            altitude_m: 8_000.0,
            ..Default::default()
        })),
    ]
}

/// Garbage made mostly of start bytes and plausible lengths, the worst case for resync.
fn garbage() -> impl Strategy<Value = Vec<u8>> {
    prop::collection::vec(
        prop_oneof![
            Just(STX_V1),
            Just(STX_V2),
            Just(0u8),
            Just(9u8),
            any::<u8>()
        ],
        0..120,
    )
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn split_never_panics_and_covers_the_input(data in prop::collection::vec(any::<u8>(), 0..700)) {
        let mut covered = 0;
        for chunk in split(&data) {
            let bytes = match chunk {
                Chunk::Frame(f) => { let _ = check_crc(&f); let _ = decode(&f); f.bytes() }
                Chunk::Garbage(g) | Chunk::Truncated(g) => g,
            };
            prop_assert!(!bytes.is_empty());
            prop_assert_eq!(&data[covered..covered + bytes.len()], bytes);
            covered += bytes.len();
        }
        prop_assert_eq!(covered, data.len());
    }

    #[test]
    fn every_valid_frame_in_garbage_is_found_byte_exact(
        pieces in prop::collection::vec((garbage(), 0usize..6), 1..6),
        tail in garbage(),
    ) {
        let samples = sample_frames();
        let mut data = Vec::new();
        let mut expected = Vec::new();
        for (noise, which) in &pieces {
            data.extend_from_slice(noise);
            expected.push((data.len(), samples[*which].clone()));
            data.extend_from_slice(&samples[*which]);
        }
        data.extend_from_slice(&tail);
        let mut found = Vec::new();
        let mut at = 0;
        for chunk in split(&data) {
            let len = match chunk {
                Chunk::Frame(f) => {
                    if check_crc(&f) == CrcCheck::Valid {
                        found.push((at, f.bytes().to_vec()));
                    }
                    f.bytes().len()
                }
                Chunk::Garbage(g) | Chunk::Truncated(g) => g.len(),
            };
            at += len;
        }
        // The one excuse MAVLink framing allows: noise that happens to form a CRC-valid frame
        // (about one start byte in 2^16) overlapping the real one, starting before it.
        for e in &expected {
            let excused = found.iter().any(|(at, f)| *at < e.0 && at + f.len() > e.0);
            prop_assert!(found.contains(e) || excused, "frame at {} not found in {:02x?}", e.0, data);
        }
    }

    #[test]
    fn rewrite_then_decode_gives_the_new_values(
        alt_mm in -500_000i32..20_000_000, rel_off in -100_000i32..100_000,
        vz in any::<i16>(), h in -400.0f64..19_000.0, climb in -300.0f64..300.0,
    ) {
        let mut enc = Encoder::new(3, 4);
        let frame = enc.encode(&global_position(alt_mm, alt_mm.saturating_sub(rel_off), vz));
        let out = rewrite_vertical(&FrameView::new(&frame).unwrap(), &target(h, climb), None).unwrap();
        let Some(ucav::MavMessage::GLOBAL_POSITION_INT(d)) = decode(&FrameView::new(&out).unwrap()) else {
            panic!("rewritten frame does not decode")
        };
        prop_assert_eq!(d.alt as i64, (h * 1000.0).round() as i64);
        prop_assert_eq!(d.alt as i64 - d.relative_alt as i64, rel_off as i64);
        prop_assert_eq!(d.vz, (-climb * 100.0).round() as i16);
        prop_assert_eq!((d.lat, d.lon, d.hdg), (473_977_420, 85_455_940, 27_000));
    }
}

#[test]
fn ucav_ids_are_free_in_ardupilotmega() {
    // A ground station on ardupilotmega (MAVProxy, QGC) must not decode our ids as its own.
    for id in [
        ucav::UCAV_STATE_DATA::ID,
        ucav::UCAV_PREDICTION_DATA::ID,
        ucav::UCAV_LINK_STATUS_DATA::ID,
        ucav::UCAV_ACCEL_COMMAND_DATA::ID,
    ] {
        assert!((43000..43004).contains(&id), "{id}");
        assert!(
            mavlink::dialects::ardupilotmega::MavMessage::default_message_from_id(id).is_none(),
            "{id} is taken in ardupilotmega"
        );
    }
}

#[test]
fn shared_ids_have_the_same_crc_extra_in_both_dialects() {
    use mavlink::dialects::ardupilotmega::MavMessage as Apm;
    let mut shared = 0;
    for id in 0..=u16::MAX as u32 {
        if ucav::MavMessage::default_message_from_id(id).is_some()
            && Apm::default_message_from_id(id).is_some()
        {
            shared += 1;
            assert_eq!(
                ucav::MavMessage::extra_crc(id),
                Apm::extra_crc(id),
                "message {id}: the vendored common.xml and ardupilotmega disagree"
            );
        }
    }
    assert!(shared > 200, "{shared} shared ids");
}
