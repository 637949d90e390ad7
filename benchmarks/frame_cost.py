"""CPU cost of a fleet frame in process, receive side included (CPU time: robust on a loaded machine).

A real Fleet of N PX4 vehicles (not started: no real-time loop), every vehicle armed and in OFFBOARD, both links,
default rates. A client in this process holds one UDP socket per vehicle on its API port and the GCS ports, as
benchmarks/fleet.py does: per frame it sends a SET_POSITION_TARGET_LOCAL_NED datagram to a fifth of the vehicles
(20 Hz each at the default 10 ms frame; one batch_encode call, one sendto per vehicle, over loopback), then the fleet
polls its sockets (``Fleet._poll(0)``: receive, decode, answer) and steps one frame (``Fleet.step_frame``: the
batched setpoints applied, physics, timers, telemetry, flushes); then the client reads and drops every datagram that
came back. The fleet's CPU (``time.thread_time`` around its two calls) and the client's are reported apart, per frame
and as % of a core per vehicle at real time (frame = 10 ms of sim time), best of ``--chunks`` chunks of
``--frames`` frames after a warm-up; plus the calibration of benchmarks/calibration.py before and after.

With ``--trees A,B`` each size runs in one process per source tree (``PYTHONPATH`` = the tree), their chunks
alternated, the order flipped every round: both trees meet the same machine, which a shared machine's load changes
from minute to minute; it prints per tree the median fleet and client CPU per frame and the median of the per-round
ratios to the first tree.

    python benchmarks/frame_cost.py [--sizes 1,300,700,1000] [--frames 100] [--chunks 5] [--trees BEFORE,AFTER]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from calibration import Basis, Calibration, normalised
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.addressing import blocks
from flycam_sitl.adapters.mavlink.batch_encode import encode
from flycam_sitl.adapters.mavlink.modes import FlightMode
from flycam_sitl.adapters.ports import free_address_plan
from flycam_sitl.apps.sitl import Fleet, FleetConfig

SP_EVERY = 5  # frames between two setpoints of one vehicle (20 Hz at 100 Hz frames)


class Client:
    """One socket per vehicle's API peer and one per GCS block, all in this process."""

    def __init__(self, fleet: Fleet) -> None:
        cfg = fleet.config
        self.n = n = fleet.n
        self.socks = [self._listen(fleet.address(i).api_port) for i in range(n)]
        self.gcs = [self._listen(cfg.gcs_port + b) for b in range(blocks(n))]
        self.targets = [("127.0.0.1", fleet.address(i).api_local) for i in range(n)]
        self.sysid = np.array([fleet.address(i).sysid for i in range(n)], np.int64)
        self.seq = 0
        self.received = 0

    @staticmethod
    def _listen(port: int) -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        s.bind(("127.0.0.1", port))
        s.setblocking(False)
        return s

    def send(self, frame: int) -> None:
        idx = np.arange(frame % SP_EVERY, self.n, SP_EVERY)
        if not len(idx):
            return
        ph = 0.01 * frame + idx
        c, s = np.cos(ph), np.sin(ph)
        cols = {"time_boot_ms": 0, "target_system": self.sysid[idx], "target_component": 1, "coordinate_frame": 1,
                "type_mask": 2496, "x": 3 * c, "y": 3 * s, "z": -5.0, "vx": -0.6 * s, "vy": 0.6 * c, "vz": 0.0,
                "afx": 0.0, "afy": 0.0, "afz": 0.0, "yaw": 0.0, "yaw_rate": 0.0}  # fmt: skip
        seq = (self.seq + np.arange(len(idx))) & 0xFF
        self.seq = (self.seq + len(idx)) & 0xFF
        frames = encode(mavlink.MAVLink_set_position_target_local_ned_message, cols, seq, 245, 190).frames()
        for i, buf in zip(idx.tolist(), frames, strict=True):
            self.socks[i].sendto(buf, self.targets[i])

    def drain(self) -> None:
        for s in (*self.socks, *self.gcs):
            while True:
                try:
                    s.recv(65535)
                except BlockingIOError:
                    break
                self.received += 1

    def close(self) -> None:
        for s in (*self.socks, *self.gcs):
            s.close()


def _fleet(n: int, extra: dict[str, object], tries: int = 5) -> Fleet:
    """A fleet on a free block of ports (another job may take a port between the check and the bind: try again)."""
    for k in range(tries):
        try:
            plan = free_address_plan(n)  # the suites of a busy machine hold many ports: search again
        except OSError:
            if k == tries - 1:
                raise
            continue
        cfg = FleetConfig(vehicles=n, base_port=plan.base_port, gcs_port=plan.gcs_port,
                          api_local_base=plan.api_local_base, gcs_local_base=plan.gcs_local_base, speed=math.inf,
                          **extra)  # type: ignore[arg-type]  # fmt: skip
        try:
            return Fleet(cfg)
        except OSError:
            if k == tries - 1:
                raise
    raise AssertionError("unreachable")


def _chunk(fleet: Fleet, client: Client, frames: int) -> tuple[float, float]:
    """Fleet and client CPU seconds over ``frames`` frames."""
    cf = cc = 0.0
    for _ in range(frames):
        t0 = time.thread_time()
        client.send(fleet.frame)
        t1 = time.thread_time()
        fleet._poll(0)
        fleet.step_frame()
        t2 = time.thread_time()
        client.drain()
        t3 = time.thread_time()
        cf += t2 - t1
        cc += (t1 - t0) + (t3 - t2)
    return cf, cc


def _ready(n: int, warm: int, tries: int = 5) -> tuple[Fleet, Client]:
    for k in range(tries):  # another job may take one of the client's ports too
        fleet = _fleet(n, {})
        try:
            client = Client(fleet)
            break
        except OSError:
            fleet.close()
            if k == tries - 1:
                raise
    _chunk(fleet, client, 120)  # preflight checks pass after 1 s of sim time; peers learned
    for v in fleet.vehicles:
        v.armed = True
        v.mode = FlightMode.OFFBOARD
    _chunk(fleet, client, warm)
    return fleet, client


def measure(n: int, frames: int, chunks: int, warm: int) -> dict[str, object]:
    fleet, client = _ready(n, warm)
    try:
        best_f = best_c = math.inf
        for _ in range(chunks):
            cf, cc = _chunk(fleet, client, frames)
            best_f, best_c = min(best_f, cf / frames), min(best_c, cc / frames)
        rows = fleet.inbound.batched_rows
        return {"vehicles": n, "fleet_us_per_frame": round(best_f * 1e6, 1),
                "fleet_pct_core_per_vehicle": round(100 * best_f / fleet.frame_dt / n, 4),
                "client_us_per_frame": round(best_c * 1e6, 1), "batched_setpoint_rows": rows,
                "datagrams_back": client.received}  # fmt: skip
    finally:
        client.close()
        fleet.close()


def serve(n: int, frames: int, warm: int) -> None:
    """``--serve``: one fleet, a chunk per "chunk" line on stdin, its fleet and client us per frame on stdout."""
    fleet, client = _ready(n, warm)
    try:
        print("ready", flush=True)
        for line in sys.stdin:
            if line.strip() != "chunk":
                break
            cf, cc = _chunk(fleet, client, frames)
            print(json.dumps([cf / frames * 1e6, cc / frames * 1e6]), flush=True)
    finally:
        client.close()
        fleet.close()


def paired(trees: list[str], n: int, frames: int, chunks: int, warm: int) -> dict[str, object]:
    """The same size in one ``--serve`` process per tree, their chunks alternated (the order flipped every round),
    so that both trees meet the same machine; per tree the median fleet and client us per frame, and the median of
    the per-round ratios tree / first tree."""
    procs = []
    for tree in trees:
        cmd = [sys.executable, str(Path(tree) / "benchmarks" / "frame_cost.py"), "--serve", str(n), "--frames",
               str(frames), "--warm", str(warm)]  # fmt: skip
        env = {**os.environ, "PYTHONPATH": tree}
        procs.append(subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env))
        out = procs[-1].stdout
        assert out is not None and out.readline().strip() == "ready", "a --serve process failed"  # then the next
    try:
        got: list[list[list[float]]] = [[] for _ in trees]
        for c in range(chunks):
            order = range(len(trees)) if c % 2 == 0 else reversed(range(len(trees)))
            for k in order:
                p = procs[k]
                assert p.stdin is not None and p.stdout is not None
                p.stdin.write("chunk\n")
                p.stdin.flush()
                got[k].append(json.loads(p.stdout.readline()))
    finally:
        for p in procs:
            if p.stdin is not None:
                p.stdin.close()
            p.wait(60)
    fleet = [np.array([g[0] for g in runs]) for runs in got]
    client = [np.array([g[1] for g in runs]) for runs in got]
    return {"vehicles": n, "trees": trees, "chunks": chunks,
            "fleet_us_per_frame_median": [round(float(np.median(f)), 1) for f in fleet],
            "fleet_pct_core_per_vehicle_median": [round(float(np.median(f)) / 1e4 / 1e-2 / n, 4) for f in fleet],
            "client_us_per_frame_median": [round(float(np.median(c)), 1) for c in client],
            "fleet_ratio_to_first": [round(float(np.median(f / fleet[0])), 3) for f in fleet],
            "loadavg_1min": round(os.getloadavg()[0], 2)}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="1,300,700,1000")
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--chunks", type=int, default=5)
    ap.add_argument("--warm", type=int, default=100)
    ap.add_argument("--serve", type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument("--trees", default="", help="comma list of source trees: each size run in one process per "
                    "tree, their chunks alternated (before/after comparisons on a busy machine)")  # fmt: skip
    args = ap.parse_args()
    if args.serve:
        serve(args.serve, args.frames, args.warm)
        return
    cal = Calibration.measure()
    sizes = [int(s) for s in args.sizes.split(",")]
    if args.trees:
        trees = [str(Path(t).resolve()) for t in args.trees.split(",")]
        for n in sizes:
            print(json.dumps(paired(trees, n, args.frames, args.chunks, args.warm)), flush=True)
        print(cal.again().line())
        return
    rows = [measure(n, args.frames, args.chunks, args.warm) for n in sizes]
    for r in rows:
        print(json.dumps(r), flush=True)
    cal = cal.again()
    print(cal.line())
    shares = {f"fleet_share_per_vehicle_{r['vehicles']}": float(r["fleet_pct_core_per_vehicle"]) / 100 for r in rows}  # type: ignore[arg-type]
    print(json.dumps({"benchmark": "frame_cost", "rows": rows, **normalised(cal, Basis.PYTHON, shares=shares)}))


if __name__ == "__main__":
    main()
