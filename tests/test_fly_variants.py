"""``fly``'s options that change how the stack is split or secured, in one FC-6 straight flight at speed 2 (one
flight, each option's own facts asserted; the default split is tests/test_fly_fc6.py's flight):

- ``--agent-hosts 2``: the six agents in two multi-agent hosts, exactly like one process per agent;
- ``--sitl-processes 2`` (issue 12 §2): the fleet in two worker processes, the same outcome and one tlog per vehicle;
- ``--signing-key FILE`` (issue 11, section 2): every vehicle link, agent and the target's clock link signed, and
  still the formation (the unit and client sides of signing are in tests/test_signing_fly.py)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "mission" / "fc6_straight.toml"


@pytest.mark.fullstack
@pytest.mark.slow
@pytest.mark.timeout(240)
def test_fly_fc6_in_two_agent_hosts_over_two_sitl_processes_signed(tmp_path: Path) -> None:
    key = tmp_path / "key.txt"
    key.write_text("flycam signing test passphrase\n")
    out = tmp_path / "fc6"
    proc = subprocess.run([sys.executable, "-m", "flycam_sitl", "fly", str(MISSION), "--out", str(out), "--speed", "2",
                           "--quiet", "--agent-hosts", "2", "--sitl-processes", "2", "--signing-key", str(key)],
                          capture_output=True, text=True, timeout=220)  # fmt: skip
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    m = json.loads((out / "metrics.json").read_text())
    # the formation, as with one process per agent and one SITL process
    why = {k: m[k] for k in ("time_to_formation_s", "final_goal_error_m", "real_time_factor", "losses")}
    assert m["formation_reached"] and m["losses"] == [], why
    assert all(t is not None and 0 < t < 20 for t in m["time_to_formation_s"])
    assert all(e < m["epsilon_m"] for e in m["final_goal_error_m"])
    assert m["collisions"] == [] and m["min_separation_m"] > m["safety_distance_m"]
    assert min(m["mean_vertices_in_view"]) >= 3.0
    # two agent hosts
    assert m["exit_codes"] == {"target": 0, "agents0-2": 0, "agents3-5": 0, "router": 0}, m["exit_codes"]
    assert (out / "logs" / "agents_0-2.log").is_file() and (out / "logs" / "agents_3-5.log").is_file()
    log = (out / "logs" / "agents_0-2.log").read_text()
    assert "host: 3 agents [0, 1, 2] on one zenoh session" in log
    # two SITL processes: one tlog per vehicle all the same
    assert sorted(p.name for p in (out / "tlogs").iterdir()) == [f"vehicle_{i:03d}.tlog" for i in range(1, 7)]
    # signed
    assert m["signed"] is True
    assert m["signature_rejected_frames"] == 0  # every agent and the target signed every frame
    agents = json.dumps(sorted((out / "agents").iterdir())[0].read_text())
    assert "signing_key" in agents
