"""SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED, validated for many messages at once (the hot inbound path).

:func:`position_targets` takes the structured rows of adapters/mavlink/batch_decode.py and says which of them
:func:`offboard.decode_position_target <flycam_sitl.adapters.mavlink.offboard.decode_position_target>` accepts, with
the same rules evaluated as columns (type_mask bits, FORCE_SET refused, something commanded, every used field finite
and within the limits); the accepted rows come back as :class:`PositionTargets`, whose :meth:`PositionTargets.target`
is the ``OffboardTarget`` that the per-message decoder returns for that message, equal field for field
(tests/mavlink/test_inbound_batched.py). Rows of other frames and refused rows are left to the per-message decoder,
which says why it refuses them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flycam_sitl.adapters.mavlink import offboard as ob

__all__ = ["PositionTargets", "position_targets"]

_TWO_PI = 2 * math.pi
_BITS = np.array([1 << k for k in range(12)], dtype=np.uint16)  # PX_IGNORE .. YAW_RATE_IGNORE


def _within(values: NDArray[np.float64], used: NDArray[np.bool_], bound: float) -> NDArray[np.bool_]:
    """Per row: every used value in [-bound, bound] (False for NaN, as ``offboard._finite``)."""
    ok: NDArray[np.bool_] = np.all(~used | ((values >= -bound) & (values <= bound)), axis=1)
    return ok


_FLOAT_FIELDS = ("x", "y", "z", "vx", "vy", "vz", "afx", "afy", "afz", "yaw", "yaw_rate")


def _floats(rows: NDArray[Any]) -> NDArray[np.float64]:
    """(n, 11) float64 of the float fields (consecutive float32 in the wire order: one view, one conversion)."""
    fields = rows.dtype.fields
    assert fields is not None
    first = int(fields["x"][1])
    f32 = np.dtype("<f4")
    if all(fields[name][1] == first + 4 * k and fields[name][0] == f32 for k, name in enumerate(_FLOAT_FIELDS)):
        raw = np.ascontiguousarray(rows).view(np.uint8).reshape(len(rows), rows.dtype.itemsize)
        return np.ascontiguousarray(raw[:, first : first + 44]).view("<f4").astype(np.float64)
    return np.stack([rows[name].astype(np.float64) for name in _FLOAT_FIELDS], axis=1)


@dataclass(frozen=True)
class PositionTargets:
    """Validated LOCAL_NED targets, one row each (unused vectors zero, as in ``OffboardTarget``)."""

    kind: list[str]
    position: NDArray[np.float64]  # (k, 3)
    velocity: NDArray[np.float64]
    acceleration: NDArray[np.float64]
    pos_used: NDArray[np.bool_]  # (k, 3)
    has_velocity: NDArray[np.bool_]  # (k,)
    has_acceleration: NDArray[np.bool_]
    yaw: list[float | None]
    yaw_rate: list[float | None]

    def target(self, r: int) -> ob.OffboardTarget:
        """Row r as the ``OffboardTarget`` the per-message decoder gives."""
        p, v, a, u = (tuple(x[r].tolist()) for x in (self.position, self.velocity, self.acceleration, self.pos_used))
        return ob.OffboardTarget(self.kind[r], p, v, a, u, bool(self.has_velocity[r]),
                                 bool(self.has_acceleration[r]), self.yaw[r], self.yaw_rate[r])  # fmt: skip


def position_targets(rows: NDArray[Any], limits: ob.Limits = ob.LIMITS) -> tuple[NDArray[np.bool_], PositionTargets]:
    """(accepted, targets): which rows (SET_POSITION_TARGET_LOCAL_NED records) are valid LOCAL_NED setpoints that
    the per-message decoder accepts, and those rows decoded."""
    ignore = (rows["type_mask"][:, None] & _BITS) != 0  # (n, 12)
    used = ~ignore[:, :9]
    pos_used, vel_used, acc_used = used[:, 0:3], used[:, 3:6], used[:, 6:9]
    floats = _floats(rows)  # x, y, z, vx, vy, vz, afx, afy, afz, yaw, yaw_rate
    values = np.where(used, floats[:, :9], 0.0)
    yaw_used, rate_used = ~ignore[:, 10], ~ignore[:, 11]
    yaw, rate = floats[:, 9], floats[:, 10]
    ok = (rows["coordinate_frame"] == ob.FRAME_LOCAL_NED) & ((rows["type_mask"] & ob.FORCE_SET) == 0) & used.any(axis=1)
    ok &= _within(values[:, 0:3], pos_used, limits.position)
    ok &= _within(values[:, 3:6], vel_used, limits.velocity)
    ok &= _within(values[:, 6:9], acc_used, limits.acceleration)
    ok &= ~yaw_used | ((yaw >= -100.0) & (yaw <= 100.0))
    ok &= ~rate_used | ((rate >= -limits.yaw_rate) & (rate <= limits.yaw_rate))
    k = np.flatnonzero(ok)
    pu = pos_used[k]
    has_vel, has_acc = vel_used[k].any(axis=1), acc_used[k].any(axis=1)
    kind = np.where(pu.all(axis=1), 0, np.where(has_vel | pu.any(axis=1), 1, 2)).tolist()
    names = (ob.KIND_POSITION, ob.KIND_VELOCITY, ob.KIND_ACCELERATION)
    yaws = [math.remainder(y, _TWO_PI) if u else None
            for y, u in zip(yaw[k].tolist(), yaw_used[k].tolist(), strict=True)]  # fmt: skip
    rates = [r if u else None for r, u in zip(rate[k].tolist(), rate_used[k].tolist(), strict=True)]
    v = values[k]
    targets = PositionTargets([names[c] for c in kind], v[:, 0:3], v[:, 3:6], v[:, 6:9], pu, has_vel, has_acc,
                              yaws, rates)  # fmt: skip
    return ok, targets
