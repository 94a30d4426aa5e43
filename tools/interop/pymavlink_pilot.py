#!/usr/bin/env python3
"""A pymavlink ground station flying the UCAV through the gateway: waits for the vehicle's
HEARTBEAT, sends acceleration commands (SET_POSITION_TARGET_LOCAL_NED, type_mask 3135), and
scores the altitude and climb the gateway shows in GLOBAL_POSITION_INT (and VFR_HUD) against the
truth in UCAV_STATE at the moment each was received.

    pymavlink_pilot.py --url udpout:127.0.0.1:PORT [--duration 20] [--warmup 3]

The truth arrives through the same delayed link, so it is matched by vehicle time: SYSTEM_TIME
maps the vehicle's clock to ours, and UCAV_STATE is interpolated on its time_usec.
"""
import argparse
import math
import time

import ucav_common as uc


def command_profile(t_s):
    """The pilot's a_yc(t), m/s²: two sines, a fast one the delay makes visible."""
    return 3.0 * math.sin(0.5 * t_s) + 2.0 * math.sin(0.2 * t_s)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--url", required=True)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--warmup", type=float, default=3.0)
    ap.add_argument("--heartbeat-timeout", type=float, default=10.0)
    ap.add_argument("--command-rate", type=float, default=20.0)
    args = ap.parse_args()

    uc.load_dialect()
    conn = uc.connect(args.url)
    heartbeat_s = uc.wait_vehicle_heartbeat(conn, args.heartbeat_timeout)
    if heartbeat_s is None:
        uc.fail(f"no vehicle HEARTBEAT within {args.heartbeat_timeout} s")
    uc.log(f"vehicle HEARTBEAT after {heartbeat_s:.3f} s")

    clock, truth = uc.VehicleClock(), uc.Truth()
    commands = []  # (unix time sent, a_yc)
    shown = {"GLOBAL_POSITION_INT": [], "VFR_HUD": []}  # (unix time received, H, V_y)
    counts = {}
    start = time.monotonic()
    next_cmd = next_hb = start
    # Keep flying 1.5 s past the scored span so the delayed truth covers all of it.
    end = start + args.duration + 1.5
    while time.monotonic() < end:
        now = time.monotonic()
        if now >= next_cmd:
            u = command_profile(now - start)
            uc.send_accel_command(conn, u)
            commands.append((time.time(), u))
            next_cmd += 1.0 / args.command_rate
        if now >= next_hb:
            uc.send_gcs_heartbeat(conn)
            next_hb += 1.0
        msg = conn.recv_match(blocking=True, timeout=0.005)
        if msg is None:
            continue
        received = time.time()
        kind = msg.get_type()
        key = f"{kind}/{msg.get_srcComponent()}"
        counts[key] = counts.get(key, 0) + 1
        clock.feed(msg)
        truth.feed(msg)
        if kind == "GLOBAL_POSITION_INT":
            shown[kind].append((received, msg.alt / 1000.0, -msg.vz / 100.0))
        elif kind == "VFR_HUD":
            shown[kind].append((received, msg.alt, msg.climb))

    if not truth.t:
        uc.fail("no UCAV_STATE received: was the pymavlink dialect generated from this ucav.xml?")
    if not clock.ready():
        uc.fail("no SYSTEM_TIME with a Unix time from the vehicle: cannot align clocks")
    start_unix = commands[0][0] if commands else time.time()

    def score(samples):
        errs_h, errs_v = [], []
        for received, h, vy in samples:
            if received - start_unix < args.warmup or received - start_unix > args.duration:
                continue
            true = truth.at(clock.vehicle_time_s(received))
            if true is None:
                continue
            errs_h.append(h - true[0])
            errs_v.append(vy - true[1])
        return {
            "samples": len(errs_h),
            "altitude_rms_m": uc.rms(errs_h),
            "climb_rms_m_s": uc.rms(errs_v),
            "altitude_max_abs_m": max(map(abs, errs_h), default=float("nan")),
            "climb_max_abs_m_s": max(map(abs, errs_v), default=float("nan")),
        }

    # Does the vehicle fly our commands? The applied a_yc against what we sent at that time,
    # and the true a_y against the applied command.
    boot = clock.boot_unix_s()
    sent_at, applied, ay = [], [], []
    cmd_times = [c[0] for c in commands]
    for t_v, row in zip(truth.t, truth.rows):
        unix = t_v + boot
        if unix - start_unix < args.warmup:
            continue
        i = uc.bisect.bisect_right(cmd_times, unix) - 1
        if i < 0:
            continue
        sent_at.append(commands[i][1])
        applied.append(row[3])
        ay.append(row[2])
    response = {
        "samples": len(applied),
        "corr_applied_vs_sent": uc.correlation(applied, sent_at),
        "corr_ay_vs_applied": uc.correlation(ay, applied),
        "max_abs_applied_m_s2": max(map(abs, applied), default=0.0),
        "rms_applied_minus_sent_m_s2": uc.rms([a - s for a, s in zip(applied, sent_at)]),
    }
    out = {
        "heartbeat_s": heartbeat_s,
        "counts": counts,
        "global_position_int": score(shown["GLOBAL_POSITION_INT"]),
        "vfr_hud": score(shown["VFR_HUD"]),
        "response": response,
        "truth_samples": len(truth.t),
        "commands_sent": len(commands),
    }
    uc.log(
        "GLOBAL_POSITION_INT vs truth: altitude RMS {altitude_rms_m:.4f} m, climb RMS "
        "{climb_rms_m_s:.4f} m/s over {samples} samples".format(**out["global_position_int"])
    )
    uc.result(out)


if __name__ == "__main__":
    main()
