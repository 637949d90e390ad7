"""The benchmarks' progress on stderr (flycam_sitl.apps.console: a bar on a terminal, one line per step elsewhere);
their figures stay on stdout, one JSON object per line."""

from __future__ import annotations

import sys
from collections.abc import Iterable, Iterator, Sequence
from typing import TypeVar

from flycam_sitl.apps.console import Reporter

T = TypeVar("T")


def steps(items: Iterable[T], name: str, what: str = "") -> Iterator[T]:
    """Yield ``items`` while showing ``name: k/total (what item)`` on stderr."""
    seq: Sequence[T] = list(items)
    with Reporter(sys.stderr) as bar:
        for k, item in enumerate(seq):
            bar.status(name, k, len(seq), f"{name}: {k}/{len(seq)} done, now {what}{item}", force=True)
            yield item
        bar.status(name, len(seq), len(seq), f"{name}: {len(seq)}/{len(seq)} done", force=True)
