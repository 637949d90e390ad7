"""Log download as PX4 answers it, over real UDP with pymavlink: the in-memory flight log by default (a .tlog that
pymavlink reads: the vehicle's positions, attitude, mode changes and texts), an empty list with --flight-log 0, the
vehicle's tlog with --tlog (the downloaded bytes equal the file), bad ids and offsets, LOG_REQUEST_END and
LOG_ERASE."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink
from sitl_gcs import MockGCS

from flycam_sitl.apps.sitl.flight_log import FLEET_BUDGET, RATE_HZ, SAMPLE_BYTES, rows_for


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


def test_without_a_log_the_list_is_empty_at_once(make_fleet) -> None:
    fleet, gcs, _ = make_fleet(1, flight_log_min=0.0)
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


def _entry(gcs: MockGCS) -> Any:
    _clear(gcs)
    gcs.send(1, mavlink.MAVLink_log_request_list_message(1, 1, 0, 0xFFFF))
    (e,) = _collect(gcs, "LOG_ENTRY", lambda ms: len(ms) >= 1, timeout=10)
    return e


def test_the_flight_log_exists_by_default_and_reads_as_a_tlog(make_fleet, tmp_path) -> None:
    fleet, gcs, _ = make_fleet(1, speed=4.0)
    gcs.keep |= {"LOG_ENTRY", "LOG_DATA"}
    gcs.wait_heartbeat(1)
    assert gcs.arm(1) == 0 and gcs.command(1, mavlink.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7) == 0
    gcs.wait(lambda: gcs.local(1)[2] < -2.0, 30, "2 m up (MIS_TAKEOFF_ALT 2.5)")
    t_listed = fleet.t
    e = _entry(gcs)
    assert (e.id, e.num_logs, e.last_log_num) == (0, 1, 0) and e.size > 1000
    assert abs(e.time_utc - fleet.unix_start) < 5  # the log starts at boot
    data, msgs = _download(gcs, 0, 0, e.size)
    assert len(data) == e.size and all(m.count == 90 for m in msgs[:-1])  # the copy made when listed
    path = tmp_path / "log0.tlog"
    path.write_bytes(data)
    log = mavutil.mavlink_connection(str(path))
    got: dict[str, list[Any]] = {}
    while (m := log.recv_match()) is not None:
        assert m.get_type() != "BAD_DATA"
        got.setdefault(m.get_type(), []).append(m)
    lpn = got["LOCAL_POSITION_NED"]
    assert len(lpn) == len(got["GLOBAL_POSITION_INT"]) == len(got["ATTITUDE"])
    span = (lpn[-1].time_boot_ms - lpn[0].time_boot_ms) / 1000
    assert abs(len(lpn) - span * RATE_HZ) <= 2 and span > t_listed - 2  # 5 Hz from boot to the listing
    assert min(m.z for m in lpn) < -2.0 and lpn[0].z > -0.2  # the climb
    modes = [int(m.custom_mode) for m in got["HEARTBEAT"]]
    assert 0x02040000 in modes and any(m.base_mode & 128 for m in got["HEARTBEAT"])  # TAKEOFF, armed
    texts = [m.text for m in got["STATUSTEXT"]]
    assert any("Armed" in t for t in texts) and any("akeoff" in t for t in texts)
    stamps = [m._timestamp for m in lpn]
    assert stamps == sorted(stamps) and abs(stamps[0] - fleet.unix_start) < 2
    # LOG_ERASE: the log starts again
    gcs.send(1, mavlink.MAVLink_log_erase_message(1, 1))
    time.sleep(0.3)
    assert _entry(gcs).size < e.size / 2


def test_the_flight_log_is_a_bounded_ring() -> None:
    assert rows_for(0, 1) == 0 and rows_for(60, 1) == 60 * 60 * RATE_HZ
    assert rows_for(60, 1000) * 1000 * SAMPLE_BYTES <= FLEET_BUDGET  # a big fleet: the budget shortens it
    from flycam_sitl.adapters.mavlink.telemetry import make_snapshot
    from flycam_sitl.apps.sitl.flight_log import FleetFlightLog

    fl = FleetFlightLog(2, 10, 1.7e9, [1, 2])
    for k in range(25):
        x = np.array([[k, 0.0, -1.0], [0.0, k, -2.0]])
        snap = make_snapshot(k * 0.2, 1.7e9, (47.0, 8.0, 488.0), x, np.zeros((2, 3)), np.tile(np.eye(3), (2, 1, 1)),
                             np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 3)), 0, gravity=9.81)  # fmt: skip
        assert fl.due(k * 0.2 + 1e-9)
        fl.record(k * 0.2 + 1e-9, snap)
    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True
    msgs = mav.parse_buffer(fl.copy(1).data[8:]) or []  # the first record's stamp skipped: 8 bytes before each
    path_msgs = [m for m in msgs if m.get_type() == "LOCAL_POSITION_NED"]
    assert [round(m.y) for m in path_msgs][:1] == [15]  # the newest 10 samples kept: 15..24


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
    path = tmp_path / "vehicle_001.tlog"

    def big() -> bool:  # a tlog of many 10 Hz bursts of 100 chunks (how soon depends on the machine's load)
        fleet.tlogs[0].flush()
        return path.stat().st_size > 400 * 90

    gcs.wait(big, 60, "a tlog of 36 kB")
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
