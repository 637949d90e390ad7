"""The figures of the ArduCopter script (tests/data/reference/ardupilot/README.md), measured on a trace.

The trace is :class:`~.reference.Trace`, read from the recorded files by :func:`~.reference.ardupilot_runs` and
recorded from our SITL by flycam_sitl/testing/fidelity/ardupilot.py; :func:`figures` measures both with the same code
(vehicle time from the phase's first row, positions relative to the phase start; the events on the client clock).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from flycam_sitl.testing.fidelity.reference import F64, Event, Trace

STEP_NORTH = 40.0  # m: the step phase's target, north of the phase-start position
LIFT_M = 0.05  # m above the phase-start altitude: the vehicle has left the ground
SETTLE_M = 1.0  # m: "within 1 m for good"
_HEARTBEAT = re.compile(r"HEARTBEAT mode=(?P<mode>\S+) armed=(?P<armed>True|False) base_mode=(?P<base>\d+)")


def _first_row(tr: Trace, phase: str) -> int:
    """Index of the phase's first row (the row after its command)."""
    idx = np.flatnonzero(tr.rows(phase))
    if idx.size == 0:
        raise ValueError(f"trace {tr.name} has no {phase!r} rows")
    return int(idx[0])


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
    i0 = _first_row(tr, "takeoff")
    t = tr.t[m] - tr.t[i0]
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
    i0 = _first_row(tr, "step")
    t = tr.t[m] - tr.t[i0]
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
    i0 = _first_row(tr, "rtl")
    t = tr.t[m] - tr.t[i0]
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
    ack = next((e.wall for e in tr.events if e.text.startswith("COMMAND_ACK command=400 result=0")), math.nan)
    hb = next((e.wall for e, armed, _ in _heartbeats(tr) if armed and e.wall >= ack), math.nan)
    return [FigureValue("arm", "ACK to HEARTBEAT armed", "s", hb - ack, "timing")]


def landed_base_mode(tr: Trace) -> int:
    """base_mode of the last disarmed HEARTBEAT after the RTL command (-1: none)."""
    t_rtl = next((e.wall for e in tr.events if e.phase == "rtl"), math.inf)
    modes = [base for e, armed, base in _heartbeats(tr) if not armed and e.wall >= t_rtl]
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
        i0 = _first_row(tr, phase)
        out.append((tr.t[m] - tr.t[i0], tr.pos[m] - tr.pos[i0]))
    (to, po), (tr_, pr) = out
    end = min(float(to[-1]), float(tr_[-1]))
    keep = to <= end
    pr_at = np.stack([np.interp(to[keep], tr_, pr[:, k]) for k in range(3)], axis=1)
    return float(np.sqrt(np.mean(np.sum((po[keep] - pr_at) ** 2, axis=1)))) if keep.any() else math.nan
