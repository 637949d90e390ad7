"""Fleet benchmark: N vehicles in a `flycam-sitl sitl` subprocess, setpoints at 20 Hz per vehicle from this process.

Measured from outside the fleet process:
- real-time factor: advance of the vehicles' ATTITUDE.time_boot_ms (sim clock) over wall time;
- delivered MAVLink messages per vehicle per second on the API link (and on the GCS link);
- CPU % per vehicle and RSS of the fleet process and its worker processes (psutil; `--processes K`);
- setpoints sent per vehicle per second.
Every vehicle is armed and switched to OFFBOARD first, then flies a slow circle at 5 m from position+velocity
setpoints. Prints one JSON object per fleet size, and the summary JSON object on the last line.

A size *holds* when its RTF >= 0.98 with >= 115 API messages/s per vehicle. The sweep runs the sizes in order (a
1-vehicle fleet first, always: the reference of the CPU ratios) and stops after the first size that does not hold
(``--all-sizes``: run them all). The summary gives the largest size that held, the vehicles held in real time per
core of CPU the fleet process used there (at least one core counted), the CPU per vehicle of every size as a ratio
to the 1-vehicle fleet, and the calibration of benchmarks/calibration.py (pure-Python loop basis, measured before
and after) with the CPU figures in calibration units, and a one-line ``verdict``: whether issue 12's bar (300
vehicles held) and goal (1000) are met in this run. The default sweep takes 2-3 minutes on the 2-core dev machine.

The client itself must not be the limit: setpoints go out in 5 ms slots, each slot's due vehicles encoded in one
``batch_encode.encode`` call (the bytes pymavlink packs) and sent one datagram per vehicle from its own socket, the
system calls made by one compiled loop (adapters/mavlink/batch_udp.send_each); the vehicles' sockets are drained by
one compiled loop per poll (batch_udp.drain_scan) that counts their frames and reads every vehicle's latest
ATTITUDE time_boot_ms and HEARTBEAT mode and arming from the CRC-checked frames, so the RTF (the least-squares
slope of each vehicle's time_boot_ms over the wall clock, one sample per poll that brought a new ATTITUDE) and the
flying mode are those of every vehicle: ``rtf`` is their mean, ``rtf_min`` the slowest vehicle's, and a size holds
on ``rtf_min``. A few vehicles (``SAMPLE``) are parsed by pymavlink instead, and the scan is run on their datagrams
too: ``scan_mismatches`` counts datagrams after which the two disagree (0 expected). ``client_cpu_percent`` says what
the client cost.

With ``--autopilot ardupilot`` (or a comma list, as the CLI takes it) each ArduCopter vehicle is first asked for its
streams the way a GCS and the agent do (REQUEST_DATA_STREAM ALL at 10 Hz, SET_MESSAGE_INTERVAL 50 Hz for
LOCAL_POSITION_NED and ATTITUDE_QUATERNION), put in GUIDED, armed once its pre-arm checks pass and taken off to 5 m
before the same circle is flown from GUIDED setpoints (docs/ardupilot.md).

    python benchmarks/fleet.py [--sizes 1,10,25,50,100,200] [--all-sizes] [--duration 10] [--warmup 3]
                               [--sitl-args "--frame-steps 4"] [--autopilot px4|ardupilot[,...]]
"""

from __future__ import annotations

import argparse
import json
import os
import selectors
import shlex
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from enum import Enum

import numpy as np
import psutil
from calibration import Basis, Calibration, normalised
from numpy.typing import NDArray
from progress import steps
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.addressing import BLOCK_SIZE, AddressPlan, blocks, sysid_of, vehicle_address
from flycam_sitl.adapters.mavlink.batch_encode import encode
from flycam_sitl.adapters.mavlink.batch_udp import (
    SOCKADDR_LEN,
    drain_count,
    drain_scan,
    scan_frames,
    scratch_buffer,
    send_each,
    sockaddr,
)
from flycam_sitl.adapters.ports import free_address_plan

SP_RATE = 20.0
HOLD = {"rtf": 0.98, "api_msgs_per_vehicle": 115.0}  # a size "holds" in real time
BAR = {"vehicles": 300, **HOLD}  # issue 12's bar on the 2-core dev machine
GOAL = {"vehicles": 1000, **HOLD}  # and its goal
DEFAULT_SIZES = "1,10,25,50,100,200"
CONNECT_TIMEOUT_S = 30.0
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_DO_SET_MODE = 176
PX4_OFFBOARD = 0x60000  # custom_mode of PX4's OFFBOARD main mode
COPTER_GUIDED = 4  # custom_mode of ArduCopter's GUIDED
ARMED = 128  # MAV_MODE_FLAG_SAFETY_ARMED
SP_SLOT = 0.005  # s: setpoints go out in slots of this length, all due ones of a slot encoded in one batch
SAMPLE = 8  # vehicles (at most) whose datagrams pymavlink parses, the cross-check of the compiled scan
ASK_EVERY_MS = 1000  # ms of a vehicle's sim clock between two requests to arm it and switch its mode
MIN_RTF_SAMPLES = 10  # polls with a new ATTITUDE a vehicle needs in the window for its RTF slope


class Client:
    """All vehicles' API-link peers (one socket per vehicle, like N MAVSDK instances) plus the GCS port."""

    def __init__(self, n: int, plan: AddressPlan) -> None:
        self.n = n
        self.sel = selectors.DefaultSelector()
        # vehicle i's API port and (one per block of 250 vehicles) the GCS ports: the addressing rule
        self.socks = [self._listen(vehicle_address(i, plan).api_port, i) for i in range(n)]
        self.sysid = [vehicle_address(i, plan).sysid for i in range(n)]  # repeats from block to block (past 250)
        self.gcs = [self._listen(plan.gcs_port + b, -1) for b in range(blocks(n))]
        self.addr: list[tuple[str, int] | None] = [None] * n
        self.mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
        self.dec = mavlink.MAVLink(None)
        self.dec.robust_parsing = True
        self.api_frames = 0
        self.gcs_frames = 0
        self.sent = 0
        # per vehicle: latest ATTITUDE.time_boot_ms (-1: none yet), ATTITUDEs read, latest HEARTBEAT modes
        self.t_boot = np.full(n, -1, np.int64)
        self.attitudes = np.zeros(n, np.int64)
        self.custom_mode = np.full(n, -1, np.int64)
        self.base_mode = np.full(n, -1, np.int64)
        self.flying_mode = np.full(n, PX4_OFFBOARD, np.int64)  # the custom_mode a vehicle flies the circle in
        self.sample = set(range(0, n, -(-n // SAMPLE)))  # vehicles whose frames pymavlink parses
        self._check = (np.full(n, -1, np.int64), np.zeros(n, np.int64), np.full(n, -1, np.int64),
                       np.full(n, -1, np.int64))  # the scan of the sampled vehicles' datagrams  # fmt: skip
        self.scan_mismatches = 0
        self._asked = np.full(n, -(2**62), np.int64)  # time_boot_ms when arming was last asked (to_ask)
        self.recording = False
        self._track = Track(n)  # the RTF fit of every vehicle in the window
        self._seen = np.zeros(n, np.int64)  # self.attitudes when the track last took a sample
        self._scratch = scratch_buffer()  # drain_scan's receive buffer
        self._fds = np.array([s.fileno() for s in self.socks], np.int32)
        self._sockaddr = np.zeros((n, SOCKADDR_LEN), np.uint8)  # each vehicle's address, once it spoke

    def send(self, i: int, msg: mavlink.MAVLink_message) -> None:
        a = self.addr[i]
        if a is None:
            return
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        self._sendto(i, buf, a)

    def _sendto(self, i: int, buf: bytes, a: tuple[str, int]) -> None:
        try:
            self.socks[i].sendto(buf, a)
            self.sent += 1
        except OSError:
            pass

    def poll(self, timeout: float) -> None:
        """Read what arrived: the sampled vehicles' datagrams parsed by pymavlink (and every vehicle's first, for its
        address), the others drained, counted and scanned in one compiled loop (batch_udp.drain_scan); then every
        vehicle with a new ATTITUDE gives the RTF fit a sample."""
        api: list[int] = []
        gcs_fds: list[int] = []
        for key, _ in self.sel.select(timeout):
            i = key.data
            if i < 0:
                gcs_fds.append(key.fd)
            elif self.addr[i] is not None and i not in self.sample:
                api.append(i)
            else:
                self._read(i, key.fileobj)  # type: ignore[arg-type]
        if api:
            idx = np.array(api, np.int64)
            self.api_frames += drain_scan(self._fds[idx], idx, self._scratch, self.t_boot, self.attitudes,
                                          self.custom_mode, self.base_mode)[1]  # fmt: skip
        if gcs_fds:
            self.gcs_frames += drain_count(np.array(gcs_fds, np.int32), self._scratch)[1]
        if self.recording:
            new = np.flatnonzero(self.attitudes != self._seen)
            if len(new):
                self._track.add(new, time.monotonic(), self.t_boot[new] / 1000.0)
        self._seen[:] = self.attitudes

    def _read(self, i: int, sock: socket.socket) -> None:
        for _ in range(256):
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                continue
            if self.addr[i] is None:
                self.addr[i] = addr
                self._sockaddr[i] = sockaddr(*addr)
            if i in self.sample:
                self._decode(i, data)
            else:
                buf = np.frombuffer(data, np.uint8)
                self.api_frames += scan_frames(buf, len(data), i, self.t_boot, self.attitudes, self.custom_mode,
                                               self.base_mode)  # fmt: skip

    def _decode(self, i: int, data: bytes) -> None:
        msgs = self.dec.parse_buffer(data) or []
        self.api_frames += len(msgs)
        for m in msgs:
            t = m.get_type()
            if t == "ATTITUDE":
                self.t_boot[i] = m.time_boot_ms
                self.attitudes[i] += 1
            elif t == "HEARTBEAT":
                self.custom_mode[i] = m.custom_mode
                self.base_mode[i] = m.base_mode
        t_boot, attitudes, mode, base = self._check  # the compiled scan of the same bytes must agree
        scan_frames(np.frombuffer(data, np.uint8), len(data), i, t_boot, attitudes, mode, base)
        if (t_boot[i], attitudes[i], mode[i], base[i]) != (self.t_boot[i], self.attitudes[i], self.custom_mode[i],
                                                           self.base_mode[i]):  # fmt: skip
            self.scan_mismatches += 1

    def send_setpoints(self, idx: list[int], t: float) -> None:
        """The circle's position+velocity setpoints of vehicles ``idx`` at time ``t``, encoded in one batch
        (batch_encode: the same bytes pymavlink packs) and sent one datagram per vehicle."""
        known = [i for i in idx if self.addr[i] is not None]
        if not known:
            return
        w, r = 0.2, 3.0
        i = np.array(known, np.int64)
        ph = t * w + i
        c, s = np.cos(ph), np.sin(ph)
        cols = {"time_boot_ms": 0, "target_system": 1 + i % BLOCK_SIZE, "target_component": 1,
                "coordinate_frame": 1, "type_mask": 2496, "x": r * c, "y": r * s, "z": -5.0, "vx": -r * w * s,
                "vy": r * w * c, "vz": 0.0, "afx": 0.0, "afy": 0.0, "afz": 0.0, "yaw": 0.0, "yaw_rate": 0.0}
        seq = (self.mav.seq + np.arange(len(known))) & 0xFF
        self.mav.seq = (self.mav.seq + len(known)) & 0xFF
        batch = encode(mavlink.MAVLink_set_position_target_local_ned_message, cols, seq, 245, 190)
        sent = send_each(self._fds[i], np.frombuffer(batch.data, np.uint8), batch.offsets, self._sockaddr[i])
        self.sent += int(np.count_nonzero(sent >= 0))

    def command(self, i: int, cmd: int, *p: float) -> None:
        q = list(p) + [0.0] * (7 - len(p))
        self.send(i, mavlink.MAVLink_command_long_message(sysid_of(i), 1, cmd, 0, *q))

    def _listen(self, port: int, key: int) -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        s.bind(("127.0.0.1", port))
        s.setblocking(False)
        self.sel.register(s, selectors.EVENT_READ, key)
        return s

    def flying_mask(self) -> NDArray[np.bool_]:
        """Per vehicle: its latest HEARTBEAT says armed, in the mode it flies the circle in."""
        mask: NDArray[np.bool_] = (self.custom_mode == self.flying_mode) & (self.base_mode & ARMED != 0)
        return mask

    def flying(self) -> int:
        return int(np.count_nonzero(self.flying_mask()))

    def to_ask(self) -> list[int]:
        """The vehicles not flying yet that have not been asked (armed, mode) in the last ASK_EVERY_MS of their own
        sim clock (ATTITUDE time_boot_ms), marked asked now: a fleet slowed down by other work gets as many requests
        per simulated second as a fast one, not a pile of commands per wall second that slows it down further."""
        due = ~self.flying_mask() & (self.t_boot - self._asked >= ASK_EVERY_MS)
        self._asked[due] = self.t_boot[due]
        return np.flatnonzero(due).tolist()

    def rtfs(self) -> NDArray[np.float64]:
        """Each vehicle's RTF in the window (NaN: fewer than MIN_RTF_SAMPLES samples)."""
        return self._track.slopes()

    def close(self) -> None:
        self.sel.close()
        for s in [*self.socks, *self.gcs]:
            s.close()


class Track:
    """Per vehicle the running sums of a least-squares fit d(sim)/d(wall) (robust to delivery jitter at the
    window's ends), times taken relative to each vehicle's first sample (no loss of precision in the sums)."""

    def __init__(self, n: int) -> None:
        self.w0 = np.full(n, np.nan)
        self.s0 = np.full(n, np.nan)
        self.sums = np.zeros((5, n))  # count, sum w, sum s, sum w^2, sum w s

    def add(self, idx: NDArray[np.int64], wall: float, sim: NDArray[np.float64]) -> None:
        first = np.isnan(self.w0[idx])
        self.w0[idx[first]] = wall
        self.s0[idx[first]] = sim[first]
        w = wall - self.w0[idx]
        s = sim - self.s0[idx]
        for row, x in enumerate((1.0, w, s, w * w, w * s)):
            self.sums[row, idx] += x

    def slopes(self) -> NDArray[np.float64]:
        c, sw, ss, sww, sws = self.sums
        den = c * sww - sw * sw
        with np.errstate(divide="ignore", invalid="ignore"):
            out: NDArray[np.float64] = np.where((c >= MIN_RTF_SAMPLES) & (den > 0), (c * sws - sw * ss) / den, np.nan)
        return out


class Phase(Enum):
    CONNECT = "connect"  # waiting for every vehicle's first datagram
    ARM = "arm"  # setpoints flowing, arm + OFFBOARD after 0.5 s of them
    GUIDED = "guided"  # arm + flying mode (ArduCopter: streams, GUIDED, takeoff) repeated until every vehicle flies
    WARMUP = "warmup"
    MEASURE = "measure"
    DONE = "done"


@dataclass(frozen=True)
class Ports:
    base: int  # this process's API peers: base + p(i) (the addressing rule)
    api_local: int  # the vehicles' API sockets
    gcs_local: int  # the vehicles' GCS sockets
    gcs: int  # this process's GCS port (of block 0; block b: gcs + b)

    @classmethod
    def free(cls, n: int) -> Ports:
        p = free_address_plan(n)
        return cls(p.base_port, p.api_local_base, p.gcs_local_base, p.gcs_port)

    def plan(self) -> AddressPlan:
        return AddressPlan(base_port=self.base, api_local_base=self.api_local, gcs_port=self.gcs,
                           gcs_local_base=self.gcs_local)  # fmt: skip


@dataclass(frozen=True)
class Snapshot:
    """Counters at one instant: the measurement is the difference of two."""

    wall: float
    api: int
    gcs: int
    sent: int
    fleet_cpu: float
    client_cpu: float
    rss_mb: float
    t_boot: NDArray[np.int64]

    @classmethod
    def take(cls, client: Client, fleet: psutil.Process, me: psutil.Process) -> Snapshot:
        # the fleet process and its workers (`sitl --processes K`); the view, if any, is not started here
        procs = [fleet, *fleet.children(recursive=True)]
        cpu = sum(t.user + t.system for t in (q.cpu_times() for q in procs))
        rss = sum(q.memory_info().rss for q in procs) / 2**20
        c = me.cpu_times()
        return cls(time.monotonic(), client.api_frames, client.gcs_frames, client.sent, cpu, c.user + c.system, rss,
                   client.t_boot.copy())  # fmt: skip


def _capped(extra: list[str], n: int) -> list[str]:
    """``extra`` with ``--processes K`` lowered to n for fleets of fewer than K vehicles (the 1-vehicle reference)."""
    out = list(extra)
    for j, arg in enumerate(out[:-1]):
        if arg == "--processes" and out[j + 1].isdigit():
            out[j + 1] = str(min(int(out[j + 1]), n))
    return out


def start_fleet(n: int, ports: Ports, speed: str, extra: list[str]) -> subprocess.Popen[str]:
    """`flycam-sitl sitl` with ``n`` vehicles, returned once it printed "fleet ready"."""
    extra = _capped(extra, n)
    cmd = [sys.executable, "-m", "flycam_sitl", "sitl", "--vehicles", str(n), "--base-port", str(ports.base),
           "--api-local-base", str(ports.api_local), "--gcs-local-base", str(ports.gcs_local),
           "--gcs-port", str(ports.gcs), "--speed", speed, "--log-level", "warning", *extra]  # fmt: skip
    err = open(os.environ.get("FLEET_BENCH_LOG", os.devnull), "w")  # noqa: SIM115 - closed with the process
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, text=True)
    assert proc.stdout is not None
    for line in proc.stdout:
        if line.startswith("fleet ready"):
            return proc
    proc.wait(10)
    raise RuntimeError(f"the fleet of {n} exited with {proc.returncode} before it was ready")


def stop_fleet(proc: subprocess.Popen[str], n: int) -> None:
    proc.terminate()
    try:
        out, _ = proc.communicate(timeout=10)
        for line in out.splitlines():
            if line.startswith("fleet stopped"):
                print(f"# n={n}: {line}", file=sys.stderr)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


class Schedule:
    """Setpoints at SP_RATE per vehicle, spread evenly over the period in slots of SP_SLOT: vehicle i is due at
    t_start + (cycle + i / n) / SP_RATE; each slot's due vehicles go out in one batch. A client that fell more than a
    period behind restarts the cycle from now (no burst)."""

    def __init__(self, n: int, t_start: float) -> None:
        self.n = n
        self.t_start = t_start
        self.period = 1.0 / SP_RATE
        self.cycle_start = t_start
        self.k = 0  # next vehicle due

    def _due_time(self) -> float:
        return self.cycle_start + self.k * self.period / self.n

    def send_due(self, client: Client, now: float) -> None:
        if self._due_time() > now:
            return
        if now - self._due_time() > self.period:
            self.cycle_start, self.k = now, 0
        idx: list[int] = []
        horizon = now + SP_SLOT  # the slot's later vehicles go out with this batch
        while self._due_time() <= horizon and len(idx) < self.n:
            idx.append(self.k)
            self.k += 1
            if self.k == self.n:
                self.cycle_start += self.period
                self.k = 0
        client.send_setpoints(idx, now - self.t_start)

    def wait(self) -> float:
        return max(0.0, min(self._due_time() - time.monotonic(), SP_SLOT))


def measured(n: int, client: Client, s0: Snapshot, s1: Snapshot) -> dict[str, object]:
    """The figures of one size from the snapshots at the start and end of its measurement window."""
    wall = s1.wall - s0.wall
    rtfs = client.rtfs()
    fitted = rtfs[np.isfinite(rtfs)]
    both = (s0.t_boot >= 0) & (s1.t_boot >= 0)
    ends = (s1.t_boot[both] - s0.t_boot[both]) / 1000.0 / wall
    cpu = (s1.fleet_cpu - s0.fleet_cpu) / wall
    rtf = round(float(fitted.mean()), 4) if len(fitted) else 0.0
    r: dict[str, object] = {
        "vehicles": n,
        "rtf": rtf,  # mean over the vehicles
        # the slowest vehicle; a vehicle without an RTF (too few ATTITUDEs in the window) counts as 0
        "rtf_min": round(float(fitted.min()), 4) if len(fitted) == n else 0.0,
        "rtf_vehicles": len(fitted),
        "rtf_endpoints": round(float(ends.mean()), 4) if len(ends) else 0.0,
        "api_msgs_per_vehicle": round((s1.api - s0.api) / wall / n, 1),
        "gcs_msgs_per_vehicle": round((s1.gcs - s0.gcs) / wall / n, 1),
        "setpoints_per_vehicle": round((s1.sent - s0.sent) / wall / n, 1),
        "cpu_percent_per_vehicle": round(100.0 * cpu / n, 3),
        # CPU per vehicle per simulated second (% of a core at RTF 1): comparable between runs that a busy machine
        # slowed down differently (the fleet's work is paced by sim time; only the 20 Hz setpoints are wall-paced)
        "cpu_percent_per_vehicle_per_rtf": round(100.0 * cpu / n / max(float(rtf), 1e-3), 3),
        "cpu_percent_total": round(100.0 * cpu, 1),
        "rss_mb": round(s1.rss_mb, 1),
        "rss_mb_per_vehicle": round(s1.rss_mb / n, 3),
        "client_cpu_percent": round(100.0 * (s1.client_cpu - s0.client_cpu) / wall, 1),
        "loadavg_1min": round(os.getloadavg()[0], 2),  # the machine is shared: context for noise
        "in_flying_mode": f"{client.flying()}/{n}",  # armed, in OFFBOARD (PX4) or GUIDED (ArduCopter)
        "scan_mismatches": client.scan_mismatches,
    }
    r["holds"] = holds(r)
    # fell behind on less than 80 % of a core: the machine was busy with other work, not the fleet at its limit
    r["cpu_starved"] = not r["holds"] and 100.0 * cpu < 80.0
    # this process could not feed 20 Hz setpoints: the figures then say more about the client than the fleet
    r["client_limited"] = float(r["setpoints_per_vehicle"]) < 0.95 * SP_RATE  # type: ignore[arg-type]
    return r


def holds(r: dict[str, object]) -> bool:
    return float(r["rtf_min"]) >= HOLD["rtf"] and float(r["api_msgs_per_vehicle"]) >= HOLD["api_msgs_per_vehicle"]  # type: ignore[arg-type]


def ask_streams_and_take_off(client: Client, i: int) -> None:
    """ArduCopter: streams off until asked; GUIDED, arm, NAV_TAKEOFF to 5 m (repeating is harmless)."""
    client.send(i, mavlink.MAVLink_request_data_stream_message(sysid_of(i), 1, mavlink.MAV_DATA_STREAM_ALL, 10, 1))
    for mid in (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION):
        client.command(i, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float(mid), 20_000.0)
    client.command(i, MAV_CMD_DO_SET_MODE, 1.0, float(COPTER_GUIDED))
    client.command(i, MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    client.command(i, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0)


def arm_all(client: Client, idx: list[int]) -> None:
    """Arm vehicles ``idx`` and put them in their flying mode (repeated by ``drive`` until every vehicle flies)."""
    for i in idx:
        if client.flying_mode[i] == COPTER_GUIDED:
            ask_streams_and_take_off(client, i)
        else:
            client.command(i, MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
            client.command(i, MAV_CMD_DO_SET_MODE, 1.0, 6.0, 0.0)  # custom, PX4 main mode 6 = OFFBOARD


def drive(n: int, client: Client, fleet: psutil.Process, duration: float, warmup: float) -> dict[str, object]:
    """Connect, arm and switch to OFFBOARD, warm up, measure: one size's phases, setpoints flowing throughout."""
    me = psutil.Process()
    t_start = time.monotonic()
    sched = Schedule(n, t_start)
    phase, t_phase = Phase.CONNECT, t_start
    s0: Snapshot | None = None
    while True:
        now = time.monotonic()
        sched.send_due(client, now)
        if phase is Phase.CONNECT and all(a is not None for a in client.addr):
            phase, t_phase = Phase.ARM, now
        elif phase is Phase.CONNECT and now - t_phase > CONNECT_TIMEOUT_S:
            raise RuntimeError(f"vehicles did not all speak within {CONNECT_TIMEOUT_S:g} s")
        elif phase is Phase.ARM and now - t_phase > 0.5:  # OFFBOARD needs setpoints already flowing
            arm_all(client, client.to_ask())
            phase, t_phase = Phase.GUIDED, now
        elif phase is Phase.GUIDED and now - t_phase > 0.1:  # pre-arm checks pass after a few s: ask again
            if client.flying() == n or now - t_start > CONNECT_TIMEOUT_S:
                phase, t_phase = Phase.WARMUP, now + 5.0  # + the climb to 5 m
            else:
                arm_all(client, client.to_ask())
                t_phase = now
        elif phase is Phase.WARMUP and now - t_phase >= warmup:
            s0 = Snapshot.take(client, fleet, me)
            client.recording = True
            phase, t_phase = Phase.MEASURE, now
        elif phase is Phase.MEASURE and now - t_phase >= duration:
            assert s0 is not None
            return measured(n, client, s0, Snapshot.take(client, fleet, me))
        client.poll(sched.wait())


def run_size(n: int, duration: float, warmup: float, speed: str, extra: list[str] | None = None,
             autopilot: str = "px4") -> dict[str, object]:  # fmt: skip
    """One fleet of ``n`` vehicles: start it, drive it, stop it."""
    ports = Ports.free(n)
    client = Client(n, ports.plan())
    kinds = autopilot.split(",")
    client.flying_mode[:] = [COPTER_GUIDED if kinds[i % len(kinds)] == "ardupilot" else PX4_OFFBOARD
                             for i in range(n)]  # fmt: skip
    try:
        proc = start_fleet(n, ports, speed, [*(extra or []), "--autopilot", autopilot])
        try:
            return {**drive(n, client, psutil.Process(proc.pid), duration, warmup), "autopilot": autopilot}
        finally:
            stop_fleet(proc, n)
    finally:
        client.close()


def sweep(sizes: list[int], args: argparse.Namespace) -> list[dict[str, object]]:
    """The sizes in order, the 1-vehicle reference first; stops after the first size that does not hold."""
    results = []
    for n in steps([1, *(s for s in sizes if s != 1)], "fleet", "vehicles "):
        r = run_size(n, args.duration, args.warmup, args.speed, shlex.split(args.sitl_args), args.autopilot)
        print(json.dumps(r), flush=True)
        results.append(r)
        if not r["holds"] and not args.all_sizes:
            break
    return results


def summarise(results: list[dict[str, object]], cal: Calibration) -> dict[str, object]:
    one = results[0]
    base = max(float(one["cpu_percent_per_vehicle"]), 1e-9)  # type: ignore[arg-type]
    for r in results:
        r["cpu_per_vehicle_vs_1"] = round(float(r["cpu_percent_per_vehicle"]) / base, 4)  # type: ignore[arg-type]
    held = [r for r in results if r["holds"]]
    top = max(held, key=lambda r: int(r["vehicles"]), default=None)  # type: ignore[call-overload]
    # a size that holds on less than one core says nothing about more vehicles: count at least one core
    per_core = (round(int(top["vehicles"]) / max(float(top["cpu_percent_total"]) / 100.0, 1.0), 1)  # type: ignore[call-overload, arg-type]
                if top else 0.0)
    shares = {f"cpu_per_vehicle_{r['vehicles']}": float(r["cpu_percent_per_vehicle"]) / 100.0 for r in results}  # type: ignore[arg-type]
    return {
        "benchmark": "fleet",
        "cores": os.cpu_count(),
        "results": results,
        "largest_size_held": int(top["vehicles"]) if top else 0,  # type: ignore[call-overload]
        "vehicles_held_per_core": per_core,  # the largest size held / cores of CPU its fleet process used (>= 1)
        # False: every size held (or the first that did not was starved of CPU by other work), so the limit lies
        # beyond the sweep or was not measured, and vehicles_held_per_core is a lower bound
        "limit_found": any(not r["holds"] and not r["cpu_starved"] for r in results),
        "cpu_per_vehicle_vs_1": {str(r["vehicles"]): r["cpu_per_vehicle_vs_1"] for r in results},
        "hold": HOLD,
        "bar": BAR,
        "bar_met": met(results, BAR),
        "goal": GOAL,
        "goal_met": met(results, GOAL),
        "verdict": verdict(results, top),
        **normalised(cal, Basis.PYTHON, rates={"vehicles_held_per_core": per_core}, shares=shares),
    }


def met(results: list[dict[str, object]], bar: dict[str, float]) -> bool:
    """Some size of at least ``bar["vehicles"]`` held (RTF and messages per vehicle)."""
    return any(int(r["vehicles"]) >= bar["vehicles"] and r["holds"] for r in results)  # type: ignore[call-overload]


def verdict(results: list[dict[str, object]], top: dict[str, object] | None) -> str:
    """One line: the largest size held and whether issue 12's bar and goal are met in this run."""
    held = int(top["vehicles"]) if top else 0  # type: ignore[call-overload]
    starved = [r["vehicles"] for r in results if r["cpu_starved"]]
    words = [f"largest size held: {held} vehicles",
             f"bar ({BAR['vehicles']:g} vehicles): {'met' if met(results, BAR) else 'NOT met'}",
             f"goal ({GOAL['vehicles']:g} vehicles): {'met' if met(results, GOAL) else 'NOT met'}"]  # fmt: skip
    if starved:
        words.append(f"starved of CPU by other work at {starved} (not the fleet's limit)")
    return "; ".join(words)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default=DEFAULT_SIZES, help="fleet sizes in order (1 is always run first)")
    ap.add_argument("--all-sizes", action="store_true", help="do not stop after the first size that does not hold")
    ap.add_argument("--duration", type=float, default=10.0, help="measurement window per size (s)")
    ap.add_argument("--warmup", type=float, default=3.0, help="flight before the window (s)")
    ap.add_argument("--speed", default="1")
    ap.add_argument("--sitl-args", default="", help="extra arguments for `flycam-sitl sitl`, one string")
    ap.add_argument("--autopilot", default="px4", help="px4, ardupilot or a comma list cycling over the fleet")
    args = ap.parse_args()
    try:
        sizes = [int(s) for s in args.sizes.split(",")]
    except ValueError:
        ap.error(f"--sizes: expected comma-separated integers, got {args.sizes!r}")
    if any(s < 1 for s in sizes):
        ap.error("--sizes: every size must be >= 1")
    cal = Calibration.measure()
    print(cal.line(), file=sys.stderr, flush=True)
    results = sweep(sizes, args)
    cal = cal.again()
    print(cal.line(), file=sys.stderr)
    print(json.dumps(summarise(results, cal)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
