#!/usr/bin/env python3
"""A pymavlink ground station in front of a formation (`gateway --count N`): which vehicles it
detects by HEARTBEAT (sysid, compid 1), how many of each it hears, and whether a request
addressed to one vehicle is answered by that vehicle only.

    formation_gcs.py --url udpout:127.0.0.1:PORT --count 50 [--listen 15] [--ask 17]
"""
import argparse
import time

import ucav_common as uc


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--url", required=True)
    ap.add_argument("--count", type=int, required=True, help="vehicles expected (sysids 1..N)")
    ap.add_argument("--listen", type=float, default=15.0, help="longest time to listen, s")
    ap.add_argument("--ask", type=int, default=0, help="sysid to send PARAM_REQUEST_READ to")
    args = ap.parse_args()
    uc.load_dialect()
    conn = uc.connect(args.url)
    expected = set(range(1, args.count + 1))
    heartbeats = {}
    first_heard_s = {}
    predictions = {}
    any_message = {}
    param_answers = {}
    start = time.monotonic()
    next_hb = start
    asked_at = None
    while time.monotonic() - start < args.listen:
        now = time.monotonic()
        if now >= next_hb:
            uc.send_gcs_heartbeat(conn)
            next_hb = now + 1.0
        # Ask one vehicle, by target_system, once every vehicle has been heard.
        if args.ask and asked_at is None and expected <= set(heartbeats):
            conn.mav.param_request_read_send(args.ask, 1, b"CMD_TIMEOUT_S", -1)
            asked_at = now
        msg = conn.recv_match(blocking=True, timeout=0.05)
        if msg is None:
            continue
        sysid, compid, kind = msg.get_srcSystem(), msg.get_srcComponent(), msg.get_type()
        any_message[sysid] = any_message.get(sysid, 0) + 1
        if kind == "HEARTBEAT" and compid == 1:
            heartbeats[sysid] = heartbeats.get(sysid, 0) + 1
            first_heard_s.setdefault(sysid, now - start)
        elif kind == "UCAV_PREDICTION" and compid == uc.GATEWAY_COMPID:
            predictions[sysid] = predictions.get(sysid, 0) + 1
        elif kind == "PARAM_VALUE":
            param_answers[sysid] = param_answers.get(sysid, 0) + 1
        # Done once everyone is heard and the asked vehicle had 2 s to answer.
        if expected <= set(heartbeats) and (not args.ask or (asked_at and now - asked_at > 2.0)):
            break
    uc.log(f"heard {len(heartbeats)} vehicles by HEARTBEAT in {time.monotonic() - start:.1f} s")
    uc.result({
        "heartbeat_sysids": sorted(heartbeats),
        "missing_sysids": sorted(expected - set(heartbeats)),
        "prediction_sysids": sorted(predictions),
        "message_sysids": sorted(any_message),
        "param_answer_sysids": sorted(param_answers),
        "last_first_heard_s": max(first_heard_s.values(), default=None),
        "messages": sum(any_message.values()),
        "listened_s": time.monotonic() - start,
    })


if __name__ == "__main__":
    main()
