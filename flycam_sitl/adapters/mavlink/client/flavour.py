"""What differs between autopilots, as seen by a companion computer: one *flavour* object per autopilot family.

A flavour decodes HEARTBEAT.custom_mode into a flavour-independent :class:`ModeKind`, says how to request a mode
(DO_SET_MODE parameters) and how to command a take-off (parameters to set, NAV_TAKEOFF parameters). The link picks
the flavour from HEARTBEAT.autopilot (:func:`flavour_for`); the agent only ever compares ModeKinds and
:class:`LandedState` members. PX4 is the only flavour implemented: an ArduPilot flavour (custom_mode = Copter mode
number, GUIDED = 4 as the companion-control mode, NAV_TAKEOFF with the altitude in param7 and no parameter) would be
a second instance of the same interface registered in ``_BY_AUTOPILOT``, not a branch in the agent.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Protocol

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.modes import (
    MAIN_AUTO,
    MAIN_OFFBOARD,
    SUB_LAND,
    SUB_LOITER,
    SUB_READY,
    SUB_RTL,
    SUB_TAKEOFF,
    px4_mode_name,
)


class ModeKind(enum.Enum):
    """Flavour-independent kinds of flight mode. OFFBOARD = the mode in which the autopilot follows the companion's
    setpoint stream (PX4 Offboard; ArduCopter Guided); HOLD = hover in place (PX4 Hold/Loiter)."""

    OFFBOARD = "OFFBOARD"
    HOLD = "HOLD"
    TAKEOFF = "TAKEOFF"
    LAND = "LAND"
    RTL = "RTL"
    READY = "READY"
    OTHER = "OTHER"


class LandedState(enum.IntEnum):
    """MAV_LANDED_STATE of EXTENDED_SYS_STATE."""

    UNDEFINED = mavlink.MAV_LANDED_STATE_UNDEFINED
    ON_GROUND = mavlink.MAV_LANDED_STATE_ON_GROUND
    IN_AIR = mavlink.MAV_LANDED_STATE_IN_AIR
    TAKEOFF = mavlink.MAV_LANDED_STATE_TAKEOFF
    LANDING = mavlink.MAV_LANDED_STATE_LANDING

    @classmethod
    def of(cls, value: int) -> LandedState:
        try:
            return cls(value)
        except ValueError:
            return cls.UNDEFINED


class NoModeTable(ValueError):
    """The autopilot's flavour cannot request this mode kind."""


class Flavour(Protocol):
    """What the client needs to know of one autopilot family."""

    @property
    def name(self) -> str: ...

    def kind(self, custom_mode: int) -> ModeKind: ...

    def mode_name(self, custom_mode: int) -> str: ...

    def set_mode_params(self, kind: ModeKind) -> tuple[float, float]: ...

    def takeoff_params(self, altitude_m: float) -> list[tuple[str, float]]: ...

    def takeoff_command(self, altitude_m: float) -> tuple[float, ...]: ...


@dataclass(frozen=True)
class Px4Flavour:
    """PX4 (px4_custom_mode.h): custom_mode = main << 16 | sub << 24; OFFBOARD = main 6; AUTO sub modes."""

    name: str = "PX4"
    #: parameter that sets the NAV_TAKEOFF altitude (NaN altitude in the command)
    takeoff_altitude_param: str = "MIS_TAKEOFF_ALT"

    def kind(self, custom_mode: int) -> ModeKind:
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        if main == MAIN_OFFBOARD:
            return ModeKind.OFFBOARD
        if main == MAIN_AUTO:
            return _PX4_AUTO_KINDS.get(sub, ModeKind.OTHER)
        return ModeKind.OTHER

    def mode_name(self, custom_mode: int) -> str:
        return px4_mode_name(custom_mode)

    def set_mode_params(self, kind: ModeKind) -> tuple[float, float]:
        """(param2, param3) of DO_SET_MODE (param1 = CUSTOM_MODE_ENABLED [| SAFETY_ARMED])."""
        for sub, k in _PX4_AUTO_KINDS.items():
            if k is kind:
                return float(MAIN_AUTO), float(sub)
        if kind is ModeKind.OFFBOARD:
            return float(MAIN_OFFBOARD), 0.0
        raise NoModeTable(f"PX4 has no mode of kind {kind.name}")

    def takeoff_params(self, altitude_m: float) -> list[tuple[str, float]]:
        return [(self.takeoff_altitude_param, altitude_m)]

    def takeoff_command(self, altitude_m: float) -> tuple[float, ...]:
        """NAV_TAKEOFF params 1-7: PX4 climbs to MIS_TAKEOFF_ALT when the altitude (param7) is NaN."""
        return (0.0, 0.0, 0.0, math.nan, math.nan, math.nan, math.nan)


_PX4_AUTO_KINDS = {SUB_LOITER: ModeKind.HOLD, SUB_TAKEOFF: ModeKind.TAKEOFF, SUB_LAND: ModeKind.LAND,
                   SUB_RTL: ModeKind.RTL, SUB_READY: ModeKind.READY}  # fmt: skip


@dataclass(frozen=True)
class UnknownFlavour:
    """An autopilot without a mode table here: every mode is OTHER and no mode can be requested."""

    autopilot: int
    name: str = "unknown"

    def kind(self, custom_mode: int) -> ModeKind:
        return ModeKind.OTHER

    def mode_name(self, custom_mode: int) -> str:
        return f"custom {custom_mode}"

    def set_mode_params(self, kind: ModeKind) -> tuple[float, float]:
        raise NoModeTable(f"autopilot type {self.autopilot}: no mode table (only PX4 is implemented)")

    def takeoff_params(self, altitude_m: float) -> list[tuple[str, float]]:
        return []

    def takeoff_command(self, altitude_m: float) -> tuple[float, ...]:
        raise NoModeTable(f"autopilot type {self.autopilot}: take-off not implemented (only PX4 is)")


PX4 = Px4Flavour()
_BY_AUTOPILOT: dict[int, Flavour] = {mavlink.MAV_AUTOPILOT_PX4: PX4}


def flavour_for(autopilot: int) -> Flavour:
    """The flavour of a HEARTBEAT.autopilot value (MAV_AUTOPILOT)."""
    return _BY_AUTOPILOT.get(autopilot) or UnknownFlavour(autopilot)
