"""Log download (LOG_REQUEST_LIST / LOG_ENTRY / LOG_REQUEST_DATA / LOG_DATA / LOG_REQUEST_END / LOG_ERASE), as
PX4's mavlink_log_handler answers it. The vehicle's one log (id 0) is its own tlog when ``--tlog`` is on (its size
and modification time); otherwise its in-memory flight log (apps/sitl/flight_log.py: encoded as a .tlog when
listed, that copy served until the next listing; time_utc its first record). With neither (``--flight-log 0``)
the list is empty, answered at once with one LOG_ENTRY (id 0, num_logs 0).

LOG_REQUEST_LIST(start, end): one LOG_ENTRY per log in [start, end], clamped to the last log (as PX4).
LOG_REQUEST_DATA(id, ofs, count): LOG_DATA of up to 90 bytes each from ofs, ``count`` bytes or to the end of the
file as it was when the request came; a chunk shorter than 90 bytes (count 0 at or past the end) ends it. The file
is read at the request (the tlog flushed first), and sent at most ``CHUNKS_PER_TICK`` chunks per 10 Hz tick so a
large log does not overflow the client's socket. A request for an id that is not there is answered with one
LOG_DATA of count 0 (PX4 ignores it; the client would wait for its timeout). LOG_REQUEST_END stops a download;
LOG_ERASE empties the log (it goes on recording).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.tlog import TlogWriter
from flycam_sitl.apps.sitl.capabilities.base import Capability, Router
from flycam_sitl.apps.sitl.flight_log import LogCopy

CHUNK = 90  # LOG_DATA payload bytes
CHUNKS_PER_TICK = 100  # per 10 Hz vehicle tick: 90 kB/s, about PX4 SIH's rate over UDP
MAX_BYTES = 1 << 28  # one request reads at most this much of the file


@dataclass
class Download:
    """A LOG_REQUEST_DATA being answered: the bytes read at the request, the next offset, the link."""

    log_id: int
    data: bytes
    ofs: int
    link_index: int
    sent: int = 0


class LogCapability(Capability):
    def register(self, router: Router) -> None:
        router.on_message(mavlink.MAVLINK_MSG_ID_LOG_REQUEST_LIST, self._list)
        router.on_message(mavlink.MAVLINK_MSG_ID_LOG_REQUEST_DATA, self._data)
        router.on_message(mavlink.MAVLINK_MSG_ID_LOG_REQUEST_END, self._end)
        router.on_message(mavlink.MAVLINK_MSG_ID_LOG_ERASE, self._erase)
        self._download: Download | None = None
        self._copy: LogCopy | None = None  # the flight log as last listed

    def _tlog(self) -> TlogWriter | None:
        return next((link.tlog for link in self.v.links if link.tlog is not None), None)

    def _logs(self, listing: bool = False) -> list[Path | LogCopy]:
        """The vehicle's logs: the tlog file, or the flight log's copy (a new copy when ``listing``)."""
        tlog = self._tlog()
        if tlog is not None:
            tlog.flush()
            return [tlog.path] if tlog.path.exists() else []
        fl = self.v.flight_log
        if fl is None:
            return []
        if listing or self._copy is None:
            self._copy = fl.copy(self.v.index)
        return [self._copy]

    @staticmethod
    def _entry(log: Path | LogCopy) -> tuple[int, int]:
        """(time_utc, size) of a log."""
        if isinstance(log, LogCopy):
            return int(log.start_unix), len(log.data)
        st = log.stat()
        return int(st.st_mtime), st.st_size

    @staticmethod
    def _read(log: Path | LogCopy, ofs: int, count: int) -> bytes:
        if isinstance(log, LogCopy):
            return log.data[ofs : ofs + min(count, MAX_BYTES)]
        with open(log, "rb") as f:
            f.seek(ofs)
            return f.read(min(count, MAX_BYTES))

    # --------------------------------------------------------------- listing
    def _list(self, msg: mavlink.MAVLink_message, link_index: int) -> None:
        logs = self._logs(listing=True)
        link = self.v.links[link_index]
        n = len(logs)
        if n == 0:
            link.queue(mavlink.MAVLink_log_entry_message(0, 0, 0, 0, 0))
            return
        first = min(int(msg.start), n - 1)
        last = min(int(msg.end), n - 1)
        for i in range(first, max(first, last) + 1):
            time_utc, size = self._entry(logs[i])
            link.queue(mavlink.MAVLink_log_entry_message(i, n, last, time_utc, min(size, 0xFFFFFFFF)))

    # -------------------------------------------------------------- data
    def _data(self, msg: mavlink.MAVLink_message, link_index: int) -> None:
        logs = self._logs()
        log_id, ofs, count = int(msg.id), int(msg.ofs), int(msg.count)
        if not 0 <= log_id < len(logs):
            self._download = None
            self.v.links[link_index].queue(mavlink.MAVLink_log_data_message(log_id, ofs, 0, bytes(CHUNK)))
            return
        data = self._read(logs[log_id], max(0, ofs), count)
        self._download = Download(log_id, data, ofs, link_index)
        self._send_some()

    def _send_some(self) -> None:
        d = self._download
        if d is None:
            return
        link = self.v.links[d.link_index]
        for _ in range(CHUNKS_PER_TICK):
            chunk = d.data[d.sent : d.sent + CHUNK]
            link.queue(mavlink.MAVLink_log_data_message(d.log_id, d.ofs + d.sent, len(chunk),
                                                        chunk.ljust(CHUNK, b"\0")))  # fmt: skip
            d.sent += len(chunk)
            if len(chunk) < CHUNK or d.sent >= len(d.data):
                self._download = None  # a short chunk (or the requested count reached) ends the transfer
                return

    def tick(self, t: float) -> None:
        """10 Hz: the next chunks of a download."""
        self._send_some()

    def _end(self, msg: mavlink.MAVLink_message, link_index: int) -> None:
        self._download = None

    def _erase(self, msg: mavlink.MAVLink_message, link_index: int) -> None:
        self._download = None
        self._copy = None
        tlog = self._tlog()
        if tlog is not None:
            tlog.erase()
        elif self.v.flight_log is not None:
            self.v.flight_log.erase(self.v.index, self.v.clock())
