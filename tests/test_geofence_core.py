"""core/geofence.py: the batched breach tests against hand-worked cases."""

from __future__ import annotations

import numpy as np

from flycam_sitl.core.geofence import (
    BrakeLimits,
    FenceAreas,
    braking_offsets,
    cylinder_breached,
    distance_to_fence,
    fence_breached,
    inside_circles,
    inside_polygons,
    polygon_areas,
    predicted_points,
    stop_distance,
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


def test_cylinder() -> None:
    offsets = np.array([[3.0, 4.0, -1.0], [3.0, 4.1, -1.0], [0.0, 0.0, -7.0]])  # NED from home
    hor, ver = cylinder_breached(offsets, 5.0, 6.0)
    assert hor.tolist() == [False, True, False] and ver.tolist() == [False, False, True]
    off = cylinder_breached(offsets, 0.0, 0.0)  # 0 = off
    assert not off[0].any() and not off[1].any()


def _simulated_stop(v: float, a0: float, acc: float, jerk: float, dt: float = 2e-5) -> float:
    """The same brake stepped in time by the bang-bang rule (no closed form): jerk down while releasing now would
    still leave speed and the deceleration is below ``acc``, hold it, release once releasing ends at rest."""
    x, a = 0.0, a0
    while v > 0.0 or a > 0.0:
        rest_if_released = v - a * a / (2.0 * jerk) if a < 0 else v + a * a / (2.0 * jerk)
        if rest_if_released > 0.0:
            a = max(a - jerk * dt, -acc)
        else:
            a = min(a + jerk * dt, 0.0)
        x += v * dt
        v += a * dt
        if v <= 0.0 and a >= 0.0:
            break
    return x


def test_stop_distance_is_the_jerk_limited_brake() -> None:
    # PX4's defaults (MPC_ACC_HOR 3, MPC_ACC_HOR_MAX 5, MPC_JERK_AUTO 4) from 5 m/s: -4 m/s^3 for 2 s (to -3 m/s^2,
    # 14.667 m, 7 m/s left), -3 m/s^2 for 1.958 s (7.956 m), +4 m/s^3 for 0.75 s (0.281 m)
    assert np.allclose(stop_distance(np.array([5.0]), 5.0, 3.0, 4.0), [22.903646], atol=1e-5)
    # from rest at +4 m/s^2, braking at 3: the deceleration peaks at sqrt(8) < 3, no constant phase
    assert np.allclose(stop_distance(np.array([0.0]), 4.0, 3.0, 4.0), [2.747547], atol=1e-5)
    for v, a0, acc, j in [(5.0, 5.0, 3.0, 4.0), (0.3, 5.0, 3.0, 8.0), (8.0, 0.0, 6.0, 20.0), (1.0, 2.0, 9.0, 3.0)]:
        assert abs(float(stop_distance(np.array([v]), a0, acc, j)[0]) - _simulated_stop(v, a0, acc, j)) < 2e-3


def test_gf_predict_test_points() -> None:
    lim = BrakeLimits()  # PX4's defaults
    vel = np.array([[3.0, 4.0, 0.0], [0.0, 0.0, -2.0], [0.0, 0.0, 2.0]])  # 5 m/s north-east, climbing, sinking
    hor, ver = braking_offsets(vel, lim)
    assert np.isclose(hor[0], 22.903646 + 0.2 * 5.0, atol=1e-5)  # plus one 200 ms check interval
    assert ver[1] > 0 > ver[2]  # up positive
    # a climb brakes at MPC_ACC_DOWN_MAX (3), a descent at MPC_ACC_UP_MAX (4), both from max(4, 3)
    assert np.isclose(ver[1], stop_distance(np.array([2.0]), 4.0, 3.0, 4.0)[0] + 0.4)
    assert np.isclose(-ver[2], stop_distance(np.array([2.0]), 4.0, 4.0, 4.0)[0] + 0.4)
    pts = predicted_points(np.array([[1.0, 2.0, -3.0]] * 3), vel, lim)
    assert np.allclose(pts[0], [1.0 + 0.6 * hor[0], 2.0 + 0.8 * hor[0], -3.0])
    assert np.allclose(pts[1:, 2], [-3.0 - ver[1], -3.0 - ver[2]])
    # at rest horizontally PX4's profile still starts at +MPC_ACC_HOR_MAX (5.40 m) along atan2(0, 0) = north
    assert np.allclose(pts[1:, :2], [[1.0 + 5.403646, 2.0], [1.0 + 5.403646, 2.0]], atol=1e-5)


def test_distance_to_fence_bisects_to_half_a_metre() -> None:
    vertices, counts, inc = polygon_areas([SQUARE], [True])  # inclusion: leaving at north 10
    areas = FenceAreas(vertices, counts, inc)
    pos = np.array([[0.0, 0.0], [9.8, 0.0], [0.0, 0.0]])
    units = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    d = distance_to_fence(pos, units, np.array([30.0, 30.0, 4.0]), areas)
    assert abs(d[0] - 10.0) <= 0.5 and abs(d[1] - 0.2) <= 0.5
    assert d[2] > 3.5  # no fence within reach: the search ends near the reach


