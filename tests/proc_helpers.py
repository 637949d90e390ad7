"""Helpers for tests that start flycam-sitl sub-commands as real processes (``spawn_cli`` is the test kit's)."""

from __future__ import annotations

import contextlib
import io
import signal
import subprocess
import time
from collections.abc import Callable, Iterable
from pathlib import Path

from flycam_sitl.testing.process import spawn_cli
from flycam_sitl.testing.waiting import PATIENCE  # the suite's patience (FLYCAM_TEST_PATIENCE)

__all__ = ["PATIENCE", "cli_in_process", "pids_with", "spawn_cli", "stop_all", "wait_for"]



def wait_for(pred: Callable[[], object], timeout: float, period: float = 0.02) -> bool:
    """Poll ``pred`` until it is truthy or ``PATIENCE * timeout`` seconds pass; returns whether it became truthy."""
    end = time.monotonic() + PATIENCE * timeout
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


def cli_in_process(*argv: str) -> subprocess.CompletedProcess[str]:
    """``flycam-sitl ARGV`` run by this process's interpreter through the CLI's own ``main`` (what ``python -m
    flycam_sitl`` runs), stdout and stderr captured: for command lines that must be refused before anything starts,
    without a fresh interpreter's second or two of start-up each. An exception escapes (a traceback is a failure)."""
    from flycam_sitl.apps.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(list(argv))
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    return subprocess.CompletedProcess(["flycam-sitl", *argv], code, out.getvalue(), err.getvalue())
