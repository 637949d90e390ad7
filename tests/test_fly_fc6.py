"""Full stack: ``flycam-sitl fly mission/fc6_straight.toml --speed 2`` reaches formation without collisions."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink import mavutil

ROOT = Path(__file__).resolve().parents[1]

# Floors: the run measured here at speed 1 and 2 gives 4.2-7.2 vertices per camera (mean 6.0); the rear and side
# cameras (5, 6 of FC-6) take longest to arrive. These floors leave room for a noisy machine, not for a broken law.
MIN_VIEWS_PER_CAMERA = 3.0
MIN_MEAN_VIEWS = 5.0


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_fly_fc6_straight(tmp_path: Path) -> None:
    out = tmp_path / "fc6"
    proc = subprocess.run(
        [sys.executable, "-m", "flycam_sitl", "fly", str(ROOT / "mission" / "fc6_straight.toml"), "--out", str(out),
         "--speed", "2"],
        capture_output=True, text=True, timeout=220,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "mission t=" in proc.stdout  # progress was printed while it ran
    m = json.loads((out / "metrics.json").read_text())
    assert m["mission"] == "fc6_straight" and m["cameras"] == 6
    assert m["formation_reached"], m
    assert all(t is not None and 0 < t < 20 for t in m["time_to_formation_s"])
    assert all(e < m["epsilon_m"] for e in m["final_goal_error_m"])
    assert m["collisions"] == [] and m["min_separation_m"] > m["safety_distance_m"]
    views = m["mean_vertices_in_view"]
    assert len(views) == 6 and min(views) >= MIN_VIEWS_PER_CAMERA and sum(views) / 6 >= MIN_MEAN_VIEWS, views
    assert m["duration_s"] >= 19.9
    for name in ("distance_to_goal.png", "views.png", "trajectories.png", "flight.gif"):
        assert (out / name).stat().st_size > 10_000
    tlogs = sorted((out / "tlogs").glob("*.tlog"))
    assert len(tlogs) == 6
    log = mavutil.mavlink_connection(str(tlogs[0]))
    counts: dict[str, int] = {}
    while (msg := log.recv_match()) is not None:
        counts[msg.get_type()] = counts.get(msg.get_type(), 0) + 1
    assert {"HEARTBEAT", "LOCAL_POSITION_NED", "COMMAND_ACK"} <= set(counts), counts
    # the agent streamed setpoints at 1/dk = 25 Hz of sim time through the 20 s of mission (and before it)
    assert counts["SET_POSITION_TARGET_LOCAL_NED"] >= 0.95 * 25 * 20, counts


def _processes_mentioning(text: str) -> list[int]:
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if text in (d / "cmdline").read_bytes().decode(errors="replace"):
                    pids.append(int(d.name))
            except OSError:
                continue
    return pids


@pytest.mark.slow
@pytest.mark.timeout(360)
def test_fly_sigterm_mid_run_stops_every_process_and_writes_the_outputs(tmp_path: Path) -> None:
    import signal
    import time

    import numpy as np

    out = tmp_path / "stopme"
    stdout = tmp_path / "stopme.out"
    with open(stdout, "wb") as fh:
        mission = str(ROOT / "mission" / "fc6_straight.toml")
        proc = subprocess.Popen([sys.executable, "-m", "flycam_sitl", "fly", mission,
                                 "--out", str(out), "--speed", "2"],
                                stdout=fh, stderr=subprocess.STDOUT)  # fmt: skip
    end = time.monotonic() + 300
    while "mission t=" not in stdout.read_text(errors="replace"):  # mid-run: the target has started
        assert proc.poll() is None and time.monotonic() < end, stdout.read_text()[-3000:]
        time.sleep(0.2)
    assert len(_processes_mentioning(str(out))) >= 8  # sitl, target, 6 agents + fly
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=120) == 130
    text = stdout.read_text()
    assert "interrupted; every process stopped" in text, text[-2000:]
    m = json.loads((out / "metrics.json").read_text())
    assert m["completed"] is False and m["exit"] == "INTERRUPTED" and "SIGTERM" in m["reason"], m["reason"]
    assert m["started"] is True and 0.0 < m["duration_s"] < 20.0 and m["losses"] == []
    assert len(m["final_goal_error_m"]) == 6
    with np.load(out / "truth.npz") as z:
        assert z["x"].shape == (len(z["t"]), 6, 3) and z["t"][-1] == m["duration_s"]
    assert (out / "distance_to_goal.png").stat().st_size > 10_000
    assert not list(out.glob(".*.tmp"))  # no temporary left by the atomic writes
    time.sleep(0.5)
    assert _processes_mentioning(str(out)) == []
