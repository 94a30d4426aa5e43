#!/usr/bin/env python3
"""MAVLink 2 signing through the gateway (started with --signing-passphrase): unsigned,
wrong-key and replayed acceleration commands must never become the vehicle's applied command
(UCAV_STATE.applied_accel_cmd_m_s2); correctly signed ones must.

    signing_check.py --url udpout:127.0.0.1:PORT --passphrase TEXT [--phase 1.5]

Phases, each `--phase` s of commands at 10 Hz: unsigned +5, wrong key +4, signed +2 (one of
its frames is kept), signed -1.5, then the kept +2 frame replayed byte for byte. The key is
SHA-256 of the passphrase, as MAVProxy derives it.
"""
import argparse
import hashlib
import time

import ucav_common as uc

# (name, a_yc, how it is sent)
PHASES = [
    ("unsigned", 5.0, "unsigned"),
    ("wrong_key", 4.0, "wrong_key"),
    ("signed", 2.0, "signed"),
    ("signed_second", -1.5, "signed"),
    ("replayed", 2.0, "replay"),
]
# Samples this soon after a phase starts still show the previous phase's command.
SETTLE_S = 0.4


def accel_message(mav, a_yc):
    return mav.set_position_target_local_ned_encode(
        0, uc.VEHICLE_SYSID, 1, uc.MAV_FRAME_LOCAL_NED, uc.ACCEL_ONLY_TYPE_MASK,
        0, 0, 0, 0, 0, 0, 0, 0, -a_yc, 0, 0,
    )


def signed_encoder(dialect, key, link_id):
    mav = dialect.MAVLink(None, srcSystem=255, srcComponent=190)
    mav.signing.secret_key = key
    mav.signing.link_id = link_id
    mav.signing.sign_outgoing = True
    mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
    return mav


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--url", required=True)
    ap.add_argument("--passphrase", required=True)
    ap.add_argument("--phase", type=float, default=1.5)
    args = ap.parse_args()
    dialect = uc.load_dialect()
    key = hashlib.sha256(args.passphrase.encode()).digest()
    conn = uc.connect(args.url)
    # Our own traffic (heartbeats, the good commands) is signed with the right key, or the
    # gateway would not even learn of us as a ground station.
    conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=lambda *_: True, link_id=0)
    if uc.wait_vehicle_heartbeat(conn, 10.0) is None:
        uc.fail("no vehicle HEARTBEAT through a signing gateway")
    unsigned = dialect.MAVLink(None, srcSystem=255, srcComponent=190)
    wrong = signed_encoder(dialect, hashlib.sha256(b"not the passphrase").digest(), link_id=0)
    kept_frame = None
    applied_by_phase = {}
    start = time.monotonic()
    for name, a_yc, how in PHASES:
        phase_start = time.monotonic()
        next_cmd = next_hb = phase_start
        samples = []
        while time.monotonic() - phase_start < args.phase:
            now = time.monotonic()
            if now >= next_cmd:
                if how == "unsigned":
                    conn.write(accel_message(unsigned, a_yc).pack(unsigned))
                elif how == "wrong_key":
                    conn.write(accel_message(wrong, a_yc).pack(wrong))
                elif how == "signed":
                    frame = accel_message(conn.mav, a_yc).pack(conn.mav)
                    conn.write(frame)
                    if kept_frame is None:
                        kept_frame = frame
                else:
                    conn.write(kept_frame)
                next_cmd += 0.1
            if now >= next_hb:
                uc.send_gcs_heartbeat(conn)
                next_hb += 1.0
            msg = conn.recv_match(type="UCAV_STATE", blocking=True, timeout=0.01)
            if msg is not None and time.monotonic() - phase_start >= SETTLE_S:
                samples.append(msg.applied_accel_cmd_m_s2)
        applied_by_phase[name] = {
            "sent_m_s2": a_yc,
            "samples": len(samples),
            "min": min(samples, default=None),
            "max": max(samples, default=None),
            "last": samples[-1] if samples else None,
            "near_sent_fraction": (
                sum(abs(s - a_yc) < 0.25 for s in samples) / len(samples) if samples else 0.0
            ),
        }
        uc.log(name, applied_by_phase[name])
    uc.result({
        "phases": applied_by_phase,
        "elapsed_s": time.monotonic() - start,
        "received_signed": conn.mav.signing.goodsig_count,
        "received_bad_signature": conn.mav.signing.badsig_count,
        "received_unsigned": conn.mav.signing.unsigned_count,
    })


if __name__ == "__main__":
    main()
