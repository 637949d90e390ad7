"""ArduCopter AUTO missions against `--autopilot ardupilot`, flown the way a pymavlink ArduPilot script does: upload
with the home item 0, GUIDED takeoff or arm + MISSION_START, `set_mode('AUTO')`, items reached in order, DO_JUMP
loops, LAND at the end disarms; AUTO refused without a mission; SET_MODE acknowledged; 2989 force-arm."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from proc_helpers import PATIENCE
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mav20
from sitl_gcs import fleet_ports
from test_ardupilot import AUTO, GUIDED, POS_MASK, APClient

from flycam_sitl.adapters.mavlink.geo import offset_to_latlon
from flycam_sitl.apps.sitl import Fleet, FleetConfig

mav = mavutil.mavlink
REL = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
_KEPT = ("MISSION_ITEM_REACHED", "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "MISSION_CURRENT")


class AutoClient(APClient):
    """APClient that also keeps the mission messages."""

    def _keep(self, msg: Any, addr: Any) -> None:
        super()._keep(msg, addr)
        if msg.get_type() in _KEPT:
            with self.lock:
                self.keep[msg.get_type()].append(msg)

    def kept(self, mtype: str) -> list[Any]:
        with self.lock:
            return list(self.keep[mtype])

    def reached(self) -> list[int]:
        return [m.seq for m in self.kept("MISSION_ITEM_REACHED")]

    def upload(self, items: list[Any]) -> None:
        """MISSION_COUNT, answer each MISSION_REQUEST(_INT), wait for MISSION_ACK ACCEPTED."""
        with self.lock:
            for t in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"):
                self.keep[t].clear()
        self.send(1, mav20.MAVLink_mission_count_message(1, 1, len(items), 0))
        sent: set[int] = set()
        deadline = time.monotonic() + PATIENCE * 10
        while time.monotonic() < deadline:
            if acks := self.kept("MISSION_ACK"):
                assert acks[-1].type == 0, acks[-1]
                return
            for r in self.kept("MISSION_REQUEST_INT") + self.kept("MISSION_REQUEST"):
                if r.seq not in sent:
                    sent.add(r.seq)
                    self.send(1, items[r.seq])
            time.sleep(0.01)
        raise AssertionError("mission upload timed out")


def item(v: Any, seq: int, cmd: int, north: float = 0.0, east: float = 0.0, alt: float = 0.0,
         p: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0), here: bool = False,
         frame: int = REL) -> Any:  # fmt: skip
    """A MISSION_ITEM_INT north/east metres from vehicle v's home; here = lat/lon 0 (ArduPilot: current)."""
    f = v.local_frame
    lat, lon = offset_to_latlon(f.lat0, f.lon0, f.north0 + north, f.east0 + east)
    x, y = (0, 0) if here else (int(round(lat * 1e7)), int(round(lon * 1e7)))
    return mav20.MAVLink_mission_item_int_message(1, 1, seq, frame, cmd, 0, 1, *p, x, y, alt, 0)


def home_item(v: Any) -> Any:
    """Item 0 as Mission Planner / MAVProxy / MAVSDK's mission_ardupilot.py send it: home, AMSL."""
    return item(v, 0, mav.MAV_CMD_NAV_WAYPOINT, alt=v.home_alt, frame=mav.MAV_FRAME_GLOBAL_INT)


@pytest.fixture
def auto() -> Iterator[Callable[..., tuple[Fleet, AutoClient]]]:
    made: list[Any] = []

    def factory(**kw: Any) -> tuple[Fleet, AutoClient]:
        ports = fleet_ports(1)
        client = AutoClient(ports["base_port"])
        made.append(client)
        fleet = Fleet(FleetConfig(vehicles=1, autopilot=("ardupilot",), **ports, **kw))
        made.append(fleet)
        assert fleet.vehicles[0].params.set("SIM_ARM_DELAY", 0.3) is None
        fleet.start()
        client.heartbeat()
        client.m.mav.request_data_stream_send(1, 1, mav.MAV_DATA_STREAM_ALL, 10, 1)
        return fleet, client

    yield factory
    for obj in reversed(made):
        obj.close()


def _armed(c: AutoClient) -> None:
    c.wait(lambda: c.command(400, 1) == 0, 10, "armed")


def test_auto_refused_without_a_mission_set_mode_acked_and_takeoff_needed(auto):
    fleet, c = auto()
    v = fleet.vehicles[0]
    c.m.mav.set_mode_send(1, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AUTO)  # the SET_MODE message
    c.wait(lambda: c.mode()[1] == AUTO, 3, "AUTO disarmed")  # disarmed: any mode, as ArduCopter
    ack = c.wait(lambda: next((a for a in c.acks if a.command == mav.MAVLINK_MSG_ID_SET_MODE), None), 3, "ack 11")
    assert ack.result == 0
    assert c.command(400, 1) == 4  # not armable in AUTO
    c.m.set_mode("LOITER")
    c.wait(lambda: c.mode()[1] == 5, 3, "LOITER")
    _armed(c)
    assert c.command(mav.MAV_CMD_DO_SET_MODE, 1, AUTO) == 4  # armed, no mission: refused
    assert any("Mode change to AUTO failed" in t for t in c.statustext)
    assert c.command(mav.MAV_CMD_MISSION_START) == 4
    c.upload([home_item(v), item(v, 1, mav.MAV_CMD_NAV_WAYPOINT, 5.0, 0.0, 5.0)])
    assert c.command(mav.MAV_CMD_DO_SET_MODE, 1, AUTO) == 4  # on the ground, first item no NAV_TAKEOFF
    assert "Auto: Missing Takeoff Cmd" in c.statustext
    assert c.mode()[1] == 5 and v.armed
    assert c.command(mav.MAV_CMD_MISSION_START, 1, 2) == 2  # a first/last range: DENIED (ArduPilot 4.6)
    assert c.command(400, 0) == 0 and not v.armed
    c.m.set_mode("AUTO")
    c.wait(lambda: c.mode()[1] == AUTO, 3, "AUTO disarmed")
    assert c.command(400, 1) == 4  # not armable in AUTO
    assert c.command(400, 1, 21196) == 4  # 21196 forces a disarm only (ArduPilot 4.x)
    assert c.command(400, 1, 2989) == 0 and v.armed  # 2989 forces an arm


@pytest.mark.slow
def test_guided_takeoff_then_auto_waypoints_jump_and_land(auto):
    fleet, c = auto(speed=3.0)
    v = fleet.vehicles[0]
    wp = mav.MAV_CMD_NAV_WAYPOINT
    items = [
        home_item(v),
        item(v, 1, mav.MAV_CMD_NAV_TAKEOFF, alt=6.0, here=True),
        item(v, 2, wp, 10.0, 0.0, 6.0, (1.0, 0.0, 0.0, 0.0)),  # delay 1 s
        item(v, 3, mav.MAV_CMD_DO_CHANGE_SPEED, p=(1.0, 3.0, 0.0, 0.0), here=True),
        item(v, 4, wp, 10.0, 10.0, 8.0),
        item(v, 5, mav.MAV_CMD_DO_JUMP, p=(2.0, 1.0, 0.0, 0.0), here=True),  # back to 2, once
        item(v, 6, mav.MAV_CMD_NAV_LAND, here=True),
    ]
    c.upload(items)
    assert v.mission.mission()[0].alt == v.home_alt  # item 0 stored as home, not flown
    c.m.set_mode("GUIDED")
    c.wait(lambda: c.mode()[1] == GUIDED, 3, "GUIDED")
    _armed(c)
    assert c.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5) == 0
    c.wait(lambda: -c.local().z > 4.5, 20, "GUIDED takeoff")
    c.m.set_mode("AUTO")  # in the air: the mission runs from item 1 (already above 6 m? no: climbs to it)
    c.wait(lambda: c.mode()[1] == AUTO, 3, "AUTO")
    c.wait(lambda: len(c.reached()) >= 5, 60, "items 1, 2, 4, 2, 4")
    assert c.reached()[:5] == [1, 2, 4, 2, 4]
    texts = list(c.statustext)
    assert "Mission: 1 Takeoff" in texts and "Mission: 5 Jump" in texts and "Reached command #4" in texts
    c.wait(lambda: c.reached()[-1:] == [6], 60, "NAV_LAND reached")
    c.wait(lambda: not v.armed, 5, "disarmed after the landing")
    assert c.mode()[1] == AUTO  # the mode stays AUTO
    cur = c.wait(lambda: c.get("MISSION_CURRENT"), 3, "MISSION_CURRENT")
    assert cur.seq == 6  # (this v1 dialect has no total / mission_state: see the vehicle's own below)
    assert v.personality.mission_status() == (6, mav.MISSION_STATE_COMPLETE)
    assert abs(c.local().x - 10.0) < 1.0 and abs(c.local().y - 10.0) < 1.0  # landed at the last waypoint


@pytest.mark.slow
def test_arm_and_mission_start_from_the_ground_rtl_in_auto(auto):
    fleet, c = auto(speed=3.0)
    v = fleet.vehicles[0]
    assert v.params.set("RTL_LOIT_TIME", 0) is None
    assert v.params.set("AUTO_OPTIONS", 0) is None  # ArduCopter's default: AUTO on the ground waits for throttle
    items = [home_item(v), item(v, 1, mav.MAV_CMD_NAV_TAKEOFF, alt=5.0, here=True),
             item(v, 2, mav.MAV_CMD_NAV_LOITER_TIME, 8.0, 0.0, 5.0, (2.0, 0.0, 0.0, 0.0)),
             item(v, 3, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH, here=True)]  # fmt: skip
    c.upload(items)
    _armed(c)  # in STABILIZE, as MAVSDK's action.arm()
    c.m.set_mode("AUTO")  # armed on the ground with a NAV_TAKEOFF first: accepted, waits to be auto-armed
    c.wait(lambda: c.mode()[1] == AUTO, 3, "AUTO")
    time.sleep(1.0)
    assert v.landed() and v.armed and c.reached() == []
    assert c.command(mav.MAV_CMD_MISSION_START) == 0
    c.wait(lambda: -c.local().z > 4.0, 20, "AUTO takeoff")
    c.wait(lambda: c.reached()[:2] == [1, 2], 30, "takeoff and loiter reached")
    c.wait(lambda: not v.armed, 60, "RTL inside AUTO landed and disarmed")
    assert c.reached() == [1, 2, 3] and c.mode()[1] == AUTO
    assert abs(c.local().x) < 1.0 and abs(c.local().y) < 1.0
    assert v.personality.mission_status() == (3, mav.MISSION_STATE_COMPLETE)


@pytest.mark.slow
def test_auto_waypoint_leg_is_an_ac_wpnav_s_curve(auto):
    """A 40 m NAV_WAYPOINT leg flies AC_WPNav's S-curve (core/scurve.py at WPNAV_SPEED 10 m/s, WPNAV_ACCEL 2.5 m/s^2,
    WPNAV_JERK 1 m/s^3): its reference peaks at the profile's 7.09 m/s (no cruise at WPNAV_SPEED over 40 m) and
    the waypoint is reached once the profile's 11.3 s are over and the vehicle is within WPNAV_RADIUS."""
    fleet, c = auto(speed=3.0)
    v = fleet.vehicles[0]
    c.upload([home_item(v), item(v, 1, mav.MAV_CMD_NAV_WAYPOINT, 40.0, 0.0, 10.0)])
    c.m.set_mode("GUIDED")
    c.wait(lambda: c.mode()[1] == GUIDED, 3, "GUIDED")
    _armed(c)
    assert c.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10) == 0
    c.wait(lambda: -c.local().z > 9.8, 30, "GUIDED takeoff")
    c.m.set_mode("AUTO")
    c.wait(lambda: c.mode()[1] == AUTO, 3, "AUTO")
    start = v.clock()
    peak, reached_at = 0.0, None
    deadline = time.monotonic() + PATIENCE * 300  # bounds a hang; the leg is judged on the vehicle's clock
    while reached_at is None and v.clock() - start < 40.0 and time.monotonic() < deadline:
        tr = v.arrays.envelope.memory.trajectory[0]
        peak = max(peak, math.hypot(float(tr[3]), float(tr[4])))
        if 1 in c.reached():
            reached_at = v.clock() - start
        time.sleep(0.02)
    assert reached_at is not None, f"waypoint not reached; peak reference speed {peak:.2f} m/s"
    assert 6.9 <= peak <= 7.1, peak
    assert 11.2 <= reached_at <= 20.0, reached_at
    assert math.dist(v.arrays.position(0), (40.0, 0.0, -10.0)) <= 2.0  # WPNAV_RADIUS


def _tilt_deg(att: Any) -> float:
    return math.degrees(math.acos(max(-1.0, min(1.0, math.cos(att.roll) * math.cos(att.pitch)))))


@pytest.mark.parametrize(("angle_max", "wpnav_speed"), [(2000, 2000), (3000, 300)])
def test_envelope_angle_max_caps_tilt_and_wpnav_speed_caps_speed_on_a_50_m_step(auto, angle_max, wpnav_speed):
    """A 50 m GUIDED position step through the shared envelope: the tilt stays within ANGLE_MAX (20 deg, where
    the step would otherwise lean further), the speed within WPNAV_SPEED (3 m/s)."""
    fleet, c = auto(speed=3.0)
    v = fleet.vehicles[0]
    assert c.command(mav.MAV_CMD_DO_SET_MODE, 1, GUIDED) == 0
    for name, value in (("ANGLE_MAX", angle_max), ("WPNAV_SPEED", wpnav_speed)):
        c.m.mav.param_set_send(1, 1, name.encode(), value, mav.MAV_PARAM_TYPE_REAL32)
        c.wait(lambda n=name, x=value: v.params[n] == x, 3, f"{name} set")
    _armed(c)
    assert c.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10) == 0
    c.wait(lambda: -c.local().z > 9.8, 30, "at 10 m")
    time.sleep(0.5)
    start = c.local()
    tilts: list[float] = []
    speeds: list[float] = []

    def sample() -> bool:
        att, q = c.get("ATTITUDE"), c.local()
        tilts.append(_tilt_deg(att))
        speeds.append(math.hypot(q.vx, q.vy))
        return abs(q.x - start.x - 50.0) < 0.5 and speeds[-1] < 0.2

    c.m.mav.set_position_target_local_ned_send(0, 1, 1, 1, POS_MASK, start.x + 50, start.y, -10, 0, 0, 0, 0, 0, 0,
                                               0, 0)  # fmt: skip
    c.wait(sample, 60, "at the 50 m target")
    assert max(tilts) <= angle_max / 100 + 1.5  # the envelope's tilt limit (MPC_TILTMAX_AIR = ANGLE_MAX)
    if wpnav_speed > 1000:  # the tilt is what limits this step (30 deg without the cap)
        assert max(tilts) >= angle_max / 100 - 3.0
    else:  # the speed is
        assert max(speeds) >= wpnav_speed / 100 - 0.3
    assert max(speeds) <= wpnav_speed / 100 + 0.3
    assert abs(-c.local().z - 10.0) < 1.0


def test_arm_then_auto_takes_off_as_mavsdk_mission_ardupilot_does(auto):
    """MAVSDK's mission_raw.start_mission on ArduPilot is DO_SET_MODE AUTO only: with AUTO_OPTIONS bit 1 (this
    simulator's default, no throttle stick) the armed vehicle takes off at once; bit 0 allows arming in AUTO."""
    fleet, c = auto(speed=3.0)
    v = fleet.vehicles[0]
    c.upload([home_item(v), item(v, 1, mav.MAV_CMD_NAV_TAKEOFF, alt=4.0, here=True),
              item(v, 2, mav.MAV_CMD_NAV_LAND, here=True)])  # fmt: skip
    _armed(c)
    assert c.command(mav.MAV_CMD_DO_SET_MODE, 1, AUTO) == 0
    c.wait(lambda: not v.armed, 40, "took off, landed, disarmed")
    assert c.reached() == [1, 2]
    assert v.params.set("AUTO_OPTIONS", 3) is None
    c.wait(lambda: c.command(400, 1) == 0, 5, "armed in AUTO (bit 0)")
    c.wait(lambda: -c.local().z > 1.0, 10, "the mission restarts from item 1")
