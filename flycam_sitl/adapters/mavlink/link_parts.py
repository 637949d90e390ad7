"""What a link (adapters/mavlink/link.py) counts, whom it hands its hot frames, and the types of its callbacks."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.batch_decode import Frame

if TYPE_CHECKING:
    from flycam_sitl.adapters.mavlink.link import Link

Address = tuple[str, int]
Handler = Callable[[mavlink.MAVLink_message], None]


class FastSink(Protocol):
    """Takes the datagrams of hot frames (batch_decode.split_frames) and applies them at its ``flush``."""

    def take(self, link: Link, data: bytes, frames: list[Frame], handle: Handler) -> None: ...

    def flush(self) -> None: ...


@dataclass
class LinkStats:
    datagrams_in: int = 0
    frames_in: int = 0
    bad_frames: int = 0
    bad_signature: int = 0
    frames_out: int = 0
    datagrams_out: int = 0
    send_errors: int = 0
    per_msg_out: dict[int, int] = field(default_factory=dict)
