"""--telemetry-encoder: two fleets, one per encoder, same seed, stepped frame by frame, send byte-identical datagrams
on every link (unsigned and signed, link faults, estimate noise and wind on, a muted link and a silent vehicle on the
way), and the batched one really built the periodic streams in batches."""

from __future__ import annotations

import socket
from collections import Counter

import pytest
from pymavlink.dialects.v20 import common as mavlink
from sitl_gcs import fleet_ports

from flycam_sitl.adapters.config.world import NoisePreset, WorldSpec
from flycam_sitl.adapters.mavlink.link_faults import LinkFaultSpec
from flycam_sitl.adapters.mavlink.telemetry import LINK_API, NAMES
from flycam_sitl.adapters.mavlink.telemetry_arrays import BATCHED
from flycam_sitl.apps.sitl import Fleet, FleetConfig
from flycam_sitl.apps.sitl.batch_streams import MIN_BATCH
from flycam_sitl.apps.sitl.config import TelemetryEncoder

N = 36  # ATTITUDE (50 Hz API + 15 Hz GCS): ~24 rows a frame, batched in some frames and not in others
FRAMES = 120
KEY = bytes(range(32))
WORLD = WorldSpec(wind=(2.0, 1.0, 0.0), gust_sigma=1.0, noise=NoisePreset.SIH,
                  link=LinkFaultSpec(loss_pct=10.0, latency_ms=20.0, jitter_ms=10.0, duplicate_pct=5.0,
                                     reorder_pct=5.0),
                  clock_offset_s=0.5, clock_drift_ppm=50.0, home_alt_bias_m=0.6)  # fmt: skip
FAST = tuple(name for name in BATCHED if name != "ATTITUDE")  # every frame on the API link: batched in every frame


class _Side:
    """One fleet and a receiving socket on every port its links send to; datagrams in arrival order per port."""

    def __init__(self, encoder: TelemetryEncoder, key: bytes | None) -> None:
        self.cfg = FleetConfig(vehicles=N, **fleet_ports(N), seed=7, world=WORLD, signing_key=key,
                               telemetry_encoder=encoder)  # fmt: skip
        ports = sorted({p for i in range(N) for p in (self.cfg.address(i).api_port, self.cfg.address(i).gcs_port)})
        self.socks: dict[int, socket.socket] = {}
        for p in ports:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
            s.bind(("127.0.0.1", p))
            s.setblocking(False)
            self.socks[p] = s
        self.fleet = Fleet(self.cfg)
        self.fleet.unix_start = 1.7e9  # SYSTEM_TIME: the one wall-clock field of the telemetry
        t = self.fleet.t
        for i in range(N):
            for name in FAST:
                mid = getattr(mavlink, f"MAVLINK_MSG_ID_{name}")
                self.fleet.streams.set_interval(i, LINK_API, mid, 10_000, t)
        self.got: dict[int, list[bytes]] = {p: [] for p in ports}

    def drain(self) -> None:
        for p, s in self.socks.items():
            while True:
                try:
                    self.got[p].append(s.recv(65535))
                except BlockingIOError:
                    break

    def close(self) -> None:
        self.fleet.close()
        for s in self.socks.values():
            s.close()


def _frames(data: list[bytes], key: bytes | None) -> Counter[str]:
    """Message names in the datagrams, parsed (and signatures checked) by pymavlink."""
    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True
    if key is not None:
        mav.signing.secret_key = key
    out: Counter[str] = Counter()
    for d in data:
        for m in mav.parse_buffer(d) or []:
            out[m.get_type()] += 1
    return out


@pytest.mark.parametrize("key", [None, KEY], ids=["unsigned", "signed"])
def test_batched_and_pymavlink_fleets_send_the_same_bytes(key: bytes | None) -> None:
    a, b = _Side(TelemetryEncoder.PYMAVLINK, key), _Side(TelemetryEncoder.BATCHED, key)
    try:
        for la, lb in zip(a.fleet.links, b.fleet.links, strict=True):
            for x, y in zip(la, lb, strict=True):
                y.mav.signing.timestamp = x.mav.signing.timestamp  # signing starts at the wall clock
        for frame in range(FRAMES):
            for side in (a, b):
                if frame == 30:
                    side.fleet.links[3][LINK_API].muted = True  # an injected MAVLink-signal failure
                    side.fleet.rebooting.add(5)  # a vehicle silent while it reboots
                if frame == 70:
                    side.fleet.links[3][LINK_API].muted = False
                    side.fleet.rebooting.discard(5)
                side.fleet.step_frame()
                side.drain()
        for side in (a, b):
            for links in side.fleet.links:
                for link in links:
                    link.flush()
            side.drain()
        for i in range(N):  # every API link's port, and the GCS links' port
            for role in ("api_port", "gcs_port"):
                got_a = a.got[getattr(a.cfg.address(i), role)]
                got_b = b.got[getattr(b.cfg.address(i), role)]
                assert got_a, f"vehicle {i}: nothing arrived on the {role}"
                assert got_a == got_b, f"vehicle {i}, {role}: the encoders' datagrams differ"
        kinds = {NAMES.index(name) for name in BATCHED}
        assert a.fleet.stream_queue.batched.sum() == 0
        made = b.fleet.stream_queue.batched
        assert all(made[s] >= MIN_BATCH for s in kinds), str({NAMES[s]: int(made[s]) for s in kinds})
        seen = _frames([d for v in b.got.values() for d in v], key)
        assert all(seen[name] > FRAMES for name in BATCHED), seen
        assert seen["HEARTBEAT"] >= N  # the pymavlink-built messages are interleaved in the same datagrams
    finally:
        a.close()
        b.close()


def test_a_small_fleet_stays_on_pymavlink_below_min_batch_rows() -> None:
    fleet = Fleet(FleetConfig(vehicles=1, **fleet_ports(1)))
    try:
        for _ in range(50):
            fleet.step_frame()
        assert fleet.stream_queue.batched.sum() == 0  # one row per stream and frame < MIN_BATCH: pymavlink is cheaper
        assert fleet.links[0][LINK_API].stats.frames_out > 50
    finally:
        fleet.close()
