"""PX4's geofence over real UDP with pymavlink: fence upload checks, GF_ACTION on polygon/circle areas and on the
GF_MAX_HOR_DIST / GF_MAX_VER_DIST cylinder, arming refused outside, a cleared fence does nothing."""

from __future__ import annotations

import math
import time
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink
from sitl_gcs import MockGCS

from flycam_sitl.adapters.mavlink.geo import offset_to_latlon
from flycam_sitl.adapters.mavlink.params import encode_value

HOLD, RTL, LAND = 0x3040000, 0x5040000, 0x6040000
GLOBAL = mavlink.MAV_FRAME_GLOBAL_INT
FENCE = mavlink.MAV_MISSION_TYPE_FENCE
POLY_IN, POLY_OUT = 5001, 5002
CIRCLE_IN, CIRCLE_OUT = 5003, 5004


def fence_item(v: Any, seq: int, cmd: int, north: float, east: float, p1: float, frame: int = GLOBAL) -> Any:
    f = v.local_frame
    lat, lon = offset_to_latlon(f.lat0, f.lon0, f.north0 + north, f.east0 + east)
    return mavlink.MAVLink_mission_item_int_message(
        v.sysid, 1, seq, frame, cmd, 0, 1, p1, 0.0, 0.0, 0.0, int(round(lat * 1e7)), int(round(lon * 1e7)), 0.0, FENCE
    )


def polygon(v: Any, first: int, cmd: int, corners: list[tuple[float, float]]) -> list[Any]:
    return [fence_item(v, first + k, cmd, n, e, float(len(corners))) for k, (n, e) in enumerate(corners)]


def square(v: Any, first: int, cmd: int, n0: float, e0: float, half: float) -> list[Any]:
    return polygon(
        v, first, cmd, [(n0 - half, e0 - half), (n0 + half, e0 - half), (n0 + half, e0 + half), (n0 - half, e0 + half)]
    )


def upload_fence(gcs: MockGCS, sysid: int, items: list[Any]) -> int:
    """Upload a fence; the MISSION_ACK result."""
    return gcs.upload_items(sysid, items, FENCE)


def set_param(gcs: MockGCS, fleet: Any, name: str, value: float) -> None:
    ptype = mavlink.MAV_PARAM_TYPE_INT32 if name in ("GF_ACTION", "GF_PREDICT") else mavlink.MAV_PARAM_TYPE_REAL32
    wire = encode_value(value, ptype)  # PX4 takes INT32 parameters bytewise in the float field
    gcs.send(1, mavlink.MAVLink_param_set_message(1, 1, name.encode(), wire, ptype))
    gcs.wait(lambda: fleet.vehicles[0].params[name] == value, 3, f"{name} set")


def fly_east(gcs: MockGCS, fleet: Any, east: float, alt: float = 3.0, speed: float = 2.0) -> None:
    """Arm, take off to ``alt``, then DO_REPOSITION to ``east`` m east of home at that altitude and ``speed`` (Hold
    brakes in v^2/2a + va/2j: 1.4 m from 2 m/s)."""
    v = fleet.vehicles[0]
    gcs.wait_heartbeat(1)
    gcs.keep |= {"LOCAL_POSITION_NED", "STATUSTEXT"}
    # LOCAL_POSITION_NED at 20 Hz on this (GCS) link, for east_at_text
    assert gcs.command(1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50_000) == 0
    assert gcs.arm(1) == 0
    assert gcs.command(1, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                       v.home_alt + alt) == 0  # fmt: skip
    gcs.wait(lambda: fleet.arrays.position(0)[2] < -(alt - 0.3), 20, "takeoff")
    f = v.local_frame
    lat, lon = offset_to_latlon(f.lat0, f.lon0, f.north0, f.east0 + east)
    assert gcs.command(1, mavlink.MAV_CMD_DO_REPOSITION, speed, 1, 0, math.nan, lat, lon, v.home_alt + alt) == 0


def east_at_text(gcs: MockGCS, needle: str) -> float:
    """East of the last LOCAL_POSITION_NED the vehicle sent before the first STATUSTEXT containing ``needle``
    (same link, in order: where the breach was seen, whatever the test's own delays)."""
    with gcs._lock:
        msgs = list(gcs.messages)
    east = math.nan
    for m in msgs:
        if m.get_type() == "LOCAL_POSITION_NED":
            east = m.y
        elif m.get_type() == "STATUSTEXT" and needle in m.text:
            return float(east)
    raise AssertionError(f"no STATUSTEXT {needle!r}")


def texts(gcs: MockGCS, needle: str) -> list[str]:
    with gcs._lock:
        return [t for t in gcs.statustext[1] if needle in t]


def test_bad_fence_items_are_rejected_and_good_ones_kept(make_fleet) -> None:
    fleet, gcs, _ = make_fleet(1, speed=4.0)
    gcs.wait_heartbeat(1)
    v = fleet.vehicles[0]
    good = square(v, 0, POLY_IN, 0.0, 0.0, 20.0)
    assert upload_fence(gcs, 1, good) == mavlink.MAV_MISSION_ACCEPTED
    assert v.mission.count(FENCE) == 4 and len(v.personality.geofence.areas.counts) == 1
    cases = [
        ([fence_item(v, 0, 16, 0, 0, 0)], mavlink.MAV_MISSION_UNSUPPORTED),  # a NAV_WAYPOINT in a fence
        (polygon(v, 0, POLY_IN, [(0, 0), (5, 0)]), mavlink.MAV_MISSION_INVALID_PARAM1),  # 2 vertices
        (
            [fence_item(v, 0, CIRCLE_IN, 0, 0, 5.0, frame=mavlink.MAV_FRAME_LOCAL_NED)],
            mavlink.MAV_MISSION_UNSUPPORTED_FRAME,
        ),
        (
            square(v, 0, POLY_IN, 0, 0, 5)[:3] + [fence_item(v, 3, CIRCLE_IN, 0, 0, 5.0)],
            mavlink.MAV_MISSION_INVALID_SEQUENCE,
        ),  # a 4-vertex polygon cut short by a circle
    ]
    for items, result in cases:
        assert upload_fence(gcs, 1, items) == result
        assert v.mission.count(FENCE) == 4  # the stored fence stays as it was
    bad_lat = fence_item(v, 0, CIRCLE_IN, 0, 0, 5.0)
    bad_lat.x = 91 * 10**7
    assert upload_fence(gcs, 1, [bad_lat]) == mavlink.MAV_MISSION_INVALID_PARAM5_X
    # an inclusion circle that leaves home out is acknowledged but dropped, with PX4's STATUSTEXT
    assert upload_fence(gcs, 1, [fence_item(v, 0, CIRCLE_IN, 50.0, 0.0, 10.0)]) == mavlink.MAV_MISSION_ACCEPTED
    gcs.wait(lambda: texts(gcs, "doesn't contain Home position"), 3, "home check STATUSTEXT")
    assert v.personality.geofence.areas.empty
    gcs.send(1, mavlink.MAVLink_mission_clear_all_message(1, 1, FENCE))
    gcs.wait(lambda: v.mission.count(FENCE) == 0, 3, "fence cleared")


def test_a_circle_of_any_radius_is_stored_and_checked_as_px4_does(make_fleet) -> None:
    """MAVSDK's geofence example uploads ``Circle(Point(0, 0), 0, INCLUSION)`` beside its polygon: PX4 stores it (no
    radius check at upload), and its navigator drops the inclusion circle (it cannot contain home); the polygon
    stays. A radius-0 exclusion circle is kept and never breached; a negative radius acts as its absolute value."""
    fleet, gcs, _ = make_fleet(1, speed=4.0)
    gcs.wait_heartbeat(1)
    v = fleet.vehicles[0]
    zero = fence_item(v, 4, CIRCLE_IN, 0.0, 0.0, 0.0)
    zero.x = zero.y = 0  # Point(0, 0): latitude 0, longitude 0
    assert upload_fence(gcs, 1, square(v, 0, POLY_IN, 0.0, 0.0, 20.0) + [zero]) == mavlink.MAV_MISSION_ACCEPTED
    assert v.mission.count(FENCE) == 5 and v.mission.items[FENCE][4].param1 == 0.0  # stored as uploaded
    gcs.wait(lambda: texts(gcs, "doesn't contain Home position"), 3, "the radius-0 inclusion circle dropped")
    areas = v.personality.geofence.areas
    assert len(areas.counts) == 1 and len(areas.radii) == 0  # the polygon is the fence
    assert not v.personality.geofence.check().any  # home is inside: no breach
    cases = [(CIRCLE_OUT, 0.0, 0.0, 1), (CIRCLE_OUT, float("nan"), 0.0, 1), (CIRCLE_IN, -7.0, 7.0, 1)]
    for cmd, radius, kept_radius, n in cases:
        gcs.statustext[1].clear()
        assert upload_fence(gcs, 1, [fence_item(v, 0, cmd, 0.0, 0.0, radius)]) == mavlink.MAV_MISSION_ACCEPTED
        gcs.wait(lambda n=n: len(v.personality.geofence.areas.radii) == n, 3, f"circle {radius} kept")
        assert v.personality.geofence.areas.radii.tolist() == [kept_radius] and not v.personality.geofence.check().any
        assert not texts(gcs, "doesn't contain Home position")


@pytest.mark.parametrize(
    ("action", "mode"), [(1, HOLD), (2, HOLD), (3, RTL), (4, None), (5, LAND)],
    ids=["warning", "hold", "return", "terminate", "land"],
)  # fmt: skip
def test_max_distance_fires_each_gf_action_once(make_fleet, action: int, mode: int | None) -> None:
    fleet, gcs, _ = make_fleet(1, speed=4.0)
    gcs.wait_heartbeat(1)
    set_param(gcs, fleet, "GF_ACTION", action)
    set_param(gcs, fleet, "GF_MAX_HOR_DIST", 6.0)
    fly_east(gcs, fleet, 14.0)
    gcs.wait(lambda: texts(gcs, "Maximum distance from home reached (6.00000)"), 15, "distance STATUSTEXT")
    # at 2 m/s with 10 Hz checks, LOCAL_POSITION_NED (20 Hz) up to one of its periods older than the check
    assert 5.8 <= east_at_text(gcs, "Maximum distance from home reached") < 6.5
    v = fleet.vehicles[0]
    if action == 1:  # warning: the goto goes on to its target
        gcs.wait(lambda: fleet.arrays.position(0)[1] > 13.0, 15, "goto goes on")
        assert gcs.mode(1) == HOLD and not v.failsafe and not texts(gcs, "Failsafe activated")
    elif mode is None:  # terminate: motors off, the vehicle falls
        gcs.wait(lambda: not gcs.armed(1), 5, "terminated")
        assert texts(gcs, "Failsafe activated: geofence breach, terminate")
    else:
        gcs.wait(lambda: gcs.mode(1) == mode and v.failsafe, 5, "failsafe mode")
        name = {2: "hold", 3: "return", 5: "land"}[action]
        assert texts(gcs, f"Failsafe activated: geofence breach, {name}")
        time.sleep(1.0)
        assert fleet.arrays.position(0)[1] < 10.0  # it did not fly on to the goto target (14 m)
    assert len(texts(gcs, "Maximum distance from home reached")) == 1  # once per breach
    assert len(texts(gcs, "Failsafe activated")) == (0 if action == 1 else 1)


def test_max_height_lands(make_fleet) -> None:
    fleet, gcs, _ = make_fleet(1, speed=4.0)
    gcs.wait_heartbeat(1)
    set_param(gcs, fleet, "GF_ACTION", 5)
    set_param(gcs, fleet, "GF_MAX_VER_DIST", 4.0)
    v = fleet.vehicles[0]
    assert gcs.arm(1) == 0
    assert gcs.command(1, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, v.home_alt + 8) == 0
    gcs.wait(lambda: texts(gcs, "Maximum altitude above home reached (4.00000)"), 15, "height STATUSTEXT")
    assert -fleet.arrays.position(0)[2] >= 4.0
    gcs.wait(lambda: gcs.mode(1) == LAND, 5, "land")
    assert -fleet.arrays.position(0)[2] < 5.5


@pytest.mark.parametrize("shape", ["polygon_inclusion", "circle_inclusion", "polygon_exclusion", "circle_exclusion"])
def test_fence_areas_hold_at_the_boundary(make_fleet, shape: str) -> None:
    fleet, gcs, _ = make_fleet(1, speed=4.0)
    gcs.wait_heartbeat(1)
    v = fleet.vehicles[0]
    items = {
        "polygon_inclusion": square(v, 0, POLY_IN, 0.0, 0.0, 7.0),  # leaves at east 7
        "circle_inclusion": [fence_item(v, 0, CIRCLE_IN, 0.0, 0.0, 7.0)],
        "polygon_exclusion": square(v, 0, POLY_OUT, 0.0, 12.0, 5.0),  # enters at east 7
        "circle_exclusion": [fence_item(v, 0, CIRCLE_OUT, 0.0, 12.0, 5.0)],
    }[shape]
    assert upload_fence(gcs, 1, items) == mavlink.MAV_MISSION_ACCEPTED
    assert not v.personality.geofence.areas.empty
    fly_east(gcs, fleet, 16.0)  # default GF_ACTION: Hold
    gcs.wait(lambda: texts(gcs, "Geofence violation"), 15, "area STATUSTEXT")
    assert 6.8 <= east_at_text(gcs, "Geofence violation") < 7.5
    gcs.wait(lambda: gcs.mode(1) == HOLD and v.failsafe, 5, "hold")
    # PX4's breach avoidance: the fence is already behind (bisection to 0.5 m), so the loiter point is PX4's fence
    # margin (2 x 5.40 m) short of it, back along the course: about 7 - 10.6 east
    gcs.wait(lambda: abs(fleet.arrays.state.v[0, 1]) < 0.05 and -4.5 < fleet.arrays.position(0)[1] < -2.5, 30,
             "loiter point inside the fence")  # fmt: skip
    assert len(texts(gcs, "Failsafe activated: geofence breach, hold")) == 1


def test_cleared_fence_does_nothing_and_arming_is_refused_outside(make_fleet) -> None:
    fleet, gcs, _ = make_fleet(1, speed=4.0)
    gcs.wait_heartbeat(1)
    v = fleet.vehicles[0]
    assert upload_fence(gcs, 1, square(v, 0, POLY_IN, 0.0, 0.0, 5.0)) == mavlink.MAV_MISSION_ACCEPTED
    gcs.send(1, mavlink.MAVLink_mission_clear_all_message(1, 1, FENCE))
    gcs.wait(lambda: v.personality.geofence.areas.empty and v.mission.count(FENCE) == 0, 3, "cleared")
    fly_east(gcs, fleet, 10.0)
    gcs.wait(lambda: fleet.arrays.position(0)[1] > 9.5, 15, "goto reached")
    assert gcs.command(1, mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == 0
    gcs.wait(lambda: not gcs.armed(1), 30, "landed and auto-disarmed")
    assert not texts(gcs, "Geofence") and not texts(gcs, "Failsafe")
    # landed 10 m east: a fence around home (uploaded on the ground: kept) leaves the vehicle outside
    assert upload_fence(gcs, 1, square(v, 0, POLY_IN, 0.0, 0.0, 5.0)) == mavlink.MAV_MISSION_ACCEPTED
    assert gcs.arm(1) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    gcs.wait(lambda: texts(gcs, "Preflight Fail: Vehicle outside geofence"), 3, "arming refusal text")
    set_param(gcs, fleet, "GF_ACTION", 0)  # GF_ACTION None: no geofence check at all
    assert gcs.arm(1) == 0


def test_gf_predict_breaches_at_the_braking_point_and_stops_inside(make_fleet) -> None:
    fleet, gcs, _ = make_fleet(1, speed=4.0)
    gcs.wait_heartbeat(1)
    set_param(gcs, fleet, "GF_PREDICT", 1)
    set_param(gcs, fleet, "GF_MAX_HOR_DIST", 12.0)
    fly_east(gcs, fleet, 30.0, speed=5.0)
    gcs.wait(lambda: texts(gcs, "Maximum distance from home reached"), 20, "predicted breach")
    # PX4's test point at 2 m/s is already 11.8 m ahead (a jerk-limited stop from +MPC_ACC_HOR_MAX): seen early
    assert east_at_text(gcs, "Maximum distance from home reached") < 3.0
    gcs.wait(lambda: fleet.vehicles[0].failsafe, 5, "hold")
    # Hold loiters on the line home -> test point at GF_MAX_HOR_DIST less PX4's fence margin (2 x 5.40 m from rest)
    margin = 2 * 5.403646
    gcs.wait(lambda: abs(fleet.arrays.state.v[0, 1]) < 0.05 and abs(fleet.arrays.position(0)[1] - (12.0 - margin))
             < 0.3, 30, "held at the limit less the margin")  # fmt: skip
