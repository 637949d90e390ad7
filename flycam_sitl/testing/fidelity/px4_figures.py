"""The figures of the PX4 script (tests/data/reference/README.md, "Figures"), measured on a trace.

:func:`measure` is the one function applied to the real runs and to ours; :func:`compare` turns the real runs and
one of ours into :class:`~.figure.Figure` rows, plus the RMS position difference per phase (aligned at the phase
start, over the duration both flights have; the orbit is compared by radius and speed, its entry point being
arbitrary). Phase starts are the vehicle time of a phase's first row; altitudes are above the take-off point (the
first row of phase ``takeoff``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flycam_sitl.testing.fidelity.figure import Figure, Tolerance
from flycam_sitl.testing.fidelity.reference import F64, Trace

STEP_NORTH = 40.0  # m, the step's setpoint north of the point where the stream starts
TAKEOFF_ALT = 10.0  # m above the take-off point
WITHIN = 1.0  # m: the step is reached within this 3D distance of its setpoint
ORBIT_FIT_S = 15.0  # s: the orbit's radius and speed over its last 15 s
CLIMB_MARK = 9.0  # m: "time to 9 m"
RMS_PHASES = ("takeoff", "step", "rtl")


@dataclass(frozen=True)
class Spec:
    phase: str
    name: str
    unit: str
    tolerance: Tolerance


#: every figure, in table order (the keys of :func:`measure`)
SPECS: tuple[Spec, ...] = (
    Spec("takeoff", "NAV_TAKEOFF to 9 m", "s", "timing"),
    Spec("takeoff", "max climb rate", "m/s", "speed"),
    Spec("takeoff", "on the ground after NAV_TAKEOFF", "s", "timing"),
    Spec("takeoff", "TAKEOFF mode ends after", "s", "timing"),
    Spec("takeoff", "altitude when TAKEOFF ends", "m", "altitude"),
    Spec("step", "stream start -> OFFBOARD in HEARTBEAT", "s", "timing"),
    Spec("step", "max horizontal speed", "m/s", "speed"),
    Spec("step", "max vertical speed", "m/s", "speed"),
    Spec("step", "time to within 1 m", "s", "timing"),
    Spec("step", "overshoot beyond 40 m", "m", "altitude"),
    Spec("orbit", "radius about the fitted centre", "m", "radius"),
    Spec("orbit", "radius std", "m", "info"),
    Spec("orbit", "horizontal speed mean", "m/s", "speed"),
    Spec("orbit", "horizontal speed std", "m/s", "info"),
    Spec("rtl", "climb altitude above take-off", "m", "altitude"),
    Spec("rtl", "climb altitude reached after", "s", "info"),  # the plateau's maximum: set by estimate creep
    Spec("rtl", "climb to within 0.5 m of it after", "s", "timing"),
    Spec("rtl", "return leg starts after", "s", "info"),  # first 1 m/s home-bound, 2 m below the top or higher
    Spec("rtl", "max horizontal speed", "m/s", "speed"),
    Spec("rtl", "max descent rate", "m/s", "speed"),
    Spec("rtl", "command to disarm", "s", "timing"),
    Spec("rtl", "touchdown to disarm", "s", "timing"),  # PX4's land detector stages, then COM_DISARM_LAND
)


CLIMB_WITHIN_M = 0.5  # the RTL climb is over once within this of its top (the top itself wanders with the estimate)

TOUCHDOWN_ALT = 1.0  # m above the take-off point: the RTL's touchdown is the first row below it ...
TOUCHDOWN_VZ = 0.1  # m/s: ... that no longer descends faster than this (after the climb's top)

RETURN_SPEED = 1.0  # m/s: the return leg has started (horizontal speed, within RETURN_BELOW_M of the top)
RETURN_BELOW_M = 2.0

#: Figures PX4 flies differently here, each bounded instead of boxed, with the reason (docs/fidelity.md "Remaining
#: differences"); (phase, name) -> (low, high)
KNOWN_OUT: dict[tuple[str, str], tuple[float, float]] = {
    # real PX4's estimate had a vertical velocity offset of 0.2-0.3 m/s in the hover after the take-off (the position
    # estimate standing at 9.6-9.75 m), which shows in the step; here the estimate has none and the step is level
    ("step", "max vertical speed"): (0.0, 0.76),
}
#: with ``--noise sih`` too: figures that are one threshold crossing or one sample of the noisy estimate, which the
#: preset's vertical position error (0.42 m RMS, wandering over ~8 s) moves by more than their box: the lift-off
#: (0.1 m above the ground), the altitude when TAKEOFF ends (one sample at the next HEARTBEAT), and the RTL's climb
#: top, the estimate's maximum over the return, whose 0.5 m threshold then falls after the plateau of the climb
KNOWN_OUT_SIH: dict[tuple[str, str], tuple[float, float]] = {
    **KNOWN_OUT,
    ("rtl", "climb to within 0.5 m of it after"): (9.0, 22.0),
    ("takeoff", "on the ground after NAV_TAKEOFF"): (0.0, 5.6),
    ("takeoff", "altitude when TAKEOFF ends"): (8.4, 10.4),
}


def _first(trace: Trace, phase: str) -> int:
    rows = np.flatnonzero(trace.rows(phase))
    if rows.size == 0:
        raise ValueError(f"trace {trace.name}: no rows of phase {phase!r}")
    return int(rows[0])


def _first_where(mask: F64) -> int | None:
    idx = np.flatnonzero(mask)
    return int(idx[0]) if idx.size else None


def _fit_circle(p: F64) -> tuple[float, float, float, float]:
    """Least-squares circle through horizontal points (n, 2): centre x, y, mean radius, radius std."""
    a = np.c_[2.0 * p, np.ones(len(p))]
    c = np.linalg.lstsq(a, (p**2).sum(axis=1), rcond=None)[0]
    r = np.hypot(p[:, 0] - c[0], p[:, 1] - c[1])
    return float(c[0]), float(c[1]), float(r.mean()), float(r.std())


def measure(trace: Trace) -> dict[str, float]:
    """Every figure of :data:`SPECS` (key ``"<phase>: <name>"``) on one flight; NaN where the flight lacks it."""
    t, pos, vel = trace.t, trace.pos, trace.vel
    out = {f"{s.phase}: {s.name}": math.nan for s in SPECS}

    def put(phase: str, name: str, value: float) -> None:
        out[f"{phase}: {name}"] = float(value)

    it = _first(trace, "takeoff")
    t0, z0 = t[it], pos[it, 2]
    alt = -(pos[:, 2] - z0)  # above the take-off point
    after = t >= t0
    i9 = _first_where(after & (alt >= CLIMB_MARK))
    if i9 is not None:
        put("takeoff", "NAV_TAKEOFF to 9 m", t[i9] - t0)
    tk = trace.rows("takeoff")
    put("takeoff", "max climb rate", float(np.max(-vel[tk, 2])))
    lift = _first_where(after & (alt >= 0.1))
    if lift is not None:
        put("takeoff", "on the ground after NAV_TAKEOFF", t[lift] - t0)
    in_tko = np.flatnonzero(after & (trace.mode == "TAKEOFF"))
    if in_tko.size and in_tko[-1] + 1 < len(t):
        end = int(in_tko[-1]) + 1
        put("takeoff", "TAKEOFF mode ends after", t[end] - t0)
        put("takeoff", "altitude when TAKEOFF ends", alt[end])

    io, istep = _first(trace, "offboard_request"), _first(trace, "step")
    put("step", "stream start -> OFFBOARD in HEARTBEAT", t[istep] - t[io])
    target = np.array([pos[io, 0] + STEP_NORTH, pos[io, 1], z0 - TAKEOFF_ALT])
    st = trace.rows("step")
    put("step", "max horizontal speed", float(np.max(np.hypot(vel[st, 0], vel[st, 1]))))
    put("step", "max vertical speed", float(np.max(np.abs(vel[st, 2]))))
    near = _first_where(st & (np.linalg.norm(pos - target, axis=1) < WITHIN))
    if near is not None:
        put("step", "time to within 1 m", t[near] - t[istep])
    put("step", "overshoot beyond 40 m", float(np.max(pos[st, 0] - target[0])))

    _first(trace, "orbit")
    ob = trace.rows("orbit")
    last = ob & (t >= t[ob][-1] - ORBIT_FIT_S)
    _, _, radius, radius_std = _fit_circle(pos[last, :2])
    speed = np.hypot(vel[last, 0], vel[last, 1])
    put("orbit", "radius about the fitted centre", radius)
    put("orbit", "radius std", radius_std)
    put("orbit", "horizontal speed mean", float(speed.mean()))
    put("orbit", "horizontal speed std", float(speed.std()))

    ir = _first(trace, "rtl")
    rt = np.flatnonzero(trace.rows("rtl"))
    top = int(rt[np.argmax(alt[rt])])
    put("rtl", "climb altitude above take-off", alt[top])
    put("rtl", "climb altitude reached after", t[top] - t[ir])
    near_top = rt[np.flatnonzero(alt[rt] >= alt[top] - CLIMB_WITHIN_M)[0]]
    put("rtl", "climb to within 0.5 m of it after", t[near_top] - t[ir])
    hspeed = np.hypot(vel[rt, 0], vel[rt, 1])
    leg = rt[np.flatnonzero((alt[rt] >= alt[top] - RETURN_BELOW_M) & (hspeed >= RETURN_SPEED))]
    if leg.size:
        put("rtl", "return leg starts after", t[leg[0]] - t[ir])
    put("rtl", "max horizontal speed", float(np.max(np.hypot(vel[rt, 0], vel[rt, 1]))))
    put("rtl", "max descent rate", float(np.max(vel[rt, 2])))
    disarmed = _first_where(trace.rows("rtl") & ~trace.armed)
    if disarmed is not None:
        put("rtl", "command to disarm", t[disarmed] - t[ir])
        down = _first_where(trace.rows("rtl") & (t > t[top]) & (alt < TOUCHDOWN_ALT) & (vel[:, 2] < TOUCHDOWN_VZ))
        if down is not None and down < disarmed:
            put("rtl", "touchdown to disarm", t[disarmed] - t[down])
    return out


def phase_rms(a: Trace, b: Trace, phase: str) -> float:
    """RMS 3D position difference of two flights over a phase, aligned at its start (common duration)."""
    ra, rb = a.rows(phase), b.rows(phase)
    if not (ra.any() and rb.any()):
        return math.nan
    ta, pa = a.t[ra] - a.t[ra][0], a.pos[ra]
    tb, pb = b.t[rb] - b.t[rb][0], b.pos[rb]
    m = ta <= min(ta[-1], tb[-1])
    pbi = np.stack([np.interp(ta[m], tb, pb[:, k]) for k in range(3)], axis=1)
    return float(np.sqrt(np.mean(np.sum((pa[m] - pbi) ** 2, axis=1))))


def compare(real: list[Trace], ours: Trace) -> list[Figure]:
    """The figures of the real runs against ours, then (info) the RMS per phase: real = between the real runs, ours =
    the mean of ours against each real run."""
    measured = [measure(r) for r in real]
    mine = measure(ours)
    figures = []
    for s in SPECS:
        key = f"{s.phase}: {s.name}"
        figures.append(Figure(s.phase, s.name, s.unit, tuple(m[key] for m in measured), mine[key], s.tolerance))
    for phase in RMS_PHASES:
        between = tuple(phase_rms(real[i], real[j], phase) for i in range(len(real)) for j in range(i + 1, len(real)))
        against = float(np.mean([phase_rms(ours, r, phase) for r in real]))
        figures.append(Figure(phase, "RMS position difference", "m", between or (math.nan,), against, "info"))
    return figures
