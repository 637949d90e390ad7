"""core/geofence.py: the batched breach tests against hand-worked cases."""

from __future__ import annotations

import numpy as np

from flycam_sitl.core.geofence import (
    FenceAreas,
    braking_points,
    cylinder_breached,
    fence_breached,
    inside_circles,
    inside_polygons,
    polygon_areas,
)  # fmt: skip

SQUARE = np.array([[-10.0, -10.0], [10.0, -10.0], [10.0, 10.0], [-10.0, 10.0]])
#: a concave "U": the notch (north 0..8, east -2..2) is outside
U_SHAPE = np.array([[-10.0, -10.0], [10.0, -10.0], [10.0, -2.0], [0.0, -2.0], [0.0, 2.0], [10.0, 2.0],
                    [10.0, 10.0], [-10.0, 10.0]])  # fmt: skip


def test_points_in_polygons_of_different_vertex_counts() -> None:
    tri = np.array([[0.0, 0.0], [5.0, 0.0], [0.0, 5.0]])
    vertices, counts, _ = polygon_areas([SQUARE, U_SHAPE, tri], [True, True, False])
    assert vertices.shape == (3, 8, 2) and counts.tolist() == [4, 8, 3]
    pts = np.array([[0.0, -5.0], [11.0, 0.0], [5.0, 0.0], [-5.0, 0.0], [1.0, 1.0], [9.9, 9.9], [3.0, 3.0]])
    got = inside_polygons(pts, vertices, counts)
    assert got.shape == (7, 3)
    assert got[:, 0].tolist() == [True, False, True, True, True, True, True]
    assert got[:, 1].tolist() == [True, False, False, True, False, True, True]  # (5, 0), (1, 1) in the notch
    assert got[:, 2].tolist() == [False, False, False, False, True, False, False]  # (3, 3): past the hypotenuse


def test_circles_are_strict_and_fence_areas_are_anded() -> None:
    centres, radii = np.array([[0.0, 0.0], [0.0, 12.0]]), np.array([10.0, 3.0])
    pts = np.array([[0.0, 9.99], [0.0, 10.0], [0.0, 12.0], [0.0, 20.0]])
    # 9.99 / 10.0 m from the first centre (radius 10: strict), 2.01 / 2 / 0 / 8 m from the second (radius 3)
    assert inside_circles(pts, centres, radii).tolist() == [[True, True], [False, True], [False, True],
                                                            [False, False]]  # fmt: skip
    vertices, counts, inc = polygon_areas([SQUARE], [True])
    areas = FenceAreas(vertices, counts, inc, np.array([[0.0, 8.0]]), np.array([1.0]), np.array([False]))
    # inside the square but inside the exclusion circle; outside the square; inside only
    pts = np.array([[0.0, 8.5], [0.0, 10.5], [0.0, 0.0]])
    assert fence_breached(pts, areas).tolist() == [True, True, False]
    assert FenceAreas().empty and not fence_breached(pts, FenceAreas()).any()
    assert areas.has_inclusion and not areas.empty


def test_cylinder_and_braking_points() -> None:
    offsets = np.array([[3.0, 4.0, -1.0], [3.0, 4.1, -1.0], [0.0, 0.0, -7.0]])  # NED from home
    hor, ver = cylinder_breached(offsets, 5.0, 6.0)
    assert hor.tolist() == [False, True, False] and ver.tolist() == [False, False, True]
    off = cylinder_breached(offsets, 0.0, 0.0)  # 0 = off
    assert not off[0].any() and not off[1].any()
    stop = braking_points(np.array([[1.0, 2.0, -3.0]]), np.array([[3.0, 4.0, 2.0]]), 5.0, 4.0)
    # speed 5 m/s at 5 m/s^2: 2.5 m along (0.6, 0.8); 2 m/s down at 4 m/s^2: 0.5 m
    assert np.allclose(stop, [[1.0 + 1.5, 2.0 + 2.0, -2.5]])
    # with a jerk of 2 m/s^3 the deceleration ramps up for 2.5 s: v a / 2j = 5 * 5 / 4 = 6.25 m more (0.6, 0.8)
    stop = braking_points(np.zeros((1, 3)), np.array([[3.0, 4.0, 0.0]]), 5.0, 4.0, jerk=2.0)
    assert np.allclose(stop, [[0.6 * 8.75, 0.8 * 8.75, 0.0]])
