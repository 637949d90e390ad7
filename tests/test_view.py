"""The live view without a browser: shared-memory source, formation errors, frames, and the HTTP/SSE server."""

from __future__ import annotations

import json
import math
import time
import urllib.error
import urllib.request
import uuid
from collections.abc import Iterator

import numpy as np
import pytest

from flycam_sitl.adapters.mavlink.modes import FlightMode
from flycam_sitl.apps.sitl.status import MODES, Col, StatusWriter
from flycam_sitl.apps.sitl.truth import TruthWriter
from flycam_sitl.apps.view import source as src
from flycam_sitl.apps.view.bus import Bus, build_frame
from flycam_sitl.apps.view.server import ViewServer
from flycam_sitl.apps.view.source import FleetSource, Formation
from flycam_sitl.core.state import STATE_SIZE, VehicleState


class _FakeVehicle:
    def __init__(self, mode: FlightMode, armed: bool, battery: int, links: list[object]) -> None:
        self.mode, self.armed, self.battery_remaining, self.failsafe, self.landed_state = mode, armed, battery, False, 1
        self.links = links


class _FakeLink:
    def __init__(self, seen: dict[tuple[str, int], float]) -> None:
        self.remotes = seen


class _FakeFleet:
    def __init__(self, vehicles: list[_FakeVehicle]) -> None:
        self.vehicles = vehicles


@pytest.fixture
def shm_name() -> Iterator[str]:
    yield f"flycam_vt_{uuid.uuid4().hex[:8]}"


def _rows(x: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    return VehicleState.on_ground(x, yaw=yaw).data.copy()


def test_source_reads_truth_and_status_and_frames_carry_them(shm_name: str) -> None:
    n = 3
    spawn = np.array([[0.0, 0.0, 0.0], [0.0, 3.0, 0.0], [1.0, 6.0, 0.0]])
    tw = TruthWriter(shm_name, n, spawn)
    sw = StatusWriter(shm_name, n)
    try:
        data = _rows(np.zeros((n, 3)), np.array([0.0, math.pi / 2, -math.pi / 2]))
        data[0, 2] = -2.5  # vehicle 1 flies 2.5 m up
        tw.write(1.25, data)
        now = time.monotonic()
        fleet = _FakeFleet([_FakeVehicle(FlightMode.TAKEOFF, True, 97, [_FakeLink({("127.0.0.1", 1): now - 0.4})]),
                            _FakeVehicle(FlightMode.HOLD, False, 100, [_FakeLink({})]),
                            _FakeVehicle(FlightMode.OFFBOARD, True, 55, [])])  # fmt: skip
        sw.write(1.25, fleet)  # type: ignore[arg-type]
        source = FleetSource(shm_name)
        snap = source.poll()
        assert snap is not None and source.state == "live" and source.session == 1
        assert snap.status is not None and snap.status.modes() == ["TAKEOFF", "HOLD", "OFFBOARD"]
        assert snap.status.rows[0, Col.LINK_AGE] == pytest.approx(0.4, abs=0.2)
        assert snap.status.rows[1, Col.LINK_AGE] == -1.0
        frame = json.loads(build_frame(7, source.state, source.session, snap, Bus()).to_json())
        assert frame["n"] == 3 and frame["t"] == 1.25 and frame["seq"] == 7
        assert frame["north"] == [0.0, 0.0, 1.0] and frame["east"] == [0.0, 3.0, 6.0]
        assert frame["alt"] == [2.5, 0.0, 0.0]
        assert frame["yaw"] == [0, 90, -90]
        assert [frame["modes"][m] for m in frame["mode"]] == ["TAKEOFF", "HOLD", "OFFBOARD"]
        assert frame["armed"] == [1, 0, 1] and frame["battery"] == [97, 100, 55]
        assert frame["target"] is None and frame["error"] is None
        source.close()
    finally:
        sw.close()
        tw.close()


def test_source_notices_a_stopped_fleet_and_attaches_to_the_next(
    shm_name: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(src, "STALE_S", 0.2)
    source = FleetSource(shm_name)
    assert source.poll() is None and source.state == "waiting"
    tw = TruthWriter(shm_name, 2, np.zeros((2, 3)))
    tw.write(5.0, np.zeros((2, STATE_SIZE)))
    assert source.poll() is not None and source.session == 1
    time.sleep(0.3)  # the clock stands still: the fleet stopped
    assert source.poll() is None and source.state == "stale"
    tw.close()
    assert source.poll() is None and source.state == "waiting"
    tw = TruthWriter(shm_name, 4, np.zeros((4, 3)))  # a new fleet under the same name
    try:
        tw.write(0.01, np.zeros((4, STATE_SIZE)))
        snap = source.poll()
        assert snap is not None and len(snap.rows) == 4 and source.session == 2 and snap.status is None
        tw.write(0.02, np.zeros((4, STATE_SIZE)))
        assert source.poll() is not None and source.session == 2
    finally:
        source.close()
        tw.close()


def test_a_fleet_that_stalls_and_moves_on_is_the_same_session(shm_name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """A loaded machine may hold a fleet's clock still for longer than STALE_S: stale, then live again, same fleet
    (its own truth block), so the same session; a new block under the name is a new session even at a later t."""
    monkeypatch.setattr(src, "STALE_S", 0.2)
    source = FleetSource(shm_name)
    tw = TruthWriter(shm_name, 2, np.zeros((2, 3)))
    try:
        tw.write(5.0, np.zeros((2, STATE_SIZE)))
        assert source.poll() is not None and source.session == 1
        time.sleep(0.3)
        assert source.poll() is None and source.state == "stale"
        tw.write(5.5, np.zeros((2, STATE_SIZE)))  # it moves on
        assert source.poll() is not None and source.state == "live" and source.session == 1
        time.sleep(0.3)
        assert source.poll() is None and source.state == "stale"
    finally:
        tw.close()
    tw = TruthWriter(shm_name, 2, np.zeros((2, 3)))  # a new fleet, its clock already past the old one's
    try:
        tw.write(9.0, np.zeros((2, STATE_SIZE)))
        assert source.poll() is not None and source.session == 2
    finally:
        source.close()
        tw.close()


def test_formation_slots_turn_with_the_target_and_errors_are_distances() -> None:
    offsets = np.array([[6.0, 0.0, -7.0], [0.0, 6.0, -7.0]])
    f = Formation(offsets)
    slots = f.slots(np.array([10.0, 20.0, 0.0]), math.pi / 2)  # the target heads east
    assert np.allclose(slots, [[10.0, 26.0, -7.0], [4.0, 20.0, -7.0]])
    x = np.array([[10.0, 26.0, -7.0], [4.0, 23.0, -3.0], [0.0, 0.0, 0.0]])  # a third vehicle has no slot
    assert np.allclose(Formation.errors(x, slots), [0.0, 5.0])


def _get(url: str) -> tuple[int, str, bytes]:
    try:
        with urllib.request.urlopen(url, timeout=10) as r:
            return r.status, r.headers["Content-Type"], r.read()
    except urllib.error.HTTPError as exc:
        return exc.code, exc.headers["Content-Type"], exc.read()


def test_server_serves_the_page_and_one_stream_of_the_newest_frames() -> None:
    count = [0]

    def make() -> bytes:
        count[0] += 1
        if count[0] == 3:
            raise RuntimeError("a bad sample")  # logged; the view goes on
        return json.dumps({"seq": count[0]}).encode()

    server = ViewServer(make, port=0, rate=20.0).start()
    try:
        code, ctype, body = _get(server.url)
        assert code == 200 and ctype.startswith("text/html") and b"view.js" in body
        code, ctype, body = _get(server.url + "view.js")
        assert code == 200 and b"EventSource" in body and b"http" not in body.replace(b"http://", b"")
        code, _, body = _get(server.url + "nope")
        assert code == 404 and b"not found: /nope" in body
        with urllib.request.urlopen(server.url + "events", timeout=10) as r:
            assert r.headers["Content-Type"] == "text/event-stream"
            assert r.readline() == b"retry: 1000\n"
            seqs: list[int] = []
            while len(seqs) < 5:
                line = r.readline()
                if line.startswith(b"data: "):
                    seqs.append(json.loads(line[6:])["seq"])
            assert server.hub.clients == 1
        assert seqs == sorted(seqs) and 3 not in seqs and len(set(seqs)) == 5
        assert json.loads(_get(server.url + "frame.json")[2])["seq"] >= seqs[-1]
    finally:
        server.stop()
    assert server.frames >= 5  # the failed sample did not stop the sampler


def test_view_cli_errors(capsys: pytest.CaptureFixture[str]) -> None:
    from flycam_sitl.apps.cli import main

    assert main(["view", "--truth-shm", "x", "--mission", "/nonexistent.toml"]) == 2
    assert "flycam-sitl view: error:" in capsys.readouterr().err
    assert main(["view", "--truth-shm", "x", "--zenoh", "z.json5"]) == 2
    assert "--zenoh needs --fleet NAME or --mission FILE" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["view", "--truth-shm", "x", "--port", "70000"])
    assert exc.value.code == 2


def test_modes_table_is_every_flight_mode() -> None:
    from flycam_sitl.adapters.mavlink.copter_modes import CopterMode

    assert set(MODES) == set(FlightMode) | set(CopterMode) and len(MODES) == len(FlightMode) + len(CopterMode)
