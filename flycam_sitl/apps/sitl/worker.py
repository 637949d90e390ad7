"""One worker process of ``sitl --processes K`` (started by multi.py as ``python -m flycam_sitl.apps.sitl.worker``).

Protocol over the worker's stdin and stdout (lines):
- parent -> worker: the :class:`WorkerSpec` (pickled, hex), then ``go T0 UNIX0`` (a CLOCK_MONOTONIC time, shared by
  every process of the machine, and the unix time of sim t = 0) once every worker is ready; EOF on stdin (the
  parent closed it or died) stops the worker;
- worker -> parent: ``ready`` once its vehicles' sockets are bound and its rows are in the truth block, ``stopped
  T_SIM WALL OVERRUNS`` when its loop ends. Errors go to stderr (inherited), with exit status 1.
A worker is a plain :class:`~flycam_sitl.apps.sitl.fleet.Fleet` of vehicles first .. first + n - 1 (FleetConfig
``first_vehicle``); it writes its rows of the parent's truth and status blocks (TruthPart, StatusPart) and keeps its
sim clock in step with the slowest worker's (shm_parts.Pacer).
"""

from __future__ import annotations

import gc
import logging
import os
import pickle
import signal
import sys
import threading
import time
from dataclasses import dataclass
from typing import IO

from flycam_sitl.apps import parent_death, stopping
from flycam_sitl.apps.sitl.config import FleetConfig

PACE_SLACK_FRAMES = 0  # frames a worker may run ahead of the slowest (0: none, lock-step; shm_parts.Pacer)


@dataclass(frozen=True)
class WorkerSpec:
    config: FleetConfig  # this worker's part of the fleet (first_vehicle, fleet_size set; truth_shm None)
    part: int  # k: its part seqlock in the blocks
    truth_shm: str  # the parent's truth block (and its status block beside it)
    log_level: str = "info"

    def encode(self) -> bytes:
        return pickle.dumps(self).hex().encode() + b"\n"


def _watch_stdin(fd: int, stop: threading.Event) -> None:
    # raw reads (not the buffered stdin, whose lock a daemon thread must not hold at exit) until EOF: the parent
    # closed the pipe or died
    while os.read(fd, 4096):
        pass
    stop.set()


def serve(spec: WorkerSpec, stdin: IO[bytes], stop: threading.Event) -> int:
    """Build the fleet, report ready, wait for go, fly until SIGINT/SIGTERM (``stop``) or EOF on stdin."""
    from flycam_sitl.adapters.config.airframe import load_airframe
    from flycam_sitl.adapters.config.toml_fields import ConfigError
    from flycam_sitl.apps.sitl.fleet import Fleet
    from flycam_sitl.apps.sitl.shm_parts import Pacer
    from flycam_sitl.apps.sitl.status import STATUS_PERIOD_S, StatusPart
    from flycam_sitl.apps.sitl.truth import TruthPart

    cfg = spec.config
    last = cfg.first_vehicle + cfg.vehicles - 1
    try:
        fleet = Fleet(cfg, load_airframe(cfg.airframe_path()))
    except (OSError, ValueError, ConfigError) as exc:
        sys.stderr.write(f"flycam-sitl sitl: error: worker {spec.part} (vehicles {cfg.first_vehicle}..{last}): "
                         f"{getattr(exc, 'strerror', None) or exc}\n")  # fmt: skip
        return 1
    if stop.is_set():
        fleet.close()
        return 0
    fleet._stop = stop  # the loop's stop flag is the signals' one
    closers = []
    try:
        truth = TruthPart(spec.truth_shm, spec.part, fleet.spawn)
        status = StatusPart(spec.truth_shm, spec.part)
        pacer = Pacer(truth.buf, truth.slot_at, spec.part, fleet._poll, (PACE_SLACK_FRAMES + 0.5) * fleet.frame_dt)
        closers += [pacer.release, truth.close, status.close]
        fleet.add_observer(lambda t, f: truth.write(t, f.arrays.state.data, f.crashes.count))
        fleet.add_observer(pacer)  # after the truth write: the others see this frame's time
        fleet.add_observer(status.write, every_frames=max(1, round(STATUS_PERIOD_S / fleet.frame_dt)))
        truth.write(fleet.t, fleet.arrays.state.data, fleet.crashes.count)
        status.write(fleet.t, fleet)
        stopping.say("ready")
        go = stdin.readline().split()
        if len(go) != 3 or go[0] != b"go":
            return 0  # the parent gave up before the start
        fleet.unix_start = float(go[2])  # one unix time of sim t = 0 for every worker (SYSTEM_TIME, GPS time)
        if fleet.flight_log is not None:
            fleet.flight_log.unix_start = fleet.unix_start
        threading.Thread(target=_watch_stdin, args=(stdin.fileno(), stop), daemon=True).start()
        gc.collect()
        gc.freeze()
        gc.set_threshold(100_000, 50, 100)  # as the one-process `sitl` (cli.py)
        time.sleep(max(0.0, float(go[1]) - time.monotonic()))  # every worker's clock starts at T0
        w0 = time.monotonic()
        fleet.run()
        stopping.say(f"stopped {fleet.t!r} {time.monotonic() - w0!r} {fleet.overruns}")  # the parent may be gone
    finally:
        fleet.close()
        for close in closers:
            close()
    return 0


def main() -> int:
    stop = threading.Event()  # first of all: a SIGTERM during the start-up is a clean stop, not a kill
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda signum, frame: stop.set())
    parent_death.watch_parent()  # SIGTERM (stop) when the sitl parent dies, however it dies
    line = sys.stdin.buffer.readline()
    if not line.strip() or stop.is_set():  # the parent died (EOF) or stopped us before it sent the spec
        return 0
    spec = pickle.loads(bytes.fromhex(line.decode()))  # from our own parent (multi.py)
    if not isinstance(spec, WorkerSpec):
        sys.stderr.write("flycam-sitl sitl worker: expected a WorkerSpec on stdin\n")
        return 2
    logging.basicConfig(level=spec.log_level.upper(), format="%(asctime)s %(levelname)s %(message)s",
                        stream=sys.stderr)  # fmt: skip
    return serve(spec, sys.stdin.buffer, stop)


if __name__ == "__main__":  # run main() of the module proper, whose WorkerSpec is the class the parent pickled
    from flycam_sitl.apps.sitl.worker import main as _main

    raise SystemExit(_main())
