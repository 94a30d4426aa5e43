//! The ucav dialect agrees with pymavlink: mavgen accepts `dialects/message_definitions/ucav.xml`,
//! frames encoded here decode in pymavlink with the same field values, frames pymavlink encodes
//! decode here, and MAVLink 2 signatures (key = SHA-256 of a passphrase, as MAVProxy derives
//! it) verify both ways. Needs `UCAVLINK_PYTHON` (a python with pymavlink); without it the test
//! reports `UCAVLINK-SKIP:` and passes.
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

mod interop_support;

use interop_support::python_or_skip;
use ucavlink::proto::signing::{Signer, SigningKey, SigningVerifier};
use ucavlink::proto::{CrcCheck, Encoder, FrameView, check_crc, decode, split, ucav};

const PASSPHRASE: &str = "ucavlink interop";
/// Sender's clock for signing timestamps (2026-01-01, Unix s).
const T0: f64 = 1_767_225_600.0;

type Fields = BTreeMap<String, f64>;

/// Messages with values exactly representable in their wire types.
fn messages() -> Vec<ucav::MavMessage> {
    vec![
        ucav::MavMessage::UCAV_STATE(ucav::UCAV_STATE_DATA {
            time_usec: 123_456_789_012,
            altitude_m: 8000.5,
            climb_m_s: -3.25,
            accel_m_s2: 1.5,
            alpha_rad: 0.0625,
            pitch_rate_rad_s: -0.125,
            pitch_rad: 0.03125,
            elevator_rad: -0.015625,
            applied_accel_cmd_m_s2: 2.75,
        }),
        ucav::MavMessage::UCAV_PREDICTION(ucav::UCAV_PREDICTION_DATA {
            time_usec: 42,
            delayed_altitude_m: 7990.25,
            delayed_climb_m_s: 1.5,
            delayed_accel_m_s2: -0.5,
            predicted_altitude_m: 8001.75,
            predicted_climb_m_s: 2.5,
            predicted_accel_m_s2: 0.25,
            sample_age_s: 0.3125,
            target_system: 1,
            predictor: ucav::UcavPredictor::UCAV_PREDICTOR_RBF,
            flags: ucav::UcavPredictionFlags::UCAV_PREDICTION_FLAGS_FALLBACK,
        }),
        ucav::MavMessage::UCAV_LINK_STATUS(ucav::UCAV_LINK_STATUS_DATA {
            time_usec: 7,
            uplink_delay_s: 0.25,
            downlink_delay_s: 0.375,
            uplink_loss: 1.5,
            downlink_loss: 2.5,
            uplink_frames: 1000,
            downlink_frames: 50_000,
            dropped_frames: 12,
            crc_errors: 3,
            signing_rejections: 4,
            uplink_queue: 5,
            downlink_queue: 600,
            stale: 1,
            delay_source: ucav::UcavDelaySource::UCAV_DELAY_SOURCE_TIMESYNC,
            est_downlink_delay_s: 0.3125,
            est_uplink_delay_s: 0.0625,
            delay_error_s: 0.015625,
        }),
        ucav::MavMessage::UCAV_ACCEL_COMMAND(ucav::UCAV_ACCEL_COMMAND_DATA {
            time_usec: 99,
            accel_cmd_m_s2: -4.5,
            target_system: 1,
            target_component: 1,
        }),
        ucav::MavMessage::GLOBAL_POSITION_INT(ucav::GLOBAL_POSITION_INT_DATA {
            time_boot_ms: 1000,
            lat: 473_977_420,
            lon: 85_455_940,
            alt: 8_000_500,
            relative_alt: 500,
            vx: 24_600,
            vy: -3,
            vz: 325,
            hdg: 9000,
        }),
    ]
}

/// (message name, field values) of the messages above, as pymavlink's `to_dict` names them.
fn fields(msg: &ucav::MavMessage) -> (&'static str, Fields) {
    use ucav::MavMessage as M;
    let f = |pairs: &[(&str, f64)]| pairs.iter().map(|(k, v)| (k.to_string(), *v)).collect();
    match msg {
        M::UCAV_STATE(d) => (
            "UCAV_STATE",
            f(&[
                ("time_usec", d.time_usec as f64),
                ("altitude_m", d.altitude_m as f64),
                ("climb_m_s", d.climb_m_s as f64),
                ("accel_m_s2", d.accel_m_s2 as f64),
                ("alpha_rad", d.alpha_rad as f64),
                ("pitch_rate_rad_s", d.pitch_rate_rad_s as f64),
                ("pitch_rad", d.pitch_rad as f64),
                ("elevator_rad", d.elevator_rad as f64),
                ("applied_accel_cmd_m_s2", d.applied_accel_cmd_m_s2 as f64),
            ]),
        ),
        M::UCAV_PREDICTION(d) => (
            "UCAV_PREDICTION",
            f(&[
                ("time_usec", d.time_usec as f64),
                ("delayed_altitude_m", d.delayed_altitude_m as f64),
                ("delayed_climb_m_s", d.delayed_climb_m_s as f64),
                ("delayed_accel_m_s2", d.delayed_accel_m_s2 as f64),
                ("predicted_altitude_m", d.predicted_altitude_m as f64),
                ("predicted_climb_m_s", d.predicted_climb_m_s as f64),
                ("predicted_accel_m_s2", d.predicted_accel_m_s2 as f64),
                ("sample_age_s", d.sample_age_s as f64),
                ("target_system", d.target_system as f64),
                ("predictor", d.predictor as u32 as f64),
                ("flags", d.flags.bits() as f64),
            ]),
        ),
        M::UCAV_LINK_STATUS(d) => (
            "UCAV_LINK_STATUS",
            f(&[
                ("time_usec", d.time_usec as f64),
                ("uplink_delay_s", d.uplink_delay_s as f64),
                ("downlink_delay_s", d.downlink_delay_s as f64),
                ("uplink_loss", d.uplink_loss as f64),
                ("downlink_loss", d.downlink_loss as f64),
                ("uplink_frames", d.uplink_frames as f64),
                ("downlink_frames", d.downlink_frames as f64),
                ("dropped_frames", d.dropped_frames as f64),
                ("crc_errors", d.crc_errors as f64),
                ("signing_rejections", d.signing_rejections as f64),
                ("uplink_queue", d.uplink_queue as f64),
                ("downlink_queue", d.downlink_queue as f64),
                ("stale", d.stale as f64),
                ("delay_source", d.delay_source as u8 as f64),
                ("est_downlink_delay_s", d.est_downlink_delay_s as f64),
                ("est_uplink_delay_s", d.est_uplink_delay_s as f64),
                ("delay_error_s", d.delay_error_s as f64),
            ]),
        ),
        M::UCAV_ACCEL_COMMAND(d) => (
            "UCAV_ACCEL_COMMAND",
            f(&[
                ("time_usec", d.time_usec as f64),
                ("accel_cmd_m_s2", d.accel_cmd_m_s2 as f64),
                ("target_system", d.target_system as f64),
                ("target_component", d.target_component as f64),
            ]),
        ),
        M::GLOBAL_POSITION_INT(d) => (
            "GLOBAL_POSITION_INT",
            f(&[
                ("time_boot_ms", d.time_boot_ms as f64),
                ("lat", d.lat as f64),
                ("lon", d.lon as f64),
                ("alt", d.alt as f64),
                ("relative_alt", d.relative_alt as f64),
                ("vx", d.vx as f64),
                ("vy", d.vy as f64),
                ("vz", d.vz as f64),
                ("hdg", d.hdg as f64),
            ]),
        ),
        other => panic!("no field list for {other:?}"),
    }
}

/// Decodes hex frames (`s HEX` = signed: verified with the key) or encodes messages given as
/// JSON, with the dialect module mavgen generated.
const PY_HELPER: &str = r#"
import hashlib, importlib.util, json, sys
spec = importlib.util.spec_from_file_location("ucav", sys.argv[1])
m = importlib.util.module_from_spec(spec)
spec.loader.exec_module(m)
key = hashlib.sha256(sys.argv[3].encode()).digest()
plain = m.MAVLink(None, srcSystem=7, srcComponent=9)
signing = m.MAVLink(None, srcSystem=7, srcComponent=9)
signing.signing.secret_key = key
signing.signing.link_id = 5
if sys.argv[2] == "decode":
    out = []
    for line in sys.stdin:
        kind, hexframe = line.split()
        parser = signing if kind == "s" else plain
        for msg in parser.parse_buffer(bytes.fromhex(hexframe)) or []:
            d = msg.to_dict()
            out.append({"name": d.pop("mavpackettype"), "fields": d, "seq": msg.get_seq(),
                        "sysid": msg.get_srcSystem(), "compid": msg.get_srcComponent(),
                        "signed": bool(msg.get_signed())})
    print(json.dumps(out))
else:
    signing.signing.sign_outgoing = True
    signing.signing.timestamp = int((float(sys.argv[4]) - 1420070400) * 1e5)
    out = []
    for item in json.load(sys.stdin):
        cls = getattr(m, "MAVLink_%s_message" % item["name"].lower())
        fields = {k: int(v) if k in item["ints"] else float(v) for k, v in item["fields"].items()}
        out.append(["u", cls(**fields).pack(plain).hex()])
        out.append(["s", cls(**fields).pack(signing).hex()])
    print(json.dumps(out))
"#;

fn mavgen(py: &Path, dir: &Path) -> PathBuf {
    let xml = Path::new(env!("CARGO_MANIFEST_DIR")).join("dialects/message_definitions/ucav.xml");
    let out = dir.join("ucav.py");
    let status = Command::new(py)
        .args([
            "-m",
            "pymavlink.tools.mavgen",
            "--lang=Python",
            "--wire-protocol=2.0",
        ])
        .arg(format!("--output={}", out.display()))
        .arg(&xml)
        .status()
        .expect("python runs");
    assert!(
        status.success(),
        "pymavlink's mavgen rejected {}",
        xml.display()
    );
    out
}

fn run_helper(py: &Path, module: &Path, mode: &str, input: &str) -> serde_json::Value {
    let mut child = Command::new(py)
        .args(["-c", PY_HELPER])
        .arg(module)
        .arg(mode)
        .arg(PASSPHRASE)
        .arg(T0.to_string())
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python runs");
    child
        .stdin
        .take()
        .expect("stdin")
        .write_all(input.as_bytes())
        .expect("write to python");
    let out = child.wait_with_output().expect("python finishes");
    assert!(
        out.status.success(),
        "helper failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON from helper")
}

fn json_fields(v: &serde_json::Value) -> Fields {
    v.as_object()
        .expect("fields object")
        .iter()
        .map(|(k, x)| (k.clone(), x.as_f64().expect("numeric field")))
        .collect()
}

#[test]
fn rust_and_pymavlink_agree_on_the_ucav_dialect() {
    let Some(py) = python_or_skip("dialect_pymavlink") else {
        return;
    };
    let dir = std::env::temp_dir().join(format!("ucavlink-dialect-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let module = mavgen(&py, &dir);
    let key = SigningKey::from_passphrase(PASSPHRASE);

    // Rust -> pymavlink, unsigned and signed.
    let mut enc = Encoder::new(1, 1);
    let mut signer = Signer::new(key.clone(), 3);
    let mut lines = String::new();
    for msg in messages() {
        lines += &format!("u {}\n", hex(&enc.encode(&msg)));
        lines += &format!("s {}\n", hex(&enc.encode_signed(&msg, &mut signer, T0)));
    }
    let decoded = run_helper(&py, &module, "decode", &lines);
    let decoded = decoded.as_array().expect("list");
    assert_eq!(
        decoded.len(),
        2 * messages().len(),
        "pymavlink decoded every frame"
    );
    for (i, (d, msg)) in decoded
        .iter()
        .zip(messages().iter().flat_map(|m| [m, m]))
        .enumerate()
    {
        let (name, expected) = fields(msg);
        assert_eq!(d["name"], name);
        assert_eq!(json_fields(&d["fields"]), expected, "{name}");
        assert_eq!(d["seq"], i as u64);
        assert_eq!(
            (d["sysid"].as_u64(), d["compid"].as_u64()),
            (Some(1), Some(1))
        );
        assert_eq!(d["signed"], i % 2 == 1, "{name} #{i}");
    }

    // pymavlink -> Rust.
    let request: Vec<serde_json::Value> = messages()
        .iter()
        .map(|msg| {
            let (name, values) = fields(msg);
            let ints: Vec<&String> = values
                .keys()
                .filter(|k| is_integer_field(name, k))
                .collect();
            serde_json::json!({"name": name, "fields": values, "ints": ints})
        })
        .collect();
    let frames = run_helper(
        &py,
        &module,
        "encode",
        &serde_json::to_string(&request).unwrap(),
    );
    let frames = frames.as_array().expect("list");
    assert_eq!(frames.len(), 2 * messages().len());
    let mut verifier = SigningVerifier::new(key);
    for (pair, msg) in frames.iter().zip(messages().iter().flat_map(|m| [m, m])) {
        let bytes = unhex(pair[1].as_str().expect("hex"));
        let chunks: Vec<_> = split(&bytes).collect();
        assert_eq!(chunks.len(), 1, "one frame from pymavlink");
        let view = FrameView::new(&bytes).expect("whole frame");
        assert_eq!(check_crc(&view), CrcCheck::Valid);
        assert_eq!((view.sysid(), view.compid()), (7, 9));
        let ours = decode(&view).expect("decodes");
        assert_eq!(fields(&ours), fields(msg));
        if pair[0] == "s" {
            assert_eq!(verifier.verify(&view, T0), Ok(()), "pymavlink's signature");
            assert_eq!(view.signature().unwrap()[0], 5);
        } else {
            assert!(!view.is_signed());
        }
    }
    println!(
        "ucav dialect: {} messages round-tripped both ways with pymavlink, signed and unsigned",
        messages().len()
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// Fields pymavlink must get as Python ints (it packs them with struct's integer codes).
fn is_integer_field(name: &str, field: &str) -> bool {
    match name {
        "UCAV_STATE" => field == "time_usec",
        "UCAV_PREDICTION" => {
            matches!(field, "time_usec" | "target_system" | "predictor" | "flags")
        }
        "UCAV_LINK_STATUS" => !field.ends_with("_s") && !field.ends_with("_loss"),
        "UCAV_ACCEL_COMMAND" => field != "accel_cmd_m_s2",
        _ => true,
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn unhex(text: &str) -> Vec<u8> {
    (0..text.len() / 2)
        .map(|i| u8::from_str_radix(&text[2 * i..2 * i + 2], 16).expect("hex digit"))
        .collect()
}
