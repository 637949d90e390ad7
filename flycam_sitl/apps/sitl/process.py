"""Run a fleet in a subprocess (``python -m flycam_sitl sitl ...``) with ground truth over shared memory."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from flycam_sitl.apps import parent_death
from flycam_sitl.apps.sitl.config import FleetConfig
from flycam_sitl.apps.sitl.truth import TruthReader
from flycam_sitl.apps.sitl.world_cli import world_args


def cli_args(config: FleetConfig, key_file: str | None = None) -> list[str]:
    c = config
    args = [
        "--vehicles", str(c.vehicles), "--base-port", str(c.base_port), "--gcs-port", str(c.gcs_port),
        "--api-local-base", str(c.api_local_base), "--gcs-local-base", str(c.gcs_local_base),
        "--sysid-base", str(c.sysid_base),
        "--speed", "max" if math.isinf(c.speed) else repr(c.speed),
        "--home", ",".join(repr(float(v)) for v in c.home), "--bind", c.bind, "--seed", str(c.seed),
        "--physics-rate", repr(c.physics_rate), "--frame-steps", str(c.frame_steps), "--spacing", repr(c.spacing),
    ]  # fmt: skip
    if c.airframe is not None:
        args += ["--airframe", str(c.airframe)]
    if c.tlog_dir is not None:
        args += ["--tlog", str(c.tlog_dir)]
        if c.tlog_append:
            args.append("--tlog-append")
    if c.flight_log_min != 60.0:
        args += ["--flight-log", repr(c.flight_log_min)]
    if c.truth_shm:
        args += ["--truth-shm", c.truth_shm]
    if c.spawn is not None:
        # "=" form: a list starting with a negative number must not look like an option to argparse
        args.append("--spawn=" + ";".join(f"{n!r},{e!r}" for n, e in c.spawn))
    if tuple(c.autopilot) != ("px4",):
        args += ["--autopilot", ",".join(c.autopilot)]
    if c.battery_start != 100.0 or c.battery_drain:
        args += ["--battery", repr(c.battery_start), "--battery-drain", repr(c.battery_drain)]
    if c.processes:
        args += ["--processes", str(c.processes)]
    if c.utc_start is not None:
        args += ["--utc-start", repr(c.utc_start)]
    if c.utc_resume is not None:
        args += ["--utc-resume", ",".join(repr(float(v)) for v in c.utc_resume)]
    if key_file:
        args += ["--signing-key", key_file]
    args += ["--telemetry-encoder", c.telemetry_encoder.value, "--inbound", c.inbound.value]
    return args + world_args(c.world)


class FleetStartError(RuntimeError):
    """The fleet process exited before it was ready (``exit_code``), or was not ready within ``timeout`` s (then
    stopped; ``exit_code`` None); ``lines``: the last lines it printed on stdout."""

    def __init__(self, exit_code: int | None, timeout: float, lines: list[str]) -> None:
        self.exit_code = exit_code
        self.timeout = timeout
        why = f"exited with code {exit_code}" if exit_code is not None else f"not ready within {timeout:g} s"
        super().__init__(f"fleet did not start ({why}): {' | '.join(lines)}")


EXIT_WAIT_S = 10.0  # s a fleet whose stdout closed may take to exit


class FleetProcess:
    """``with FleetProcess(cfg) as p: t, data, spawn = p.truth()``; ``p.lines`` holds the fleet's stdout lines."""

    def __init__(self, config: FleetConfig, ready_timeout: float = 60.0, stderr: int | None = None,
                 extra_args: Sequence[str] = ()) -> None:  # fmt: skip
        if not config.truth_shm:
            config.truth_shm = f"flycam_{os.getpid()}_{uuid.uuid4().hex[:8]}"
        self.config = config
        self.ready_timeout = ready_timeout
        self._stderr = stderr
        self._extra_args = list(extra_args)  # more `flycam-sitl sitl` options (e.g. --autopilot)
        self._key_file: str | None = None
        self.proc: subprocess.Popen[str] | None = None
        self.lines: list[str] = []
        self._reader: TruthReader | None = None
        self._ready = threading.Event()

    def start(self) -> FleetProcess:
        if self.config.signing_key:
            fd, self._key_file = tempfile.mkstemp(prefix="flycam_key_")
            os.write(fd, self.config.signing_key.hex().encode())
            os.close(fd)
        cmd = [sys.executable, "-m", "flycam_sitl", "sitl", *cli_args(self.config, self._key_file), *self._extra_args]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=self._stderr, text=True, bufsize=1,
                                     env=parent_death.child_env())  # it ends when this process dies
        threading.Thread(target=self._pump, daemon=True).start()
        ok = self._ready.wait(self.ready_timeout) and any(x.startswith("fleet ready") for x in self.lines)
        if not ok or self.proc.poll() is not None:
            code = self._exit_code(ended=self._ready.is_set())
            self.stop()
            raise FleetStartError(code, self.ready_timeout, self.lines[-5:])
        self._reader = TruthReader(self.config.truth_shm or "", timeout=self.ready_timeout)
        return self

    def _exit_code(self, ended: bool) -> int | None:
        """The exit code of a fleet that did not get ready; ``ended``: its stdout closed, so it is exiting: wait
        for it (closing stdout comes before the process is gone; a loaded machine widens the gap, and a poll then
        would call an exit a timeout). None: still running (a timeout)."""
        assert self.proc is not None
        try:
            return self.proc.wait(timeout=EXIT_WAIT_S) if ended else self.proc.poll()
        except subprocess.TimeoutExpired:
            return None

    def _pump(self) -> None:
        assert self.proc is not None and self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))
            if line.startswith("fleet ready"):
                self._ready.set()
        self._ready.set()

    def truth(self) -> tuple[float, np.ndarray, np.ndarray]:
        """(t_sim, (B, 23) state rows with positions in the fleet frame, (B, 3) spawn offsets)."""
        if self._reader is None:
            raise RuntimeError("fleet not started")
        return self._reader.read()

    def crashes(self) -> list[int]:
        """Crashes per vehicle so far (ground truth, apps/sitl/crash.py)."""
        if self._reader is None:
            raise RuntimeError("fleet not started")
        return self._reader.crashes()

    def stop(self, timeout: float = 10.0) -> int | None:
        if self._reader is not None:
            self._reader.close()
            self._reader = None
        rc = None
        if self.proc is not None:
            if self.proc.poll() is None:
                self.proc.send_signal(signal.SIGTERM)
                try:
                    self.proc.wait(timeout)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait()
            rc = self.proc.returncode
        if self._key_file:
            Path(self._key_file).unlink(missing_ok=True)
            self._key_file = None
        return rc

    def __enter__(self) -> FleetProcess:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def wait_until(pred: object, timeout: float, period: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():  # type: ignore[operator]
            return True
        time.sleep(period)
    return False
