"""Port leases (adapters/ports.py): a port a search returned is not returned by another search, in this process or
another, until its lease expires; without a usable lease directory the search still works. And `fly`'s fleet
start tells "a port of the plan was taken" from any other start failure."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flycam_sitl.adapters import ports
from flycam_sitl.adapters.mavlink.addressing import ports_of
from flycam_sitl.adapters.ports import LEASE_S, free_address_plan, free_udp_block

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def lease_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    d = tmp_path / "leases"
    monkeypatch.setattr(ports, "lease_dir", lambda: d)
    return d


def _plan_ports(n: int) -> set[int]:
    return {p for p, _ in ports_of(n, free_address_plan(n))}


def test_searches_that_did_not_bind_yet_get_disjoint_ports(lease_dir: Path) -> None:
    """Nothing binds between the searches: without leases each would be free to return the other's ports."""
    seen: set[int] = set()
    for n in (1, 6, 6, 40, 1, 12):
        got = _plan_ports(n)
        assert not got & seen
        seen |= got
    block = free_udp_block(30)
    assert not set(range(block, block + 30)) & seen
    leases = sorted(lease_dir.glob("*.lease"))
    assert len(leases) == 7
    leased = {int(w) for f in leases for w in f.read_text().split()}
    assert leased == seen | set(range(block, block + 30))


def test_an_expired_lease_frees_its_ports_and_is_removed(lease_dir: Path) -> None:
    free_address_plan(3)
    (old,) = lease_dir.glob("*.lease")
    held = {int(w) for w in old.read_text().split()}
    stamp = time.time() - LEASE_S - 1.0
    os.utime(old, (stamp, stamp))
    with ports._leases() as (taken, _lease):
        assert not taken & held
    assert not old.exists()


def test_searches_go_on_without_a_usable_lease_directory(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    monkeypatch.setattr(ports, "lease_dir", lambda: blocker / "leases")
    plan = free_address_plan(6)
    assert all(0 < p < 65536 for p, _ in ports_of(6, plan))
    assert free_udp_block(4) > 0


def test_two_processes_searching_at_once_get_disjoint_ports(tmp_path: Path) -> None:
    """The lock is machine-wide: two interpreters (a shared temporary directory) each search 40 plans at once."""
    script = ("import sys\nfrom flycam_sitl.adapters.ports import free_address_plan\n"
              "from flycam_sitl.adapters.mavlink.addressing import ports_of\n"
              "for _ in range(40):\n    plan = free_address_plan(6)\n"
              "    print(' '.join(str(p) for p, _ in ports_of(6, plan)), flush=True)\n")  # fmt: skip
    env = {**os.environ, "TMPDIR": str(tmp_path), "PYTHONPATH": str(ROOT)}
    procs = [subprocess.Popen([sys.executable, "-c", script], env=env, stdout=subprocess.PIPE, text=True)
             for _ in range(2)]  # fmt: skip
    outs = [p.communicate(timeout=600)[0] for p in procs]
    assert [p.returncode for p in procs] == [0, 0]
    sets = [{int(w) for w in out.split()} for out in outs]
    assert all(len(s) == 40 * 19 for s in sets)  # 6 vehicles: 3 ports each and one GCS port, 40 plans, no repeat
    assert not sets[0] & sets[1]
    assert len(list((tmp_path / "flycam-sitl-ports").glob("*.lease"))) == 80


@pytest.mark.slow
def test_fly_starts_again_only_when_a_port_of_its_plan_was_taken(tmp_path: Path) -> None:
    """A real fleet process whose API socket's port is held by another socket exits with "Address already in use":
    fly's start raises PortsTaken (a new search follows) but on its last attempt the error with the log's lines."""
    from flycam_sitl.apps.mission_run.fleet_start import PortsTaken, start_fleet
    from flycam_sitl.apps.sitl import FleetConfig, FleetProcess
    from flycam_sitl.testing.ports import fleet_ports

    fp = fleet_ports(1)
    cfg = FleetConfig(vehicles=1, **fp.as_dict())
    log = tmp_path / "sitl.log"
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as held:
        held.bind(("127.0.0.1", cfg.address(0).api_local))
        for last, raised in ((False, PortsTaken), (True, RuntimeError)):
            with open(log, "wb") as fh:
                fleet = FleetProcess(cfg, ready_timeout=600, stderr=fh.fileno())
                try:
                    with pytest.raises(RuntimeError) as err:
                        start_fleet(fleet, log, last=last)
                finally:
                    fleet.stop()
            assert type(err.value) is raised
            assert "Address already in use" in str(err.value)


def test_a_search_that_finds_no_unleased_set_takes_free_ports(lease_dir: Path) -> None:
    """Leases are hints: with every port of the search range leased, the search still returns free ports (and the
    fleet's start retries if one was about to be bound by another)."""
    lease_dir.mkdir()
    (lease_dir / "everything.lease").write_text(" ".join(str(p) for p in range(20000, 60000)))
    plan = free_address_plan(6)
    assert all(20000 <= p < 60000 for p, _ in ports_of(6, plan))
    assert 20000 <= free_udp_block(5) < 60000
