"""Spatial-cell keys with real zenoh sessions over tcp/127.0.0.1: a reader hears only the cells around it, moves its
subscriptions as it flies and never misses a neighbour within rho while everybody crosses cell borders."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager

import numpy as np
import pytest
import zenoh

from flycam_sitl.adapters.zenoh_bus import codec, keys, session
from flycam_sitl.adapters.zenoh_bus.cells import CELL_HYSTERESIS_M, CellPublisher, wanted_cells
from flycam_sitl.adapters.zenoh_bus.neighbours import NeighbourTable, Received
from flycam_sitl.apps.agent.shared_bus import SharedFeeds

FLEET = "cells"
RHO = 8.0
STEPS = 70
NEAR = 6  # publishers flying with the reader (in and out of rho of it)
FAR = 4  # publishers flying 60 m away


def _positions(k: int) -> tuple[np.ndarray, np.ndarray]:
    """(reader position, (NEAR + FAR, 3) publisher positions) at step k (25 Hz): the reader flies 0.25 m per step
    (6 m/s, twice the law's approach speed) north-east across 8 m cells; the near publishers circle it at 3-11 m
    (crossing cell borders all the time), the far ones 60 m east."""
    base = np.array([-12.0 + 0.25 * k, -4.0 + 0.15 * k, -7.0 + 2.0 * math.sin(0.1 * k)])
    out = []
    for j in range(NEAR + FAR):
        ang = 0.15 * k + j * 2.0 * math.pi / NEAR
        r = 3.0 + 8.0 * (0.5 + 0.5 * math.sin(0.2 * k + j))
        off = np.array([r * math.cos(ang), r * math.sin(ang), 1.5 * math.cos(0.3 * k + j)])
        if j >= NEAR:
            off += np.array([0.0, 60.0, 0.0])
        out.append(base + off)
    return base, np.array(out)


def _wait(pred: Callable[[], bool], timeout: float = 5.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.002)
    return pred()


class Reader:
    """What the test checks: a table and how it is moved."""

    def __init__(self, table: NeighbourTable, follow: Callable[[np.ndarray], None]) -> None:
        self.table = table
        self.follow = follow
        self.heard: set[int] = set()
        offer = table.offer_received  # what table.offer and a host's fan-out both end in

        def recording_offer(key: str, parsed: tuple[int, keys.Cell] | None, rec: Received) -> codec.AgentState | None:
            stored = offer(key, parsed, rec)
            if stored is not None:
                self.heard.add(stored.agent_id)
            return stored

        table.offer_received = recording_offer  # type: ignore[method-assign]


@contextmanager
def _reader(kind: str, z: zenoh.Session, x0: np.ndarray) -> Iterator[Reader]:
    if kind == "agent":
        table = NeighbourTable(own_id=100)
        reader = Reader(table, table.follow)
        with table.attached(z, FLEET, near=x0, rho=RHO):
            yield reader
    else:  # a multi-agent host: reader 100 flies with the group, reader 101 sits far away (west)
        feeds = SharedFeeds([100, 101], rho=RHO)
        reader = Reader(feeds.table(100), lambda x: feeds.follow(100, x))
        far_reader = Reader(feeds.table(101), lambda x: feeds.follow(101, x))
        with feeds.attached(z, FLEET):
            far_reader.follow(np.array([0.0, -200.0, -7.0]))
            reader.follow(x0)
            yield reader
        assert far_reader.heard == set()  # nobody flies near it: the host offered it nothing


@pytest.mark.parametrize("kind", ["agent", "host"])
def test_reader_hears_only_nearby_cells_and_misses_no_neighbour(kind: str) -> None:
    ep = f"tcp/127.0.0.1:{session.free_tcp_port()}"
    with ExitStack() as stack:
        stack.enter_context(zenoh.open(session.router_config(ep)))
        zr = stack.enter_context(zenoh.open(session.client_config(ep)))
        zp = stack.enter_context(zenoh.open(session.client_config(ep)))
        pubs = [stack.enter_context(CellPublisher(zp, FLEET, j, RHO)) for j in range(NEAR + FAR)]
        x_r, xs = _positions(0)
        reader = stack.enter_context(_reader(kind, zr, x_r))
        checked, crossings = 0, 0
        for k in range(STEPS):
            x_r, xs = _positions(k)
            reader.follow(x_r)
            time.sleep(0.03)  # the reader moved its subscriptions; the publishers' next samples follow (25 Hz)
            for j, p in enumerate(pubs):
                cell = p.cell
                p.put(codec.encode_agent(codec.AgentState(j, float(k), xs[j], np.zeros(3))), xs[j])
                crossings += cell is not None and p.cell != cell
            within = {j for j in range(NEAR + FAR) if np.linalg.norm(xs[j] - x_r) <= RHO}
            last_put = [time.monotonic()]

            def got_all(within: set[int] = within, k: int = k, xs: np.ndarray = xs, last_put: list[float] = last_put,
                        ) -> bool:  # fmt: skip
                # present (alive, fresh) with one of its last three samples: zenoh's DROP congestion control (the
                # state publishers') may lose a sample, as the 25 Hz stream allows, but the neighbour is never lost
                present = {s.agent_id: s.t for s in reader.table.present()}
                if all(present.get(j, -1.0) >= k - 2 for j in within):
                    return True
                if time.monotonic() - last_put[0] > 0.04:  # the stream goes on while the reader waits (25 Hz): a
                    last_put[0] = time.monotonic()  # subscription a loaded machine declares late gets this sample
                    for j in within:
                        pubs[j].put(codec.encode_agent(codec.AgentState(j, float(k), xs[j], np.zeros(3))), xs[j])
                return False

            assert _wait(got_all, 20.0), (k, within, {s.agent_id: s.t for s in reader.table.present()})
            checked += len(within)
        assert crossings > 3 * NEAR  # everybody crossed cell borders, several times
        assert checked > STEPS * 2  # and neighbours were within rho most of the time
        assert reader.heard <= set(range(NEAR))  # never a sample of the far publishers
        assert reader.heard == set(range(NEAR))
        # liveliness per cell: a publisher that closes is gone from the table (its cell's token withdrawn)
        pubs[0].close()
        assert _wait(lambda: 0 not in reader.table.last_states(), 30.0)


def test_wanted_cells_cover_every_publisher_within_rho() -> None:
    rng = np.random.default_rng(1)
    for _ in range(500):
        x = rng.uniform(-30, 30, 3)
        u = rng.normal(0, 1, 3)
        x_pub = x + u / np.linalg.norm(u) * RHO * rng.uniform(0.5, 1.0)
        # the publisher's key cell may be its previous one, up to the hysteresis away
        p = CellPublisher(None, FLEET, 1, RHO)
        p.cell = keys.cell_of(x_pub + rng.uniform(-CELL_HYSTERESIS_M, CELL_HYSTERESIS_M, 3) * 0.99, RHO)
        cell = p.cell_for(x_pub)
        # the reader moved up to half the margin since its subscriptions were made
        x_old = x + rng.normal(0, 1, 3) * 0.25
        assert cell in wanted_cells(x_old, RHO, RHO)


def test_table_liveliness_per_cell() -> None:
    table = NeighbourTable(own_id=0)
    state = codec.encode_agent(codec.AgentState(3, 1.0, np.zeros(3), np.zeros(3)))
    a, b = (0, 0, 0), (1, 0, 0)
    table.token(3, a, True)
    table.token(3, b, True)  # moved: the new cell's token first ...
    table.token(3, a, False)  # ... then the old one goes: still alive
    assert table.offer(keys.agent_state(FLEET, b, 3), state) is not None
    table.token(3, b, False)  # its last token: gone, later samples refused
    assert table.offer(keys.agent_state(FLEET, b, 3), state) is None
    table.token(3, b, True)
    table.forget_cell(b)  # the reader stopped hearing b: unknown, not dead
    assert table.offer(keys.agent_state(FLEET, a, 3), state) is not None
