"""Fly one vehicle with the native MAVSDK binding (mavsdk 4.x); prints one JSON line of observations.

Run as a subprocess by test_sitl_clients.py: ``python client_native_mavsdk.py PORT``.
"""

from __future__ import annotations

import json
import math
import sys

from mavsdk.plugins.action import Action
from mavsdk.plugins.offboard import Offboard, PositionNedYaw, VelocityNedYaw
from mavsdk.plugins.telemetry import Telemetry
from native_client import first_autopilot, until


def main() -> None:
    port = int(sys.argv[1])
    out: dict[str, object] = {}
    m, s = first_autopilot(port, 10.0)
    out["sysid"] = s.get_system_id()
    tel, act, off = Telemetry(s), Action(s), Offboard(s)
    h = until(lambda: (lambda h: h if h.is_global_position_ok and h.is_home_position_ok and h.is_armable else None)(
        tel.health()), 10, "health")
    out["health"] = [h.is_gyrometer_calibration_ok, h.is_accelerometer_calibration_ok,
                     h.is_magnetometer_calibration_ok, h.is_local_position_ok]
    act.set_takeoff_altitude(3.0)
    out["takeoff_altitude"] = act.get_takeoff_altitude()
    act.arm()
    until(tel.armed, 5, "armed")
    act.takeoff()
    until(lambda: tel.position_velocity_ned().position.down_m < -2.8, 15, "takeoff")
    until(lambda: tel.in_air(), 5, "in air")
    b = until(lambda: (lambda b: b if b.current_battery_a > 1.0 else None)(tel.battery()), 10, "battery in the air")
    out["battery"] = [b.voltage_v, b.remaining_percent, b.current_battery_a]
    off.set_position_ned(PositionNedYaw(3.0, 2.0, -4.0, 90.0))
    off.start()

    def at_target() -> bool:
        p = tel.position_velocity_ned().position
        return math.dist((p.north_m, p.east_m, p.down_m), (3.0, 2.0, -4.0)) < 0.15

    until(at_target, 15, "offboard position")
    until(lambda: abs(tel.attitude_euler().yaw_deg - 90.0) < 3.0, 10, "yaw 90")
    out["offboard_mode"] = (until(lambda: (lambda f: f if "OFFBOARD" in f.name else None)(tel.flight_mode()), 5,
                                     "offboard mode")).name
    off.set_velocity_ned(VelocityNedYaw(0.0, 1.0, 0.0, 90.0))
    until(lambda: abs(tel.position_velocity_ned().velocity.east_m_s - 1.0) < 0.05, 10, "velocity")
    out["velocity_east"] = tel.position_velocity_ned().velocity.east_m_s
    off.stop()
    out["after_stop"] = (until(lambda: (lambda f: f if "HOLD" in f.name else None)(tel.flight_mode()), 5, "hold")).name
    act.land()
    until(lambda: not tel.armed(), 30, "disarm after landing")
    p = tel.position_velocity_ned().position
    out["final_down"] = p.down_m
    out["landed_state"] = tel.landed_state().name
    print(json.dumps(out), flush=True)
    m.destroy()


if __name__ == "__main__":
    main()
