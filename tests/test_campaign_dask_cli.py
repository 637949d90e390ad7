"""The campaign on a real Dask cluster (issue 25, item 4): a ``dask scheduler`` process and a ``dask worker`` process
with two worker processes, started from the command line as docs/reproduction.md "Campaigns past one machine" says,
on 127.0.0.1; ``flycam-sitl campaign --scheduler`` submits to it from a third process. Same seed, the same
summary.json as one local process (less where and how fast it ran)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from proc_helpers import PATIENCE

distributed = pytest.importorskip("distributed")

ROOT = Path(__file__).resolve().parent.parent
#: keys of summary.json that say where and how fast the campaign ran, not what it computed
WHERE = ("wall_s", "vehicle_steps_per_s", "workers", "scheduler")


def _short(tmp_path: Path, name: str) -> Path:
    """mission/<name>.toml flown for 1 s (airframe path made absolute)."""
    text = (ROOT / "mission" / f"{name}.toml").read_text()
    text = text.replace("duration_s = 20.0", "duration_s = 1.0")
    text = text.replace('"../vehicles/lee2010.toml"', f'"{ROOT / "vehicles" / "lee2010.toml"}"')
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


def _what(summary: dict[str, Any]) -> dict[str, Any]:
    out = {k: v for k, v in summary.items() if k not in WHERE}
    out["configs"] = [{k: v for k, v in c.items() if k != "wall_s"} for c in summary["configs"]]
    return out


def _campaign(missions: list[Path], out: Path, *extra: str) -> dict[str, Any]:
    argv = [sys.executable, "-m", "flycam_sitl", "campaign", *map(str, missions), "--runs", "3", "--chunk-runs", "1",
            "--seed", "7", "--out", str(out), "--quiet", *extra]  # fmt: skip
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=PATIENCE * 600, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary: dict[str, Any] = json.loads((out / "summary.json").read_text())
    return summary


def _stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_a_scheduler_and_workers_in_other_processes_give_the_one_process_summary(tmp_path: Path) -> None:
    missions = [_short(tmp_path, "fc6_straight"), _short(tmp_path, "fc8_sinusoid")]
    local = _campaign(missions, tmp_path / "local")

    sched_file = tmp_path / "scheduler.json"
    logs = [open(tmp_path / f"{n}.log", "wb") for n in ("scheduler", "worker")]  # noqa: SIM115 - closed below
    scheduler = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                                  "--port", "0", "--no-dashboard", "--scheduler-file", str(sched_file)],
                                 stdout=logs[0], stderr=subprocess.STDOUT, cwd=ROOT)  # fmt: skip
    worker = None
    try:
        deadline = time.monotonic() + PATIENCE * 120
        while not sched_file.is_file() and time.monotonic() < deadline and scheduler.poll() is None:
            time.sleep(0.2)
        assert sched_file.is_file(), f"no scheduler file; scheduler log: {(tmp_path / 'scheduler.log').read_text()}"
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        worker = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address, "--nworkers", "2",
                                   "--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard",
                                   "--memory-limit", "2GiB"],
                                  stdout=logs[1], stderr=subprocess.STDOUT, cwd=ROOT)  # fmt: skip
        with distributed.Client(address, timeout="60s") as client:
            client.wait_for_workers(2, timeout=300)
        remote = _campaign(missions, tmp_path / "dask", "--scheduler", address)
        with distributed.Client(address, timeout="60s") as client:
            pids = client.run(os.getpid)
            executed = client.run(lambda dask_worker: int(dask_worker.state.executed_count))
    finally:
        for p in (worker, scheduler):
            if p is not None:
                _stop(p)
        for fh in logs:
            fh.close()

    # two worker processes, neither this one nor the scheduler, and both computed chunks (2 missions x 3 runs)
    assert len(set(pids.values())) == 2 and not {os.getpid(), scheduler.pid} & set(pids.values()), pids
    assert sum(executed.values()) == 6 and all(n > 0 for n in executed.values()), executed
    assert remote["scheduler"] == address and local["scheduler"] is None
    # the same numbers, to the last bit: every statistic, interval and claim of summary.json
    assert _what(remote) == _what(local)
    assert [c["runs"] for c in remote["configs"]] == [3, 3]
