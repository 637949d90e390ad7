"""Wind, batched: a mean vector per vehicle plus gusts from a first-order Gauss-Markov process (Dryden-like).

Each axis of each vehicle's gust follows the exact discretisation of ``dg/dt = -g / tau + sigma sqrt(2 / tau) xi``:

    g[k+1] = a g[k] + sigma sqrt(1 - a^2) n[k],   a = exp(-dt / tau),   n[k] ~ N(0, 1)

so its stationary standard deviation is ``sigma`` and its correlation time ``tau`` whatever the step. The vertical
axis uses ``sigma * vertical_ratio`` (near the ground vertical turbulence is weaker than horizontal, as in the
Dryden low-altitude model). Pure: the caller passes the white noise ``n`` (from a seeded generator), so the same
seed gives the same wind. The wind acts through the drag term of core/dynamics.py (air-relative velocity).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


def gauss_markov_step(g: F64, sigma: F64, tau: F64, dt: float, white: F64) -> F64:
    """One exact first-order Gauss-Markov step, element-wise: ``a g + sigma sqrt(1 - a^2) white``, a = exp(-dt/tau).

    ``g`` and ``white`` (standard normal) of one shape, ``sigma`` and ``tau`` broadcastable to it."""
    a = np.exp(-dt / np.maximum(tau, 1e-6))
    out: F64 = a * g + sigma * np.sqrt(1.0 - a * a) * white
    return out


def gust_step(gust: F64, sigma: F64, tau: F64, vertical_ratio: float, dt: float, white: F64) -> F64:
    """One step of the gusts: (B, 3) gusts, (B,) sigma and tau, (B, 3) standard normal draws."""
    s3 = sigma[:, None] * np.array([1.0, 1.0, vertical_ratio])
    return gauss_markov_step(gust, s3, tau[:, None], dt, white)


class WindField:
    """Mean wind + seeded gusts for B vehicles (NED, m/s). ``step(dt)`` advances the gusts and returns the wind."""

    def __init__(self, mean: F64, sigma: F64, tau: F64, rng: np.random.Generator, vertical_ratio: float = 0.5) -> None:
        b = mean.shape[0]
        self.mean = np.array(mean, dtype=np.float64).reshape(b, 3)
        self.sigma = np.broadcast_to(np.asarray(sigma, dtype=np.float64), (b,)).copy()
        self.tau = np.broadcast_to(np.asarray(tau, dtype=np.float64), (b,)).copy()
        self.vertical_ratio = float(vertical_ratio)
        self.rng = rng
        self.gust = np.zeros((b, 3))
        self.wind = self.mean.copy()

    @property
    def active(self) -> bool:
        """Any vehicle has wind (mean or gusts)."""
        return bool(np.any(self.mean != 0.0) or np.any(self.sigma > 0.0))

    def step(self, dt: float) -> F64:
        """Advance the gusts by ``dt`` and return the (B, 3) wind (same array, updated in place)."""
        if np.any(self.sigma > 0.0):
            white = self.rng.standard_normal(self.gust.shape)
            self.gust = gust_step(self.gust, self.sigma, self.tau, self.vertical_ratio, dt, white)
        np.add(self.mean, self.gust, out=self.wind)
        return self.wind
