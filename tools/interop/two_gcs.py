#!/usr/bin/env python3
"""Two ground stations on one gateway endpoint at once: both must receive telemetry; then one
goes away (its socket closes) and the other must go on receiving at the same rate.

    two_gcs.py --url udpout:127.0.0.1:PORT [--phase 3]
"""
import argparse
import select
import time

import ucav_common as uc


def pump(conns, seconds, counts, gaps):
    """Receives on every open connection for `seconds`, heartbeating each once a second;
    counts GLOBAL_POSITION_INT per connection and the longest silence between two of them."""
    end = time.monotonic() + seconds
    last = {}
    next_hb = 0.0
    while time.monotonic() < end:
        if time.monotonic() >= next_hb:
            for c in conns.values():
                uc.send_gcs_heartbeat(c)
            next_hb = time.monotonic() + 1.0
        ready, _, _ = select.select([c.port for c in conns.values()], [], [], 0.02)
        for name, c in conns.items():
            if c.port not in ready:
                continue
            while True:
                msg = c.recv_match(blocking=False)
                if msg is None:
                    break
                if msg.get_type() == "GLOBAL_POSITION_INT" and msg.get_srcSystem() == uc.VEHICLE_SYSID:
                    counts[name] = counts.get(name, 0) + 1
                    now = time.monotonic()
                    if name in last:
                        gaps[name] = max(gaps.get(name, 0.0), now - last[name])
                    last[name] = now


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--url", required=True)
    ap.add_argument("--phase", type=float, default=3.0)
    args = ap.parse_args()
    uc.load_dialect()
    conns = {"a": uc.connect(args.url, source_system=250), "b": uc.connect(args.url, source_system=251)}
    for name, c in conns.items():
        if uc.wait_vehicle_heartbeat(c, 10.0) is None:
            uc.fail(f"ground station {name} saw no vehicle HEARTBEAT")
    both, both_gaps = {}, {}
    pump(conns, args.phase, both, both_gaps)
    conns["b"].close()
    del conns["b"]
    after, after_gaps = {}, {}
    pump(conns, args.phase, after, after_gaps)
    rates = {
        "both_a_hz": both.get("a", 0) / args.phase,
        "both_b_hz": both.get("b", 0) / args.phase,
        "alone_a_hz": after.get("a", 0) / args.phase,
        "both_max_gap_s": max(both_gaps.values(), default=None),
        "alone_a_max_gap_s": after_gaps.get("a"),
    }
    uc.log("GLOBAL_POSITION_INT rates:", rates)
    uc.result(rates)


if __name__ == "__main__":
    main()
