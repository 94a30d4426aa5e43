#!/usr/bin/env python3
"""The external-vehicle figures: E_off / E_on per aircraft × telemetry style × manoeuvre.

    campaign.py --gateway target/release/ucavlink [--aircraft c172x,737] [--style ardupilot,px4]
                [--bank 0,30] [--sensors exact,noisy] [--profile velocity] [--duration 20]
                [--compare none,cv,ca,smith,adaptive-smith,rbf]
                [--out-json docs/external-vehicles.json] [--out-csv docs/external-vehicles.csv]

Each case flies the bridge through gateways on the paper link with `--compensate on` and
`--compensate off` at the same time, and one more on `--link zero --compensate off` (E0, what
the same telemetry shows through a perfect link), each with its own bridge, same aircraft,
seed and ground-station profile; then `--link zero --compensate on`, which must not be worse
than E0 (exact and noisy sensors alike). Scores are fly.py's: RMS of the
shown altitude and climb against the bridge's truth at arrival, after 3 s; ArduPilot style:
GLOBAL_POSITION_INT, PX4 style: ALTITUDE (altitude) and LOCAL_POSITION_NED (climb).

The paper link's `on` gateway also runs every causal baseline (`--compare`): each sends its
own UCAV_PREDICTION, which fly.py scores like the shown telemetry (altitude, climb and a_y
against the truth at arrival). Per case: each predictor's RMS, and "default / best baseline"
per state, the shown (default) predictor's UCAV_PREDICTION over the best compared one's (issue
13 asks ≤ 1.05). Pacing is recorded per flight, since the compared predictors cost the `on`
gateway CPU: the bridge's largest lag behind the wall clock and its late steps, and the
gateway's release error (its `--stats`).
"""
import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
import threading
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "interop"))
import ucav_common as uc  # noqa: E402

SHOWN = {"ardupilot": ("GLOBAL_POSITION_INT", "GLOBAL_POSITION_INT"),
         "px4": ("ALTITUDE", "LOCAL_POSITION_NED")}
# The bridge outlives the ground station's flight so the truth covers every arrival.
BRIDGE_EXTRA_S = 6
# The gateway's default (shown) predictor, as UCAV_PREDICTION names it.
DEFAULT_PREDICTOR = "learned"
STATES = (("altitude", "m"), ("climb", "m_s"), ("accel", "m_s2"))


def result_of(stdout):
    for line in reversed(stdout.splitlines()):
        if line.startswith("RESULT "):
            return json.loads(line[len("RESULT "):])
    return None


def one_flight(args, case, link, compensate, compare, workdir):
    """One gateway + bridge + fly.py; returns the shown altitude RMS (m), climb RMS (m/s),
    fly.py's per-predictor scores and the flight's pacing."""
    aircraft, style, bank, sensors = case
    tag = f"{aircraft}-{style}-{bank}-{sensors}-{link}-{compensate}"
    d = os.path.join(workdir, tag)
    os.makedirs(d, exist_ok=True)
    ready = os.path.join(d, "ready.json")
    stats = os.path.join(d, "stats.json")
    gateway_s = args.duration + BRIDGE_EXTRA_S + 20
    gw = subprocess.Popen(
        [args.gateway, "gateway", "--vehicle", "udpin:127.0.0.1:0", "--gcs", "udpin:127.0.0.1:0",
         "--link", link, "--compensate", compensate, "--duration", str(gateway_s),
         "--ready-file", ready, "--stats", stats, "--seed", str(args.link_seed)]
        + (["--compare", compare] if compare else [])
        + (["--tlog", d] if args.keep else []),
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 30
        info = None
        while time.monotonic() < deadline and info is None:
            try:
                with open(ready) as f:
                    info = json.load(f)
            except (OSError, ValueError):
                time.sleep(0.05)
        if info is None:
            raise RuntimeError(f"{tag}: the gateway wrote no ready file")
        truth = os.path.join(d, "truth.csv")
        py = sys.executable
        bridge = subprocess.Popen(
            [py, os.path.join(HERE, "bridge.py"), "--connect",
             f"udpout:{info['vehicle']['local']}", "--aircraft", aircraft, "--style", style,
             "--sensors", sensors, "--seed", str(args.seed),
             "--duration", str(args.duration + BRIDGE_EXTRA_S), "--truth", truth],
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        fly = subprocess.run(
            [py, os.path.join(HERE, "fly.py"), "--connect", f"udpout:{info['gcs'][0]['local']}",
             "--truth", truth, "--profile", args.profile, "--bank", str(bank),
             "--duration", str(args.duration), "--log", os.path.join(d, "shown.csv")],
            capture_output=True, text=True, timeout=args.duration + 90)
        bridge_out, _ = bridge.communicate(timeout=60)
    finally:
        gw.terminate()
        gw.wait(timeout=30)
    r = result_of(fly.stdout)
    if not r or not r.get("ok"):
        raise RuntimeError(f"{tag}: fly.py failed: {fly.stderr[-500:]}")
    if args.keep and r.get("scored_window_unix_s"):
        with open(os.path.join(d, "window.json"), "w") as f:
            json.dump({"scored_window_unix_s": r["scored_window_unix_s"]}, f)
    alt_msg, climb_msg = SHOWN[style]
    s = r["scores"]
    return {"altitude": s[alt_msg]["altitude_rms_m"], "climb": s[climb_msg]["climb_rms_m_s"],
            "predictions": r.get("predictions", {}),
            "pacing": pacing(result_of(bridge_out) or {}, stats)}


def pacing(bridge, stats_path):
    """How well a flight kept time: the bridge's largest lag behind the wall clock and its
    late steps, the gateway's release error (actual − requested send time) p99 and max."""
    out = {"bridge_max_lag_s": bridge.get("max_lag_s"),
           "bridge_late_steps": bridge.get("late_steps")}
    try:
        with open(stats_path) as f:
            release = json.load(f).get("release_error") or {}
    except (OSError, ValueError):
        release = {}
    out["release_error_p99_s"] = release.get("p99_s")
    out["release_error_max_s"] = release.get("max_s")
    return out


def run_case(args, case, workdir):
    # E0, and compensation on a zero link, which must not harm (issue 13 asks it within 5 %
    # of off), for every sensor kind.
    runs = {"on": ("paper", "on"), "off": ("paper", "off"), "zero": ("zero", "off"),
            "zero_on": ("zero", "on")}
    out, errors = {}, []

    def go(name, link, compensate):
        # Only the paper link's compensated flight runs the baselines beside the default.
        compare = args.compare if name == "on" else None
        try:
            out[name] = one_flight(args, case, link, compensate, compare, workdir)
        except Exception as e:  # noqa: BLE001 - reported per case, the campaign goes on
            errors.append(str(e))

    # The zero link's `on` flies after the others: a fourth JSBSim at once overloads 2 cores
    # (the bridges' real-time pacing slips and every score of the case with it).
    waves = [[n for n in runs if n != "zero_on"], [n for n in runs if n == "zero_on"]]
    for wave in waves:
        threads = [threading.Thread(target=go, args=(n, *runs[n])) for n in wave]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    aircraft, style, bank, sensors = case
    row = {"aircraft": aircraft, "style": style, "bank_deg": bank, "sensors": sensors,
           "profile": args.profile, "error": "; ".join(errors) or None}
    for name in runs:
        flight = out.get(name, {})
        row[f"altitude_rms_{name}_m"] = flight.get("altitude")
        row[f"climb_rms_{name}_m_s"] = flight.get("climb")
    for q in ("altitude", "climb"):
        unit = "m" if q == "altitude" else "m_s"
        on, off = row[f"{q}_rms_on_{unit}"], row[f"{q}_rms_off_{unit}"]
        row[f"{q}_ratio_off_on"] = off / on if on and off else None
        zero = row.get(f"{q}_rms_zero_{unit}")
        # Share of what the delay adds that compensation removes: (E_off − E_on) / (E_off − E0).
        row[f"{q}_delay_error_removed"] = (off - on) / (off - zero) \
            if zero is not None and on is not None and off is not None and off > zero else None
        zero_on = row.get(f"{q}_rms_zero_on_{unit}")
        row[f"{q}_zero_link_on_over_off"] = zero_on / zero if zero and zero_on else None
    row.update(against_baselines(out.get("on", {}).get("predictions", {})))
    for name in runs:
        for key, value in out.get(name, {}).get("pacing", {}).items():
            row[f"pacing_{name}_{key}"] = value
    return row


def against_baselines(predictions):
    """Each predictor's UCAV_PREDICTION RMS per state, and per state the default's over the
    best compared baseline's, with the baseline's name."""
    row = {}
    for name, p in sorted(predictions.items()):
        for q, unit in STATES:
            row[f"pred_{name.replace('-', '_')}_{q}_rms_{unit}"] = p.get(f"{q}_rms_{unit}")
    default = predictions.get(DEFAULT_PREDICTOR, {})
    for q, unit in STATES:
        key = f"{q}_rms_{unit}"
        baselines = [(p[key], name) for name, p in predictions.items()
                     if name != DEFAULT_PREDICTOR and p.get(key) is not None]
        best, best_name = min(baselines) if baselines else (None, None)
        mine = default.get(key)
        row[f"{q}_best_baseline"] = best_name
        row[f"{q}_default_over_best"] = mine / best if mine is not None and best else None
    return row


def command_line(args):
    """The command that regenerates the figures, with the binary as the repository builds it
    (not this machine's path)."""
    parts = ["tools/jsbsim_bridge/campaign.py", "--gateway", "target/release/ucavlink"]
    for key in ("aircraft", "style", "bank", "sensors", "profile", "duration", "seed",
                "link_seed", "compare", "out_json", "out_csv"):
        value = getattr(args, key)
        if value is not None:
            parts += ["--" + key.replace("_", "-"), str(value)]
    return " ".join(parts)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gateway", required=True, help="the ucavlink binary")
    ap.add_argument("--aircraft", default="c172x,737")
    ap.add_argument("--style", default="ardupilot,px4")
    ap.add_argument("--bank", default="0,30")
    ap.add_argument("--sensors", default="exact,noisy")
    ap.add_argument("--profile", default="velocity",
                    choices=["accel", "velocity", "position", "sticks"])
    ap.add_argument("--duration", type=int, default=20)
    ap.add_argument("--seed", type=int, default=7, help="the bridges' seed (sensor noise)")
    ap.add_argument("--link-seed", type=int, default=0,
                    help="the gateways' --seed: which draw of the paper link's delay sequence "
                         "every flight of the campaign flies (replay_seeds.py's seeds vary it "
                         "offline)")
    ap.add_argument("--compare", default="none,cv,ca,smith,adaptive-smith,rbf",
                    help="causal baselines the paper link's `on` gateway runs beside the default "
                         "('' for none)")
    ap.add_argument("--keep", help="keep each flight's truth, shown log, gateway stats and "
                                   "tlogs (vehicle and ground) in this directory (default: a "
                                   "temporary one, no tlogs)")
    ap.add_argument("--out-json")
    ap.add_argument("--out-csv")
    args = ap.parse_args()
    uc.load_dialect()  # fails early, with the reason, when the dialect is missing

    cases = [(a, s, int(b), n) for a in args.aircraft.split(",") for s in args.style.split(",")
             for b in args.bank.split(",") for n in args.sensors.split(",")]
    rows = []
    with tempfile.TemporaryDirectory(prefix="ucavlink-campaign-") as scratch:
        workdir = args.keep or scratch
        for case in cases:
            row = run_case(args, case, workdir)
            rows.append(row)
            uc.log(f"{case}: altitude {row['altitude_ratio_off_on']}x, "
                   f"climb {row['climb_ratio_off_on']}x; default / best baseline "
                   + ", ".join(f"{q} {row[f'{q}_default_over_best']} ({row[f'{q}_best_baseline']})"
                               for q, _ in STATES)
                   + f" {row['error'] or ''}")
    meta = {"link": "paper", "profile": args.profile, "duration_s": args.duration,
            "seed": args.seed, "link_seed": args.link_seed, "scored_after_s": 3.0,
            "compared": args.compare,
            "default_predictor": DEFAULT_PREDICTOR,
            "command": command_line(args)}
    if args.out_json:
        with open(args.out_json, "w") as f:
            json.dump({"meta": meta, "rows": rows}, f, indent=1)
            f.write("\n")
    if args.out_csv:
        keys = sorted({k for r in rows for k in r}, key=lambda k: list(rows[0]).index(k)
                      if k in rows[0] else len(rows[0]))
        with open(args.out_csv, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=keys)
            w.writeheader()
            for r in rows:
                w.writerow({k: (f"{v:.4g}" if isinstance(v, float) else v) for k, v in r.items()})
    uc.result({"meta": meta, "rows": rows})


if __name__ == "__main__":
    main()
