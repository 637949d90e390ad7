"""``fly`` names the cameras that hold up the start (issue 16): status from the bus, truth, last log line."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flycam_sitl.adapters.zenoh_bus import codec
from flycam_sitl.apps.mission_run.startup import StartStatus, describe, holdups, last_log_line, status_of

ROOT = Path(__file__).resolve().parents[1]


def _state(i: int, flags: int) -> codec.AgentState:
    return codec.AgentState(agent_id=i, t=1.0, x=np.zeros(3), v=np.zeros(3), flags=flags)


def test_status_follows_the_published_flags() -> None:
    assert status_of(None) is StartStatus.SILENT
    assert status_of(_state(0, 0)) is StartStatus.GROUND
    assert status_of(_state(0, codec.FLAG_AIRBORNE)) is StartStatus.AIRBORNE
    assert status_of(_state(0, codec.FLAG_AIRBORNE | codec.FLAG_OFFBOARD)) is StartStatus.OFFBOARD
    ready = codec.FLAG_AIRBORNE | codec.FLAG_OFFBOARD | codec.FLAG_READY
    assert status_of(_state(0, ready)) is StartStatus.READY


def test_holdups_name_every_camera_not_ready_with_truth_and_log(tmp_path: Path) -> None:
    log = tmp_path / "agents_0-2.log"
    log.write_text("2026-12-16 03:00:00,000 flycam_sitl.agent INFO agent 0: CONNECT -> TAKEOFF\n"
                   "2026-12-16 03:00:01,000 flycam_sitl.agent INFO agent 1: OFFBOARD -> READY\n"
                   "2026-12-16 03:00:05,000 flycam_sitl.agent INFO agent 0: t=12.00 phase=TAKEOFF mode=HOLD "
                   "neighbours=[1] rejected=0\n")  # fmt: skip
    x = np.array([[0.0, 0.0, -6.4], [1.0, 0.0, -7.0], [2.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    v = np.array([[0.0, 0.0, 0.25], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    present = [_state(0, codec.FLAG_AIRBORNE), _state(1, codec.FLAG_AIRBORNE | codec.FLAG_OFFBOARD | codec.FLAG_READY),
               _state(3, 0)]  # fmt: skip
    waiting = holdups(4, present, x, v, {0: log, 1: log, 2: log})
    assert [(h.agent_id, h.status) for h in waiting] == [
        (0, StartStatus.AIRBORNE), (2, StartStatus.SILENT), (3, StartStatus.GROUND)]
    h0 = waiting[0]
    assert h0.altitude_m == pytest.approx(6.4) and h0.climb_mps == pytest.approx(-0.25)
    assert h0.last_log == "t=12.00 phase=TAKEOFF mode=HOLD neighbours=[1] rejected=0"
    assert waiting[1].last_log == "" and last_log_line(tmp_path / "none.log", 0) == ""
    line = describe(waiting)
    assert line.startswith("start held up by camera(s) [0, 2, 3]: camera 0: airborne, not in OFFBOARD, ")
    assert "altitude 6.40 m, climbing -0.25 m/s" in line and "phase=TAKEOFF mode=HOLD" in line
    assert "camera 2: no state on the bus" in line and "camera 3: on the ground" in line
    assert holdups(2, present[:2], None, None, {})[0].altitude_m is None


def test_the_startup_timeout_counts_simulation_time() -> None:
    """A fleet at a real-time factor of 0.15 (a loaded machine) gets its 120 s of vehicle time (over the speed), not
    120 s of wall; one that hardly moves is given up after STARTUP_WALL_FACTOR times the timeout of wall time."""
    from flycam_sitl.apps.mission_run.startup import STARTUP_WALL_FACTOR, startup_over

    assert not startup_over(wall_s=300.0, sim_s=45.0, timeout_s=120.0)  # RTF 0.15: 45 s of the 120
    assert startup_over(wall_s=121.0, sim_s=120.5, timeout_s=120.0)  # RTF 1: as a wall timeout
    assert startup_over(wall_s=STARTUP_WALL_FACTOR * 120.0 + 1.0, sim_s=10.0, timeout_s=120.0)
    assert not startup_over(wall_s=STARTUP_WALL_FACTOR * 120.0 - 1.0, sim_s=10.0, timeout_s=120.0)


@pytest.mark.fullstack
@pytest.mark.slow
@pytest.mark.timeout(200)
def test_fly_names_the_cameras_not_ready_when_the_start_times_out(tmp_path: Path) -> None:
    out = tmp_path / "fc6"
    proc = subprocess.run([sys.executable, "-m", "flycam_sitl", "fly", str(ROOT / "mission" / "fc6_straight.toml"),
                           "--out", str(out), "--startup-timeout", "3"], capture_output=True, text=True,
                          timeout=180)  # fmt: skip
    assert proc.returncode == 1, proc.stdout[-2000:] + proc.stderr[-2000:]
    err = proc.stderr.strip().splitlines()[-1]
    m = re.search(r"the target did not start within 3 s \(sim [0-9]+ s, wall [0-9]+ s\): start held up by camera\(s\) "
                  r"\[([0-9, ]+)\]: ", err)
    assert m is not None, err
    ids = [int(i) for i in m.group(1).split(",")]
    assert ids and set(ids) <= set(range(6)) and ids == sorted(ids)
    statuses = [s.value for s in StartStatus if s is not StartStatus.READY]
    for i in ids:
        assert any(f"camera {i}: {s}" in err for s in statuses), (i, err)
    # fly handed each agent process its agent file, and stopped every child
    assert sorted(p.name for p in (out / "agents").glob("*.toml")) == [f"agent_{i}.toml" for i in range(6)]
    # and wrote its outputs anyway: "completed": false with the reason, the take-off part of the truth in sim time
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["completed"] is False and metrics["started"] is False and metrics["exit"] == "FAILED"
    assert re.match(r"the target did not start within 3 s \(sim [0-9]+ s, wall [0-9]+ s\): start held up by camera",
                    metrics["reason"]), metrics["reason"]
    with np.load(out / "truth.npz") as z:
        assert z["x"].shape == (len(z["t_sim"]), 6, 3) and len(z["t_sim"]) == metrics["samples"]


def test_children_do_not_inherit_bus_credentials(monkeypatch: pytest.MonkeyPatch) -> None:
    """fly's children talk to fly's own loopback router (no users file), which refuses a client that brings a user:
    FLYCAM_ZENOH_* exported in the user's shell must not reach them; everything else does."""
    from flycam_sitl.apps.mission_run.children import child_env

    monkeypatch.setenv("FLYCAM_ZENOH_USER", "agent0")
    monkeypatch.setenv("FLYCAM_ZENOH_PASSWORD", "secret")
    monkeypatch.setenv("FLYCAM_OTHER", "kept")
    env = child_env()
    assert "FLYCAM_ZENOH_USER" not in env and "FLYCAM_ZENOH_PASSWORD" not in env
    assert env["FLYCAM_OTHER"] == "kept" and env["PATH"] == os.environ["PATH"]
