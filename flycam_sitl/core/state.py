"""Batched rigid-body state of B quadrotors, packed in one float64 array.

Layout of ``data[b]`` (NED world frame, FRD body frame, SI units; the offsets are ``S_*`` in core/layout.py):

====== ======= ==================================================
slice  field   meaning
====== ======= ==================================================
0:3    x       position in the world frame (z down, ground z = 0)
3:6    v       velocity in the world frame
6:15   R       body-to-world rotation, row-major
15:18  omega   body angular velocity
18:22  rotor   actual thrust of rotors 1..4 (N), after motor lag
22     landed  1.0 while resting on the ground, else 0.0
====== ======= ==================================================
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flycam_sitl.core import so3
from flycam_sitl.core.layout import S_LANDED, S_OMEGA, S_R, S_ROTOR, S_V, S_X, STATE_SIZE, block

F64 = NDArray[np.float64]

__all__ = ["SL_OMEGA", "SL_R", "SL_ROTOR", "SL_V", "SL_X", "STATE_SIZE", "VehicleState"]

#: the fields of a state row as slices, for numpy code
SL_X = block(S_X, 3)
SL_V = block(S_V, 3)
SL_R = block(S_R, 9)
SL_OMEGA = block(S_OMEGA, 3)
SL_ROTOR = block(S_ROTOR, 4)


@dataclass
class VehicleState:
    """State of a batch of B vehicles; the properties are views into ``data`` (writes go through)."""

    data: F64

    def __post_init__(self) -> None:
        if self.data.ndim != 2 or self.data.shape[1] != STATE_SIZE or self.data.dtype != np.float64:
            raise ValueError(f"state data must be float64 of shape (B, {STATE_SIZE}), got {self.data.shape}")

    @property
    def batch(self) -> int:
        return int(self.data.shape[0])

    @property
    def x(self) -> F64:
        return self.data[:, SL_X]

    @property
    def v(self) -> F64:
        return self.data[:, SL_V]

    @property
    def R(self) -> F64:  # noqa: N802 - the conventional name of the attitude matrix
        return self.data[:, SL_R].reshape(-1, 3, 3)

    @property
    def omega(self) -> F64:
        return self.data[:, SL_OMEGA]

    @property
    def rotor(self) -> F64:
        return self.data[:, SL_ROTOR]

    @property
    def landed(self) -> NDArray[np.bool_]:
        return self.data[:, S_LANDED] > 0.5

    def copy(self) -> VehicleState:
        return VehicleState(self.data.copy())

    def take(self, index: NDArray[np.intp] | slice | int) -> VehicleState:
        """A copy of the vehicles selected by ``index`` (kept two-dimensional)."""
        return VehicleState(np.atleast_2d(self.data[index]).copy())

    @staticmethod
    def concatenate(states: list[VehicleState]) -> VehicleState:
        return VehicleState(np.concatenate([s.data for s in states], axis=0))

    @classmethod
    def create(
        cls,
        x: F64,
        v: F64 | None = None,
        R: F64 | None = None,  # noqa: N803
        omega: F64 | None = None,
        rotor: F64 | None = None,
        landed: NDArray[np.bool_] | None = None,
    ) -> VehicleState:
        """Build a state from per-field arrays; missing fields are zero (R: identity). Shapes broadcast to (B, ...)."""
        x = np.atleast_2d(np.asarray(x, dtype=np.float64))
        batch = x.shape[0]
        data = np.zeros((batch, STATE_SIZE))
        data[:, SL_X] = x
        if v is not None:
            data[:, SL_V] = v
        data[:, SL_R] = (np.broadcast_to(np.eye(3), (batch, 3, 3)) if R is None else np.broadcast_to(R, (batch, 3, 3))
                      ).reshape(batch, 9)
        if omega is not None:
            data[:, SL_OMEGA] = omega
        if rotor is not None:
            data[:, SL_ROTOR] = rotor
        if landed is not None:
            data[:, S_LANDED] = np.broadcast_to(np.asarray(landed, dtype=np.float64), (batch,))
        return cls(data)

    @classmethod
    def on_ground(cls, x: F64, yaw: F64 | float = 0.0) -> VehicleState:
        """Vehicles resting (landed) on the ground at horizontal positions ``x[:, :2]`` with heading ``yaw``."""
        x = np.atleast_2d(np.asarray(x, dtype=np.float64)).copy()
        x[:, 2] = 0.0
        yaw_arr = np.broadcast_to(np.asarray(yaw, dtype=np.float64), (x.shape[0],))
        return cls.create(x, R=so3.rot_z(yaw_arr), landed=np.ones(x.shape[0], dtype=bool))

    @classmethod
    def hovering(cls, x: F64, mass: float, gravity: float, yaw: F64 | float = 0.0) -> VehicleState:
        """Vehicles at rest in the air at ``x`` with rotors producing exactly m g (no transient)."""
        x = np.atleast_2d(np.asarray(x, dtype=np.float64))
        yaw_arr = np.broadcast_to(np.asarray(yaw, dtype=np.float64), (x.shape[0],))
        rotor = np.full((x.shape[0], 4), mass * gravity / 4.0)
        return cls.create(x, R=so3.rot_z(yaw_arr), rotor=rotor)

    def is_finite(self) -> NDArray[np.bool_]:
        out: NDArray[np.bool_] = np.all(np.isfinite(self.data), axis=1)
        return out
