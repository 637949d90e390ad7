"""A campaign through a Dask cluster of two worker *processes* gives the summary local workers give.

The cluster is a LocalCluster on tcp/127.0.0.1 (nanny-managed worker processes, as ``dask-worker`` starts them on
other machines; docs/reproduction.md "Campaigns past one machine"); the campaign reaches it only through its
scheduler address, like ``flycam-sitl campaign --scheduler tcp://HOST:8786``.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import pytest

from flycam_sitl.adapters.config.mission import Mission, load_mission
from flycam_sitl.apps.campaign.runner import plan, run_campaign
from flycam_sitl.apps.campaign.stats import load_stats, mission_summary
from flycam_sitl.apps.campaign.store import read_meta

distributed = pytest.importorskip("distributed")

ROOT = Path(__file__).resolve().parent.parent
RUNS = 3
CHUNK_RUNS = 1


def _mission(name: str, duration: float) -> Mission:
    return dataclasses.replace(load_mission(ROOT / "mission" / f"{name}.toml"), duration_s=duration)


def _configs(out: Path) -> list[dict[str, Any]]:
    """summary.json's "configs" (what `flycam-sitl report` computes, without drawing the figures), less the
    compute time of each mission: where and how fast the chunks ran, not what they computed."""
    configs = [mission_summary(load_stats(out, info["mission"]), info) for info in read_meta(out)["missions"]]
    for c in configs:
        assert c.pop("wall_s") > 0
    return configs


def _executed(dask_worker: Any) -> int:
    return int(dask_worker.state.executed_count)


@pytest.mark.slow
def test_two_worker_processes_give_the_local_summary(tmp_path: Path) -> None:
    missions = [_mission("fc6_straight", 1.0), _mission("fc8_sinusoid", 1.0)]
    tasks = len(plan(missions, RUNS, None, CHUNK_RUNS))
    local_meta = run_campaign(missions, RUNS, tmp_path / "local", workers=2, chunk_runs=CHUNK_RUNS)

    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, protocol="tcp",
                                  host="127.0.0.1", dashboard_address=None) as cluster:  # fmt: skip
        address = cluster.scheduler_address
        meta = run_campaign(missions, RUNS, tmp_path / "dask", chunk_runs=CHUNK_RUNS, scheduler=address)
        with distributed.Client(address, timeout="20s") as client:
            pids = client.run(os.getpid)
            executed = client.run(_executed)

    # the work ran in two separate worker processes, neither of them this one, and both took chunks
    assert len(pids) == 2 and len(set(pids.values())) == 2 and os.getpid() not in pids.values()
    assert sum(executed.values()) == tasks == 2 * RUNS
    assert all(n > 0 for n in executed.values()), executed
    assert address.startswith("tcp://127.0.0.1:") and meta["scheduler"] == address
    assert read_meta(tmp_path / "dask")["scheduler"] == address and local_meta["scheduler"] is None
    assert meta["vehicle_steps"] == local_meta["vehicle_steps"] == RUNS * (6 + 8) * missions[0].steps * 20

    # the same numbers, to the last bit, from every statistic of the summary
    remote, local = _configs(tmp_path / "dask"), _configs(tmp_path / "local")
    assert remote == local
    assert [(c["mission"], c["runs"], c["cameras"]) for c in remote] == [("fc6_straight", RUNS, 6),
                                                                          ("fc8_sinusoid", RUNS, 8)]
    assert all(c["min_separation_m"] > 0 for c in remote)


@pytest.mark.parametrize("address", ["tcp://127.0.0.1:1", "tcp://127.0.0.1:notaport"])
def test_unreachable_scheduler_is_one_line_error(tmp_path: Path, address: str) -> None:
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "flycam_sitl", "campaign", str(ROOT / "mission" / "fc6_straight.toml"),
                           "--runs", "1", "--quiet", "--scheduler", address, "--out", str(tmp_path / "c")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "cannot reach the Dask scheduler" in lines[0] and address in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr
