"""PX4's multicopter position-control parameters (names, defaults and units of PX4's mc_pos_control), batched.

One float64 value per vehicle for every parameter, so a fleet can carry per-vehicle PARAM_SETs. ``packed()`` gives
the (B, N_PARAMS) array the envelope kernel reads, in the order of :data:`PARAM_NAMES` (index constants P_*).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import NDArray

# the kernels compile these offsets in, and core/_jit.py keys the numba cache on the files that import it
from flycam_sitl.core._jit import inline_jit as _cache_key  # noqa: F401
from flycam_sitl.core.airframe import Airframe

F64 = NDArray[np.float64]

#: (name, PX4 default, unit, meaning); the order is the packed layout
PARAM_TABLE: tuple[tuple[str, float, str, str], ...] = (
    ("MPC_XY_P", 0.95, "1/s", "horizontal position gain: m/s of velocity per m of error"),
    ("MPC_Z_P", 1.0, "1/s", "vertical position gain"),
    ("MPC_XY_VEL_P_ACC", 1.8, "1/s", "horizontal velocity gain: m/s^2 per m/s"),
    ("MPC_XY_VEL_I_ACC", 0.4, "1/s^2", "horizontal velocity integral gain"),
    ("MPC_XY_VEL_D_ACC", 0.2, "1", "horizontal velocity derivative gain: m/s^2 per m/s^2"),
    ("MPC_Z_VEL_P_ACC", 4.0, "1/s", "vertical velocity gain"),
    ("MPC_Z_VEL_I_ACC", 2.0, "1/s^2", "vertical velocity integral gain"),
    ("MPC_Z_VEL_D_ACC", 0.0, "1", "vertical velocity derivative gain"),
    ("MPC_XY_VEL_MAX", 12.0, "m/s", "horizontal speed limit of every velocity-controlled mode"),
    ("MPC_Z_VEL_MAX_UP", 3.0, "m/s", "ascent speed limit"),
    ("MPC_Z_VEL_MAX_DN", 1.5, "m/s", "descent speed limit"),
    ("MPC_TILTMAX_AIR", 45.0, "deg", "tilt limit in the air"),
    ("MPC_THR_HOVER", 0.5, "norm", "collective thrust that hovers (for_airframe sets it from the airframe)"),
    ("MPC_THR_MIN", 0.12, "norm", "minimum collective thrust"),
    ("MPC_THR_MAX", 1.0, "norm", "maximum collective thrust"),
    ("MPC_THR_XY_MARG", 0.3, "norm", "horizontal thrust kept when vertical thrust saturates"),
    ("MPC_VELD_LP", 5.0, "Hz", "cut-off of the velocity-derivative low-pass (0 = off)"),
    ("MPC_XY_CRUISE", 5.0, "m/s", "horizontal speed of the AUTO modes"),
    ("MPC_Z_V_AUTO_UP", 3.0, "m/s", "ascent speed of the AUTO modes"),
    ("MPC_Z_V_AUTO_DN", 1.5, "m/s", "descent speed of the AUTO modes"),
    ("MPC_ACC_HOR", 3.0, "m/s^2", "horizontal acceleration of the AUTO trajectory"),
    ("MPC_ACC_HOR_MAX", 5.0, "m/s^2", "horizontal acceleration of the manual position mode (kept for PARAM_SET)"),
    ("MPC_ACC_UP_MAX", 4.0, "m/s^2", "upward acceleration of the AUTO trajectory"),
    ("MPC_ACC_DOWN_MAX", 3.0, "m/s^2", "downward acceleration of the AUTO trajectory"),
    ("MPC_JERK_AUTO", 4.0, "m/s^3", "jerk limit of the AUTO trajectory"),
    ("MPC_XY_ERR_MAX", 2.0, "m", "horizontal lag at which the AUTO trajectory waits for the vehicle (0 = off)"),
    ("MPC_Z_ERR_MAX", 1.0, "m", "vertical lag at which the AUTO trajectory waits for the vehicle (0 = off)"),
    ("MPC_TKO_SPEED", 1.5, "m/s", "takeoff climb speed (for the caller's AUTO takeoff command)"),
    ("MPC_LAND_SPEED", 0.7, "m/s", "landing descent speed (for the caller's AUTO land command)"),
)
PARAM_NAMES: tuple[str, ...] = tuple(row[0] for row in PARAM_TABLE)
PX4_DEFAULTS: dict[str, float] = {row[0]: row[1] for row in PARAM_TABLE}
N_PARAMS = len(PARAM_TABLE)
#: gains and limits that may be 0; every other parameter must be > 0
_MAY_BE_ZERO = frozenset(
    {"MPC_XY_P", "MPC_XY_VEL_I_ACC", "MPC_XY_VEL_D_ACC", "MPC_Z_VEL_D_ACC", "MPC_THR_XY_MARG", "MPC_VELD_LP",
     "MPC_XY_ERR_MAX", "MPC_Z_ERR_MAX"}
)

# packed indices read by the kernel (asserted against PARAM_NAMES below)
P_XY_P, P_Z_P, P_XY_VEL_P, P_XY_VEL_I, P_XY_VEL_D, P_Z_VEL_P, P_Z_VEL_I, P_Z_VEL_D = range(8)
P_XY_VEL_MAX, P_Z_VEL_MAX_UP, P_Z_VEL_MAX_DN, P_TILTMAX = 8, 9, 10, 11
P_THR_HOVER, P_THR_MIN, P_THR_MAX, P_THR_XY_MARG, P_VELD_LP = 12, 13, 14, 15, 16
P_XY_CRUISE, P_Z_V_AUTO_UP, P_Z_V_AUTO_DN, P_ACC_HOR, P_ACC_HOR_MAX = 17, 18, 19, 20, 21
P_ACC_UP_MAX, P_ACC_DOWN_MAX, P_JERK_AUTO, P_XY_ERR_MAX, P_Z_ERR_MAX = 22, 23, 24, 25, 26
P_TKO_SPEED, P_LAND_SPEED = 27, 28
assert PARAM_NAMES.index("MPC_LAND_SPEED") == P_LAND_SPEED and PARAM_NAMES.index("MPC_XY_CRUISE") == P_XY_CRUISE


@dataclass
class PosControlParams:
    """PX4 position-control parameters of B vehicles: each attribute is a (B,) float64 array in PX4's units."""

    MPC_XY_P: F64
    MPC_Z_P: F64
    MPC_XY_VEL_P_ACC: F64
    MPC_XY_VEL_I_ACC: F64
    MPC_XY_VEL_D_ACC: F64
    MPC_Z_VEL_P_ACC: F64
    MPC_Z_VEL_I_ACC: F64
    MPC_Z_VEL_D_ACC: F64
    MPC_XY_VEL_MAX: F64
    MPC_Z_VEL_MAX_UP: F64
    MPC_Z_VEL_MAX_DN: F64
    MPC_TILTMAX_AIR: F64
    MPC_THR_HOVER: F64
    MPC_THR_MIN: F64
    MPC_THR_MAX: F64
    MPC_THR_XY_MARG: F64
    MPC_VELD_LP: F64
    MPC_XY_CRUISE: F64
    MPC_Z_V_AUTO_UP: F64
    MPC_Z_V_AUTO_DN: F64
    MPC_ACC_HOR: F64
    MPC_ACC_HOR_MAX: F64
    MPC_ACC_UP_MAX: F64
    MPC_ACC_DOWN_MAX: F64
    MPC_JERK_AUTO: F64
    MPC_XY_ERR_MAX: F64
    MPC_Z_ERR_MAX: F64
    MPC_TKO_SPEED: F64
    MPC_LAND_SPEED: F64

    def __post_init__(self) -> None:
        sizes = {np.shape(getattr(self, n)) for n in PARAM_NAMES}
        if len(sizes) != 1 or len(next(iter(sizes))) != 1:
            raise ValueError(f"every parameter must be a (B,) array of one batch size, got shapes {sorted(sizes)}")
        for n in PARAM_NAMES:
            setattr(self, n, np.asarray(getattr(self, n), dtype=np.float64))
        problems = self.validate()
        if problems:
            raise ValueError("; ".join(problems))

    @classmethod
    def defaults(cls, batch: int, **overrides: float) -> PosControlParams:
        """PX4's defaults for ``batch`` vehicles, with scalar overrides by PX4 name."""
        unknown = set(overrides) - set(PARAM_NAMES)
        if unknown:
            raise ValueError(f"unknown position-control parameter(s): {sorted(unknown)}")
        vals = {n: np.full(batch, float(overrides.get(n, d))) for n, d in PX4_DEFAULTS.items()}
        return cls(**vals)

    @classmethod
    def for_airframe(cls, airframe: Airframe, batch: int, **overrides: float) -> PosControlParams:
        """Defaults with MPC_THR_HOVER set to the airframe's hover thrust (PX4 estimates it in flight)."""
        overrides.setdefault("MPC_THR_HOVER", 1.0 / airframe.thrust_to_weight)
        return cls.defaults(batch, **overrides)

    @property
    def batch(self) -> int:
        return int(self.MPC_XY_P.shape[0])

    def validate(self) -> list[str]:
        """Problems as 'NAME: reason' strings (empty when every value is usable)."""
        problems: list[str] = []
        for n in PARAM_NAMES:
            a = getattr(self, n)
            lo_ok = a >= 0.0 if n in _MAY_BE_ZERO else a > 0.0
            if not np.all(np.isfinite(a) & lo_ok):
                problems.append(f"{n}: must be finite and {'>= 0' if n in _MAY_BE_ZERO else '> 0'}")
        if not np.all((self.MPC_TILTMAX_AIR < 90.0) & (self.MPC_THR_MAX <= 1.0) & (self.MPC_THR_HOVER < 1.0)):
            problems.append("MPC_TILTMAX_AIR must be < 90 deg, MPC_THR_MAX <= 1 and MPC_THR_HOVER < 1")
        if not np.all(self.MPC_THR_MIN < self.MPC_THR_MAX):
            problems.append("MPC_THR_MIN: must be < MPC_THR_MAX")
        return problems

    def packed(self) -> F64:
        """(B, N_PARAMS) in the kernel's layout; MPC_TILTMAX_AIR stays in degrees."""
        return np.ascontiguousarray(np.stack([getattr(self, f.name) for f in fields(self)], axis=1))


assert tuple(f.name for f in fields(PosControlParams)) == PARAM_NAMES
