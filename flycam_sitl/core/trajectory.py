"""Jerk-limited straight-line trajectory toward a target (the AUTO modes of the PX4 envelope), as scalar kernels.

The reference (p, v, a) is driven toward the target in two steps per frame, after PX4's position smoothing
(FlightTaskAuto + PositionSmoothing/VelocitySmoothing), written independently:

1. a desired velocity along the straight line to the target, as fast as the horizontal cruise speed and the vertical
   speed limits allow and never faster than the speed from which the reference can still stop at the target:
   horizontally the exact jerk-limited stop (:func:`stop_speed`), vertically PX4's conservative braking curve
   (:func:`max_speed_from_distance`, PositionSmoothing's vertical speed: an exponential-like approach at
   jerk / (2 acc) per second over the last metres);
2. the reference acceleration moves toward the acceleration that reaches that velocity, with the jerk bounded
   (horizontal as a 2-vector, vertical on its own within one acceleration limit chosen by the direction of the
   desired vertical velocity, as PX4 sets its z limit: up MPC_ACC_UP_MAX, down MPC_ACC_DOWN_MAX), and the reference
   is integrated exactly for a constant jerk over the frame. The axes are time-synchronised as PX4's
   VelocitySmoothing::timeSynchronization does it: the axis (horizontal or vertical) whose velocity change would be
   over sooner is planned to take as long as the other (:func:`change_time`, :func:`synced_acc`), so a climb that
   turns into a level leg keeps climbing, slowing down, while the horizontal speed builds up.

Near the target the three stages are linear (position, velocity and acceleration gains K_POS, K_VEL, K_ACC: a
triple pole), so the reference settles without overshoot; far from it the limits shape a trapezoidal acceleration.

Close to the target at low speed the reference is snapped onto it (PX4 locks the position setpoint the same way).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from flycam_sitl.core._jit import inline_jit

F64 = NDArray[np.float64]
_EPS = 1e-9
#: distance (m) and speed (m/s) under which the reference is snapped onto the target
SNAP_DIST = 0.01
SNAP_SPEED = 0.05


@inline_jit
def stop_speed(jerk: float, acc: float, dist: float) -> float:
    """Largest speed from which a jerk-limited stop (acceleration ramped 0 -> -acc -> 0) ends within ``dist``.

    With a ramp time t = acc / jerk the stopping distance from v >= acc^2/jerk is v^2/(2 acc) + v t/2; below that
    speed the profile is a triangle with distance v^1.5 / sqrt(jerk) (v = jerk t^2).
    """
    if dist <= 0.0:
        return 0.0
    t = acc / jerk
    v_tri = acc * t  # speed at which the profile stops being a triangle
    if dist <= v_tri ** 1.5 / math.sqrt(jerk):
        return float((dist * math.sqrt(jerk)) ** (2.0 / 3.0))
    b = 0.5 * t
    return acc * (-b + math.sqrt(b * b + 2.0 * dist / acc))


@inline_jit
def max_speed_from_distance(jerk: float, acc: float, dist: float, final: float = 0.0) -> float:
    """PX4's largest speed ``dist`` before a point to be passed at ``final`` (math::trajectory
    computeMaxSpeedFromDistance): a constant-deceleration stop that first loses 2 acc / jerk seconds to the
    acceleration's reversal, v^2 = final^2 + 2 acc (dist - 2 v acc / jerk), solved for v (never below ``final``).

    Near the point v ~ jerk dist / (2 acc): the approach ends as a first-order lag, not a stop."""
    b = 4.0 * acc * acc / jerk
    c = -2.0 * acc * max(dist, 0.0) - final * final
    return max(0.5 * (-b + math.sqrt(b * b - 4.0 * c)), final)


#: gains of the linear zone near the target (1/s): the reference is a triple pole at -3/s there, no overshoot
K_POS, K_VEL, K_ACC = 1.0, 3.0, 9.0
#: length of the reference state: p, v, a and the last desired velocity
TRAJ_SIZE = 12


@inline_jit
def _acc_toward(dv: float, jerk: float) -> float:
    """Size of the acceleration that closes a velocity gap |dv| and can still arrive with zero acceleration.

    The curve a = sqrt(2 j dv) is planned with half the jerk limit (j = jerk / 2), so that the acceleration loop
    can follow it without falling behind (which would overshoot the desired velocity).
    """
    return min(K_VEL * dv, math.sqrt(jerk * dv))


@inline_jit
def change_time(a0: float, gap: float, jerk: float, acc: float) -> float:
    """Shortest time of a jerk-limited velocity change by ``gap`` (>= 0) starting at acceleration ``a0`` (along the
    gap) and ending at zero acceleration, within +-``acc``: PX4's VelocitySmoothing durations T1 + T2 + T3."""
    if gap <= 0.0:
        return max(a0, 0.0) / jerk
    if a0 > 0.0 and a0 * a0 > 2.0 * jerk * gap:  # already too fast a change: only the acceleration's ramp-down
        return a0 / jerk
    peak = math.sqrt(0.5 * (2.0 * jerk * gap + a0 * a0))  # triangle: up to the peak, down to zero
    if peak <= acc:
        return (2.0 * peak - a0) / jerk
    flat = (gap - (2.0 * acc * acc - a0 * a0) / (2.0 * jerk)) / acc  # trapezoid: the time at the limit
    return (2.0 * acc - a0) / jerk + max(flat, 0.0)


@inline_jit
def synced_acc(gap: float, total: float, jerk: float) -> float:
    """The peak acceleration of a jerk-limited velocity change by ``gap`` (>= 0) stretched to last ``total`` seconds
    (ramp up, constant, ramp down: gap = peak (total - peak / jerk)), as VelocitySmoothing's
    updateDurationsGivenTotalTime plans the axes that would finish first."""
    if gap <= 0.0 or total <= 0.0:
        return 0.0
    disc = total * total - 4.0 * gap / jerk
    if disc <= 0.0:
        return 0.5 * jerk * total
    return 0.5 * jerk * (total - math.sqrt(disc))


@inline_jit
def desired_velocity(
    d0: float, d1: float, d2: float, v_xy: float, v_up: float, v_dn: float, acc_xy: float, acc_up: float,
    acc_dn: float, jerk: float,
) -> tuple[float, float, float]:
    """Velocity along the line to the target (offset d), within the speed limits and the stopping speeds."""
    dist = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    if dist < _EPS:
        return 0.0, 0.0, 0.0
    dxy = math.sqrt(d0 * d0 + d1 * d1)
    s = K_POS * dist
    if dxy > _EPS:
        ux = dxy / dist
        s = min(s, v_xy / ux, stop_speed(jerk, acc_xy, dxy) / ux)
    uz = abs(d2) / dist
    if uz > _EPS:
        down = d2 > 0.0
        v_z = v_dn if down else v_up
        acc_z = acc_dn if down else acc_up  # PX4's z limit of the move's direction, braking included
        s = min(s, v_z / uz, max_speed_from_distance(jerk, acc_z, abs(d2)) / uz)
    k = s / dist
    return k * d0, k * d1, k * d2


@inline_jit
def smooth_step(
    tr: F64, target: tuple[float, float, float], lim: tuple[float, float, float, float, float, float, float],
    dt: float,
) -> None:
    """Advance the reference ``tr`` = (p0..2, v0..2, a0..2, desired velocity of the last frame 0..2) by dt.

    ``lim`` = (v_xy, v_up, v_dn, acc_xy, acc_up, acc_dn, jerk), all > 0 (m/s, m/s^2, m/s^3; NED, z down).
    """
    v_xy, v_up, v_dn, acc_xy, acc_up, acc_dn, jerk = lim
    d0, d1, d2 = target[0] - tr[0], target[1] - tr[1], target[2] - tr[2]
    vd = desired_velocity(d0, d1, d2, v_xy, v_up, v_dn, acc_xy, acc_up, acc_dn, jerk)
    # feed-forward: the rate of change of the desired velocity since the last frame (its own lag otherwise
    # carries the reference past the target)
    f0, f1, f2 = (vd[0] - tr[9]) / dt, (vd[1] - tr[10]) / dt, (vd[2] - tr[11]) / dt
    tr[9], tr[10], tr[11] = vd
    # horizontal: one 2-vector, so that the reference stays on the line
    e0, e1 = vd[0] - tr[3], vd[1] - tr[4]
    ne = math.sqrt(e0 * e0 + e1 * e1)
    e2 = vd[2] - tr[5]
    acc_z = acc_up if vd[2] < 0.0 else acc_dn
    # time synchronisation: the shorter of the two velocity changes is stretched to the longer one's duration
    t_xy = change_time((tr[6] * e0 + tr[7] * e1) / ne, ne, jerk, acc_xy) if ne > _EPS else 0.0
    t_z = change_time(tr[8] * (1.0 if e2 >= 0.0 else -1.0), abs(e2), jerk, acc_z)
    total = max(t_xy, t_z)
    at0, at1 = f0, f1
    if ne > _EPS:
        amag = _acc_toward(ne, jerk)
        if t_xy < total:
            amag = min(amag, synced_acc(ne, total, jerk))
        at0, at1 = at0 + amag * e0 / ne, at1 + amag * e1 / ne
    na = math.sqrt(at0 * at0 + at1 * at1)
    if na > acc_xy:
        at0, at1 = at0 * acc_xy / na, at1 * acc_xy / na
    j0, j1 = K_ACC * (at0 - tr[6]), K_ACC * (at1 - tr[7])
    nj = math.sqrt(j0 * j0 + j1 * j1)
    if nj > jerk:
        j0, j1 = j0 * jerk / nj, j1 * jerk / nj
    # vertical (z down): one acceleration limit both ways, the move's (PX4: MPC_ACC_UP_MAX while the desired
    # vertical velocity is upward, MPC_ACC_DOWN_MAX otherwise)
    az = _acc_toward(abs(e2), jerk)
    if t_z < total:
        az = min(az, synced_acc(abs(e2), total, jerk))
    at2 = f2 + (az if e2 >= 0.0 else -az)
    at2 = min(max(at2, -acc_z), acc_z)
    j2 = min(max(K_ACC * (at2 - tr[8]), -jerk), jerk)
    for i, j in ((0, j0), (1, j1), (2, j2)):
        p, v, a = tr[i], tr[3 + i], tr[6 + i]
        tr[i] = p + v * dt + 0.5 * a * dt * dt + j * dt * dt * dt / 6.0
        tr[3 + i] = v + a * dt + 0.5 * j * dt * dt
        tr[6 + i] = a + j * dt
    _snap(tr, target)


@inline_jit
def _snap(tr: F64, target: tuple[float, float, float]) -> None:
    d = math.sqrt((target[0] - tr[0]) ** 2 + (target[1] - tr[1]) ** 2 + (target[2] - tr[2]) ** 2)
    s = math.sqrt(tr[3] * tr[3] + tr[4] * tr[4] + tr[5] * tr[5])
    if d < SNAP_DIST and s < SNAP_SPEED:
        for i in range(3):
            tr[i] = target[i]
            tr[3 + i] = 0.0
            tr[6 + i] = 0.0
            tr[9 + i] = 0.0
