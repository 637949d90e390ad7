"""An agent host that never stalls its vehicles (issue 23 item 6): while the law sends nothing (a starved host),
the setpoint repeater (apps/agent/repeater.py) keeps the stream going, so PX4's offboard-loss failsafe, counted on
wall time as on real firmware (--failsafe-clock wall), does not fire; without the repeater it does; a law gone for
longer than the repeater's MAX_S is left to the failsafe. Real SITL over UDP."""

from __future__ import annotations

import random
import time

import numpy as np
import pytest

from flycam_sitl.adapters.config.world import FailsafeClock, WorldSpec
from flycam_sitl.adapters.mavlink.client import control
from flycam_sitl.adapters.mavlink.client.flavour import ModeKind
from flycam_sitl.adapters.mavlink.client.link import VehicleLink
from flycam_sitl.adapters.mavlink.client.setpoint_stream import SetpointStream
from flycam_sitl.adapters.ports import free_udp_block
from flycam_sitl.apps.agent import repeater as rp
from flycam_sitl.apps.sitl import FleetConfig, FleetProcess


def _poll_for(link: VehicleLink, seconds: float) -> list[ModeKind]:
    """Read telemetry for ``seconds`` of wall time, sending no setpoint: the modes seen."""
    modes = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        link.poll(0.05)
        modes.append(link.tm.mode)
    return modes


def _into_offboard(link: VehicleLink, deadline: float) -> None:
    while True:
        try:
            control.arm(link)
            break
        except control.CommandFailed:
            assert time.monotonic() < deadline, "never armed"
            link.poll(0.2)
    control.takeoff(link, 3.0)
    while link.tm.mode is not ModeKind.HOLD or -link.tm.x[2] < 2.5:
        assert time.monotonic() < deadline, f"take-off: {link.tm.mode_name} at {-link.tm.x[2]:.2f} m"
        link.poll(0.05)
    hold = link.tm.x.copy()
    while link.tm.mode is not ModeKind.OFFBOARD:
        assert time.monotonic() < deadline, "never in OFFBOARD"
        for _ in range(15):  # a stream first (PX4 wants it > 1 s), then the request
            control.send_setpoint(link, link.tm.t, hold, np.zeros(3), np.zeros(3), 0.0)
            link.poll(0.1)
        control.offboard(link)
        link.poll(0.2)
    control.send_setpoint(link, link.tm.t, None, np.array([0.5, 0.0, 0.0]), np.zeros(3), 0.0)  # flying on


@pytest.mark.timeout(300)
def test_the_repeater_keeps_offboard_through_a_stall_and_lets_the_failsafe_act_after_max_s() -> None:
    rng = random.Random()
    base, api_local = free_udp_block(1, rng), free_udp_block(1, rng)
    cfg = FleetConfig(vehicles=1, base_port=base, api_local_base=api_local, gcs_port=0,
                      world=WorldSpec(failsafe_clock=FailsafeClock.WALL))  # fmt: skip
    repeater = rp.SetpointRepeater(period_s=0.02)
    with FleetProcess(cfg, ready_timeout=240.0), VehicleLink(f"udpin:127.0.0.1:{base}", 1) as link:
        link.wait_vehicle(60.0)
        _into_offboard(link, time.monotonic() + 180.0)
        repeater.add(link, 0.25)
        try:
            stall = _poll_for(link, 3.0)  # the law is late 3 s (3 x COM_OF_LOSS_T): the repeater covers it
            assert all(m is ModeKind.OFFBOARD for m in stall[10:]), stall
            s = link.stream
            assert s.repeats >= 8 and s.gap_max_s < 0.45, s.summary()
            # the law back: one real setpoint; then the law gone for good: after MAX_S of vehicle time (wall x the
            # measured clock rate: longer on a loaded machine) the repeater stops and the failsafe takes over
            control.send_setpoint(link, link.tm.t, None, np.zeros(3), np.zeros(3), 0.0)
            t0 = time.monotonic()
            end = t0 + 120.0
            while link.tm.mode is ModeKind.OFFBOARD and time.monotonic() < end:
                link.poll(0.05)
            assert link.tm.mode is not ModeKind.OFFBOARD, f"the failsafe never took the vehicle: {s.summary()}"
            assert time.monotonic() - t0 > 2.0  # not at COM_OF_LOSS_T: the repeater held it first
        finally:
            repeater.remove(link)
            repeater.close()


@pytest.mark.timeout(300)
def test_without_the_repeater_a_stall_of_the_law_is_a_failsafe() -> None:
    rng = random.Random()
    base, api_local = free_udp_block(1, rng), free_udp_block(1, rng)
    cfg = FleetConfig(vehicles=1, base_port=base, api_local_base=api_local, gcs_port=0,
                      world=WorldSpec(failsafe_clock=FailsafeClock.WALL))  # fmt: skip
    with FleetProcess(cfg, ready_timeout=240.0), VehicleLink(f"udpin:127.0.0.1:{base}", 1) as link:
        link.wait_vehicle(60.0)
        _into_offboard(link, time.monotonic() + 180.0)
        stall = _poll_for(link, 4.0)  # COM_OF_LOSS_T 1 s + PX4's reaction: out of OFFBOARD
        assert stall[-1] is not ModeKind.OFFBOARD, link.tm.mode_name


def test_hold_after_as_is_and_nothing_after_max_s() -> None:
    """The repeater's choice per age of the law's last setpoint, on a link that records what it would send."""
    sent: list[tuple[int, np.ndarray]] = []

    class _Link:
        sysid = 1
        stream = SetpointStream()

        class clock:  # noqa: N801 - a stand-in for VehicleClock's rate
            rate = 1.0

    link = _Link()
    orig = control.send_fields
    control.send_fields = lambda _l, f: sent.append((f[1], f[2]))  # type: ignore[assignment]
    try:
        v = np.array([2.0, 0.0, 0.0])
        fields = (0, control.TYPE_MASK_POSITION_IGNORE, np.zeros(3), v, np.zeros(3), 0.0, 0.0)
        link.stream.sent(100.0, fields, np.array([10.0, 0.0, -5.0]))
        assert not rp.SetpointRepeater.repeat(link, 0.25, 100.1)  # type: ignore[arg-type]
        assert rp.SetpointRepeater.repeat(link, 0.25, 100.3)  # type: ignore[arg-type]
        assert sent[-1][0] == control.TYPE_MASK_POSITION_IGNORE  # as it was
        assert rp.SetpointRepeater.repeat(link, 0.25, 100.0 + rp.AS_IS_S + 0.3)  # type: ignore[arg-type]
        mask, x = sent[-1]
        assert mask == control.TYPE_MASK_POSITION_YAW and np.allclose(x, [10.0 + 2.0 * rp.AS_IS_S, 0.0, -5.0])
        assert not rp.SetpointRepeater.repeat(link, 0.25, 100.0 + rp.MAX_S + 0.5)  # type: ignore[arg-type]
        link.clock.rate = 0.2  # a SITL at a fifth of real time: due on wall time, but 1.5 wall s are 0.3 vehicle s
        link.stream.sent(200.0, fields, np.zeros(3))
        assert rp.SetpointRepeater.repeat(link, 0.25, 201.5)  # type: ignore[arg-type]
        assert sent[-1][0] == control.TYPE_MASK_POSITION_IGNORE  # as it was: a slow SITL is no late law
        link.stream.stop()
        assert not rp.SetpointRepeater.repeat(link, 0.25, 300.0)  # type: ignore[arg-type]
    finally:
        control.send_fields = orig  # type: ignore[assignment]
