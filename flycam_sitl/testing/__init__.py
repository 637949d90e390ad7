"""Test kit for companion code flown against flycam-sitl: a SITL fleet, a mock ground station, a Zenoh router and
agent/target processes, as context managers (any test runner) and as pytest fixtures (:mod:`.plugin`, registered
through the ``pytest11`` entry point). docs/testing.md.

    from flycam_sitl.testing import GroundStation, SitlFleet
    with SitlFleet(vehicles=1, speed=2.0) as fleet, GroundStation(fleet.gcs_port) as gcs:
        gcs.wait_heartbeat(fleet.sysid(0))

Names are imported on first use (this package is imported by pytest for every run of an installed flycam-sitl).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from flycam_sitl.testing.agents import AgentProcess, TargetProcess
    from flycam_sitl.testing.bus import ZenohRouter
    from flycam_sitl.testing.fleet import SitlFleet, TruthSnapshot
    from flycam_sitl.testing.gcs import GroundStation
    from flycam_sitl.testing.ports import FleetPorts, fleet_ports, sysid
    from flycam_sitl.testing.process import ManagedProcess
    from flycam_sitl.testing.waiting import CommandRefused, WaitTimeout

_WHERE = {
    "AgentProcess": "agents", "TargetProcess": "agents", "ZenohRouter": "bus", "SitlFleet": "fleet",
    "TruthSnapshot": "fleet", "GroundStation": "gcs", "FleetPorts": "ports", "fleet_ports": "ports", "sysid": "ports",
    "ManagedProcess": "process", "CommandRefused": "waiting", "WaitTimeout": "waiting",
}  # fmt: skip

__all__ = ["AgentProcess", "CommandRefused", "FleetPorts", "GroundStation", "ManagedProcess", "SitlFleet",
           "TargetProcess", "TruthSnapshot", "WaitTimeout", "ZenohRouter", "fleet_ports", "sysid"]  # fmt: skip


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{module}"), name)
