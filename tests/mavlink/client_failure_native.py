"""Failure injection through the native MAVSDK binding's failure plugin; prints one JSON line.

Run as a subprocess by test_px4_manual_clients.py: ``python client_failure_native.py PORT``.
"""

from __future__ import annotations

import json
import sys

from mavsdk.plugins.action import Action
from mavsdk.plugins.failure import Failure, FailureError, FailureType, FailureUnit
from mavsdk.plugins.param import Param
from mavsdk.plugins.telemetry import Telemetry
from native_client import first_autopilot, until


def inject(fail: Failure, unit: FailureUnit, ftype: FailureType, instance: int = 0) -> str:
    try:
        fail.inject(unit, ftype, instance)
    except FailureError as exc:
        return str(exc.result.name)
    return "SUCCESS"


def main() -> None:
    port = int(sys.argv[1])
    out: dict[str, object] = {}
    m, s = first_autopilot(port, 10.0)
    tel, act, par = Telemetry(s), Action(s), Param(s)
    until(lambda: tel.health().is_armable, 10, "armable")
    par.set_param_int("SYS_FAILURE_EN", 1)
    fail = Failure(s)  # it reads SYS_FAILURE_EN when created (a later PARAM_SET does not reach it)
    out["battery"] = inject(fail, FailureUnit.SYSTEM_BATTERY, FailureType.OFF)
    act.arm()
    act.takeoff()
    until(lambda: tel.position_velocity_ned().position.down_m < -2.0, 15, "takeoff")
    out["gps_off"] = inject(fail, FailureUnit.SENSOR_GPS, FailureType.OFF)
    until(lambda: not tel.health().is_global_position_ok, 5, "global position lost")
    out["fix"] = tel.gps_info().fix_type.name
    out["mode"] = until(lambda: (lambda f: f if "LAND" in f.name else None)(tel.flight_mode()), 15, "Land").name
    out["gps_ok"] = inject(fail, FailureUnit.SENSOR_GPS, FailureType.OK)
    until(lambda: tel.health().is_global_position_ok, 5, "global position back")
    print(json.dumps(out), flush=True)
    m.destroy()


if __name__ == "__main__":
    main()
