"""Fly one vehicle with sticks through the native MAVSDK binding's manual_control plugin; prints one JSON line.

Run as a subprocess by test_px4_manual_clients.py: ``python client_manual_native.py PORT``.
"""

from __future__ import annotations

import json
import sys
import time

from mavsdk.plugins.action import Action
from mavsdk.plugins.manual_control import ManualControl
from mavsdk.plugins.telemetry import Telemetry
from native_client import first_autopilot

from flycam_sitl.testing.waiting import PATIENCE


def sticks_until(mc: ManualControl, sticks: tuple[float, float, float, float], pred, timeout: float, what: str):  # type: ignore[no-untyped-def]
    """Send the sticks at 20 Hz until pred() is true; exit after ``timeout`` stretched by the suite's PATIENCE."""
    deadline = time.monotonic() + PATIENCE * timeout
    while time.monotonic() < deadline:
        mc.set_manual_control_input(*sticks)
        r = pred()
        if r:
            return r
        time.sleep(0.05)
    raise SystemExit(f"timeout: {what}")


def main() -> None:
    port = int(sys.argv[1])
    out: dict[str, object] = {}
    m, s = first_autopilot(port, 10.0)
    tel, act, mc = Telemetry(s), Action(s), ManualControl(s)
    centre = (0.0, 0.0, 0.5, 0.0)
    sticks_until(mc, centre, lambda: tel.health().is_armable, 10, "armable")
    act.arm()
    act.takeoff()
    sticks_until(mc, centre, lambda: tel.position_velocity_ned().position.down_m < -2.0, 15, "takeoff")
    mc.start_position_control()
    out["posctl"] = sticks_until(mc, centre, lambda: (lambda f: f if "POSCTL" in f.name else None)(
        tel.flight_mode()), 5, "POSCTL").name
    alt = tel.position_velocity_ned().position.down_m
    out["north"] = sticks_until(mc, (1.0, 0.0, 0.5, 0.0), lambda: (lambda v: v if v > 6.0 else None)(
        tel.position_velocity_ned().velocity.north_m_s), 15, "forward")
    out["alt_change"] = tel.position_velocity_ned().position.down_m - alt
    mc.start_altitude_control()
    out["altctl"] = sticks_until(mc, centre, lambda: (lambda f: f if "ALTCTL" in f.name else None)(
        tel.flight_mode()), 5, "ALTCTL").name
    print(json.dumps(out), flush=True)
    m.destroy()


if __name__ == "__main__":
    main()
