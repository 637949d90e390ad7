"""The telemetry snapshot's per-vehicle home fields (HOME_POSITION, GPS_GLOBAL_ORIGIN), kept from frame to frame.

Every vehicle's home is its spawn point in the fleet frame whose origin is the fleet's home, at the fleet's altitude
plus the vehicle's origin error; :func:`home_fields` computes its lat/lon (1e7 deg) and altitude (mm) once and gives
the same lists again while the home, the spawn points and the errors are the same (one entry kept; the lists are
shared by the snapshots, read only).
"""

from __future__ import annotations

import numba
import numpy as np

from flycam_sitl.adapters.mavlink.geo import offset_to_latlon

__all__ = ["clip_int", "home_fields"]


def clip_int(a: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """``a`` rounded to integers within [lo, hi] (NaN -> 0, +-inf -> the bounds; int64): what
    ``np.clip(np.rint(np.nan_to_num(a, nan=0.0, posinf=hi, neginf=lo)), lo, hi).astype(np.int64)`` gives, in one
    compiled pass for the 1-D float64 columns of the snapshot (a few us where those numpy calls cost ~15)."""
    if isinstance(a, np.ndarray) and a.ndim == 1 and a.dtype == np.float64:
        return _clip_int(a, float(lo), float(hi))
    a = np.nan_to_num(a, nan=0.0, posinf=hi, neginf=lo)
    out: np.ndarray = np.clip(np.rint(a), lo, hi).astype(np.int64)
    return out


@numba.njit(cache=True, nogil=True)
def _clip_int(a: np.ndarray, lo: float, hi: float) -> np.ndarray:
    out = np.empty(len(a), np.int64)
    for i in range(len(a)):
        x = a[i]
        if x != x:
            x = 0.0
        elif x == np.inf:
            x = hi
        elif x == -np.inf:
            x = lo
        x = np.rint(x)  # round half to even, as numpy's
        out[i] = int(min(max(x, lo), hi))
    return out


_HOME_CACHE: dict[bytes, tuple[list[int], list[int], list[int]]] = {}


def home_fields(home: tuple[float, float, float], spawn: np.ndarray, alt_bias: np.ndarray | float, n: int
                ) -> tuple[list[int], list[int], list[int]]:  # fmt: skip
    """Per vehicle its home's lat, lon (1e7 deg) and altitude (mm) (see the module doc)."""
    bias = np.broadcast_to(np.asarray(alt_bias, np.float64), (n,))
    key = np.asarray(home, np.float64).tobytes() + np.ascontiguousarray(spawn[:, :2], np.float64).tobytes() + \
        np.ascontiguousarray(bias).tobytes()  # fmt: skip
    got = _HOME_CACHE.get(key)
    if got is None:
        lat0, lon0, alt0 = home
        home_lat, home_lon = offset_to_latlon(lat0, lon0, spawn[:, 0], spawn[:, 1])
        got = (clip_int(home_lat * 1e7, -900_000_000, 900_000_000).tolist(),
               clip_int(home_lon * 1e7, -1_800_000_000, 1_800_000_000).tolist(),
               np.rint((alt0 + alt_bias + np.zeros(n)) * 1000.0).astype(np.int64).tolist())  # fmt: skip
        _HOME_CACHE.clear()
        _HOME_CACHE[key] = got
    return got
