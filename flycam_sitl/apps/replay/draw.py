"""Pictures of one flight: ``trajectories.png`` (top view + altitude) and ``flight.gif`` / ``flight.mp4`` (animation).

Input is a :class:`Flight`: mission-time samples of every camera's position and attitude (the ``fly`` ground truth
in truth.npz, or one campaign run re-flown by the engine) and the vertices in view. Top views are drawn as a map:
east to the right, north up (the NED x axis points up the page). The target, its box and the formation slots come
from ``core.target`` and ``core.formation`` at the same times; the cameras' cones from ``core.camera``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flycam_sitl.adapters.config.mission import Mission
from flycam_sitl.core.formation import goal_kinematics
from flycam_sitl.core.target import TargetState, target_state

GIF_FPS = 10.0  # frames per second of mission time (the animation plays in real time)
MAX_FRAMES = 240  # longer flights are decimated further
VIEW_CMAP = "RdYlGn"  # colour of a camera's cone: vertices in view 0 (red) .. 8 (green)


@dataclass(frozen=True)
class Flight:
    mission: Mission
    t: np.ndarray  # (K,) mission time (s since the target started)
    x: np.ndarray  # (K, N, 3) positions, mission frame (NED)
    R: np.ndarray  # (K, N, 3, 3) body-to-world attitudes
    views: np.ndarray  # (K, N) target vertices in view
    label: str = ""

    def __post_init__(self) -> None:
        k = len(self.t)
        if k == 0:
            raise ValueError("the flight has no samples")
        n = self.mission.formation.cameras
        shapes = {"x": (k, n, 3), "R": (k, n, 3, 3), "views": (k, n)}
        for name, shape in shapes.items():
            if getattr(self, name).shape != shape:
                raise ValueError(f"{name}: expected shape {shape}, got {getattr(self, name).shape}")

    @property
    def target(self) -> TargetState:
        return target_state(self.mission.target, self.t)

    @property
    def slots(self) -> np.ndarray:
        """(K, N, 3) the formation goals g_i."""
        return goal_kinematics(self.target, self.mission.formation.offsets()).g


def pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def target_outline(target: TargetState, k: int, size: tuple[float, float, float]) -> np.ndarray:
    """(5, 2) closed outline (east, north) of the target's footprint at sample k."""
    c, s = math.cos(float(target.yaw[k])), math.sin(float(target.yaw[k]))
    half_l, half_w = 0.5 * size[0], 0.5 * size[1]
    local = np.array([[half_l, -half_w], [half_l, half_w], [-half_l, half_w], [-half_l, -half_w], [half_l, -half_w]])
    north = target.x[k, 0] + c * local[:, 0] - s * local[:, 1]
    east = target.x[k, 1] + s * local[:, 0] + c * local[:, 1]
    return np.stack([east, north], axis=1)


def camera_colours(n: int) -> list[Any]:
    import matplotlib

    cmap = matplotlib.colormaps["tab20" if n > 10 else "tab10"]
    return [cmap(i % cmap.N) for i in range(n)]


def draw_trajectories(f: Flight, path: Path) -> Path:
    plt = pyplot()
    m = f.mission
    n = m.formation.cameras
    tgt = f.target
    slots = f.slots
    cols = camera_colours(n)
    fig, (ax, ax_alt) = plt.subplots(2, 1, figsize=(8, 9), gridspec_kw={"height_ratios": [3, 1]})
    ax.plot(tgt.x[:, 1], tgt.x[:, 0], "k--", lw=1.2, label="target path")
    for k, style in ((0, ":"), (-1, "-")):
        b = target_outline(tgt, k, m.target.size)
        ax.plot(b[:, 0], b[:, 1], "k", ls=style, lw=1.5)
    for i in range(n):
        ax.plot(f.x[:, i, 1], f.x[:, i, 0], color=cols[i], lw=1.0)
        ax.plot(f.x[0, i, 1], f.x[0, i, 0], "o", color=cols[i], ms=6, mec="k", mew=0.5)
        ax.annotate(str(i + 1), (f.x[0, i, 1], f.x[0, i, 0]), fontsize=7, xytext=(3, 3), textcoords="offset points")
    ring = np.concatenate([f.x[-1], f.x[-1][:1]])
    ax.plot(ring[:, 1], ring[:, 0], "-", color="0.3", lw=0.8)
    ax.scatter(f.x[-1, :, 1], f.x[-1, :, 0], c=cols, marker="^", s=50, edgecolors="k", zorder=3,
               label="final formation")  # fmt: skip
    ax.scatter(slots[-1, :, 1], slots[-1, :, 0], marker="x", c="k", s=40, zorder=4, label="slots g_i (end)")
    ax.plot([], [], "o", color="0.6", mec="k", label="start points")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(f"{f.label or m.name}: top view ({f.t[-1]:.1f} s)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    for i in range(n):
        ax_alt.plot(f.t, -f.x[:, i, 2], color=cols[i], lw=1.0)
    layers = np.unique(np.round(-slots[-1, :, 2], 2))  # the slots' altitudes (a lattice has several layers)
    for k, h in enumerate(layers):
        label = f"slot altitude{'s' if len(layers) > 1 else ''} {', '.join(f'{v:g}' for v in layers)} m"
        ax_alt.axhline(h, color="k", ls="--", lw=0.8, label=label if k == 0 else None)
    ax_alt.set_xlabel("time since the target started (s)")
    ax_alt.set_ylabel("altitude (m)")
    ax_alt.grid(True, alpha=0.3)
    ax_alt.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
