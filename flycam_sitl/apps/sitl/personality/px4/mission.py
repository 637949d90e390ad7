"""PX4's mission mode (AUTO.MISSION), after navigator/mission.cpp and MissionBlock: the stored mission is flown item
by item from the current sequence number.

- NAV_WAYPOINT: fly there (MPC_XY_CRUISE or the last DO_CHANGE_SPEED), reached once the vehicle is inside param2 m
  (0: NAV_ACC_RAD) horizontally and NAV_MC_ALT_RAD vertically (the trajectory goes on to the point meanwhile), then
  hold param1 s; yaw param4 deg (NaN: face the waypoint).
- NAV_TAKEOFF: NAV_TAKEOFF's climb (spool-up, MPC_TKO_SPEED ramp, takeoff acceleration below MPC_LAND_ALT1),
  reached NAV_MC_ALT_RAD below its altitude (in the air: a waypoint). A mission started on the ground with another
  first item climbs first to that item's altitude (at least MIS_TAKEOFF_ALT), as PX4's mission takeoff does.
- NAV_LOITER_TIME: hold param1 s there; NAV_LOITER_UNLIM: stay there until the mission changes.
- NAV_LAND: fly over the point, descend at MPC_LAND_SPEED, land (auto-disarm after COM_DISARM_LAND).
- NAV_RETURN_TO_LAUNCH: switch to RTL (the mission is complete).
- DO_CHANGE_SPEED (param2 m/s), DO_JUMP (param1 target, param2 repeats; -1 forever); other DO items are skipped.
End of the mission: the vehicle loiters at the last position in AUTO.MISSION ("Mission finished, loitering"), or
is on the ground after a NAV_LAND. Leaving the mode pauses it; re-entering flies to the current item again.
"""

from __future__ import annotations

import enum
import math
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.mission import MissionItem
from flycam_sitl.adapters.mavlink.modes import FlightMode
from flycam_sitl.apps.sitl.personality.px4.flight import LAND_Z

if TYPE_CHECKING:
    from flycam_sitl.apps.sitl.personality.px4.auto import PX4Mission
    from flycam_sitl.apps.sitl.vehicle import Vehicle

YAW_RATE_DEG_S = 45.0  # heading slew of mission items (PX4's MPC_YAWRAUTO_MAX default); a yaw step upsets the
#                       Lee controller (large moments, saturated rotors, lost altitude)
TICK_S = 0.1  # the personality's timers
MAX_DO_STEPS = 1000  # DO items followed in one go (a DO_JUMP loop without a NAV item stops there)
DESCENT_MPS = 1.5  # mission descents between waypoints (PX4's MPC_Z_VEL_MAX_DN default) unless that parameter exists
_NAV = frozenset({
    mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_CMD_NAV_LAND,
    mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, mavlink.MAV_CMD_NAV_LOITER_TIME, mavlink.MAV_CMD_NAV_LOITER_UNLIM,
})  # fmt: skip
_YAW_ITEMS = (mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_UNLIM)


class MissionPhase(enum.Enum):
    IDLE = 0  # not flying the mission (another mode, disarmed, no mission)
    TAKEOFF = 1  # climbing: a NAV_TAKEOFF item or the climb before the first item
    MOVE = 2  # flying to the current item
    HOLD = 3  # at the item for its hold time
    LOITER = 4  # NAV_LOITER_UNLIM: at the item until the mission changes
    LAND = 5  # NAV_LAND: descending
    DONE = 6  # complete: loitering at the last position, or landed


class MissionRunner:
    """The mission state of one vehicle: current item, phase, DO_JUMP counters, speed."""

    def __init__(self, p: PX4Mission) -> None:
        self.p = p
        self.v: Vehicle = p.v
        self.seq = 0
        self.phase = MissionPhase.IDLE
        self.started = False
        self.complete = False
        self.climb_first = False  # the TAKEOFF phase climbs before the current (non-takeoff) item
        self.hold_until = 0.0
        self.speed: float | None = None
        self.jumps: dict[int, int] = {}
        self.target = (0.0, 0.0, 0.0)
        self.radius = 2.0
        self.yaw_goal: float | None = None  # heading the current item turns to (slewed in tick)

    # ---------------------------------------------------------------- state
    def items(self) -> list[MissionItem]:
        return self.v.mission.mission()

    def status(self) -> tuple[int, int]:
        """(seq, MISSION_STATE) for MISSION_CURRENT."""
        if not self.items():
            return 0, int(mavlink.MISSION_STATE_NO_MISSION)
        if self.complete:
            return self.seq, int(mavlink.MISSION_STATE_COMPLETE)
        if not self.started:
            return self.seq, int(mavlink.MISSION_STATE_NOT_STARTED)
        active = self.v.mode is FlightMode.MISSION and self.phase is not MissionPhase.IDLE
        return self.seq, int(mavlink.MISSION_STATE_ACTIVE if active else mavlink.MISSION_STATE_PAUSED)

    def reset(self) -> None:
        """A new mission (or none): start from its ``current`` item, counters and speed cleared."""
        self.seq = self.v.mission.start_index()
        self.started = self.complete = self.climb_first = False
        self.jumps = {}
        self.speed = None

    def announce(self) -> None:
        self.v.mission_protocol.send_current()

    # ---------------------------------------------------------------- flying
    def flying(self) -> bool:
        """Armed in AUTO.MISSION."""
        return self.v.mode is FlightMode.MISSION and self.v.armed

    def fly(self) -> None:
        """Mode is AUTO.MISSION and armed: (re)start at the current item."""
        if not self.items() or self.complete:
            self.phase = MissionPhase.DONE if self.complete else MissionPhase.IDLE
            self.p.hold_or_idle()
            return
        self.started = True
        self._go(self.seq)

    def pause(self) -> None:
        self.yaw_goal = None
        self.phase = MissionPhase.IDLE if self.phase is not MissionPhase.DONE else self.phase

    def _go(self, seq: int) -> None:
        """Follow DO items from seq to the next NAV item and start it (or finish)."""
        items = self.items()
        for _ in range(MAX_DO_STEPS):
            if not 0 <= seq < len(items) or items[seq].command in _NAV:
                break
            seq = self._do(items[seq], seq)
        self.seq = seq
        self.announce()
        if not 0 <= seq < len(items) or items[seq].command not in _NAV:
            self._finish()
        else:
            self._start(items[seq])

    def _do(self, it: MissionItem, seq: int) -> int:
        """Apply a DO item; returns the next sequence number."""
        if it.command == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            speed = it.param(2)
            if math.isfinite(speed) and speed > 0:
                self.speed = speed
        elif it.command == mavlink.MAV_CMD_DO_JUMP:
            repeat, done = int(it.param(2)) if math.isfinite(it.param(2)) else 0, self.jumps.get(seq, 0)
            if math.isfinite(it.param(1)) and (repeat < 0 or done < repeat):
                self.jumps[seq] = done + 1
                return int(it.param(1))
        return seq + 1

    def _target(self, it: MissionItem) -> tuple[float, float, float]:
        v = self.v
        x = v.arrays.position(v.index)
        north, east = (x[0], x[1]) if it.lat is None or it.lon is None else v.local_frame.to_local(
            it.lat, it.lon, v.home_alt)[:2]  # fmt: skip
        if not math.isfinite(it.alt):
            return (north, east, x[2])
        return (north, east, -it.alt if it.alt_relative else v.home_alt - it.alt)

    def _start(self, it: MissionItem) -> None:
        v = self.v
        a, b = v.arrays, v.index
        x = a.position(b)
        target = self._target(it)
        self.target = target
        radius = it.param(2) if it.command == mavlink.MAV_CMD_NAV_WAYPOINT else 0.0
        self.radius = radius if math.isfinite(radius) and radius > 0 else v.params["NAV_ACC_RAD"]
        if it.command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self._reached(it)
            return
        if v.landed() and (it.command == mavlink.MAV_CMD_NAV_TAKEOFF or not self.climb_first):
            alt = max(-target[2], v.params["MIS_TAKEOFF_ALT"])
            self.climb_first = it.command != mavlink.MAV_CMD_NAV_TAKEOFF
            self.target = (x[0], x[1], -alt)
            self.phase = MissionPhase.TAKEOFF
            self.p.takeoff_climb(self.target)  # NAV_TAKEOFF's climb: spool-up, speed ramp, takeoff acceleration
            return
        if it.command == mavlink.MAV_CMD_NAV_TAKEOFF:
            target = self.target = (x[0], x[1], target[2])
        if it.command == mavlink.MAV_CMD_NAV_LAND:
            target = self.target = (target[0], target[1], x[2])
        self.phase = MissionPhase.MOVE
        self.yaw_goal = self._yaw(it, x, target)
        a.ramp(b, x, target, self._speed(x, target), float(a.yaw_ref[b]))

    def _speed(self, x: tuple[float, float, float], target: tuple[float, float, float]) -> float:
        """Cruise speed along the line, slowed so its vertical part stays within the climb/descent limits."""
        v = self.v
        speed = self.speed if self.speed is not None else v.params["MPC_XY_CRUISE"]
        dz = target[2] - x[2]
        d = math.dist(x, target)
        if abs(dz) > 1e-6:
            down = v.params["MPC_Z_VEL_MAX_DN"] if "MPC_Z_VEL_MAX_DN" in v.params else DESCENT_MPS
            vz = v.params["MPC_Z_VEL_MAX_UP"] if dz < 0 else down
            speed = min(speed, vz * d / abs(dz))
        return max(speed, 0.1)

    @staticmethod
    def _yaw(it: MissionItem, x: tuple[float, float, float], target: tuple[float, float, float]) -> float | None:
        if it.command in _YAW_ITEMS and math.isfinite(it.param(4)):
            return math.radians(it.param(4))
        if math.hypot(target[0] - x[0], target[1] - x[1]) > 1.0:
            return math.atan2(target[1] - x[1], target[0] - x[0])
        return None

    # ---------------------------------------------------------------- progress (10 Hz, armed, in the mode)
    def tick(self, t: float) -> None:
        self._slew_yaw()
        if self.phase in (MissionPhase.IDLE, MissionPhase.LOITER, MissionPhase.DONE, MissionPhase.LAND):
            return
        if self.phase is MissionPhase.HOLD:
            if t >= self.hold_until:
                self._go(self.seq + 1)
            return
        if not self._arrived():
            return
        items = self.items()
        if not 0 <= self.seq < len(items):
            self._finish()
            return
        it = items[self.seq]
        if self.phase is MissionPhase.TAKEOFF and self.climb_first:
            self._start(it)
        elif it.command == mavlink.MAV_CMD_NAV_LAND:
            self._land()
        else:
            self._reached(it)

    def _slew_yaw(self) -> None:
        """Turn the heading reference toward yaw_goal at YAW_RATE_DEG_S."""
        goal = self.yaw_goal
        if goal is None:
            return
        a, b = self.v.arrays, self.v.index
        now = float(a.yaw_ref[b])
        err = math.remainder(goal - now, math.tau)
        step = math.radians(YAW_RATE_DEG_S) * TICK_S
        if abs(err) <= step:
            a.set_heading(b, goal)
            self.yaw_goal = None
        else:
            a.set_heading(b, now + math.copysign(step, err))

    def _arrived(self) -> bool:
        """PX4's MissionBlock on the vehicle's position, whatever its trajectory reference still has to fly: a
        takeoff on altitude alone (NAV_MC_ALT_RAD below it, px4/flight.py ``takeoff_reached``), any other item
        within its acceptance radius horizontally (param2, else NAV_ACC_RAD) and NAV_MC_ALT_RAD vertically."""
        v = self.v
        x = v.arrays.position(v.index)
        tx, ty, tz = self.target
        if self.phase is MissionPhase.TAKEOFF:
            return self.p.takeoff_reached(tz)
        alt_ok = abs(x[2] - tz) <= v.params["NAV_MC_ALT_RAD"]
        return alt_ok and math.hypot(x[0] - tx, x[1] - ty) <= self.radius

    def _reached(self, it: MissionItem) -> None:
        v = self.v
        v.mission_protocol.send_reached(it.seq)
        if it.command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self.complete = True
            self.phase = MissionPhase.DONE
            self.p.mission_rtl()
            self.announce()
            return
        if it.command == mavlink.MAV_CMD_NAV_LOITER_UNLIM:
            self.phase = MissionPhase.LOITER
            return
        hold = it.param(1) if it.command in (mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_TIME) else 0.0
        if math.isfinite(hold) and hold > 0:
            self.phase = MissionPhase.HOLD
            self.hold_until = v.clock() + hold
        else:
            self._go(self.seq + 1)

    def _land(self) -> None:
        v = self.v
        x = v.arrays.position(v.index)
        tx, ty, _ = self.target  # on the item's position (the reference, not where the vehicle lags)
        self.phase = MissionPhase.LAND
        v.arrays.ramp(v.index, (tx, ty, x[2]), (tx, ty, LAND_Z), v.params["MPC_LAND_SPEED"])

    def touchdown(self) -> None:
        """Ground contact while landing on a NAV_LAND item: the item is reached, the mission is complete."""
        if self.phase is MissionPhase.LAND:
            self.v.mission_protocol.send_reached(self.seq)
            self.complete = True
            self.phase = MissionPhase.DONE
            self.announce()

    def _finish(self) -> None:
        self.complete = True
        self.phase = MissionPhase.DONE
        self.v.say(mavlink.MAV_SEVERITY_INFO, "Mission finished, loitering")
        self.p.hold_or_idle(self.target if self.started else None)
        self.announce()
