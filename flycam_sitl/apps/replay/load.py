"""Where a replay's flight comes from: a ``fly`` output directory (truth.npz) or one run of a campaign, re-flown.

A campaign stores per-run metrics, not trajectories; ``flight_from_campaign`` re-flies run K of a mission with the
campaign engine (apps/campaign/engine.py) from the campaign's seed: every run draws its own generator from
(seed, mission, run), so the single run is exactly the run of the campaign (apps/campaign/initial.py).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from flycam_sitl.adapters.config.mission import Mission, load_mission
from flycam_sitl.apps.replay.draw import Flight

TRUTH = "truth.npz"


class ReplayError(ValueError):
    """A replay source that cannot be read (message names the file and what is wrong)."""


def is_campaign(d: Path) -> bool:
    return (d / "campaign.json").is_file()


def flight_from_fly(d: Path, mission_file: str | None = None) -> Flight:
    """The flight recorded by ``fly`` in d/truth.npz (mission from the file's record or ``mission_file``)."""
    path = d / TRUTH
    if not path.is_file():
        raise ReplayError(f"{d}: neither a fly output (no {TRUTH}) nor a campaign (no campaign.json)")
    try:
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise ReplayError(f"{path}: cannot read: {exc}") from None
    for key in ("t", "x", "R", "views"):
        if key not in arrays:
            raise ReplayError(f"{path}: no array {key!r}")
    source = mission_file or (str(arrays["mission"]) if "mission" in arrays else None)
    if source is None:
        raise ReplayError(f"{path}: records no mission file (written before replay existed): pass --mission FILE")
    mission = _mission(source)
    try:
        return Flight(mission, arrays["t"], arrays["x"], arrays["R"], arrays["views"], label=mission.name)
    except ValueError as exc:
        raise ReplayError(f"{path}: {exc} (is {source} the mission that was flown?)") from None


def _mission(source: str) -> Mission:
    from flycam_sitl.adapters.config.toml_fields import ConfigError

    try:
        return load_mission(source)
    except (ConfigError, OSError) as exc:
        raise ReplayError(str(exc)) from None


def _campaign_entry(d: Path, name: str) -> dict[str, Any]:
    from flycam_sitl.apps.campaign.store import read_meta

    try:
        meta = read_meta(d)
    except (OSError, ValueError) as exc:
        raise ReplayError(f"{d}: {exc}") from None
    entries = {str(e.get("mission")): e for e in meta.get("missions", []) if isinstance(e, dict)}
    if name not in entries:
        raise ReplayError(f"{d}: no mission {name!r} in the campaign (missions: {', '.join(sorted(entries))})")
    entry = entries[name]
    runs = int(entry.get("runs", meta.get("runs", 0)))
    entry = dict(entry, runs=runs)
    return entry


def flight_from_campaign(d: Path, name: str, run: int) -> Flight:
    """Run ``run`` of mission ``name`` of the campaign in d, re-flown from its seed by the campaign engine."""
    from flycam_sitl.apps.campaign.engine import simulate

    entry = _campaign_entry(d, name)
    if not 0 <= run < entry["runs"]:
        raise ReplayError(f"{d}: {name} has runs 0 .. {entry['runs'] - 1}, not {run}")
    path = Path(str(entry.get("path", "")))
    if not path.is_absolute() and not path.is_file():
        path = d / path
    mission = _mission(str(path))
    seed = int(entry.get("seed", mission.seed))
    chunk = simulate(mission, seed=seed, run_start=run, count=1, record_positions=True)
    assert chunk.x is not None and chunk.att is not None
    t = np.arange(chunk.x.shape[1], dtype=np.float64) * mission.dk
    return Flight(mission, t, chunk.x[0], chunk.att[0], chunk.views[0].astype(np.int64),
                  label=f"{name} run {run} (seed {seed})")  # fmt: skip
