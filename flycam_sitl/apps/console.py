"""Console output for people (rich): one line per event, a live progress bar on a terminal where a run has a known
length, the final summary as a small table. Machine-readable outputs (metrics.json, the JSON last lines) are not
written here.

On a terminal the status is one live bar, redrawn in place, with the events printed above it; anywhere else (a log
file, a pipe, a test reading stdout) the status is a plain line at most every ``every_s`` seconds and the events are
plain lines, never wrapped or coloured, so that a line can be searched for as printed.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from types import TracebackType
from typing import IO

from rich.console import Console
from rich.progress import BarColumn, Progress, TaskID, TextColumn, TimeElapsedColumn
from rich.table import Table

STATUS_EVERY_S = 5.0  # off a terminal: a status line at most this often


class Reporter:
    """Events, a status bar (``status(done, total, text)``) and tables on ``stream`` (default stdout).

    ``live=None`` decides by the stream: a bar on a terminal, plain lines elsewhere."""

    def __init__(self, stream: IO[str] | None = None, *, live: bool | None = None,
                 every_s: float = STATUS_EVERY_S) -> None:  # fmt: skip
        self.stream = stream if stream is not None else sys.stdout
        tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.live = tty if live is None else live
        self.console = Console(file=self.stream, highlight=False, soft_wrap=True, markup=False, emoji=False,
                               force_terminal=self.live if live is not None else None,
                               no_color=not self.live)  # fmt: skip
        self.every_s = every_s
        self._progress: Progress | None = None
        self._tasks: dict[str, TaskID] = {}
        self._said: dict[str, float] = {}

    # ------------------------------------------------------------------ events
    def event(self, text: str) -> None:
        """One line (above the bar on a terminal)."""
        self.console.print(text, markup=False, highlight=False, soft_wrap=True)
        self.stream.flush()

    def events(self, lines: Sequence[str]) -> None:
        for line in lines:
            self.event(line)

    # ------------------------------------------------------------------ status
    def status(self, name: str, done: float, total: float | None, text: str, *, force: bool = False) -> None:
        """The run ``name`` is ``done`` of ``total`` (None = unknown length): a bar on a terminal; elsewhere ``text``
        as one line, at once the first time (or with ``force``), then at most every ``every_s``."""
        if self.live:
            bar = self._bar()
            task = self._tasks.get(name)
            if task is None:
                task = self._tasks[name] = bar.add_task(name, total=total, info=text.strip())
            bar.update(task, completed=done, total=total, info=text.strip())
            return
        now = time.monotonic()
        last = self._said.get(name)
        if force or last is None or now - last >= self.every_s:
            self._said[name] = now
            self.event(text)

    def finish(self, name: str) -> None:
        """The run ``name`` is over: its bar stays as drawn last (a terminal), nothing more is printed for it."""
        if self._progress is not None and name in self._tasks:
            self._progress.stop_task(self._tasks[name])

    def _bar(self) -> Progress:
        if self._progress is None:
            self._progress = Progress(TextColumn("{task.description:>10}"), BarColumn(bar_width=30),
                                      TimeElapsedColumn(), TextColumn("{task.fields[info]}"),
                                      console=self.console, refresh_per_second=4)  # fmt: skip
            self._progress.start()
        return self._progress

    # ------------------------------------------------------------------ tables
    def table(self, title: str, rows: Sequence[tuple[str, str]]) -> None:
        """A two-column table (what, value), after the bars are closed."""
        self.close()
        table = Table(title=title, show_header=False, title_justify="left", box=None, padding=(0, 2))
        table.add_column("what", style="bold" if self.live else None, no_wrap=True)
        table.add_column("value", overflow="fold")
        for what, value in rows:
            table.add_row(what, value)
        self.console.print(table)
        self.stream.flush()

    def grid(self, title: str, header: Sequence[str], rows: Sequence[Sequence[str]]) -> None:
        """A table with a header row (numbers right-aligned by the caller's formatting), after the bars are closed."""
        self.close()
        table = Table(title=title, title_justify="left", box=None, padding=(0, 2), header_style="bold")
        for i, name in enumerate(header):
            table.add_column(name, justify="left" if i == 0 else "right", no_wrap=True)
        for row in rows:
            table.add_row(*row)
        self.console.print(table)
        self.stream.flush()

    def close(self) -> None:
        if self._progress is not None:
            self._progress.stop()
            self._progress = None
            self._tasks.clear()

    def __enter__(self) -> Reporter:
        return self

    def __exit__(self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None) -> None:
        self.close()


def spread(values: Sequence[float | None], unit: str, digits: int = 1) -> str:
    """``min-max unit (median m)`` of the given values, rounded (no "-0.0"); "" for none."""
    xs = sorted(float(v) for v in values if v is not None)
    if not xs:
        return ""

    def f(x: float) -> str:
        return f"{round(x, digits) + 0.0:.{digits}f}"

    mid = len(xs) // 2
    med = xs[mid] if len(xs) % 2 else 0.5 * (xs[mid - 1] + xs[mid])
    if f(xs[0]) == f(xs[-1]):
        return f"{f(xs[0])} {unit}"
    return f"{f(xs[0])}-{f(xs[-1])} {unit} (median {f(med)})"


def short(text: str, width: int = 100) -> str:
    """``text`` cut to ``width`` characters (with an ellipsis)."""
    return text if len(text) <= width else text[: width - 3] + "..."
