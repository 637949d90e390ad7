"""Formation metrics, batched: the one definition of goal error, settle time and camera separation.

The campaign engine (``apps/campaign/engine.py``, arrays of runs x steps x cameras) and the SITL mission recorder
(``apps/mission_run/metrics.py``, one mission's ground truth) both measure with these. Shapes: leading batch dims
``(...)`` (e.g. runs), then a time axis K where there is one, then the cameras N.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from flycam_sitl.core.forces import dot3

F64 = NDArray[np.float64]


def goal_error(x: F64, g: F64) -> F64:
    """d_i = |x_i - g_i|: (..., N, 3) positions and goals -> (..., N) distances (m)."""
    e = x - g
    out: F64 = np.sqrt(dot3(e, e))
    return out


def settle_times(err: F64, t: F64, tol: float) -> F64:
    """(..., K, N) errors sampled at times ``t`` (K,) -> (..., N) the time from which every later sample is < tol.

    The time of the first sample of the final run of samples below ``tol``; NaN if the last sample is not below it
    (or there are no samples). A NaN error counts as not below ``tol``.
    """
    k = err.shape[-2]
    if k == 0:
        return np.full(err.shape[:-2] + err.shape[-1:], np.nan)
    bad = ~(err < tol)
    # index of the last bad sample + 1 (0 if never bad)
    last_bad = np.where(bad.any(axis=-2), k - np.argmax(np.flip(bad, axis=-2), axis=-2), 0)
    out: F64 = np.where(bad[..., -1, :], np.nan, t[np.minimum(last_bad, k - 1)])
    return out


def pair_distances(x: F64) -> F64:
    """(..., N, 3) positions -> (..., N, N) centre-to-centre distances, +inf on the diagonal (no self-pairs)."""
    rel = x[..., :, None, :] - x[..., None, :, :]
    d = np.sqrt(dot3(rel, rel))
    out: F64 = np.where(np.eye(x.shape[-2], dtype=bool), np.inf, d)
    return out


def min_separation(d: F64) -> F64:
    """(..., N, N) pair distances (:func:`pair_distances`) -> (...) the smallest (+inf with fewer than two cameras)."""
    if d.shape[-1] < 2:
        return np.full(d.shape[:-2], np.inf)
    out: F64 = d.min(axis=(-2, -1))
    return out
