"""Shared fixtures. Every network test binds 127.0.0.1 only.

Parallel runs (pytest-xdist, the README's command ``python3 -m pytest -q -n 4 --dist loadgroup``): every port is
searched free at start (adapters/ports.py, ``free_tcp_port``), every file goes to ``tmp_path`` (one base directory
per worker), so workers do not collide. Under xdist the ``slow`` tests are collected first, so the longest waits
start first and the short tests fill the gaps at the end (longest-first scheduling); a serial run keeps the files'
order. Tests that must not overlap each other carry ``@pytest.mark.xdist_group(...)`` (docs/testing.md).
"""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# the test kit's fixtures (sitl, gcs, zenoh_router, agent, target); a no-op where the pytest11 entry point is installed
pytest_plugins = ["flycam_sitl.testing.plugin"]


def _parallel(config: pytest.Config) -> bool:
    """True in an xdist worker or controller of a ``-n N`` run (N > 0)."""
    return hasattr(config, "workerinput") or bool(getattr(config.option, "numprocesses", 0))


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Under xdist, ``slow`` tests first (stable: same order in every worker, as xdist requires)."""
    if _parallel(config):
        items.sort(key=lambda item: item.get_closest_marker("slow") is None)


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return ROOT
