"""Log download as PX4 answers it, over real UDP with pymavlink: an empty list without --tlog, the vehicle's tlog
with it (the downloaded bytes equal the file), bad ids and offsets, LOG_REQUEST_END and LOG_ERASE."""

from __future__ import annotations

import time
from typing import Any

from pymavlink.dialects.v20 import common as mavlink
from sitl_gcs import MockGCS


def _collect(gcs: MockGCS, mtype: str, pred: Any, timeout: float = 10.0) -> list[Any]:
    def got() -> list[Any] | None:
        with gcs._lock:
            msgs = [m for m in gcs.messages if m.get_type() == mtype]
        return msgs if pred(msgs) else None

    return gcs.wait(got, timeout, mtype)  # type: ignore[no-any-return]


def _clear(gcs: MockGCS) -> None:
    with gcs._lock:
        gcs.messages.clear()


def _download(gcs: MockGCS, log_id: int, ofs: int, count: int) -> tuple[bytes, list[Any]]:
    """LOG_REQUEST_DATA; the bytes of the LOG_DATA answers up to the first short one, in offset order."""
    _clear(gcs)
    gcs.send(1, mavlink.MAVLink_log_request_data_message(1, 1, log_id, ofs, count))
    msgs = _collect(gcs, "LOG_DATA", lambda ms: any(m.count < 90 for m in ms) or sum(m.count for m in ms) >= count,
                    timeout=20)  # fmt: skip
    msgs = sorted(msgs, key=lambda m: m.ofs)
    return b"".join(bytes(m.data[: m.count]) for m in msgs), msgs


def test_without_tlog_the_list_is_empty_at_once(make_fleet) -> None:
    fleet, gcs, _ = make_fleet(1)
    gcs.keep |= {"LOG_ENTRY", "LOG_DATA"}
    gcs.wait_heartbeat(1)
    gcs.send(1, mavlink.MAVLink_log_request_list_message(1, 1, 0, 0xFFFF))
    entries = _collect(gcs, "LOG_ENTRY", lambda ms: len(ms) >= 1, timeout=3)
    time.sleep(0.3)
    assert len(entries) == 1
    e = entries[0]
    assert (e.id, e.num_logs, e.last_log_num, e.size) == (0, 0, 0, 0)
    data, msgs = _download(gcs, 0, 0, 1000)  # no log 0: one LOG_DATA of count 0
    assert data == b"" and [(m.id, m.ofs, m.count) for m in msgs] == [(0, 0, 0)]


def test_tlog_listed_and_downloaded_byte_for_byte(make_fleet, tmp_path) -> None:
    fleet, gcs, _ = make_fleet(1, tlog_dir=tmp_path, speed=4.0)
    gcs.keep |= {"LOG_ENTRY", "LOG_DATA"}
    gcs.wait_heartbeat(1)
    time.sleep(0.5)
    gcs.send(1, mavlink.MAVLink_log_request_list_message(1, 1, 0, 0xFFFF))
    (e,) = _collect(gcs, "LOG_ENTRY", lambda ms: len(ms) >= 1, timeout=3)
    path = tmp_path / "vehicle_001.tlog"
    assert (e.id, e.num_logs, e.last_log_num) == (0, 1, 0)
    assert e.size > 1000 and abs(e.time_utc - path.stat().st_mtime) < 5
    data, msgs = _download(gcs, 0, 0, e.size)
    assert len(data) == e.size and data == path.read_bytes()[: e.size]  # the file as it was when listed
    assert all(m.count == 90 for m in msgs[:-1]) and msgs[-1].ofs == 90 * (len(msgs) - 1)
    # a window in the middle, a request past the end, a bad id
    part, _ = _download(gcs, 0, 180, 200)
    assert part == path.read_bytes()[180:380]
    past, msgs = _download(gcs, 0, 10**9, 90)
    assert past == b"" and [(m.ofs, m.count) for m in msgs] == [(10**9, 0)]
    bad, msgs = _download(gcs, 7, 0, 90)
    assert bad == b"" and [(m.id, m.count) for m in msgs] == [(7, 0)]
    # a list range past the last log is clamped to it (as PX4)
    _clear(gcs)
    gcs.send(1, mavlink.MAVLink_log_request_list_message(1, 1, 5, 9))
    (e2,) = _collect(gcs, "LOG_ENTRY", lambda ms: len(ms) >= 1, timeout=3)
    assert (e2.id, e2.num_logs) == (0, 1)


def test_request_end_stops_and_erase_empties_the_tlog(make_fleet, tmp_path) -> None:
    fleet, gcs, _ = make_fleet(1, tlog_dir=tmp_path, speed=4.0)
    gcs.keep |= {"LOG_DATA"}
    gcs.wait_heartbeat(1)
    time.sleep(3.0)  # a tlog of many 10 Hz bursts of 100 chunks
    path = tmp_path / "vehicle_001.tlog"
    fleet.tlogs[0].flush()
    assert path.stat().st_size > 400 * 90
    _clear(gcs)
    gcs.send(1, mavlink.MAVLink_log_request_data_message(1, 1, 0, 0, 10**8))
    gcs.send(1, mavlink.MAVLink_log_request_end_message(1, 1))
    time.sleep(0.5)
    with gcs._lock:
        got = [m for m in gcs.messages if m.get_type() == "LOG_DATA"]
    assert 0 < len(got) <= 200  # the first burst (and at most one more, if a tick came between), then nothing
    gcs.send(1, mavlink.MAVLink_log_erase_message(1, 1))
    gcs.wait(lambda: fleet.tlogs[0].frames < 200, 3, "tlog erased")
    fleet.tlogs[0].flush()
    assert path.stat().st_size < 9000  # recording goes on from the start
