"""What an agent senses: neighbours' relative vectors L_ij (from their Zenoh states, as a stand-in for the paper's
proximity sensor) and the target state extrapolated to the agent's own time; and the motion estimates with which it
moves every input to the instant its setpoint takes effect (latency compensation, docs/agent.md)."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence

import numpy as np

from flycam_sitl.adapters.zenoh_bus import codec
from flycam_sitl.adapters.zenoh_bus.neighbours import TARGET_MAX_LAG_S
from flycam_sitl.core.formation import Neighbours
from flycam_sitl.core.target import TargetState

MAX_EXTRAPOLATION_S = 0.5  # never extrapolate a sample further than this (s of vehicle time)
TARGET_MAX_EXTRAPOLATION_S = TARGET_MAX_LAG_S  # a target sample is extrapolated as far as it counts (TargetWatch)
MAX_DIFF_S = 0.25  # s: two velocity samples further apart than this give no acceleration estimate
MAX_ACCEL = 20.0  # m/s^2: cap of a finite-difference acceleration (a T/W 2.5 airframe gives ~22 m/s^2)


class MotionEstimate:
    """Acceleration of tracked bodies (keys: small non-negative ints, the agent ids) from the finite difference of
    each one's last two velocity samples (stamped in vehicle time), capped at MAX_ACCEL; zero until two samples
    MAX_DIFF_S apart at most were seen. A sample with the stamp already held changes nothing. Arrays indexed by key,
    so an agent's tens of neighbours per law tick are one array pass."""

    def __init__(self) -> None:
        self._t = np.full(0, -np.inf)  # stamp of each key's last sample (-inf: none)
        self._v = np.zeros((0, 3))
        self._a = np.zeros((0, 3))

    def _grow(self, size: int) -> None:
        k = len(self._t)
        if size > k:
            self._t = np.concatenate([self._t, np.full(size - k, -np.inf)])
            self._v = np.concatenate([self._v, np.zeros((size - k, 3))])
            self._a = np.concatenate([self._a, np.zeros((size - k, 3))])

    def update(self, key: int, t: float, v: np.ndarray) -> np.ndarray:
        """The acceleration estimate of ``key`` after its sample (t, v): :meth:`update_many` of one key, the same
        operations on one row (an agent's own vehicle, every law tick)."""
        if key < 0:
            raise ValueError(f"motion keys must be >= 0, got {[key]}")
        self._grow(key + 1)
        t = float(t)
        v = np.asarray(v, np.float64)
        t_prev = float(self._t[key])
        if not t > t_prev:
            out: np.ndarray = self._a[key].copy()
            return out
        dt = t - t_prev
        a = (v - self._v[key]) / dt if dt <= MAX_DIFF_S else np.zeros(3)
        a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
        n = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
        a = a * min(1.0, MAX_ACCEL / max(n, 1e-300)) if math.isfinite(n) else np.zeros(3)
        self._t[key], self._v[key], self._a[key] = t, v, a
        return a.copy()

    def update_many(self, keys: list[int], t: np.ndarray, v: np.ndarray) -> np.ndarray:
        """:meth:`update` for M distinct bodies at once: ``t`` (M,), ``v`` (M, 3) -> (M, 3)."""
        if not keys:
            return np.zeros((0, 3))
        k = np.asarray(keys, dtype=np.int64)
        if k.min() < 0:
            raise ValueError(f"motion keys must be >= 0, got {keys}")
        self._grow(int(k.max()) + 1)
        t_prev, a_prev = self._t[k], self._a[k]
        new = t > t_prev
        dt = t - t_prev
        ok = new & (dt <= MAX_DIFF_S)
        a = np.where(ok[:, None], (v - self._v[k]) / np.where(ok, dt, 1.0)[:, None], 0.0)
        n = np.sqrt(np.sum(a * a, axis=1))
        a = np.where(np.isfinite(n)[:, None], a * np.minimum(1.0, MAX_ACCEL / np.maximum(n, 1e-300))[:, None], 0.0)
        a = np.where(new[:, None], a, a_prev)
        kn = k[new]
        self._t[kn], self._v[kn], self._a[kn] = t[new], v[new], a[new]
        return a

    def forget(self, keep: set[int]) -> None:
        """Drop the bodies not in ``keep`` (neighbours gone out of range): their next sample starts afresh."""
        gone = np.ones(len(self._t), dtype=bool)
        gone[[k for k in keep if 0 <= k < len(self._t)]] = False
        self._t[gone] = -np.inf
        self._a[gone] = 0.0


class StampAge:
    """How old a telemetry stamp is on the vehicle clock now, counting the time its datagram waited to be read.

    The vehicle clock seen from the agent is ``stamp + rate (wall - arrival)``, but "arrival" is when the agent
    *read* the datagram: a stamp that sat in the socket buffer while the agent's thread was starved looks fresh.
    Every reading lags the true clock, so the tightest of them is the largest: the vehicle time now is taken as the
    maximum of ``stamp_k + rate (wall_now - wall_k)`` over the (stamp, read time) pairs of the last ``window_s``
    (the best-delivered one bounds the others; a rate error adds at most rate error x window)."""

    def __init__(self, window_s: float = 0.5) -> None:
        self.window_s = window_s
        self._pts: deque[tuple[float, float]] = deque()

    def age(self, t: float, stamp: float, read_wall: float, rate: float, wall_now: float) -> float:
        """Vehicle seconds since stamp ``t`` at ``wall_now``, after the reading (``stamp``, ``read_wall``)."""
        pts = self._pts
        if not pts or stamp > pts[-1][0]:
            pts.append((stamp, read_wall))
        while len(pts) > 1 and wall_now - pts[0][1] > self.window_s:
            pts.popleft()
        now = max(s + rate * max(wall_now - w, 0.0) for s, w in pts)
        return max(now - t, 0.0)

    def reset(self) -> None:
        self._pts.clear()


def ahead(x: np.ndarray, v: np.ndarray, a: np.ndarray, h: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position and velocity ``h`` seconds on at constant acceleration ``a`` (arrays of (..., 3); ``h`` a scalar or
    broadcastable, e.g. (M, 1))."""
    return x + v * h + (0.5 * h * h) * a, v + a * h


def state_arrays(others: Sequence[codec.AgentState | codec.TrafficState]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The stamps (M,), positions and velocities (M, 3) of ``others``, float64."""
    m = len(others)
    ts = np.fromiter((s.t for s in others), dtype=np.float64, count=m)
    xs = np.array([s.x for s in others], dtype=np.float64).reshape(m, 3)
    vs = np.array([s.v for s in others], dtype=np.float64).reshape(m, 3)
    return ts, xs, vs


def relative_neighbours(
    t: float,
    x: np.ndarray,
    v: np.ndarray,
    others: Sequence[codec.AgentState | codec.TrafficState],
    rho: float,
    noise_std: float,
    rng: np.random.Generator,
    accel: np.ndarray | None = None,
    arrays: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> Neighbours:
    """L_ij = x_j - x_i for each neighbour (an agent or traffic), each sample moved to time ``t`` with its velocity
    (and, given ``accel`` (M, 3), its acceleration: velocity too), plus Gaussian noise (``noise_std`` per component),
    sensed only within ``rho`` of the measured distance. Shapes (1, 1, M, ...). ``arrays``: the neighbours' stamps
    (M,), positions and velocities (M, 3) when the caller has them already (:func:`state_arrays`)."""
    m = len(others)
    rel = np.zeros((1, 1, m, 3))
    rel_v = np.zeros((1, 1, m, 3))
    if m:  # one array operation over the neighbours (element for element what a loop over them computes)
        ts, xs, vs = state_arrays(others) if arrays is None else arrays
        dt = np.clip(t - ts, -MAX_EXTRAPOLATION_S, MAX_EXTRAPOLATION_S)
        if accel is None:
            rel[0, 0] = xs + vs * dt[:, None] - x
            rel_v[0, 0] = vs - v
        else:
            xs, vs = ahead(xs, vs, accel, dt[:, None])
            rel[0, 0] = xs - x
            rel_v[0, 0] = vs - v
    if noise_std > 0.0 and m:
        rel = rel + rng.normal(0.0, noise_std, rel.shape)
    valid = np.sum(rel * rel, axis=-1) <= rho * rho
    return Neighbours(rel, rel_v, valid)


def yaw_of(q: np.ndarray) -> float:
    w, x, y, z = (float(c) for c in q)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def target_at(s: codec.TargetState, t: float) -> TargetState:
    """The received target state moved to time ``t`` (constant acceleration, constant yaw acceleration)."""
    dt = min(max(t - s.t, -TARGET_MAX_EXTRAPOLATION_S), TARGET_MAX_EXTRAPOLATION_S)
    x = s.x + s.v * dt + 0.5 * s.a * dt * dt
    v = s.v + s.a * dt
    r, ra = float(s.omega[2]), float(s.alpha[2])
    yaw = yaw_of(s.q) + r * dt + 0.5 * ra * dt * dt
    f64 = np.float64  # what TargetState.from_arrays(x, v, s.a, yaw, r + ra * dt, ra) builds, without its broadcasts
    return TargetState(np.array(x, f64).reshape(1, 3), np.array(v, f64).reshape(1, 3), np.array(s.a, f64).reshape(1, 3),
                       np.array([yaw], f64), np.array([r + ra * dt], f64), np.array([ra], f64))  # fmt: skip
