"""Where ``fly`` stands its drones: on the ground below each camera's random initial point (run 0 of the campaign's
draw, apps/campaign/initial.py), from where each climbs straight up to its initial altitude (docs/science.md,
"Initial positions"). A mission whose ground spots are closer than the SITL's minimum spawn separation or than the
mission's collision distance cannot be flown: two drones would touch on the ground or while climbing. fly refuses
it at load, naming the file and the field that fixes it (``[init] ground_separation_m``)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from flycam_sitl.adapters.config.mission import Mission
from flycam_sitl.adapters.config.toml_fields import ConfigError
from flycam_sitl.apps.campaign.initial import initial_poses
from flycam_sitl.apps.sitl.config import MIN_SPAWN_SEPARATION_M


def min_ground_separation(mission: Mission) -> float:
    """The least horizontal distance two drones of ``mission`` may stand apart (m)."""
    return max(MIN_SPAWN_SEPARATION_M, mission.collision_distance_m)


def closest_ground_spots(points: NDArray[np.float64]) -> tuple[int, int, float]:
    """(i, j, distance) of the two points (N >= 2, NED) closest horizontally, i < j."""
    d = np.sqrt(np.sum((points[:, None, :2] - points[None, :, :2]) ** 2, axis=-1))
    d[np.tril_indices(len(points))] = np.inf
    i, j = np.unravel_index(int(np.argmin(d)), d.shape)
    return int(i), int(j), float(d[i, j])


def check_ground_spots(mission: Mission) -> None:
    """Raise :class:`ConfigError` (file, ``init.ground_separation_m``) when two drones of the mission's run 0 would
    stand closer than :func:`min_ground_separation` on the ground."""
    if mission.formation.cameras < 2:
        return
    start, _yaw = initial_poses(mission, mission.seed, 0)
    i, j, d = closest_ground_spots(start)
    need = min_ground_separation(mission)
    if d < need:
        ini = mission.init
        how = (f"raise it above {ini.ground_separation_m:g} m" if ini.ground_separation_m > 0
               else f"set it (e.g. {max(need, ini.min_separation_m):g} m)")  # fmt: skip
        raise ConfigError(mission.path, "init.ground_separation_m",
                          f"cameras {i} and {j} would stand {d:.2f} m apart on the ground (fly stands each drone "
                          f"below its initial point; they need >= {need:g} m: the SITL's {MIN_SPAWN_SEPARATION_M:g} m "
                          f"and the mission's collision_distance_m): {how}")  # fmt: skip
