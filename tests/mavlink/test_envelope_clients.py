"""The 50 m offboard position step flown by MAVSDK itself (native and gRPC flavours, their offboard plugin) stays in
PX4 SIH's envelope: the same limits test_envelope_sitl.py checks with a pymavlink ground station."""

from __future__ import annotations

import numpy as np
import pytest
from clients import free_tcp_port, run_client, vehicles
from test_envelope_sitl import Recorder

pytestmark = pytest.mark.slow
ALT = 10.0


@pytest.mark.parametrize("flavour", ["native", "grpc"])
def test_mavsdk_50m_offboard_step_stays_in_px4s_envelope(flavour: str) -> None:
    with vehicles(speed=2.0) as (fleet, port):
        rec = Recorder()
        fleet.add_observer(rec)
        extra = [free_tcp_port()] if flavour == "grpc" else []
        r = run_client("client_offboard_step.py", flavour, port, *extra, timeout=180)
        assert abs(r["north"] - 50.0) <= 0.5 and "OFFBOARD" in str(r["mode"])
        t, x, v, tilt = rec.since(0.0)
    flying = x[:, 0] > 0.5  # from the start of the step
    hspeed = np.hypot(v[flying, 0], v[flying, 1])
    assert 9.5 * 0.85 <= hspeed.max() <= 9.6 * 1.15  # PX4 SIH: 9.5-9.6 m/s (MAVSDK 35.6 m/s before the envelope)
    assert tilt[flying].max() <= 47.0  # MPC_TILTMAX_AIR 45 deg
    assert np.abs(x[flying, 2] + ALT).max() < 2.0  # altitude held within 2 m
    assert x[:, 0].max() - 50.0 < 2.5  # PX4: overshoot 1.9 m
