"""The warm-up `.ci/run` runs before the workers start: it flies a fleet until every frame-loop kernel is compiled."""

from __future__ import annotations

from flycam_sitl.apps.warm_up import WARM_SIM_S, warm_up


def test_warm_up_flies_the_fleet_for_its_simulation_time() -> None:
    flown = warm_up()  # compiled kernels load from numba's cache here: seconds
    assert flown >= WARM_SIM_S, flown
