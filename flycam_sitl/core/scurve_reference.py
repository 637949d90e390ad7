"""ArduCopter's S-curve legs as the position-control envelope's AUTO reference (core/pos_control.py): one or two
AC_WPNav straight legs (core/scurve.py) advanced at AC_WPNav's track scaler, the second leg blended in at a fast
waypoint's corner as AC_WPNav does."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from flycam_sitl.core import pos_params as pp
from flycam_sitl.core._jit import inline_jit
from flycam_sitl.core.pos_arrays import (
    C_SC,
    C_SC2,
    C_SC_CORNER,
    C_SC_ORIGIN,
    C_SC_TC,
    C_SC_VIA,
    M_POS,
    M_SC2_TIME,
    M_SC_SCALE,
    M_SC_TIME,
    M_TRAJ,
)
from flycam_sitl.core.scurve import P_T_END, phase_time, profile_state
from flycam_sitl.core.trajectory import TRAJ_SIZE

__all__ = ["BLEND_EPS", "scurve_reference"]

F64 = NDArray[np.float64]

Unit = tuple[float, float, float, float]  # a direction and the length it was taken from
BLEND_EPS = 1e-6  # relative margin of the corner's acceleration limits


@inline_jit
def _unit(d0: float, d1: float, d2: float) -> Unit:
    n = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    return (d0 / n, d1 / n, d2 / n, n) if n > 0.0 else (0.0, 0.0, 0.0, 0.0)


@inline_jit
def _blend_starts(c: F64, t1: float, u1: Unit, u2: Unit) -> bool:
    """AC_WPNav's corner after a fast waypoint: the second leg starts once the first decelerates, will be over before
    the second's acceleration phase, and the blend's midpoint (the first leg half its remaining time on, the second
    that far in) is within WPNAV_RADIUS of the corner, slower than both legs' speed limits and within the corner and
    vertical accelerations."""
    a, b = c[C_SC], c[C_SC2]
    rem = a[P_T_END] - t1
    if t1 < a[P_T_END] - phase_time(a) or rem > phase_time(b):
        return False
    s1, v1, a1, _ = profile_state(a, t1 + 0.5 * rem)
    s2, v2, a2, _ = profile_state(b, 0.5 * rem)
    k = c[C_SC_CORNER]
    pos = vel = acc_xy = 0.0
    for i in range(3):
        pi = u1[i] * (s1 - u1[3]) + u2[i] * s2
        vi = u1[i] * v1 + u2[i] * v2
        pos += pi * pi
        vel += vi * vi
        if i < 2:
            ai = u1[i] * a1 + u2[i] * a2
            acc_xy += ai * ai
    acc_z = u1[2] * a1 + u2[2] * a2
    near = math.sqrt(pos) < k[0] and math.sqrt(vel) < min(k[3], k[4])
    # an acceleration held at its limit counts as at the limit (the real one does not blend while the climb's
    # deceleration is held at WPNAV_ACCEL_Z: its return starts when the midpoint leaves that hold)
    return bool(near and math.sqrt(acc_xy) < k[1] * (1.0 - BLEND_EPS) and abs(acc_z) < k[2] * (1.0 - BLEND_EPS))


@inline_jit
def scurve_reference(m: F64, c: F64, p: F64, x: F64, v: F64, dt: float) -> None:
    """Advance the S-curve legs (AC_WPNav's straight legs, core/scurve.py) and put the reference on them.

    The legs' time runs at AC_WPNav's track scaler: 0.05 + (the vehicle's speed along the reference's velocity
    - PSC_POSXY_P x its lag behind the reference) / the reference's speed, within 0..1, low-passed with the time
    constant C_SC_TC; so a vehicle that cannot keep up slows the legs' clock (not their speeds). A second leg adds its
    own motion from its start on (:func:`_blend_starts`, or the first leg over). When every leg is over the reference
    sits on the target."""
    tr = m[M_TRAJ : M_TRAJ + TRAJ_SIZE]
    tc = c[C_SC_TC]
    rate = 1.0
    if tc > 0.0:
        vt = math.sqrt(tr[3] * tr[3] + tr[4] * tr[4] + tr[5] * tr[5])
        k = 1.0
        if vt > 0.0:
            lag = along = 0.0
            for i in range(3):
                lag += (tr[i] - x[i]) * tr[3 + i] / vt
                along += v[i] * tr[3 + i] / vt
            k = min(max(0.05 + (along - p[pp.P_XY_P] * lag) / vt, 0.0), 1.0)
        m[M_SC_SCALE] += (k - m[M_SC_SCALE]) * min(dt / tc, 1.0)
        rate = m[M_SC_SCALE]
    step = rate * dt
    first, second = c[C_SC], c[C_SC2]
    o, via = c[C_SC_ORIGIN], c[C_SC_VIA]
    u1 = _unit(via[0] - o[0], via[1] - o[1], via[2] - o[2])
    u2 = _unit(m[M_POS] - via[0], m[M_POS + 1] - via[1], m[M_POS + 2] - via[2])
    t1 = min(m[M_SC_TIME] + step, first[P_T_END])
    m[M_SC_TIME] = t1
    t2 = m[M_SC2_TIME]
    if second[P_T_END] > 0.0:
        if t2 >= 0.0:
            t2 = min(t2 + step, second[P_T_END])
        elif t1 >= first[P_T_END] or _blend_starts(c, t1, u1, u2):
            t2 = min(step, second[P_T_END])
        m[M_SC2_TIME] = t2
    done1 = t1 >= first[P_T_END]
    if done1 and (second[P_T_END] <= 0.0 or t2 >= second[P_T_END]):
        for i in range(3):
            tr[i], tr[3 + i], tr[6 + i], tr[9 + i] = m[M_POS + i], 0.0, 0.0, 0.0
        return
    s1, v1, a1, _ = profile_state(first, t1)
    s2 = v2 = a2 = 0.0
    if second[P_T_END] > 0.0 and t2 >= 0.0:
        s2, v2, a2, _ = profile_state(second, t2)
    for i in range(3):
        tr[i] = o[i] + u1[i] * (u1[3] if done1 else s1) + u2[i] * s2
        tr[3 + i] = u1[i] * v1 + u2[i] * v2
        tr[6 + i] = u1[i] * a1 + u2[i] * a2
        tr[9 + i] = tr[3 + i]
