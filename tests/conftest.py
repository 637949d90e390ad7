"""Shared fixtures. Every network test binds 127.0.0.1 only.

Parallel runs (pytest-xdist; the README's command ``python3 -m pytest -q -n 4 --dist loadgroup``, docs/testing.md):
every port is searched free at start (adapters/ports.py, ``free_tcp_port``) and every file goes to ``tmp_path`` (one
base directory per worker), so workers do not collide. Under xdist:

- the ``slow`` tests are collected first: the longest waits start first and the short tests fill the gaps at the end;
- the ``fullstack`` tests (a whole team of processes flying in real time: a ``fly --speed 2`` of FC-6 takes about
  0.8 of a core, and a starved real-time factor misses the formation) go into ``stack_lanes()`` xdist groups: each
  group runs on one worker, so at most that many fly at the same time (``--dist loadgroup`` starts the groups
  first). Two lanes, or one per 2 cores; ``FLYCAM_TEST_STACKS=K`` overrides. The lanes are balanced by the tests'
  measured durations (``tests/durations.json``, longest first into the lane with the least so far; a test not in the
  file counts DEFAULT_STACK_S); ``FLYCAM_RECORD_DURATIONS=FILE`` writes a run's durations (setup + call + teardown
  per test id) to FILE, the way that file is made.

A serial run (no ``-n``) keeps the files' order and ignores the groups.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from lanes import balanced_lanes

ROOT = Path(__file__).resolve().parents[1]

# the test kit's fixtures (sitl, gcs, zenoh_router, agent, target); a no-op where the pytest11 entry point is installed
pytest_plugins = ["flycam_sitl.testing.plugin"]


def _parallel(config: pytest.Config) -> bool:
    """True in an xdist worker or controller of a ``-n N`` run (N > 0)."""
    return hasattr(config, "workerinput") or bool(getattr(config.option, "numprocesses", 0))


def stack_lanes() -> int:
    """How many ``fullstack`` tests may fly at once under xdist: ``FLYCAM_TEST_STACKS``, else 2 (one per 2 cores on
    bigger machines). One lane on 2 cores left the whole suite waiting 21 min on it (docs/testing.md)."""
    given = os.environ.get("FLYCAM_TEST_STACKS", "").strip()
    if given:
        if not given.isdigit() or int(given) < 1:
            raise pytest.UsageError(f"FLYCAM_TEST_STACKS must be a whole number >= 1, got {given!r}")
        return int(given)
    return max(2, (os.cpu_count() or 2) // 2)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Every test's timeout (its ``timeout`` marker, else the ini's) times ``PATIENCE``, like the waits inside it;
    under xdist: ``slow`` first, ``fullstack`` into lanes (deterministic: every worker must collect the same)."""
    _stretch_timeouts(config, items)
    if not _parallel(config):
        return
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)
    stacks = [item for item in items if item.get_closest_marker("fullstack") is not None]
    for item, lane in zip(stacks, balanced_lanes([item.nodeid for item in stacks], stack_lanes()), strict=True):
        item.add_marker(pytest.mark.xdist_group(f"stack{lane}"))


_recorded: dict[str, float] = {}


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    """Add up setup, call and teardown per test id when ``FLYCAM_RECORD_DURATIONS`` is set (the controller of an
    xdist run sees every worker's reports)."""
    if os.environ.get("FLYCAM_RECORD_DURATIONS"):
        _recorded[report.nodeid] = _recorded.get(report.nodeid, 0.0) + float(report.duration)


def pytest_sessionfinish(session: pytest.Session) -> None:
    out = os.environ.get("FLYCAM_RECORD_DURATIONS")
    if out and _recorded and not hasattr(session.config, "workerinput"):
        Path(out).write_text(json.dumps({k: round(v, 1) for k, v in sorted(_recorded.items())}, indent=0) + "\n")


def _stretch_timeouts(config: pytest.Config, items: list[pytest.Item]) -> None:
    """A test's timeout bounds a hang, like its waits (proc_helpers.PATIENCE): a loaded machine gets the same
    factor on both. Tests without a marker get the ini's ``timeout`` stretched (pytest-timeout reads the closest
    marker)."""
    from proc_helpers import PATIENCE

    try:
        default = float(config.getini("timeout") or 0)
    except ValueError:  # pytest-timeout not installed: nothing to stretch
        return
    for item in items:
        marker = item.get_closest_marker("timeout")
        given = float(marker.args[0]) if marker is not None and marker.args else default
        if given > 0:
            item.add_marker(pytest.mark.timeout(given * PATIENCE), append=False)


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return ROOT
