"""One clock and one frame for the team, full stack (``fly``: SITL, target, 6 agents over Zenoh; issue 23):

- vehicles whose boot clocks start a seeded 0..0.5 s apart (mission/world/fc6_straight_clocks.toml): the agents
  and the target stamp on the UTC of the vehicles' SYSTEM_TIME, and the formation is reached to 1 cm;
- ``--realism px4`` (clock offsets and drift, home altitude errors, sih estimate noise, wall-time failsafes, PX4's
  parameter lag; the agents find their origins from HOME_POSITION): every camera's goal error over the last 5 s is
  within the estimate noise floor, the same mission with the sih noise alone.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: the realism run may exceed the noise-only run's worst camera by this factor (two seeded runs of one noise: the
#: agents' timing under load differs from run to run)
FLOOR_MARGIN = 1.3


def _fly(mission: Path, out: Path, *extra: str) -> dict[str, Any]:
    proc = subprocess.run([sys.executable, "-m", "flycam_sitl", "fly", str(mission), "--out", str(out), "--quiet",
                           "--speed", "2", "--startup-timeout", "300", *extra], capture_output=True, text=True,
                          timeout=800)  # fmt: skip
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    metrics: dict[str, Any] = json.loads((out / "metrics.json").read_text())
    return metrics


@pytest.mark.fullstack
@pytest.mark.slow
@pytest.mark.timeout(900)
def test_fc6_with_boot_clocks_half_a_second_apart_reaches_the_formation(tmp_path: Path) -> None:
    out = tmp_path / "clocks"
    m = _fly(ROOT / "mission" / "world" / "fc6_straight_clocks.toml", out)
    assert m["world"]["clock_offset_s"] == 0.5
    final = m["final_goal_error_m"]
    assert max(final) < 0.01, final  # every camera within 1 cm at the end
    assert m["collisions"] == [], m["collisions"]
    logs = "".join(p.read_text() for p in sorted((out / "logs").glob("agent_*.log")))
    assert logs.count("team clock = UTC from SYSTEM_TIME") == 6
    assert "team clock" in (out / "logs" / "target.log").read_text()


@pytest.mark.fullstack
@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_fc6_realism_px4_holds_the_formation_within_the_estimate_noise_floor(tmp_path: Path) -> None:
    text = (ROOT / "mission" / "fc6_straight.toml").read_text().replace("../vehicles", str(ROOT / "vehicles"))
    noise_only = tmp_path / "fc6_sih.toml"
    noise_only.write_text(text + '\n[world]\nnoise = "sih"\n')
    floor = _fly(noise_only, tmp_path / "sih", "--origin", "home")["goal_error_last5_m"]
    m = _fly(ROOT / "mission" / "fc6_straight.toml", tmp_path / "px4", "--realism", "px4")
    assert m["world"]["clock_offset_s"] > 0 and m["world"]["home_alt_bias_m"] > 0 and m["origin"] == "home"
    last5 = m["goal_error_last5_m"]
    assert max(last5) <= FLOOR_MARGIN * max(floor), (last5, floor)
    assert m["collisions"] == [], m["collisions"]
    logs = "".join(p.read_text() for p in sorted((tmp_path / "px4" / "logs").glob("agent_*.log")))
    assert logs.count("off the team's ground") == 6  # every home altitude error measured and removed
