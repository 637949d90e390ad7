"""Figures like the paper's Fig. 3 (distance to goal over time) and Fig. 5 (vertices in view per camera)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from flycam_sitl.apps.mission_run.metrics import Series

LEGEND_CAMERAS = 12  # up to this many cameras the distance plot names each one


def distance_axes(ax: Any, s: Series, title: str, epsilon: float) -> None:
    """Fig. 3 on ``ax``: every camera's distance to its goal (log scale) and epsilon."""
    cams = s.goal_error.shape[1]
    legend_each = cams <= LEGEND_CAMERAS  # Table I's teams: one legend entry per camera; bigger teams: the largest
    for i in range(cams):
        ax.semilogy(s.t, np.maximum(s.goal_error[:, i], 1e-8), lw=1 if legend_each else 0.6,
                    label=f"camera {i + 1}" if legend_each else None)  # fmt: skip
    if not legend_each and len(s.t):
        ax.semilogy(s.t, np.maximum(s.goal_error.max(axis=1), 1e-8), color="k", lw=1.8,
                    label=f"largest of the {cams} cameras")  # fmt: skip
    ax.axhline(epsilon, color="k", ls="--", lw=0.8, label=f"epsilon = {epsilon:g} m")
    ax.set_xlabel("time since the target started (s)")
    ax.set_ylabel("distance to goal |x_i - g_i| (m)")
    ax.set_title(f"{title}: distance to goal (cf. Fig. 3)")
    ax.legend(fontsize=7, ncol=2)


def plot_all(s: Series, out: Path, title: str, epsilon: float) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    fig, ax = plt.subplots(figsize=(7, 4))
    distance_axes(ax, s, title, epsilon)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    p = out / "distance_to_goal.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)

    fig, ax = plt.subplots(figsize=(7, 3))
    n = s.views.shape[1]
    extent = (float(s.t[0]), float(s.t[-1]), n + 0.5, 0.5) if len(s.t) else None
    im = ax.imshow(s.views.T, aspect="auto", cmap="gray", vmin=0, vmax=8, interpolation="nearest", extent=extent)
    ax.set_xlabel("time since the target started (s)")
    ax.set_ylabel("camera")
    ax.set_title(f"{title}: target vertices in view (cf. Fig. 5)")
    fig.colorbar(im, ax=ax, label="vertices in view")
    fig.tight_layout()
    p = out / "views.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    return paths
