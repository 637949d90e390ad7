"""The ArduCopter reference flight as data, and its figures.

A :class:`Trace` is what the scripted flight records (tests/data/reference/ardupilot/README.md): one row per
LOCAL_POSITION_NED (client time ``t``, vehicle time ``t_boot``, phase, local NED position and velocity, mode, armed)
and the client's event log (ACKs, HEARTBEAT changes, STATUSTEXTs). :func:`load_trace` reads the recorded files of the
real ArduCopter; flycam_sitl/testing/fidelity/ardupilot.py records the same trace from our SITL; :func:`figures`
measures both with the same code (vehicle time from the phase's command, positions relative to the phase start).
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]

REFERENCE_DIR = Path(__file__).resolve().parents[3] / "tests" / "data" / "reference" / "ardupilot"
RUNS = ("arducopter_run1",)  # the recorded runs (CSV + _events.txt)
COLUMNS = ("t", "t_boot", "phase", "x", "y", "z", "vx", "vy", "vz", "mode", "armed")
STEP_NORTH = 40.0  # m: the step phase's target, north of the phase-start position
LIFT_M = 0.05  # m above the phase-start altitude: the vehicle has left the ground
SETTLE_M = 1.0  # m: "within 1 m for good"
_EVENT = re.compile(r"^\s*(?P<t>-?\d+(?:\.\d+)?)\s+\[(?P<phase>[^\]]*)\]\s+(?P<text>.*)$")
_HEARTBEAT = re.compile(r"HEARTBEAT mode=(?P<mode>\S+) armed=(?P<armed>True|False) base_mode=(?P<base>\d+)")


@dataclass(frozen=True)
class Event:
    t: float  # client s (the same clock as the rows' ``t``)
    phase: str
    text: str


@dataclass(frozen=True)
class Trace:
    """One scripted flight: rows as columns (numpy arrays of equal length) and the event log."""

    t: F64
    t_boot: F64
    phase: tuple[str, ...]
    pos: F64  # (n, 3) local NED m
    vel: F64  # (n, 3) m/s
    mode: tuple[str, ...]
    armed: NDArray[np.bool_]
    events: tuple[Event, ...]

    def rows(self, phase: str) -> NDArray[np.bool_]:
        return np.array([p == phase for p in self.phase], dtype=bool)

    def phase_start(self, phase: str) -> int:
        """Index of the phase's first row (the row after its command)."""
        idx = np.flatnonzero(self.rows(phase))
        if idx.size == 0:
            raise ValueError(f"trace has no {phase!r} rows")
        return int(idx[0])


def trace_from_rows(rows: list[dict[str, str]], events: list[Event]) -> Trace:
    def col(name: str) -> F64:
        return np.array([float(r[name]) for r in rows], dtype=np.float64)

    return Trace(t=col("t"), t_boot=col("t_boot"), phase=tuple(r["phase"] for r in rows),
                 pos=np.stack([col("x"), col("y"), col("z")], axis=1).reshape(-1, 3),
                 vel=np.stack([col("vx"), col("vy"), col("vz")], axis=1).reshape(-1, 3),
                 mode=tuple(r["mode"] for r in rows), armed=col("armed") != 0.0, events=tuple(events))  # fmt: skip


def parse_events(lines: list[str]) -> list[Event]:
    out = []
    for line in lines:
        m = _EVENT.match(line)
        if m:
            out.append(Event(float(m["t"]), m["phase"], m["text"].strip()))
    return out


def load_trace(run: str = RUNS[0], directory: Path = REFERENCE_DIR) -> Trace:
    """A recorded run: ``<run>.csv`` and ``<run>_events.txt``."""
    with open(directory / f"{run}.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    missing = [c for c in COLUMNS if rows and c not in rows[0]]
    if not rows or missing:
        raise ValueError(f"{directory / run}.csv: no rows or missing columns {missing}")
    events = parse_events((directory / f"{run}_events.txt").read_text().splitlines())
    return trace_from_rows(rows, events)


def write_trace(trace: Trace, directory: Path, run: str) -> None:
    """The trace in the reference's formats (for a look at our flight beside the real one)."""
    directory.mkdir(parents=True, exist_ok=True)
    with open(directory / f"{run}.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for i in range(trace.t.size):
            p, v = trace.pos[i], trace.vel[i]
            w.writerow([f"{trace.t[i]:.3f}", f"{trace.t_boot[i]:.3f}", trace.phase[i], *(f"{c:.3f}" for c in p),
                        *(f"{c:.3f}" for c in v), trace.mode[i], int(trace.armed[i])])  # fmt: skip
    text = "".join(f"{e.t:8.2f} [{e.phase}] {e.text}\n" for e in trace.events)
    (directory / f"{run}_events.txt").write_text(text)


# ------------------------------------------------------------------ figures
@dataclass(frozen=True)
class FigureValue:
    phase: str
    name: str
    unit: str
    value: float
    tolerance: str  # figure.Tolerance


def _first_cross(t: F64, y: F64, level: float) -> float:
    """Time at which y first reaches level (linear between rows); NaN if never."""
    idx = np.flatnonzero(y >= level)
    if idx.size == 0:
        return math.nan
    i = int(idx[0])
    if i == 0:
        return float(t[0])
    return float(t[i - 1] + (level - y[i - 1]) * (t[i] - t[i - 1]) / (y[i] - y[i - 1]))


def _at(t: F64, y: F64, when: float) -> float:
    return float(np.interp(when, t, y)) if t.size and t[0] <= when <= t[-1] else math.nan


def takeoff_figures(tr: Trace) -> list[FigureValue]:
    m = tr.rows("takeoff")
    i0 = tr.phase_start("takeoff")
    t = tr.t_boot[m] - tr.t_boot[i0]
    alt = -tr.pos[m, 2]
    alt0 = -float(tr.pos[i0, 2])
    rise = alt - alt0
    f = "takeoff"
    return [
        FigureValue(f, "on the ground after NAV_TAKEOFF", "s", _first_cross(t, rise, LIFT_M), "timing"),
        FigureValue(f, "time to 9 m", "s", _first_cross(t, rise, 9.0), "timing"),
        FigureValue(f, "time to 9.5 m", "s", _first_cross(t, rise, 9.5), "timing"),
        FigureValue(f, "max climb rate", "m/s", float(np.max(-tr.vel[m, 2])), "speed"),
        FigureValue(f, "altitude at 15 s", "m", _at(t, rise, min(15.0, float(t[-1]))), "altitude"),
        FigureValue(f, "max altitude", "m", float(np.max(rise)), "altitude"),
    ]


def step_figures(tr: Trace) -> list[FigureValue]:
    m = tr.rows("step")
    i0 = tr.phase_start("step")
    t = tr.t_boot[m] - tr.t_boot[i0]
    goal = tr.pos[i0, :2] + np.array([STEP_NORTH, 0.0])
    d = tr.pos[m, :2] - goal
    dist = np.hypot(d[:, 0], d[:, 1])
    out_idx = np.flatnonzero(dist > SETTLE_M)
    if out_idx.size == 0:
        settled = 0.0
    elif int(out_idx[-1]) == dist.size - 1:
        settled = math.nan  # still outside at the end
    else:
        settled = float(t[int(out_idx[-1]) + 1])
    f = "step"
    return [
        FigureValue(f, "max speed", "m/s", float(np.max(np.hypot(tr.vel[m, 0], tr.vel[m, 1]))), "speed"),
        FigureValue(f, "within 1 m for good", "s", settled, "timing"),
        FigureValue(f, "overshoot", "m", max(0.0, float(np.max(d[:, 0]))), "altitude"),
    ]


def rtl_figures(tr: Trace) -> list[FigureValue]:
    m = tr.rows("rtl") | tr.rows("end")
    i0 = tr.phase_start("rtl")
    t = tr.t_boot[m] - tr.t_boot[i0]
    disarmed = np.flatnonzero(~tr.armed[m])
    f = "rtl"
    return [
        FigureValue(f, "climb altitude", "m", float(np.max(-tr.pos[m, 2])), "altitude"),
        FigureValue(f, "max speed", "m/s", float(np.max(np.hypot(tr.vel[m, 0], tr.vel[m, 1]))), "speed"),
        FigureValue(f, "max descent rate", "m/s", float(np.max(tr.vel[m, 2])), "speed"),
        FigureValue(f, "command to disarm", "s", float(t[int(disarmed[0])]) if disarmed.size else math.nan, "timing"),
    ]


def _heartbeats(tr: Trace) -> list[tuple[Event, bool, int]]:
    out = []
    for e in tr.events:
        m = _HEARTBEAT.search(e.text)
        if m:
            out.append((e, m["armed"] == "True", int(m["base"])))
    return out


def arm_figures(tr: Trace) -> list[FigureValue]:
    """ARM: from the accepted COMMAND_ACK to the first HEARTBEAT saying armed (client time)."""
    ack = next((e.t for e in tr.events if e.text.startswith("COMMAND_ACK command=400 result=0")), math.nan)
    hb = next((e.t for e, armed, _ in _heartbeats(tr) if armed and e.t >= ack), math.nan)
    return [FigureValue("arm", "ACK to HEARTBEAT armed", "s", hb - ack, "timing")]


def landed_base_mode(tr: Trace) -> int:
    """base_mode of the last disarmed HEARTBEAT after the RTL command (-1: none)."""
    t_rtl = next((e.t for e in tr.events if e.phase == "rtl"), math.inf)
    modes = [base for e, armed, base in _heartbeats(tr) if not armed and e.t >= t_rtl]
    return modes[-1] if modes else -1


def statustexts(tr: Trace) -> list[str]:
    """The STATUSTEXT texts of the flight, in order."""
    out = []
    for e in tr.events:
        if e.text.startswith("STATUSTEXT"):
            q = e.text.find("'")
            out.append(e.text[q + 1 : -1] if q >= 0 else e.text)
    return out


def figures(tr: Trace) -> list[FigureValue]:
    """Every figure of the reference README's table, measured on one trace."""
    base = landed_base_mode(tr)
    return [*takeoff_figures(tr), *step_figures(tr), *rtl_figures(tr), *arm_figures(tr),
            FigureValue("rtl", "base_mode after landing", "", float(base), "info")]  # fmt: skip


def phase_rms(ours: Trace, real: Trace, phase: str) -> float:
    """RMS distance (m) of our positions from the real ones over a phase, both relative to the phase-start position
    and aligned at the phase start (our vehicle time mapped onto theirs)."""
    out = []
    for tr in (ours, real):
        m = tr.rows(phase)
        i0 = tr.phase_start(phase)
        out.append((tr.t_boot[m] - tr.t_boot[i0], tr.pos[m] - tr.pos[i0]))
    (to, po), (tr_, pr) = out
    end = min(float(to[-1]), float(tr_[-1]))
    keep = to <= end
    pr_at = np.stack([np.interp(to[keep], tr_, pr[:, k]) for k in range(3)], axis=1)
    return float(np.sqrt(np.mean(np.sum((po[keep] - pr_at) ** 2, axis=1)))) if keep.any() else math.nan
