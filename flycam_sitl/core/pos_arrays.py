"""The envelope's per-vehicle arrays: its command (what the autopilot was told) and its memory between frames.

Both are packed float64 arrays of shape (B, N) with named offsets (C_*, M_*), wrapped in typed dataclasses whose
properties are views. core/pos_control.py reads them in its kernel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from typing import ClassVar, Self

import numpy as np
from numpy.typing import NDArray

# the kernels compile these offsets in, and core/_jit.py keys the numba cache on the files that import it
from flycam_sitl.core._jit import inline_jit as _cache_key  # noqa: F401
from flycam_sitl.core.scurve import PROFILE_SIZE
from flycam_sitl.core.trajectory import TRAJ_SIZE

F64 = NDArray[np.float64]


class EnvelopeMode(IntEnum):
    OFF = 0  # pass-through: the base setpoint goes to Lee unchanged
    OFFBOARD = 1  # position and/or velocity (+ acceleration feed-forward) per axis, PX4's offboard path
    AUTO = 2  # goto / waypoint / takeoff / land: jerk-limited trajectory to the target position


# command layout, (B, COMMAND_SIZE)
C_MODE = 0
C_POS = slice(1, 4)  # NED position setpoint (OFFBOARD) or target (AUTO)
C_VEL = slice(4, 7)  # OFFBOARD velocity setpoint / feed-forward
C_ACC = slice(7, 10)  # OFFBOARD acceleration feed-forward
C_POS_USED = slice(10, 13)  # OFFBOARD: 1 where the axis is position-controlled
C_VEL_USED = slice(13, 16)  # OFFBOARD: 1 where the axis has a velocity setpoint
C_SPEED_XY, C_SPEED_UP, C_SPEED_DN = 16, 17, 18  # AUTO speeds; NaN or <= 0 = MPC_XY_CRUISE / MPC_Z_V_AUTO_UP / _DN
C_FREE = slice(19, 22)  # OFFBOARD: 1 where the axis is acceleration-only (no velocity loop: PX4's NaN velocity)
C_TKO_RAMP = 22  # AUTO: > 0 = a takeoff, its MPC_TKO_RAMP_T (s): the climb-speed limit ramps up (PX4's Takeoff)
#: AUTO: > 0 = ArduPilot's position-controller command model (core/ap_shaper.py) with these jerks (m/s^3), horizontal
#: and vertical; 0 = PX4's jerk-limited smoothing (core/trajectory.py)
C_AP_JERK_XY, C_AP_JERK_Z = 23, 24
#: AUTO takeoff (C_TKO_RAMP > 0): NED z of MPC_LAND_ALT1 above the ground. Below it PX4's FlightTaskAuto climbs with
#: the acceleration MPC_TKO_SPEED / MPC_TKO_RAMP_T (at most MPC_ACC_UP_MAX) and its reference pinned to the
#: vehicle's altitude; NaN = no such limit
C_TKO_CEIL = 25
#: AUTO: an S-curve leg (ArduPilot's AC_WPNav, core/scurve.py) when its profile's T_end > 0: the profile
#: (scurve.PROFILE_SIZE), the leg's origin and destination (NED) and the time constant (s) of the legs' time scaler
#: (WPNAV_ACCEL / WPNAV_JERK; 0 = the legs' time runs at the clock's rate). A second leg (its profile's T_end > 0)
#: from that destination to the target C_POS follows as AC_WPNav's next leg after a fast waypoint: it starts while
#: the first decelerates once the blend's midpoint is within the corner limits C_SC_CORNER (WPNAV_RADIUS, the corner
#: acceleration, WPNAV_ACCEL_Z, each leg's speed limit along its track), or when the first is over
C_SC = slice(26, 26 + PROFILE_SIZE)
C_SC_ORIGIN = slice(C_SC.stop, C_SC.stop + 3)
C_SC_TC = C_SC_ORIGIN.stop
C_SC_VIA = slice(C_SC_TC + 1, C_SC_TC + 4)
C_SC2 = slice(C_SC_VIA.stop, C_SC_VIA.stop + PROFILE_SIZE)
C_SC_CORNER = slice(C_SC2.stop, C_SC2.stop + 5)  # radius, corner accel, vertical accel, speed limit 1, 2
COMMAND_SIZE = C_SC_CORNER.stop
CP0, CV0, CA0, CPU0, CVU0 = C_POS.start, C_VEL.start, C_ACC.start, C_POS_USED.start, C_VEL_USED.start
CF0 = C_FREE.start

# memory layout, (B, MEMORY_SIZE)
M_INT, M_VDOT, M_PREV_V = 0, 3, 6  # velocity integral (m/s^2), filtered dv/dt, last velocity
M_POS, M_VEL, M_ACC = 9, 12, 15  # last valid command
M_TRAJ = 18  # AUTO reference p, v, a and the last desired velocity (TRAJ_SIZE)
M_ACTIVE = M_TRAJ + TRAJ_SIZE  # mode of the last frame (0 = inactive: the next active frame starts afresh)
M_HOLD = M_ACTIVE + 1  # last finite vehicle position
M_VEL_SP = M_HOLD + 3  # the limited velocity setpoint of the last frame (for POSITION_TARGET_LOCAL_NED)
M_TKO = M_VEL_SP + 3  # takeoff ramp progress (< 0 while spooling up, 1 = done)
M_SC_TIME = M_TKO + 1  # S-curve leg: time along its profile (s)
M_SC_SCALE = M_TKO + 2  # S-curve leg: the filtered rate of that time (AC_WPNav's _track_dt_scalar, 0..1)
M_SC2_TIME = M_TKO + 3  # S-curve: time along the second leg's profile (s; < 0 = not started)
MEMORY_SIZE = M_TKO + 4

def _column(index: int | slice) -> property:
    return property(lambda self: self.data[:, index])


@dataclass
class _Packed:
    """A packed (B, SIZE) float64 array; subclasses name its columns."""

    SIZE: ClassVar[int]
    data: F64

    def __post_init__(self) -> None:
        if self.data.ndim != 2 or self.data.shape[1] != self.SIZE or self.data.dtype != np.float64:
            raise ValueError(f"{type(self).__name__} data must be float64 of shape (B, {self.SIZE}), "
                             f"got {self.data.shape}")

    @property
    def batch(self) -> int:
        return int(self.data.shape[0])

    def copy(self) -> Self:
        return type(self)(self.data.copy())


@dataclass
class EnvelopeCommand(_Packed):
    """What the autopilot was told, per vehicle (packed; the properties are views into ``data``)."""

    SIZE: ClassVar[int] = COMMAND_SIZE

    @classmethod
    def create(cls, batch: int) -> EnvelopeCommand:
        """Every vehicle OFF (pass-through), AUTO speeds at their parameter defaults."""
        data = np.zeros((batch, COMMAND_SIZE))
        data[:, C_SPEED_XY:C_SPEED_DN + 1] = np.nan
        data[:, C_TKO_RAMP] = np.nan
        data[:, C_TKO_CEIL] = np.nan
        return cls(data)

    mode = _column(C_MODE)
    pos = _column(C_POS)
    vel = _column(C_VEL)
    acc = _column(C_ACC)
    pos_used = _column(C_POS_USED)
    vel_used = _column(C_VEL_USED)
    speed_xy = _column(C_SPEED_XY)
    speed_up = _column(C_SPEED_UP)
    speed_dn = _column(C_SPEED_DN)
    free = _column(C_FREE)
    takeoff_ramp = _column(C_TKO_RAMP)
    takeoff_ceiling = _column(C_TKO_CEIL)
    scurve = _column(C_SC)
    scurve_next = _column(C_SC2)

    def set_offboard(self, b: int, pos: tuple[float | None, float | None, float | None] = (None, None, None),
                     vel: tuple[float | None, float | None, float | None] = (None, None, None),
                     acc: tuple[float, float, float] = (0.0, 0.0, 0.0),
                     free: tuple[bool, bool, bool] = (False, False, False)) -> None:
        """Vehicle b in OFFBOARD; None leaves an axis without position (or velocity) setpoint (held at zero
        velocity), ``free`` axes have no velocity loop at all: the acceleration alone (PX4's ALTCTL tilt)."""
        row = self.data[b]
        row[C_FREE] = free
        row[C_MODE] = EnvelopeMode.OFFBOARD
        row[C_POS] = [math.nan if p is None else p for p in pos]
        row[C_VEL] = [0.0 if q is None else q for q in vel]
        row[C_POS_USED] = [p is not None for p in pos]
        row[C_VEL_USED] = [q is not None for q in vel]
        row[C_ACC] = acc

    def set_auto(self, b: int, target: tuple[float, float, float], speed_xy: float = math.nan,
                 speed_up: float = math.nan, speed_dn: float = math.nan, takeoff_ramp: float = math.nan,
                 ap_jerk: tuple[float, float] = (0.0, 0.0)) -> None:  # fmt: skip
        """Vehicle b in AUTO toward ``target`` (NED); speeds NaN = the MPC_* defaults; ``takeoff_ramp`` > 0: a
        takeoff whose climb-speed limit ramps up over that many seconds (the memory's M_TKO is its progress);
        ``ap_jerk`` (horizontal, vertical m/s^3) > 0: ArduPilot's position-controller command model instead of PX4's
        smoothing."""
        row = self.data[b]
        row[C_MODE] = EnvelopeMode.AUTO
        row[C_POS] = target
        row[C_SPEED_XY], row[C_SPEED_UP], row[C_SPEED_DN] = speed_xy, speed_up, speed_dn
        row[C_TKO_RAMP] = takeoff_ramp
        row[C_TKO_CEIL] = math.nan
        row[C_AP_JERK_XY], row[C_AP_JERK_Z] = ap_jerk
        row[C_SC] = 0.0
        row[C_SC2] = 0.0

    def set_scurve(self, b: int, origin: tuple[float, float, float], via: tuple[float, float, float],
                   profiles: F64, time_constant: float, corner: tuple[float, float, float, float, float]) -> None:
        """Vehicle b's AUTO command (just written by :meth:`set_auto`) is an S-curve leg from ``origin`` to ``via``
        and, if ``via`` is not the target, a second from ``via`` to the target: ``profiles`` (2, PROFILE_SIZE) (the
        second all zero for none, core/scurve.py), the time scaler's ``time_constant`` (s, 0 = none) and the
        ``corner`` limits (C_SC_CORNER); the caller restarts the legs' time (:meth:`EnvelopeMemory.start_scurve`)."""
        row = self.data[b]
        row[C_SC] = profiles[0]
        row[C_SC_ORIGIN] = origin
        row[C_SC_TC] = time_constant
        row[C_SC_VIA] = via
        row[C_SC2] = profiles[1]
        row[C_SC_CORNER] = corner


@dataclass
class EnvelopeMemory(_Packed):
    """What the stage carries between frames per vehicle: (B, MEMORY_SIZE), zeros = every vehicle fresh."""

    SIZE: ClassVar[int] = MEMORY_SIZE

    @classmethod
    def create(cls, batch: int) -> EnvelopeMemory:
        return cls(np.zeros((batch, MEMORY_SIZE)))

    def start_scurve(self, b: int) -> None:
        """Vehicle b's S-curve legs start: the first's time at 0, running at the clock's rate, the second's not yet."""
        self.data[b, M_SC_TIME] = 0.0
        self.data[b, M_SC_SCALE] = 1.0
        self.data[b, M_SC2_TIME] = -1.0

    integral = _column(slice(M_INT, M_INT + 3))
    trajectory = _column(slice(M_TRAJ, M_TRAJ + TRAJ_SIZE))
    velocity_setpoint = _column(slice(M_VEL_SP, M_VEL_SP + 3))
    takeoff_progress = _column(M_TKO)
    scurve_time = _column(M_SC_TIME)
    scurve_next_time = _column(M_SC2_TIME)
