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

import math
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


def braking_points(position: Floats, velocity: Floats, acc_hor: float, acc_ver: float,
                   jerk: float = math.inf) -> Floats:
    """(B, 3): where a vehicle at ``position`` moving at ``velocity`` (NED) comes to rest braking at ``acc_hor``
    (along its horizontal velocity) and ``acc_ver`` with the deceleration ramped up at ``jerk``:
    v |v| / 2a + v a / 2j, the stopping point of a jerk-limited brake (PX4's Hold) and the test point of GF_PREDICT."""
    a_h, a_v = max(acc_hor, 1e-3), max(acc_ver, 1e-3)
    j = max(jerk, 1e-3)
    speed = np.hypot(velocity[:, 0], velocity[:, 1])
    out = position.astype(np.float64, copy=True)
    out[:, :2] += velocity[:, :2] * (speed / (2.0 * a_h) + a_h / (2.0 * j))[:, None]
    out[:, 2] += velocity[:, 2] * (np.abs(velocity[:, 2]) / (2.0 * a_v) + a_v / (2.0 * j))
    return out
