"""Formation slots x_f beyond Table I: rings of any size and lattices (layers of rectangular grids) of N cameras.

The law (core/formation.py) takes any (N, 3) table of slots in the target frame (NED, z = -altitude); these only
build such tables. A ring is Table I's circle (:func:`core.formation.table_one_offsets`) with any N and radius; a
lattice is ``layers`` horizontal grids of ``columns`` x ``rows`` slots ``spacing`` apart, centred over the target,
the lowest at ``altitude`` and each next one ``layer_spacing`` higher. Slots are numbered column-fastest, then row
(front to back along the target's heading), then layer (bottom up).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


def lattice_offsets(cameras: int, columns: int, spacing: float, altitude: float, layers: int = 1,
                    layer_spacing: float = 0.0) -> F64:  # fmt: skip
    """(N, 3) lattice slots; ``cameras`` must be a whole number of rows of ``columns`` in every layer."""
    per_layer, rest = divmod(cameras, layers)
    rows, rest2 = divmod(per_layer, columns)
    if rest or rest2 or rows < 1:
        raise ValueError(f"{cameras} cameras are not whole rows of {columns} columns in {layers} layer(s)")
    col = (np.arange(columns, dtype=np.float64) - 0.5 * (columns - 1)) * spacing
    row = (0.5 * (rows - 1) - np.arange(rows, dtype=np.float64)) * spacing  # front row (north of centre) first
    lay = -(altitude + np.arange(layers, dtype=np.float64) * layer_spacing)
    zz, xx, yy = np.meshgrid(lay, row, col, indexing="ij")
    return np.stack([xx.ravel(), yy.ravel(), zz.ravel()], axis=-1)


def min_slot_distance(offsets: F64) -> float:
    """Smallest distance between two slots (inf for fewer than two)."""
    n = offsets.shape[0]
    if n < 2:
        return math.inf
    d = offsets[:, None, :] - offsets[None, :, :]
    dist = np.sqrt(np.sum(d * d, axis=-1))
    return float(np.min(dist[np.triu_indices(n, 1)]))
