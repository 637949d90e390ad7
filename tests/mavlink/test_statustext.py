"""Long STATUSTEXTs go out in chunks (MAVLink 2 id / chunk_seq, adapters/mavlink/statustext.py) and come back whole:
through pymavlink on the wire, our ground stations' reassembly, and MAVSDK's own (native binding, slow)."""

from __future__ import annotations

import pytest
from clients import run_client
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.follow import EST_VEL
from flycam_sitl.adapters.mavlink.statustext import CHUNK, MAX_TEXT, StatustextAssembler, StatustextSender
from flycam_sitl.apps.sitl import Fleet, FleetConfig

LONG = "RTL: start return at 548 m (60 m above destination)"  # 51 characters, as px4/flight.py says it
HUNDRED = "".join(chr(ord("a") + i % 26) for i in range(100))


def _wire(msgs: list[mavlink.MAVLink_statustext_message]) -> list[mavlink.MAVLink_statustext_message]:
    """Through pymavlink's MAVLink 2 packing and parsing, as a receiver gets them."""
    tx, rx = mavlink.MAVLink(None, srcSystem=1, srcComponent=1), mavlink.MAVLink(None)
    return [rx.parse_char(bytes(m.pack(tx))) for m in msgs]


def test_short_texts_are_one_message_with_id_0_long_ones_share_an_id() -> None:
    s = StatustextSender()
    (one,) = _wire(s.build(mavlink.MAV_SEVERITY_INFO, "Takeoff detected"))
    assert (one.text, one.id, one.chunk_seq, one.severity) == ("Takeoff detected", 0, 0, mavlink.MAV_SEVERITY_INFO)
    (exact,) = _wire(s.build(mavlink.MAV_SEVERITY_INFO, "x" * CHUNK))
    assert exact.id == 0 and exact.text == "x" * CHUNK
    a, b = _wire(s.build(mavlink.MAV_SEVERITY_CRITICAL, LONG))
    assert (a.id, b.id, a.chunk_seq, b.chunk_seq) == (1, 1, 0, 1)
    assert a.text == LONG[:50] and b.text == ")" and b.severity == mavlink.MAV_SEVERITY_CRITICAL
    chunks = _wire(s.build(mavlink.MAV_SEVERITY_INFO, HUNDRED))
    assert [c.text for c in chunks] == [HUNDRED[:50], HUNDRED[50:], ""]  # a multiple of 50: an empty closing chunk
    assert {c.id for c in chunks} == {2} and [c.chunk_seq for c in chunks] == [0, 1, 2]
    cut = _wire(s.build(mavlink.MAV_SEVERITY_INFO, "y" * 300))
    assert "".join(c.text for c in cut) == "y" * MAX_TEXT and [len(c.text) for c in cut] == [50, 50, 26]
    s.last_id = 0xFFFF
    assert {c.id for c in s.build(mavlink.MAV_SEVERITY_INFO, LONG)} == {1}  # 0 is never a chunked text's id
    (odd,) = s.build(mavlink.MAV_SEVERITY_INFO, "h\u00f6he")
    assert odd.text == "h?he"


def test_the_assembler_joins_chunks_by_id_and_marks_a_lost_one() -> None:
    s, asm = StatustextSender(), StatustextAssembler()
    long_msgs = _wire(s.build(mavlink.MAV_SEVERITY_INFO, LONG))
    other = _wire(s.build(mavlink.MAV_SEVERITY_INFO, HUNDRED))
    got = [asm.add(m) for m in (long_msgs[0], other[0], other[1], long_msgs[1], other[2])]  # interleaved
    assert got == [None, None, None, LONG, HUNDRED]
    three = _wire(s.build(mavlink.MAV_SEVERITY_INFO, "z" * 120))
    assert asm.add(three[0]) is None and asm.add(three[2]) == "z" * 50 + " ... " + "z" * 20
    assert asm.add(_wire(s.build(mavlink.MAV_SEVERITY_INFO, "short"))[0]) == "short"
    for i in range(1, 50):  # first chunks whose ends never come: a bounded number stays open
        asm.add(mavlink.MAVLink_statustext_message(6, b"q" * 50, 1000 + i, 0))
    assert len(asm.pending) <= 8


def test_a_long_text_crosses_udp_in_chunks_and_the_ground_station_joins_them(make_fleet) -> None:
    fleet, gcs, _ = make_fleet(1, speed=4.0)
    gcs.keep.add("STATUSTEXT")
    gcs.wait_heartbeat(1)
    bad_target = mavlink.MAVLink_follow_target_message(0, EST_VEL, 473977420, 85455940, 10.0, [200.0, 0.0, 0.0],
                                                       [0.0] * 3, [1.0, 0.0, 0.0, 0.0], [0.0] * 3, [0.0] * 3, 0)
    gcs.send(1, bad_target)  # refused with a warning of 60 characters, to this link
    want = "FOLLOW_TARGET refused: velocity not finite or beyond 100 m/s"
    gcs.wait(lambda: want in gcs.statustext[1], 5, "the whole warning")
    chunks = [m for m in gcs.messages if m.get_type() == "STATUSTEXT" and m.id != 0]
    assert [c.text for c in chunks[:2]] == [want[:50], want[50:]] and [c.chunk_seq for c in chunks[:2]] == [0, 1]
    assert chunks[0].id == chunks[1].id > 0 and chunks[0].severity == mavlink.MAV_SEVERITY_WARNING
    said: list[bool] = []

    def say_once(t: float, fl) -> None:  # type: ignore[no-untyped-def]
        if not said:  # from the fleet thread, as the personalities speak
            said.append(True)
            fl.vehicles[0].say(mavlink.MAV_SEVERITY_NOTICE, HUNDRED)

    fleet.add_observer(say_once)
    gcs.wait(lambda: HUNDRED in gcs.statustext[1], 5, "the 100-character text")


@pytest.mark.slow
def test_native_mavsdk_delivers_long_texts_whole() -> None:
    from sitl_gcs import fleet_ports

    ports = fleet_ports(1)
    with Fleet(FleetConfig(vehicles=1, speed=1.0, **ports)) as fleet:
        last = [-1.0]

        def say_often(t: float, fl) -> None:  # type: ignore[no-untyped-def]
            if t - last[0] >= 0.5:  # from the fleet thread, every half second while MAVSDK listens
                last[0] = t
                fl.vehicles[0].say(mavlink.MAV_SEVERITY_INFO, LONG)
                fl.vehicles[0].say(mavlink.MAV_SEVERITY_INFO, HUNDRED)

        fleet.add_observer(say_often)
        r = run_client("client_statustext_native.py", ports["base_port"], 4)
    assert LONG in r["texts"] and HUNDRED in r["texts"]
    assert not [t for t in r["texts"] if t in (LONG[:50], HUNDRED[:50], HUNDRED[50:])]  # no chunk on its own
