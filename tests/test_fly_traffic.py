"""Full stack (issue 24, item 1): an agent SIGKILLed while its neighbours are close; its vehicle's failsafe crosses
the formation; the other cameras see it as traffic (fly's bridge on the GCS links) and no pass comes under the
collision distance. metrics.json counts the traffic passes separately.

The mission: two layers of two rows, slots 4 m apart (4 cameras; ids layer-major, front row first: 0 bottom front,
1 bottom rear, 2 top front, 3 top rear) over a target driving north at 2 m/s. Agent 0 is killed once the formation
is reached. PX4: offboard loss -> RTL, which brakes and climbs (to RTL_RETURN_ALT) through the top layer while
camera 3 (top, rear row) comes over it. ArduCopter: its last velocity target expires (GUID_TIMEOUT) and it brakes
to a stop in GUIDED, in the path of camera 1 (bottom, rear row) behind it.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from proc_helpers import pids_with

from flycam_sitl.apps.mission_run.outputs import FlyExit

ROOT = Path(__file__).resolve().parents[1]
KILL_AT_S = 12.0  # mission s: the formation reached (the slots 4 m apart, every neighbour within rho)
DURATION_S = 30.0

MISSION = """format = 1
[mission]
name = "traffic_lattice4"
duration_s = 30.0
physics_rate_hz = 500.0
seed = 2015
airframe = "{airframe}"
epsilon_m = 0.001
converge_m = 0.25
collision_distance_m = 1.0

[formation]
shape = "lattice"
cameras = 4
columns = 1
layers = 2
spacing_m = 4.0
layer_spacing_m = 4.0
altitude_m = 7.0

[target]
trajectory = "straight"
speed_mps = 2.0
size_m = [4.0, 2.0, 1.5]
start_m = [0.0, 0.0]
course_deg = 0.0

[camera]
fov_deg = 45.0
range_m = 20.0

[sensing]
range_m = 8.0
range_noise_m = 0.0

[init]
half_width_m = 8.0
altitude_min_m = 6.0
altitude_max_m = 12.0
min_separation_m = 2.0
random_yaw = true

[autopilot_params]
MPC_XY_P = 2.0
MPC_XY_VEL_P_ACC = 5.0
MPC_XY_VEL_I_ACC = 5.0
MPC_Z_P = 1.5
MPC_Z_VEL_P_ACC = 15.0
MPC_Z_VEL_I_ACC = 3.0
"""


def _mission(tmp: Path) -> Path:
    p = tmp / "traffic_lattice4.toml"
    p.write_text(MISSION.format(airframe=(ROOT / "vehicles" / "lee2010.toml").as_posix()))
    return p


def _mission_t(text: str) -> float:
    found = re.findall(r"mission t=\s*([0-9.]+)/", text)
    return float(found[-1]) if found else -1.0


def fly_and_kill(tmp: Path, autopilot: str) -> tuple[dict[str, object], np.ndarray, np.ndarray, str]:
    """fly the mission, SIGKILL agent 0 at KILL_AT_S of mission time; (metrics, t, x of truth.npz, stdout)."""
    out = tmp / "out"
    stdout = tmp / "fly.out"
    with open(stdout, "wb") as log:
        proc = subprocess.Popen([sys.executable, "-m", "flycam_sitl", "fly", str(_mission(tmp)), "--out", str(out),
                                 "--duration", str(DURATION_S), "--autopilot", autopilot,
                                 "--startup-timeout", "900"],
                                stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)  # fmt: skip
        try:
            end = time.monotonic() + 1500  # a deadline for a machine at load 30, not an expected speed
            while _mission_t(stdout.read_text(errors="replace")) < KILL_AT_S:
                assert proc.poll() is None and time.monotonic() < end, stdout.read_text()[-3000:]
                time.sleep(0.1)
            pids = pids_with(str(out / "agents" / "agent_0.toml"))
            assert len(pids) == 1, pids
            os.kill(pids[0], signal.SIGKILL)
            assert proc.wait(timeout=1500) == FlyExit.DEGRADED, stdout.read_text()[-3000:]
        finally:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                proc.wait(60)
    m = json.loads((out / "metrics.json").read_text())
    with np.load(out / "truth.npz") as z:
        t, x = z["t"], z["x"]
    assert pids_with(str(out)) == []
    return m, t, x, stdout.read_text()


def _check_common(m: dict, text: str) -> dict:  # type: ignore[type-arg]
    assert "agent0 exited with code -9 (SIGKILL)" in text, text[-3000:]
    (loss,) = m["losses"]
    assert loss["agent_ids"] == [0] and loss["mission_t_s"] >= KILL_AT_S - 1.0
    traffic = m["traffic"]
    assert traffic["bridge"]["published"].get("0", 0) > 50, traffic  # its vehicle stayed on the bus
    assert traffic["bridge"]["episodes"] == {"0": 1}, traffic  # and no vehicle whose agent flew
    (p,) = traffic["passes"]
    assert p["camera"] == 0 and p["to_mission_t_s"] >= DURATION_S - 0.5
    # no pass under the collision distance: not between the cameras still flying, not with the traffic
    assert m["collisions"] == [] and traffic["collisions"] == 0, (m["collisions"], traffic)
    assert m["min_separation_m"] >= m["safety_distance_m"]
    assert p["distance_m"] >= traffic["collision_distance_m"]
    return p  # type: ignore[no-any-return]


@pytest.mark.fullstack
@pytest.mark.slow
@pytest.mark.timeout(3000)
def test_px4_rtl_climb_through_the_top_layer_is_avoided(tmp_path: Path) -> None:
    m, t, x, text = fly_and_kill(tmp_path, "px4")
    p = _check_common(m, text)
    after = t >= p["from_mission_t_s"]
    alt0 = -x[after, 0, 2]
    assert alt0.max() > 11.0 + 2.0, alt0.max()  # RTL climbed through the top layer (11 m) ...
    modes = [c["mode"] for c in m["losses"][0]["vehicle_after"][0]["modes"]]
    assert "RTL" in modes, modes
    # ... crossing it where the top cameras fly: when vehicle 0 passed 11 m, a top camera was within rho of it
    k = int(np.flatnonzero(after)[np.argmax(alt0 > 11.0)])
    top = np.linalg.norm(x[k, 2:] - x[k, 0], axis=-1)
    assert top.min() < 8.0, top
    # the avoidance worked through the traffic: the closest pass is the one the metrics name
    assert p["distance_m"] < 8.0, p


@pytest.mark.fullstack
@pytest.mark.slow
@pytest.mark.timeout(3000)
def test_ardupilot_brake_in_the_path_of_the_rear_row_is_avoided(tmp_path: Path) -> None:
    m, t, x, text = fly_and_kill(tmp_path, "ardupilot")
    p = _check_common(m, text)
    after = t >= p["from_mission_t_s"]
    v0 = np.linalg.norm(np.diff(x[after, 0], axis=0), axis=-1) / np.diff(t[after])[:, None].ravel()
    assert v0[-10:].max() < 0.5, v0[-10:]  # it stopped (GUID_TIMEOUT, then brake) ...
    # ... and the formation flew past it: the rear row came within rho of it
    d2 = np.linalg.norm(x[after, 1] - x[after, 0], axis=-1)
    assert d2.min() < 8.0, d2.min()
    assert p["distance_m"] < 8.0, p
