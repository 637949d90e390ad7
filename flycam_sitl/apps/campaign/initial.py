"""Random initial positions of the cameras (the paper's "random spatial initialisation"), reproducible per run.

Every run draws from its own generator seeded by ``(seed, crc32(mission name), run index)``, so run r of a mission
is the same whatever the number of runs, the chunking or the number of workers. Distribution (docs/science.md,
"Initial positions"): horizontal positions uniform in the square ``start +- half_width`` around the target's start,
altitude uniform in ``[altitude_min, altitude_max]``, drawn camera after camera and redrawn while closer than
``min_separation`` to an already placed camera (and, when ``ground_separation`` is set, while closer than it
horizontally: `fly` stands each drone on the ground below its point); heading uniform in [-pi, pi). The cameras
start hovering at rest.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from flycam_sitl.adapters.config.mission import Mission

F64 = NDArray[np.float64]

MAX_DRAWS_PER_CAMERA = 10_000
STREAM_INIT = 0
STREAM_NOISE = 1


def run_rng(seed: int, mission: Mission, run: int, stream: int = STREAM_INIT) -> np.random.Generator:
    """The generator of one run (``stream`` separates the initial draw from the sensing noise)."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), mission.key, int(run), int(stream)]))


def _apart(placed: F64, p: F64, min_sep: float, ground_sep: float) -> bool:
    """``p`` is at least ``min_sep`` from every placed point and (ground_sep > 0) ``ground_sep`` horizontally."""
    d = placed - p
    if np.min(np.sqrt(np.sum(d**2, axis=1))) < min_sep:
        return False
    return ground_sep <= 0 or bool(np.min(np.sqrt(np.sum(d[:, :2] ** 2, axis=1))) >= ground_sep)


def initial_poses(mission: Mission, seed: int, run: int) -> tuple[F64, F64]:
    """(N, 3) initial positions (NED) and (N,) headings of one run."""
    n = mission.formation.cameras
    ini = mission.init
    rng = run_rng(seed, mission, run)
    x0, y0 = mission.target.start
    pts = np.zeros((n, 3))
    for i in range(n):
        for _ in range(MAX_DRAWS_PER_CAMERA):
            p = np.array([
                x0 + rng.uniform(-ini.half_width_m, ini.half_width_m),
                y0 + rng.uniform(-ini.half_width_m, ini.half_width_m),
                -rng.uniform(ini.altitude_min_m, ini.altitude_max_m),
            ])
            if i == 0 or _apart(pts[:i], p, ini.min_separation_m, ini.ground_separation_m):
                pts[i] = p
                break
        else:
            raise RuntimeError(f"{mission.name}: could not place camera {i + 1} after {MAX_DRAWS_PER_CAMERA} draws")
    if ini.random_yaw:
        yaw = rng.uniform(-math.pi, math.pi, n)
    else:
        yaw = np.full(n, mission.target.course)
    return pts, yaw
