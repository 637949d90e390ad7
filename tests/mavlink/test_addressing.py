"""The addressing rule (adapters/mavlink/addressing.py): blocks, sysids, ports, its checks, and everything that
applies it (agent templates, free port plans, start-up lines, truth block, AUTOPILOT_VERSION uid)."""

from __future__ import annotations

import errno
import socket
import uuid
from multiprocessing import resource_tracker

import numpy as np
import pytest

from flycam_sitl.adapters.mavlink import addressing as ad
from flycam_sitl.adapters.mavlink.addressing import AddressPlan, vehicle_address
from flycam_sitl.adapters.mavlink.heartbeat import UID_BASE, autopilot_version
from flycam_sitl.adapters.ports import _search_high, ephemeral_low, free_address_plan, free_udp_block
from flycam_sitl.apps.agent import hostspec as hs
from flycam_sitl.apps.sitl import FleetConfig
from flycam_sitl.apps.sitl.truth import TruthReader, TruthWriter

PX4 = AddressPlan()


@pytest.mark.parametrize(
    "i, want",
    [  # (block, sysid, api_port, gcs_port, api_local, gcs_local)
        (0, (0, 1, 14540, 14550, 14580, 18570)),  # PX4 instance 0
        (9, (0, 10, 14549, 14550, 14589, 18579)),  # PX4 instance 9 (PX4 itself folds later ones onto 14549)
        (10, (0, 11, 14640, 14550, 14680, 18670)),
        (123, (0, 124, 15743, 14550, 15783, 19773)),
        (249, (0, 250, 16949, 14550, 16989, 20979)),
        (250, (1, 1, 17040, 14551, 17080, 21070)),
        (257, (1, 8, 17047, 14551, 17087, 21077)),
        (999, (3, 250, 24449, 14553, 24489, 28479)),
    ],
)
def test_rule_with_px4_defaults(i: int, want: tuple[int, ...]) -> None:
    a = vehicle_address(i, PX4)
    assert tuple(a) == want
    block, sysid, api, gcs, *_ = a  # unpacks like the brief's (block, sysid, api_port, gcs_port)
    assert (block, sysid, api, gcs) == want[:4]
    assert FleetConfig(vehicles=1000).address(i) == a  # FleetConfig applies the same rule


def test_thousand_vehicles_no_port_collides() -> None:
    ports = [p for p, _ in ad.ports_of(1000, PX4)]
    assert len(ports) == 3 * 1000 + 4 and len(set(ports)) == len(ports)
    assert ad.check(1000, PX4) == [] and FleetConfig(vehicles=1000).validate() == []
    assert {p % 100 for p in ports} == {*range(40, 54), *range(70, 90)}  # families apart modulo 100
    assert max(ports) == 28479
    # every block: 250 (last: the rest) distinct sysids, one GCS port
    for n, counts in [(260, [250, 10]), (1000, [250] * 4), (251, [250, 1])]:
        by_block: dict[int, set[int]] = {}
        for i in range(n):
            a = vehicle_address(i, PX4)
            by_block.setdefault(a.gcs_port - PX4.gcs_port, set()).add(a.sysid)
        assert [len(by_block[b]) for b in sorted(by_block)] == counts
        assert sorted(by_block) == list(range(ad.blocks(n)))


def test_no_gcs_links() -> None:
    plan = AddressPlan(gcs_port=0)
    a = vehicle_address(300, plan)
    assert (a.gcs_port, a.gcs_local) == (0, 0) and a.block == 1 and a.sysid == 51
    assert len(ad.ports_of(300, plan)) == 600 and ad.check(300, plan) == []


@pytest.mark.parametrize(
    "n, base, ok",
    [(260, 6, True), (260, 7, False), (250, 6, True), (250, 7, False), (10, 246, True), (10, 247, False),
     (1, 255, True), (1, 0, False), (1000, 1, True), (5, 251, True), (5, 252, False)],
)  # fmt: skip
def test_sysid_base_range(n: int, base: int, ok: bool) -> None:
    problems = ad.check(n, AddressPlan(sysid_base=base))
    assert (problems == []) is ok, problems
    if not ok:
        assert len(problems) == 1 and problems[0].startswith(f"sysid_base {base}: ")
        assert f"must be 1..{255 - min(n, 250) + 1}" in problems[0]
    else:
        top = max(vehicle_address(i, AddressPlan(sysid_base=base)).sysid for i in range(n))
        assert top == base + min(n, 250) - 1 <= 255


def test_bad_ports_and_collisions() -> None:
    assert ad.check(0, PX4) == ["vehicles: must be 1..1000, got 0"]
    assert "outside 1..65535" in ad.check(20, AddressPlan(base_port=65500))[0]  # p(19) = 109
    assert ad.check(11, AddressPlan(base_port=65436)) != [] and ad.check(10, AddressPlan(base_port=65526)) == []
    assert "GCS ports 65535..65536" in ad.check(251, AddressPlan(gcs_port=65535))[0]
    bad = ad.check(20, AddressPlan(base_port=14580))
    assert bad == ["ports collide: vehicle 0's API socket 14580 is also vehicle 0's API port (choose other bases)"]
    # a GCS port of block 1 on a vehicle's API socket
    bad = ad.check(260, AddressPlan(gcs_port=14579))
    assert bad == ["ports collide: block 1's GCS port 14580 is also vehicle 0's API socket (choose other bases)"]
    # contiguous bases that worked for small fleets still do
    assert ad.check(10, AddressPlan(base_port=30000, api_local_base=30010, gcs_local_base=30020, gcs_port=30030)) == []


def test_free_address_plan_ports_are_free_and_valid() -> None:
    for n in (3, 12, 260):
        for attempt in range(3):  # the search and the binds are not atomic: another job may take a port between
            plan = free_address_plan(n)
            assert ad.check(n, plan) == []
            held = []
            try:
                for port, _ in ad.ports_of(n, plan):
                    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                    held.append(s)
                    s.bind(("127.0.0.1", port))  # every port of the plan was free (and stays so here)
                break
            except OSError as exc:
                if exc.errno != errno.EADDRINUSE or attempt == 2:
                    raise
            finally:
                for s in held:
                    s.close()


def test_free_ports_stay_below_the_ephemeral_range_when_they_fit() -> None:
    """A port of the kernel's ephemeral range found free can be taken by any process's unbound socket before the
    fleet binds it (a test run saw "Address already in use"): fleets are placed below it when they fit there twice over,
    else in the whole range."""
    eph = ephemeral_low()
    assert 1024 < eph <= 65535
    for n in (1, 6, 260):
        plan = free_address_plan(n)
        assert max(port for port, _ in ad.ports_of(n, plan)) < eph, (n, plan)
    assert free_udp_block(10) + 10 <= eph
    # the whole range (the caller's hi) where a block does not fit twice below the ephemeral range
    assert _search_high(100, 20000, 60000) == eph and _search_high(eph, 20000, 60000) == 60000


def test_agent_templates_apply_the_rule() -> None:
    ids = tuple(range(1000))
    url = hs.per_agent("--mavlink")("udpin:127.0.0.1:{14540+p(i)}")
    sid = hs.per_agent("--sysid")("{1+i%250}")
    urls, sysids = hs.mavlink_urls(url, ids[:256]), hs.sysids(sid, ids)
    assert urls == [f"udpin:127.0.0.1:{vehicle_address(i, PX4).api_port}" for i in ids[:256]]
    assert sysids == [vehicle_address(i, PX4).sysid for i in ids]
    assert hs.sysids(hs.per_agent("--sysid")("{i%250+3}"), (0, 250, 251)) == [3, 3, 4]
    assert hs.mavlink_urls(hs.per_agent("--mavlink")("u:{p(i)+100}"), (10, 21)) == ["u:200", "u:301"]
    with pytest.raises(ValueError, match="1..255"):
        hs.sysids(hs.per_agent("--sysid")("{1+i%300}"), (260,))  # 261: a template that ignores the rule
    for bad in ["{1+i%0}", "{1+i+2}", "{p(j)}", "{i%}", "{q(i)}"]:
        with pytest.raises(Exception, match="placeholder"):
            hs.per_agent("--sysid")(bad)


def test_start_up_lines() -> None:
    small = ad.describe(3, PX4)
    assert small[0] == ("address rule: vehicle i -> block b = i // 250, sysid 1 + i % 250, p = 100 * (i // 10) + "
                        "i % 10, api 127.0.0.1:14580+p -> 127.0.0.1:14540+p, "
                        "gcs 127.0.0.1:18570+p -> 127.0.0.1:14550+b")
    assert small[3] == ("vehicle 2: sysid 3 compid 1 block 0 api 127.0.0.1:14582 -> 127.0.0.1:14542 "
                        "gcs 127.0.0.1:18572 -> 127.0.0.1:14550")  # fmt: skip
    big = ad.describe(260, AddressPlan(sysid_base=3))
    assert big[1:] == [
        "block 0: vehicles 0..249 sysid 3..252 api -> 127.0.0.1:14540..16949 gcs -> 127.0.0.1:14550",
        "block 1: vehicles 250..259 sysid 3..12 api -> 127.0.0.1:17040..17049 gcs -> 127.0.0.1:14551",
    ]
    assert len(ad.describe(20, PX4)) == 21 and len(ad.describe(21, PX4)) == 2


def test_truth_block_names_rows_by_the_rule() -> None:
    name = f"flycam_test_{uuid.uuid4().hex[:8]}"
    w = TruthWriter(name, 260, np.zeros((260, 3)), sysid_base=4)
    try:
        r = TruthReader(name, timeout=2.0)
        assert (r.n, r.sysid_base) == (260, 4)
        assert [r.sysid(i) for i in (0, 249, 250, 259)] == [4, 253, 4, 13]
        assert [r.block(i) for i in (0, 249, 250, 259)] == [0, 0, 1, 1]
        r.close()
    finally:
        # the reader (made for another process) unregistered the block from this process's resource tracker
        resource_tracker.register(w.shm._name, "shared_memory")  # type: ignore[attr-defined]
        w.close()


def test_autopilot_version_uid_distinct_across_blocks() -> None:
    a, b = autopilot_version(1, 1), autopilot_version(1, 251)  # vehicles 0 and 250: both sysid 1
    assert (a.uid, b.uid) == (UID_BASE + 1, UID_BASE + 251) and a.uid2 != b.uid2
    assert autopilot_version(7).uid == UID_BASE + 7  # without a serial: the sysid, as before
    assert bytes(a.uid2[:12]) == b"flycam-sitl\x01"
