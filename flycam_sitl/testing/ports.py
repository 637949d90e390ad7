"""Addresses of a test fleet: free loopback ports and where vehicle i lives (system id, ports, MAVLink network).

The rule is the fleet's own (:mod:`flycam_sitl.adapters.mavlink.addressing`, docs/mavlink.md "Addresses"): blocks of
250 vehicles, each its own MAVLink network with its own GCS port (``gcs_port + block``), sysid ``sysid_base + i %
250``, ports ``base + p(i)`` with ``p(i) = 100 * (i // 10) + i % 10``. The kit reads it only through this module.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from flycam_sitl.adapters.mavlink import addressing
from flycam_sitl.adapters.ports import free_address_plan


def sysid(index: int, sysid_base: int = 1) -> int:
    """MAVLink system id of vehicle ``index`` (0-based) of a fleet started by the kit."""
    if index < 0:
        raise IndexError(f"vehicle index must be >= 0, got {index}")
    return addressing.sysid_of(index, sysid_base)


def port_offset(index: int) -> int:
    """Offset p(i) of vehicle ``index``'s ports from each port base."""
    return addressing.port_offset(index)


def block(index: int) -> int:
    """MAVLink network of vehicle ``index`` (its GCS link sends to gcs_port + block)."""
    return addressing.block_of(index)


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
    """Ports for a fleet of ``n`` vehicles under the rule, every one free on 127.0.0.1 right now."""
    if n < 1:
        raise ValueError(f"a fleet needs at least one vehicle, got {n}")
    plan = free_address_plan(n)
    return FleetPorts(base_port=plan.base_port, api_local_base=plan.api_local_base,
                      gcs_local_base=plan.gcs_local_base, gcs_port=plan.gcs_port)  # fmt: skip
