"""The paper's figures from campaign statistics (matplotlib, Agg backend, no display needed)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from flycam_sitl.apps.campaign.inference import t_band  # noqa: E402
from flycam_sitl.apps.campaign.stats import MissionStats  # noqa: E402

FIG3 = "fig3_distance_to_goal.png"
FIG4 = "fig4_stabilization.png"
FIG5 = "fig5_views_straight.png"
FIG6 = "fig6_views_sinusoid.png"


def _by_trajectory(entries: list[tuple[dict[str, Any], MissionStats]], kind: str) -> list[tuple[dict[str, Any],
                                                                                                  MissionStats]]:
    out = [(info, st) for info, st in entries if info.get("trajectory") == kind]
    return sorted(out, key=lambda e: int(e[0]["cameras"]))


def fig3_distance(entries: list[tuple[dict[str, Any], MissionStats]], path: Path) -> bool:
    """Fig. 3: distance of each camera to its goal over time (mean over runs; band: its 95 % t interval, where
    that is positive), one panel per team size."""
    sel = _by_trajectory(entries, "straight") or sorted(entries, key=lambda e: int(e[0]["cameras"]))
    if not sel:
        return False
    fig, axes = plt.subplots(1, len(sel), figsize=(4.2 * len(sel), 3.4), squeeze=False, sharey=True)
    for ax, (info, st) in zip(axes[0], sel, strict=True):
        mean, std = st.dist_mean_std()
        lo, hi = t_band(mean, std, st.runs)
        t = np.arange(mean.shape[0]) * float(info["dk_s"])
        for i in range(mean.shape[1]):
            line, = ax.semilogy(t, np.maximum(mean[:, i], 1e-12), lw=0.9, label=f"camera {i + 1}")
            # on a log axis a t interval reaching below 0 has no lower end: the band is drawn where it has one
            ax.fill_between(t, lo[:, i], hi[:, i], where=lo[:, i] > 1e-12, color=line.get_color(), alpha=0.2, lw=0)
        ax.axhline(float(info["epsilon_m"]), color="k", ls="--", lw=0.8)
        ax.set_title(f"N = {info['cameras']} ({info['trajectory']}, {st.runs} runs)")
        ax.set_xlabel("time (s)")
        ax.grid(True, which="major", alpha=0.3)
    axes[0][0].set_ylabel(r"mean $\|x_i - g_i\|$ (m); dashed: $\epsilon$")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def fig4_stabilization(summaries: list[dict[str, Any]], path: Path) -> bool:
    """Fig. 4: time to reach stability per team size: mean, std over runs (thin bars) and the 95 % interval of
    the mean (thick bars)."""
    if not summaries:
        return False
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    markers = {"straight": ("x", "C0"), "sinusoid": ("+", "C3")}
    for kind, (mk, col) in markers.items():
        rows = sorted((s for s in summaries if s.get("trajectory") == kind), key=lambda s: s["cameras"])
        pts = []
        for s in rows:
            if kind == "straight":
                ms, label = s["stabilization_time_s"], rf"{kind}: $\epsilon$ = {s['epsilon_m']} m"
            else:
                ms, label = s["convergence"]["camera_time_s"], f"{kind}: {s['convergence']['tolerance_m']} m"
            if ms["mean"] is not None:
                ci = ms.get("ci95") or [ms["mean"], ms["mean"]]
                pts.append((s["cameras"], ms["mean"], ms["std"], ms["mean"] - ci[0], ci[1] - ms["mean"]))
        if pts:
            n, m, sd, lo, hi = (np.array(v, dtype=float) for v in zip(*pts, strict=True))
            off = -0.15 if kind == "straight" else 0.15
            ax.errorbar(n + off, m, yerr=sd, fmt="none", ecolor=col, elinewidth=0.8, capsize=4, alpha=0.6)
            ax.errorbar(n + off, m, yerr=np.vstack([lo, hi]), fmt=mk, color=col, ms=9, elinewidth=3.0, capsize=0,
                        label=label + " (thin: std, thick: 95 % CI)")
    ax.set_xlabel("number of cameras N")
    ax.set_ylabel("time to stay within tolerance (s)")
    ax.set_xticks(sorted({int(s["cameras"]) for s in summaries}))
    ax.grid(True, alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def fig_views(entries: list[tuple[dict[str, Any], MissionStats]], kind: str, path: Path) -> bool:
    """Fig. 5 / 6: mean and std over runs of the vertices in view, camera x time, one row per team size."""
    sel = _by_trajectory(entries, kind)
    if not sel:
        return False
    fig, axes = plt.subplots(len(sel), 2, figsize=(11, 2.0 + 1.6 * len(sel)), squeeze=False)
    for row, (info, st) in enumerate(sel):
        mean, std = st.views_mean_std()
        dur = mean.shape[0] * float(info["dk_s"])
        n = mean.shape[1]
        for col, (data, vmax, what) in enumerate(((mean, 8.0, "mean"), (std, 4.0, "std"))):
            ax = axes[row][col]
            im = ax.imshow(data.T, aspect="auto", cmap="gray", vmin=0.0, vmax=vmax, interpolation="nearest",
                           extent=(0.0, dur, n + 0.5, 0.5))
            ax.set_yticks(range(1, n + 1, max(1, n // 6)))
            ax.set_ylabel(f"N={n}\ncamera")
            ax.set_title(f"{what} of vertices in view ({st.runs} runs)", fontsize=9)
            fig.colorbar(im, ax=ax, fraction=0.03)
        axes[row][0].set_xlabel("time (s)") if row == len(sel) - 1 else None
        axes[row][1].set_xlabel("time (s)") if row == len(sel) - 1 else None
    fig.suptitle(f"Vertices of the target in view, {kind} trajectory (camera 1 = front, clockwise from above)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return True
