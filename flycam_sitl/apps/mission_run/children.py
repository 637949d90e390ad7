"""Child processes of ``fly``: started with subprocess (fork + immediate exec, before ``fly`` opens any zenoh
session), each logging to its own file, stopped with SIGTERM (then SIGKILL). A :class:`Crew` watches them: it
reports each death once and restarts a dead child on request (``fly --restart-agents``; the new process appends to
the same log; ``fly`` has no zenoh session of its own open in the forked child: subprocess execs at once)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import IO

from flycam_sitl.apps import parent_death

#: environment variables of the bus security options (adapters/zenoh_bus/security.py); fly's children talk to fly's
#: own loopback router, which has no users file: credentials exported in the user's shell would get them refused
BUS_SECURITY_PREFIX = "FLYCAM_ZENOH_"

STOP_GRACE_S = 5.0  # s every child may take to exit after SIGTERM
STOP_CAP_S = 30.0  # s a child that keeps working may take at most
STUCK_WINDOW_S = 1.0  # s without CPU use after the grace: the child is stuck, SIGKILL


def child_env() -> dict[str, str]:
    """The environment of a child of ``fly``: this process's, less the bus security variables."""
    return {k: v for k, v in os.environ.items() if not k.startswith(BUS_SECURITY_PREFIX)}


class Child:
    def __init__(self, name: str, argv: list[str], log_path: Path, agent_ids: tuple[int, ...] = (),
                 append: bool = False) -> None:  # fmt: skip
        self.name = name
        self.args = list(argv)
        self.agent_ids = agent_ids  # the cameras this child flies (an agent or agent host)
        self.argv = [sys.executable, "-m", "flycam_sitl", *argv]
        self.log_path = log_path
        self.reported = False  # its death was reported by Crew.deaths()
        self.restarts = 0
        self._terminated = False
        self._log: IO[bytes] = open(log_path, "ab" if append else "wb")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(self.argv, stdout=self._log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     env=parent_death.child_env(child_env()))  # it ends when fly dies

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    def cpu_seconds(self) -> float | None:
        """User + system CPU time of the child so far (Linux /proc; None elsewhere or once it exited)."""
        return cpu_seconds(self.proc.pid)

    def terminate(self) -> None:
        """SIGTERM, once (a second one may hit a process already shutting down, without its handler)."""
        if self.alive and not self._terminated:
            self._terminated = True
            self.proc.send_signal(signal.SIGTERM)

    def stop(self, timeout: float = 5.0) -> int:
        self.terminate()
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._log.close()
        return int(self.proc.returncode)

    def close_log(self) -> None:
        self._log.close()

    def tail(self, n: int = 5) -> str:
        return log_tail(self.log_path, n)


class Crew:
    """The children of one ``fly`` run."""

    def __init__(self) -> None:
        self.children: list[Child] = []

    def add(self, child: Child) -> Child:
        self.children.append(child)
        return child

    def deaths(self) -> list[Child]:
        """The children found dead since the last call (each reported once)."""
        dead = [c for c in self.children if not c.reported and not c.alive]
        for c in dead:
            c.reported = True
        return dead

    def place(self, new: Child, old: Child | None = None) -> Child:
        """``new`` in ``old``'s place (whose log is closed), or added when there is no ``old``."""
        if old is None:
            self.children.append(new)
        else:
            old.close_log()
            self.children[self.children.index(old)] = new
        return new

    def restart(self, child: Child) -> Child:
        """A new process with the same arguments in ``child``'s place (its log appended to)."""
        new = Child(child.name, child.args, child.log_path, child.agent_ids, append=True)
        new.restarts = child.restarts + 1
        return self.place(new, child)

    def named(self, name: str) -> Child | None:
        return next((c for c in self.children if c.name == name), None)

    def stop(self, grace: float = STOP_GRACE_S, cap: float = STOP_CAP_S, keep: tuple[str, ...] = ()) -> dict[str, int]:
        """SIGTERM to every child at once but those named in ``keep`` (stopped by a later call: fly's router, which
        must outlive the sessions of the others); each may take ``grace`` s to exit, and longer while it is still
        working (its CPU time grows: on a loaded machine an agent commanding Hold and closing its zenoh session just
        runs slowly), up to ``cap`` s; a child that is idle after the grace (stuck) or still running at the cap gets
        SIGKILL. Returns the exit code of every child stopped."""
        import time

        going = [c for c in self.children if c.name not in keep]
        for c in going:
            c.terminate()
        t0 = time.monotonic()
        cpu = {id(c): c.cpu_seconds() for c in going}
        checked = t0
        while any(c.alive for c in going):
            time.sleep(0.05)
            now = time.monotonic()
            if now - t0 >= cap:
                break
            if now - t0 >= grace and now - checked >= STUCK_WINDOW_S:
                for c in going:
                    used = c.cpu_seconds()
                    if c.alive and used is not None and used == cpu[id(c)]:
                        c.proc.kill()  # no CPU used over the last window: stuck, not slow
                    cpu[id(c)] = used
                checked = now
        return {c.name: c.stop(0.0) for c in going}


def log_tail(path: Path, n: int = 5) -> str:
    """The last ``n`` non-empty lines of a log file joined by " | " ("" when it cannot be read)."""
    try:
        lines = [ln.strip() for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return " | ".join(lines[-n:])


def cpu_seconds(pid: int) -> float | None:
    """User + system CPU time of process ``pid`` and of its live descendants (e.g. the SITL's worker processes,
    ``sitl --processes K``) so far, in s (Linux /proc; None elsewhere or once ``pid`` exited)."""
    own = _own_cpu_seconds(pid)
    if own is None:
        return None
    return own + sum(cpu_seconds(c) or 0.0 for c in _children(pid))


def _own_cpu_seconds(pid: int) -> float | None:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _children(pid: int) -> list[int]:
    """Child pids of ``pid`` over all its threads (/proc/PID/task/*/children; [] where not available)."""
    out: list[int] = []
    try:
        for task in Path(f"/proc/{pid}/task").iterdir():
            out += [int(c) for c in (task / "children").read_text().split()]
    except (OSError, ValueError):
        return out
    return out
