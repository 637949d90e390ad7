"""Link test helpers: a VehicleLink with a plain UDP socket as its 'vehicle' (agent-side tests that look at what is
sent), and pymavlink's own decode to compare batched/fast decoders with."""

from __future__ import annotations

import math
import socket
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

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


def pymavlink_decode(data: bytes) -> list[Any]:
    """What pymavlink itself makes of a datagram (robust parsing: damaged frames skipped)."""
    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True
    return mav.parse_buffer(data) or []


def same_values(a: Any, b: Any) -> bool:
    """Equal field values, floats bit for bit in sign and NaN-ness, lists element by element."""
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or (a == b and math.copysign(1, a) == math.copysign(1, b))
    if isinstance(a, list):
        return isinstance(b, list) and len(a) == len(b) and all(same_values(x, y) for x, y in zip(a, b, strict=True))
    return type(a) is type(b) and a == b
