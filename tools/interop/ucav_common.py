"""Shared helpers of the interop scripts: the generated ucav dialect, connections, the vehicle's
clock, truth interpolation and the one JSON result line the Rust tests read.

Every script prints human-readable progress on stderr and, last, one line on stdout:
``RESULT {json}``. Assertions live in the Rust tests (tests/interop_*.rs); a script exits
non-zero only when it could not measure at all.
"""

import bisect
import importlib.util
import json
import math
import os
import sys
import time

os.environ.setdefault("MAVLINK20", "1")

VEHICLE_SYSID = 1
GATEWAY_COMPID = 240
# SET_POSITION_TARGET_LOCAL_NED type_mask: ignore position, velocity, yaw, yaw rate; use accel.
ACCEL_ONLY_TYPE_MASK = 3135
MAV_FRAME_LOCAL_NED = 1


def load_dialect():
    """Imports the pymavlink module generated from ucav.xml (UCAVLINK_PYMAVLINK_DIALECT) and
    makes it mavutil's dialect; returns the module."""
    path = os.environ.get("UCAVLINK_PYMAVLINK_DIALECT")
    if not path or not os.path.exists(path):
        fail("UCAVLINK_PYMAVLINK_DIALECT must name the generated ucav.py (tools/check makes it)")
    import pymavlink.dialects.v20 as v20

    spec = importlib.util.spec_from_file_location("pymavlink.dialects.v20.ucav", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["pymavlink.dialects.v20.ucav"] = module
    spec.loader.exec_module(module)
    v20.ucav = module
    from pymavlink import mavutil

    mavutil.set_dialect("ucav")
    return module


def log(*parts):
    print(*parts, file=sys.stderr, flush=True)


def fail(why):
    log("error:", why)
    print("RESULT " + json.dumps({"ok": False, "error": why}), flush=True)
    sys.exit(1)


def result(payload):
    payload.setdefault("ok", True)
    print("RESULT " + json.dumps(payload, default=float), flush=True)


def connect(url, source_system=255, source_component=190):
    from pymavlink import mavutil

    return mavutil.mavlink_connection(
        url, source_system=source_system, source_component=source_component, dialect="ucav"
    )


def send_gcs_heartbeat(conn):
    """A ground station's heartbeat: also how a udpin endpoint of the gateway learns of us."""
    # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, no mode, MAV_STATE_ACTIVE
    conn.mav.heartbeat_send(6, 8, 0, 0, 4)


def wait_vehicle_heartbeat(conn, timeout_s):
    """Sends GCS heartbeats until the vehicle's HEARTBEAT arrives; returns seconds waited or None."""
    start = time.monotonic()
    next_hb = start
    while time.monotonic() - start < timeout_s:
        if time.monotonic() >= next_hb:
            send_gcs_heartbeat(conn)
            next_hb += 0.25
        msg = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.05)
        if msg is not None and msg.get_srcSystem() == VEHICLE_SYSID and msg.get_srcComponent() != GATEWAY_COMPID:
            return time.monotonic() - start
    return None


def send_accel_command(conn, accel_up_m_s2, boot_ms=0):
    """a_yc as SET_POSITION_TARGET_LOCAL_NED (type_mask 3135): NED z points down, so afz = -a_yc."""
    conn.mav.set_position_target_local_ned_send(
        boot_ms, VEHICLE_SYSID, 1, MAV_FRAME_LOCAL_NED, ACCEL_ONLY_TYPE_MASK,
        0, 0, 0, 0, 0, 0, 0, 0, -accel_up_m_s2, 0, 0,
    )


class VehicleClock:
    """Maps local wall-clock time to the vehicle's time since boot using SYSTEM_TIME, which
    carries both clocks in one frame (so the link delay does not bias it)."""

    def __init__(self):
        self.offsets_s = []

    def feed(self, msg):
        if msg.get_type() == "SYSTEM_TIME" and msg.time_unix_usec > 0:
            self.offsets_s.append(msg.time_unix_usec / 1e6 - msg.time_boot_ms / 1e3)

    def ready(self):
        return bool(self.offsets_s)

    def boot_unix_s(self):
        s = sorted(self.offsets_s)
        return s[len(s) // 2]

    def vehicle_time_s(self, unix_s):
        return unix_s - self.boot_unix_s()


class Truth:
    """UCAV_STATE samples by vehicle time, linearly interpolated."""

    def __init__(self):
        self.t = []
        self.rows = []

    def feed(self, msg):
        if msg.get_type() != "UCAV_STATE":
            return
        t = msg.time_usec / 1e6
        if self.t and t <= self.t[-1]:
            return
        self.t.append(t)
        self.rows.append((msg.altitude_m, msg.climb_m_s, msg.accel_m_s2, msg.applied_accel_cmd_m_s2))

    def at(self, t):
        """(H, V_y, a_y, applied a_yc) at vehicle time t, or None outside the sampled span."""
        if not self.t or t < self.t[0] or t > self.t[-1]:
            return None
        i = bisect.bisect_left(self.t, t)
        if self.t[i] == t or i == 0:
            return self.rows[i]
        t0, t1 = self.t[i - 1], self.t[i]
        w = (t - t0) / (t1 - t0)
        return tuple(a + w * (b - a) for a, b in zip(self.rows[i - 1], self.rows[i]))


def rms(values):
    return math.sqrt(sum(v * v for v in values) / len(values)) if values else float("nan")


def correlation(xs, ys):
    n = len(xs)
    if n < 3:
        return float("nan")
    mx, my = sum(xs) / n, sum(ys) / n
    sxy = sum((x - mx) * (y - my) for x, y in zip(xs, ys))
    sxx = sum((x - mx) ** 2 for x in xs)
    syy = sum((y - my) ** 2 for y in ys)
    return sxy / math.sqrt(sxx * syy) if sxx > 0 and syy > 0 else float("nan")
