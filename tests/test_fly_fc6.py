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
@pytest.mark.timeout(120)
def test_fly_sigterm_stops_every_process(tmp_path: Path) -> None:
    import signal
    import time

    out = tmp_path / "stopme"
    proc = subprocess.Popen([sys.executable, "-m", "flycam_sitl", "fly", str(ROOT / "mission" / "fc6_straight.toml"),
                             "--out", str(out), "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    end = time.monotonic() + 60
    while time.monotonic() < end and len(_processes_mentioning(str(out))) < 8:  # sitl, target, 6 agents + fly
        time.sleep(0.2)
    assert len(_processes_mentioning(str(out))) >= 8
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "interrupted" in err, err
    time.sleep(0.5)
    assert _processes_mentioning(str(out)) == []
