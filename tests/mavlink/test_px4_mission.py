"""Missions flown as PX4 flies them (AUTO.MISSION), driven with pymavlink over real UDP."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink
from sitl_gcs import MockGCS

from flycam_sitl.adapters.mavlink.geo import offset_to_latlon

HOLD, MISSION, RTL = 0x3040000, 0x4040000, 0x5040000
REL = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def item(v: Any, seq: int, cmd: int, north: float = 0.0, east: float = 0.0, alt: float = 0.0,
         p: tuple[float, float, float, float] = (0.0, 0.0, 0.0, math.nan), here: bool = False) -> Any:  # fmt: skip
    """A MISSION_ITEM_INT at north/east metres from vehicle v's home (its spawn point); here = lat/lon 0."""
    f = v.local_frame
    lat, lon = offset_to_latlon(f.lat0, f.lon0, f.north0 + north, f.east0 + east)
    x, y = (0, 0) if here else (int(round(lat * 1e7)), int(round(lon * 1e7)))
    return mavlink.MAVLink_mission_item_int_message(v.sysid, 1, seq, REL, cmd, 0, 1, *p, x, y, alt, 0)


def upload(gcs: MockGCS, sysid: int, items: list[Any]) -> None:
    """Upload a mission; MISSION_ACK ACCEPTED."""
    assert gcs.upload_items(sysid, items) == mavlink.MAV_MISSION_ACCEPTED


def reached(gcs: MockGCS) -> list[int]:
    with gcs._lock:
        return [m.seq for m in gcs.messages if m.get_type() == "MISSION_ITEM_REACHED"]


@pytest.mark.slow
def test_mission_takeoff_waypoints_speed_jump_land(make_fleet) -> None:
    fleet, gcs, _ = make_fleet(1, speed=4.0)
    gcs.wait_heartbeat(1)
    v = fleet.vehicles[0]
    wp = mavlink.MAV_CMD_NAV_WAYPOINT
    items = [
        item(v, 0, mavlink.MAV_CMD_NAV_TAKEOFF, alt=5.0, here=True),
        item(v, 1, wp, 8.0, 0.0, 5.0, (1.0, 1.0, 0.0, 90.0)),  # hold 1 s, radius 1 m, yaw 90 deg
        item(v, 2, mavlink.MAV_CMD_DO_CHANGE_SPEED, p=(1.0, 3.0, -1.0, 0.0), here=True),
        item(v, 3, wp, 8.0, 8.0, 6.0),
        item(v, 4, mavlink.MAV_CMD_DO_JUMP, p=(1.0, 1.0, 0.0, 0.0), here=True),  # back to 1, once
        item(v, 5, mavlink.MAV_CMD_NAV_LAND, 0.0, 0.0, 0.0),
    ]
    assert gcs.command(1, mavlink.MAV_CMD_MISSION_START, 0, 0) == 2  # no mission yet: DENIED
    upload(gcs, 1, items)
    gcs.keep |= {"MISSION_ITEM_REACHED", "MISSION_CURRENT"}
    gcs.wait(lambda: gcs.get(1, "MISSION_CURRENT") and gcs.get(1, "MISSION_CURRENT").total == 6, 3, "current")
    assert gcs.get(1, "MISSION_CURRENT").mission_state == mavlink.MISSION_STATE_NOT_STARTED
    assert gcs.command(1, mavlink.MAV_CMD_MISSION_START, 0, 0) == 0
    gcs.wait_mode(1, MISSION)  # in the next 1 Hz HEARTBEAT
    assert gcs.arm(1) == 0  # armed in AUTO.MISSION: the mission starts
    gcs.wait(lambda: reached(gcs)[:1] == [0], 20, "takeoff item reached")
    gcs.wait(lambda: 1 in reached(gcs), 20, "waypoint 1")
    gcs.wait(lambda: abs(fleet.arrays.yaw(0) - math.pi / 2) < 0.1, 5, "yaw 90 deg (param4) at waypoint 1")
    gcs.wait(lambda: gcs.get(1, "MISSION_CURRENT").mission_state == mavlink.MISSION_STATE_ACTIVE, 3, "active")
    # DO_CHANGE_SPEED 3 m/s on the way to waypoint 3
    gcs.wait(lambda: gcs.get(1, "MISSION_CURRENT").seq == 3, 10, "current 3")
    gcs.wait(lambda: math.hypot(*gcs.local(1)[:2]) > 9.0, 10, "on the way")
    assert math.hypot(*fleet.arrays.state.v[0, :2]) < 3.6  # DO_CHANGE_SPEED 3 m/s (+ the controller's lag), not 5
    gcs.wait(lambda: not gcs.armed(1), 90, "landed and disarmed at the end")
    assert reached(gcs) == [0, 1, 3, 1, 3, 5]  # DO_JUMP flew 1 -> 3 twice; DO items are not "reached"
    x = gcs.local(1)
    assert math.hypot(x[0], x[1]) < 1.0 and abs(x[2]) < 0.05
    gcs.wait(lambda: gcs.get(1, "MISSION_CURRENT").mission_state == mavlink.MISSION_STATE_COMPLETE, 3, "complete")
    assert not v.crashed


@pytest.mark.slow
def test_pause_resume_set_current_loiter_and_replace_in_flight(make_fleet) -> None:
    fleet, gcs, _ = make_fleet(1, speed=4.0)
    gcs.wait_heartbeat(1)
    v = fleet.vehicles[0]
    wp = mavlink.MAV_CMD_NAV_WAYPOINT
    upload(gcs, 1, [item(v, 0, wp, 0.0, 0.0, 4.0), item(v, 1, wp, 20.0, 0.0, 4.0),
                    item(v, 2, mavlink.MAV_CMD_NAV_LOITER_TIME, 20.0, 5.0, 4.0, (2.0, 0.0, 0.0, 0.0)),
                    item(v, 3, wp, 0.0, 5.0, 4.0)])  # fmt: skip
    gcs.keep |= {"MISSION_ITEM_REACHED"}
    assert gcs.arm(1) == 0
    assert gcs.set_mode(1, 4, 4) == 0  # DO_SET_MODE AUTO.MISSION (MAVSDK's start_mission)
    gcs.wait(lambda: 0 in reached(gcs) and fleet.arrays.position(0)[0] > 5.0, 20, "on the way to waypoint 1")
    assert gcs.set_mode(1, 4, 3) == 0  # pause = Hold
    gcs.wait(lambda: gcs.get(1, "MISSION_CURRENT").mission_state == mavlink.MISSION_STATE_PAUSED, 3, "paused")
    # braking on the envelope's jerk-limited profile (MPC_ACC_HOR, MPC_JERK_AUTO), then held: settled = it moves
    # less than 5 cm in 0.5 s (docs/mavlink.md: the Hold point is PX4's preprojected stop point)
    def settled() -> bool:
        before = fleet.arrays.position(0)
        time.sleep(0.5)
        return math.dist(fleet.arrays.position(0), before) < 0.05

    gcs.wait(settled, 15, "held still after the pause")
    paused_at = fleet.arrays.position(0)
    assert math.dist(paused_at, fleet.arrays.position(0)) < 0.3 and gcs.get(1, "MISSION_CURRENT").seq == 1
    assert paused_at[0] < 20.0 - 1.0  # held short of waypoint 1 (20 m), not flown on
    assert gcs.set_mode(1, 4, 4) == 0  # resume: continues to waypoint 1
    gcs.wait(lambda: 1 in reached(gcs), 20, "waypoint 1 after the resume")
    gcs.wait(lambda: 2 in reached(gcs), 20, "loiter item")
    assert gcs.command(1, mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, 9) == 2  # out of range
    assert gcs.command(1, mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, 1) == 0  # back to waypoint 1
    try:
        gcs.wait(lambda: reached(gcs).count(1) == 2, 20, "waypoint 1 again")
    except AssertionError as exc:
        raise AssertionError(f"{exc}: reached {reached(gcs)}, {v.personality.mission_runner.phase} {v.mode} armed "
                             f"{v.armed} crashed {v.crashed} {gcs.statustext[1][-8:]}") from None
    # a mission uploaded in flight replaces the old one at once: a single unlimited loiter 10 m east
    upload(gcs, 1, [item(v, 0, mavlink.MAV_CMD_NAV_LOITER_UNLIM, 0.0, 10.0, 6.0)])
    try:
        gcs.wait(lambda: math.dist(fleet.arrays.position(0), (0.0, 10.0, -6.0)) < 0.5, 20, "at the new loiter")
    except AssertionError as exc:
        r = v.personality.mission_runner
        raise AssertionError(f"{exc}: {r.phase} seq {r.seq} target {r.target} at {fleet.arrays.position(0)} mode "
                             f"{v.mode} items {v.mission.count()} ramp {fleet.arrays.ramp_active[0]}") from None
    gcs.wait(lambda: gcs.get(1, "MISSION_CURRENT").total == 1, 3, "new total")
    # the envelope's AUTO reference settles on the item a moment after the vehicle is within 0.5 m of it
    gcs.wait(lambda: v.personality.mission_runner.phase.name == "LOITER", 10, "loitering at the new item")
    time.sleep(1.0)
    assert gcs.mode(1) == MISSION and gcs.get(1, "MISSION_CURRENT").mission_state == mavlink.MISSION_STATE_ACTIVE
    assert v.personality.mission_runner.phase.name == "LOITER"  # unlimited: stays
    assert math.dist(fleet.arrays.position(0), (0.0, 10.0, -6.0)) < 1.0
    assert gcs.command(1, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH) == 0
    t_rtl = v.clock()
    try:  # RTL climbs to RTL_RETURN_ALT (60 m) first: about 2 min of sim time; the wall time depends on the load
        gcs.wait(lambda: not gcs.armed(1), 180, "RTL lands")
    except AssertionError as exc:
        raise AssertionError(f"{exc}: {v.clock() - t_rtl:.1f} s of sim time after RTL, at {fleet.arrays.position(0)}, "
                             f"mode {v.mode}, armed {v.armed}") from None
    print(f"RTL landed and disarmed {v.clock() - t_rtl:.1f} s of sim time after the command")


def test_mission_end_loiters_or_returns(make_fleet) -> None:
    fleet, gcs, _ = make_fleet(1, speed=4.0)
    gcs.wait_heartbeat(1)
    v = fleet.vehicles[0]
    gcs.keep.add("MISSION_ITEM_REACHED")
    gcs.send(1, mavlink.MAVLink_param_set_message(1, 1, b"RTL_RETURN_ALT", 5.0, 9))
    upload(gcs, 1, [item(v, 0, mavlink.MAV_CMD_NAV_WAYPOINT, 6.0, 0.0, 3.0)])
    assert gcs.command(1, mavlink.MAV_CMD_MISSION_START, 0, 0) == 0 and gcs.arm(1) == 0
    gcs.wait(lambda: gcs.get(1, "MISSION_CURRENT").mission_state == mavlink.MISSION_STATE_COMPLETE, 30, "done")
    assert gcs.mode(1) == MISSION and gcs.armed(1)  # loitering at the last waypoint in AUTO.MISSION
    gcs.wait(lambda: math.dist(fleet.arrays.position(0), (6.0, 0.0, -3.0)) < 0.3, 10, "at the last waypoint")
    assert any("Mission finished" in t for t in gcs.statustext[1])
    upload(gcs, 1, [item(v, 0, mavlink.MAV_CMD_NAV_WAYPOINT, 0.0, 4.0, 3.0, (2.0, 0.0, 0.0, math.nan)),
                    item(v, 1, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, here=True)])  # fmt: skip
    gcs.wait(lambda: gcs.mode(1) == RTL, 30, "the last item returns")
    assert 0 in reached(gcs) and 1 in reached(gcs)
    gcs.wait(lambda: any(t.startswith("RTL: start return") for t in gcs.statustext[1]), 3, "RTL started")
    gcs.wait(lambda: gcs.get(1, "MISSION_CURRENT").mission_state == mavlink.MISSION_STATE_COMPLETE, 3, "complete")
    # (the RTL flight itself: test_sitl_offboard.py::test_rtl_returns_home_and_lands)



@pytest.mark.slow
def test_mission_takeoff_climbs_as_nav_takeoff_and_items_are_accepted_on_the_vehicles_position(make_fleet) -> None:
    """A mission TAKEOFF item climbs with NAV_TAKEOFF's profile (spool-up, MPC_TKO_SPEED ramp, takeoff acceleration
    below MPC_LAND_ALT1): vehicle 1 flies the mission, vehicle 2 a NAV_TAKEOFF to the same 5 m; and PX4 accepts an
    item once the vehicle is within NAV_MC_ALT_RAD (0.8 m) of it, not once its trajectory has settled: the takeoff
    item 0.8 m below 5 m, a purely vertical leg to 12 m while the vehicle still climbs."""
    fleet, gcs, _ = make_fleet(2, speed=4.0)
    gcs.wait_heartbeat(1)
    gcs.wait_heartbeat(2)
    v1, v2 = fleet.vehicles
    runner = v1.personality.mission_runner
    rows: list[tuple[float, float, float, int]] = []  # every frame: sim t, altitude of vehicles 1 and 2, item

    def record(t: float, f: Any) -> None:
        x = f.arrays.state.x
        rows.append((t, -float(x[0, 2]), -float(x[1, 2]), runner.seq))

    fleet.add_observer(record)
    upload(gcs, 1, [item(v1, 0, mavlink.MAV_CMD_NAV_TAKEOFF, alt=5.0, here=True),
                    item(v1, 1, mavlink.MAV_CMD_NAV_WAYPOINT, 0.0, 0.0, 12.0),  # straight up from the take-off point
                    item(v1, 2, mavlink.MAV_CMD_NAV_WAYPOINT, 6.0, 0.0, 12.0)])  # fmt: skip
    gcs.keep |= {"MISSION_ITEM_REACHED"}
    assert gcs.command(1, mavlink.MAV_CMD_MISSION_START, 0, 0) == 0
    gcs.wait_mode(1, MISSION)
    assert gcs.arm(1) == 0 and gcs.arm(2) == 0
    nan = math.nan
    assert gcs.command(2, mavlink.MAV_CMD_NAV_TAKEOFF, nan, 0, 0, nan, nan, nan, v2.home_alt + 5.0) == 0
    gcs.wait(lambda: 2 in reached(gcs), 60, "the vertical leg and the next waypoint")
    assert reached(gcs) == [0, 1, 2]
    gcs.wait(lambda: fleet.arrays.position(1)[2] < -4.9, 30, "NAV_TAKEOFF at 5 m")
    log = np.array(rows)
    t, alt = log[:, 0], log[:, 1:3]

    def crossing(k: int, height: float) -> float:
        return float(t[np.flatnonzero(alt[:, k] >= height)[0]])

    lift = [crossing(k, 0.1) for k in (0, 1)]
    for height in (1.0, 2.0, 3.0, 4.0):  # the same climb after the lift-off, mission item or command
        mission, command = crossing(0, height) - lift[0], crossing(1, height) - lift[1]
        assert abs(mission - command) < 0.1, (height, mission, command)
    # spool-up and speed ramp first, counted from the arming (the mission's takeoff starts there): PX4 3.5-4 s
    assert 3.0 < lift[0] - v1.armed_time < 5.0, (lift[0], v1.armed_time)
    assert crossing(0, 4.0) - lift[0] > 3.0  # 4 m at the takeoff acceleration (0.5 m/s^2), not MPC_ACC_UP_MAX

    def alt_when_reached(seq: int) -> float:
        return float(alt[np.flatnonzero(log[:, 3] > seq)[0], 0])

    assert 4.2 <= alt_when_reached(0) < 4.4  # reached 0.8 m below 5 m (NAV_MC_ALT_RAD), not once settled there
    assert 11.2 <= alt_when_reached(1) < 11.4  # the vertical leg: within NAV_MC_ALT_RAD of 12 m, still climbing
    assert not v1.crashed and not v2.crashed
