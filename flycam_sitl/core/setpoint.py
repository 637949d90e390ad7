"""Batched controller setpoints, packed in one float64 array of shape (B, SETPOINT_SIZE) (offsets: core/layout.py).

Three modes, chosen per vehicle by ``mode``:

- ``POSITION``: Lee 2010 tracking of x_d(t) with its derivatives v_d, a_d, j_d, s_d (world NED) and the desired first
  body axis b1_d with its two derivatives. With ``propagate = 1`` the kernel extrapolates the reference between
  setpoint updates (x_d += v_d dt + a_d dt^2 / 2, v_d += a_d dt), so a 25 Hz stream describes a smooth trajectory.
- ``ATTITUDE``: track R_d (body-to-world) with body-rate feed-forward omega_d and collective thrust ``thrust`` (N).
- ``RATES``: track body rates omega_d with collective thrust ``thrust`` (N).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numpy.typing import NDArray

from flycam_sitl.core import layout as lay
from flycam_sitl.core.layout import SETPOINT_SIZE, block

F64 = NDArray[np.float64]

__all__ = [
    "A_D", "B1_D", "B1_D_DDOT", "B1_D_DOT", "J_D", "MODE", "OMEGA_D", "PROPAGATE", "R_D", "S_D", "SETPOINT_SIZE",
    "THRUST", "V_D", "X_D", "Mode", "Setpoint",
]


class Mode(IntEnum):
    POSITION = 0
    ATTITUDE = 1
    RATES = 2


# the fields of a setpoint row for numpy code: the scalars' offsets and the vectors' slices (table: core/layout.py)
MODE = lay.Q_MODE
PROPAGATE = lay.Q_PROPAGATE
X_D = block(lay.Q_X_D, 3)
V_D = block(lay.Q_V_D, 3)
A_D = block(lay.Q_A_D, 3)
J_D = block(lay.Q_J_D, 3)
S_D = block(lay.Q_S_D, 3)
B1_D = block(lay.Q_B1_D, 3)
B1_D_DOT = block(lay.Q_B1_D_DOT, 3)
B1_D_DDOT = block(lay.Q_B1_D_DDOT, 3)
R_D = block(lay.Q_R_D, 9)
OMEGA_D = block(lay.Q_OMEGA_D, 3)
THRUST = lay.Q_THRUST


@dataclass
class Setpoint:
    """Setpoints of a batch of B vehicles; the properties are views into ``data``."""

    data: F64

    def __post_init__(self) -> None:
        if self.data.ndim != 2 or self.data.shape[1] != SETPOINT_SIZE or self.data.dtype != np.float64:
            raise ValueError(f"setpoint data must be float64 of shape (B, {SETPOINT_SIZE}), got {self.data.shape}")

    @classmethod
    def zeros(cls, batch: int) -> Setpoint:
        """POSITION setpoints at the origin, b1_d = north, R_d = identity."""
        data = np.zeros((batch, SETPOINT_SIZE))
        data[:, B1_D.start] = 1.0
        data[:, R_D] = np.eye(3).reshape(9)
        return cls(data)

    @classmethod
    def position(
        cls,
        x_d: F64,
        v_d: F64 | None = None,
        a_d: F64 | None = None,
        b1_d: F64 | None = None,
        propagate: bool = False,
    ) -> Setpoint:
        x_d = np.atleast_2d(np.asarray(x_d, dtype=np.float64))
        sp = cls.zeros(x_d.shape[0])
        sp.x_d[:] = x_d
        if v_d is not None:
            sp.v_d[:] = v_d
        if a_d is not None:
            sp.a_d[:] = a_d
        if b1_d is not None:
            sp.b1_d[:] = b1_d
        sp.data[:, PROPAGATE] = 1.0 if propagate else 0.0
        return sp

    @property
    def batch(self) -> int:
        return int(self.data.shape[0])

    @property
    def mode(self) -> F64:
        return self.data[:, MODE]

    @property
    def propagate(self) -> F64:
        return self.data[:, PROPAGATE]

    @property
    def x_d(self) -> F64:
        return self.data[:, X_D]

    @property
    def v_d(self) -> F64:
        return self.data[:, V_D]

    @property
    def a_d(self) -> F64:
        return self.data[:, A_D]

    @property
    def j_d(self) -> F64:
        return self.data[:, J_D]

    @property
    def s_d(self) -> F64:
        return self.data[:, S_D]

    @property
    def b1_d(self) -> F64:
        return self.data[:, B1_D]

    @property
    def b1_d_dot(self) -> F64:
        return self.data[:, B1_D_DOT]

    @property
    def b1_d_ddot(self) -> F64:
        return self.data[:, B1_D_DDOT]

    @property
    def R_d(self) -> F64:  # noqa: N802
        return self.data[:, R_D].reshape(-1, 3, 3)

    @property
    def omega_d(self) -> F64:
        return self.data[:, OMEGA_D]

    @property
    def thrust(self) -> F64:
        return self.data[:, THRUST]

    def copy(self) -> Setpoint:
        return Setpoint(self.data.copy())

    def is_finite(self) -> NDArray[np.bool_]:
        out: NDArray[np.bool_] = np.all(np.isfinite(self.data), axis=1)
        return out
