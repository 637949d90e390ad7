"""ArduPilot's S-curve leg (AP_Math SCurve for a straight segment, as AC_WPNav flies waypoint and RTL legs): a
jerk- and snap-limited profile from rest to rest along the line from an origin to a destination.

Written independently from the profile SCurve defines. Along the track the jerk is built of raised-cosine pulses:
each jerk ramp lasts ``tj`` and follows Jm / 2 (1 - cos(pi s / tj)), so the snap never exceeds Jm pi / (2 tj).
The acceleration phase is

    +jerk ramp (tj), +Jm held (t2), ramp down (tj), acceleration held (t4), -jerk ramp (tj), -Jm held (t6), ramp (tj)

reaching the acceleration Am = Jm (tj + t2) and the cruise speed V = Am (2 tj + t2 + t4); the speed is then held for
t15 and the deceleration phase mirrors the acceleration phase. Planning (:func:`plan`) follows SCurve's rules for a
leg starting at rest: tj = Jm pi / (2 snap); the acceleration phase must fit in half the leg and V within the speed
limit. When even the jerk pulse alone is too much (short legs, low speed or acceleration limits) tj and Jm shrink
together at the snap limit; when the full acceleration is not reachable, Am is lowered (no held acceleration);
otherwise t4 is the longest hold both limits allow. Speed and acceleration limits along the track come from the
horizontal and vertical ones (:func:`kinematic_limit`); AC_WPNav's jerk and snap from WPNAV_JERK and the attitude
controller's input time constant (:func:`wpnav_jerk_snap`).

Profiles are packed (B, PROFILE_SIZE) rows [T_end, Jm, tj, t2, t4, t6, t15]; a row with T_end 0 is an empty leg.
:func:`evaluate` gives the distance, speed, acceleration and jerk along the track at a time (batched); the envelope's
kernel evaluates the same profile per frame with :func:`profile_state`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flycam_sitl.core._jit import inline_jit, kernel_jit

F64 = NDArray[np.float64]

P_T_END, P_JM, P_TJ, P_T2, P_T4, P_T6, P_T15 = range(7)
PROFILE_SIZE = 7
N_SEGMENTS = 15  # 7 acceleration, 1 constant speed, 7 deceleration
INCR, CONST, DECR = 0, 1, 2
SNAP_SAFETY = 0.5  # AC_WPNav uses half the snap the attitude controller allows


@dataclass(frozen=True)
class Limits:
    """A leg's limits (m/s, m/s^2, m/s^3, m/s^4), each (B,) or scalar: horizontal / climb / descent speed,
    horizontal / vertical acceleration, jerk and snap along the track."""

    speed_xy: F64 | float
    speed_up: F64 | float
    speed_dn: F64 | float
    accel_xy: F64 | float
    accel_z: F64 | float
    jerk: F64 | float
    snap: F64 | float


def wpnav_jerk_snap(wp_jerk: F64 | float, input_tc: F64 | float) -> tuple[F64, F64]:
    """AC_WPNav's S-curve jerk and snap: jerk = WPNAV_JERK (the attitude controller's rate limits are off by
    default), snap = half of jerk pi / (2 max(input_tc, 0.1)), input_tc being ATC_INPUT_TC."""
    jerk = np.asarray(wp_jerk, dtype=np.float64)
    tc = np.maximum(np.asarray(input_tc, dtype=np.float64), 0.1)
    return jerk, SNAP_SAFETY * jerk * math.pi / (2.0 * tc)


def kinematic_limit(delta: F64, limit_xy: F64 | float, limit_up: F64 | float, limit_dn: F64 | float) -> F64:
    """The largest rate along each direction ``delta`` (B, 3) (NED, z down) whose horizontal part stays within
    ``limit_xy`` and vertical part within ``limit_up`` (climbing) / ``limit_dn`` (descending); 0 for a zero vector."""
    d = np.asarray(delta, dtype=np.float64)
    n = np.linalg.norm(d, axis=-1)
    safe = np.where(n > 0.0, n, 1.0)
    h = np.hypot(d[..., 0], d[..., 1]) / safe
    vz = d[..., 2] / safe
    lim_z = np.where(vz < 0.0, limit_up, limit_dn)
    with np.errstate(divide="ignore"):
        by_xy = np.where(h > 0.0, limit_xy / np.where(h > 0.0, h, 1.0), np.inf)
        by_z = np.where(vz != 0.0, lim_z / np.where(vz != 0.0, np.abs(vz), 1.0), np.inf)
    return np.where(n > 0.0, np.minimum(by_xy, by_z), 0.0)  # type: ignore[no-any-return]


def _hold_time(c: F64, am: F64, half: F64) -> F64:
    """Longest acceleration hold t4 with the acceleration phase (rise c, hold, fall c, symmetric) within ``half``:
    the phase ends at speed am (c + t4) after 2 c + t4 seconds, covering am (c + t4) (2 c + t4) / 2."""
    return 0.5 * (-3.0 * c + np.sqrt(c * c + 8.0 * half / am))


def plan(length: F64 | float, limits: Limits) -> F64:
    """Profiles (B, PROFILE_SIZE) of legs of ``length`` (B,) m along the track, from rest to rest, with the given
    speed, acceleration, jerk and snap along the track (the ``*_xy`` fields; pass track limits from
    :func:`track_limits`). Non-positive lengths or limits give an empty leg (all zero)."""
    L = np.atleast_1d(np.asarray(length, dtype=np.float64))
    shape = L.shape
    vm, am0, jm0, sm = (np.broadcast_to(np.asarray(x, dtype=np.float64), shape).copy()
                        for x in (limits.speed_xy, limits.accel_xy, limits.jerk, limits.snap))  # fmt: skip
    ok = (L > 0.0) & (vm > 0.0) & (am0 > 0.0) & (jm0 > 0.0) & (sm > 0.0)
    ok &= np.isfinite(L) & np.isfinite(vm) & np.isfinite(am0) & np.isfinite(jm0) & np.isfinite(sm)
    L, vm, am0, jm0, sm = (np.where(ok, x, 1.0) for x in (L, vm, am0, jm0, sm))
    half = 0.5 * L
    tj = jm0 * math.pi / (2.0 * sm)
    # the largest acceleration the speed and half-length allow with jerk pulses of tj and no hold
    at = np.minimum(np.minimum(am0, vm / (2.0 * tj)), half / (4.0 * tj * tj))
    pulse = at < jm0 * tj  # even a full jerk pulse is too much: shrink tj and Jm together at the snap limit
    tj_s = np.minimum.reduce([tj, (half * math.pi / (8.0 * sm)) ** 0.25, (vm * math.pi / (4.0 * sm)) ** (1.0 / 3.0),
                              np.sqrt(am0 * math.pi / (2.0 * sm))])  # fmt: skip
    jm_s = 2.0 * sm * tj_s / math.pi
    am_s = jm_s * tj_s
    # full jerk pulses: the acceleration is lowered if its phase (no hold) overshoots the speed or half the leg
    u_v = 0.5 * (-tj + np.sqrt(tj * tj + 4.0 * vm / jm0)) + tj  # tj + Am / Jm with Am (tj + Am / Jm) = vm
    u_p = _cubic_root(tj, half / jm0)  # tj + Am / Jm with Am (tj + Am / Jm)^2 = half
    am_f = np.minimum(am0, jm0 * (np.minimum(u_v, u_p) - tj))
    jm = np.where(pulse, jm_s, jm0)
    tj = np.where(pulse, tj_s, tj)
    am = np.where(pulse, am_s, am_f)
    t2 = np.where(pulse, 0.0, np.maximum(am / jm - tj, 0.0))
    c = 2.0 * tj + t2  # rise (and fall) time of the acceleration
    t4 = np.maximum(np.minimum(vm / am - c, _hold_time(c, am, half)), 0.0)
    speed = am * (c + t4)
    p_acc = 0.5 * speed * (2.0 * c + t4)
    t15 = np.maximum(L - 2.0 * p_acc, 0.0) / speed
    t_end = 2.0 * (2.0 * c + t4) + t15
    out = np.stack([t_end, jm, tj, t2, t4, t2, t15], axis=-1)
    out[~ok] = 0.0
    return out  # type: ignore[no-any-return]


def _cubic_root(tj: F64, k: F64) -> F64:
    """The real root u > tj of u^3 - tj u^2 - k = 0 (k > 0): Cardano with u = w + tj / 3."""
    p = -tj * tj / 3.0
    q = -2.0 * tj**3 / 27.0 - k
    disc = np.sqrt(np.maximum(0.25 * q * q + p**3 / 27.0, 0.0))
    return np.cbrt(-0.5 * q + disc) + np.cbrt(-0.5 * q - disc) + tj / 3.0  # type: ignore[no-any-return]


def track_limits(delta: F64, limits: Limits) -> Limits:
    """The limits along each track ``delta`` (B, 3) NED: speed and acceleration from the horizontal and vertical
    ones (SCurve's kinematic_limit; one vertical acceleration both ways), jerk and snap as given."""
    return Limits(
        speed_xy=kinematic_limit(delta, limits.speed_xy, limits.speed_up, limits.speed_dn),
        speed_up=limits.speed_up, speed_dn=limits.speed_dn,
        accel_xy=kinematic_limit(delta, limits.accel_xy, limits.accel_z, limits.accel_z),
        accel_z=limits.accel_z, jerk=limits.jerk, snap=limits.snap,
    )  # fmt: skip


def plan_track(delta: F64, limits: Limits) -> F64:
    """Profiles of the straight legs ``delta`` (B, 3) NED (destination - origin) under horizontal/vertical limits."""
    d = np.atleast_2d(np.asarray(delta, dtype=np.float64))
    return plan(np.linalg.norm(d, axis=-1), track_limits(d, limits))


# ------------------------------------------------------------------------------------------------ evaluation
@inline_jit
def _segment(
    kind: int, jm: float, tj: float, s: float, a: float, v: float, p: float
) -> tuple[float, float, float, float]:
    """State (jerk, acc, vel, pos) after ``s`` seconds of one segment entered with (a, v, p): constant jerk ``jm``,
    or a raised-cosine ramp of duration ``tj`` up to (INCR) or down from (DECR) ``jm``."""
    if s <= 0.0:
        return (0.0, a, v, p)
    if kind == CONST or tj <= 0.0:
        return (jm, a + jm * s, v + a * s + 0.5 * jm * s * s, p + v * s + 0.5 * a * s * s + jm * s * s * s / 6.0)
    w = math.pi / tj
    h = 0.5 * jm
    sign = -1.0 if kind == INCR else 1.0
    sw, cw = math.sin(w * s), math.cos(w * s)
    j = h * (1.0 + sign * cw)
    acc = a + h * (s + sign * sw / w)
    vel = v + a * s + h * (0.5 * s * s - sign * (1.0 - cw) / (w * w))
    pos = p + v * s + 0.5 * a * s * s + h * (s * s * s / 6.0 + sign * s / (w * w) - sign * sw / (w * w * w))
    return (j, acc, vel, pos)


@inline_jit
def profile_state(prof: F64, t: float) -> tuple[float, float, float, float]:
    """(distance, speed, acceleration, jerk) along the track ``t`` s into the leg ``prof`` (PROFILE_SIZE row); held
    at the end (distance >= 0, speed >= 0)."""
    t_end = prof[P_T_END]
    if t_end <= 0.0:
        return (0.0, 0.0, 0.0, 0.0)
    jm, tj, t2, t4, t6, t15 = prof[P_JM], prof[P_TJ], prof[P_T2], prof[P_T4], prof[P_T6], prof[P_T15]
    t = min(max(t, 0.0), t_end)
    kinds = (INCR, CONST, DECR, CONST, INCR, CONST, DECR, CONST, INCR, CONST, DECR, CONST, INCR, CONST, DECR)
    jerks = (jm, jm, jm, 0.0, -jm, -jm, -jm, 0.0, -jm, -jm, -jm, 0.0, jm, jm, jm)
    durs = (tj, t2, tj, t4, tj, t6, tj, t15, tj, t6, tj, t4, tj, t2, tj)
    a = v = p = j = 0.0
    start = 0.0
    for k in range(N_SEGMENTS):
        d = durs[k]
        if t <= start:
            break
        j, a, v, p = _segment(kinds[k], jerks[k], tj, min(t - start, d), a, v, p)
        start += d
    if t >= t_end:
        a = j = 0.0
    return (max(p, 0.0), max(v, 0.0), a, j)


@inline_jit
def phase_time(prof: F64) -> float:
    """Duration of the leg's acceleration phase, which is also that of its deceleration phase (s)."""
    return float(4.0 * prof[P_TJ] + prof[P_T2] + prof[P_T4] + prof[P_T6]) if prof[P_T_END] > 0.0 else 0.0


@kernel_jit
def _evaluate(prof: F64, t: F64, out: F64) -> None:
    for b in range(prof.shape[0]):
        p, v, a, j = profile_state(prof[b], t[b])
        out[b, 0], out[b, 1], out[b, 2], out[b, 3] = p, v, a, j


def evaluate(profile: F64, t: F64 | float) -> tuple[F64, F64, F64, F64]:
    """Distance, speed, acceleration and jerk along the track (each (B,)) at times ``t`` (B,) s into the legs."""
    prof = np.ascontiguousarray(np.atleast_2d(profile), dtype=np.float64)
    times = np.ascontiguousarray(np.broadcast_to(np.asarray(t, dtype=np.float64), prof.shape[:1]))
    out = np.empty((prof.shape[0], 4))
    _evaluate(prof, times, out)
    return out[:, 0], out[:, 1], out[:, 2], out[:, 3]
