"""The campaign's autopilot path and the SITL agree (issue 27): FC-6 run 0 flown by ``flycam-sitl fly`` (the whole
stack at speed 1: SITL fleet with PX4's envelope, one agent per drone over MAVLink and Zenoh, the target) and by
``flycam-sitl campaign --autopilot px4`` (the same envelope, batched) reach the formation at the same time within
10 %. They start alike (fly stands each drone below run 0's initial point and climbs there) but not identically
(take-off drift, heading, link latency, float32 setpoints): 10 % is the agreement the issue asks for."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from proc_helpers import PATIENCE

from flycam_sitl.adapters.config.mission import load_mission
from flycam_sitl.apps.campaign.autopilot import Autopilot, Feeding
from flycam_sitl.apps.campaign.engine import simulate

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "mission" / "fc6_straight.toml"


@pytest.mark.fullstack
@pytest.mark.slow
@pytest.mark.timeout(900)
def test_fly_and_the_px4_campaign_reach_the_fc6_formation_at_the_same_time(tmp_path: Path) -> None:
    out = tmp_path / "fc6"
    argv = [sys.executable, "-m", "flycam_sitl", "fly", str(MISSION), "--out", str(out), "--speed", "1",
            "--autopilot", "px4", "--quiet", "--startup-timeout", "400"]  # fmt: skip
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=PATIENCE * 850, cwd=ROOT)
    metrics_path = out / "metrics.json"
    assert metrics_path.is_file(), f"fly wrote no metrics (exit {proc.returncode}): {proc.stderr[-2000:]}"
    metrics = json.loads(metrics_path.read_text())
    assert metrics.get("completed", True), f"fly did not complete: {metrics.get('reason')}; {proc.stderr[-2000:]}"
    fly_times = metrics["time_to_formation_s"]
    assert metrics["formation_reached"], f"fly: not every camera within epsilon: {fly_times}, final errors " \
                                         f"{metrics['final_goal_error_m']}"  # fmt: skip
    fly_team = max(fly_times)

    chunk = simulate(load_mission(MISSION), count=1, feeding=Feeding(Autopilot.PX4))
    campaign_times = chunk.settle_s[0]
    assert np.all(np.isfinite(campaign_times)), campaign_times
    campaign_team = float(np.max(campaign_times))
    assert abs(fly_team - campaign_team) <= 0.10 * campaign_team, (
        f"time to formation: fly {fly_team:.2f} s (cameras {fly_times}), campaign --autopilot px4 "
        f"{campaign_team:.2f} s (cameras {np.round(campaign_times, 2).tolist()})"
    )
