"""Full stack with ArduCopter vehicles: ``flycam-sitl fly mission/fc6_straight.toml --autopilot ardupilot|mixed``
reaches the formation with the same agents; metrics.json records the autopilot of every camera.

ArduCopter's moves go through the shared envelope with ANGLE_MAX 30 deg and its PSC_* gains: its cameras reach
epsilon (1 mm) at 17-22 s of mission time against PX4's 8-16 s, so the paper's 20 s mission is flown 30 s here
(docs/ardupilot.md, "Figures")."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
from proc_helpers import PATIENCE
from pymavlink import mavutil

ROOT = Path(__file__).resolve().parents[1]
AGENT_SYSID = 250


def _sent_by_agent(tlog: Path) -> list[mavutil.mavlink.MAVLink_message]:
    log = mavutil.mavlink_connection(str(tlog))
    out = []
    while (msg := log.recv_match()) is not None:
        if msg.get_srcSystem() == AGENT_SYSID:
            out.append(msg)
    return out


@pytest.mark.fullstack
@pytest.mark.slow
@pytest.mark.timeout(260)
@pytest.mark.parametrize(("choice", "expected"), [
    ("ardupilot", ["ardupilot"] * 6),
    ("mixed", ["px4", "ardupilot"] * 3),
])  # fmt: skip
def test_fly_fc6_with_ardupilot_vehicles(tmp_path: Path, choice: str, expected: list[str]) -> None:
    out = tmp_path / choice
    proc = subprocess.run(
        [sys.executable, "-m", "flycam_sitl", "fly", str(ROOT / "mission" / "fc6_straight.toml"), "--out", str(out),
         "--speed", "2", "--autopilot", choice, "--quiet", "--duration", "30"],
        capture_output=True, text=True, timeout=PATIENCE * 240,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    m = json.loads((out / "metrics.json").read_text())
    assert m["autopilot"] == expected
    assert m["formation_reached"], (m["final_goal_error_m"], m["time_to_formation_s"], m["real_time_factor"])
    assert all(t is not None and 0 < t < 30 for t in m["time_to_formation_s"]), m["time_to_formation_s"]
    assert all(e < m["epsilon_m"] for e in m["final_goal_error_m"]), m["final_goal_error_m"]
    assert m["collisions"] == [] and m["min_separation_m"] > m["safety_distance_m"]
    # no agent gave up (exit codes 1-5: no vehicle, take-off failed, left or refused OFFBOARD); a negative code is
    # fly's SIGKILL after its 5 s stop grace, which a loaded machine sometimes needs (zenoh session close)
    assert all(code == 0 or code < 0 for code in m["exit_codes"].values()), m["exit_codes"]
    for i, kind in enumerate(expected):
        sent = _sent_by_agent(out / "tlogs" / f"vehicle_{i + 1:03d}.tlog")
        params = [str(p.param_id) for p in sent if p.get_type() == "PARAM_SET"]
        takeoff = [c for c in sent if c.get_type() == "COMMAND_LONG" and c.command == 22]
        assert len(takeoff) >= 1
        if kind == "ardupilot":  # no PX4 parameter (the mission's [ardupilot_params] only), no NaN: param7
            assert set(params) <= {"PSC_VELXY_P", "PSC_VELXY_I"} and all(math.isfinite(c.param7) and c.param7 > 2.0
                                                                        for c in takeoff)  # fmt: skip
        else:
            # PX4: MIS_TAKEOFF_ALT still set, but the altitude goes AMSL in param7 (home 488 m + the take-off's)
            assert "MIS_TAKEOFF_ALT" in params and all(math.isfinite(c.param7) and c.param7 > 488.0 for c in takeoff)
