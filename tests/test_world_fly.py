"""The FC-6 team under the world's faults, full stack (``fly``: SITL, target, 6 agents over Zenoh).

- issue 16: with the ``sih`` estimate noise (a real PX4 SIH hover's altitude wander and vertical speed noise) every
  agent completes its take-off and reaches READY, so the target starts and the mission is flown;
- issue 9 item 5: in 3 m/s wind with 1 m/s gusts and 5 % datagram loss on every link the team still converges on
  the formation (mission/world/fc6_straight_windy.toml).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _fly(mission: Path, out: Path, *extra: str) -> dict[str, object]:
    # --speed 2 as every other fly test: the faults are in sim time (gusts, noise) or per datagram (loss)
    proc = subprocess.run([sys.executable, "-m", "flycam_sitl", "fly", str(mission), "--out", str(out), "--quiet",
                           "--speed", "2", *extra], capture_output=True, text=True, timeout=400)  # fmt: skip
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    metrics: dict[str, object] = json.loads((out / "metrics.json").read_text())
    return metrics


@pytest.mark.fullstack
@pytest.mark.slow
@pytest.mark.timeout(420)
def test_fc6_team_takes_off_and_reaches_ready_with_sih_estimate_noise(tmp_path: Path) -> None:
    text = (ROOT / "mission" / "fc6_straight.toml").read_text().replace("../vehicles", str(ROOT / "vehicles"))
    mission = tmp_path / "fc6_sih.toml"
    mission.write_text(text + '\n[world]\nnoise = "sih"\n')
    out = tmp_path / "out"
    m = _fly(mission, out, "--duration", "4")
    assert m["target_t0_sim_s"] is not None and m["cameras"] == 6
    assert all(code == 0 for code in m["exit_codes"].values()), m["exit_codes"]  # type: ignore[attr-defined]
    logs = "".join(p.read_text() for p in sorted((out / "logs").glob("agent_*.log")))
    assert logs.count("OFFBOARD -> READY") == 6 and logs.count("READY -> FORMATION") == 6
    sitl = (out / "logs" / "sitl.log").read_text()
    assert "non-finite" not in sitl


@pytest.mark.fullstack
@pytest.mark.slow
@pytest.mark.timeout(420)
def test_fc6_keeps_the_formation_in_wind_with_5_percent_loss(tmp_path: Path) -> None:
    m = _fly(ROOT / "mission" / "world" / "fc6_straight_windy.toml", tmp_path / "windy")
    converge = m["time_to_converge_s"]
    assert isinstance(converge, list) and all(t is not None and t < 20 for t in converge), m
    final = m["final_goal_error_m"]
    assert isinstance(final, list) and max(final) < m["converge_m"], final  # type: ignore[operator]
    assert m["collisions"] == [] and m["min_separation_m"] > m["safety_distance_m"]  # type: ignore[operator]
    views = m["mean_vertices_in_view"]
    assert isinstance(views, list) and sum(views) / 6 >= 4.5, views
