"""The world in the SITL over real UDP: same seed, same faulted flight (truth, what the client got, the tlogs);
SIM_* parameters change one vehicle's world; wind, noise and link faults show in what a pymavlink client sees."""

from __future__ import annotations

import math
import random
import socket
from pathlib import Path

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.config.world import NoisePreset, WorldSpec
from flycam_sitl.adapters.mavlink.link_faults import LinkFaultSpec
from flycam_sitl.adapters.ports import free_udp_block
from flycam_sitl.apps.sitl import Fleet, FleetConfig

N = 2
FAULTY = WorldSpec(wind=(2.0, 1.0, 0.0), gust_sigma=1.0, noise=NoisePreset.SIH,
                   link=LinkFaultSpec(loss_pct=10.0, latency_ms=20.0, jitter_ms=10.0, duplicate_pct=5.0,
                                      reorder_pct=5.0))  # fmt: skip
NAN = math.nan


class _Flight:
    """A fleet stepped frame by frame (no real-time loop) and one pymavlink client socket per vehicle."""

    def __init__(self, tmp: Path, seed: int, world: WorldSpec) -> None:
        rng = random.Random()
        self.base = free_udp_block(N, rng)
        api_local = free_udp_block(N, rng)
        self.cfg = FleetConfig(vehicles=N, base_port=self.base, api_local_base=api_local, gcs_port=0, seed=seed,
                               tlog_dir=tmp, world=world)  # fmt: skip
        self.socks = []
        for i in range(N):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            s.bind(("127.0.0.1", self.base + i))
            s.setblocking(False)
            self.socks.append(s)
        self.fleet = Fleet(self.cfg)
        self.fleet.unix_start = 1.7e9  # SYSTEM_TIME: the only wall-clock field of the telemetry
        self.mav = [mavlink.MAVLink(None, srcSystem=245, srcComponent=190) for _ in range(N)]
        self.got: list[list[bytes]] = [[] for _ in range(N)]
        self.api_local = api_local

    def send(self, i: int, msg: mavlink.MAVLink_message) -> None:
        """Send one datagram to vehicle i and let the fleet read it (deterministic: read before the next frame)."""
        link = self.fleet.links[i][0]
        before = link.stats.datagrams_in
        self.socks[i].sendto(msg.pack(self.mav[i]), ("127.0.0.1", self.api_local + i))
        self.mav[i].seq = (self.mav[i].seq + 1) & 0xFF
        for _ in range(100):
            self.fleet._poll(0.05)
            if link.stats.datagrams_in > before:
                return
        raise AssertionError("the fleet never read the datagram")

    def frame(self) -> None:
        self.fleet.step_frame()
        for i, s in enumerate(self.socks):
            while True:
                try:
                    self.got[i].append(s.recv(65535))
                except BlockingIOError:
                    break

    def fly(self, frames: int) -> None:
        for k in range(frames):
            # after PX4's preflight window (1 s: arming refused before); repeated: some are lost, part of the flight
            if 120 <= k <= 180 and k % 10 == 0:
                for i in range(N):
                    self.send(i, mavlink.MAVLink_command_long_message(i + 1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
            if 200 <= k <= 260 and k % 10 == 0:
                for i in range(N):
                    self.send(i, mavlink.MAVLink_command_long_message(i + 1, 1, 22, 0, NAN, 0, 0, NAN, NAN, NAN, NAN))
            if k == 400:
                real32 = mavlink.MAV_PARAM_TYPE_REAL32
                self.send(1, mavlink.MAVLink_param_set_message(2, 1, b"SIM_WIND_E", -4.0, real32))
            self.frame()

    def close(self) -> tuple[np.ndarray, list[list[bytes]]]:
        truth = self.fleet.arrays.state.data.copy()
        self.fleet.close()
        for s in self.socks:
            s.close()
        return truth, self.got


def _tlog_frames(path: Path) -> list[bytes]:
    log = mavutil.mavlink_connection(str(path))
    out = []
    while (m := log.recv_match()) is not None:
        out.append(bytes(m.get_msgbuf()))
    return out


def test_same_seed_gives_the_same_faulted_flight(tmp_path: Path) -> None:
    runs = []
    for k, seed in enumerate((5, 5, 6)):
        f = _Flight(tmp_path / f"run{k}", seed, FAULTY)
        f.fly(700)  # 7 s of sim time: armed, took off, in wind
        stats = [link.faults.outgoing.stats for links in f.fleet.links for link in links if link.faults]
        wind = f.fleet.world.wind.mean.copy()
        truth, got = f.close()
        tlogs = [_tlog_frames(tmp_path / f"run{k}" / f"vehicle_{i + 1:03d}.tlog") for i in range(N)]
        runs.append((truth, got, tlogs, stats, wind))
    (t0, g0, l0, s0, w0), (t1, g1, l1, _, _), (t2, g2, _, _, _) = runs
    assert np.array_equal(t0, t1) and g0 == g1 and l0 == l1  # bit for bit, datagram for datagram
    assert not np.array_equal(t0, t2) and g0 != g2  # another seed: another flight
    assert all(s.lost > 0 and s.duplicated > 0 and s.reordered > 0 for s in s0)
    assert np.all(t0[:, 2] < -0.8), t0[:, 2]  # both off the ground and climbing (PX4 accelerates at MPC_TKO_SPEED /
    # MPC_TKO_RAMP_T below MPC_LAND_ALT1: ~1.1 m at 7 s)
    assert w0[0].tolist() == [2.0, 1.0, 0.0] and w0[1].tolist() == [2.0, -4.0, 0.0]  # SIM_WIND_E of vehicle 2 only


def test_the_client_sees_the_estimate_noise_not_the_truth(tmp_path: Path) -> None:
    """On the ground at rest: LOCAL_POSITION_NED wanders (sih) while the truth stays at 0; GPS fix reported."""
    f = _Flight(tmp_path, 1, WorldSpec(noise=NoisePreset.SIH))
    for _ in range(1000):  # 10 s
        f.frame()
    truth, got = f.close()
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    z, gps = [], []
    for data in got[0]:
        for m in parser.parse_buffer(data) or []:
            if m.get_type() == "LOCAL_POSITION_NED":
                z.append(m.z)
            elif m.get_type() == "GPS_RAW_INT":
                gps.append((m.fix_type, m.satellites_visible))
    assert np.all(truth[:, 2] == 0.0)
    assert len(z) > 100 and np.std(z) > 0.02 and max(abs(v) for v in z) < 3.0
    assert gps and all(fix == 3 and 6 <= sats <= 18 for fix, sats in gps)


def test_sim_link_loss_of_one_vehicle_silences_that_vehicle_only(tmp_path: Path) -> None:
    f = _Flight(tmp_path, 1, WorldSpec())
    assert f.fleet._pumps == []  # a perfect world: no fault model on any link
    assert f.fleet.vehicles[0].params.set("SIM_LINK_LOSS", 100.0) is None
    for _ in range(200):  # 2 s
        f.frame()
    _, got = f.close()
    assert got[0] == [] and len(got[1]) > 50
