"""``fly``'s traffic bridge (apps/traffic/bridge.py): every GCS link of the fleet, on a thread, for a block."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any

from flycam_sitl.adapters.mavlink.addressing import blocks
from flycam_sitl.adapters.mavlink.client.gcs_links import GcsLinks
from flycam_sitl.apps.traffic.bridge import BridgeThread, TrafficBridge

if TYPE_CHECKING:
    from flycam_sitl.apps.sitl.config import FleetConfig


@contextmanager
def fleet_traffic(z: Any, cfg: FleetConfig, fleet_name: str, cameras: int, rho: float,
                  signing_key: bytes | None) -> Iterator[TrafficBridge]:  # fmt: skip
    """The bridge on the GCS ports of the fleet ``cfg`` (every vehicle's GCS socket greeted from the start, so that
    a link already answering another client, as vehicle 0's answers the target's clock, sends to it too)."""
    with GcsLinks([cfg.gcs_port + b for b in range(blocks(cameras))], cfg.home, signing_key=signing_key) as links:
        for i in range(cameras):
            a = cfg.address(i)
            links.expect(a.block, a.sysid, ("127.0.0.1", a.gcs_local))
        bridge = TrafficBridge(z, fleet_name, cameras, links, rho, cfg.sysid_base)
        with BridgeThread(bridge):
            yield bridge
