"""The forces of the paper's force-based model (Sec. III-A), batched: goal attraction (eq. 2), the weighted
neighbour forces (eq. 3-5) and the closing-speed limit that backs up eq. 5's damper (``braking_velocity``). Readings
that depart from the printed equations are explained in docs/science.md.

Shapes: leading batch dims ``(...)`` (e.g. (runs, cameras)); neighbour arrays add an axis M of neighbours.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
B8 = NDArray[np.bool_]


def dot3(u: F64, w: F64) -> F64:
    """Dot product over the last axis of length 3 (written out: much faster than a reduction for small arrays)."""
    out: F64 = u[..., 0] * w[..., 0] + u[..., 1] * w[..., 1] + u[..., 2] * w[..., 2]
    return out


def _norm(u: F64) -> F64:
    out: F64 = np.sqrt(dot3(u, u))
    return out


def _usable(rel_pos: F64, rel_vel: F64, valid: B8) -> tuple[F64, F64, B8, F64]:
    """Neighbour measurements zeroed where unusable, the mask of usable ones and their distances (1 where not).

    A non-finite measurement (bad sensor reading, corrupt message) is ignored like an unsensed neighbour, and so is
    one at zero distance."""
    ok = valid & np.all(np.isfinite(rel_pos), axis=-1) & np.all(np.isfinite(rel_vel), axis=-1)
    rel_pos = np.where(ok[..., None], rel_pos, 0.0)
    rel_vel = np.where(ok[..., None], rel_vel, 0.0)
    dist = _norm(rel_pos)
    ok &= dist > 1e-9
    safe: F64 = np.where(ok, dist, 1.0)
    return rel_pos, rel_vel, ok, safe


def _sum_over_neighbours(coef: F64, rel_pos: F64) -> F64:
    """sum_j coef_j L_ij, (..., M) x (..., M, 3) -> (..., 3), in index order (masked entries add an exact 0.0)."""
    out: F64 = np.zeros(rel_pos.shape[:-2] + (3,))
    for j in range(rel_pos.shape[-2]):
        out += coef[..., j, None] * rel_pos[..., j, :]
    return out


def goal_force(e: F64, e_dot: F64, k_g: float, l_g: float, d_g: float) -> F64:
    """Eq. 2, saturated-linear: ``K_g L / max(|L|, l_g) + D_g dL/dk``.

    ``e = L_ig = g_i - x_i`` (..., 3) and ``e_dot`` its time derivative. Beyond ``l_g`` this is the printed
    normalised attraction K_g L/|L|; inside it is linear (K_g/l_g) L, so it vanishes at the goal instead of
    chattering with constant magnitude K_g around it.
    """
    n = np.maximum(_norm(e), l_g)
    out: F64 = (k_g / n)[..., None] * e + d_g * e_dot
    return out


def neighbour_weight(dist: F64, a: float, b: float, c: float) -> F64:
    """Eq. 4: w(L) = 1/(exp(a L - b) + c) + 1/(exp(a L / 2 - b) + c), of the distance L = |L_ij|."""
    out: F64 = 1.0 / (np.exp(a * dist - b) + c) + 1.0 / (np.exp(0.5 * a * dist - b) + c)
    return out


def neighbour_force(
    rel_pos: F64, rel_vel: F64, valid: B8, a: float, b: float, c: float, k_d: float, d_d: float, l_r: float
) -> F64:
    """Eq. 3 + 5: total neighbour force on each camera, (..., M, 3) -> (..., 3).

    ``rel_pos[..., j, :] = L_ij = x_j - x_i`` as measured (neighbours within range only: ``valid``), ``rel_vel`` its
    derivative. Per neighbour ``w(|L|) [K_d min(|L| - L_r, 0) u + D_d min(u . dL/dk, 0) u]`` with ``u = L/|L|``:
    a spring that only repels (below L_r) and a damper on the closing speed only. Neither acts on a formation that
    holds its shape (equal velocities, or a rigid rotation, which has no closing speed), so the steady formation is
    not biased. Entries with ``valid = False`` (or non-finite) contribute exactly zero.
    """
    rel_pos, rel_vel, ok, safe = _usable(rel_pos, rel_vel, valid)
    w = neighbour_weight(safe, a, b, c)
    gap = np.minimum(safe - l_r, 0.0)  # <= 0: repulsion only below L_r
    closing = np.minimum(dot3(rel_pos, rel_vel) / safe, 0.0)  # <= 0 when approaching
    coef = np.where(ok, w * (k_d * gap + d_d * closing) / safe, 0.0)
    return _sum_over_neighbours(coef, rel_pos)


def braking_velocity(rel_pos: F64, rel_vel: F64, valid: B8, d_safe: float, decel: float, lag: float) -> F64:
    """Closing-speed limit (eq. 5's damper, made to act by time to contact): velocity change on each camera, (..., 3).

    A pair whose gap ``|L| - d_safe`` closes at ``s = -u . dL/dk`` (``u = L/|L|``) can still stop before the gap is
    gone, braking at the relative deceleration ``decel`` after a reaction lag ``lag`` (the autopilot's velocity
    loop), only if ``s <= s_max = decel (sqrt(lag^2 + 2 gap / decel) - lag)``. Per neighbour the excess is removed,
    half by each camera of the pair (both sense the same pair): ``-(max(s - s_max, 0) / 2) u``. Zero without closing
    speed (a formation keeping its shape, translating or turning rigidly) and for ``valid = False`` or non-finite
    entries.
    """
    rel_pos, rel_vel, ok, safe = _usable(rel_pos, rel_vel, valid)
    gap = np.maximum(safe - d_safe, 0.0)
    s_max = decel * (np.sqrt(lag * lag + 2.0 * gap / decel) - lag)
    s = -dot3(rel_pos, rel_vel) / safe
    coef = np.where(ok, -0.5 * np.maximum(s - s_max, 0.0) / safe, 0.0)
    return _sum_over_neighbours(coef, rel_pos)
