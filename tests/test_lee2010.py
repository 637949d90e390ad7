"""Lee, Leok & McClamroch 2010 Sec. V reproduced by the vehicle core (issue 2)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from proc_helpers import cli_in_process

from flycam_sitl.apps.lee2010 import reference, simulate


@pytest.mark.slow
@pytest.mark.parametrize("case", [1, 2])
def test_both_cases_converge_at_10_s(case: int) -> None:
    res = simulate(case)
    assert res.position_error[-1] < 0.01
    assert res.attitude_error[-1] < 1e-3
    assert res.angular_velocity_error[-2] < 1e-2
    # the start is far from converged, so the check has teeth
    assert res.position_error.max() > 0.1 if case == 2 else res.position_error[0] == pytest.approx(0.6)
    if case == 2:
        assert res.attitude_error[0] > 1.99  # nearly upside down


def test_reference_derivatives_are_consistent() -> None:
    t = np.linspace(0.0, 2.0, 2001)
    ref = reference(1, t)
    for lo, hi in ((ref.x, ref.v), (ref.v, ref.a), (ref.a, ref.j), (ref.j, ref.s), (ref.b1, ref.b1_dot),
                   (ref.b1_dot, ref.b1_ddot)):
        np.testing.assert_allclose(np.gradient(lo, t, axis=0)[5:-5], hi[5:-5], atol=2e-3)


@pytest.mark.slow
def test_cli_writes_csv_plot_and_json(tmp_path) -> None:
    out = tmp_path / "lee"
    proc = subprocess.run([sys.executable, "-m", "flycam_sitl", "lee2010", "--case", "2", "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["final_position_error_m"] < 0.01 and summary["final_attitude_error"] < 1e-3
    rows = np.loadtxt(out / "errors.csv", delimiter=",", skiprows=1)
    assert rows.shape == (5001, 4) and rows[-1, 0] == pytest.approx(10.0)
    assert (out / "lee2010_case2.png").stat().st_size > 10_000


def test_cli_rejects_bad_arguments() -> None:
    proc = cli_in_process("lee2010", "--case", "3")
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "--case" in proc.stderr
