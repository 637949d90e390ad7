"""Formation agents and the target of a test as child processes (``flycam-sitl agent`` / ``flycam-sitl target``),
wired to a kit fleet and router.

    with AgentProcess(fleet, 0, "mission/fc6_straight.toml", router) as agent:
        agent.wait_output("take-off complete", 60)
"""

from __future__ import annotations

import tempfile
from collections.abc import Sequence
from pathlib import Path

from flycam_sitl.testing.bus import ZenohRouter
from flycam_sitl.testing.fleet import SitlFleet
from flycam_sitl.testing.process import ManagedProcess, cli_command


def _log_path(log_dir: str | Path | None, name: str) -> Path:
    return Path(log_dir or tempfile.mkdtemp(prefix="flycam_kit_")) / f"{name}.log"


class AgentProcess(ManagedProcess):
    """``flycam-sitl agent`` for camera ``index`` flying vehicle ``index`` of ``fleet`` (its API link, its sysid),
    on ``router``'s bus under the fleet name ``fleet_name`` (default: the mission's). ``extra_args`` are more agent
    options (``--duration 20``, ``--takeoff-alt 5`` ...)."""

    def __init__(self, fleet: SitlFleet, index: int, mission: str | Path, router: ZenohRouter, *,
                 fleet_name: str | None = None, extra_args: Sequence[str] = (),
                 log_dir: str | Path | None = None) -> None:  # fmt: skip
        argv = ["agent", "--id", str(index), "--mavlink", f"udpin:127.0.0.1:{fleet.api_port(index)}",
                "--sysid", str(fleet.sysid(index)), "--mission", str(mission),
                "--zenoh", str(router.client_config_file)]  # fmt: skip
        if fleet_name is not None:
            argv += ["--fleet", fleet_name]
        super().__init__(cli_command([*argv, *extra_args]), f"agent {index}", _log_path(log_dir, f"agent{index}"))
        self.index = index


class TargetProcess(ManagedProcess):
    """``flycam-sitl target`` publishing the mission's target on ``router``'s bus, on the clock of ``fleet``'s
    vehicle 0 (its GCS link), starting once ``wait_agents`` agents are present (None: at once)."""

    def __init__(self, fleet: SitlFleet, mission: str | Path, router: ZenohRouter, *, wait_agents: int | None = None,
                 fleet_name: str | None = None, extra_args: Sequence[str] = (),
                 log_dir: str | Path | None = None) -> None:  # fmt: skip
        argv = ["target", "--mission", str(mission), "--zenoh", str(router.client_config_file),
                "--clock", f"mavlink:udpout:127.0.0.1:{fleet.gcs_local_port(0)}"]  # fmt: skip
        if wait_agents is not None:
            argv += ["--wait-agents", str(wait_agents)]
        if fleet_name is not None:
            argv += ["--fleet", fleet_name]
        super().__init__(cli_command([*argv, *extra_args]), "target", _log_path(log_dir, "target"))
