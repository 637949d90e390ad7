"""Addresses of a test fleet: free loopback port blocks and the MAVLink system id of each vehicle."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from flycam_sitl.adapters.ports import free_udp_block


def sysid(index: int) -> int:
    """MAVLink system id of vehicle ``index`` (0-based) of a fleet started by the kit.

    The one place the kit knows the fleet's addressing rule (today: ``index + 1``, as PX4 SITL instances)."""
    if index < 0:
        raise IndexError(f"vehicle index must be >= 0, got {index}")
    return index + 1


@dataclass(frozen=True)
class FleetPorts:
    """The four port bases of a fleet (FleetConfig / ``flycam-sitl sitl`` options of the same names)."""

    base_port: int  # vehicle i's API link sends to base_port + i (a client listens there)
    api_local_base: int  # vehicle i's API link binds api_local_base + i
    gcs_local_base: int  # vehicle i's GCS link binds gcs_local_base + i
    gcs_port: int  # every vehicle's GCS link sends here (a ground station listens there)

    def as_dict(self) -> dict[str, int]:
        """``FleetConfig(**ports.as_dict())``."""
        return asdict(self)

    def cli_args(self) -> list[str]:
        """The ``flycam-sitl sitl`` options for these ports."""
        return [f"--{k.replace('_', '-')}={v}" for k, v in self.as_dict().items()]


def fleet_ports(n: int) -> FleetPorts:
    """Distinct ports for a fleet of ``n`` vehicles, free on 127.0.0.1 right now (one block of 3 n + 1)."""
    if n < 1:
        raise ValueError(f"a fleet needs at least one vehicle, got {n}")
    blk = free_udp_block(3 * n + 1)
    return FleetPorts(base_port=blk, api_local_base=blk + n, gcs_local_base=blk + 2 * n, gcs_port=blk + 3 * n)
