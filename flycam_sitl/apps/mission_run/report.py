"""What ``fly`` tells a person on its console: the status lines of the start-up and the mission (rounded), the
cameras that hold up the start (one line each) and the final summary table (apps/console.py draws them)."""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from flycam_sitl.adapters.config.mission import Mission
from flycam_sitl.adapters.zenoh_bus import codec
from flycam_sitl.adapters.zenoh_bus.codec import AgentState
from flycam_sitl.apps.console import Reporter, short, spread
from flycam_sitl.apps.mission_run import metrics as mx
from flycam_sitl.apps.mission_run.startup import Holdup

HOLDUP_LINES = 8  # cameras named one per line; the rest counted


def startup_text(t: float, ready: int, cameras: int, waiting: Sequence[int], altitudes: np.ndarray) -> str:
    """``t=  3.2 s  start-up: 4/6 agents ready (waiting for [1, 5]), altitudes 0.0-6.9 m``."""
    ids = list(waiting)
    named = f"{ids[:10]}" if len(ids) <= 10 else f"{ids[:10]} and {len(ids) - 10} more"
    alt = f", altitudes {spread(list(altitudes), 'm')}" if len(altitudes) else ""
    return f"  t={t:6.1f} s  start-up: {ready}/{cameras} agents ready (waiting for {named}){alt}"


def mission_text(tm: float, duration: float, err: np.ndarray, separation: float, agents: int | None,
                 rtf: float) -> str:  # fmt: skip
    """``mission t= 12.3/20 s  goal error max 0.012 m, mean 0.004 m  min sep 2.10 m  speed x1.00``."""
    heard = f"  agents {agents}" if agents is not None else ""
    return (
        f"  mission t={tm:5.1f}/{duration:g} s  goal error max {err.max():.3f} m, mean {err.mean():.3f} m"
        f"  min sep {separation:.2f} m{heard}  speed x{rtf:.2f}"
    )


def holdup_lines(waited: float, waiting: Sequence[Holdup]) -> list[str]:
    """One line saying how long the start waits and for how many cameras, then one line per camera."""
    if not waiting:
        return [f"  after {waited:.0f} s every camera is READY (the target has not started yet)"]
    lines = [f"  after {waited:.0f} s the start is held up by {len(waiting)} camera(s):"]
    for h in waiting[:HOLDUP_LINES]:
        lines.append("    " + short(h.describe(), 160))
    if len(waiting) > HOLDUP_LINES:
        rest = [h.agent_id for h in waiting[HOLDUP_LINES:]]
        lines.append(f"    and {len(rest)} more: cameras {rest}")
    return lines


def summary_rows(metrics: dict[str, Any], out: str) -> list[tuple[str, str]]:
    """The final table of a flown mission, figures rounded (metrics.json keeps them whole)."""
    n = int(metrics["cameras"])
    flying = metrics.get("cameras_flying", list(range(n)))
    ttf = metrics.get("time_to_formation_s", [])
    never = [i for i, t in enumerate(ttf) if t is None]
    reached_in = spread(ttf, "s") or "-"
    if never:
        reached_in += f"; never: cameras {never}"
    errors = [1e3 * e for e in metrics.get("final_goal_error_m", [])]
    views = metrics.get("mean_vertices_in_view", [])
    collisions = metrics.get("collisions", [])
    reached = "yes" if metrics["formation_reached"] else "no"
    err = f"max {max(errors):.3g} mm (epsilon {1e3 * metrics['epsilon_m']:.3g} mm)" if errors else "-"
    pairs = ", ".join(f"{c['pair'][0]}-{c['pair'][1]}" for c in collisions[:6])
    lost = f" ({len(metrics['losses'])} process(es) lost)" if metrics.get("losses") else ""
    rows = [
        ("formation reached", f"{reached} ({len(flying)} of {n} cameras flying)"),
        ("time to formation", reached_in),
        ("final goal error", err),
        ("min separation", f"{metrics['min_separation_m']:.2f} m (collision below {metrics['safety_distance_m']:g} m)"),
        ("collisions", f"{len(collisions)}: {pairs}" if collisions else "0"),
        ("views per camera", f"mean {np.mean(views):.2f}, lowest {min(views):.2f}" if views else "-"),
        ("real-time factor", f"{metrics.get('real_time_factor', float('nan')):.2f}"),
        ("exit", f"{metrics['exit']}{lost}"),
        ("outputs", out),
    ]
    return rows


def show_progress(console: Reporter, m: Mission, duration: float, t: float, t0: float | None, xs: list[np.ndarray],
                  present: list[AgentState], hearing: bool, wall0: float,
                  started_wall: float | None) -> None:  # fmt: skip
    """fly's status line: agents READY while the target waits, then mission time, goal errors, separation, speed."""
    ready = {s.agent_id for s in present if s.flags & codec.FLAG_READY}
    n = m.formation.cameras
    if t0 is None:
        alt = -np.array(xs[-1])[:, 2] if xs else np.zeros(0)
        waiting = sorted(set(range(n)) - ready)
        console.status("start-up", len(ready), n, startup_text(t, len(ready), n, waiting, alt))
        return
    tm = t - t0
    s = mx.series(m, np.array([tm]), np.array(xs[-1:]), np.eye(3)[None, None].repeat(len(xs[-1]), 1))
    rtf = tm / max(time.monotonic() - (started_wall or wall0), 1e-6)
    text = mission_text(tm, duration, s.goal_error[0], float(s.separation[0]), len(present) if hearing else None, rtf)
    console.status("mission", min(tm, duration), duration, text)
