"""Full stack: ``flycam-sitl fly mission/fc6_straight.toml --speed 2`` reaches formation without collisions, with
every socket of its process tree on loopback; SIGTERM mid-run stops every process and still writes the outputs."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import psutil
import pytest
from proc_helpers import PATIENCE, pids_with, wait_for
from pymavlink import mavutil

ROOT = Path(__file__).resolve().parents[1]

# Floors: the run measured here at speed 1 and 2 gives 4.2-7.2 vertices per camera (mean 6.0); the rear and side
# cameras (5, 6 of FC-6) take longest to arrive. These floors leave room for a noisy machine, not for a broken law.
MIN_VIEWS_PER_CAMERA = 3.0
MIN_MEAN_VIEWS = 5.0


def _sockets(root: psutil.Process) -> list[tuple[str, str, str, int]]:
    """(process's sub-command, kind, local address, port) of every bound inet socket of ``root`` and its children."""
    out = []
    for proc in [root, *root.children(recursive=True)]:
        try:
            argv = proc.cmdline()
            conns = proc.net_connections(kind="inet")
        except (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess):
            continue
        role = argv[3] if len(argv) > 3 and argv[1:3] == ["-m", "flycam_sitl"] else " ".join(argv[:3])
        for c in conns:
            if c.laddr:  # unbound sockets have no address and receive nothing
                kind = "tcp-listen" if c.status == psutil.CONN_LISTEN else ("udp" if c.type == 2 else "tcp")
                out.append((role, kind, c.laddr.ip, c.laddr.port))
    return out


def _check_loopback_only(seen: dict[tuple[str, str], set[tuple[str, int]]]) -> None:
    """``fly`` is safe by default (issue 11, section 2): every socket of its whole process tree (the fleet, the
    router, the target, the agents) is bound to 127.0.0.1 - nothing on another interface or the wildcard address."""
    addresses = {ip for socks in seen.values() for ip, _ in socks}
    assert addresses == {"127.0.0.1"}, {k: sorted(v) for k, v in seen.items() if any(ip != "127.0.0.1" for ip, _ in v)}
    # and the watch saw what fly runs: the router listening, 2 links per vehicle, one per agent, the target's clock
    counts = {k: len(v) for k, v in seen.items()}
    assert counts.get(("router", "tcp-listen"), 0) == 1 and ("fly", "tcp-listen") not in counts, counts
    assert counts.get(("sitl", "udp"), 0) == 2 * 6, counts
    assert counts.get(("agent", "udp"), 0) == 6, counts
    assert counts.get(("target", "udp"), 0) >= 1, counts


@pytest.mark.fullstack
@pytest.mark.slow
@pytest.mark.timeout(240)
def test_fly_fc6_straight(tmp_path: Path) -> None:
    """The whole mission, and (one flight for both) every socket of the run watched all along: loopback only."""
    out = tmp_path / "fc6"
    stdout = tmp_path / "fc6.out"
    mission = str(ROOT / "mission" / "fc6_straight.toml")
    with open(stdout, "wb") as fh:
        argv = [sys.executable, "-m", "flycam_sitl", "fly", mission, "--out", str(out), "--speed", "2"]
        proc = subprocess.Popen(argv, stdout=fh, stderr=subprocess.STDOUT)
    seen: dict[tuple[str, str], set[tuple[str, int]]] = defaultdict(set)
    try:
        root = psutil.Process(proc.pid)
        end = time.monotonic() + PATIENCE * 220
        while proc.poll() is None and time.monotonic() < end:  # every socket lives for the whole run: 1 s sampling
            for role, kind, ip, port in _sockets(root):
                seen[(role, kind)].add((ip, port))
            time.sleep(1.0)
        proc.wait(timeout=5)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    text = stdout.read_text(errors="replace")
    assert proc.returncode == 0, text[-3000:]
    _check_loopback_only(seen)
    assert "mission t=" in text  # progress was printed while it ran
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


@pytest.mark.fullstack
@pytest.mark.slow
@pytest.mark.timeout(360)
def test_fly_sigterm_mid_run_stops_every_process_and_writes_the_outputs(tmp_path: Path) -> None:
    import signal

    import numpy as np

    out = tmp_path / "stopme"
    stdout = tmp_path / "stopme.out"
    with open(stdout, "wb") as fh:
        mission = str(ROOT / "mission" / "fc6_straight.toml")
        proc = subprocess.Popen([sys.executable, "-m", "flycam_sitl", "fly", mission,
                                 "--out", str(out), "--speed", "2"],
                                stdout=fh, stderr=subprocess.STDOUT)  # fmt: skip
    end = time.monotonic() + PATIENCE * 300
    while "mission t=" not in stdout.read_text(errors="replace"):  # mid-run: the target has started
        assert proc.poll() is None and time.monotonic() < end, stdout.read_text()[-3000:]
        time.sleep(0.2)
    assert len(pids_with(str(out))) >= 8  # sitl, target, 6 agents + fly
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
    assert wait_for(lambda: pids_with(str(out)) == [], 10.0), pids_with(str(out))  # (a zombie's /proc entry lingers)
