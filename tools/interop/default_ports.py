#!/usr/bin/env python3
"""The gateway's default endpoints, as a ground station meets them with no configuration: the
vehicle appears on udpin:0.0.0.0:14550 (where QGroundControl and mavutil listen), and a client
sending to 127.0.0.1:14551 is served too. Run it where those ports are private (the Rust test
runs gateway and script inside `unshare -n`).

    default_ports.py --ready-file FILE [--seconds 3]
"""
import argparse
import os
import time

import ucav_common as uc


def count_telemetry(conn, seconds, heartbeat):
    counts = {}
    end = time.monotonic() + seconds
    next_hb = 0.0
    while time.monotonic() < end:
        if heartbeat and time.monotonic() >= next_hb:
            uc.send_gcs_heartbeat(conn)
            next_hb = time.monotonic() + 0.5
        msg = conn.recv_match(blocking=True, timeout=0.05)
        if msg is not None and msg.get_srcSystem() == uc.VEHICLE_SYSID:
            counts[msg.get_type()] = counts.get(msg.get_type(), 0) + 1
    return counts


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--ready-file", required=True)
    ap.add_argument("--seconds", type=float, default=3.0)
    args = ap.parse_args()
    uc.load_dialect()
    deadline = time.monotonic() + 20
    while not os.path.exists(args.ready_file):
        if time.monotonic() > deadline:
            uc.fail("the gateway wrote no ready file")
        time.sleep(0.05)
    listener = uc.connect("udpin:0.0.0.0:14550")
    started = time.monotonic()
    first = listener.recv_match(type="HEARTBEAT", blocking=True, timeout=10)
    heartbeat_s = time.monotonic() - started if first is not None else None
    on_14550 = count_telemetry(listener, args.seconds, heartbeat=False)
    client = uc.connect("udpout:127.0.0.1:14551")
    on_14551 = count_telemetry(client, args.seconds, heartbeat=True)
    uc.result({"heartbeat_on_14550_s": heartbeat_s, "on_14550": on_14550, "on_14551": on_14551})


if __name__ == "__main__":
    main()
