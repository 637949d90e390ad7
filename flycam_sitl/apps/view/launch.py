"""Start ``flycam-sitl view`` as a child process (for ``sitl --view`` and ``fly --view``)."""

from __future__ import annotations

import subprocess
import sys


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
    return subprocess.Popen(cmd, stdin=subprocess.DEVNULL)
