"""An agent whose target is lost holds in OFFBOARD and still avoids its neighbours (apps/agent/setpoints.py:
Setpoints.hold with a neighbour table; docs/agent.md "Target dies or restarts"): the law with the hold point as a
goal at rest, whose neighbour part (eq. 5 below L_r, the closing-speed brake) is never ramped. Over real UDP."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from link_helpers import peer_link
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.config.mission import load_mission
from flycam_sitl.adapters.mavlink.client.link import VehicleLink
from flycam_sitl.adapters.zenoh_bus import codec, keys
from flycam_sitl.adapters.zenoh_bus.neighbours import NeighbourTable
from flycam_sitl.apps.agent.setpoints import Setpoints

MISSION = load_mission(Path(__file__).resolve().parents[1] / "mission" / "lattice48_straight.toml")
HERE = np.array([1.0, 2.0, -7.0])
POSITION_IGNORE = 0b111  # type_mask bits of x, y, z


def _vehicle(link: VehicleLink) -> None:
    tm = link.tm
    tm.t, tm.x, tm.v, tm.q = 5.0, HERE.copy(), np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])


def _table(offset: tuple[float, float, float], v: tuple[float, float, float]) -> NeighbourTable:
    table = NeighbourTable(own_id=0)
    x = HERE + np.array(offset)
    state = codec.AgentState(agent_id=1, t=5.0, x=x, v=np.array(v), q=np.array([1.0, 0, 0, 0]),
                             flags=codec.FLAG_READY, seq=1)  # fmt: skip
    assert table.offer(keys.agent_state("t", keys.cell_of(x, MISSION.law.rho), 1), codec.encode_agent(state))
    return table


def _sent(rx) -> mavlink.MAVLink_set_position_target_local_ned_message:
    msg = mavlink.MAVLink(None).decode(bytearray(rx.recv(512)))
    assert msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
    return msg


def test_a_neighbour_inside_the_repulsion_range_pushes_the_hold_away() -> None:
    with peer_link() as (link, rx):
        _vehicle(link)
        sp = Setpoints(MISSION, 0, np.random.default_rng(0))
        assert sp.hold(link, _table((1.5, 0.0, 0.0), (0.0, 0.0, 0.0))) is True  # 1.5 m north, below L_r = 2.8 m
        msg = _sent(rx)
        assert msg.type_mask & POSITION_IGNORE == POSITION_IGNORE  # a velocity step, not the hold point
        assert msg.vx < -0.1 and abs(msg.vy) < 1e-6 and abs(msg.vz) < 1e-6  # straight away from it (south)
        assert abs(msg.yaw) < 1e-6  # at the hold's heading


def test_a_fast_closing_neighbour_is_braked_for_beyond_the_repulsion_range() -> None:
    with peer_link() as (link, rx):
        _vehicle(link)
        sp = Setpoints(MISSION, 0, np.random.default_rng(0))
        # 5 m east (beyond L_r), coming at 6 m/s: more than the 2.1 m/s the brake allows at that gap
        assert sp.hold(link, _table((0.0, 5.0, 0.0), (0.0, -6.0, 0.0))) is True
        msg = _sent(rx)
        assert msg.vy < -0.5 and abs(msg.vx) < 1e-6  # gives way westwards


def test_without_a_neighbour_near_it_is_the_plain_hold() -> None:
    with peer_link() as (link, rx), peer_link() as (link2, rx2):
        for lk in (link, link2):
            _vehicle(lk)
        avoiding, plain = (Setpoints(MISSION, 0, np.random.default_rng(0)) for _ in range(2))
        assert avoiding.hold(link, _table((6.0, 0.0, 0.0), (0.0, 0.0, 0.0))) is False  # 6 m, at rest
        assert plain.hold(link2) is False  # READY's hold: no table
        a, b = _sent(rx), _sent(rx2)
        assert a.get_msgbuf() == b.get_msgbuf()  # byte for byte the hold setpoint
        assert (a.x, a.y, a.z) == tuple(np.float32(HERE)) and a.type_mask & POSITION_IGNORE == 0
