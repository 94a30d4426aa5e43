#!/usr/bin/env python3
"""A pymavlink ground station flying the JSBSim bridge through the gateway, then scoring what
the gateway showed against the bridge's truth CSV.

    fly.py --connect udpin:127.0.0.1:PORT --truth FILE.csv [--profile accel|velocity|position|sticks]
           [--bank 0|30] [--duration S] [--warmup S] [--out FILE.json] [--log FILE.csv]

Profiles (20 Hz): `accel` a_c = 1.5 sin(0.4 t) m/s² (SET_POSITION_TARGET_LOCAL_NED, accel only);
`velocity` V_y = 3 sin(0.3 t) m/s (same message, velocity only); `position` altitude steps of
±15 m every 8 s (SET_POSITION_TARGET_GLOBAL_INT, after a DO_CHANGE_ALTITUDE); `sticks` pitch
stick -0.4 sin(0.4 t) with the bank on the roll stick (MANUAL_CONTROL for the first half,
RC_CHANNELS_OVERRIDE for the second). With `--bank 30` the other profiles hold the bank by
SET_ATTITUDE_TARGET.

Every GLOBAL_POSITION_INT (and VFR_HUD, LOCAL_POSITION_NED, ALTITUDE) is logged with its
wall-clock arrival time; the truth is interpolated at that time, so the error is what a pilot
sees *now*. Written as JSON (--out) and as the `RESULT {json}` line on stdout.

Every UCAV_PREDICTION the gateway sends (the shown predictor's, and with `gateway --compare`
each compared one's, named by its `predictor` field) is scored the same way, altitude, climb
and vertical acceleration against the truth at arrival, under `predictions`; its altitude is
in the gateway's samples' datum, MSL like the truth's (and like GLOBAL_POSITION_INT.alt and
ALTITUDE.altitude_amsl, which the shown scores read). The mean error is written beside each
RMS: a datum mix-up would show as a bias of the home altitude.
"""
import argparse
import bisect
import csv
import json
import math
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "interop"))
import ucav_common as uc  # noqa: E402
from bridge import quaternion_from_euler  # noqa: E402
from vehicle import STICK_BANK_MAX_DEG  # noqa: E402

MAV_FRAME_GLOBAL_INT = 5
MAV_CMD_DO_CHANGE_ALTITUDE = 186
MAV_CMD_REQUEST_MESSAGE = 512
# POSITION_TARGET_TYPEMASK: velocity only (ignore position, acceleration, yaw, yaw rate), and
# position only (ignore velocity, acceleration, yaw, yaw rate).
VELOCITY_ONLY_TYPE_MASK = 0x7 | 0x1C0 | 0xC00
POSITION_ONLY_TYPE_MASK = 0x38 | 0x1C0 | 0xC00
# SET_ATTITUDE_TARGET: ignore the body rates and the throttle.
ATTITUDE_ONLY_TYPE_MASK = 0x7 | 0x40
SHOWN = ("GLOBAL_POSITION_INT", "VFR_HUD", "LOCAL_POSITION_NED", "ALTITUDE")


def predictor_name(value):
    """The gateway's name of a UCAV_PREDICTOR value (`adaptive-smith`), as `--compare` takes it."""
    from pymavlink import mavutil

    entry = mavutil.mavlink.enums.get("UCAV_PREDICTOR", {}).get(value)
    if entry is None:
        return f"predictor-{value}"
    return entry.name.removeprefix("UCAV_PREDICTOR_").lower().replace("_", "-")


def shown_values(msg):
    """(altitude m or None, climb m/s up or None) the ground station is shown in `msg`."""
    kind = msg.get_type()
    if kind == "GLOBAL_POSITION_INT":
        return msg.alt / 1000.0, -msg.vz / 100.0
    if kind == "VFR_HUD":
        return msg.alt, msg.climb
    if kind == "LOCAL_POSITION_NED":
        return None, -msg.vz
    if kind == "ALTITUDE":
        return msg.altitude_amsl, None
    return None, None


class TruthCsv:
    """The bridge's truth rows, interpolated linearly on wall-clock time."""

    def __init__(self, path):
        self.t, self.rows = [], []
        with open(path, newline="") as f:
            for row in csv.DictReader(f):
                try:
                    t = float(row["unix_s"])
                    values = (float(row["altitude_m"]), float(row["climb_m_s"]),
                              float(row["accel_m_s2"]))
                except (KeyError, TypeError, ValueError):
                    continue  # a row cut short while the bridge was writing
                if not self.t or t > self.t[-1]:
                    self.t.append(t)
                    self.rows.append(values)

    def at(self, t):
        if not self.t or t < self.t[0] or t > self.t[-1]:
            return None
        i = bisect.bisect_left(self.t, t)
        if i == 0 or self.t[i] == t:
            return self.rows[i]
        t0, t1 = self.t[i - 1], self.t[i]
        w = (t - t0) / (t1 - t0)
        return tuple(a + w * (b - a) for a, b in zip(self.rows[i - 1], self.rows[i]))


def last_truth_time(path):
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - 200))
            lines = f.read().decode(errors="replace").strip().splitlines()
        return float(lines[-1].split(",")[0])
    except (OSError, IndexError, ValueError):
        return None


class Pilot:
    def __init__(self, conn, args):
        self.conn, self.args = conn, args
        self.base_altitude_m = None
        self.acks = 0

    def fly(self, t_s):
        """Sends the profile's commands for flight time t_s."""
        mav, a = self.conn.mav, self.args
        if a.profile == "accel":
            uc.send_accel_command(self.conn, 1.5 * math.sin(0.4 * t_s))
        elif a.profile == "velocity":
            climb = 3.0 * math.sin(0.3 * t_s)
            mav.set_position_target_local_ned_send(0, uc.VEHICLE_SYSID, 1, uc.MAV_FRAME_LOCAL_NED,
                                                   VELOCITY_ONLY_TYPE_MASK, 0, 0, 0, 0, 0,
                                                   -climb, 0, 0, 0, 0, 0)
        elif a.profile == "position" and self.base_altitude_m is not None:
            step = 15.0 if math.sin(2 * math.pi * t_s / 16.0) >= 0 else -15.0
            mav.set_position_target_global_int_send(0, uc.VEHICLE_SYSID, 1, MAV_FRAME_GLOBAL_INT,
                                                    POSITION_ONLY_TYPE_MASK, 0, 0,
                                                    self.base_altitude_m + step,
                                                    0, 0, 0, 0, 0, 0, 0, 0)
        elif a.profile == "sticks":
            pitch = -0.4 * math.sin(0.4 * t_s)
            roll = a.bank / STICK_BANK_MAX_DEG
            if t_s < a.duration / 2:
                mav.manual_control_send(uc.VEHICLE_SYSID, int(pitch * 1000), int(roll * 1000),
                                        0, 0, 0)
            else:
                pwm = [int(1500 + 500 * roll), int(1500 + 500 * pitch)] + [0] * 6
                mav.rc_channels_override_send(uc.VEHICLE_SYSID, 1, *pwm)
        if a.profile != "sticks":
            q = quaternion_from_euler(math.radians(a.bank), 0.0, 0.0)
            mav.set_attitude_target_send(0, uc.VEHICLE_SYSID, 1, ATTITUDE_ONLY_TYPE_MASK, q,
                                         0, 0, 0, 0)

    def start(self, altitude_m):
        """Once the first altitude is known: the one-off commands."""
        self.base_altitude_m = altitude_m
        mav = self.conn.mav
        mav.timesync_send(0, time.monotonic_ns())
        if self.args.profile == "position":
            mav.command_long_send(uc.VEHICLE_SYSID, 1, MAV_CMD_DO_CHANGE_ALTITUDE, 0,
                                  altitude_m + 15.0, MAV_FRAME_GLOBAL_INT, 0, 0, 0, 0, 0)
        else:
            mav.command_long_send(uc.VEHICLE_SYSID, 1, MAV_CMD_REQUEST_MESSAGE, 0,
                                  0, 0, 0, 0, 0, 0, 0)


def score(log, truth, from_unix_s):
    """RMS of the shown altitude and climb against the truth at arrival, per message type."""
    out = {}
    for kind in SHOWN:
        alt_err, climb_err, n = [], [], 0
        for t, k, h, climb in log:
            if k != kind or t < from_unix_s:
                continue
            tr = truth.at(t)
            if tr is None:
                continue
            n += 1
            if h is not None:
                alt_err.append(h - tr[0])
            if climb is not None:
                climb_err.append(climb - tr[1])
        if n:
            out[kind] = {"samples": n, "altitude_rms_m": uc.rms(alt_err) if alt_err else None,
                         "climb_rms_m_s": uc.rms(climb_err) if climb_err else None}
    return out


def mean(values):
    return sum(values) / len(values) if values else None


def score_predictions(predictions, truth, from_unix_s):
    """Per predictor: RMS and mean of (predicted − true) altitude, climb and vertical
    acceleration at arrival, and the share of predictions flagged FALLBACK (the shown one's
    learned model not trusted yet) or STALE."""
    errors = {}
    for t, name, h, climb, accel, flags, _ in predictions:
        if t < from_unix_s:
            continue
        tr = truth.at(t)
        if tr is None:
            continue
        e = errors.setdefault(name, ([], [], [], [0, 0]))
        for i, (value, true) in enumerate(((h, tr[0]), (climb, tr[1]), (accel, tr[2]))):
            if math.isfinite(value):
                e[i].append(value - true)
        e[3][0] += 1 if flags & 2 else 0
        e[3][1] += 1 if flags & 1 else 0
    out = {}
    for name, (alt, climb, accel, (fallback, stale)) in errors.items():
        n = max(len(alt), 1)
        out[name] = {"samples": len(alt),
                     "altitude_rms_m": uc.rms(alt) if alt else None,
                     "climb_rms_m_s": uc.rms(climb) if climb else None,
                     "accel_rms_m_s2": uc.rms(accel) if accel else None,
                     "altitude_mean_m": mean(alt), "climb_mean_m_s": mean(climb),
                     "accel_mean_m_s2": mean(accel),
                     "fallback_share": fallback / n, "stale_share": stale / n}
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--connect", required=True, help="the gateway's ground side, e.g. udpin:127.0.0.1:PORT")
    ap.add_argument("--truth", required=True, help="the bridge's --truth CSV")
    ap.add_argument("--profile", default="accel", choices=["accel", "velocity", "position", "sticks"])
    ap.add_argument("--bank", type=float, default=0.0, help="bank angle of the turn, degrees")
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--warmup", type=float, default=3.0, help="seconds not scored at the start")
    ap.add_argument("--heartbeat-timeout", type=float, default=15.0)
    ap.add_argument("--truth-wait", type=float, default=15.0,
                    help="seconds to wait for the truth CSV to cover the flight")
    ap.add_argument("--out", help="write the scores here as JSON")
    ap.add_argument("--log", help="write every shown frame here: unix_s,message,altitude_m,climb_m_s,"
                                  "accel_m_s2,gateway_time_usec (then each UCAV_PREDICTION, as "
                                  "UCAV_PREDICTION:predictor, with its a_y and its time_usec)")
    args = ap.parse_args()

    uc.load_dialect()
    conn = uc.connect(args.connect)
    heartbeat_s = uc.wait_vehicle_heartbeat(conn, args.heartbeat_timeout)
    if heartbeat_s is None:
        uc.fail(f"no vehicle HEARTBEAT within {args.heartbeat_timeout} s")
    uc.log(f"fly: vehicle HEARTBEAT after {heartbeat_s:.2f} s; {args.profile}, bank {args.bank}")

    pilot = Pilot(conn, args)
    log = []  # (unix arrival, type, altitude or None, climb or None)
    predictions = []  # (unix arrival, predictor, altitude, climb, accel, flags, gateway µs)
    counts = {}
    start = time.monotonic()
    start_unix = time.time()
    next_cmd = next_hb = start
    while time.monotonic() - start < args.duration:
        now = time.monotonic()
        if now >= next_cmd:
            pilot.fly(now - start)
            next_cmd += 0.05
        if now >= next_hb:
            uc.send_gcs_heartbeat(conn)
            next_hb += 1.0
        msg = conn.recv_match(blocking=True, timeout=0.005)
        if msg is None or msg.get_srcSystem() != uc.VEHICLE_SYSID:
            continue
        kind = msg.get_type()
        counts[kind] = counts.get(kind, 0) + 1
        if kind == "COMMAND_ACK":
            pilot.acks += 1
        if kind == "UCAV_PREDICTION" and msg.get_srcComponent() == uc.GATEWAY_COMPID:
            predictions.append((time.time(), predictor_name(msg.predictor),
                                msg.predicted_altitude_m, msg.predicted_climb_m_s,
                                msg.predicted_accel_m_s2, msg.flags, msg.time_usec))
        if kind in SHOWN and msg.get_srcComponent() != uc.GATEWAY_COMPID:
            h, climb = shown_values(msg)
            log.append((time.time(), kind, h, climb))
            if pilot.base_altitude_m is None and h is not None:
                pilot.start(h)

    end_unix = time.time()
    # The bridge writes its truth as it flies; wait until it covers the last arrival.
    last_arrival = log[-1][0] if log else time.time()
    deadline = time.monotonic() + args.truth_wait
    while time.monotonic() < deadline:
        t = last_truth_time(args.truth)
        if t is not None and t >= last_arrival:
            break
        time.sleep(0.2)
    if args.log:
        with open(args.log, "w") as f:
            f.write("unix_s,message,altitude_m,climb_m_s,accel_m_s2,gateway_time_usec\n")
            for t, kind, h, climb in log:
                f.write(f"{t:.6f},{kind},{'' if h is None else h},{'' if climb is None else climb},,\n")
            for t, name, h, climb, accel, _, gateway_usec in predictions:
                f.write(f"{t:.6f},UCAV_PREDICTION:{name},{h},{climb},{accel},{gateway_usec}\n")
    truth = TruthCsv(args.truth)
    if not truth.t:
        uc.fail(f"no truth rows in {args.truth}")
    scores = score(log, truth, start_unix + args.warmup)
    predicted = score_predictions(predictions, truth, start_unix + args.warmup)
    climbs = [r[1] for r in truth.rows if r]
    mean = sum(climbs) / len(climbs)
    payload = {
        "profile": args.profile, "bank_deg": args.bank, "heartbeat_s": heartbeat_s,
        "received": counts, "command_acks": pilot.acks, "truth_rows": len(truth.t),
        "truth_climb_std_m_s": math.sqrt(sum((c - mean) ** 2 for c in climbs) / len(climbs)),
        "scores": scores, "predictions": predicted,
        # What was scored, Unix s: replay_seeds.py scores a replay of the flight on it.
        "scored_window_unix_s": [start_unix + args.warmup, end_unix],
    }
    if args.out:
        with open(args.out, "w") as f:
            json.dump(payload, f, indent=2, default=float)
    uc.result(payload)


if __name__ == "__main__":
    main()
