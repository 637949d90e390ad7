"""Waiting with a reason: every wait of the kit raises :class:`WaitTimeout` naming what it waited for and the last
state it saw, so a failing test says why without a debugger."""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")

#: A test's wall-clock waits bound a hang, never a speed: each returns as soon as its outcome is seen, and its
#: timeout (what the wait takes on a quiet machine, with a margin) is stretched by this factor, so a machine loaded
#: 8-16 on 2 cores (a starved real-time factor, slow process start-up) still sees the outcome. What a test asserts
#: about timing is in sim time or a count, never in these timeouts (docs/testing.md). FLYCAM_TEST_PATIENCE=K sets it.
PATIENCE = float(os.environ.get("FLYCAM_TEST_PATIENCE", "") or 4.0)


class WaitTimeout(TimeoutError):
    """A kit wait ran out of time. ``what`` is what it waited for, ``last`` the last state seen."""

    def __init__(self, what: str, timeout: float, last: str) -> None:
        super().__init__(f"timed out after {timeout:g} s waiting for {what}; last seen: {last}")
        self.what = what
        self.timeout = timeout
        self.last = last


class CommandRefused(RuntimeError):
    """A vehicle answered a command or parameter request with something other than success."""


def wait_until(pred: Callable[[], T | None], timeout: float, what: str, last: Callable[[], str],
               period: float = 0.02) -> T:  # fmt: skip
    """Poll ``pred`` until it returns a truthy value (returned), else raise WaitTimeout(what, last())."""
    deadline = time.monotonic() + timeout
    while True:
        value = pred()
        if value:
            return value
        if time.monotonic() >= deadline:
            raise WaitTimeout(what, timeout, last())
        time.sleep(period)
