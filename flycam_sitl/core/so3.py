"""Batched SO(3) helpers in numpy: hat/vee, quaternions (w, x, y, z; Hamilton, body-to-world), Euler angles."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numba
import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


def hat(w: F64) -> F64:
    """(..., 3) -> (..., 3, 3) skew matrices with hat(w) @ y = w x y."""
    w = np.asarray(w, dtype=np.float64)
    z = np.zeros(w.shape[:-1])
    return np.stack(
        [
            np.stack([z, -w[..., 2], w[..., 1]], axis=-1),
            np.stack([w[..., 2], z, -w[..., 0]], axis=-1),
            np.stack([-w[..., 1], w[..., 0], z], axis=-1),
        ],
        axis=-2,
    )


def vee(m: F64) -> F64:
    """(..., 3, 3) skew -> (..., 3)."""
    return np.stack([m[..., 2, 1], m[..., 0, 2], m[..., 1, 0]], axis=-1)


def rot_z(yaw: F64 | float) -> F64:
    """Rotations about the world z axis (down), i.e. heading ``yaw`` in NED: (...) -> (..., 3, 3)."""
    yaw = np.asarray(yaw, dtype=np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    o, z = np.ones_like(yaw), np.zeros_like(yaw)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def euler_to_R(roll: F64 | float, pitch: F64 | float, yaw: F64 | float) -> F64:  # noqa: N802
    """Z-Y-X (yaw, pitch, roll) Euler angles to body-to-world rotation, as MAVLink ATTITUDE."""
    roll, pitch, yaw = (np.asarray(a, dtype=np.float64) for a in (roll, pitch, yaw))
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    return np.stack(
        [
            np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1),
            np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1),
            np.stack([-sp, cp * sr, cp * cr], -1),
        ],
        -2,
    )


def R_to_euler(R: F64) -> tuple[F64, F64, F64]:  # noqa: N802, N803
    """Body-to-world rotation to (roll, pitch, yaw), Z-Y-X convention."""
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    pitch = -np.arcsin(np.clip(R[..., 2, 0], -1.0, 1.0))
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return roll, pitch, yaw


def quat_to_R(q: F64) -> F64:  # noqa: N802
    """(..., 4) unit quaternions (w, x, y, z) -> (..., 3, 3). Non-unit input is normalised."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def quat_to_R_one(q: Sequence[float] | F64) -> F64:  # noqa: N802
    """One quaternion (w, x, y, z) -> (3, 3): :func:`quat_to_R`'s operations in its order on Python floats, so bit
    for bit its result at a fraction of its cost for a single quaternion (an agent reads one per telemetry tick)."""
    w, x, y, z = (float(c) for c in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])  # fmt: skip


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _quat_rows(R: F64) -> F64:  # noqa: N803
    """:func:`_R_to_quat_numpy` of (m, 3, 3) rotations, row by row: only the branch the row selects is computed, with
    the same floating-point operations in the same order (bit for bit the same quaternions)."""
    m = R.shape[0]
    q = np.empty((m, 4))
    for b in range(m):
        r = R[b]
        tr = r[0, 0] + r[1, 1] + r[2, 2]
        k, best = 0, tr  # np.argmax: the first maximum, a NaN counting as the maximum
        for j in range(3):
            d = r[j, j]
            if not math.isnan(best) and (d > best or math.isnan(d)):
                k, best = j + 1, d
        if k == 0:
            s = math.sqrt(max(1.0 + tr, 0.0)) * 2
            w, x, y, z = 0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s
        elif k == 1:
            s = math.sqrt(max(1.0 + r[0, 0] - r[1, 1] - r[2, 2], 0.0)) * 2
            w, x, y, z = (r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s
        elif k == 2:
            s = math.sqrt(max(1.0 + r[1, 1] - r[0, 0] - r[2, 2], 0.0)) * 2
            w, x, y, z = (r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s
        else:
            s = math.sqrt(max(1.0 + r[2, 2] - r[0, 0] - r[1, 1], 0.0)) * 2
            w, x, y, z = (r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s
        if w < 0:
            w, x, y, z = -w, -x, -y, -z
        q[b, 0], q[b, 1], q[b, 2], q[b, 3] = w, x, y, z
    return q


def R_to_quat(R: F64) -> F64:  # noqa: N802, N803
    """(..., 3, 3) rotations -> (..., 4) quaternions (w, x, y, z) with w >= 0 (Shepperd's method): the values of
    :func:`_R_to_quat_numpy`, computed by one compiled pass over the rotations (the fleet's snapshot takes one per
    vehicle per frame)."""
    R = np.asarray(R, dtype=np.float64)  # noqa: N806
    if R.ndim < 2 or R.shape[-2:] != (3, 3):
        return _R_to_quat_numpy(R)
    flat = np.ascontiguousarray(R.reshape(-1, 3, 3))
    out: F64 = _quat_rows(flat).reshape(R.shape[:-2] + (4,))
    return out


def _R_to_quat_numpy(R: F64) -> F64:  # noqa: N802, N803
    """(..., 3, 3) rotations -> (..., 4) quaternions (w, x, y, z) with w >= 0 (Shepperd's method): the definition,
    every branch evaluated everywhere and selected."""
    R = np.asarray(R, dtype=np.float64)  # noqa: N806
    tr = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]
    diag = np.stack([tr, R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]], -1)
    k = np.argmax(diag, axis=-1)
    q = np.empty(R.shape[:-2] + (4,))
    # each branch is evaluated everywhere and selected; all are finite where selected
    with np.errstate(invalid="ignore", divide="ignore"):
        s0 = np.sqrt(np.maximum(1.0 + tr, 0.0)) * 2
        b0 = np.stack([0.25 * s0, (R[..., 2, 1] - R[..., 1, 2]) / s0, (R[..., 0, 2] - R[..., 2, 0]) / s0,
                       (R[..., 1, 0] - R[..., 0, 1]) / s0], -1)
        s1 = np.sqrt(np.maximum(1.0 + R[..., 0, 0] - R[..., 1, 1] - R[..., 2, 2], 0.0)) * 2
        b1 = np.stack([(R[..., 2, 1] - R[..., 1, 2]) / s1, 0.25 * s1, (R[..., 0, 1] + R[..., 1, 0]) / s1,
                       (R[..., 0, 2] + R[..., 2, 0]) / s1], -1)
        s2 = np.sqrt(np.maximum(1.0 + R[..., 1, 1] - R[..., 0, 0] - R[..., 2, 2], 0.0)) * 2
        b2 = np.stack([(R[..., 0, 2] - R[..., 2, 0]) / s2, (R[..., 0, 1] + R[..., 1, 0]) / s2, 0.25 * s2,
                       (R[..., 1, 2] + R[..., 2, 1]) / s2], -1)
        s3 = np.sqrt(np.maximum(1.0 + R[..., 2, 2] - R[..., 0, 0] - R[..., 1, 1], 0.0)) * 2
        b3 = np.stack([(R[..., 1, 0] - R[..., 0, 1]) / s3, (R[..., 0, 2] + R[..., 2, 0]) / s3,
                       (R[..., 1, 2] + R[..., 2, 1]) / s3, 0.25 * s3], -1)
    q = np.where((k == 0)[..., None], b0, np.where((k == 1)[..., None], b1, np.where((k == 2)[..., None], b2, b3)))
    return np.where((q[..., :1] < 0), -q, q)


def attitude_error_psi(R: F64, R_d: F64) -> F64:  # noqa: N803
    """Lee 2010's attitude error function Psi(R, R_d) = tr(I - R_d^T R) / 2, in [0, 2]."""
    out: F64 = 0.5 * (3.0 - np.einsum("...ij,...ij->...", R_d, R))
    return out


def orthonormality_error(R: F64) -> F64:  # noqa: N803
    """||R^T R - I||_F per matrix."""
    eye = np.eye(3)
    out: F64 = np.linalg.norm(np.swapaxes(R, -1, -2) @ R - eye, axis=(-2, -1))
    return out


def rotate_z(v: tuple[float, float, float], yaw: float) -> tuple[float, float, float]:
    """One 3-vector rotated by heading ``yaw`` about the world z axis: ``rot_z(yaw) @ v`` in plain floats (the
    per-message path of the MAVLink side, where a numpy call per vector would cost more than the arithmetic)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return (c * v[0] - s * v[1], s * v[0] + c * v[1], v[2])
