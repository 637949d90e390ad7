"""What an agent senses: neighbours' relative vectors L_ij (from their Zenoh states, as a stand-in for the paper's
proximity sensor) and the target state extrapolated to the agent's own time."""

from __future__ import annotations

import math

import numpy as np

from flycam_sitl.adapters.zenoh_bus import codec
from flycam_sitl.core.formation import Neighbours
from flycam_sitl.core.target import TargetState

MAX_EXTRAPOLATION_S = 0.5  # never extrapolate a sample further than this (s of vehicle time)


def relative_neighbours(
    t: float,
    x: np.ndarray,
    v: np.ndarray,
    others: list[codec.AgentState],
    rho: float,
    noise_std: float,
    rng: np.random.Generator,
) -> Neighbours:
    """L_ij = x_j - x_i for each neighbour, each sample moved to time ``t`` with its velocity, plus Gaussian noise
    (``noise_std`` per component), sensed only within ``rho`` of the measured distance. Shapes (1, 1, M, ...)."""
    m = len(others)
    rel = np.zeros((1, 1, m, 3))
    rel_v = np.zeros((1, 1, m, 3))
    if m:  # one array operation over the neighbours (element for element what a loop over them computes)
        xs = np.array([s.x for s in others], dtype=np.float64)
        vs = np.array([s.v for s in others], dtype=np.float64)
        dt = np.clip(t - np.array([s.t for s in others], dtype=np.float64), -MAX_EXTRAPOLATION_S, MAX_EXTRAPOLATION_S)
        rel[0, 0] = xs + vs * dt[:, None] - x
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
    dt = min(max(t - s.t, -MAX_EXTRAPOLATION_S), MAX_EXTRAPOLATION_S)
    x = s.x + s.v * dt + 0.5 * s.a * dt * dt
    v = s.v + s.a * dt
    r, ra = float(s.omega[2]), float(s.alpha[2])
    yaw = yaw_of(s.q) + r * dt + 0.5 * ra * dt * dt
    return TargetState.from_arrays(x, v, s.a, yaw, r + ra * dt, ra)
