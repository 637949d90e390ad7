"""The ``[formation]`` table of a mission: Table I's ring of N cameras or a lattice (docs/mission-format.md).

``shape = "ring"`` (the default, Table I): ``cameras`` on a circle of ``radius_m`` at ``altitude_m``.
``shape = "lattice"``: ``layers`` grids of ``columns`` x rows slots ``spacing_m`` apart, the lowest at ``altitude_m``,
each next one ``layer_spacing_m`` higher. Fields of the other shape are rejected, so a typo cannot go unnoticed.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from flycam_sitl.adapters.config.toml_fields import ConfigError, Table
from flycam_sitl.core.formation import table_one_offsets
from flycam_sitl.core.formation_shapes import lattice_offsets, min_slot_distance

F64 = NDArray[np.float64]

MAX_CAMERAS = 1000
_LATTICE_ONLY = ("spacing_m", "columns", "layers", "layer_spacing_m")


class FormationShape(enum.Enum):
    RING = "ring"
    LATTICE = "lattice"


@dataclass(frozen=True)
class FormationSpec:
    """N cameras: Table I's ring (radius L, altitude H) or a lattice (``spacing_m``, ``columns``, ``layers``)."""

    cameras: int
    radius_m: float
    altitude_m: float
    shape: FormationShape = FormationShape.RING
    spacing_m: float = 0.0
    columns: int = 0
    layers: int = 1
    layer_spacing_m: float = 0.0

    def offsets(self) -> F64:
        """(N, 3) slots x_f in the target frame (NED, z = -H)."""
        if self.shape is FormationShape.LATTICE:
            return lattice_offsets(self.cameras, self.columns, self.spacing_m, self.altitude_m, self.layers,
                                   self.layer_spacing_m)  # fmt: skip
        return table_one_offsets(self.cameras, self.radius_m, self.altitude_m)


def formation_section(root: Table) -> FormationSpec:
    f = root.table("formation")
    shape = FormationShape(f.string("shape", "ring", choices=[s.value for s in FormationShape]))
    cameras = f.integer("cameras", ge=1, le=MAX_CAMERAS)
    altitude = f.number("altitude_m", gt=0.0)
    if shape is FormationShape.RING:
        for key in _LATTICE_ONLY:
            if f.has(key):
                raise f.error(key, 'only for shape = "lattice"')
        spec = FormationSpec(cameras, f.number("radius_m", gt=0.0), altitude)
    else:
        if f.has("radius_m"):
            raise f.error("radius_m", 'only for shape = "ring"')
        spec = FormationSpec(
            cameras, 0.0, altitude, shape, spacing_m=f.number("spacing_m", gt=0.0),
            columns=f.integer("columns", ge=1, le=MAX_CAMERAS), layers=f.integer("layers", 1, ge=1, le=MAX_CAMERAS),
            layer_spacing_m=f.number("layer_spacing_m", 0.0, ge=0.0),
        )
        if spec.layers > 1 and spec.layer_spacing_m <= 0.0:
            raise f.error("layer_spacing_m", f"must be > 0 with {spec.layers} layers")
        if cameras % (spec.columns * spec.layers):
            raise f.error("columns", f"{cameras} cameras are not whole rows of {spec.columns} columns in "
                                     f"{spec.layers} layer(s)")  # fmt: skip
    f.finish()
    return spec


def check_slots(path: Path, formation: FormationSpec, l_r: float) -> None:
    """Slots closer than eq. 5's inter-distance L_r would repel each other at their goals: the formation could not
    be reached (Table I's closest, FC-12, is 3.1 m apart against L_r = 2.8 m)."""
    d = min_slot_distance(formation.offsets())
    if d <= l_r:
        field = "formation.radius_m" if formation.shape is FormationShape.RING else "formation.spacing_m"
        what = "" if math.isinf(d) else f"slots {d:.2f} m apart are"
        raise ConfigError(path, field, f"{what} not farther apart than law.l_r_m ({l_r:g} m): the cameras would "
                                       "repel each other at their goals")  # fmt: skip
