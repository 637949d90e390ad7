"""Figures 3-6 for several campaigns side by side (one per autopilot), each with its 95 % error bands."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from flycam_sitl.apps.campaign.inference import t_band  # noqa: E402
from flycam_sitl.apps.campaign.stats import MissionStats  # noqa: E402

FIG3 = "compare_fig3_distance_to_goal.png"
FIG4 = "compare_fig4_stabilization.png"
FIG5 = "compare_fig5_views_straight.png"
FIG6 = "compare_fig6_views_sinusoid.png"

Entries = list[tuple[dict[str, Any], MissionStats]]
#: (label, entries) per campaign
Sides = list[tuple[str, Entries]]


def _kind(entries: Entries, kind: str) -> Entries:
    return sorted((e for e in entries if e[0].get("trajectory") == kind), key=lambda e: int(e[0]["cameras"]))


def fig3(sides: Sides, path: Path) -> bool:
    """Fig. 3 per campaign (rows) and team size (columns): each camera's mean distance to goal, 95 % t band."""
    rows = [(label, sel) for label, e in sides if (sel := _kind(e, "straight"))]  # campaigns with straight runs
    cols = max((len(r) for _, r in rows), default=0)
    if cols == 0:
        return False
    fig, axes = plt.subplots(len(rows), cols, figsize=(3.6 * cols, 2.9 * len(rows)), squeeze=False, sharey=True)
    for r, (label, sel) in enumerate(rows):
        for c, (info, st) in enumerate(sel):
            ax = axes[r][c]
            mean, std = st.dist_mean_std()
            lo, hi = t_band(mean, std, st.runs)
            t = np.arange(mean.shape[0]) * float(info["dk_s"])
            for i in range(mean.shape[1]):
                (line,) = ax.semilogy(t, np.maximum(mean[:, i], 1e-12), lw=0.8)
                ax.fill_between(t, lo[:, i], hi[:, i], where=lo[:, i] > 1e-12, color=line.get_color(), alpha=0.2, lw=0)
            ax.axhline(float(info["epsilon_m"]), color="k", ls="--", lw=0.8)
            ax.set_title(f"{label}: N = {info['cameras']} ({st.runs} runs)", fontsize=9)
            ax.set_ylim(1e-7, 30.0)
            ax.grid(True, alpha=0.3)
            if r == len(rows) - 1:
                ax.set_xlabel("time (s)")
        axes[r][0].set_ylabel(r"mean $\|x_i - g_i\|$ (m)")
    fig.suptitle("Fig. 3 - distance to goal, straight line\n(bands: 95 % t interval of the mean; dashed: epsilon)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return True


def fig4(sides: list[tuple[str, list[dict[str, Any]]]], path: Path) -> bool:
    """Fig. 4: time to stay within tolerance per N, one marker colour per campaign (thin: std, thick: 95 % CI)."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), squeeze=False)
    any_point = False
    width = 0.5 / max(len(sides), 1)
    for j, kind in enumerate(("straight", "sinusoid")):
        ax = axes[0][j]
        for k, (label, configs) in enumerate(sides):
            pts = []
            for s in sorted((s for s in configs if s.get("trajectory") == kind), key=lambda s: s["cameras"]):
                ms = s["stabilization_time_s"] if kind == "straight" else s["convergence"]["camera_time_s"]
                if ms["mean"] is not None:
                    ci = ms.get("ci95") or [ms["mean"], ms["mean"]]
                    pts.append((s["cameras"], ms["mean"], ms["std"], ms["mean"] - ci[0], ci[1] - ms["mean"]))
            if not pts:
                continue
            any_point = True
            n, m, sd, lo, hi = (np.array(v, dtype=float) for v in zip(*pts, strict=True))
            x = n + (k - (len(sides) - 1) / 2) * width
            col = f"C{k}"
            ax.errorbar(x, m, yerr=sd, fmt="none", ecolor=col, elinewidth=0.8, capsize=4, alpha=0.6)
            ax.errorbar(x, m, yerr=np.vstack([lo, hi]), fmt="o", color=col, ms=6, elinewidth=3.0, label=label)
        tol = "epsilon (time to eps per camera)" if kind == "straight" else "0.25 m (time to tolerance)"
        ax.set_title(f"{kind}: {tol}", fontsize=9)
        ax.set_xlabel("number of cameras N")
        ax.set_xticks(sorted({int(s["cameras"]) for _, c in sides for s in c}))
        ax.set_ylabel("s")
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    fig.suptitle("Fig. 4 - time to reach stability (thin: std over runs, thick: 95 % interval of the mean)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return any_point


def fig_views(sides: Sides, kind: str, path: Path, title: str) -> bool:
    """Fig. 5 / 6: the team's mean vertices in view over time per N, one line and 95 % t band per campaign."""
    per_n: dict[int, list[tuple[int, str, dict[str, Any], MissionStats]]] = {}
    for k, (label, entries) in enumerate(sides):
        for info, st in _kind(entries, kind):
            per_n.setdefault(int(info["cameras"]), []).append((k, label, info, st))
    if not per_n:
        return False
    ns = sorted(per_n)
    fig, axes = plt.subplots(1, len(ns), figsize=(3.6 * len(ns), 3.2), squeeze=False, sharey=True)
    for ax, n in zip(axes[0], ns, strict=True):
        for k, label, info, st in per_n[n]:
            mean, std = st.team_views_mean_std()
            lo, hi = t_band(mean, std, st.runs)
            t = np.arange(mean.shape[0]) * float(info["dk_s"])
            ax.plot(t, mean, color=f"C{k}", lw=0.9, label=label)
            ax.fill_between(t, lo, hi, color=f"C{k}", alpha=0.25, lw=0)
        ax.set_title(f"N = {n}", fontsize=9)
        ax.set_xlabel("time (s)")
        ax.set_ylim(0.0, 8.2)
        ax.grid(True, alpha=0.3)
    axes[0][0].set_ylabel("team mean vertices in view (of 8)")
    axes[0][0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return True


def draw(sides: list[tuple[str, Entries, list[dict[str, Any]]]], out: Path) -> dict[str, bool]:
    """Every comparison figure into ``out``; which were drawn."""
    ent = [(label, e) for label, e, _ in sides]
    return {
        FIG3: fig3(ent, out / FIG3),
        FIG4: fig4([(label, c) for label, _, c in sides], out / FIG4),
        FIG5: fig_views(ent, "straight", out / FIG5, "Fig. 5 - vertices in view, straight line (95 % t bands)"),
        FIG6: fig_views(ent, "sinusoid", out / FIG6, "Fig. 6 - vertices in view, sinusoid (95 % t bands)"),
    }
