"""pytest plugin of the test kit (registered through the ``pytest11`` entry point: installed = available).

Fixtures (each a factory; everything it made is stopped at the end of the test):

- ``sitl(vehicles=1, speed=1.0, autopilot="px4", **sitl_options) -> SitlFleet``: a fleet on free loopback ports;
- ``gcs(fleet, block=0, **options) -> GroundStation``: a mock ground station on ``fleet.gcs_port``;
- ``zenoh_router -> ZenohRouter``: a router on a free loopback port, with ``client_config_file``;
- ``agent(fleet, index, mission, router=None, **options) -> AgentProcess``: ``flycam-sitl agent`` for vehicle
  ``index`` (router None: the ``zenoh_router`` fixture);
- ``target(fleet, mission, router=None, **options) -> TargetProcess``: ``flycam-sitl target``.

Nothing heavy is imported until a fixture is used, so test runs that do not use the kit pay nothing for it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest

if TYPE_CHECKING:
    from flycam_sitl.testing.agents import AgentProcess, TargetProcess
    from flycam_sitl.testing.bus import ZenohRouter
    from flycam_sitl.testing.fleet import SitlFleet
    from flycam_sitl.testing.gcs import GroundStation


class _Made:
    """What a factory fixture started, stopped in reverse order at teardown."""

    def __init__(self) -> None:
        self.items: list[Any] = []

    def add(self, obj: Any) -> Any:
        self.items.append(obj)
        return obj

    def stop_all(self) -> None:
        """Stop everything (newest first), even when one of them fails; then raise the first failure."""
        errors: list[BaseException] = []
        for obj in reversed(self.items):
            try:
                (obj.close if hasattr(obj, "close") else obj.stop)()
            except Exception as exc:  # noqa: BLE001 - the others must still stop
                errors.append(exc)
        if errors:
            raise errors[0]


@pytest.fixture
def sitl(tmp_path: Path) -> Iterator[Callable[..., SitlFleet]]:
    """``sitl(vehicles=N, speed=1.0, autopilot="px4", **sitl_options)`` -> a started SitlFleet (logs in tmp_path)."""
    from flycam_sitl.testing.fleet import SitlFleet

    made = _Made()

    def factory(vehicles: int = 1, speed: float = 1.0, autopilot: str = "px4", **sitl_options: Any) -> SitlFleet:
        log_dir = tmp_path / f"sitl{len(made.items)}"
        fleet = SitlFleet(vehicles, speed, autopilot, log_dir=log_dir, **sitl_options)
        return made.add(fleet).start()  # type: ignore[no-any-return]

    yield factory
    made.stop_all()


@pytest.fixture
def gcs() -> Iterator[Callable[..., GroundStation]]:
    """``gcs(fleet, block=0, **options)`` -> a GroundStation on the GCS port of the fleet's MAVLink network ``block``
    (``fleet.gcs_port`` for fleets of up to 250 vehicles); options are GroundStation's."""
    from flycam_sitl.testing.gcs import GroundStation

    made = _Made()

    def factory(fleet: SitlFleet, block: int = 0, **options: Any) -> GroundStation:
        # fleets over 250 vehicles are several MAVLink networks: block b's GCS links send to gcs_port + b
        return made.add(GroundStation(fleet.ports.gcs_port + block, **options))  # type: ignore[no-any-return]

    yield factory
    made.stop_all()


@pytest.fixture
def zenoh_router(tmp_path: Path) -> Iterator[ZenohRouter]:
    """A started Zenoh router on a free loopback port; ``.client_config_file`` for processes, ``.session()``."""
    from flycam_sitl.testing.bus import ZenohRouter

    with ZenohRouter(log_dir=tmp_path / "router") as router:
        yield router


@pytest.fixture
def agent(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Callable[..., AgentProcess]]:
    """``agent(fleet, index, mission, router=None, fleet_name=None, extra_args=())`` -> a started AgentProcess."""
    from flycam_sitl.testing.agents import AgentProcess

    made = _Made()

    def factory(fleet: SitlFleet, index: int, mission: str | Path, router: ZenohRouter | None = None,
                **options: Any) -> AgentProcess:  # fmt: skip
        bus = router if router is not None else request.getfixturevalue("zenoh_router")
        proc = AgentProcess(fleet, index, mission, bus, log_dir=tmp_path / "agents", **options)
        return made.add(proc).start()  # type: ignore[no-any-return]

    yield factory
    made.stop_all()


@pytest.fixture
def target(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Callable[..., TargetProcess]]:
    """``target(fleet, mission, router=None, wait_agents=None, fleet_name=None)`` -> a started TargetProcess."""
    from flycam_sitl.testing.agents import TargetProcess

    made = _Made()

    def factory(fleet: SitlFleet, mission: str | Path, router: ZenohRouter | None = None,
                **options: Any) -> TargetProcess:  # fmt: skip
        bus = router if router is not None else request.getfixturevalue("zenoh_router")
        proc = TargetProcess(fleet, mission, bus, log_dir=tmp_path / "target", **options)
        return made.add(proc).start()  # type: ignore[no-any-return]

    yield factory
    made.stop_all()
