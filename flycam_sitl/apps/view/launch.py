"""Start ``flycam-sitl view`` as a child process (for ``sitl --view`` and ``fly --view``); the fleet's extras."""

from __future__ import annotations

import subprocess
import sys
from typing import TYPE_CHECKING

from flycam_sitl.apps import parent_death

if TYPE_CHECKING:
    from flycam_sitl.apps.sitl.fleet import Fleet


def view_argv(truth_shm: str, port: int, zenoh: str | None = None, fleet: str | None = None,
              mission: str | None = None) -> list[str]:  # fmt: skip
    argv = ["view", "--truth-shm", truth_shm, "--port", str(port)]
    for flag, value in (("--zenoh", zenoh), ("--fleet", fleet), ("--mission", mission)):
        if value is not None:
            argv += [flag, value]
    return argv


def spawn_view(truth_shm: str, port: int) -> subprocess.Popen[bytes]:
    """The view of a bare fleet (no Zenoh); it prints its URL on the inherited stdout. Terminate it when done."""
    cmd = [sys.executable, "-m", "flycam_sitl", *view_argv(truth_shm, port)]
    return subprocess.Popen(cmd, stdin=subprocess.DEVNULL, env=parent_death.child_env())  # ends with the fleet


def stop_child(proc: subprocess.Popen[bytes], timeout: float = 10.0) -> None:
    """Terminate a child (the view) and reap it; killed if it does not go within ``timeout``."""
    proc.terminate()
    try:
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


class FleetExtras:
    """What ``flycam-sitl sitl`` adds to its fleet: the status block beside the truth (always, when the fleet has
    a truth block) and, with ``--view PORT``, the live view as a child process. ``close()`` ends both."""

    def __init__(self, fleet: Fleet, view_port: int | None) -> None:
        from flycam_sitl.apps.sitl.status import attach

        self.status = attach(fleet)
        name = fleet.config.truth_shm
        self.view = spawn_view(name, view_port) if view_port is not None and name else None

    def close(self) -> None:
        if self.view is not None:
            stop_child(self.view)
            self.view = None
        if self.status is not None:
            self.status.close()
            self.status = None
