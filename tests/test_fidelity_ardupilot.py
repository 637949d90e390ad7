"""The recorded ArduCopter flight (tests/data/reference/ardupilot/) flown against ``--autopilot ardupilot`` over real
UDP: every figure of the reference's table inside its box (figure.py: timing 10 % or 1 s, speed 10 %, altitude 0.5 m),
the landed base_mode and ArduPilot's arming texts as recorded. The figures of the real run are measured by the same
function, never written here."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from flycam_sitl.testing.fidelity.ardupilot import KNOWN_OUT, fly
from flycam_sitl.testing.fidelity.ardupilot_figures import figures, landed_base_mode, statustexts
from flycam_sitl.testing.fidelity.figure import table
from flycam_sitl.testing.fidelity.reference import Trace, ardupilot_runs, from_rows, load


def load_trace() -> Trace:
    (run,) = ardupilot_runs()  # the one recorded ArduCopter run
    return run


def test_reference_figures_are_measured_from_the_recorded_files() -> None:
    """The one function on the real CSV gives the README's figures (a check of the measuring, not of the SITL)."""
    real = {(f.phase, f.name): f.value for f in figures(load_trace())}
    assert real[("takeoff", "max climb rate")] == pytest.approx(2.52, abs=0.01)
    assert real[("step", "max speed")] == pytest.approx(7.73, abs=0.01)
    assert real[("step", "within 1 m for good")] == pytest.approx(8.06, abs=0.05)
    assert real[("rtl", "command to disarm")] == pytest.approx(47.99, abs=0.05)
    assert real[("arm", "ACK to HEARTBEAT armed")] == pytest.approx(0.56, abs=0.01)
    assert landed_base_mode(load_trace()) == 81


def test_one_loader_reads_the_recorded_run_and_our_saved_trace(tmp_path: Path) -> None:
    """reference.load reads ArduCopter's CSV (its own column order) as it reads PX4's, and what Trace.save wrote."""
    real = load_trace()
    assert {"GUIDED", "RTL"} <= set(real.mode) and real.armed.any() and not real.armed[-1]
    assert real.phase_start("rtl") == pytest.approx(float(real.t[real.rows("rtl")][0]), abs=0.2)
    real.save(tmp_path, "copy")
    back = load(tmp_path / "copy.csv")
    assert np.array_equal(back.pos, real.pos) and np.array_equal(back.t, real.t)
    assert list(back.phase) == list(real.phase)
    assert [e.text for e in back.events] == [e.text for e in real.events]
    assert figures(back) == figures(real)
    (tmp_path / "bad.csv").write_text("t,t_boot,phase,x,y,z,vx,vy,vz,mode\n1,2,rtl,0,0,0,0,0,0,RTL\n")
    with pytest.raises(ValueError, match=r"bad\.csv: missing column\(s\) armed"):
        load(tmp_path / "bad.csv")


def test_trace_without_rows_of_a_phase_is_an_error() -> None:
    empty = from_rows([], [])
    with pytest.raises(ValueError, match="takeoff"):
        figures(empty)


@pytest.mark.slow
def test_arducopter_script_inside_every_box() -> None:
    from flycam_sitl.testing.fidelity.ardupilot import compare

    ours = fly()
    real = load_trace()
    figs = compare(ours, [real])
    text = table(figs)
    judged = [f for f in figs if f.tolerance != "info"]
    assert len(judged) == 14, text
    for f in judged:
        assert math.isfinite(f.ours), text
        if (f.phase, f.name) in KNOWN_OUT:  # a documented difference (docs/fidelity.md): bounded, not boxed
            lo, hi = KNOWN_OUT[(f.phase, f.name)]
            assert lo <= f.ours <= hi, f"{f.phase} {f.name}\n{text}"
        else:
            assert f.inside(), f"{f.phase} {f.name}\n{text}"
    assert landed_base_mode(ours) == landed_base_mode(real) == 81, text
    texts = statustexts(ours)
    assert "Arming motors" in texts and "Disarming motors" in texts, texts
    assert not any(t.startswith(("Armed by", "Disarmed by")) for t in texts), texts
