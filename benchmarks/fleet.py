"""Fleet benchmark: N vehicles in a `flycam-sitl sitl` subprocess, setpoints at 20 Hz per vehicle from this process.

Measured from outside the fleet process:
- real-time factor: advance of the vehicles' ATTITUDE.time_boot_ms (sim clock) over wall time;
- delivered MAVLink messages per vehicle per second on the API link (and on the GCS link);
- CPU % per vehicle and RSS of the fleet process (psutil);
- setpoints sent per vehicle per second.
Every vehicle is armed and switched to OFFBOARD first, then flies a slow circle at 5 m from position+velocity
setpoints. Prints one JSON object per fleet size, and the summary JSON object on the last line.

    python benchmarks/fleet.py [--sizes 10,50,100,200] [--duration 10] [--warmup 3]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import selectors
import socket
import subprocess
import sys
import time

import psutil
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.tlog import split_frames
from flycam_sitl.adapters.ports import free_udp_block

SP_RATE = 20.0
BAR = {"vehicles": 100, "rtf": 0.98, "api_msgs_per_vehicle": 115.0}




class Client:
    """All vehicles' API-link peers (one socket per vehicle, like N MAVSDK instances) plus the GCS port."""

    def __init__(self, n: int, base: int, gcs: int) -> None:
        self.n = n
        self.sel = selectors.DefaultSelector()
        self.socks = []
        for i in range(n):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            s.bind(("127.0.0.1", base + i))
            s.setblocking(False)
            self.socks.append(s)
            self.sel.register(s, selectors.EVENT_READ, i)
        g = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        g.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        g.bind(("127.0.0.1", gcs))
        g.setblocking(False)
        self.sel.register(g, selectors.EVENT_READ, -1)
        self.gcs = g
        self.addr: list[tuple[str, int] | None] = [None] * n
        self.mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
        self.dec = mavlink.MAVLink(None)
        self.dec.robust_parsing = True
        self.api_frames = 0
        self.gcs_frames = 0
        self.sent = 0
        self.t_boot: dict[int, int] = {}  # vehicle -> latest ATTITUDE.time_boot_ms
        self.custom_mode = [0] * n
        self.armed = [False] * n
        self.recording = False
        self.track: dict[int, list[tuple[float, float]]] = {}  # vehicle -> (wall, sim) samples in the window
        self.sample = set(range(0, n, max(1, n // 10)))  # vehicles whose frames are fully decoded

    def send(self, i: int, msg: mavlink.MAVLink_message) -> None:
        a = self.addr[i]
        if a is None:
            return
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        try:
            self.socks[i].sendto(buf, a)
            self.sent += 1
        except OSError:
            pass

    def poll(self, timeout: float) -> None:
        for key, _ in self.sel.select(timeout):
            i = key.data
            sock = key.fileobj
            for _ in range(256):
                try:
                    data, addr = sock.recvfrom(65535)  # type: ignore[union-attr]
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    continue
                if i < 0:
                    self.gcs_frames += len(split_frames(data))
                    continue
                self.addr[i] = addr
                if i in self.sample:
                    msgs = self.dec.parse_buffer(data) or []
                    self.api_frames += len(msgs)
                    for m in msgs:
                        t = m.get_type()
                        if t == "ATTITUDE":
                            self.t_boot[i] = m.time_boot_ms
                            if self.recording:
                                self.track.setdefault(i, []).append((time.monotonic(), m.time_boot_ms / 1000.0))
                        elif t == "HEARTBEAT":
                            self.custom_mode[i] = m.custom_mode
                            self.armed[i] = bool(m.base_mode & 128)
                else:
                    self.api_frames += len(split_frames(data))

    def setpoint(self, i: int, t: float) -> mavlink.MAVLink_message:
        w = 0.2
        r = 3.0
        ph = t * w + i
        x, y = r * math.cos(ph), r * math.sin(ph)
        vx, vy = -r * w * math.sin(ph), r * w * math.cos(ph)
        return mavlink.MAVLink_set_position_target_local_ned_message(
            0, i + 1, 1, 1, 2496, x, y, -5.0, vx, vy, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        )

    def command(self, i: int, cmd: int, *p: float) -> None:
        q = list(p) + [0.0] * (7 - len(p))
        self.send(i, mavlink.MAVLink_command_long_message(i + 1, 1, cmd, 0, *q))


def slope(pts: list[tuple[float, float]]) -> float:
    """Least-squares d(sim)/d(wall): robust to delivery jitter at the window's ends."""
    n = len(pts)
    mw = sum(p[0] for p in pts) / n
    ms = sum(p[1] for p in pts) / n
    num = sum((w - mw) * (s - ms) for w, s in pts)
    den = sum((w - mw) ** 2 for w, _ in pts)
    return num / den if den > 0 else 0.0


def run_size(n: int, duration: float, warmup: float, speed: str, envelope: int = 1) -> dict[str, float]:
    blk = free_udp_block(3 * n + 1)
    base, api_local, gcs_local, gcs = blk, blk + n, blk + 2 * n, blk + 3 * n
    client = Client(n, base, gcs)
    cmd = [sys.executable, "-m", "flycam_sitl", "sitl", "--vehicles", str(n), "--base-port", str(base),
           "--api-local-base", str(api_local), "--gcs-local-base", str(gcs_local), "--gcs-port", str(gcs),
           "--speed", speed, "--log-level", "warning"]  # fmt: skip
    err = open(os.environ.get("FLEET_BENCH_LOG", os.devnull), "w")  # noqa: SIM115 - closed with the process
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, text=True)
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            if line.startswith("fleet ready"):
                break
        ps = psutil.Process(proc.pid)
        me = psutil.Process()
        t_start = time.monotonic()
        next_sp = [t_start + k / (SP_RATE * n) for k in range(n)]
        period = 1.0 / SP_RATE
        phase = "connect"
        t_phase = t_start
        m0: dict[str, float] = {}
        result: dict[str, float] = {}
        while True:
            now = time.monotonic()
            # setpoints, spread evenly over the period
            for i in range(n):
                if next_sp[i] <= now:
                    client.send(i, client.setpoint(i, now - t_start))
                    next_sp[i] += period
                    if next_sp[i] < now:
                        next_sp[i] = now + period
            if phase == "connect" and all(a is not None for a in client.addr):
                phase, t_phase = "arm", now
            elif phase == "arm" and now - t_phase > 0.5:
                for i in range(n):
                    if not envelope:  # FC_ENVELOPE = 0 (INT32 0 has the bit pattern of 0.0)
                        client.send(i, mavlink.MAVLink_param_set_message(i + 1, 1, b"FC_ENVELOPE", 0.0,
                                                                         mavlink.MAV_PARAM_TYPE_INT32))  # fmt: skip
                    client.command(i, 400, 1.0)
                    client.command(i, 176, 1.0, 6.0, 0.0)
                phase, t_phase = "warmup", now
            elif phase == "warmup" and now - t_phase >= warmup:
                cpu = ps.cpu_times()
                mc = me.cpu_times()
                m0 = {"client_cpu": mc.user + mc.system,
                      "wall": now, "api": client.api_frames, "gcs": client.gcs_frames, "sent": client.sent,
                      "cpu": cpu.user + cpu.system, "tboot": dict(client.t_boot)}  # type: ignore[dict-item]
                client.recording = True
                phase, t_phase = "measure", now
            elif phase == "measure" and now - t_phase >= duration:
                cpu = ps.cpu_times()
                mc = me.cpu_times()
                wall = now - m0["wall"]
                tb0: dict[int, int] = m0["tboot"]  # type: ignore[assignment]
                rtfs = [slope(pts) for pts in client.track.values() if len(pts) > 10]
                ends = [(client.t_boot[i] - tb0[i]) / 1000.0 / wall for i in tb0 if i in client.t_boot]
                offboard = sum(1 for i in client.sample if client.custom_mode[i] == 0x60000 and client.armed[i])
                result = {
                    "vehicles": n,
                    "rtf": round(sum(rtfs) / max(len(rtfs), 1), 4),
                    "rtf_endpoints": round(sum(ends) / max(len(ends), 1), 4),
                    "api_msgs_per_vehicle": round((client.api_frames - m0["api"]) / wall / n, 1),
                    "gcs_msgs_per_vehicle": round((client.gcs_frames - m0["gcs"]) / wall / n, 1),
                    "setpoints_per_vehicle": round((client.sent - m0["sent"]) / wall / n, 1),
                    "cpu_percent_per_vehicle": round(100.0 * (cpu.user + cpu.system - m0["cpu"]) / wall / n, 3),
                    "cpu_percent_total": round(100.0 * (cpu.user + cpu.system - m0["cpu"]) / wall, 1),
                    "rss_mb": round(ps.memory_info().rss / 2**20, 1),
                    "rss_mb_per_vehicle": round(ps.memory_info().rss / 2**20 / n, 3),
                    "client_cpu_percent": round(100.0 * (mc.user + mc.system - m0["client_cpu"]) / wall, 1),
                    "loadavg_1min": round(os.getloadavg()[0], 2),  # the machine is shared: context for noise
                    "sampled_in_offboard": f"{offboard}/{len(client.sample)}",  # type: ignore[dict-item]
                }
                break
            elif phase == "connect" and now - t_phase > 30:
                raise RuntimeError("vehicles did not all speak within 30 s")
            nxt = min(next_sp)
            client.poll(max(0.0, min(nxt - time.monotonic(), 0.005)))
        return result
    finally:
        proc.terminate()
        try:
            out, _ = proc.communicate(timeout=10)
            for line in out.splitlines():
                if line.startswith("fleet stopped"):
                    print(f"# n={n}: {line}", file=sys.stderr)
        except subprocess.TimeoutExpired:
            proc.kill()
        client.sel.close()
        for s in client.socks:
            s.close()
        client.gcs.close()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="10,50,100,200")
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--warmup", type=float, default=3.0)
    ap.add_argument("--speed", default="1")
    ap.add_argument("--envelope", type=int, choices=(0, 1), default=1, help="FC_ENVELOPE of every vehicle")
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    results = []
    for n in sizes:
        r = run_size(n, args.duration, args.warmup, args.speed, args.envelope) | {"envelope": args.envelope}
        print(json.dumps(r), flush=True)
        results.append(r)
    bar = next((r for r in results if r["vehicles"] == BAR["vehicles"]), None)
    summary = {
        "benchmark": "fleet",
        "cores": os.cpu_count(),
        "results": results,
        "bar": BAR,
        "bar_met": bool(
            bar and bar["rtf"] >= BAR["rtf"] and bar["api_msgs_per_vehicle"] >= BAR["api_msgs_per_vehicle"]
        ),
    }
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
