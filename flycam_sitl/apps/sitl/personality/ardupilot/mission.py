"""ArduCopter's AUTO mode (ModeAuto over AP_Mission): the stored mission flown from item 1; item 0 is home.

- NAV_TAKEOFF: climb vertically to param7 m (relative); already above it: reached at once.
- NAV_WAYPOINT: fly there (an AC_WPNav S-curve leg, WPNAV_SPEED or the last DO_CHANGE_SPEED), reached once it is over
  and the vehicle inside WPNAV_RADIUS (cm),
  then hold param1 s; lat/lon 0 = the current destination, altitude 0 = the current altitude (ArduPilot's defaults).
- NAV_LOITER_TIME: fly there, hold param1 s; NAV_LOITER_UNLIM: fly there and stay.
- NAV_LAND: fly over lat/lon (0: land here), then descend as the LAND mode; reached on the ground.
- NAV_RETURN_TO_LAUNCH: RTL inside AUTO (the mode stays AUTO, as ModeAuto's RTL sub-mode); reached on the ground.
- DO_CHANGE_SPEED (param1 0/1 horizontal, 2 climb, 3 descent; param2 m/s), DO_JUMP (param1 target, param2 repeats,
  -1 forever); other DO_/CONDITION_ items are skipped.
Each command started says "Mission: <seq> <type>"; a NAV item done sends MISSION_ITEM_REACHED (waypoints also
"Reached command #<seq>"). End of the mission: hover where it is in AUTO, or, on the ground, disarm.
On the ground AUTO waits (motors idle) until it is "auto-armed": MAV_CMD_MISSION_START, a GUIDED takeoff earlier in
the flight, or AUTO_OPTIONS bit 1 (take off without raising the throttle; set by default here, as the simulator has
no throttle stick to raise). AUTO_OPTIONS bit 0 allows arming in AUTO.
"""

from __future__ import annotations

import enum
import math
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.mission import MissionItem

if TYPE_CHECKING:
    from flycam_sitl.apps.sitl.personality.ardupilot.auto import ArduAuto

FIRST = 1  # AP_MISSION_FIRST_REAL_COMMAND: item 0 is home
AUTO_ALLOW_ARMING, AUTO_TAKEOFF_NO_THROTTLE = 1, 2  # AUTO_OPTIONS bits
MAX_DO_STEPS = 1000  # DO items followed in one go (a DO_JUMP loop without a NAV item stops there)
_CMD = mavlink.enums["MAV_CMD"]
#: AP_Mission's command names in "Mission: <seq> <type>"
TYPE_NAMES = {
    mavlink.MAV_CMD_NAV_WAYPOINT: "WP", mavlink.MAV_CMD_NAV_TAKEOFF: "Takeoff", mavlink.MAV_CMD_NAV_LAND: "Land",
    mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: "RTL", mavlink.MAV_CMD_NAV_LOITER_TIME: "LoitTime",
    mavlink.MAV_CMD_NAV_LOITER_UNLIM: "LoitUnlim", mavlink.MAV_CMD_DO_JUMP: "Jump",
    mavlink.MAV_CMD_DO_CHANGE_SPEED: "ChangeSpeed",
}  # fmt: skip
NAV = frozenset(c for c in TYPE_NAMES if c < mavlink.MAV_CMD_NAV_LAST)
_MOVES = (mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_TIME, mavlink.MAV_CMD_NAV_LOITER_UNLIM)


class AutoPhase(enum.Enum):
    """What the current NAV item is doing (ModeAuto's sub-modes, coarsely)."""

    IDLE = 0  # not in AUTO, or AUTO waiting on the ground to be auto-armed
    TAKEOFF = 1
    MOVE = 2  # to a waypoint / loiter point / the point over a NAV_LAND
    HOLD = 3  # at the item for its delay
    LOITER = 4  # NAV_LOITER_UNLIM: there until the mission changes
    LAND = 5  # NAV_LAND descending
    RTL = 6  # NAV_RETURN_TO_LAUNCH running the RTL legs
    DONE = 7  # mission complete: hovering in AUTO, or landed


class ArduMissionRunner:
    """The AUTO state of one vehicle: current NAV item, phase, DO_JUMP counters."""

    def __init__(self, p: ArduAuto) -> None:
        self.p = p
        self.v = p.v
        self.seq = FIRST
        self.phase = AutoPhase.IDLE
        self.started = False  # AP_Mission RUNNING (or paused after running)
        self.complete = False
        self.auto_armed = False  # ArduCopter's ap.auto_armed: AUTO may leave the ground
        self.hold_until = 0.0
        self.jumps: dict[int, int] = {}
        self.target = (0.0, 0.0, 0.0)

    # ---------------------------------------------------------------- state
    def items(self) -> list[MissionItem]:
        return self.v.mission.mission()

    def has_mission(self) -> bool:
        """More than the home item (ArduPilot's num_commands() > 1)."""
        return len(self.items()) > FIRST

    def first_nav(self) -> int | None:
        """The first NAV command from item 1 (DO items skipped), as AP_Mission::starts_with_takeoff_cmd looks."""
        return next((it.command for it in self.items()[FIRST:] if it.command in NAV), None)

    def status(self) -> tuple[int, int]:
        """(seq, MISSION_STATE) for MISSION_CURRENT."""
        if not self.has_mission():
            return 0, int(mavlink.MISSION_STATE_NO_MISSION)
        if self.complete:
            return self.seq, int(mavlink.MISSION_STATE_COMPLETE)
        if not self.started:
            return self.seq, int(mavlink.MISSION_STATE_NOT_STARTED)
        return self.seq, int(mavlink.MISSION_STATE_ACTIVE if self.in_auto() else mavlink.MISSION_STATE_PAUSED)

    def in_auto(self) -> bool:
        return self.p.is_auto() and self.v.armed and self.phase is not AutoPhase.IDLE

    def reset(self) -> None:
        """A new mission (or a clear): from item 1, counters cleared."""
        self.seq = FIRST
        self.started = self.complete = False
        self.jumps = {}

    def set_current(self, seq: int) -> bool:
        """MISSION_SET_CURRENT: 0 means the first item; at once if AUTO is flying, else for the next start."""
        seq = max(seq, FIRST)
        if seq >= len(self.items()):
            return False
        self.seq, self.complete = seq, False
        if self.in_auto():
            self._go(seq)
        return True

    # ---------------------------------------------------------------- flying
    def start_or_resume(self) -> None:
        """Armed in AUTO: start (or, after a pause, resume at the current item; after completion, restart)."""
        v = self.v
        if v.landed() and not (self.auto_armed or int(v.params["AUTO_OPTIONS"]) & AUTO_TAKEOFF_NO_THROTTLE):
            self.phase = AutoPhase.IDLE
            self.p.hold_or_idle()
            return
        if self.complete or not self.started:
            self.reset()
        self.started = True
        self._go(self.seq)

    def pause(self) -> None:
        if self.phase is not AutoPhase.DONE:
            self.phase = AutoPhase.IDLE

    def _go(self, seq: int) -> None:
        """Run DO items from seq up to the next NAV item and start it (or exit the mission)."""
        items = self.items()
        for _ in range(MAX_DO_STEPS):
            if not FIRST <= seq < len(items) or items[seq].command in NAV:
                break
            self._announce(items[seq])
            seq = self._do(items[seq], seq)
        self.seq = seq
        if FIRST <= seq < len(items) and items[seq].command in NAV:
            self._announce(items[seq])
            self._start(items[seq])
        else:
            self._exit()

    def _announce(self, it: MissionItem) -> None:
        name = TYPE_NAMES.get(it.command) or _CMD[it.command].name.removeprefix("MAV_CMD_")
        self.v.say(mavlink.MAV_SEVERITY_INFO, f"Mission: {it.seq} {name}")

    def _do(self, it: MissionItem, seq: int) -> int:
        """A DO item; returns the next sequence number."""
        if it.command == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            self.p.set_speed(it.param(1), it.param(2))
        elif it.command == mavlink.MAV_CMD_DO_JUMP and math.isfinite(it.param(1)) and math.isfinite(it.param(2)):
            runs, repeat = self.jumps.get(seq, 0), int(it.param(2))
            if repeat < 0 or runs < repeat:
                self.jumps[seq] = runs + 1
                return int(it.param(1))
        return seq + 1

    def _where(self, it: MissionItem) -> tuple[float, float, float]:
        """The item's point (NED from home): lat/lon 0 = the current destination, altitude 0 = the current one."""
        v = self.v
        here = self.p.reference()
        if it.lat is None or it.lon is None:
            north, east = here[0], here[1]
        else:
            north, east = v.local_frame.to_local(it.lat, it.lon, v.home_alt)[:2]
        if it.alt == 0.0 or not math.isfinite(it.alt):
            return (north, east, here[2])
        return (north, east, -it.alt if it.alt_relative else v.home_alt - it.alt)

    def _start(self, it: MissionItem) -> None:
        p, v = self.p, self.v
        target = self.target = self._where(it)
        if it.command == mavlink.MAV_CMD_NAV_TAKEOFF:
            alt = -target[2]
            self.target = (target[0], target[1], target[2])
            if -v.arrays.position(v.index)[2] >= alt - 0.1:
                self._reached(it)
                return
            self.phase = AutoPhase.TAKEOFF
            p.auto_climb(alt)
        elif it.command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self.phase = AutoPhase.RTL
            p.auto_rtl()
        elif it.command == mavlink.MAV_CMD_NAV_LAND and it.lat is None:
            self._land()
        else:
            self.phase = AutoPhase.MOVE
            if it.command == mavlink.MAV_CMD_NAV_LAND:
                target = self.target = (target[0], target[1], p.reference()[2])
            p.auto_move(target)

    # ---------------------------------------------------------------- progress (10 Hz, armed, in AUTO)
    def tick(self, t: float) -> None:
        v = self.v
        if self.phase is AutoPhase.HOLD and t >= self.hold_until:
            self._next()
        if self.phase not in (AutoPhase.TAKEOFF, AutoPhase.MOVE) or v.arrays.ramp_active[v.index]:
            return
        items = self.items()
        if not FIRST <= self.seq < len(items):
            self._exit()
            return
        it = items[self.seq]
        x = v.arrays.position(v.index)
        if self.phase is AutoPhase.MOVE and math.dist(x, self.target) > v.params["WPNAV_RADIUS"] * 0.01:
            return
        if it.command == mavlink.MAV_CMD_NAV_LAND:
            self._land()
        else:
            self._reached(it)

    def _reached(self, it: MissionItem) -> None:
        v = self.v
        if it.command == mavlink.MAV_CMD_NAV_LOITER_UNLIM:
            self.phase = AutoPhase.LOITER
            return
        delay = it.param(1) if it.command in (mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_TIME) else 0
        if self.phase is not AutoPhase.HOLD and math.isfinite(delay) and delay > 0:
            self.phase = AutoPhase.HOLD
            self.hold_until = v.clock() + delay
            return
        self._done(it.seq)
        if it.command == mavlink.MAV_CMD_NAV_WAYPOINT:
            v.say(mavlink.MAV_SEVERITY_INFO, f"Reached command #{it.seq}")
        self._go(it.seq + 1)

    def _next(self) -> None:
        items = self.items()
        if FIRST <= self.seq < len(items):
            self._reached(items[self.seq])
        else:
            self._exit()

    def _done(self, seq: int) -> None:
        self.v.mission_protocol.send_reached(seq)

    def _land(self) -> None:
        self.phase = AutoPhase.LAND
        self.p.auto_land()

    def touchdown(self) -> None:
        """Ground contact while landing (NAV_LAND or NAV_RETURN_TO_LAUNCH): the item is reached, mission complete."""
        if self.phase in (AutoPhase.LAND, AutoPhase.RTL):
            self._done(self.seq)
            self.complete = True
            self.phase = AutoPhase.DONE

    def _exit(self) -> None:
        """ModeAuto::exit_mission: hover here in AUTO, or disarm if on the ground."""
        self.complete = True
        self.phase = AutoPhase.DONE
        self.seq = min(self.seq, max(len(self.items()) - 1, FIRST))
        v = self.v
        if v.landed():
            v.disarm(False, "mission exit")
        else:
            self.p.hold_or_idle(self.target if self.started else None)
