"""The fleet's outbound path at scale: stream phases aligned for big fleets (rates kept), ``Link.queue_frames``
equal to ``queue_frame`` per frame (datagram boundaries, seq, signing), the flush plan, and a 120-vehicle fleet whose
aligned low-rate streams are batch-encoded and byte-identical to pymavlink's."""

from __future__ import annotations

import socket

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink
from sitl_gcs import fleet_ports

from flycam_sitl.adapters.mavlink import telemetry_battery as battery
from flycam_sitl.adapters.mavlink.link import MAX_DATAGRAM, Link
from flycam_sitl.adapters.mavlink.signing import SigningConfig
from flycam_sitl.adapters.mavlink.stream_phases import ALIGN_ROWS, ALIGN_SLOTS
from flycam_sitl.adapters.mavlink.telemetry import LINK_API, LINK_GCS, NAMES, StreamTable
from flycam_sitl.adapters.mavlink.telemetry_arrays import BATCHED
from flycam_sitl.adapters.ports import free_udp_block
from flycam_sitl.apps.sitl import Fleet, FleetConfig
from flycam_sitl.apps.sitl.config import TelemetryEncoder
from flycam_sitl.apps.sitl.flush import API_EVERY, GCS_EVERY, FlushPlan

FRAME = 0.01


def _due_per_frame(table: StreamTable, frames: int) -> np.ndarray:
    """(frames, B, L, S) 0/1: which streams came due in each frame."""
    out = np.zeros((frames, *table.interval.shape), np.int64)
    for k in range(frames):
        b, li, s = table.due_rows((k + 1) * FRAME)
        out[k, b, li, s] = 1
    return out


def test_a_big_fleet_gets_its_low_rate_streams_due_together_at_the_same_rates() -> None:
    n = 300
    table = StreamTable(n, FRAME)
    due = _due_per_frame(table, 1000)  # 10 s
    counts = due.sum(axis=0)
    expected = 10.0 / table.default  # per (link, stream): the default rate, over 10 s
    finite = np.isfinite(table.default)
    assert np.all(np.abs(counts[:, finite] - expected[finite]) <= 1)  # every vehicle, every stream: its rate
    for li, name in ((LINK_GCS, "VFR_HUD"), (LINK_GCS, "ALTITUDE"), (LINK_API, "GPS_RAW_INT")):
        s = NAMES.index(name)
        rows = due[:, :, li, s].sum(axis=1)
        busy = rows[rows > 0]
        period = int(round(table.default[li, s] / FRAME))
        assert busy.min() >= ALIGN_ROWS * 0.8, (name, busy.min())  # together (minus the golden-ratio rounding)
        assert np.count_nonzero(rows[:period]) >= ALIGN_SLOTS  # still spread over several frames of a period
        assert rows.max() < n  # never the whole fleet in one frame
    # a stream that is not batch-encodable keeps the even spread (HEARTBEAT: 3 rows a frame)
    hb = due[:, :, LINK_API, NAMES.index("HEARTBEAT")].sum(axis=1)
    assert hb.max() <= 4


def test_a_small_fleet_keeps_the_golden_ratio_spread() -> None:
    table = StreamTable(20, FRAME)
    plain = (np.arange(20) * 0.6180339887) % 1.0
    s = NAMES.index("ALTITUDE")
    np.testing.assert_allclose(table.next_due[:, LINK_GCS, s], plain * table.default[LINK_GCS, s])
    assert set(BATCHED) >= {"SYS_STATUS", "SYSTEM_TIME", "HOME_POSITION", "EXTENDED_SYS_STATE"}


def _pair(signing: SigningConfig | None) -> tuple[list[Link], socket.socket]:
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.setblocking(False)
    remote = rx.getsockname()
    base = free_udp_block(2)
    links = [Link(f"l{k}", 7, "127.0.0.1", base + k, remote, signing) for k in range(2)]
    return links, rx


def _drain(rx: socket.socket) -> list[bytes]:
    out = []
    while True:
        try:
            out.append(rx.recv(65535))
        except BlockingIOError:
            return out


@pytest.mark.parametrize("key", [None, bytes(range(32))], ids=["unsigned", "signed"])
def test_queue_frames_equals_queue_frame_per_frame(key: bytes | None) -> None:
    signing = SigningConfig(key) if key else None
    (one, many), rx = _pair(signing)
    try:
        if key:
            many.mav.signing.timestamp = one.mav.signing.timestamp
        got: list[list[bytes]] = []
        for link in (one, many):
            mav = mavlink.MAVLink(None, 7, 1)
            frames = []
            for k in range(90):  # ~60-byte frames: several datagrams' worth, runs that cross MAX_DATAGRAM
                mav.seq = (link.mav.seq + k) & 0xFF
                frames.append(mavlink.MAVLink_attitude_message(k, 0.1 * k, 0.2, 0.3, 0.4, 0.5, 0.6).pack(mav))
            offsets = np.cumsum([0] + [len(f) for f in frames]).tolist()
            data = b"".join(frames)
            for a, e in ((0, 3), (3, 4), (4, 40), (40, 41), (41, 90)):
                if link is one:
                    for f in frames[a:e]:
                        link.queue_frame(f)
                else:
                    link.queue_frames(data, offsets, a, e)
            link.muted = True  # dropped, seq not advanced
            if link is many:
                link.queue_frames(data, offsets, 0, 5)
            else:
                for f in frames[:5]:
                    link.queue_frame(f)
            link.muted = False
            link.flush()
            got.append(_drain(rx))
        assert got[0] == got[1] and len(got[0]) >= 3 and max(len(d) for d in got[0]) <= MAX_DATAGRAM
        assert one.mav.seq == many.mav.seq == 90 % 256
        assert one.stats.frames_out == many.stats.frames_out == 90
        assert one.mav.signing.timestamp == many.mav.signing.timestamp
    finally:
        for link in (one, many):
            link.close()
        rx.close()


def test_flush_plan_staggers_api_every_2_and_gcs_every_5_frames() -> None:
    links = [[f"api{i}", f"gcs{i}"] for i in range(7)]
    plan = FlushPlan(links)  # type: ignore[arg-type]
    seen: dict[str, list[int]] = {}
    for frame in range(20):
        for name in plan.due(frame):
            seen.setdefault(name, []).append(frame)  # type: ignore[arg-type]
    for i in range(7):
        assert seen[f"api{i}"] == [f for f in range(20) if f % API_EVERY == i % API_EVERY]
        assert seen[f"gcs{i}"] == [f for f in range(20) if f % GCS_EVERY == i % GCS_EVERY]


@pytest.mark.slow
def test_a_big_fleet_batches_its_aligned_low_rate_streams_byte_identically() -> None:
    n, frames = 120, 100
    sides = []
    cfgs: list[FleetConfig] = []
    for enc in (TelemetryEncoder.PYMAVLINK, TelemetryEncoder.BATCHED):
        cfg = FleetConfig(vehicles=n, **fleet_ports(n), seed=3, telemetry_encoder=enc)
        ports = sorted({p for i in range(n) for p in (cfg.address(i).api_port, cfg.address(i).gcs_port)})
        socks = {}
        for p in ports:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
            s.bind(("127.0.0.1", p))
            s.setblocking(False)
            socks[p] = s
        fleet = Fleet(cfg)
        fleet.unix_start = 1.7e9
        _vary_packs(fleet)
        sides.append((fleet, socks, {p: [] for p in ports}))
        cfgs.append(cfg)
    try:
        for _ in range(frames):
            for fleet, socks, got in sides:
                fleet.step_frame()
                for p, s in socks.items():
                    got[p] += _drain(s)
        (a, _, got_a), (b, _, got_b) = sides
        for i in range(n):  # every API link's port, and the GCS port
            for role in ("api_port", "gcs_port"):
                one, two = got_a[getattr(cfgs[0].address(i), role)], got_b[getattr(cfgs[1].address(i), role)]
                assert one and one == two, f"vehicle {i}, {role}: the encoders' datagrams differ"
        made = b.stream_queue.batched
        for name in ("VFR_HUD", "ALTITUDE", "SYS_STATUS", "SYSTEM_TIME", "EXTENDED_SYS_STATE", "GPS_RAW_INT"):
            assert made[NAMES.index(name)] > 0, name  # a few rows a frame each, batched once aligned
        assert a.stream_queue.batched.sum() == 0
    finally:
        for fleet, socks, _ in sides:
            fleet.close()
            for s in socks.values():
                s.close()


def _vary_packs(fleet: Fleet) -> None:
    """Packs in every SYS_STATUS state: disconnected, low, critical, emergency, full."""
    for i, soc in ((5, 0.12), (6, 0.06), (7, 0.04), (8, 1.0), (9, 0.5)):
        fleet.battery.model.set_charge(i, soc)
    for i in range(0, fleet.n, 7):
        fleet.battery.inject_failure(i, mavlink.FAILURE_TYPE_OFF)
    fleet.battery.step(fleet.frame_dt)  # the levels of the new charges


def test_sys_status_battery_columns_equal_the_per_reading_fields() -> None:
    n = 12
    with Fleet(FleetConfig(vehicles=n, **fleet_ports(n))) as fleet:
        fleet.stop()
        _vary_packs(fleet)
        m = fleet.battery.model
        m.voltage[1], m.current[1] = 12.3125, 1.125  # x 1000 and x 100 are exact halves: rounded to even
        m.voltage[2], m.current[2] = 12.3135, 1.135
        m.voltage[3], m.current[3], m.soc[3] = 70.0, 400.0, 1e-4  # clipped to UINT16_MAX - 1, 32767 and 1 %
        m.voltage[4], m.current[4] = -1.0, -2.0  # clipped to 0
        idx = np.arange(n)
        cols = fleet.battery.sys_status_columns(idx)
        assert cols is not None
        healthy, fields = cols
        for i in range(n):
            r = fleet.battery.reading(i)
            assert bool(healthy[i]) == battery.healthy(r), i
            assert tuple(fields[i].tolist()) == battery.sys_status_fields(r), i
        assert fields[0].tolist() == [65535, -1, -1] and not healthy[0]  # disconnected
        assert fields[1, :2].tolist() == [12312, 112] and fields[3].tolist() == [65534, 32767, 1]
        assert healthy[5] and not healthy[6] and not healthy[7]  # low is healthy, critical and emergency are not
        m.soc[9] = np.nan  # a value the per-reading path refuses (round(nan)): the columns leave it to that path
        assert fleet.battery.sys_status_columns(idx) is None
        m.soc[9] = 0.5
        m.voltage[0] = np.nan  # a disconnected pack's values are not read
        assert fleet.battery.sys_status_columns(idx) is not None
