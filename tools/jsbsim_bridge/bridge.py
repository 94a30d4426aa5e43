#!/usr/bin/env python3
"""Flies a JSBSim aircraft as a MAVLink vehicle, in real time, behind the gateway.

    bridge.py --connect udpout:127.0.0.1:PORT [--aircraft c172x|737] [--style ardupilot|px4]
              [--sensors exact|noisy] [--duration S] [--seed N] [--truth FILE.csv]
              [--ucav-state on|off]

It sends to the gateway's vehicle endpoint (`--vehicle udpin:...`) and answers on the same
socket. Telemetry: ArduPilot-like (SCALED_IMU, RAW_IMU, ATTITUDE, GLOBAL_POSITION_INT, VFR_HUD
at 10 Hz) or PX4-like (HIGHRES_IMU, ATTITUDE_QUATERNION, LOCAL_POSITION_NED, ALTITUDE at 50 Hz);
always HEARTBEAT and SYSTEM_TIME at 1 Hz and the exact truth as UCAV_STATE at 50 Hz. Commands:
SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT (z position, velocity or acceleration by type_mask),
SET_ATTITUDE_TARGET, MANUAL_CONTROL, RC_CHANNELS_OVERRIDE, COMMAND_LONG (DO_CHANGE_ALTITUDE,
DO_CHANGE_SPEED; every COMMAND_LONG is answered with COMMAND_ACK), UCAV_ACCEL_COMMAND, TIMESYNC.

The truth CSV has one row per JSBSim step: the wall-clock (Unix) time the state belongs to, true
altitude (m MSL), climb (m/s up) and vertical acceleration (m/s² up).
"""
import argparse
import math
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "interop"))
import ucav_common as uc  # noqa: E402
from vehicle import AIRCRAFT, G0_M_S2, STICK_BANK_MAX_DEG, Sensors, Vehicle  # noqa: E402

MAV_TYPE_FIXED_WING = 1
# Each style announces the autopilot it imitates, in the mode a ground station's targets are
# flown in: ArduPlane GUIDED (custom mode 15), PX4 OFFBOARD (main mode 6 in byte 2).
AUTOPILOT_AND_MODE = {"ardupilot": (3, 15), "px4": (12, 6 << 16)}  # MAV_AUTOPILOT_ARDUPILOTMEGA, _PX4
MAV_MODE_FLAG_CUSTOM_GUIDED_STABILIZE_SAFETY = 0x01 | 0x08 | 0x10 | 0x80  # armed, guided, stab.
MAV_STATE_ACTIVE = 4
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_CMD_DO_CHANGE_ALTITUDE = 186
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_FRAME_GLOBAL_RELATIVE_ALT = (3, 6)  # MAV_FRAME_GLOBAL_RELATIVE_ALT(_INT)
# A step computed more than this after its time counts as late (the 120 Hz step is 8.3 ms).
PACING_LATE_S = 0.02
# JSBSim's first steps after loading the aircraft run late by design (it catches up with the
# boot clock); pacing counts from here on, before anything is scored.
PACING_FROM_S = 2.0
# POSITION_TARGET_TYPEMASK bits that say "ignore z position / z velocity / z acceleration".
IGNORE_Z = 0x4
IGNORE_VZ = 0x20
IGNORE_AFZ = 0x100
ATTITUDE_TARGET_IGNORE_THROTTLE = 0x40
ATTITUDE_TARGET_IGNORE_ATTITUDE = 0x80
RC_UNUSED = (0, 65535)


def quaternion_from_euler(roll, pitch, yaw):
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def euler_from_quaternion(q):
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    return roll, pitch


def rc_unit(pwm):
    """RC PWM (1000..2000 µs) as -1..1, or None for 'no override' (0 or 65535)."""
    if pwm in RC_UNUSED:
        return None
    return max(-1.0, min(1.0, (pwm - 1500) / 500.0))


class Bridge:
    def __init__(self, args, mav):
        self.args = args
        self.mav = mav  # the connection's MAVLink encoder (…_send)
        self.vehicle = Vehicle(args.aircraft)
        self.sensors = Sensors(args.sensors == "noisy", args.seed)
        self.boot_mono = time.monotonic()
        self.boot_unix = time.time()
        self.counts = {}

    # --- clocks ---------------------------------------------------------------------------
    def boot_s(self):
        return time.monotonic() - self.boot_mono

    def boot_ms(self, t_s):
        return int(t_s * 1000.0)

    # --- commands ---------------------------------------------------------------------------
    def handle(self, msg):
        kind = msg.get_type()
        self.counts[kind] = self.counts.get(kind, 0) + 1
        ap, now = self.vehicle.autopilot, self.vehicle.time_s
        if kind in ("SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT"):
            mask = msg.type_mask
            if not mask & IGNORE_Z:
                if kind == "SET_POSITION_TARGET_LOCAL_NED":
                    altitude = self.vehicle.home_altitude_m - msg.z
                elif msg.coordinate_frame in MAV_FRAME_GLOBAL_RELATIVE_ALT:
                    altitude = self.vehicle.home_altitude_m + msg.alt
                else:
                    altitude = msg.alt
                ap.hold_altitude(altitude, now)
            elif not mask & IGNORE_VZ:
                ap.hold_climb(-msg.vz, now)
            elif not mask & IGNORE_AFZ:
                ap.track_accel(-msg.afz, now)
        elif kind == "UCAV_ACCEL_COMMAND":
            ap.track_accel(msg.accel_cmd_m_s2, now)
        elif kind == "SET_ATTITUDE_TARGET":
            if not msg.type_mask & ATTITUDE_TARGET_IGNORE_ATTITUDE:
                roll, pitch = euler_from_quaternion(msg.q)
                ap.set_bank(roll)
                # A position/velocity/acceleration target in force keeps the vertical axis;
                # otherwise the pitch is flown as a flight-path angle at the present alpha.
                if not ap.vertical_target_fresh(now):
                    ap.hold_gamma(pitch - self.vehicle.state()["alpha_rad"], now)
            thrust = msg.thrust
            if not msg.type_mask & ATTITUDE_TARGET_IGNORE_THROTTLE and math.isfinite(thrust) \
                    and thrust > 0:
                ap.manual_throttle = min(1.0, thrust)
        elif kind == "MANUAL_CONTROL":
            # z 1..1000 is throttle; 0 or less (what stick-only senders leave) keeps the
            # autothrottle.
            throttle = msg.z / 1000.0 if 0 < msg.z <= 1000 else None
            ap.sticks(msg.x / 1000.0, msg.y / 1000.0, throttle, now)
        elif kind == "RC_CHANNELS_OVERRIDE":
            roll, pitch, thr = rc_unit(msg.chan1_raw), rc_unit(msg.chan2_raw), rc_unit(msg.chan3_raw)
            if pitch is None:
                # Roll alone (the other channels released): a bank target for the modes in force.
                if roll is not None:
                    ap.set_bank(math.radians(roll * STICK_BANK_MAX_DEG))
            else:
                ap.sticks(pitch, roll or 0.0, None if thr is None else (thr + 1) / 2, now)
        elif kind == "COMMAND_LONG":
            self.command_long(msg, ap, now)
        elif kind == "TIMESYNC" and msg.tc1 == 0:
            self.mav.timesync_send(int(self.boot_s() * 1e9), msg.ts1)

    def command_long(self, msg, ap, now):
        result = MAV_RESULT_UNSUPPORTED
        if msg.command == MAV_CMD_DO_CHANGE_ALTITUDE:
            if math.isfinite(msg.param1):
                altitude = msg.param1
                if int(msg.param2) in MAV_FRAME_GLOBAL_RELATIVE_ALT:
                    altitude += self.vehicle.home_altitude_m
                ap.hold_altitude(altitude, now)
                result = MAV_RESULT_ACCEPTED
            else:
                result = MAV_RESULT_DENIED
        elif msg.command == MAV_CMD_DO_CHANGE_SPEED:
            if math.isfinite(msg.param2) and msg.param2 > 0:
                ap.airspeed_target_m_s = msg.param2
                ap.manual_throttle = None
                result = MAV_RESULT_ACCEPTED
            else:
                result = MAV_RESULT_DENIED
        self.mav.command_ack_send(msg.command, result, 0, 0, msg.get_srcSystem(),
                                  msg.get_srcComponent())

    # --- telemetry --------------------------------------------------------------------------
    def send_heartbeat(self, t_s):
        autopilot, custom_mode = AUTOPILOT_AND_MODE[self.args.style]
        self.mav.heartbeat_send(MAV_TYPE_FIXED_WING, autopilot,
                                MAV_MODE_FLAG_CUSTOM_GUIDED_STABILIZE_SAFETY, custom_mode,
                                MAV_STATE_ACTIVE)
        self.mav.system_time_send(int(time.time() * 1e6), self.boot_ms(t_s))

    def send_truth(self, s):
        ap = self.vehicle.autopilot
        self.mav.ucav_state_send(int(s["time_s"] * 1e6), s["altitude_m"], s["climb_m_s"],
                                 s["accel_m_s2"], s["alpha_rad"], s["q_rad_s"], s["theta_rad"],
                                 s["elevator_rad"], ap.applied_accel_m_s2)

    def send_style(self, s):
        h, climb, f = self.sensors.read(s)
        t_ms = self.boot_ms(s["time_s"])
        vn, ve, _ = s["v_ned_m_s"]
        rates = (s["p_rad_s"], s["q_rad_s"], s["r_rad_s"])
        if self.args.style == "ardupilot":
            mg = [int(round(a / G0_M_S2 * 1000.0)) for a in f]
            mrad = [int(round(w * 1000.0)) for w in rates]
            self.mav.scaled_imu_send(t_ms, *mg, *mrad, 0, 0, 0)
            self.mav.raw_imu_send(int(s["time_s"] * 1e6), *mg, *mrad, 0, 0, 0)
            self.mav.attitude_send(t_ms, s["phi_rad"], s["theta_rad"], s["psi_rad"], *rates)
            rel_mm = int(round((h - self.vehicle.home_altitude_m) * 1000.0))
            heading_cdeg = int(round(math.degrees(s["psi_rad"]) % 360.0 * 100.0))
            self.mav.global_position_int_send(
                t_ms, int(round(s["lat_deg"] * 1e7)), int(round(s["lon_deg"] * 1e7)),
                int(round(h * 1000.0)), rel_mm, int(round(vn * 100.0)), int(round(ve * 100.0)),
                int(round(-climb * 100.0)), heading_cdeg)
            self.mav.vfr_hud_send(s["airspeed_m_s"], s["groundspeed_m_s"],
                                  int(round(math.degrees(s["psi_rad"]) % 360.0)),
                                  int(round(s["throttle"] * 100.0)), h, climb)
        else:
            t_us = int(s["time_s"] * 1e6)
            self.mav.highres_imu_send(t_us, *f, *rates, 0.0, 0.0, 0.0, 0.0, 0.0, h, 15.0,
                                      0x1 | 0x2 | 0x4 | 0x8 | 0x10 | 0x20 | 0x1000)
            q = quaternion_from_euler(s["phi_rad"], s["theta_rad"], s["psi_rad"])
            self.mav.attitude_quaternion_send(t_ms, *q, *rates)
            north_m, east_m = self.local_xy(s)
            home = self.vehicle.home_altitude_m
            self.mav.local_position_ned_send(t_ms, north_m, east_m, -(h - home), vn, ve, -climb)
            self.mav.altitude_send(t_us, h, h, h - home, h - home, -1000.0, -1.0)

    def local_xy(self, s):
        lat0, lon0 = self.vehicle.home
        r = 6378137.0
        north = math.radians(s["lat_deg"] - lat0) * r
        east = math.radians(s["lon_deg"] - lon0) * r * math.cos(math.radians(lat0))
        return north, east


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--connect", required=True, help="udpout:HOST:PORT of the gateway's vehicle side")
    ap.add_argument("--aircraft", default="c172x", choices=sorted(AIRCRAFT))
    ap.add_argument("--style", default="ardupilot", choices=["ardupilot", "px4"])
    ap.add_argument("--sensors", default="noisy", choices=["exact", "noisy"])
    ap.add_argument("--duration", type=float, default=60.0, help="seconds to fly")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--truth", help="write the truth CSV here")
    ap.add_argument("--ucav-state", default="on", choices=["on", "off"],
                    help="send the truth as UCAV_STATE (off: the gateway sees only the sensors)")
    args = ap.parse_args()

    uc.load_dialect()
    conn = uc.connect(args.connect, source_system=uc.VEHICLE_SYSID, source_component=1)
    bridge = Bridge(args, conn.mav)
    veh = bridge.vehicle
    uc.log(f"bridge: {args.aircraft} ({args.style}, {args.sensors}) at "
           f"{veh.home_altitude_m:.0f} m, JSBSim dt {veh.dt_s:.4f} s, to {args.connect}")
    truth = open(args.truth, "w", buffering=1) if args.truth else None
    if truth:
        truth.write("unix_s,altitude_m,climb_m_s,accel_m_s2\n")

    style_period = 0.1 if args.style == "ardupilot" else 0.02
    next_hb = next_truth = next_style = 0.0
    steps = 0
    # Pacing: how far behind the wall clock a step was computed (a loaded machine makes the
    # bridge catch up in bursts, and its telemetry leaves late and bunched).
    max_lag_s, late_steps = 0.0, 0
    s = veh.state()
    while veh.time_s < args.duration:
        # JSBSim runs at its own rate, kept on the wall clock: catch up, then sleep a little.
        wall = bridge.boot_s()
        while veh.time_s + veh.dt_s <= wall:
            s = veh.step()
            steps += 1
            if s["time_s"] >= PACING_FROM_S:
                lag_s = wall - s["time_s"]
                max_lag_s = max(max_lag_s, lag_s)
                late_steps += 1 if lag_s > PACING_LATE_S else 0
            if truth:
                truth.write(f"{bridge.boot_unix + s['time_s']:.6f},{s['altitude_m']:.4f},"
                            f"{s['climb_m_s']:.5f},{s['accel_m_s2']:.5f}\n")
            t = s["time_s"]
            if t >= next_hb:
                bridge.send_heartbeat(t)
                next_hb += 1.0
            if t >= next_truth and args.ucav_state == "on":
                bridge.send_truth(s)
                next_truth += 0.02
            if t >= next_style:
                bridge.send_style(s)
                next_style += style_period
        while True:
            msg = conn.recv_msg()
            if msg is None:
                break
            if msg.get_type() != "BAD_DATA":
                bridge.handle(msg)
        time.sleep(0.002)
    if truth:
        truth.close()
    final = veh.state()
    uc.result({"aircraft": args.aircraft, "style": args.style, "steps": steps,
               "sim_time_s": veh.time_s, "received": bridge.counts,
               "max_lag_s": max_lag_s, "late_steps": late_steps,
               "final_altitude_m": final["altitude_m"], "final_airspeed_m_s": final["airspeed_m_s"]})


if __name__ == "__main__":
    main()
