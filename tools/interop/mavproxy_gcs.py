#!/usr/bin/env python3
"""MAVProxy (from PyPI) as a ground station on the gateway: runs `mavproxy.py --daemon` for a
few seconds, then reports what it printed (vehicle detected, parameters received) and what its
own telemetry log holds (heartbeats, mode, positions, parameters).

    mavproxy_gcs.py --master udpout:127.0.0.1:PORT --workdir DIR [--seconds 10]
"""
import argparse
import os
import re
import signal
import subprocess
import sys
import time

import ucav_common as uc


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--master", required=True)
    ap.add_argument("--workdir", required=True)
    ap.add_argument("--seconds", type=float, default=10.0)
    args = ap.parse_args()
    os.makedirs(args.workdir, exist_ok=True)
    mavproxy = os.path.join(os.path.dirname(sys.executable), "mavproxy.py")
    cmd = [
        sys.executable, mavproxy, f"--master={args.master}", "--daemon", "--non-interactive",
        f"--state-basedir={args.workdir}", "--source-system=250",
        # Headless modules only: the default list also loads GUI and map helpers.
        "--default-modules=link,signing,log,param,mode,cmdlong,arm,misc",
    ]
    uc.log("running:", " ".join(cmd))
    stdout_path = os.path.join(args.workdir, "mavproxy.out")
    with open(stdout_path, "wb") as out:
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                                cwd=args.workdir, start_new_session=True)
        deadline = time.monotonic() + args.seconds
        while time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)
        exited_early = proc.poll() is not None
        if not exited_early:
            os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
    text = open(stdout_path, encoding="utf-8", errors="replace").read()
    uc.log(text[-2000:])
    detected = re.search(r"Detected vehicle (\d+):(\d+)", text)
    params = re.findall(r"Received (\d+) parameters", text)

    # MAVProxy's own telemetry log: what the ground station received, as it decoded it.
    uc.load_dialect()
    from pymavlink import mavutil

    tlog = None
    for root, _dirs, files in os.walk(args.workdir):
        if "mav.tlog" in files:
            tlog = os.path.join(root, "mav.tlog")
    counts, modes, altitudes, param_ids = {}, set(), [], set()
    if tlog:
        log = mavutil.mavlink_connection(tlog, dialect="ucav")
        while True:
            msg = log.recv_match()
            if msg is None:
                break
            kind = msg.get_type()
            if msg.get_srcSystem() != uc.VEHICLE_SYSID:
                continue
            counts[kind] = counts.get(kind, 0) + 1
            if kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
                modes.add(mavutil.mode_string_v10(msg))
            elif kind == "GLOBAL_POSITION_INT":
                altitudes.append(msg.alt / 1000.0)
            elif kind == "PARAM_VALUE":
                param_ids.add(msg.param_id)
    uc.result({
        "exited_early": exited_early,
        "returncode": proc.returncode,
        "detected_vehicle": [int(detected.group(1)), int(detected.group(2))] if detected else None,
        "received_parameters_line": int(params[-1]) if params else None,
        "tlog": tlog,
        "tlog_counts": counts,
        "modes": sorted(modes),
        "altitude_first_m": altitudes[0] if altitudes else None,
        "altitude_last_m": altitudes[-1] if altitudes else None,
        "distinct_params": len(param_ids),
    })


if __name__ == "__main__":
    main()
