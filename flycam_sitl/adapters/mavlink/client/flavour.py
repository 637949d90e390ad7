"""What differs between autopilots, as seen by a companion computer: one *flavour* object per autopilot family.

A flavour decodes HEARTBEAT.custom_mode into a flavour-independent :class:`ModeKind`, says how to request a mode
(DO_SET_MODE parameters), how to command a take-off (parameters to set, NAV_TAKEOFF parameters, the mode to select
before arming) and what the autopilot streams unasked. The link picks the flavour from HEARTBEAT.autopilot
(:func:`flavour_for`); the agent only ever compares ModeKinds and :class:`LandedState` members and reads these
attributes, never the autopilot number. Two flavours: :class:`Px4Flavour` (PX4) and :class:`ArduPilotFlavour`
(ArduCopter: custom_mode = Copter mode number, GUIDED = the companion-control mode, NAV_TAKEOFF with the altitude in
param7, GUIDED before arming); any other autopilot gets :class:`UnknownFlavour`.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Protocol

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.copter_modes import CopterMode, copter_mode, copter_mode_name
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

    @property
    def arm_mode(self) -> ModeKind | None:
        """The mode to select before arming for a take-off (None: arm in whatever mode the vehicle is in)."""
        ...

    @property
    def offboard_stream_s(self) -> float:
        """Seconds of setpoint stream the autopilot wants before it accepts the OFFBOARD-kind mode."""
        ...

    @property
    def quiet_until_asked(self) -> bool:
        """True: the autopilot streams (almost) nothing until a client asks (ArduPilot), so ask for every stream,
        clock ones included."""
        ...

    @property
    def home_wait_s(self) -> float:
        """Wall seconds to wait for HOME_POSITION after connecting (ArduPilot has none before its EKF origin)."""
        ...

    def kind(self, custom_mode: int) -> ModeKind: ...

    def mode_name(self, custom_mode: int) -> str: ...

    def set_mode_params(self, kind: ModeKind) -> tuple[float, float]: ...

    @property
    def takeoff_uses_home(self) -> bool:
        """NAV_TAKEOFF's altitude is AMSL: the agent waits for HOME_POSITION before the take-off."""
        ...

    def takeoff_params(self, altitude_m: float) -> list[tuple[str, float]]: ...

    def takeoff_command(self, altitude_m: float, home_amsl_m: float | None = None) -> tuple[float, ...]: ...


@dataclass(frozen=True)
class Px4Flavour:
    """PX4 (px4_custom_mode.h): custom_mode = main << 16 | sub << 24; OFFBOARD = main 6; AUTO sub modes."""

    name: str = "PX4"
    arm_mode: ModeKind | None = None
    offboard_stream_s: float = 1.3  # PX4 wants the setpoint stream present > 1 s before OFFBOARD
    quiet_until_asked: bool = False
    home_wait_s: float = 10.0  # PX4 has its home from the first GPS fix
    #: parameter that sets the NAV_TAKEOFF altitude (NaN altitude in the command)
    takeoff_altitude_param: str = "MIS_TAKEOFF_ALT"
    takeoff_uses_home: bool = True  # NAV_TAKEOFF param7 is AMSL: the agent needs the home altitude first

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

    def takeoff_command(self, altitude_m: float, home_amsl_m: float | None = None) -> tuple[float, ...]:
        """NAV_TAKEOFF params 1-7: param7 = the altitude AMSL (home's + ``altitude_m``) when the home altitude is
        known: PX4 then reads no parameter (Takeoff::set_takeoff_position); else NaN, and PX4 climbs to its
        navigator's copy of MIS_TAKEOFF_ALT, which lags a PARAM_SET by up to 1 s (personality/px4/navigator_params.py
        reproduces it)."""
        if home_amsl_m is not None and math.isfinite(home_amsl_m) and math.isfinite(altitude_m):
            return (0.0, 0.0, 0.0, math.nan, math.nan, math.nan, float(home_amsl_m + altitude_m))
        return (0.0, 0.0, 0.0, math.nan, math.nan, math.nan, math.nan)


_PX4_AUTO_KINDS = {SUB_LOITER: ModeKind.HOLD, SUB_TAKEOFF: ModeKind.TAKEOFF, SUB_LAND: ModeKind.LAND,
                   SUB_RTL: ModeKind.RTL, SUB_READY: ModeKind.READY}  # fmt: skip


_COPTER_KINDS = {CopterMode.GUIDED: ModeKind.OFFBOARD, CopterMode.LOITER: ModeKind.HOLD,
                 CopterMode.BRAKE: ModeKind.HOLD, CopterMode.LAND: ModeKind.LAND, CopterMode.RTL: ModeKind.RTL,
                 CopterMode.SMART_RTL: ModeKind.RTL}  # fmt: skip
#: the mode requested for each kind (LOITER and SMART_RTL are only recognised): HOLD is BRAKE, which holds position
#: and altitude without RC; LOITER reads the throttle stick, at its minimum without RC, and lands (measured)
_COPTER_REQUEST = {ModeKind.OFFBOARD: CopterMode.GUIDED, ModeKind.HOLD: CopterMode.BRAKE,
                   ModeKind.LAND: CopterMode.LAND, ModeKind.RTL: CopterMode.RTL}  # fmt: skip


@dataclass(frozen=True)
class ArduPilotFlavour:
    """ArduCopter (ArduCopter/mode.h): custom_mode = Copter mode number; GUIDED (4) is the companion-control mode
    (ModeKind.OFFBOARD), LOITER (5) / BRAKE (17) are HOLD, BRAKE is the one requested (LOITER without RC sticks
    descends and lands: the throttle is at its minimum). No take-off mode: GUIDED, arm, NAV_TAKEOFF with the
    altitude in param7 (a NaN altitude crashes real ArduCopter SITL: never sent), no parameter. Streams are off until
    asked (SET_MESSAGE_INTERVAL). Setpoint loss: GUIDED keeps a velocity/acceleration target GUID_TIMEOUT (3 s), then
    brakes and hovers, staying in GUIDED (no failsafe mode change, unlike PX4's offboard loss)."""

    name: str = "ArduPilot"
    arm_mode: ModeKind | None = ModeKind.OFFBOARD
    offboard_stream_s: float = 0.0  # GUIDED takes targets at once (and is the take-off mode already)
    quiet_until_asked: bool = True
    home_wait_s: float = 90.0  # HOME_POSITION only once the EKF has an origin (~20 s after boot, later with several)
    takeoff_uses_home: bool = False  # param7 is relative to home

    def kind(self, custom_mode: int) -> ModeKind:
        mode = copter_mode(custom_mode)
        return ModeKind.OTHER if mode is None else _COPTER_KINDS.get(mode, ModeKind.OTHER)

    def mode_name(self, custom_mode: int) -> str:
        return copter_mode_name(custom_mode)

    def set_mode_params(self, kind: ModeKind) -> tuple[float, float]:
        """(param2, param3) of DO_SET_MODE: the Copter mode number, 0."""
        mode = _COPTER_REQUEST.get(kind)
        if mode is None:
            raise NoModeTable(f"ArduCopter has no mode of kind {kind.name} here")
        return float(mode.value), 0.0

    def takeoff_params(self, altitude_m: float) -> list[tuple[str, float]]:
        return []

    def takeoff_command(self, altitude_m: float, home_amsl_m: float | None = None) -> tuple[float, ...]:
        """NAV_TAKEOFF params 1-7: every one finite, param7 = altitude above home (m)."""
        if not (math.isfinite(altitude_m) and altitude_m > 0.0):
            raise NoModeTable(f"ArduCopter needs a finite positive take-off altitude, got {altitude_m}")
        return (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, float(altitude_m))


@dataclass(frozen=True)
class UnknownFlavour:
    """An autopilot without a mode table here: every mode is OTHER and no mode can be requested."""

    autopilot: int
    name: str = "unknown"
    arm_mode: ModeKind | None = None
    offboard_stream_s: float = 1.3
    quiet_until_asked: bool = False
    home_wait_s: float = 10.0
    takeoff_uses_home: bool = False

    def kind(self, custom_mode: int) -> ModeKind:
        return ModeKind.OTHER

    def mode_name(self, custom_mode: int) -> str:
        return f"custom {custom_mode}"

    def set_mode_params(self, kind: ModeKind) -> tuple[float, float]:
        raise NoModeTable(f"autopilot type {self.autopilot}: no mode table (PX4 and ArduPilot are implemented)")

    def takeoff_params(self, altitude_m: float) -> list[tuple[str, float]]:
        return []

    def takeoff_command(self, altitude_m: float, home_amsl_m: float | None = None) -> tuple[float, ...]:
        raise NoModeTable(f"autopilot type {self.autopilot}: take-off not implemented (PX4 and ArduPilot are)")


PX4 = Px4Flavour()
ARDUPILOT = ArduPilotFlavour()
_BY_AUTOPILOT: dict[int, Flavour] = {mavlink.MAV_AUTOPILOT_PX4: PX4, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA: ARDUPILOT}


def flavour_for(autopilot: int) -> Flavour:
    """The flavour of a HEARTBEAT.autopilot value (MAV_AUTOPILOT)."""
    return _BY_AUTOPILOT.get(autopilot) or UnknownFlavour(autopilot)
