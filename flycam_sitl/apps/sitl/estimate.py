"""Noise and bias on the REPORTED estimate (telemetry) of each vehicle; the truth (physics, ground truth) is untouched.

Each error is a first-order Gauss-Markov process per vehicle and axis (core/wind.py's ``gauss_markov_step``): a
slowly wandering position error (an EKF following GPS and baro drift), a faster velocity error, a small attitude
error, all seeded and advanced once per fleet frame whatever telemetry is sent, so the same seed gives the same
reported flight. The presets (:data:`PRESETS`) are numbers chosen to match what real firmware shows; ``sih``
reproduces what a real PX4 SIH + EKF2 reports (recorded flights, tests/data/reference/px4: estimate against truth
RMS 0.12-0.19 m horizontally, 0.34-0.50 m vertically; relative altitude wandering about +-1 m, vertical speed noise
of a few dm/s). The position sigmas are per axis: a horizontal RMS h needs h / sqrt(2) on north and on east.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flycam_sitl.adapters.config.world import NoisePreset
from flycam_sitl.core.so3 import euler_to_R
from flycam_sitl.core.wind import gauss_markov_step

F64 = NDArray[np.float64]
GPS_FIX_2D = 2
GPS_FIX_3D = 3


@dataclass(frozen=True)
class NoiseSpec:
    """Standard deviations (stationary) and correlation times of the estimate errors, and the GPS fix reported."""

    pos_sigma: tuple[float, float, float]  # m (north, east, down)
    pos_tau: float  # s
    vel_sigma: tuple[float, float, float]  # m/s
    vel_tau: float
    att_sigma: tuple[float, float, float]  # rad (roll, pitch, yaw)
    att_tau: float
    satellites: int  # mean satellites used (a slow random walk +-2 around it)
    eph_cm: int  # GPS_RAW_INT eph / epv (HDOP, VDOP x 100)
    epv_cm: int
    fix_2d_below: float = np.inf  # fix drops to 2D while the satellite process is below -this (inf: never)


#: the presets of SIM_NOISE / --noise
PRESETS: dict[NoisePreset, NoiseSpec | None] = {
    NoisePreset.NONE: None,
    NoisePreset.SIH: NoiseSpec(
        pos_sigma=(0.11, 0.11, 0.42),
        pos_tau=8.0,
        vel_sigma=(0.06, 0.06, 0.2),
        vel_tau=0.6,
        att_sigma=(0.005, 0.005, 0.01),
        att_tau=1.0,
        satellites=12,
        eph_cm=80,
        epv_cm=120,
    ),
    NoisePreset.POOR: NoiseSpec(
        pos_sigma=(0.6, 0.6, 1.0),
        pos_tau=10.0,
        vel_sigma=(0.15, 0.15, 0.35),
        vel_tau=0.8,
        att_sigma=(0.01, 0.01, 0.03),
        att_tau=1.0,
        satellites=7,
        eph_cm=250,
        epv_cm=400,
        fix_2d_below=1.5,
    ),
}
SAT_TAU = 20.0  # s, correlation time of the satellite count


class EstimateNoise:
    """Errors of B vehicles' reported estimates, each vehicle with its own preset (SIM_NOISE)."""

    def __init__(self, presets: list[NoisePreset], rng: np.random.Generator) -> None:
        b = len(presets)
        self.rng = rng
        self.pos = np.zeros((b, 3))
        self.vel = np.zeros((b, 3))
        self.att = np.zeros((b, 3))
        self.sat = np.zeros(b)
        self._sig = np.zeros((4, b, 3))  # pos, vel, att sigmas; [3, :, 0] satellites sigma
        self._tau = np.ones((4, b, 1))
        self.presets = list(presets)
        self._noisy = 0  # vehicles whose preset is not NONE (``active`` without a scan of the fleet)
        for i, p in enumerate(presets):
            self._noisy += p is not NoisePreset.NONE
            self.set_preset(i, p)

    def set_preset(self, b: int, preset: NoisePreset) -> None:
        """Vehicle b's preset from now on (its errors decay or grow towards the new level)."""
        self._noisy += (preset is not NoisePreset.NONE) - (self.presets[b] is not NoisePreset.NONE)
        self.presets[b] = preset
        spec = PRESETS[preset]
        if spec is None:
            self._sig[:, b] = 0.0
            self.pos[b] = self.vel[b] = self.att[b] = 0.0
            self.sat[b] = 0.0
            return
        self._sig[0, b], self._sig[1, b], self._sig[2, b] = spec.pos_sigma, spec.vel_sigma, spec.att_sigma
        self._sig[3, b] = (1.0, 0.0, 0.0)
        self._tau[:, b, 0] = (spec.pos_tau, spec.vel_tau, spec.att_tau, SAT_TAU)

    @property
    def active(self) -> bool:
        return self._noisy > 0

    def step(self, dt: float) -> None:
        """Advance every error process by dt (one fleet frame)."""
        if not self.active:
            return
        white = self.rng.standard_normal((4, self.pos.shape[0], 3))
        self.pos = gauss_markov_step(self.pos, self._sig[0], self._tau[0], dt, white[0])
        self.vel = gauss_markov_step(self.vel, self._sig[1], self._tau[1], dt, white[1])
        self.att = gauss_markov_step(self.att, self._sig[2], self._tau[2], dt, white[2])
        self.sat = gauss_markov_step(self.sat, self._sig[3, :, 0], self._tau[3, :, 0], dt, white[3, :, 0])

    def apply(self, x: F64, v: F64, R: F64) -> tuple[F64, F64, F64]:  # noqa: N803
        """The reported (x, v, R) from the true ones (new arrays; the inputs are not modified)."""
        if not self.active:
            return x, v, R
        err = euler_to_R(self.att[:, 0], self.att[:, 1], self.att[:, 2])
        return x + self.pos, v + self.vel, np.einsum("bij,bjk->bik", R, err)

    def gps(self) -> list[tuple[int, int, int, int]] | None:
        """Per vehicle (fix type, eph, epv, satellites) for GPS_RAW_INT, or None when no vehicle has noise."""
        if not self.active:
            return None
        out = []
        for b, p in enumerate(self.presets):
            spec = PRESETS[p]
            if spec is None:
                out.append((GPS_FIX_3D, 80, 120, 12))
                continue
            s = self.sat[b]
            fix = GPS_FIX_2D if s < -spec.fix_2d_below else GPS_FIX_3D
            sats = max(4, int(round(spec.satellites + 2.0 * s)))
            out.append((fix, spec.eph_cm, spec.epv_cm, sats))
        return out
