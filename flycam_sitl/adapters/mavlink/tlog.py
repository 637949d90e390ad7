"""Telemetry logs (.tlog): every frame prefixed by a big-endian uint64 wall-clock timestamp in microseconds.

This is the format MAVProxy writes and pymavlink's ``mavlogdump.py`` / ``mavutil.mavlink_connection(path)`` read.
"""

from __future__ import annotations

import struct
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

_TS = struct.Struct(">Q")


def split_frames(data: bytes) -> list[bytes]:
    """Split a datagram of concatenated MAVLink 2/1 frames (our own output) into frames."""
    out = []
    i, n = 0, len(data)
    while i < n:
        magic = data[i]
        if magic == mavlink.PROTOCOL_MARKER_V2 and i + 3 <= n:
            ln = 12 + data[i + 1] + (13 if data[i + 2] & mavlink.MAVLINK_IFLAG_SIGNED else 0)
        elif magic == mavlink.PROTOCOL_MARKER_V1 and i + 2 <= n:
            ln = 8 + data[i + 1]
        else:
            break
        out.append(data[i : i + ln])
        i += ln
    return out


class TlogWriter:
    def __init__(self, path: str | Path, append: bool = False) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "ab" if append else "wb", buffering=1 << 16)  # noqa: SIM115 - closed by close()
        self.frames = 0

    def write_frames(self, data: bytes | bytearray) -> None:
        if self._f.closed:
            return
        ts = _TS.pack(int(time.time() * 1e6))
        frames = split_frames(bytes(data))
        self._f.write(b"".join(ts + f for f in frames))
        self.frames += len(frames)

    def flush(self) -> None:
        if not self._f.closed:
            self._f.flush()

    def erase(self) -> None:
        """Empty the file (LOG_ERASE); recording goes on from its start."""
        if not self._f.closed:
            self._f.flush()
            self._f.seek(0)
            self._f.truncate()
            self.frames = 0

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()
