"""Readiness for the kit's ground station: ``wait_ready`` (MAVSDK's health: position, home, armable) and commands
retried while the vehicle refuses them for now (``until_accepted``; arming and take-off before the preflight checks
pass: PX4 in its first second, ArduCopter until its EKF is ready)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.testing.gcs_state import Health, VehicleView, result_name
from flycam_sitl.testing.waiting import CommandRefused, WaitTimeout

if TYPE_CHECKING:
    from flycam_sitl.testing.gcs import GroundStation

RESEND_S = 0.5
RETRY_S = 0.5  # between attempts of an arm or take-off the vehicle is not ready for
#: what a vehicle says when it refuses to arm for now (PX4 commander; ArduCopter AP_Arming's pre-arm checks)
NOT_READY_TEXTS = ("PreArm:", "Arming denied: Resolve system health failures first")
_READY = ("local_position_ok", "global_position_ok", "home_position_ok", "armable")


def wait_ready(gs: GroundStation, sysid: int, timeout: float, home: bool) -> Health:
    """GroundStation.wait_ready: asks once a second for SYS_STATUS and HOME_POSITION while they are missing."""
    gs.wait_heartbeat(sysid, timeout)
    deadline = time.monotonic() + timeout
    need = [n for n in _READY if home or n != "home_position_ok"]

    def ready(v: VehicleView) -> Health | None:
        h = v.health()
        return h if all(getattr(h, n) for n in need) else None

    while True:
        h = gs.health(sysid)
        for have, msg_id in ((h.armable or h.global_position_ok, mavlink.MAVLINK_MSG_ID_SYS_STATUS),
                             (h.home_position_ok or not home, mavlink.MAVLINK_MSG_ID_HOME_POSITION)):  # fmt: skip
            if not have:
                gs.send(sysid, mavlink.MAVLink_command_long_message(
                    sysid, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, msg_id, 0, 0, 0, 0, 0, 0))  # fmt: skip
        left = deadline - time.monotonic()
        try:
            return gs.wait(sysid, ready, f"vehicle {sysid} ready ({', '.join(need)})", min(1.0, max(0.0, left)))
        except WaitTimeout:
            if time.monotonic() >= deadline:
                missing = [n for n in gs.health(sysid).missing() if n in need]
                raise WaitTimeout(f"vehicle {sysid} ready (still missing: {', '.join(missing)})", timeout,
                                  gs.describe(sysid)) from None  # fmt: skip


def until_accepted(gs: GroundStation, sysid: int, command_id: int, params: tuple[float, ...], what: str,
                   timeout: float, not_ready: Callable[[int, list[str]], bool]) -> None:  # fmt: skip
    """GroundStation.until_accepted."""
    deadline = time.monotonic() + timeout
    while True:
        n0 = len(gs.statustexts(sysid))
        left = deadline - time.monotonic()
        result = gs.command(sysid, command_id, *params, timeout=min(3.0, max(RESEND_S, left)))
        if result == mavlink.MAV_RESULT_ACCEPTED:
            return
        time.sleep(0.05)  # a STATUSTEXT sent with the ACK may trail it
        said = gs.statustexts(sysid)[n0:]
        retry = not_ready(result, said)
        if not retry or time.monotonic() + RETRY_S >= deadline:
            texts = said or gs.statustexts(sysid)[-3:]
            how_long = f" for {timeout:g} s" if retry else ""
            raise CommandRefused(f"vehicle {sysid} refused {what}{how_long}: {result_name(result)}; STATUSTEXT: "
                                 f"{texts}; {gs.describe(sysid)}")  # fmt: skip
        time.sleep(RETRY_S)


def arm_not_ready(gs: GroundStation, sysid: int) -> Callable[[int, list[str]], bool]:
    """An arming refusal for now: TEMPORARILY_REJECTED (PX4's first second), a PreArm text (ArduCopter's EKF),
    or any refusal while SYS_STATUS says not armable."""

    def not_ready(result: int, said: list[str]) -> bool:
        if result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED or any(t.startswith(NOT_READY_TEXTS) for t in said):
            return True
        heard = gs.last(sysid, "SYS_STATUS") is not None
        return heard and not gs.health(sysid).armable

    return not_ready
