"""Child processes of a test: ``python -m flycam_sitl ...`` (or any command) with its output in a log file."""

from __future__ import annotations

import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import IO, Self

from flycam_sitl.testing.waiting import WaitTimeout, wait_until


def cli_command(argv: Sequence[str]) -> list[str]:
    """The command line of ``flycam-sitl ARGV`` run by this interpreter (the package on its path)."""
    return [sys.executable, "-m", "flycam_sitl", *argv]


def spawn_cli(argv: Sequence[str], log: Path) -> subprocess.Popen[bytes]:
    """``python -m flycam_sitl ARGV`` with stdout and stderr to ``log`` (fork+exec: no zenoh session is inherited)."""
    f = open(log, "wb")  # noqa: SIM115 - the child owns it
    try:
        return subprocess.Popen(cli_command(argv), stdout=f, stderr=subprocess.STDOUT, env=_bound_env())
    finally:
        f.close()


def _bound_env() -> dict[str, str]:
    """This process's environment for a child that ends when this process dies (apps/parent_death.py; imported
    here, not at the top: the plugin imports nothing of the apps until a fixture is used)."""
    from flycam_sitl.apps import parent_death

    return parent_death.child_env()


class StartStop:
    """``with X(...) as x:`` = ``x = X(...).start()`` ... ``x.stop()``."""

    def start(self) -> Self:
        raise NotImplementedError

    def stop(self) -> int | None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None) -> None:
        self.stop()


def close_log(f: IO[bytes] | None) -> None:
    if f is not None:
        f.close()


class ManagedProcess(StartStop):
    """A child process whose stdout and stderr go to ``log``; stopped with SIGTERM (then SIGKILL) by ``stop()``.

    ``with ManagedProcess(cmd, "name") as p: p.wait_output("ready", 30)``."""

    def __init__(self, command: Sequence[str], name: str, log: Path | None = None) -> None:
        self.command = list(command)
        self.name = name
        self.log = log if log is not None else Path(tempfile.mkdtemp(prefix="flycam_kit_")) / f"{name}.log"
        self.proc: subprocess.Popen[bytes] | None = None
        self._log_file: IO[bytes] | None = None

    def start(self) -> ManagedProcess:
        self.log.parent.mkdir(parents=True, exist_ok=True)
        self._log_file = open(self.log, "wb")  # noqa: SIM115 - closed in stop()
        env = _bound_env()  # a flycam-sitl command ends with the test
        self.proc = subprocess.Popen(self.command, stdout=self._log_file, stderr=subprocess.STDOUT, env=env)
        return self

    def output(self) -> str:
        """Everything the process wrote so far."""
        try:
            return self.log.read_text(errors="replace")
        except FileNotFoundError:
            return ""

    def tail(self, lines: int = 8) -> str:
        return " | ".join(self.output().splitlines()[-lines:]) or "(no output)"

    @property
    def returncode(self) -> int | None:
        return None if self.proc is None else self.proc.poll()

    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def wait_output(self, text: str, timeout: float = 30.0) -> None:
        """Wait until the output contains ``text``; WaitTimeout (with the output's tail) if not, or if it exits."""

        def seen() -> bool:
            if text in self.output():
                return True
            if not self.running():
                raise WaitTimeout(f"{self.name} to print {text!r}", timeout,
                                  f"exited with code {self.returncode}: {self.tail()}")  # fmt: skip
            return False

        wait_until(seen, timeout, f"{self.name} to print {text!r}", lambda: self.tail())

    def wait_exit(self, timeout: float = 30.0) -> int:
        """Wait for the process to end by itself; returns its exit code."""
        assert self.proc is not None, f"{self.name} not started"
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            raise WaitTimeout(f"{self.name} to exit", timeout, f"still running: {self.tail()}") from None

    def signal(self, sig: int) -> None:
        if self.running():
            assert self.proc is not None
            self.proc.send_signal(sig)

    def stop(self, timeout: float = 10.0) -> int | None:
        """SIGTERM, then SIGKILL after ``timeout``; returns the exit code (None if never started)."""
        proc = self.proc
        if proc is not None and proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            deadline = time.monotonic() + timeout
            while proc.poll() is None and time.monotonic() < deadline:
                time.sleep(0.02)
            if proc.poll() is None:
                proc.kill()
        close_log(self._log_file)
        self._log_file = None
        return proc.wait() if proc is not None else None
