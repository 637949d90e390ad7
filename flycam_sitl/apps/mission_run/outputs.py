"""How ``fly`` ends and what it leaves behind: its exit codes, and atomic writes of its JSON / NPZ outputs.

Every output file is written to a temporary file in the same directory and moved over the final name with
``os.replace`` (atomic on POSIX): a reader, or a ``fly`` killed half-way through writing, sees the old complete file or
the new complete file, never a half-written one.
"""

from __future__ import annotations

import enum
import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import numpy as np


class FlyExit(enum.IntEnum):
    """Exit status of ``flycam-sitl fly`` (docs/agent.md, "When a part fails")."""

    OK = 0  # the mission was flown to its end with every process alive
    FAILED = 1  # the run could not complete: start-up failure, the SITL fleet died (outputs: "completed": false)
    USAGE = 2  # bad command line or mission file (no outputs)
    DEGRADED = 3  # the mission was flown to its end but a process died on the way (metrics.json "losses")
    INTERRUPTED = 130  # SIGINT / SIGTERM: stopped early (outputs: "completed": false, "reason")


def _write_atomic(path: Path, write: Callable[[IO[bytes]], None]) -> Path:
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def write_json(path: Path, obj: Any) -> Path:
    """``obj`` as indented JSON at ``path``, atomically."""
    data = (json.dumps(obj, indent=2) + "\n").encode()

    def write(fh: IO[bytes]) -> None:
        fh.write(data)

    return _write_atomic(path, write)


def save_npz(path: Path, **arrays: np.ndarray) -> Path:
    """``np.savez_compressed`` of ``arrays`` at ``path``, atomically."""
    return _write_atomic(path, lambda fh: np.savez_compressed(fh, **arrays))  # type: ignore[arg-type]


def rejected_frames(sitl_log: Path) -> int:
    """The SITL fleet's total of frames refused for a missing or wrong signature (the running totals of its log
    lines ``vehicle i: rejected K frames with a missing or wrong signature (total T)``, summed over vehicles)."""
    try:
        text = sitl_log.read_text(errors="replace")
    except OSError:
        return 0
    totals: dict[str, int] = {}
    for line in text.splitlines():
        if "missing or wrong signature (total " in line:
            who = line.split(": rejected", 1)[0].rsplit("vehicle ", 1)[-1]
            total = line.rsplit("(total ", 1)[1].rstrip(")")
            if total.isdigit():
                totals[who] = int(total)
    return sum(totals.values())
