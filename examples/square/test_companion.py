"""Testing a companion script against the simulator with the flycam_sitl.testing fixtures (no conftest needed:
``pip install flycam-sitl`` registers them with pytest). Run: ``python -m pytest examples/square``."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np

COMPANION = Path(__file__).with_name("companion.py")
ALTITUDE, SIDE = 5.0, 10.0


def test_companion_flies_a_square_and_lands(sitl, gcs):
    fleet = sitl(vehicles=1, speed=3.0)  # 3 simulated seconds per wall second
    station = gcs(fleet)  # a ground station on the fleet's GCS port, watching what the script does
    sysid = fleet.sysid(0)
    station.wait_heartbeat(sysid, timeout=60)  # generous: the timeouts bound a hang, a loaded machine is slow
    script = subprocess.Popen([sys.executable, str(COMPANION), "--connect", f"udpin:127.0.0.1:{fleet.api_port(0)}",
                               "--altitude", str(ALTITUDE), "--side", str(SIDE)])
    track, modes = [], []
    deadline = time.monotonic() + 600  # bounds a hang only: the script gives up on its own waits (it says which)
    while script.poll() is None and time.monotonic() < deadline:
        track.append(fleet.truth()[0])  # ground truth, fleet frame (NED, m)
        if not modes or modes[-1] != station.mode(sysid):
            modes.append(station.mode(sysid))
        time.sleep(0.02)
    if script.poll() is None:
        script.kill()
    assert script.wait() == 0
    station.wait_disarmed(sysid, timeout=60)
    # PX4 holds after take-off; its HEARTBEAT comes at 1 Hz, so a Hold shorter than a second may not show in one
    assert modes[0] == "HOLD" and [m for m in modes if m != "HOLD"][:3] == ["TAKEOFF", "OFFBOARD", "LAND"], modes
    # the square's corners, relative to where the vehicle took off, at the flight altitude
    path = np.array(track) - fleet.snapshot().spawn[0]
    for north, east in [(SIDE, 0.0), (SIDE, SIDE), (0.0, SIDE)]:
        gap = np.min(np.linalg.norm(path - [north, east, -ALTITUDE], axis=1))
        assert gap < 0.6, f"corner ({north}, {east}) missed by {gap:.2f} m"
    assert -path[:, 2].max() < ALTITUDE + 1.0  # never more than 1 m above the flight altitude
    end = fleet.snapshot()
    assert end.landed[0] and np.linalg.norm(end.position[0, :2] - end.spawn[0, :2]) < 1.0  # back on its spot
    assert "Takeoff to 5.0 m" in station.statustexts(sysid)
