//! pymavlink ground stations against the real gateway over 127.0.0.1 (ephemeral ports): the
//! compensation figure of issue 3, two ground stations at once, and MAVLink 2 signing.

mod interop_support;

use std::time::Duration;

use interop_support::{Gateway, num, python_or_skip, run_against_gateway, run_script};

/// The pymavlink pilot flies the built-in UCAV-A for 20 s over the paper link (hold delay up to
/// 0.6 s) twice at once: once through a compensating gateway, once through `--compensate off`.
/// The altitude and climb shown in GLOBAL_POSITION_INT must be ≥ 30× and ≥ 6× closer to the truth with
/// compensation; the vehicle must answer the first HEARTBEAT within 2 s and fly the commands.
#[test]
fn pymavlink_pilot_sees_compensated_altitude_thirty_and_climb_six_times_closer() {
    let Some(python) = python_or_skip("pymavlink_pilot_sees_compensated_altitude_and_climb") else {
        return;
    };
    let common = [
        "--vehicle",
        "sim:ucav-a",
        "--link",
        "paper",
        "--pilot",
        "none",
        "--gcs",
        "udpin:127.0.0.1:0",
        "--duration",
        "60",
    ];
    let mut on = Gateway::start("pilot-on", &[&common[..], &["--compensate", "on"]].concat());
    let mut off = Gateway::start(
        "pilot-off",
        &[&common[..], &["--compensate", "off"]].concat(),
    );
    let (url_on, url_off) = (
        format!("udpout:{}", on.gcs_addr(0)),
        format!("udpout:{}", off.gcs_addr(0)),
    );
    let fly = |url: String| {
        let python = python.clone();
        std::thread::spawn(move || {
            run_script(
                &python,
                "pymavlink_pilot.py",
                &["--url", &url, "--duration", "20"],
                Duration::from_secs(60),
            )
        })
    };
    let (run_on, run_off) = (fly(url_on), fly(url_off));
    let with = run_on.join().expect("compensated run");
    let without = run_off.join().expect("uncompensated run");
    let (stats_on, stats_off) = (on.stop(), off.stop());

    let alt_on = num(&with, &["global_position_int", "altitude_rms_m"]);
    let alt_off = num(&without, &["global_position_int", "altitude_rms_m"]);
    let climb_on = num(&with, &["global_position_int", "climb_rms_m_s"]);
    let climb_off = num(&without, &["global_position_int", "climb_rms_m_s"]);
    println!("GLOBAL_POSITION_INT against UCAV_STATE truth, paper link, 20 s, RMS after 3 s:");
    println!("                 compensated   --compensate off   ratio");
    println!(
        "  altitude m     {alt_on:11.4}   {alt_off:16.4}   {:5.1}x",
        alt_off / alt_on
    );
    println!(
        "  climb m/s      {climb_on:11.4}   {climb_off:16.4}   {:5.1}x",
        climb_off / climb_on
    );
    println!(
        "  VFR_HUD alt/climb RMS compensated {:.4} / {:.4}, off {:.4} / {:.4}",
        num(&with, &["vfr_hud", "altitude_rms_m"]),
        num(&with, &["vfr_hud", "climb_rms_m_s"]),
        num(&without, &["vfr_hud", "altitude_rms_m"]),
        num(&without, &["vfr_hud", "climb_rms_m_s"]),
    );
    println!(
        "  gateway's own shown-error figures: on {}, off {}",
        stats_on["shown_error"], stats_off["shown_error"]
    );

    for (name, run) in [("compensated", &with), ("uncompensated", &without)] {
        let heartbeat_s = num(run, &["heartbeat_s"]);
        assert!(
            heartbeat_s < 2.0,
            "{name}: first vehicle HEARTBEAT after {heartbeat_s:.2} s"
        );
        assert!(
            num(run, &["global_position_int", "samples"]) >= 500.0,
            "{name}: {run}"
        );
        // The vehicle flies what we send: the applied command is the one we sent (zero-delay
        // uplink on the paper link), and the true a_y tracks it (0.9 s rise time: lag).
        let corr = num(run, &["response", "corr_applied_vs_sent"]);
        let follow = num(run, &["response", "corr_ay_vs_applied"]);
        let peak = num(run, &["response", "max_abs_applied_m_s2"]);
        assert!(corr > 0.95, "{name}: applied vs sent correlation {corr}");
        assert!(follow > 0.8, "{name}: a_y vs applied correlation {follow}");
        assert!(peak > 2.0, "{name}: largest applied command {peak} m/s²");
    }
    // Measured with realistic sensors over runs on a loaded machine: altitude 57-100x, climb
    // 8-13x (the climb's noise is what is left).
    assert!(
        alt_off >= 30.0 * alt_on,
        "altitude: compensated RMS {alt_on} m is not 30x below uncompensated {alt_off} m"
    );
    assert!(
        climb_off >= 6.0 * climb_on,
        "climb: compensated RMS {climb_on} m/s is not 6x below uncompensated {climb_off} m/s"
    );
}

/// Two pymavlink ground stations on one udpin endpoint both receive the vehicle's telemetry;
/// after one closes its socket, the other goes on at the full rate with no gap.
#[test]
fn two_ground_stations_are_served_and_one_leaving_does_not_disturb_the_other() {
    let Some(python) = python_or_skip("two_ground_stations_are_served") else {
        return;
    };
    let (r, stats) = run_against_gateway(
        &python,
        "two-gcs",
        &[
            "--link",
            "zero",
            "--gcs",
            "udpin:127.0.0.1:0",
            "--duration",
            "40",
        ],
        "two_gcs.py",
        &["--url", "udpout:{gcs}", "--phase", "3"],
    );
    println!("two ground stations, GLOBAL_POSITION_INT (nominal 50 Hz): {r}");
    println!("gateway send failures: {}", stats["send_failures"]);
    for key in ["both_a_hz", "both_b_hz", "alone_a_hz"] {
        let hz = num(&r, &[key]);
        assert!(hz >= 40.0, "{key} = {hz} Hz");
    }
    let gap = num(&r, &["alone_a_max_gap_s"]);
    assert!(
        gap < 0.5,
        "the remaining ground station went {gap} s without telemetry"
    );
}

/// With `--signing-passphrase`, unsigned, wrong-key and replayed SET_POSITION_TARGET_LOCAL_NED
/// commands never become UCAV_STATE's applied command; correctly signed ones do.
#[test]
fn signing_gateway_applies_only_correctly_signed_fresh_commands() {
    let Some(python) = python_or_skip("signing_gateway_applies_only_correctly_signed") else {
        return;
    };
    let passphrase = "interop-sesame";
    let (r, stats) = run_against_gateway(
        &python,
        "signing",
        &[
            "--link",
            "zero",
            "--signing-passphrase",
            passphrase,
            "--gcs",
            "udpin:127.0.0.1:0",
            "--duration",
            "40",
        ],
        "signing_check.py",
        &["--url", "udpout:{gcs}", "--passphrase", passphrase],
    );
    let phases = &r["phases"];
    println!("applied a_yc per phase: {phases}");
    println!(
        "gateway uplink signing rejections: {}",
        stats["uplink"]["signing_rejections"]
    );
    for (phase, refused) in [("unsigned", 5.0), ("wrong_key", 4.0), ("replayed", 2.0)] {
        let (lo, hi) = (num(phases, &[phase, "min"]), num(phases, &[phase, "max"]));
        assert!(
            (hi - refused).abs() > 0.5 && (lo - refused).abs() > 0.5,
            "{phase}: the refused command {refused} was applied (applied in [{lo}, {hi}])"
        );
    }
    assert_eq!(num(phases, &["unsigned", "max"]), 0.0, "{phases}");
    assert_eq!(num(phases, &["wrong_key", "max"]), 0.0, "{phases}");
    for phase in ["signed", "signed_second"] {
        let near = num(phases, &[phase, "near_sent_fraction"]);
        assert!(near > 0.9, "{phase}: applied only {near} of the time");
    }
    // The replayed +2 frame is refused: the last good command (-1.5) stays in force.
    assert!(num(phases, &["replayed", "near_sent_fraction"]) == 0.0);
    assert!(
        (num(phases, &["replayed", "last"]) + 1.5).abs() < 0.25,
        "{phases}"
    );
    assert!(num(&stats, &["uplink", "signing_rejections"]) > 0.0);
}
