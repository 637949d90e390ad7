"""The rotor mixer of eq. 12: rotor thrusts <-> collective thrust and body moments, with rotor-wise saturation."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from flycam_sitl.core._jit import inline_jit, kernel_jit
from flycam_sitl.core.layout import P_ALLOC, P_ALLOC_INV, P_FMAX, P_FMIN, block

F64 = NDArray[np.float64]


def allocation_matrix(
    arm_length: float, c_tau: float, angles_deg: Sequence[float], yaw_sign: Sequence[float]
) -> F64:
    """Rows (f, M1, M2, M3) of thrusts of rotors at body angles ``angles_deg`` (0 = +b1, 90 = +b2; FRD body).

    A rotor at r = d (cos a, sin a, 0) pushing along -b3 with thrust f gives r x (-f b3) = f d (-sin a, cos a, 0),
    and a reaction yaw moment yaw_sign * c_tau * f. With angles (0, 90, 180, 270) and signs (-1, 1, -1, 1) this is
    exactly the matrix printed in eq. 12.
    """
    a = np.radians(np.asarray(angles_deg, dtype=np.float64))
    m = np.empty((4, 4))
    m[0] = 1.0
    m[1] = -arm_length * np.sin(a)
    m[2] = arm_length * np.cos(a)
    m[3] = c_tau * np.asarray(yaw_sign, dtype=np.float64)
    m[np.abs(m) < 1e-15] = 0.0
    return m


@inline_jit
def _clip(u: float, lo: float, hi: float) -> float:
    return lo if u < lo else (hi if u > hi else u)


@inline_jit
def mix(p: F64, f: float, m1: float, m2: float, m3: float) -> tuple[float, float, float, float, bool]:
    """Rotor thrust commands for the wrench (f, M1, M2, M3), each within [f_min, f_max]; last item: clipped.

    When the wrench is feasible this is exactly the inverse of eq. 12. When it is not, authority is shared out by
    priority, as flight stacks do: (1) roll and pitch moments, (2) collective thrust, (3) yaw moment. The roll/pitch
    part is shifted as a whole into the feasible band (changing the collective thrust, not the moments); the yaw part
    is then scaled down to what fits; whatever still does not fit is clipped rotor-wise. Any such change sets the
    clipped flag, which the caller reports. ``p`` is the packed airframe (``Airframe.packed``): the inverse
    allocation matrix at P_ALLOC_INV, f_max at P_FMAX and f_min at P_FMIN (core/layout.py). A non-finite wrench
    gives f_min on every rotor.
    """
    fmax = p[P_FMAX]
    fmin = p[P_FMIN]
    if not (math.isfinite(f) and math.isfinite(m1) and math.isfinite(m2) and math.isfinite(m3)):
        return fmin, fmin, fmin, fmin, True
    # thrust + roll/pitch part and yaw part of each rotor command
    a0 = p[P_ALLOC_INV] * f + p[P_ALLOC_INV + 1] * m1 + p[P_ALLOC_INV + 2] * m2
    a1 = p[P_ALLOC_INV + 4] * f + p[P_ALLOC_INV + 5] * m1 + p[P_ALLOC_INV + 6] * m2
    a2 = p[P_ALLOC_INV + 8] * f + p[P_ALLOC_INV + 9] * m1 + p[P_ALLOC_INV + 10] * m2
    a3 = p[P_ALLOC_INV + 12] * f + p[P_ALLOC_INV + 13] * m1 + p[P_ALLOC_INV + 14] * m2
    y0 = p[P_ALLOC_INV + 3] * m3
    y1 = p[P_ALLOC_INV + 7] * m3
    y2 = p[P_ALLOC_INV + 11] * m3
    y3 = p[P_ALLOC_INV + 15] * m3
    lo = min(min(a0, a1), min(a2, a3))
    hi = max(max(a0, a1), max(a2, a3))
    clipped = False
    shift = 0.0
    if lo < fmin:
        shift = fmin - lo
    elif hi > fmax:
        shift = fmax - hi
    if shift != 0.0:
        clipped = True
        a0 += shift
        a1 += shift
        a2 += shift
        a3 += shift
    # largest yaw fraction lam in [0, 1] keeping every rotor in [fmin, fmax]
    lam = 1.0
    for a, y in ((a0, y0), (a1, y1), (a2, y2), (a3, y3)):
        if y > 0.0 and a + y > fmax:
            lam = min(lam, max(fmax - a, 0.0) / y)
        elif y < 0.0 and a + y < fmin:
            lam = min(lam, max(a - fmin, 0.0) / -y)
    if lam < 1.0:
        clipped = True
    u0 = _clip(a0 + lam * y0, fmin, fmax)
    u1 = _clip(a1 + lam * y1, fmin, fmax)
    u2 = _clip(a2 + lam * y2, fmin, fmax)
    u3 = _clip(a3 + lam * y3, fmin, fmax)
    if u0 != a0 + lam * y0 or u1 != a1 + lam * y1 or u2 != a2 + lam * y2 or u3 != a3 + lam * y3:
        clipped = True
    return u0, u1, u2, u3, clipped


def mix_batch(packed: F64, wrench: F64) -> tuple[F64, NDArray[np.bool_]]:
    """:func:`mix` applied to (B, 4) wrenches (f, M1, M2, M3) -> (B, 4) rotor thrusts and (B,) clipped flags."""
    w = np.atleast_2d(np.asarray(wrench, dtype=np.float64))
    out = np.empty_like(w)
    clipped = np.empty(w.shape[0], dtype=np.bool_)
    _mix_rows(packed, w, out, clipped)
    return out, clipped


@kernel_jit
def _mix_rows(p: F64, w: F64, out: F64, clipped: NDArray[np.bool_]) -> None:
    for b in range(w.shape[0]):
        out[b, 0], out[b, 1], out[b, 2], out[b, 3], clipped[b] = mix(p, w[b, 0], w[b, 1], w[b, 2], w[b, 3])


def wrench(packed: F64, rotor: F64) -> F64:
    """(B, 4) rotor thrusts -> (B, 4) wrench (f, M1, M2, M3)."""
    return np.asarray(rotor, dtype=np.float64) @ packed[block(P_ALLOC, 16)].reshape(4, 4).T

