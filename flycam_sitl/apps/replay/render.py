"""Draw every replay file of a flight into a directory."""

from __future__ import annotations

from pathlib import Path

from flycam_sitl.apps.replay.anim import draw_animation
from flycam_sitl.apps.replay.draw import GIF_FPS, MAX_FRAMES, Flight, draw_trajectories


def draw_flight(f: Flight, out: Path, fps: float = GIF_FPS, max_frames: int = MAX_FRAMES) -> list[Path]:
    """trajectories.png, flight.gif (and flight.mp4 with imageio-ffmpeg) in ``out``; returns the paths."""
    out.mkdir(parents=True, exist_ok=True)
    paths = [draw_trajectories(f, out / "trajectories.png")]
    paths += draw_animation(f, out, fps=fps, max_frames=max_frames)
    return paths
