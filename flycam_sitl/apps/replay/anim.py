"""The animated top view of a flight: flight.gif (matplotlib + Pillow) and flight.mp4 when imageio-ffmpeg is present.

Each frame: every camera (marker, heading tick, view cone on the ground coloured by the number of target vertices
in view, 0 red .. 8 green), the target's box and path so far, the formation slots, and the mission clock. The window
follows the target in jumps (it re-centres when the target is RECENTRE of its half-width off centre), so the static
parts are drawn a few times per flight and every frame only blits the moving artists; frames are decimated to
GIF_FPS per second of mission time (at most MAX_FRAMES). Cones are drawn on the ground up to where the camera axis
meets it, at most radius + target length long (a tilted camera's cone would otherwise cover the picture).
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path
from typing import Any

import numpy as np

from flycam_sitl.apps.replay.draw import GIF_FPS, MAX_FRAMES, VIEW_CMAP, Flight, camera_colours, pyplot, target_outline
from flycam_sitl.core.camera import camera_axes_body

HEADING_M = 1.5  # length of the heading tick (m)
RECENTRE = 0.35  # the window jumps to the target when the target is this fraction of the half-width off centre


def _window(f: Flight, tgt_x: np.ndarray) -> float:
    """Half-width (m) of a window that holds every camera while its centre is within RECENTRE of the target."""
    rel = np.abs(f.x[..., :2] - tgt_x[:, None, :2])
    return float(max(10.0, rel.max() + 2.5) / (1.0 - RECENTRE))


def frame_indices(t: np.ndarray, fps: float = GIF_FPS, max_frames: int = MAX_FRAMES) -> np.ndarray:
    """Sample indices of the animation frames: one per 1/fps s of mission time, at most ``max_frames``."""
    if len(t) < 2:
        return np.zeros(len(t), dtype=np.int64)
    span = float(t[-1] - t[0])
    count = int(min(max_frames, max(2, math.floor(span * fps) + 1)))
    wanted = np.linspace(float(t[0]), float(t[-1]), count)
    idx = np.unique(np.clip(np.searchsorted(t, wanted), 0, len(t) - 1))
    return idx.astype(np.int64)


def _cones(f: Flight, k: int, axes_body: np.ndarray, arc: np.ndarray) -> np.ndarray:
    """(N, 2 + len(arc), 2) polygons (east, north) of the cameras' view cones projected on the ground."""
    m = f.mission
    pos = f.x[k]
    ax_w = np.einsum("nij,nj->ni", f.R[k], axes_body)
    horiz = np.hypot(ax_w[:, 0], ax_w[:, 1])
    # how far the cone reaches on the ground: where the axis meets z = 0, capped by the capture range
    down = np.maximum(ax_w[:, 2], 1e-3)
    reach = np.minimum(np.where(ax_w[:, 2] > 1e-3, -pos[:, 2] / down, m.camera.range), m.camera.range) * horiz
    # drawn at most radius + target length long: a tilted camera's cone would otherwise cover the picture
    reach = np.clip(reach, 1.0, m.formation.radius_m + m.target.size[0])
    az = np.arctan2(ax_w[:, 1], ax_w[:, 0])
    ang = az[:, None] + arc[None, :]
    north = pos[:, 0:1] + reach[:, None] * np.cos(ang)
    east = pos[:, 1:2] + reach[:, None] * np.sin(ang)
    apex = np.stack([pos[:, 1], pos[:, 0]], axis=1)[:, None, :]
    ring = np.stack([east, north], axis=2)
    return np.concatenate([apex, ring, apex], axis=1)


class _Scene:
    """The artists of one animation, updated in place frame after frame."""

    def __init__(self, f: Flight) -> None:
        from matplotlib.collections import LineCollection, PolyCollection

        plt = pyplot()
        m = f.mission
        self.f = f
        self.n = m.formation.cameras
        self.tgt = f.target
        self.slots = f.slots
        self.axes_body = camera_axes_body(m.formation.offsets(), m.target.size)
        self.arc = np.linspace(-m.camera.half_angle, m.camera.half_angle, 7)
        self.half = _window(f, self.tgt.x)
        self.cmap = plt.get_cmap(VIEW_CMAP)
        self.fig, ax = plt.subplots(figsize=(5.6, 5.6))
        self.ax = ax
        ax.set_aspect("equal")
        ax.set_xlabel("east (m)")
        ax.set_ylabel("north (m)")
        ax.grid(True, alpha=0.3)
        ax.set_title(f"{f.label or m.name}: top view", fontsize=10)
        self.cones = PolyCollection([], alpha=0.3, edgecolors="none")
        ax.add_collection(self.cones)
        (self.path,) = ax.plot([], [], "k--", lw=0.8)
        (self.box,) = ax.plot([], [], "k-", lw=1.6)
        self.slot_pts = ax.scatter(self.slots[0][:, 1], self.slots[0][:, 0], marker="x", c="k", s=30, zorder=4)
        self.cams = ax.scatter(f.x[0][:, 1], f.x[0][:, 0], c=camera_colours(self.n), s=36, edgecolors="k",
                               linewidths=0.5, zorder=5)  # fmt: skip
        self.heads = LineCollection([], colors="k", linewidths=1.2, zorder=6)
        ax.add_collection(self.heads)
        self.clock = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", fontsize=10, family="monospace",
                             bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "none"})  # fmt: skip
        sm = plt.cm.ScalarMappable(cmap=self.cmap, norm=plt.Normalize(0, 8))
        self.fig.colorbar(sm, ax=ax, fraction=0.046, pad=0.03, label="target vertices in view")
        # the static parts (axes, ticks, colour bar, the whole target path) are drawn only when the window jumps;
        # every frame redraws the moving artists only (blitting)
        self.dynamic = [self.cones, self.path, self.box, self.slot_pts, self.cams, self.heads, self.clock]
        ax.plot(self.tgt.x[:, 1], self.tgt.x[:, 0], ":", color="0.6", lw=0.8)
        for art in self.dynamic:
            art.set_animated(True)
        self.centre: tuple[float, float] | None = None
        self.background: Any = None
        self.redraws = 0
        # lay the figure out with the widest tick labels it will show (tight_layout would not rerun on a jump)
        lo, hi = self.tgt.x[:, :2].min(axis=0) - self.half, self.tgt.x[:, :2].max(axis=0) + self.half
        widest = max([lo[0], hi[0]], key=lambda v: len(f"{v:.0f}"))
        ax.set_ylim(widest - 1.0, widest + 1.0)
        self.fig.tight_layout()

    def update(self, k: int) -> None:
        f, tgt = self.f, self.tgt
        e0, n0 = float(tgt.x[k, 1]), float(tgt.x[k, 0])
        c = self.centre
        if c is None or max(abs(e0 - c[0]), abs(n0 - c[1])) > RECENTRE * self.half:  # follow the target
            self.centre = (e0, n0)
            self.ax.set_xlim(e0 - self.half, e0 + self.half)
            self.ax.set_ylim(n0 - self.half, n0 + self.half)
            self.fig.canvas.draw()
            self.background = self.fig.canvas.copy_from_bbox(self.fig.bbox)
            self.redraws += 1
        self.cones.set_verts(list(_cones(f, k, self.axes_body, self.arc)))
        self.cones.set_facecolor(self.cmap(f.views[k] / 8.0))
        self.path.set_data(tgt.x[: k + 1, 1], tgt.x[: k + 1, 0])
        b = target_outline(tgt, k, f.mission.target.size)
        self.box.set_data(b[:, 0], b[:, 1])
        self.slot_pts.set_offsets(self.slots[k][:, [1, 0]])
        pos = f.x[k][:, [1, 0]]
        self.cams.set_offsets(pos)
        head = f.R[k][:, :2, 0]  # body x axis (north, east)
        norm = np.maximum(np.hypot(head[:, 0], head[:, 1]), 1e-9)[:, None]
        tip = pos + HEADING_M * (head[:, [1, 0]] / norm)
        self.heads.set_segments(list(np.stack([pos, tip], axis=1)))
        self.clock.set_text(f"t = {f.t[k]:5.1f} s   views {f.views[k].mean():.1f}/8")

    def rgb(self) -> np.ndarray:
        canvas = self.fig.canvas
        canvas.restore_region(self.background)
        for art in self.dynamic:
            self.ax.draw_artist(art)
        buf = np.asarray(self.fig.canvas.buffer_rgba())
        return np.ascontiguousarray(buf[..., :3])

    def close(self) -> None:
        pyplot().close(self.fig)


def mp4_available() -> bool:
    return importlib.util.find_spec("imageio_ffmpeg") is not None


def draw_animation(f: Flight, out: Path, fps: float = GIF_FPS, max_frames: int = MAX_FRAMES,
                   mp4: bool | None = None) -> list[Path]:  # fmt: skip
    """Write out/flight.gif (and out/flight.mp4 if imageio-ffmpeg is importable); returns the paths written."""
    from PIL import Image

    idx = frame_indices(f.t, fps, max_frames)
    step_s = float(f.t[idx[-1]] - f.t[idx[0]]) / (len(idx) - 1) if len(idx) > 1 else 1.0 / fps  # mean frame step
    scene = _Scene(f)
    frames: list[np.ndarray] = []
    try:
        for k in idx:
            scene.update(int(k))
            frames.append(scene.rgb())
    finally:
        scene.close()
    gif = out / "flight.gif"
    images = [Image.fromarray(a).quantize(colors=128, method=Image.Quantize.FASTOCTREE) for a in frames]
    images[0].save(gif, save_all=True, append_images=images[1:], duration=max(20, round(step_s * 1000)), loop=0,
                   optimize=False)  # fmt: skip
    paths = [gif]
    if mp4 if mp4 is not None else mp4_available():
        paths.append(_write_mp4(frames, out / "flight.mp4", 1.0 / step_s))
    return paths


def _write_mp4(frames: list[np.ndarray], path: Path, fps: float) -> Path:
    import imageio_ffmpeg  # type: ignore[import-not-found]

    h, w = frames[0].shape[:2]
    writer: Any = imageio_ffmpeg.write_frames(str(path), (w, h), fps=fps, quality=7, macro_block_size=1)
    writer.send(None)
    for a in frames:
        writer.send(a.tobytes())
    writer.close()
    return path
