#!/usr/bin/env python3
"""MAVSDK (the PyPI 4.x wheel, MAVSDK in-process through its bundled libcmavsdk) as a ground
station: discovers the vehicle through the gateway and reads its position telemetry.

    mavsdk_telemetry.py --url udpout://127.0.0.1:PORT [--seconds 4]
"""
import argparse
import math
import threading
import time

import ucav_common as uc


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--url", required=True)
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--discover-timeout", type=float, default=10.0)
    args = ap.parse_args()

    import mavsdk
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.telemetry import Telemetry

    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    uc.log(f"MAVSDK {sdk.version()} (python package {mavsdk.__version__}), connecting {args.url}")
    connection = sdk.add_any_connection(args.url)
    if connection != mavsdk.ConnectionResult.SUCCESS:
        uc.fail(f"add_any_connection({args.url}) returned {connection}")
    start = time.monotonic()
    system = sdk.first_autopilot(timeout_s=args.discover_timeout)
    if system is None:
        uc.fail(f"MAVSDK discovered no autopilot within {args.discover_timeout} s")
    discovered_s = time.monotonic() - start
    telemetry = Telemetry(system)
    lock = threading.Lock()
    positions = []

    def on_position(p, _user_data):
        with lock:
            positions.append((time.monotonic(), p.absolute_altitude_m, p.relative_altitude_m))

    handle = telemetry.subscribe_position(on_position)
    time.sleep(args.seconds)
    polled = telemetry.position()
    telemetry.unsubscribe_position(handle)
    with lock:
        got = list(positions)
    altitudes = [a for _, a, _ in got if math.isfinite(a)]
    rate = len(got) / args.seconds
    uc.log(f"{len(got)} position updates ({rate:.1f}/s), altitude {altitudes[-1] if altitudes else 'none'} m")
    out = {
        "mavsdk_version": sdk.version(),
        "discovered_s": discovered_s,
        "system_id": system.get_system_id(),
        "autopilot_type": getattr(system.autopilot_type(), "name", str(system.autopilot_type())),
        "vehicle_type": getattr(system.vehicle_type(), "name", str(system.vehicle_type())),
        "is_connected": system.is_connected(),
        "position_updates": len(got),
        "position_rate_hz": rate,
        "altitude_first_m": altitudes[0] if altitudes else None,
        "altitude_last_m": altitudes[-1] if altitudes else None,
        "altitude_min_m": min(altitudes, default=None),
        "altitude_max_m": max(altitudes, default=None),
        "polled_absolute_altitude_m": polled.absolute_altitude_m,
    }
    uc.result(out)
    # Tear MAVSDK down before the interpreter does (its threads call back into Python).
    telemetry.destroy()
    system.destroy()
    sdk.destroy()


if __name__ == "__main__":
    main()
