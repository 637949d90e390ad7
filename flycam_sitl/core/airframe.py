"""Typed airframe description (mass, inertia, rotor geometry, limits, Lee gains) and its packed kernel form."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from flycam_sitl.core import mixer
from flycam_sitl.core.battery import BatterySpec
from flycam_sitl.core.layout import (
    P_ALLOC,
    P_ALLOC_INV,
    P_DRAG,
    P_FMAX,
    P_FMIN,
    P_GRAVITY,
    P_J,
    P_JINV,
    P_KOMEGA,
    P_KR,
    P_KV,
    P_KX,
    P_MASS,
    P_SIZE,
    P_TAU_MOTOR,
    block,
)

# the packed offsets are re-exported here, next to the airframe they describe (their table is core/layout.py)
__all__ = [
    "GRAVITY", "P_DRAG", "P_FMAX", "P_FMIN", "P_GRAVITY", "P_KOMEGA", "P_KR", "P_KV", "P_KX", "P_MASS", "P_SIZE",
    "P_TAU_MOTOR", "Airframe", "LeeGains",
]

F64 = NDArray[np.float64]

#: standard gravity of every airframe file in vehicles/ (m/s^2); an airframe may set its own
GRAVITY = 9.81


@dataclass(frozen=True)
class LeeGains:
    """Gains of the Lee, Leok & McClamroch 2010 SE(3) controller (absolute, not mass-normalised)."""

    k_x: float  # N/m
    k_v: float  # N s/m
    k_R: float  # N m  # noqa: N815
    k_Omega: float  # N m s  # noqa: N815


@dataclass(frozen=True)
class Airframe:
    """A quadrotor: rigid body of eq. 11, rotors of eq. 12 and the gains of its onboard controller."""

    name: str
    mass: float  # kg
    inertia: tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]  # kg m^2
    arm_length: float  # d (m), centre to rotor
    c_tau: float  # yaw moment per unit thrust (m)
    rotor_max_thrust: float  # f_max (N) per rotor
    gains: LeeGains
    gravity: float = GRAVITY
    rotor_angles_deg: tuple[float, float, float, float] = (0.0, 90.0, 180.0, 270.0)  # eq. 12 "+" layout
    rotor_yaw_sign: tuple[float, float, float, float] = (-1.0, 1.0, -1.0, 1.0)  # eq. 12 last row
    rotor_min_thrust: float = 0.0  # f_min (N); -inf with f_max = inf gives Lee 2010's ideal actuators
    motor_time_constant: float = 0.0  # s; 0 = ideal rotors (thrust follows command within a step)
    linear_drag: float = 0.0  # N per m/s, world-frame linear drag
    battery: BatterySpec = field(default_factory=BatterySpec)  # the pack (core/battery.py)
    description: str = ""
    source: str = ""
    extra: dict[str, float] = field(default_factory=dict, compare=False)

    @property
    def hover_thrust(self) -> float:
        return self.mass * self.gravity

    @property
    def ideal(self) -> bool:
        """Unbounded, reversible rotors: the actuator model of Lee et al. 2010's own simulations."""
        return math.isinf(self.rotor_max_thrust) and math.isinf(self.rotor_min_thrust)

    @property
    def thrust_to_weight(self) -> float:
        return 4.0 * self.rotor_max_thrust / self.hover_thrust

    def allocation(self) -> F64:
        """The 4x4 matrix of eq. 12 mapping rotor thrusts to (f, M1, M2, M3)."""
        return mixer.allocation_matrix(self.arm_length, self.c_tau, self.rotor_angles_deg, self.rotor_yaw_sign)

    def packed(self) -> F64:
        """Parameters in the flat layout the kernels read (the P_* offsets of core/layout.py)."""
        p = np.zeros(P_SIZE)
        j = np.asarray(self.inertia, dtype=np.float64)
        a = self.allocation()
        p[P_MASS] = self.mass
        p[P_GRAVITY] = self.gravity
        p[block(P_J, 9)] = j.reshape(9)
        p[block(P_JINV, 9)] = np.linalg.inv(j).reshape(9)
        p[block(P_ALLOC, 16)] = a.reshape(16)
        p[block(P_ALLOC_INV, 16)] = np.linalg.inv(a).reshape(16)
        p[P_FMAX] = self.rotor_max_thrust
        p[P_TAU_MOTOR] = self.motor_time_constant
        p[P_KX] = self.gains.k_x
        p[P_KV] = self.gains.k_v
        p[P_KR] = self.gains.k_R
        p[P_KOMEGA] = self.gains.k_Omega
        p[P_DRAG] = self.linear_drag
        p[P_FMIN] = self.rotor_min_thrust
        return p

    def validate(self) -> list[str]:
        """Problems with the physical values, as 'field: reason' strings (empty when sound)."""
        problems: list[str] = []
        for name in ("mass", "arm_length", "c_tau", "gravity"):
            val = getattr(self, name)
            if not (math.isfinite(val) and val > 0):
                problems.append(f"{name}: must be a finite number > 0, got {val!r}")
        for name in ("motor_time_constant", "linear_drag"):
            val = getattr(self, name)
            if not (math.isfinite(val) and val >= 0):
                problems.append(f"{name}: must be a finite number >= 0, got {val!r}")
        if not (self.rotor_max_thrust > 0 and self.rotor_max_thrust > self.rotor_min_thrust):
            problems.append(f"rotor_max_thrust: must be > 0 and > rotor_min_thrust, got {self.rotor_max_thrust!r}")
        if math.isnan(self.rotor_min_thrust) or self.rotor_min_thrust > 0:
            problems.append(f"rotor_min_thrust: must be <= 0 (or -inf for ideal rotors), got {self.rotor_min_thrust!r}")
        for name in ("k_x", "k_v", "k_R", "k_Omega"):
            val = getattr(self.gains, name)
            if not (math.isfinite(val) and val > 0):
                problems.append(f"gains.{name}: must be a finite number > 0, got {val!r}")
        problems += [f"battery.{q}" for q in self.battery.validate()]
        j = np.asarray(self.inertia, dtype=np.float64)
        if j.shape != (3, 3) or not np.all(np.isfinite(j)):
            problems.append("inertia: must be a finite 3x3 matrix")
        elif not np.allclose(j, j.T) or np.any(np.linalg.eigvalsh(j) <= 0):
            problems.append("inertia: must be symmetric positive definite")
        if not problems:
            if abs(np.linalg.det(self.allocation())) < 1e-12:
                problems.append("rotor_angles_deg/rotor_yaw_sign: the mixer of eq. 12 is singular")
            if self.thrust_to_weight <= 1.0:
                problems.append(f"rotor_max_thrust: 4 rotors give {self.thrust_to_weight:.2f} x weight, need > 1")
        return problems
