"""Geofence breach tests, batched: points against inclusion/exclusion polygons and circles, and PX4's cylinder around
home (GF_MAX_HOR_DIST / GF_MAX_VER_DIST). Pure numpy, no I/O.

Everything works in a local horizontal frame (north, east in metres) and over a batch of points ``(B, 2)``:
polygons are a padded vertex array ``(P, V, 2)`` with a vertex count per polygon, circles a centre array ``(C, 2)``
with radii. The semantics are PX4's (navigator/geofence.cpp): a point breaches the fence when it is outside any
inclusion area or inside any exclusion area (areas are AND-ed, not OR-ed); a circle contains a point when its
distance is strictly less than the radius; polygons use the even-odd crossing rule (PNPOLY). Empty fences contain
every point.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

Floats = NDArray[np.float64]
Bools = NDArray[np.bool_]
Ints = NDArray[np.int64]


def _empty(*shape: int) -> Floats:
    return np.zeros(shape, dtype=np.float64)


@dataclass(frozen=True)
class FenceAreas:
    """The areas of one fence, in the local frame (metres north, east)."""

    vertices: Floats = field(default_factory=lambda: _empty(0, 0, 2))  # (P, V, 2), rows past counts[p] unused
    counts: Ints = field(default_factory=lambda: np.zeros(0, dtype=np.int64))  # (P,)
    poly_inclusion: Bools = field(default_factory=lambda: np.zeros(0, dtype=np.bool_))  # (P,)
    centres: Floats = field(default_factory=lambda: _empty(0, 2))  # (C, 2)
    radii: Floats = field(default_factory=lambda: _empty(0))  # (C,)
    circle_inclusion: Bools = field(default_factory=lambda: np.zeros(0, dtype=np.bool_))  # (C,)

    @property
    def empty(self) -> bool:
        return len(self.counts) == 0 and len(self.radii) == 0

    @property
    def has_inclusion(self) -> bool:
        return bool(self.poly_inclusion.any() or self.circle_inclusion.any())


def polygon_areas(polygons: list[Floats], inclusion: list[bool]) -> tuple[Floats, Ints, Bools]:
    """Pack polygons (each ``(n_i, 2)``, n_i >= 3) into the padded ``(P, V, 2)`` form of FenceAreas."""
    n_max = max((len(p) for p in polygons), default=0)
    vertices = _empty(len(polygons), n_max, 2)
    for k, p in enumerate(polygons):
        vertices[k, : len(p)] = p
        vertices[k, len(p) :] = p[-1]  # padding repeats the last vertex: degenerate edges never cross
    counts = np.array([len(p) for p in polygons], dtype=np.int64)
    return vertices, counts, np.array(inclusion, dtype=np.bool_)


def inside_polygons(points: Floats, vertices: Floats, counts: Ints) -> Bools:
    """(B, P): point b inside polygon p (even-odd rule on (north, east); PX4's PNPOLY with lat = north,
    lon = east)."""
    n_poly, n_vert = vertices.shape[0], vertices.shape[1]
    if n_poly == 0 or n_vert == 0:
        return np.zeros((len(points), n_poly), dtype=np.bool_)
    k = np.arange(n_vert)
    # edge k joins vertex k and its predecessor (vertex count-1 for k = 0); padded k >= count are masked out
    prev = np.where(k[None, :] == 0, counts[:, None] - 1, k[None, :] - 1)  # (P, V)
    vi = vertices  # (P, V, 2)
    vj = np.take_along_axis(vertices, prev[:, :, None].repeat(2, axis=2), axis=1)
    valid = k[None, :] < counts[:, None]  # (P, V)
    pn = points[:, 0][:, None, None]  # (B, 1, 1)
    pe = points[:, 1][:, None, None]
    ni, ei = vi[None, :, :, 0], vi[None, :, :, 1]  # (1, P, V)
    nj, ej = vj[None, :, :, 0], vj[None, :, :, 1]
    straddles = (ei >= pe) != (ej >= pe)
    de = np.where(straddles, ej - ei, 1.0)  # no division by zero where the edge does not straddle
    north_on_edge = (nj - ni) * (pe - ei) / de + ni
    crosses = straddles & (pn <= north_on_edge) & valid[None, :, :]
    return np.asarray(crosses.sum(axis=2) % 2 == 1, dtype=np.bool_)


def inside_circles(points: Floats, centres: Floats, radii: Floats) -> Bools:
    """(B, C): point b strictly inside circle c."""
    d = points[:, None, :] - centres[None, :, :]
    return np.asarray((d * d).sum(axis=2) < (radii * radii)[None, :], dtype=np.bool_)


def area_breached(points: Floats, areas: FenceAreas) -> tuple[Bools, Bools]:
    """(B, P) and (B, C): polygon p / circle c breached by point b on its own (outside an inclusion area, inside an
    exclusion area)."""
    in_poly = inside_polygons(points, areas.vertices, areas.counts)
    in_circle = inside_circles(points, areas.centres, areas.radii)
    poly_bad = np.where(areas.poly_inclusion[None, :], ~in_poly, in_poly)
    circle_bad = np.where(areas.circle_inclusion[None, :], ~in_circle, in_circle)
    return np.asarray(poly_bad, dtype=np.bool_), np.asarray(circle_bad, dtype=np.bool_)


def fence_breached(points: Floats, areas: FenceAreas) -> Bools:
    """(B,): outside any inclusion area or inside any exclusion area (False for every point of an empty fence)."""
    poly_bad, circle_bad = area_breached(points, areas)
    return np.asarray(poly_bad.any(axis=1) | circle_bad.any(axis=1), dtype=np.bool_)


def cylinder_breached(offsets: Floats, max_hor: float, max_ver: float) -> tuple[Bools, Bools]:
    """PX4's failsafe cylinder: offsets ``(B, 3)`` NED from home; (horizontal, vertical) breach per point.
    A limit <= 0 is off; a breach is a horizontal distance or a height above home strictly past the limit."""
    hor = np.hypot(offsets[:, 0], offsets[:, 1])
    up = -offsets[:, 2]
    hor_bad = (hor > max_hor) if max_hor > 0 else np.zeros(len(offsets), dtype=np.bool_)
    ver_bad = (up > max_ver) if max_ver > 0 else np.zeros(len(offsets), dtype=np.bool_)
    return np.asarray(hor_bad, dtype=np.bool_), np.asarray(ver_bad, dtype=np.bool_)


@dataclass(frozen=True)
class BrakeLimits:
    """PX4's limits its geofence prediction brakes with (MPC_ACC_HOR, MPC_ACC_HOR_MAX, MPC_ACC_UP_MAX,
    MPC_ACC_DOWN_MAX in m/s^2, MPC_JERK_AUTO in m/s^3); PX4's defaults."""

    acc_hor: float = 3.0
    acc_hor_max: float = 5.0
    acc_up: float = 4.0
    acc_down: float = 3.0
    jerk: float = 4.0


#: PX4's geofence check interval (GEOFENCE_CHECK_INTERVAL_US): the prediction adds the distance flown in it
CHECK_INTERVAL_S = 0.2


def stop_distance(speed: Floats, a0: float, acc: float, jerk: float) -> Floats:
    """(B,): distance flown from ``speed`` (>= 0) and an acceleration ``a0`` (>= 0, along the motion) to rest by the
    time-optimal jerk-limited profile (PX4's VelocitySmoothing towards 0): the jerk -``jerk`` turns the acceleration
    into a deceleration up to ``acc``, held, then released at +``jerk`` to end at rest with zero acceleration."""
    v = np.maximum(np.asarray(speed, dtype=np.float64), 0.0)
    j, a = max(jerk, 1e-3), max(acc, 1e-3)
    a_p = np.minimum(np.sqrt(j * v + 0.5 * a0 * a0), a)  # peak deceleration (below acc: no constant phase)
    t1, t3 = (a0 + a_p) / j, a_p / j
    x1 = v * t1 + a0 * t1**2 / 2.0 - j * t1**3 / 6.0
    v1 = v + a0 * t1 - j * t1**2 / 2.0
    t2 = np.maximum(v1 - a_p**2 / (2.0 * j), 0.0) / np.maximum(a_p, 1e-9)
    x2 = v1 * t2 - a_p * t2**2 / 2.0
    v2 = v1 - a_p * t2
    x3 = v2 * t3 - a_p * t3**2 / 2.0 + j * t3**3 / 6.0
    return np.asarray(x1 + x2 + x3, dtype=np.float64)


def braking_offsets(velocity: Floats, lim: BrakeLimits) -> tuple[Floats, Floats]:
    """PX4's GF_PREDICT distances for velocities ``(B, 3)`` NED (GeofenceBreachAvoidance): (horizontal (B,) >= 0
    along the course over ground, vertical (B,) signed, up positive) = the stop of a profile that starts at the
    largest acceleration along the motion (max(MPC_ACC_HOR, MPC_ACC_HOR_MAX); vertically max(up, down)), brakes at
    MPC_ACC_HOR (a climb at MPC_ACC_DOWN_MAX, a descent at MPC_ACC_UP_MAX) with MPC_JERK_AUTO, plus one check
    interval of flight."""
    hor_speed = np.hypot(velocity[:, 0], velocity[:, 1])
    hor = stop_distance(hor_speed, max(lim.acc_hor, lim.acc_hor_max), lim.acc_hor, lim.jerk)
    climb = -velocity[:, 2]
    a0_v = max(lim.acc_up, lim.acc_down)
    ver_up = stop_distance(np.abs(climb), a0_v, lim.acc_down, lim.jerk)
    ver_down = stop_distance(np.abs(climb), a0_v, lim.acc_up, lim.jerk)
    ver = np.where(climb > 0, ver_up, ver_down) + CHECK_INTERVAL_S * np.abs(climb)
    return hor + CHECK_INTERVAL_S * hor_speed, np.sign(climb) * ver


def fence_margins(lim: BrakeLimits) -> tuple[float, float]:
    """PX4's minimum distances a multicopter's geofence loiter point keeps from the fence (horizontal, vertical):
    twice the stop of the prediction's profile from rest."""
    zero = np.zeros(1)
    hor = stop_distance(zero, max(lim.acc_hor, lim.acc_hor_max), lim.acc_hor, lim.jerk)
    ver = stop_distance(zero, max(lim.acc_up, lim.acc_down), lim.acc_down, lim.jerk)
    return 2.0 * float(hor[0]), 2.0 * float(ver[0])


def course_units(velocity: Floats) -> Floats:
    """(B, 2) unit course over ground (north, east); north for a vehicle at rest (PX4's atan2(0, 0) = 0)."""
    bearing = np.arctan2(velocity[:, 1], velocity[:, 0])
    return np.stack([np.cos(bearing), np.sin(bearing)], axis=1)


def predicted_points(position: Floats, velocity: Floats, lim: BrakeLimits) -> Floats:
    """(B, 3) NED: the GF_PREDICT test points, ``braking_offsets`` ahead along the course and vertically."""
    hor, ver = braking_offsets(velocity, lim)
    out = position.astype(np.float64, copy=True)
    out[:, :2] += course_units(velocity) * hor[:, None]
    out[:, 2] -= ver
    return out


def distance_to_fence(position: Floats, units: Floats, reach: Floats, areas: FenceAreas) -> Floats:
    """(B,): PX4's bisection for the fence along ``units`` (B, 2) from ``position`` (B, 2) within ``reach`` (B,),
    to 0.5 m: the last midpoint tried (``reach`` / 2 first; an outside point halves towards the vehicle)."""
    lo, hi = np.zeros(len(position)), np.asarray(reach, dtype=np.float64).copy()
    cur = hi / 2.0
    active = (hi - lo) > 0.5
    while active.any():
        outside = fence_breached(position + units * cur[:, None], areas)
        hi = np.where(active & outside, cur, hi)
        lo = np.where(active & ~outside, cur, lo)
        cur = np.where(active, (hi + lo) / 2.0, cur)
        active = (hi - lo) > 0.5
    return cur
