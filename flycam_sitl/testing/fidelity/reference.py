"""A recorded flight as a typed trace: the CSV rows and the events log of tests/data/reference/ (README there).

One format and one loader for both autopilots' flights, real and ours (:mod:`.px4` and :mod:`.ardupilot` record it),
so one figure function reads both. CSV columns, in any order: ``t`` (client s), ``t_boot`` (vehicle s), ``phase``,
``mode``, ``armed``, ``x y z vx vy vz`` (local NED). Events lines: ``<client s> [<phase>] <text>``; ``PHASE <name>``
marks a phase start. The client clock is the recording script's: wall time in the PX4 script, vehicle time
estimated from the last position's stamp in the ArduCopter one (ardupilot.py).
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]

#: the repository's recorded flights
REFERENCE_DIR = Path(__file__).resolve().parents[3] / "tests" / "data" / "reference"
COLUMNS = ("t", "t_boot", "phase", "mode", "armed", "x", "y", "z", "vx", "vy", "vz")
_EVENT = re.compile(r"^\s*([0-9.]+)\s+\[([^\]]*)\]\s+(.*)$")


@dataclass(frozen=True)
class Event:
    wall: float  # client s since start (the rows' ``t``)
    phase: str
    text: str


@dataclass
class Trace:
    """One flight: per LOCAL_POSITION_NED row (arrays of equal length) and the client's events."""

    wall: F64  # client s (the CSV's ``t``)
    t: F64  # vehicle s (time_boot_ms / 1000)
    phase: NDArray[np.str_]
    mode: NDArray[np.str_]
    armed: NDArray[np.bool_]
    pos: F64  # (n, 3) local NED, m
    vel: F64  # (n, 3) m/s
    events: list[Event] = field(default_factory=list)
    name: str = ""

    def __post_init__(self) -> None:
        n = len(self.t)
        for key in ("wall", "phase", "mode", "armed"):
            if len(getattr(self, key)) != n:
                raise ValueError(f"trace {self.name}: column {key} has {len(getattr(self, key))} rows, t has {n}")
        if self.pos.shape != (n, 3) or self.vel.shape != (n, 3):
            raise ValueError(f"trace {self.name}: pos/vel must be ({n}, 3)")

    def vehicle_time(self, wall: float) -> float:
        """The vehicle time at a client wall time (interpolated between rows)."""
        return float(np.interp(wall, self.wall, self.t))

    def phase_start(self, name: str) -> float:
        """Vehicle time at which phase ``name`` started (its ``PHASE`` event; else its first row); NaN if absent."""
        for e in self.events:
            if e.text.strip() == f"PHASE {name}":
                return self.vehicle_time(e.wall)
        rows = np.flatnonzero(self.phase == name)
        return float(self.t[rows[0]]) if rows.size else float("nan")

    def rows(self, name: str) -> NDArray[np.bool_]:
        """Mask of the rows of phase ``name``."""
        return np.asarray(self.phase == name)

    def to_csv(self, path: Path) -> None:
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(COLUMNS)
            for i in range(len(self.t)):
                w.writerow([f"{self.wall[i]:.4f}", f"{self.t[i]:.3f}", self.phase[i], self.mode[i],
                            int(self.armed[i]), *(repr(float(v)) for v in self.pos[i]),
                            *(repr(float(v)) for v in self.vel[i])])  # fmt: skip

    def events_text(self) -> str:
        return "".join(f"{e.wall:8.3f} [{e.phase}] {e.text}\n" for e in self.events)

    def save(self, directory: Path, stem: str) -> None:
        """``<stem>.csv`` and ``<stem>_events.txt`` under ``directory`` (the reference's files; :func:`load`)."""
        directory.mkdir(parents=True, exist_ok=True)
        self.to_csv(directory / f"{stem}.csv")
        (directory / f"{stem}_events.txt").write_text(self.events_text())


def parse_events(text: str) -> list[Event]:
    out = []
    for line in text.splitlines():
        m = _EVENT.match(line)
        if m:
            out.append(Event(float(m.group(1)), m.group(2), m.group(3).strip()))
    return out


def from_rows(rows: list[dict[str, str]], events: list[Event], name: str = "") -> Trace:
    """A trace from CSV rows as strings by column name (the reader's dicts, or a script's own rows)."""

    def col(key: str) -> F64:
        try:
            return np.array([float(r[key]) for r in rows], dtype=np.float64)
        except ValueError as exc:
            raise ValueError(f"column {key}: {exc}") from None

    return Trace(wall=col("t"), t=col("t_boot"), phase=np.array([r["phase"] for r in rows], dtype=np.str_),
                 mode=np.array([r["mode"] for r in rows], dtype=np.str_), armed=col("armed") > 0.5,
                 pos=np.stack([col("x"), col("y"), col("z")], axis=1).reshape(-1, 3),
                 vel=np.stack([col("vx"), col("vy"), col("vz")], axis=1).reshape(-1, 3), events=list(events),
                 name=name)  # fmt: skip


def load(csv_path: Path, events_path: Path | None = None) -> Trace:
    """A trace from a CSV of the reference format and its events file (default: ``<stem>_events.txt`` beside it)."""
    csv_path = Path(csv_path)
    with open(csv_path, newline="") as f:
        reader = csv.DictReader(f)
        missing = [c for c in COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            raise ValueError(f"{csv_path}: missing column(s) {', '.join(missing)}")
        rows = list(reader)
    if not rows:
        raise ValueError(f"{csv_path}: no rows")
    ev = Path(events_path) if events_path is not None else csv_path.with_name(csv_path.stem + "_events.txt")
    events = parse_events(ev.read_text()) if ev.exists() else []
    try:
        return from_rows(rows, events, name=csv_path.stem)
    except ValueError as exc:
        raise ValueError(f"{csv_path}: {exc}") from None


def px4_runs(directory: Path = REFERENCE_DIR) -> list[Trace]:
    """The real PX4 SIH runs (px4/px4_sih_runN.csv), in run order."""
    paths = sorted((directory / "px4").glob("px4_sih_run[0-9]*.csv"))
    if not paths:
        raise FileNotFoundError(f"no px4_sih_runN.csv under {directory / 'px4'}")
    return [load(p) for p in paths]


def ardupilot_runs(directory: Path = REFERENCE_DIR) -> list[Trace]:
    """The real ArduCopter SITL runs (ardupilot/arducopter_runN.csv), in run order."""
    paths = sorted((directory / "ardupilot").glob("arducopter_run[0-9]*.csv"))
    if not paths:
        raise FileNotFoundError(f"no arducopter_runN.csv under {directory / 'ardupilot'}")
    return [load(p) for p in paths]
