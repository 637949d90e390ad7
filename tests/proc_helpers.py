"""Helpers for tests that start flycam-sitl sub-commands as real processes (``spawn_cli`` is the test kit's)."""

from __future__ import annotations

import time
from collections.abc import Callable

from flycam_sitl.testing.process import spawn_cli

__all__ = ["spawn_cli", "wait_for"]


def wait_for(pred: Callable[[], object], timeout: float, period: float = 0.02) -> bool:
    """Poll ``pred`` until it is truthy or ``timeout`` seconds pass; returns whether it became truthy."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(period)
    return False
