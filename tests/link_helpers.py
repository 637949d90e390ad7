"""A VehicleLink with a plain UDP socket as its 'vehicle', for agent-side tests that look at what is sent."""

from __future__ import annotations

import socket
from collections.abc import Iterator
from contextlib import contextmanager

from flycam_sitl.adapters.mavlink.client.link import VehicleLink


@contextmanager
def peer_link() -> Iterator[tuple[VehicleLink, socket.socket]]:
    """A VehicleLink talking to a plain UDP socket on loopback (the 'vehicle' that records what it gets)."""
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(5.0)
    link = VehicleLink(f"udpout:127.0.0.1:{rx.getsockname()[1]}")
    link.sysid, link.compid = 1, 1
    try:
        yield link, rx
    finally:
        link.close()
        rx.close()


