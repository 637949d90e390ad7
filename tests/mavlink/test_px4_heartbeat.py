"""PX4's HEARTBEAT and DO_SET_MODE acknowledgement on the wire, over real UDP with pymavlink (real PX4 SIH:
tests/data/reference/px4/*_events.txt).

- HEARTBEAT at 1 Hz only: a mode change shows in the next regular HEARTBEAT (0.2-0.75 s after the ACK on real PX4),
  no extra HEARTBEAT is sent for it.
- DO_SET_MODE is acknowledged twice (real PX4: 2-8 ms apart): PX4's MAVLink receiver answers ACCEPTED as it forwards
  the command, then the commander answers with its result (DENIED for a mode it does not know).
"""

from __future__ import annotations

import time
from typing import Any

from pymavlink.dialects.v20 import common as mavlink
from sitl_gcs import POS_YAW_MASK, MockGCS

OFFBOARD, HOLD = 0x00060000, 0x03040000


def _messages(gcs: MockGCS) -> list[Any]:
    with gcs._lock:
        return list(gcs.messages)


def _set_mode(gcs: MockGCS, main: int, sub: int) -> None:
    """One DO_SET_MODE, sent once (no resend: every ACK seen belongs to it)."""
    gcs.send(1, mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, main, sub, 0, 0, 0, 0))


def _acks_after(gcs: MockGCS, first: int, n: int, timeout: float = 10.0) -> list[Any]:
    def got() -> list[Any] | None:
        acks = [m for m in _messages(gcs)[first:] if m.get_type() == "COMMAND_ACK"]
        return acks if len(acks) >= n else None

    return gcs.wait(got, timeout, f"{n} COMMAND_ACK")  # type: ignore[no-any-return]


def test_mode_changes_show_in_the_next_regular_heartbeat_after_two_acks(make_fleet) -> None:
    fleet, gcs, _ = make_fleet(1, link="api")
    gcs.wait_heartbeat(1)
    gcs.stream(1, lambda: gcs.position_target(1, POS_YAW_MASK, (0.0, 0.0, 0.0)))  # OFFBOARD needs a stream
    time.sleep(1.5)
    gcs.keep |= {"HEARTBEAT", "COMMAND_ACK"}
    t0 = fleet.t
    changes = 0
    for k in range(6):
        main, sub, want = (6, 0, OFFBOARD) if k % 2 == 0 else (4, 3, HOLD)
        first = len(_messages(gcs))
        _set_mode(gcs, main, sub)
        acks = _acks_after(gcs, first, 2)
        assert [(a.command, a.result) for a in acks[:2]] == [(176, 0), (176, 0)]  # receiver's, then commander's
        # the first HEARTBEAT after the ACKs shows the new mode (PX4 applies it at once, reports it at 1 Hz)
        after = gcs.wait(lambda first=first: [m for m in _messages(gcs)[first:] if m.get_type() == "HEARTBEAT"],
                         10, "a HEARTBEAT after the mode change")  # fmt: skip
        msgs = _messages(gcs)[first:]
        assert msgs.index(after[0]) > msgs.index(acks[1]) and after[0].custom_mode == want
        changes += 1
        time.sleep(0.6)
    gcs.wait(lambda: fleet.t - t0 > 8.0, 30, "8 s of sim time")
    window = fleet.t - t0
    beats = [m for m in _messages(gcs) if m.get_type() == "HEARTBEAT"]
    # at the stream's 1 Hz in sim time: six mode changes brought no HEARTBEAT of their own
    assert changes == 6 and window - 1.5 <= len(beats) <= window + 1.0, (len(beats), window)


def test_an_unknown_mode_is_accepted_by_the_receiver_and_denied_by_the_commander(make_fleet) -> None:
    fleet, gcs, _ = make_fleet(1, link="api")
    gcs.wait_heartbeat(1)
    gcs.keep |= {"COMMAND_ACK"}
    _set_mode(gcs, 99, 0)
    acks = _acks_after(gcs, 0, 2)
    assert [(a.command, a.result) for a in acks] == [(176, 0), (176, mavlink.MAV_RESULT_DENIED)]
    assert gcs.set_mode(1, 99) == mavlink.MAV_RESULT_DENIED  # the kit's ground station reads the commander's ACK
    assert gcs.mode(1) == HOLD and fleet.vehicles[0].mode.name == "HOLD"
