#!/usr/bin/env python3
"""Replays a campaign's flights offline with several link seeds: default / best causal baseline.

    replay_seeds.py --keep DIR [--keep DIR2 ...] --ucavlink target/release/ucavlink [--seeds 8]
                    [--estimator FILE.toml] [--out-json F] [--out-csv F]

A live flight is one draw of the paper link's delay; the exact-sensor errors are millimetres, so
one draw decides whether the default is within 5 % of the best baseline. This takes each
`campaign.py --keep DIR` flight of the compensated paper link (DIR/<case>-paper-on/: the
gateway's vehicle tlog, what the vehicle sent, and its ground tlog, whose ground-station frames
are the commands), merges the two into the flight's own log, and replays it with `ucavlink
replay --seed N` for N = 0..seeds−1: the same telemetry and commands through other draws of the
link, scored against the log's truth (UCAV_STATE). Per flight, seed and state: every
predictor's RMS and the default's over the best baseline's.

Where the flight's gateway statistics (DIR/<case>-paper-on/stats.json) name the link clock's
start (`link_clock_start_unix_s`), every replay starts its clock there (`--clock-start-unix`):
seed N then replays the flight on the delay sequence a gateway with `--seed N` flies (seed 0
for a campaign flown with the default `--link-seed 0`: the sequence it flew), and every seed
keeps its phase against the flight's start.

Where fly.py recorded the window it scored (DIR/<case>-paper-on/window.json), each replay scores
that window only (`--score-window-unix`): the replay then measures what the live ground station
measured. (Without it a replay scores the whole log, whose tail the ground station never saw:
after a 20 s flight, some 5 s more of steady flight, which dilutes the first seconds.)
"""
import argparse
import csv
import glob
import json
import math
import os
import statistics
import struct
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from tlog_shown_error import records  # noqa: E402

DEFAULT = "learned"
STATES = ("H", "Vy", "ay")


def frames(path):
    """(timestamp_us, sysid, frame bytes) of every record of a tlog (tlog_shown_error.py's
    reader; the sender's system id from the frame header)."""
    return [(round(t * 1e6), frame[5] if frame[0] == 0xFD else frame[3], frame)
            for t, frame in records(path)]


def merged_log(flight_dir, dst):
    """The vehicle's frames and the ground stations' own frames of one flight, in time order."""
    vehicle = frames(glob.glob(os.path.join(flight_dir, "*-vehicle.tlog"))[0])
    ground = frames(glob.glob(os.path.join(flight_dir, "*-ground.tlog"))[0])
    vehicle_ids = {s for _, s, _ in vehicle}
    records = sorted(vehicle + [r for r in ground if r[1] not in vehicle_ids], key=lambda r: r[0])
    with open(dst, "wb") as f:
        for t, _, frame in records:
            f.write(struct.pack(">Q", t) + frame)


def link_clock_start(flight_dir):
    """The live gateway's link clock start (Unix s) from its statistics, or None."""
    try:
        with open(os.path.join(flight_dir, "stats.json")) as f:
            return json.load(f).get("link_clock_start_unix_s")
    except (OSError, ValueError):
        return None


def scored_window(flight_dir):
    """The Unix span fly.py scored the flight on, or None."""
    try:
        with open(os.path.join(flight_dir, "window.json")) as f:
            window = json.load(f).get("scored_window_unix_s")
    except (OSError, ValueError):
        return None
    return window if isinstance(window, list) and len(window) == 2 else None


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--keep", action="append", required=True,
                    help="a campaign.py --keep directory (repeatable)")
    ap.add_argument("--ucavlink", required=True, help="the ucavlink binary")
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--estimator", help="estimator parameters (TOML) for every replay, as "
                    "`ucavlink replay --estimator`: to try a change without rebuilding")
    ap.add_argument("--out-json")
    ap.add_argument("--out-csv")
    args = ap.parse_args()
    flights = sorted(d for k in args.keep for d in glob.glob(os.path.join(k, "*-paper-on"))
                     if glob.glob(os.path.join(d, "*-vehicle.tlog")))
    if not flights:
        sys.exit("replay_seeds.py: no <case>-paper-on flight with tlogs in " + ", ".join(args.keep))
    rows = []
    with tempfile.TemporaryDirectory(prefix="ucavlink-replay-seeds-") as scratch:
        for n, flight in enumerate(flights):
            log = os.path.join(scratch, f"flight{n}.tlog")
            merged_log(flight, log)
            start = link_clock_start(flight)
            extra = [] if start is None else ["--clock-start-unix", repr(start)]
            if args.estimator:
                extra += ["--estimator", args.estimator]
            window = scored_window(flight)
            if window is not None:
                extra += ["--score-window-unix", f"{window[0]!r},{window[1]!r}"]
            for seed in range(args.seeds):
                out = os.path.join(scratch, f"flight{n}-{seed}")
                subprocess.run([args.ucavlink, "replay", log, "--no-plots", "--out", out,
                                "--seed", str(seed)] + extra, check=True, capture_output=True)
                with open(os.path.join(out, "summary.json")) as f:
                    errors = json.load(f)["errors"]
                row = {"flight": flight, "seed": seed, "clock_start_unix_s": start,
                       "scored_window_unix_s": window}
                for s in STATES:
                    for name, e in sorted(errors.items()):
                        row[f"{name}_{s}_rms"] = e[s]["rms"]
                    best, best_name = min((e[s]["rms"], name) for name, e in errors.items()
                                          if name != DEFAULT)
                    row[f"{s}_best_baseline"] = best_name
                    row[f"{s}_default_over_best"] = errors[DEFAULT][s]["rms"] / best
                rows.append(row)
            mine = [r for r in rows if r["flight"] == flight]
            print(f"{os.path.basename(flight):32s} default / best, mean (max) of {args.seeds} "
                  "seeds: " + "  ".join(
                      f"{s} {statistics.mean(r[f'{s}_default_over_best'] for r in mine):.2f} "
                      f"({max(r[f'{s}_default_over_best'] for r in mine):.2f})" for s in STATES),
                  flush=True)
    ratios = [r[f"{s}_default_over_best"] for r in rows for s in STATES]
    summary = {
        "flights": len(flights), "seeds": args.seeds, "cells": len(ratios),
        "over_1_05": sum(x > 1.05 for x in ratios),
        "geometric_mean": math.exp(statistics.mean(math.log(x) for x in ratios)),
        "max": max(ratios),
        "mean_excess_over_1_05": statistics.mean(max(x - 1.05, 0.0) for x in ratios),
    }
    print(json.dumps(summary))
    if args.out_json:
        with open(args.out_json, "w") as f:
            json.dump({"summary": summary, "rows": rows}, f, indent=1)
            f.write("\n")
    if args.out_csv:
        with open(args.out_csv, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            for r in rows:
                w.writerow({k: (f"{v:.4g}" if isinstance(v, float) else v) for k, v in r.items()})


if __name__ == "__main__":
    main()
