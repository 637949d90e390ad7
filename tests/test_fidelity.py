"""Fidelity to the real PX4: the recorded script (tests/data/reference/README.md) flown against the SITL, every figure
inside the box of the two real runs (docs/fidelity.md), for the default estimate and ``--noise sih``.

The figures are measured by the same function on the real CSVs and on our flight; nothing here restates a real value.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flycam_sitl.testing.fidelity import px4
from flycam_sitl.testing.fidelity.figure import Figure, table
from flycam_sitl.testing.fidelity.px4_figures import KNOWN_OUT, KNOWN_OUT_SIH, SPECS, compare, measure, phase_rms
from flycam_sitl.testing.fidelity.reference import px4_runs

SPEED = 2.0  # vehicle time runs twice as fast as the wall (figures are in vehicle time; docs/fidelity.md)


def test_reference_figures_are_the_readme_table() -> None:
    """The one figure function gives the README's figures from the CSVs (a few of them, to 0.01)."""
    runs = px4_runs()
    assert len(runs) == 2
    one, two = (measure(r) for r in runs)
    assert one["takeoff: NAV_TAKEOFF to 9 m"] == pytest.approx(11.54, abs=0.01)
    assert two["takeoff: altitude when TAKEOFF ends"] == pytest.approx(9.65, abs=0.01)
    assert one["orbit: radius about the fitted centre"] == pytest.approx(10.77, abs=0.01)
    assert two["orbit: horizontal speed mean"] == pytest.approx(2.30, abs=0.01)
    assert one["rtl: climb altitude above take-off"] == pytest.approx(30.22, abs=0.01)
    assert two["rtl: command to disarm"] == pytest.approx(61.30, abs=0.01)
    assert (one["rtl: touchdown to disarm"], two["rtl: touchdown to disarm"]) == pytest.approx((4.14, 5.40), abs=0.01)
    assert phase_rms(runs[0], runs[1], "step") == pytest.approx(0.89, abs=0.01)
    assert all(math.isfinite(v) for v in one.values()) and set(one) == {f"{s.phase}: {s.name}" for s in SPECS}


def test_a_figure_outside_its_box_is_out() -> None:
    f = Figure("takeoff", "NAV_TAKEOFF to 9 m", "s", (11.54, 11.60), 6.9, "timing")
    assert f.box() == pytest.approx((11.54 - 1.154, 11.60 + 1.16)) and not f.inside()
    assert Figure("orbit", "radius", "m", (10.77, 10.74), 10.0, "radius").inside() is False
    assert Figure("x", "y", "m", (1.0,), math.nan, "altitude").inside() is False


def test_a_trace_missing_a_phase_is_refused() -> None:
    run = px4_runs()[0]
    keep = run.phase != "orbit"
    cut = type(run)(wall=run.wall[keep], t=run.t[keep], phase=run.phase[keep], mode=run.mode[keep],
                    armed=run.armed[keep], pos=run.pos[keep], vel=run.vel[keep], name="cut")  # fmt: skip
    with pytest.raises(ValueError, match="orbit"):
        measure(cut)
    with pytest.raises(ValueError, match="rows"):
        type(run)(wall=run.wall, t=run.t[:-1], phase=run.phase, mode=run.mode, armed=run.armed, pos=run.pos,
                  vel=run.vel)  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize("noise", ["none", "sih"])
def test_px4_script_inside_the_real_runs_box(noise: str) -> None:
    real = px4_runs()
    trace = px4.fly(noise, speed=SPEED)
    figures = compare(real, trace)
    known = KNOWN_OUT_SIH if noise == "sih" else KNOWN_OUT
    text = table(figures)
    out = [f"{f.phase}: {f.name} = {f.ours:.2f} (box {f.box()[0]:.2f}..{f.box()[1]:.2f})"
           for f in figures if f.tolerance != "info" and not f.inside() and (f.phase, f.name) not in known]
    for f in figures:  # a documented difference (docs/fidelity.md): bounded, not boxed
        if (f.phase, f.name) in known:
            lo, hi = known[(f.phase, f.name)]
            if not lo <= f.ours <= hi:
                out.append(f"{f.phase}: {f.name} = {f.ours:.2f} (a known difference, bounded {lo:.2f}..{hi:.2f})")
    assert not out, "outside the real runs' box:\n  " + "\n  ".join(out) + "\n" + text
    assert set(np.unique(trace.mode[trace.rows("rtl") & trace.armed])) <= {"RTL", "POSCTL"}, text
    # once disarmed after the RTL: OFFBOARD, the last mode the script selected, as on both real runs
    rtl_start = trace.t[trace.rows("rtl")][0]
    assert set(np.unique(trace.mode[(trace.t > rtl_start) & ~trace.armed])) == {"OFFBOARD"}, text
