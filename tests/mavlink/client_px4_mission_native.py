"""MAVSDK's mission and mission_raw flows with the native binding (mavsdk 4.x); prints one JSON line.

Run as a subprocess by test_px4_mission_clients.py: ``python client_px4_mission_native.py PORT``. The flow is the
one of MAVSDK-Python's mission example: upload, arm, start, progress, pause, resume, finish, download, RTL after,
then clear; then the same with mission_raw items.
"""

from __future__ import annotations

import json
import math
import sys
import time

from mavsdk.plugins.action import Action
from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan
from mavsdk.plugins.mission_raw import MissionItem as RawItem
from mavsdk.plugins.mission_raw import MissionRaw
from mavsdk.plugins.telemetry import Telemetry
from mission_geo import M_PER_DEG, mission_item
from native_client import first_autopilot, until


def item(lat0: float, lon0: float, north: float, east: float, alt: float) -> MissionItem:
    return mission_item(MissionItem, lat0, lon0, north, east, alt)  # type: ignore[no-any-return]


def main() -> None:
    port = int(sys.argv[1])
    out: dict[str, object] = {}
    m, s = first_autopilot(port, 10.0)
    tel, act, mis, raw = Telemetry(s), Action(s), Mission(s), MissionRaw(s)
    until(lambda: (lambda h: h.is_global_position_ok and h.is_home_position_ok and h.is_armable)(tel.health()), 10,
          "health")
    home = tel.home()
    lat0, lon0 = home.latitude_deg, home.longitude_deg
    plan = MissionPlan([item(lat0, lon0, 12.0, 0.0, 5.0), item(lat0, lon0, 12.0, 12.0, 5.0),
                        item(lat0, lon0, 0.0, 12.0, 5.0)])
    act.set_return_to_launch_altitude(8.0)
    mis.set_return_to_launch_after_mission(True)
    mis.upload_mission(plan)
    out["downloaded"] = len(mis.download_mission().mission_items)
    act.arm()
    mis.start_mission()
    until(lambda: mis.mission_progress().current >= 1, 40, "item 1")
    mis.pause_mission()
    out["paused_mode"] = until(lambda: (lambda f: f.name if "HOLD" in f.name else None)(tel.flight_mode()), 5, "hold")
    time.sleep(1.0)
    mis.start_mission()
    until(lambda: mis.is_mission_finished(), 90, "mission finished")
    p = mis.mission_progress()
    out["progress"] = [p.current, p.total]
    until(lambda: not tel.armed(), 90, "RTL after the mission lands")
    pos = tel.position_velocity_ned().position
    out["final_home_distance"] = math.hypot(pos.north_m, pos.east_m)
    mis.clear_mission()
    out["after_clear"] = len(mis.download_mission().mission_items)
    # mission_raw: a takeoff, one waypoint and a land, as MISSION_ITEM_INT fields
    x0, y0 = int(lat0 * 1e7), int(lon0 * 1e7)
    y1 = int((lon0 + 8.0 / (M_PER_DEG * math.cos(math.radians(lat0)))) * 1e7)
    items = [RawItem(0, 6, 22, 1, 1, 0.0, 0.0, 0.0, math.nan, x0, y0, 4.0, 0),
             RawItem(1, 6, 16, 0, 1, 0.0, 1.0, 0.0, math.nan, x0, y1, 4.0, 0),
             RawItem(2, 6, 21, 0, 1, 0.0, 0.0, 0.0, math.nan, x0, y1, 0.0, 0)]
    raw.upload_mission(items)
    out["raw_downloaded"] = [i.command for i in raw.download_mission()]
    act.arm()
    raw.start_mission()
    until(lambda: raw.mission_progress().current >= 2, 60, "raw item 2")
    until(lambda: not tel.armed(), 60, "landed by the raw mission")
    pos = tel.position_velocity_ned().position
    out["raw_final"] = [pos.north_m, pos.east_m, pos.down_m]
    print(json.dumps(out), flush=True)
    m.destroy()


if __name__ == "__main__":
    main()
