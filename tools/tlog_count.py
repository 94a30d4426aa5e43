#!/usr/bin/env python3
"""Count what pymavlink reads in a tlog, the reference for ucavlink's tlog reader.

Usage: tlog_count.py LOG.tlog [--dialect ardupilotmega]
Prints one JSON object: messages by type (BAD_DATA excluded), the number of good messages,
BAD_DATA messages and the bytes they hold split by reason ("Bad prefix" = noise before a start
byte, "crc" = complete frames with a bad CRC, "other"), the first and last good timestamps,
and the sysids/compids seen. It reads the log exactly as `mavutil.mavlink_connection(LOG)`
does (robust parsing, the default for logs), so the figures are pymavlink's own.
"""
import argparse
import collections
import json
import os

os.environ.setdefault("MAVLINK20", "1")  # v2-capable parser; v1 frames parse the same
from pymavlink import mavutil  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("log")
    ap.add_argument("--dialect", default="ardupilotmega")
    args = ap.parse_args()
    conn = mavutil.mavlink_connection(args.log, dialect=args.dialect, robust_parsing=True)
    counts = collections.Counter()
    bad = collections.Counter()
    bad_bytes = collections.Counter()
    systems = set()
    first = last = None
    while True:
        msg = conn.recv_msg()
        if msg is None:
            break
        kind = msg.get_type()
        if kind == "BAD_DATA":
            reason = msg.reason
            key = "prefix" if reason == "Bad prefix" else "crc" if "CRC" in reason else "other"
            bad[key] += 1
            bad_bytes[key] += len(msg.data)
            continue
        counts[kind] += 1
        systems.add((msg.get_srcSystem(), msg.get_srcComponent()))
        t = getattr(msg, "_timestamp", None)
        if t is not None:
            first = t if first is None else first
            last = t
    print(json.dumps({
        "messages": sum(counts.values()),
        "by_type": dict(sorted(counts.items())),
        "bad_data": dict(bad),
        "bad_data_bytes": dict(bad_bytes),
        "first_timestamp_s": first,
        "last_timestamp_s": last,
        "systems": sorted(systems),
        "file_bytes": os.path.getsize(args.log),
    }, indent=1))


if __name__ == "__main__":
    main()
