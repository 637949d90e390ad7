"""ArduPilot's position-controller command model (AC_PosControl input_pos_xyz with AP_Math/control.cpp's shaping, as
ArduCopter 4.x flies a GUIDED position target or a take-off), as scalar kernels on the envelope's reference.

Per frame, written independently after ArduPilot's kinematic shaping: the reference (p, v, a) is first moved on by
dt, then its acceleration is shaped toward the target, horizontally as one 2-vector and vertically on its own:

    k_v = jerk / (4 accel), a_tc = 3/4 accel        (CONTROL_TIME_CONSTANT_RATIO 4)
    v_cmd = sqrt_controller(target - p, k_v, a_tc)  (linear k_v e near the target, sqrt(2 a_tc (e - d/2)) beyond
                                                     d = a_tc / k_v^2), limited to the speed
    a_cmd = (v_cmd - v) jerk / accel, limited to the acceleration, approached with at most ``jerk`` per second

so a long move accelerates at ``accel`` and decelerates along a square-root curve into a slow exponential tail
(time constant 1 / k_v: 2 s horizontally at ArduCopter's PSC_JERK_XY 5, WPNAV_ACCEL 2.5), with no overshoot of the
reference. Vertical (NED, z down): climb limits ``v_up``/``acc_up``, descent limits ``v_dn``/``acc_dn``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from flycam_sitl.core._jit import inline_jit

F64 = NDArray[np.float64]
TC_RATIO = 4.0  # CONTROL_TIME_CONSTANT_RATIO
SNAP_DIST = 0.01  # m: a reference this close to its target and this slow is put on it
SNAP_SPEED = 0.02  # m/s


@inline_jit
def sqrt_controller(error: float, p: float, second_ord_lim: float, dt: float) -> float:
    """Linear p * error near zero, sqrt(2 lim (|error| - lim / (2 p^2))) beyond lim / p^2; never more than
    |error| / dt (no overshoot within a step)."""
    linear = second_ord_lim / (p * p)
    if error > linear:
        rate = math.sqrt(2.0 * second_ord_lim * (error - 0.5 * linear))
    elif error < -linear:
        rate = -math.sqrt(2.0 * second_ord_lim * (-error - 0.5 * linear))
    else:
        rate = error * p
    cap = abs(error) / dt
    return min(max(rate, -cap), cap)


@inline_jit
def ap_shape_step(
    tr: F64,
    target: tuple[float, float, float],
    lim: tuple[float, float, float, float, float, float],
    jerk_xy: float,
    jerk_z: float,
    dt: float,
) -> None:
    """Advance the reference ``tr`` = (p0..2, v0..2, a0..2, ...) by dt toward ``target``.

    ``lim`` = (v_xy, v_up, v_dn, acc_xy, acc_up, acc_dn), all > 0; jerks > 0 (m/s, m/s^2, m/s^3)."""
    v_xy, v_up, v_dn, acc_xy, acc_up, acc_dn = lim
    for i in range(3):  # move on with the acceleration of the last step
        tr[i] += tr[3 + i] * dt + 0.5 * tr[6 + i] * dt * dt
        tr[3 + i] += tr[6 + i] * dt
    # horizontal
    kv = jerk_xy / (TC_RATIO * acc_xy)
    e0, e1 = target[0] - tr[0], target[1] - tr[1]
    ne = math.sqrt(e0 * e0 + e1 * e1)
    vc0 = vc1 = 0.0
    if ne > 0.0:
        s = min(sqrt_controller(ne, kv, acc_xy * (1.0 - 1.0 / TC_RATIO), dt), v_xy)
        vc0, vc1 = e0 / ne * s, e1 / ne * s
    ka = jerk_xy / acc_xy
    at0, at1 = (vc0 - tr[3]) * ka, (vc1 - tr[4]) * ka
    na = math.sqrt(at0 * at0 + at1 * at1)
    if na > acc_xy:
        at0, at1 = at0 * acc_xy / na, at1 * acc_xy / na
    d0, d1 = at0 - tr[6], at1 - tr[7]
    nd = math.sqrt(d0 * d0 + d1 * d1)
    step = jerk_xy * dt
    if nd > step:
        d0, d1 = d0 * step / nd, d1 * step / nd
    tr[6] += d0
    tr[7] += d1
    # vertical (z down): accel_min = -acc_up, accel_max = acc_dn
    kvz = jerk_z / (TC_RATIO * max(acc_up, acc_dn))
    ez = target[2] - tr[2]
    vz = sqrt_controller(ez, kvz, min(acc_up, acc_dn) * (1.0 - 1.0 / TC_RATIO), dt) if ez != 0.0 else 0.0
    vz = min(max(vz, -v_up), v_dn)
    az = (vz - tr[5]) * jerk_z / (acc_dn if vz > tr[5] else acc_up)
    az = min(max(az, -acc_up), acc_dn)
    stepz = jerk_z * dt
    tr[8] += min(max(az - tr[8], -stepz), stepz)
    tr[9], tr[10], tr[11] = tr[3], tr[4], tr[5]  # the PX4 smoothing's "last desired velocity", should it take over
    d = math.sqrt(ne * ne + ez * ez)
    if d < SNAP_DIST and math.sqrt(tr[3] * tr[3] + tr[4] * tr[4] + tr[5] * tr[5]) < SNAP_SPEED:
        for i in range(3):
            tr[i] = target[i]
            tr[3 + i] = 0.0
            tr[6 + i] = 0.0
