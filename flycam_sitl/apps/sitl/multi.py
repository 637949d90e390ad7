"""``flycam-sitl sitl --processes K``: one fleet of N vehicles flown by K worker processes (issue 12 §2).

The parent splits the vehicles into K contiguous ranges (sizes differing by at most one) and starts one worker per
range with subprocess exec (``python -m flycam_sitl.apps.sitl.worker``: no fork, the parent opens no socket). Worker
k is a one-process fleet of vehicles first_k .. first_k + n_k - 1 (FleetConfig ``first_vehicle``): each vehicle has
the ports, sysid, block, spawn point, random streams and tlog name it has in one process. The parent owns the truth
and status blocks (one of each, all N rows, a seqlock per worker: shm_parts.py), prints the fleet's address lines
and ``fleet ready`` once every worker is ready, then gives every worker the same start time, so their sim clocks run
together (each paces itself against the wall clock, and waits for the slowest when it is a frame ahead:
shm_parts.Pacer, so an overloaded worker slows the whole fleet, as in one process). SIGINT/SIGTERM are forwarded; the
parent exits when every worker has exited (0, or 1 if any failed; a failed worker stops the others).

Default K (:func:`default_processes`): 1 below 50 vehicles, else ``min(cores, N // 25)``: one process holds 25
vehicles in real time on a loaded core with room to spare (docs/mavlink.md "Performance"), a split below that only
adds processes, and more workers than cores would share cores (each worker's loop wants its own).
"""

from __future__ import annotations

import dataclasses
import math
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import IO, TYPE_CHECKING

from flycam_sitl.adapters.mavlink import addressing
from flycam_sitl.apps import parent_death
from flycam_sitl.apps.sitl.config import FleetConfig
from flycam_sitl.apps.sitl.worker import WorkerSpec

if TYPE_CHECKING:
    from flycam_sitl.apps.sitl.status import StatusWriter
    from flycam_sitl.apps.sitl.truth import TruthWriter

SPLIT_FROM = 50  # vehicles: below this the default is one process
PER_PROCESS = 25  # vehicles: the default gives no worker fewer than this
READY_TIMEOUT_S = 120.0  # a first run also compiles the physics kernels
START_DELAY_S = 0.1  # from "go" to the common start time


def cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def default_processes(n: int, available: int | None = None) -> int:
    """The number of worker processes `sitl` uses for n vehicles without --processes (module doc)."""
    if n < SPLIT_FROM:
        return 1
    return max(1, min(available or cores(), n // PER_PROCESS))


def split(n: int, k: int) -> tuple[tuple[int, int], ...]:
    """(first, count) of k contiguous ranges covering 0 .. n - 1, the first n % k one vehicle longer."""
    size, extra = divmod(n, k)
    out, first = [], 0
    for j in range(k):
        count = size + (j < extra)
        out.append((first, count))
        first += count
    return tuple(out)


def part_config(cfg: FleetConfig, first: int, count: int) -> FleetConfig:
    """The FleetConfig of the worker flying vehicles first .. first + count - 1 of the fleet ``cfg``."""
    spawn = None if cfg.spawn is None else cfg.spawn[first : first + count]
    return dataclasses.replace(cfg, vehicles=count, first_vehicle=first, fleet_size=cfg.vehicles, spawn=spawn,
                               truth_shm=None, processes=1)  # fmt: skip


CLOCK_LINE = "clock: sim t = 0 at UTC"  # printed when the loop starts (fly --restart-sitl reads it)


def clock_line(unix_start: float) -> str:
    return f"{CLOCK_LINE} {unix_start:.6f}"


def ready_line(cfg: FleetConfig, airframe: str, processes: int = 1) -> str:
    speed = "max" if math.isinf(cfg.speed) else f"{cfg.speed:g}"
    more = f", {processes} processes" if processes > 1 else ""
    return (f"fleet ready: {cfg.vehicles} vehicles ({','.join(cfg.autopilot)}), airframe {airframe}, "
            f"physics {cfg.physics_rate:g} Hz, frame {cfg.frame_dt * 1000:g} ms, speed {speed}{more}")  # fmt: skip


def stopped_line(t: float, wall: float, overruns: int) -> str:
    return f"fleet stopped: sim {t:.2f} s in {wall:.2f} s wall (RTF {t / max(wall, 1e-9):.3f}), {overruns} overruns"


@dataclass
class Worker:
    part: int
    first: int
    count: int
    proc: subprocess.Popen[bytes]
    lines: list[str] = field(default_factory=list)
    ready: threading.Event = field(default_factory=threading.Event)

    def pump(self) -> None:
        assert self.proc.stdout is not None
        for raw in self.proc.stdout:
            line = raw.decode(errors="replace").rstrip("\n")
            self.lines.append(line)
            if line == "ready":
                self.ready.set()
        self.ready.set()  # EOF: it exited

    def stopped(self) -> tuple[float, float, int] | None:
        for line in self.lines:
            parts = line.split()
            if len(parts) == 4 and parts[0] == "stopped":
                return float(parts[1]), float(parts[2]), int(parts[3])
        return None


class Workers:
    """The K worker processes of one fleet and the blocks they write. ``start()``, ``go()``, ``wait()``, ``close()``."""

    def __init__(self, cfg: FleetConfig, k: int, log_level: str = "info") -> None:
        self.cfg = cfg
        self.parts = split(cfg.vehicles, k)
        self.log_level = log_level
        self.workers: list[Worker] = []
        self._blocks: list[TruthWriter | StatusWriter] = []

    def start(self, stop: threading.Event, timeout: float = READY_TIMEOUT_S) -> str | None:
        """Create the blocks, start every worker, wait for all to be ready (or ``stop``); None, or why the fleet did
        not start."""
        from flycam_sitl.apps.sitl.status import StatusWriter
        from flycam_sitl.apps.sitl.truth import TruthWriter

        cfg = self.cfg
        # the workers need the truth block (their clocks meet there): a private one without --truth-shm
        name, n = cfg.truth_shm or f"flycam_sitl_{os.getpid()}", cfg.vehicles
        self._blocks.append(TruthWriter(name, n, cfg.spawn_points(), cfg.sysid_base, self.parts))
        self._blocks.append(StatusWriter(name, n, self.parts))
        cmd = [sys.executable, "-m", "flycam_sitl.apps.sitl.worker"]
        for k, (first, count) in enumerate(self.parts):
            spec = WorkerSpec(part_config(cfg, first, count), k, name, self.log_level)
            proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=parent_death.child_env())
            w = Worker(k, first, count, proc)
            self.workers.append(w)
            threading.Thread(target=w.pump, daemon=True).start()
            self._send(w, spec.encode())
        deadline = time.monotonic() + timeout
        while not stop.is_set() and time.monotonic() < deadline and not all(w.ready.is_set() for w in self.workers):
            stop.wait(0.05)
        for w in self.workers:
            if stop.is_set():
                return None
            if not w.ready.is_set() or "ready" not in w.lines:
                try:
                    what = f"exited with {w.proc.wait(5.0 if w.ready.is_set() else 0.0)}"
                except subprocess.TimeoutExpired:
                    what = f"not ready within {timeout:g} s"
                return f"worker {w.part} (vehicles {w.first}..{w.first + w.count - 1}) {what}"
        return None

    def _send(self, w: Worker, data: bytes) -> None:
        stdin: IO[bytes] | None = w.proc.stdin
        try:
            if stdin is not None:
                stdin.write(data)
                stdin.flush()
        except (BrokenPipeError, ValueError):  # it died; wait() reports it
            pass

    def go(self) -> float:
        """Start every worker's loop at the same CLOCK_MONOTONIC instant; returns the UTC of their sim t = 0."""
        t0 = time.monotonic() + START_DELAY_S
        unix0 = self.cfg.unix_start_at(time.time() + START_DELAY_S)
        for w in self.workers:
            self._send(w, f"go {t0!r} {unix0!r}\n".encode())
        return unix0

    def signal(self, signum: int) -> None:
        for w in self.workers:
            if w.proc.poll() is None:
                w.proc.send_signal(signum)

    def wait(self, stop: threading.Event) -> int:
        """Until every worker has exited: 0, or 1 if any failed (which stops the others). ``stop`` set: SIGTERM."""
        stopping = False
        while any(w.proc.poll() is None for w in self.workers):
            if not stopping and (stop.is_set() or any(w.proc.returncode is not None for w in self.workers)):
                self.signal(signal.SIGTERM)
                stopping = True
            stop.wait(0.05)
        return 0 if all(w.proc.returncode == 0 for w in self.workers) else 1

    def summary(self) -> str:
        got = [s for w in self.workers if (s := w.stopped()) is not None]
        if not got:
            return stopped_line(0.0, 0.0, 0)
        return stopped_line(min(s[0] for s in got), max(s[1] for s in got), sum(s[2] for s in got))

    def close(self, timeout: float = 10.0) -> None:
        for w in self.workers:
            if w.proc.stdin is not None:
                try:
                    w.proc.stdin.close()  # EOF: a worker still waiting for "go", or running, stops
                except BrokenPipeError:
                    pass
        deadline = time.monotonic() + timeout
        for w in self.workers:
            try:
                w.proc.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                w.proc.kill()
                w.proc.wait()
        for block in self._blocks:
            block.close()
        self._blocks = []


def run(cfg: FleetConfig, airframe: str, k: int, view_port: int | None, log_level: str) -> int:
    """The parent of ``sitl --processes K`` (K > 1): the CLI's ``run`` after the configuration was checked."""
    from flycam_sitl.apps import stopping
    from flycam_sitl.apps.view.launch import spawn_view, stop_child

    stop = stopping.stop_event()  # the first SIGINT/SIGTERM: the workers are told to stop (start-up included)
    workers = Workers(cfg, k, log_level)
    view = None
    try:
        problem = workers.start(stop)
        if problem is not None:
            sys.stderr.write(f"flycam-sitl sitl: error: {problem}\n")
            return 1
        if stop.is_set():  # SIGINT/SIGTERM during the start-up
            workers.signal(signal.SIGTERM)
            return 0
        for line in addressing.describe(cfg.vehicles, cfg, cfg.bind, cfg.remote_host):
            print(line)
        print(ready_line(cfg, airframe, k), flush=True)
        view = spawn_view(cfg.truth_shm, view_port) if view_port is not None and cfg.truth_shm else None
        stopping.say(clock_line(workers.go()))
        code = workers.wait(stop)
        stopping.say(workers.summary())
        return code
    finally:
        if view is not None:
            stop_child(view)
        workers.close()
        stopping.on_stop(None)
