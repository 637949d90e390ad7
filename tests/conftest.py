"""Shared fixtures. Every network test binds 127.0.0.1 only."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# the test kit's fixtures (sitl, gcs, zenoh_router, agent, target); a no-op where the pytest11 entry point is installed
pytest_plugins = ["flycam_sitl.testing.plugin"]


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return ROOT
