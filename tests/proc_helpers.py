"""Helpers for tests that start flycam-sitl sub-commands as real processes (``spawn_cli`` is the test kit's)."""

from __future__ import annotations

import signal
import subprocess
import time
from collections.abc import Callable, Iterable
from pathlib import Path

from flycam_sitl.testing.process import spawn_cli

__all__ = ["pids_with", "spawn_cli", "stop_all", "wait_for"]


def wait_for(pred: Callable[[], object], timeout: float, period: float = 0.02) -> bool:
    """Poll ``pred`` until it is truthy or ``timeout`` seconds pass; returns whether it became truthy."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(period)
    return False


def stop_all(procs: Iterable[subprocess.Popen[bytes]], timeout: float = 10.0) -> None:
    """SIGTERM every process still running (in the given order, all before waiting), then wait ``timeout`` s for
    each and SIGKILL the ones that do not exit: a test's ``finally``."""
    procs = list(procs)
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def pids_with(text: str) -> list[int]:
    """Ids of the processes whose command line contains ``text`` (e.g. a test's output directory)."""
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if text in (d / "cmdline").read_bytes().decode(errors="replace"):
                    pids.append(int(d.name))
            except OSError:
                continue
    return pids
