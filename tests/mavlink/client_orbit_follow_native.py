"""DO_ORBIT and follow-me with the native MAVSDK binding (mavsdk 4.x); prints one JSON line of observations.

Run as a subprocess by test_px4_orbit_follow_clients.py: ``python client_orbit_follow_native.py PORT SIM_SPEED``.
The flows are those of MAVSDK-Python's do_orbit and follow_me examples: take off, orbit a point 12 m north at
10 m height, then follow a target walking east, stop, land.
"""

from __future__ import annotations

import json
import math
import sys
import time

from mavsdk.plugins.action import Action, OrbitYawBehavior
from mavsdk.plugins.follow_me import Config, FollowMe, TargetLocation
from mavsdk.plugins.telemetry import Telemetry
from native_client import first_autopilot, until

from flycam_sitl.testing.waiting import PATIENCE

M_PER_DEG = 111_195.0



def main() -> None:
    port, speed = int(sys.argv[1]), float(sys.argv[2])
    out: dict[str, object] = {}
    m, s = first_autopilot(port, 10.0)
    tel, act, fm = Telemetry(s), Action(s), FollowMe(s)
    until(lambda: (lambda h: h.is_global_position_ok and h.is_home_position_ok and h.is_armable)(tel.health()), 10,
          "health")
    home = tel.home()
    lat0, lon0, alt0 = home.latitude_deg, home.longitude_deg, home.absolute_altitude_m
    fm.set_config(Config(8.0, 5.0, 0.1, Config.FollowAltitudeMode.CONSTANT, 5.0, 180.0))
    out["config"] = [fm.get_config().follow_height_m, fm.get_config().follow_distance_m]
    act.arm()
    act.takeoff()
    until(lambda: tel.position_velocity_ned().position.down_m < -2.3, 20, "takeoff")
    act.do_orbit(6.0, 2.0, OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER, lat0 + 12.0 / M_PER_DEG, lon0, alt0 + 10.0)

    def on_circle() -> bool:
        p = tel.position_velocity_ned().position
        return abs(math.hypot(p.north_m - 12.0, p.east_m) - 6.0) < 0.7 and abs(p.down_m + 10.0) < 0.5

    until(on_circle, 40, "on the circle")
    radii, speeds = [], []
    for _ in range(40):
        pv = tel.position_velocity_ned()
        radii.append(math.hypot(pv.position.north_m - 12.0, pv.position.east_m))
        speeds.append(math.hypot(pv.velocity.north_m_s, pv.velocity.east_m_s))
        time.sleep(0.1)
    out["orbit_radius"] = [min(radii), max(radii)]
    out["orbit_speed"] = sum(speeds) / len(speeds)
    out["orbit_mode"] = tel.flight_mode().name
    fm.start()
    out["follow_active"] = until(fm.is_active, 5, "follow active")
    def sim_s() -> float:  # the vehicle's clock (ATTITUDE_QUATERNION's time_boot_ms), whatever the load
        return tel.attitude_euler().timestamp_us * 1e-6

    t0, e = sim_s(), 0.0
    deadline = time.monotonic() + PATIENCE * 6.0 / speed
    while e < 6.0 and time.monotonic() < deadline:  # a target walking east at 1 m/s of sim time, 10 m north, 6 s
        e = sim_s() - t0
        fm.set_target_location(TargetLocation(lat0 + 10.0 / M_PER_DEG,
                                              lon0 + e / (M_PER_DEG * math.cos(math.radians(lat0))),
                                              alt0, 1e-3, 1.0, 0.0))  # fmt: skip
        time.sleep(0.1 / speed)
    pv = tel.position_velocity_ned()
    out["follow_target_east"] = e
    out["follow_position"] = [pv.position.north_m, pv.position.east_m, pv.position.down_m]
    out["follow_mode"] = tel.flight_mode().name
    fm.stop()
    act.land()
    until(lambda: not tel.armed(), 60, "landed and disarmed")
    out["final_down"] = tel.position_velocity_ned().position.down_m
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
