"""Addresses of a test fleet: free loopback ports and where vehicle i lives (system id, ports, MAVLink network).

This module is the kit's only copy of the fleet's addressing rule; today's rule is PX4 SITL's (sysid i + 1, ports
base + i, one MAVLink network). When the fleet's rule changes, ``sysid``, ``port_offset``, ``block`` and
``fleet_ports`` change here and nowhere else in the kit.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from flycam_sitl.adapters.ports import free_udp_block


def sysid(index: int, sysid_base: int = 1) -> int:
    """MAVLink system id of vehicle ``index`` (0-based) of a fleet started by the kit."""
    if index < 0:
        raise IndexError(f"vehicle index must be >= 0, got {index}")
    return sysid_base + index


def port_offset(index: int) -> int:
    """Offset of vehicle ``index``'s ports from each port base."""
    return index


def block(index: int) -> int:
    """MAVLink network (GCS port offset) of vehicle ``index``."""
    return 0


@dataclass(frozen=True)
class FleetPorts:
    """The four port bases of a fleet (FleetConfig / ``flycam-sitl sitl`` options of the same names)."""

    base_port: int  # vehicle i's API link sends to base_port + p(i) (a client listens there)
    api_local_base: int  # vehicle i's API link binds api_local_base + p(i)
    gcs_local_base: int  # vehicle i's GCS link binds gcs_local_base + p(i)
    gcs_port: int  # the GCS links of vehicles of block b send to gcs_port + b (a ground station listens there)

    def as_dict(self) -> dict[str, int]:
        return asdict(self)

    def cli_args(self) -> list[str]:
        """The ``flycam-sitl sitl`` options for these ports."""
        return [f"--{k.replace('_', '-')}={v}" for k, v in self.as_dict().items()]

    def api_port(self, index: int) -> int:
        return self.base_port + port_offset(index)

    def api_local_port(self, index: int) -> int:
        return self.api_local_base + port_offset(index)

    def gcs_local_port(self, index: int) -> int:
        return self.gcs_local_base + port_offset(index)

    def gcs_port_of(self, index: int) -> int:
        return self.gcs_port + block(index)


def fleet_ports(n: int) -> FleetPorts:
    """Ports for a fleet of ``n`` vehicles, every one free on 127.0.0.1 right now (one block of 3 n + 1)."""
    if n < 1:
        raise ValueError(f"a fleet needs at least one vehicle, got {n}")
    blk = free_udp_block(3 * n + 1)
    return FleetPorts(base_port=blk, api_local_base=blk + n, gcs_local_base=blk + 2 * n, gcs_port=blk + 3 * n)
