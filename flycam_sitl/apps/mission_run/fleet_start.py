"""fly's SITL fleet start: the fleet process on free ports, started again on a new search when a port of its plan
was taken before it bound it (adapters/ports.py: the search and the bind are not atomic), and its failure told in
the fleet's own words (the last lines of logs/sitl.log)."""

from __future__ import annotations

import dataclasses
import random
from collections.abc import Callable
from pathlib import Path
from typing import IO, TYPE_CHECKING

from flycam_sitl.adapters.ports import free_address_plan
from flycam_sitl.apps.mission_run.children import log_tail

if TYPE_CHECKING:
    from flycam_sitl.apps.sitl import FleetConfig, FleetProcess

SITL_ERROR_LINES = 3  # lines of logs/sitl.log quoted when the fleet does not start
PORT_ATTEMPTS = 3  # fleet starts, each on a new port search, when a port was taken before the fleet bound it


class PortsTaken(RuntimeError):
    """The fleet exited at start because a port of its plan was taken after the search (another process)."""


def on_free_ports(cfg: FleetConfig, rng: random.Random) -> FleetConfig:
    """``cfg`` with the four port bases of a fresh search (every port of the addressing rule free and leased)."""
    plan = free_address_plan(cfg.vehicles, rng)
    return dataclasses.replace(cfg, base_port=plan.base_port, gcs_port=plan.gcs_port, sysid_base=plan.sysid_base,
                               api_local_base=plan.api_local_base, gcs_local_base=plan.gcs_local_base)  # fmt: skip


def start_fleet(fleet: FleetProcess, log: Path, last: bool = True) -> None:
    """Start the SITL fleet; if it exits before it is ready, fail with its own error (the last lines of its stderr,
    ``log``), or, unless this is the ``last`` attempt, raise PortsTaken if a port of its plan was taken; if it is
    not ready in time, say so."""
    from flycam_sitl.apps.sitl.process import FleetStartError

    try:
        fleet.start()
    except FleetStartError as exc:
        if exc.exit_code is None:  # killed after the timeout: its stderr says nothing of why
            said = f"not ready within {exc.timeout:g} s"
        else:
            said = log_tail(log, SITL_ERROR_LINES) or f"exited with code {exc.exit_code}"
            if not last and "Address already in use" in said:
                raise PortsTaken(said) from exc
        raise RuntimeError(f"the SITL fleet did not start: {said}; see {log}") from exc


def start_on_free_ports(cfg: FleetConfig, rng: random.Random, timeout: float, sitl_log: IO[bytes], log: Path,
                        keep: Callable[[FleetProcess], None]) -> tuple[FleetProcess, FleetConfig]:  # fmt: skip
    """Start a fleet of ``cfg`` (its stderr into ``sitl_log``, the file ``log``), up to PORT_ATTEMPTS times on new
    ports while a port of its plan was taken; ``keep`` gets every fleet process before it starts (so that a stop
    at any instant stops it). Returns the running fleet and the configuration it runs."""
    from flycam_sitl.apps.sitl import FleetProcess

    for attempt in range(1, PORT_ATTEMPTS + 1):
        fleet = FleetProcess(cfg, ready_timeout=timeout, stderr=sitl_log.fileno())
        keep(fleet)
        try:
            start_fleet(fleet, log, last=attempt == PORT_ATTEMPTS)
            return fleet, cfg
        except PortsTaken:
            fleet.stop()
            sitl_log.write(b"fly: a port was taken before the fleet bound it; starting on new ports\n")
            sitl_log.flush()
            cfg = on_free_ports(cfg, rng)
    raise AssertionError("unreachable: the last attempt raises")
