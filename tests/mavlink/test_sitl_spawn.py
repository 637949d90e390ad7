"""Vehicles can start anywhere on the ground (the fly mission's random initialisation), not only in a row."""

from __future__ import annotations

import time

import numpy as np
import pytest
from proc_helpers import PATIENCE, cli_in_process

from flycam_sitl.apps.sitl import FleetConfig


def test_vehicles_stand_on_their_spawn_points(make_fleet) -> None:  # type: ignore[no-untyped-def]
    points = ((5.0, -3.0), (-7.5, 12.25), (0.0, 0.0))
    fleet, gcs, _ports = make_fleet(3, spawn=points)
    gcs.wait_heartbeat(3)
    _t, state = fleet.snapshot()
    for i, (north, east) in enumerate(points):
        assert state.x[i] == pytest.approx([north, east, 0.0], abs=1e-9)
        # each vehicle's own LOCAL_NED frame starts at its spawn point, as every PX4 instance has its own origin
        lp = gcs.wait(lambda i=i: gcs.get(i + 1, "LOCAL_POSITION_NED"), what="LOCAL_POSITION_NED")
        assert abs(lp.x) < 1e-3 and abs(lp.y) < 1e-3
    assert state.landed.all()


@pytest.mark.parametrize(
    ("spawn", "reason"),
    [(((0.0, 0.0),), "need 2 points"), (((0.0, 0.0), (0.1, 0.2)), "closer than 0.5 m"),
     (((0.0, float("nan")), (5.0, 5.0)), "finite")],
)
def test_bad_spawn_is_refused(spawn, reason: str) -> None:  # type: ignore[no-untyped-def]
    problems = FleetConfig(vehicles=2, spawn=spawn).validate()
    assert any(reason in p for p in problems), problems


def test_fleet_process_passes_negative_spawn_points() -> None:
    from flycam_sitl.adapters.ports import free_udp_block
    from flycam_sitl.apps.sitl import FleetProcess

    n = 2
    blk = free_udp_block(3 * n + 1)
    points = ((-4.5, -1.0), (-2.0, 6.0))  # a leading "-" must not read as an option
    cfg = FleetConfig(vehicles=n, base_port=blk, api_local_base=blk + n, gcs_local_base=blk + 2 * n,
                      gcs_port=blk + 3 * n, spawn=points)
    with FleetProcess(cfg) as proc:
        deadline = time.monotonic() + PATIENCE * 20.0
        t, rows, spawn = proc.truth()
        while t <= 0.0 and time.monotonic() < deadline:  # the first frame has not been written yet
            time.sleep(0.05)
            t, rows, spawn = proc.truth()
    np.testing.assert_allclose(spawn[:, :2], points)
    np.testing.assert_allclose(rows[:, 0:2], points, atol=1e-9)


def test_cli_rejects_a_malformed_spawn_list() -> None:
    proc = cli_in_process("sitl", "--vehicles", "2", "--spawn", "1,2;x,3")
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "--spawn" in proc.stderr
