"""Noise and bias on the REPORTED estimate (telemetry) of each vehicle; the truth (physics, ground truth) is untouched.

Per vehicle and axis, the position error is a first-order Gauss-Markov process (core/wind.py's
``gauss_markov_step``: a slowly wandering error, an EKF following GPS and baro drift) and the velocity error is
derived from it, as a filtered estimate's is: the rate of change of the position error, low-passed over
``vel_tau``, so the reported velocity says how the reported position drifts and is smooth (its sigma follows,
:meth:`NoiseSpec.vel_sigma`). A small attitude error is a Gauss-Markov process of its own. All are seeded and
advanced once per fleet frame whatever telemetry is sent, so the same seed gives the same reported flight. The
presets (:data:`PRESETS`) are numbers chosen to match what real firmware shows; ``sih`` reproduces what a real PX4
SIH + EKF2 reports (recorded flights, tests/data/reference/px4: estimate against truth RMS 0.12-0.19 m horizontally,
0.34-0.50 m vertically; relative altitude wandering about +-1 m; the reported vertical speed smooth, 0.02 m/s from
one 20 Hz sample to the next, spread 0.03-0.055 m/s on a level leg or a steady descent). The position sigmas are per
axis: a horizontal RMS h needs h / sqrt(2) on north and on east.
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

    pos_sigma: tuple[float, float, float]  # m (north, east, down): the position error's stationary sigma
    pos_tau: float  # s: its correlation time
    vel_tau: float  # s: the low-pass of the velocity error (the position error's rate of change)
    att_sigma: tuple[float, float, float]  # rad (roll, pitch, yaw)
    att_tau: float
    satellites: int  # mean satellites used (a slow random walk +-2 around it)
    eph_cm: int  # GPS_RAW_INT eph / epv (HDOP, VDOP x 100)
    epv_cm: int
    fix_2d_below: float = np.inf  # fix drops to 2D while the satellite process is below -this (inf: never)

    def vel_sigma(self) -> tuple[float, float, float]:
        """The velocity error's stationary sigma per axis: the rate of change of a Gauss-Markov position error
        (sigma s, correlation time tp) low-passed with time constant tv has the variance s^2 / (tv (tp + tv))."""
        tv, tp = self.vel_tau, self.pos_tau
        k = float(np.sqrt(1.0 / (tv * (tp + tv))))
        return (self.pos_sigma[0] * k, self.pos_sigma[1] * k, self.pos_sigma[2] * k)


#: the presets of SIM_NOISE / --noise
PRESETS: dict[NoisePreset, NoiseSpec | None] = {
    NoisePreset.NONE: None,
    NoisePreset.SIH: NoiseSpec(
        pos_sigma=(0.11, 0.11, 0.42),
        pos_tau=8.0,
        vel_tau=4.0,  # velocity error sigma 0.016, 0.016, 0.061 m/s (EKF2's vertical speed spread on the recorded
        #              level leg and descent: 0.03-0.055 m/s), 0.01 m/s per 20 Hz sample
        att_sigma=(0.005, 0.005, 0.01),
        att_tau=1.0,
        satellites=12,
        eph_cm=80,
        epv_cm=120,
    ),
    NoisePreset.POOR: NoiseSpec(
        pos_sigma=(0.6, 0.6, 1.0),
        pos_tau=10.0,
        vel_tau=0.8,  # velocity error sigma 0.21, 0.21, 0.35 m/s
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
        self._sig[0, b], self._sig[2, b] = spec.pos_sigma, spec.att_sigma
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
        before = self.pos
        self.pos = gauss_markov_step(self.pos, self._sig[0], self._tau[0], dt, white[0])
        # the velocity error: the position error's rate of change over the frame, low-passed over vel_tau
        k = 1.0 - np.exp(-dt / self._tau[1])
        self.vel = self.vel + k * ((self.pos - before) / dt - self.vel)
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
