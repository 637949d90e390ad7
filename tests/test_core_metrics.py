"""core.metrics on hand-made cases: the definitions both the campaign engine and the SITL mission recorder use."""

from __future__ import annotations

import math

import numpy as np

from flycam_sitl.core.metrics import goal_error, min_separation, pair_distances, settle_times

T = np.array([0.0, 0.5, 1.0, 1.5, 2.0])


def test_goal_error_is_the_distance_to_each_goal() -> None:
    x = np.array([[[3.0, 4.0, 0.0], [1.0, 1.0, 1.0]]])
    g = np.array([[[0.0, 0.0, 0.0], [1.0, 1.0, -1.0]]])
    np.testing.assert_array_equal(goal_error(x, g), [[5.0, 2.0]])


def test_settle_time_is_the_start_of_the_final_run_below_tolerance() -> None:
    # (runs=2, K=5, N=3); tol = 1
    err = np.array([
        [[2.0, 0.5, 2.0], [0.9, 0.5, 2.0], [1.5, 0.5, 2.0], [0.2, 0.5, 0.1], [0.1, 0.5, 1.0]],
        [[0.5, 2.0, np.nan], [0.5, 0.5, 0.5], [0.5, 0.5, 0.5], [0.5, 1.0, 0.5], [0.5, 0.5, 0.5]],
    ])
    out = settle_times(err, T, 1.0)
    assert out.shape == (2, 3)
    # dips below at 0.5 s but comes back above at 1.0 s: settled from 1.5 s; always below: 0; ends at exactly tol: never
    assert out[0, 0] == 1.5 and out[0, 1] == 0.0 and math.isnan(out[0, 2])
    # exactly tol counts as outside (strictly below is required); a NaN sample counts as outside
    assert out[1, 0] == 0.0 and out[1, 1] == 2.0 and out[1, 2] == 0.5


def test_settle_time_of_a_single_series_and_of_no_samples() -> None:
    np.testing.assert_array_equal(settle_times(np.array([[3.0], [0.0], [0.0], [0.0], [0.0]]), T, 1.0), [0.5])
    assert settle_times(np.zeros((0, 2)), np.zeros(0), 1.0).shape == (2,)
    assert np.isnan(settle_times(np.zeros((0, 2)), np.zeros(0), 1.0)).all()


def test_pair_distances_and_min_separation() -> None:
    # two runs of three cameras: a 3-4-5 triangle, and a line with spacing 1 and 2
    x = np.array([
        [[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [0.0, 4.0, 0.0]],
        [[0.0, 0.0, -1.0], [0.0, 0.0, 0.0], [0.0, 0.0, 2.0]],
    ])
    d = pair_distances(x)
    np.testing.assert_array_equal(d[0], [[np.inf, 3.0, 4.0], [3.0, np.inf, 5.0], [4.0, 5.0, np.inf]])
    np.testing.assert_array_equal(d[1], d[1].T)
    np.testing.assert_array_equal(min_separation(d), [3.0, 1.0])
    # one camera has no neighbour: +inf for every sample
    np.testing.assert_array_equal(min_separation(pair_distances(np.zeros((4, 1, 3)))), [np.inf] * 4)
