"""The world of a fleet at run time: wind per vehicle, estimate noise per vehicle, link faults per link; SIM_* params.

Fleet-wide settings come from a :class:`~flycam_sitl.adapters.config.world.WorldSpec` (``sitl`` options or a
mission file's ``[world]``); every vehicle's SIM_* parameters start at those values and a PARAM_SET changes that
vehicle only. ``--seed`` drives everything: each process draws from its own generator seeded by ``(seed, stream,
...)``, advanced by simulated time (once per frame), so the same seed gives the same world (docs/world.md). A fleet
that is vehicles ``first`` .. ``first + n - 1`` of a larger fleet of ``total`` (``sitl --processes``) draws the
whole fleet's numbers and keeps its vehicles' share: each vehicle sees the numbers it sees in one process.
"""

from __future__ import annotations

from typing import cast

import numpy as np

from flycam_sitl.adapters.config.world import NoisePreset, WorldSpec
from flycam_sitl.adapters.mavlink.link import Link
from flycam_sitl.adapters.mavlink.link_faults import LinkFaults, LinkFaultSpec
from flycam_sitl.adapters.mavlink.params import INT32, REAL32, ParamSpec
from flycam_sitl.apps.sitl.estimate import EstimateNoise
from flycam_sitl.core.wind import WindField

F64 = np.ndarray
# RNG stream numbers under the fleet seed (the fleet's own spawn jitter draws from default_rng(seed))
_WIND, _NOISE, _LINK, _CLOCK, _DRIFT, _HOME_ALT = 101, 102, 103, 104, 105, 106
_LINK_FIELDS = {"SIM_LINK_LOSS": "loss_pct", "SIM_LINK_LAT": "latency_ms", "SIM_LINK_JIT": "jitter_ms",
                "SIM_LINK_DUP": "duplicate_pct", "SIM_LINK_REORD": "reorder_pct"}  # fmt: skip


def world_params(spec: WorldSpec) -> list[ParamSpec]:
    """The SIM_* parameters of every vehicle, with the fleet-wide settings as defaults."""
    w, ln = spec.wind, spec.link
    return [
        ParamSpec("SIM_WIND_N", REAL32, w[0], -50.0, 50.0, "mean wind towards north (m/s, NED air velocity)"),
        ParamSpec("SIM_WIND_E", REAL32, w[1], -50.0, 50.0, "mean wind towards east (m/s)"),
        ParamSpec("SIM_WIND_D", REAL32, w[2], -50.0, 50.0, "mean wind downwards (m/s)"),
        ParamSpec("SIM_GUST_SIGMA", REAL32, spec.gust_sigma, 0.0, 20.0, "gust standard deviation (m/s)"),
        ParamSpec("SIM_GUST_TAU", REAL32, spec.gust_tau, 0.01, 600.0, "gust correlation time (s)"),
        ParamSpec("SIM_NOISE", INT32, int(spec.noise), 0, max(NoisePreset), "estimate noise: 0 none, 1 sih, 2 poor"),
        ParamSpec("SIM_LINK_LOSS", REAL32, ln.loss_pct, 0.0, 100.0, "datagram loss (%)"),
        ParamSpec("SIM_LINK_LAT", REAL32, ln.latency_ms, 0.0, 10_000.0, "link latency (ms)"),
        ParamSpec("SIM_LINK_JIT", REAL32, ln.jitter_ms, 0.0, 10_000.0, "extra latency U(0, jitter) (ms)"),
        ParamSpec("SIM_LINK_DUP", REAL32, ln.duplicate_pct, 0.0, 100.0, "duplicated datagrams (%)"),
        ParamSpec("SIM_LINK_REORD", REAL32, ln.reorder_pct, 0.0, 100.0, "datagrams held back 30 ms (%)"),
    ]


class _Share:
    """A generator's standard normal draws for the whole fleet, cut to vehicles first .. first + n - 1 (along
    ``axis``): the numbers those vehicles get when the whole fleet runs in one process."""

    def __init__(self, rng: np.random.Generator, first: int, n: int, total: int, axis: int) -> None:
        self.rng, self.rows, self.total, self.axis = rng, slice(first, first + n), total, axis

    def standard_normal(self, shape: tuple[int, ...]) -> F64:
        full = list(shape)
        full[self.axis] = self.total
        index = [slice(None)] * len(full)
        index[self.axis] = self.rows
        return self.rng.standard_normal(full)[tuple(index)]


def _stream(seed: int, stream: int, first: int, n: int, total: int, axis: int) -> np.random.Generator:
    rng = np.random.default_rng([seed, stream])
    if first == 0 and n == total:
        return rng
    return cast(np.random.Generator, _Share(rng, first, n, total, axis))  # only standard_normal is drawn


def _uniform(seed: int, stream: int, first: int, n: int, total: int, lo: float, hi: float) -> F64:
    """Vehicles first .. first + n - 1's share of one U(lo, hi) draw per vehicle of the whole fleet (zeros when
    lo = hi = 0, without drawing)."""
    if lo == hi == 0.0:
        return np.zeros(n)
    full = np.random.default_rng([seed, stream]).uniform(lo, hi, total)
    out: F64 = full[first : first + n]
    return out


class World:
    """Wind field, estimate noise and link fault settings of n vehicles (vehicles first .. first + n - 1 of a
    fleet of total, default the n alone)."""

    def __init__(self, spec: WorldSpec, n: int, seed: int, first: int = 0, total: int = 0) -> None:
        problems = spec.validate()
        if problems:
            raise ValueError("; ".join(problems))
        self.spec = spec
        self.seed = int(seed)
        self.first = first
        total = total or first + n
        mean = np.tile(np.asarray(spec.wind, dtype=np.float64), (n, 1))
        self.wind = WindField(mean, np.full(n, spec.gust_sigma), np.full(n, spec.gust_tau),
                              _stream(self.seed, _WIND, first, n, total, 0))  # fmt: skip
        self.noise = EstimateNoise([spec.noise] * n, _stream(self.seed, _NOISE, first, n, total, 1))
        self.links = [spec.link] * n
        # the vehicles' own clocks and origins (docs/world.md "Clocks and origins"): seeded, fixed for the run
        off, ppm, bias = spec.clock_offset_s, spec.clock_drift_ppm, spec.home_alt_bias_m
        self.clock_offset = _uniform(self.seed, _CLOCK, first, n, total, 0.0, off)  # s the boot precedes sim t = 0
        self.clock_rate = 1.0 + 1e-6 * _uniform(self.seed, _DRIFT, first, n, total, -ppm, ppm)  # boot s per sim s
        self.home_alt_bias = _uniform(self.seed, _HOME_ALT, first, n, total, -bias, bias)  # m added to home alt

    def link_faults(self, vehicle: int, link_index: int) -> LinkFaults | None:
        """The fault model of one link of one vehicle (None for a perfect link)."""
        spec = self.links[vehicle]
        return LinkFaults(spec, [self.seed, _LINK, self.first + vehicle, link_index]) if spec.active else None

    def step(self, dt: float) -> F64 | None:
        """Advance gusts and estimate errors by one frame; the (B, 3) wind for the physics (None: still air)."""
        self.noise.step(dt)
        return self.wind.step(dt) if self.wind.active else None

    def set_param(self, vehicle: int, name: str, value: float, links: list[Link]) -> None:
        """Apply a SIM_* parameter of one vehicle (other names are ignored); ``links`` are that vehicle's links."""
        b = vehicle
        if name.startswith("SIM_WIND_"):
            self.wind.mean[b, "NED".index(name[-1])] = value
        elif name == "SIM_GUST_SIGMA":
            self.wind.sigma[b] = value
        elif name == "SIM_GUST_TAU":
            self.wind.tau[b] = value
        elif name == "SIM_NOISE":
            self.noise.set_preset(b, NoisePreset(int(value)))
        elif name in _LINK_FIELDS:
            old = self.links[b]
            fields = {f: getattr(old, f) for f in _LINK_FIELDS.values()} | {_LINK_FIELDS[name]: value}
            self.links[b] = LinkFaultSpec(**fields)
            for li, link in enumerate(links):
                if link.faults is None:
                    link.faults = self.link_faults(b, li)
                else:
                    link.faults.set_spec(self.links[b])
