"""Arm one vehicle and take it off with the native MAVSDK binding (mavsdk 4.x); prints one JSON line.

Run as a subprocess by test_sitl_blocks.py: ``python client_native_takeoff.py PORT`` (a light flight for a big,
slow fleet: every wait is generous, none is a timing assertion).
"""

from __future__ import annotations

import json
import sys

from mavsdk.plugins.action import Action
from mavsdk.plugins.telemetry import Telemetry
from native_client import first_autopilot, until


def main() -> None:
    port = int(sys.argv[1])
    m, s = first_autopilot(port, 120.0)
    out: dict[str, object] = {"sysid": s.get_system_id()}
    tel, act = Telemetry(s), Action(s)
    until(lambda: (lambda h: h.is_global_position_ok and h.is_home_position_ok and h.is_armable)(tel.health()), 60,
          "health")  # fmt: skip
    act.set_takeoff_altitude(2.5)
    act.arm()
    until(tel.armed, 30, "armed")
    out["armed"] = True
    act.takeoff()
    until(lambda: tel.position_velocity_ned().position.down_m < -2.0, 90, "takeoff")
    out["down"] = tel.position_velocity_ned().position.down_m
    out["in_air"] = tel.in_air()
    print(json.dumps(out), flush=True)
    m.destroy()


if __name__ == "__main__":
    main()
