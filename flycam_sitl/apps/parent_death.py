"""A child process ends when the parent that started it dies, however it dies (SIGKILL included).

The parent starts the child with :func:`child_env` (its own pid in ``FLYCAM_PARENT_PID``); the child calls
:func:`watch_parent` first of all (the CLI's ``main``, the SITL worker's ``main``): on Linux it asks the kernel for
a SIGTERM when its parent dies (``prctl(PR_SET_PDEATHSIG)``), which its stop handler turns into a clean stop
(apps/stopping.py), and, for a parent that died before the request was made, compares ``getppid()`` with the pid it
was given: a different parent (the child was re-parented already) is the same SIGTERM, at once. The variable is
removed from the child's environment, so its own children are bound to it only if it asks for that too.

The kernel sends the signal when the *thread* that forked the child exits: a parent starts such children from its
main thread (``fly``, ``sitl --processes``). Elsewhere than Linux nothing is done (the children's own pipes and
liveliness are what is left).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys

ENV = "FLYCAM_PARENT_PID"
PR_SET_PDEATHSIG = 1  # linux/prctl.h
_parent: list[int] = []  # the parent's pid this process watches (watch_parent)


def child_env(env: dict[str, str] | None = None) -> dict[str, str]:
    """``env`` (default: this process's environment) for a child that must die with this process."""
    return {**(os.environ if env is None else env), ENV: str(os.getpid())}


def watch_parent() -> bool:
    """In a child started with :func:`child_env`: SIGTERM to itself when the parent dies, or at once if it died
    already. False when there is nothing to watch (no parent pid given, or not Linux)."""
    given = os.environ.pop(ENV, None)
    if given is None or not given.isdigit():
        return False
    _parent[:] = [int(given)]
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    if os.getppid() != int(given):  # the parent died before the request: it would never come
        os.kill(os.getpid(), signal.SIGTERM)
    return sys.platform.startswith("linux")


def orphaned() -> bool:
    """True once the parent this process watches has died (it was re-parented): what the parent ran with it (the
    SITL of fly) is going too, so a goodbye to it (an agent's Hold) is pointless."""
    return bool(_parent) and os.getppid() != _parent[0]
