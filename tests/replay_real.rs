//! Offline replay of the real ArduCopter log (MAVLink v1, 23 min, radio noise) through the
//! paper link with every predictor: it reads what pymavlink reads, chooses and cross-checks its
//! sources, the default predictor improves every state on the raw delayed stream and stays
//! within a few per cent of (or beats) the best causal baseline on each, and
//! pymavlink reads the compensated log whole, its relative_alt closer to the truth.
use std::path::PathBuf;
use std::process::Command;

mod interop_support;
use interop_support::python_or_skip;

use serde_json::Value;
use ucavlink::estimate::PredictorKind;
use ucavlink::replay::tlog::{TlogReader, summarize};
use ucavlink_dialect::MessageData;
use ucavlink_dialect::ucav::{GLOBAL_POSITION_INT_DATA, VFR_HUD_DATA};

fn real_log() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/arducopter-flight-v1.tlog")
}

/// pymavlink's reading of the log, as recorded in tests/tlog_real.rs: the records it parsed
/// (the sum of its per-type counts) and its BAD_DATA for invalid CRCs (messages, bytes).
const PYMAVLINK_RECORDS: u64 = 75477;
const PYMAVLINK_BAD_CRC: (u64, u64) = (1314, 17082);

#[test]
fn real_log_replays_through_the_engine_and_pymavlink_reads_the_compensated_log() {
    let out = std::env::temp_dir().join(format!("ucavlink-replay-real-{}", std::process::id()));
    let run = Command::new(env!("CARGO_BIN_EXE_ucavlink"))
        .args(["replay", real_log().to_str().unwrap()])
        .args(["--link", "paper", "--predictor", "all", "--no-plots"])
        .args(["--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();

    // Read the same as pymavlink.
    let replay = &summary["replay"];
    assert_eq!(replay["records"].as_u64(), Some(PYMAVLINK_RECORDS));
    assert_eq!(
        (
            replay["tlog"]["bad_crc_frames"].as_u64().unwrap(),
            replay["tlog"]["bad_crc_bytes"].as_u64().unwrap()
        ),
        PYMAVLINK_BAD_CRC
    );

    // The sim schema: airframe, scenario, errors.<predictor>.{H,Vy,ay}.{rms,max}, none present.
    assert!(summary["airframe"].as_str().unwrap().contains("sysid 1"));
    assert_eq!(summary["scenario"], "arducopter-flight-v1.tlog");
    let errors = &summary["errors"];
    // Every causal predictor (the engine runs no other).
    for kind in PredictorKind::ALL.into_iter().filter(|k| k.is_causal()) {
        for state in ["H", "Vy", "ay"] {
            for stat in ["rms", "max"] {
                let v = errors[kind.name()][state][stat].as_f64();
                assert!(
                    v.is_some_and(f64::is_finite),
                    "{kind} {state} {stat}: {v:?}"
                );
            }
        }
    }

    // Sources: the log's GLOBAL_POSITION_INT.vz runs against every altitude's derivative; it is
    // reported and not used.
    let sources = &replay["sources"];
    assert_eq!(sources["altitude"], "GLOBAL_POSITION_INT.relative_alt");
    assert_eq!(sources["climb"], "VFR_HUD.climb");
    let disagreements = sources["disagreements"].to_string();
    assert!(
        disagreements.contains("GLOBAL_POSITION_INT.vz") && disagreements.contains("OPPOSITE SIGN"),
        "{disagreements}"
    );
    assert!(stdout.contains("OPPOSITE SIGN"), "{stdout}");
    assert_eq!(
        replay["commands"],
        "none in the log: predicted from the vehicle's own motion"
    );

    // The default against the raw delayed stream, scored on the vehicle's own clock (the log's
    // radio delivered 0.3 to 0.7 s late, varying). Measured: H +42 %, V_y +1.6 %, a_y +41 %.
    let default = PredictorKind::default_causal().name();
    let rms = |k: &str, state: &str| errors[k][state]["rms"].as_f64().unwrap();
    let mut line = Vec::new();
    for (state, at_least) in [("H", 0.30), ("Vy", 0.0), ("ay", 0.30)] {
        let gain = 1.0 - rms(default, state) / rms("none", state);
        assert!(
            gain >= at_least,
            "{default} {state}: RMS {} vs none {} ({:+.1} %, wanted {:+.0} %)",
            rms(default, state),
            rms("none", state),
            100.0 * gain,
            100.0 * at_least
        );
        line.push(format!("{state} {:+.1} %", 100.0 * gain));
    }
    eprintln!(
        "default `{default}` vs none on the real log: {}",
        line.join(", ")
    );

    // The default against the best causal baseline on each state (issue 12, item 7), the
    // guard's candidates: measured 0.89 of `cv` on H, 0.99 of `none` on V_y, 1.028 of `smith`
    // on a_y. The a_y bound is the spread over link seeds: `replay --seed 0..3` gave 1.013 to
    // 1.028, and the code before the hindcast's unseeded error averages 1.000 to 1.026 (the
    // 1.000 of seed 0 was its first hindcast's weight on the average; 1.03 before `learned`
    // kept the fixed first-order model among its own candidates for climb and a_y).
    let baselines = [
        PredictorKind::None,
        PredictorKind::Cv,
        PredictorKind::Ca,
        PredictorKind::Smith,
        PredictorKind::AdaptiveSmith,
    ];
    for (state, within) in [("H", 0.95), ("Vy", 1.0), ("ay", 1.035)] {
        let (best, best_rms) = baselines
            .iter()
            .map(|k| (k.name(), rms(k.name(), state)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap();
        let ratio = rms(default, state) / best_rms;
        assert!(
            ratio <= within,
            "{default} {state}: RMS {} is {ratio:.3} of the best baseline `{best}`'s {best_rms} \
             (wanted at most {within})",
            rms(default, state)
        );
        eprintln!("{default} {state}: {ratio:.3} of `{best}`");
    }
    assert!(stdout.contains("vs none (RMS improvement)"), "{stdout}");

    // trace.csv has the sim's columns.
    let trace = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    let header = trace.lines().next().unwrap();
    assert!(header.starts_with("t,u,tau,true_H,true_Vy,true_ay,delayed_H,delayed_Vy,delayed_ay,"));
    assert!(header.contains(&format!("{default}_H")));

    // The compensated tlog: every released downlink frame, in release order, CRC-valid, the
    // altitude frames rewritten.
    let comp = out.join("compensated.tlog");
    let info = summarize(&comp).unwrap();
    // What the engine sent the ground: every released downlink frame plus its UCAV_PREDICTIONs.
    assert!(info.stats.records > replay["downlink"]["frames_out"].as_u64().unwrap());
    assert_eq!(info.stats.skipped_bytes(), 0);
    assert_eq!(info.stats.timestamps_backwards, 0);
    assert!(
        !info.sources.iter().any(|s| s.sysid == 255),
        "uplink frames are not downlink"
    );
    let count = |path: &PathBuf| {
        let mut r = TlogReader::open(path).unwrap();
        let mut gpi = std::collections::HashSet::new();
        while let Some(rec) = r.next_record().unwrap() {
            if rec.frame.msgid() == GLOBAL_POSITION_INT_DATA::ID {
                gpi.insert(rec.frame.bytes().to_vec());
            }
        }
        gpi
    };
    let (original, rewritten) = (count(&real_log()), count(&comp));
    let changed = rewritten.difference(&original).count();
    assert!(
        changed > rewritten.len() / 4,
        "{changed} of {} GLOBAL_POSITION_INT frames rewritten",
        rewritten.len()
    );

    // What a pymavlink ground station reads in it: every record parsed, no BAD_DATA, and the
    // relative_alt it displays closer to the truth than the vehicle's own delayed value
    // (measured: 0.19 vs 0.32 m as delivered, 0.26 vs 0.40 m held between deliveries).
    if let Some(python) = python_or_skip("replay_real: pymavlink reads the compensated log") {
        let module = out.join("pymavlink-ucav");
        std::fs::create_dir_all(&module).unwrap();
        let xml =
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("dialects/message_definitions/ucav.xml");
        let status = Command::new(&python)
            .args(["-m", "pymavlink.tools.mavgen", "--lang=Python"])
            .args(["--wire-protocol=2.0"])
            .arg(format!("--output={}", module.join("ucav.py").display()))
            .arg(&xml)
            .output()
            .unwrap();
        assert!(status.status.success(), "mavgen: {status:?}");
        let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tools/tlog_shown_error.py");
        let run = Command::new(&python)
            .arg(&script)
            .arg(real_log())
            .arg(&comp)
            .arg("--dialect-module")
            .arg(&module)
            .output()
            .unwrap();
        assert!(run.status.success(), "{run:?}");
        let seen: Value = serde_json::from_slice(&run.stdout).unwrap();
        let num = |k: &str| seen[k].as_f64().unwrap();
        assert_eq!(num("BAD_DATA"), 0.0, "{seen}");
        assert_eq!(num("records"), info.stats.records as f64, "{seen}");
        assert!(num("UCAV_PREDICTION") > 0.0, "{seen}");
        assert!(num("rms_on_m") <= 0.8 * num("rms_off_m"), "{seen}");
        assert!(
            num("held_rms_on_m") <= 0.8 * num("held_rms_off_m"),
            "{seen}"
        );
        eprintln!("pymavlink reads the compensated log: {seen}");
    }
    let _ = std::fs::remove_dir_all(out);
}

/// What the ground station is shown does not depend on how often the predictor is asked: the
/// real log replayed with queries every 20 ms and every 100 ms (the gateway's prediction tick)
/// gives the same rewritten altitude and climb frames, byte for byte, at the same instants
/// (the predictors learn only from answers on their own grid, docs/design.md, "Estimation").
/// Before, 2373 of its 5648 differed.
#[test]
fn the_compensated_telemetry_does_not_depend_on_when_the_predictor_is_asked() {
    let rewritten = |query_step: &str| {
        let out = std::env::temp_dir().join(format!(
            "ucavlink-replay-asked-{query_step}-{}",
            std::process::id()
        ));
        let run = Command::new(env!("CARGO_BIN_EXE_ucavlink"))
            .args(["replay", real_log().to_str().unwrap()])
            .args(["--link", "paper", "--predictor", "learned", "--no-plots"])
            .args(["--query-step", query_step])
            .args(["--out", out.to_str().unwrap()])
            .output()
            .unwrap();
        assert!(
            run.status.success(),
            "{}",
            String::from_utf8_lossy(&run.stderr)
        );
        let mut r = TlogReader::open(&out.join("compensated.tlog")).unwrap();
        let mut frames = Vec::new();
        while let Some(rec) = r.next_record().unwrap() {
            if [GLOBAL_POSITION_INT_DATA::ID, VFR_HUD_DATA::ID].contains(&rec.frame.msgid()) {
                frames.push((rec.timestamp_us, rec.frame.bytes().to_vec()));
            }
        }
        let _ = std::fs::remove_dir_all(&out);
        frames
    };
    let (often, seldom) = (rewritten("0.02"), rewritten("0.1"));
    assert!(often.len() > 5000, "{}", often.len());
    let differing = often.iter().zip(&seldom).filter(|(a, b)| a != b).count();
    assert_eq!((often.len(), differing), (seldom.len(), 0));
    // (and they are rewritten: not the log's own frames)
    let mut original = TlogReader::open(&real_log()).unwrap();
    let mut logged = std::collections::HashSet::new();
    while let Some(rec) = original.next_record().unwrap() {
        logged.insert(rec.frame.bytes().to_vec());
    }
    let changed = often.iter().filter(|(_, f)| !logged.contains(f)).count();
    assert!(changed > often.len() / 4, "{changed} of {}", often.len());
}

/// `--score-window-unix` scores only the instants between two Unix times (a live ground
/// station's window): 100 s of the log at the 20 ms query step are about 5000 instants; a
/// window that is not a span is refused with a clear error.
#[test]
fn a_given_scoring_window_is_all_that_is_scored() {
    let first_unix_s = {
        let mut r = TlogReader::open(&real_log()).unwrap();
        r.next_record().unwrap().unwrap().timestamp_us as f64 * 1e-6
    };
    let run = |window: &str| {
        let out = std::env::temp_dir().join(format!(
            "ucavlink-replay-window-{}-{}",
            window.len(),
            std::process::id()
        ));
        let run = Command::new(env!("CARGO_BIN_EXE_ucavlink"))
            .args(["replay", real_log().to_str().unwrap()])
            .args(["--predictor", "learned,ca", "--no-plots"])
            .args(["--score-window-unix", window])
            .args(["--out", out.to_str().unwrap()])
            .output()
            .unwrap();
        let summary = std::fs::read_to_string(out.join("summary.json")).ok();
        let _ = std::fs::remove_dir_all(&out);
        (run, summary)
    };
    let (from, until) = (first_unix_s + 300.0, first_unix_s + 400.0);
    let (ok, summary) = run(&format!("{from},{until}"));
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let summary: Value = serde_json::from_str(&summary.unwrap()).unwrap();
    let scored = summary["replay"]["scored_queries"].as_u64().unwrap();
    assert!((4900..=5001).contains(&scored), "{scored} instants scored");
    assert!((summary["window_start_s"].as_f64().unwrap() - 300.0).abs() < 1e-6);

    let (refused, _) = run(&format!("{until},{from}"));
    assert!(!refused.status.success());
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(
        stderr.contains("scoring window") && stderr.contains("not a span"),
        "{stderr}"
    );
}
