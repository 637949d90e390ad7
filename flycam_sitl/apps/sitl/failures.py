"""Injected failures of one vehicle (MAV_CMD_INJECT_FAILURE, PX4's SYS_FAILURE_EN) and what they do to the fleet.

The state is a typed dataclass per vehicle (:class:`FailureState`); its effects are applied where they act:
motors through the fleet's per-rotor health array (core/sim.py ``motor_health``), GPS in the reported estimate
(:func:`failed_estimate`, called when the fleet builds its telemetry snapshot), the MAVLink signal by muting the
vehicle's links, the battery's monitoring in the fleet's battery model (apps/sitl/battery.py ``inject_failure``).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

#: m/s of the horizontal drift of the reported position while the GPS is off (dead reckoning on the IMU)
GPS_OFF_DRIFT_MPS = (0.3, -0.2)
#: GPS_RAW_INT (fix type, eph cm, epv cm, satellites) while the GPS is off
GPS_OFF_FIX = (int(mavlink.GPS_FIX_TYPE_NO_FIX), 9999, 9999, 0)
GPS_GOOD_FIX = (int(mavlink.GPS_FIX_TYPE_3D_FIX), 80, 120, 12)
N_ROTORS = 4


class FailureUnit(enum.IntEnum):
    """MAVLink FAILURE_UNIT values the SITL knows (others are UNSUPPORTED)."""

    SENSOR_GPS = mavlink.FAILURE_UNIT_SENSOR_GPS
    SYSTEM_BATTERY = mavlink.FAILURE_UNIT_SYSTEM_BATTERY
    SYSTEM_MOTOR = mavlink.FAILURE_UNIT_SYSTEM_MOTOR
    SYSTEM_MAVLINK_SIGNAL = mavlink.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL


class FailureType(enum.IntEnum):
    """MAVLink FAILURE_TYPE values."""

    OK = mavlink.FAILURE_TYPE_OK
    OFF = mavlink.FAILURE_TYPE_OFF
    STUCK = mavlink.FAILURE_TYPE_STUCK
    GARBAGE = mavlink.FAILURE_TYPE_GARBAGE
    WRONG = mavlink.FAILURE_TYPE_WRONG
    SLOW = mavlink.FAILURE_TYPE_SLOW
    DELAYED = mavlink.FAILURE_TYPE_DELAYED
    INTERMITTENT = mavlink.FAILURE_TYPE_INTERMITTENT


#: the failure types each unit simulates besides OK
SUPPORTED: dict[FailureUnit, tuple[FailureType, ...]] = {
    FailureUnit.SENSOR_GPS: (FailureType.OFF, FailureType.STUCK),
    FailureUnit.SYSTEM_MOTOR: (FailureType.OFF,),
    FailureUnit.SYSTEM_MAVLINK_SIGNAL: (FailureType.OFF,),
    FailureUnit.SYSTEM_BATTERY: (FailureType.OFF,),
}


@dataclass
class GpsFault:
    """An injected GPS failure: OFF (no fix, the estimate drifts) or STUCK (fix kept, position frozen)."""

    kind: FailureType
    since: float  # sim time of the injection (s)
    frozen: tuple[float, float, float]  # reported position (local NED) when it was injected


@dataclass
class FailureState:
    """The failures injected into one vehicle (all cleared by FAILURE_TYPE_OK per unit, or by a reboot)."""

    gps: GpsFault | None = None
    motors_off: int = 0  # bit i: rotor i + 1 off
    mavlink_off: bool = False
    position_lost: bool = False  # the personality already reacted to the loss of the position estimate
    history: list[tuple[float, FailureUnit, FailureType, int]] = field(default_factory=list)

    def motor_health(self) -> np.ndarray:
        """(4,) rotor thrust factors: 0 where the motor is off."""
        return np.array([0.0 if self.motors_off >> i & 1 else 1.0 for i in range(N_ROTORS)])

    @property
    def gps_ok(self) -> bool:
        return self.gps is None

    def gps_off_for(self, now: float) -> float:
        """Seconds the GPS has been OFF (0 if it is not)."""
        if self.gps is None or self.gps.kind is not FailureType.OFF:
            return 0.0
        return max(0.0, now - self.gps.since)


def apply_motor(state: FailureState, ftype: FailureType, instance: int) -> bool:
    """Motor ``instance`` (1..4; 0 = all) OFF or OK; False if the instance does not exist."""
    if not 0 <= instance <= N_ROTORS:
        return False
    mask = (1 << N_ROTORS) - 1 if instance == 0 else 1 << (instance - 1)
    state.motors_off = state.motors_off | mask if ftype is FailureType.OFF else state.motors_off & ~mask
    return True


def failed_estimate(faults: dict[int, GpsFault], x: np.ndarray, gps: list[tuple[int, int, int, int]] | None,
                    now: float) -> tuple[np.ndarray, list[tuple[int, int, int, int]] | None]:
    """The reported positions (B, 3) and GPS fix list with the GPS faults applied (``x`` is not modified)."""
    if not faults:
        return x, gps
    x = x.copy()
    fixes = list(gps) if gps is not None else [GPS_GOOD_FIX] * x.shape[0]
    for b, f in faults.items():
        if f.kind is FailureType.STUCK:
            x[b] = f.frozen
            continue
        dt = max(0.0, now - f.since)
        x[b, 0] += GPS_OFF_DRIFT_MPS[0] * dt
        x[b, 1] += GPS_OFF_DRIFT_MPS[1] * dt
        fixes[b] = GPS_OFF_FIX
    return x, fixes


def finite_instance(value: float) -> int | None:
    """FAILURE instance (param3): a whole number 0..255, NaN = 0; None if malformed."""
    if math.isnan(value):
        return 0
    if not math.isfinite(value) or value < 0 or value > 255 or value != int(value):
        return None
    return int(value)
