"""The live view and the replay files in a real headless Chromium (Selenium WebDriver, Debian's chromium-driver)."""

from __future__ import annotations

import contextlib
import math
import os
import re
import signal
import struct
import threading
import uuid
from collections.abc import Iterator
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import pytest
from browser import Browser, chromium_path
from proc_helpers import spawn_cli, wait_for

from flycam_sitl.adapters.ports import free_udp_block

pytestmark = pytest.mark.slow

if chromium_path() is None:
    if os.environ.get("CI"):
        raise RuntimeError("chromium is missing in CI (.ci/run installs it)")
    pytest.skip("chromium is not installed (apt-get install chromium; .ci/run does it)", allow_module_level=True)

ROWS = "Array.from(document.querySelectorAll('#vehicles tbody tr'))"
TABLE = (f"{ROWS}.map(r => ({{id: +r.dataset.id, mode: r.dataset.mode, armed: r.children[2].textContent, "
         "alt: +r.querySelector('.alt').textContent, north: +r.querySelector('.north').textContent}))")  # fmt: skip


def _png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    w, h = struct.unpack(">II", head[16:24])
    return int(w), int(h)


class Fleet:
    """``python -m flycam_sitl sitl`` with ground truth (and status) in shared memory ``name``."""

    def __init__(self, name: str, n: int, log: Path) -> None:
        self.n = n
        self.base = free_udp_block(n)
        self.api_local = free_udp_block(n)
        self.proc = spawn_cli(["sitl", "--vehicles", str(n), "--truth-shm", name, "--base-port", str(self.base),
                               "--api-local-base", str(self.api_local), "--gcs-port", "0",
                               "--gcs-local-base", str(free_udp_block(n))], log)  # fmt: skip
        self.log = log
        assert wait_for(lambda: "fleet ready" in log.read_text(errors="replace"), 60), log.read_text()

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            self.proc.wait(20)


@contextlib.contextmanager
def view_server(name: str, log: Path) -> Iterator[str]:
    proc = spawn_cli(["view", "--truth-shm", name, "--port", "0"], log)
    try:
        assert wait_for(lambda: "view: http" in log.read_text(errors="replace"), 30), log.read_text()
        m = re.search(r"view: (http://127\.0\.0\.1:\d+/)", log.read_text())
        assert m is not None
        yield m.group(1)
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(10)


@contextlib.contextmanager
def take_off(api_local_port: int, sysid: int) -> Iterator[None]:
    """A pymavlink client on one vehicle's API link: heartbeats at 2 Hz, arm, take off to MIS_TAKEOFF_ALT."""
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{api_local_port}", source_system=255, dialect="common")
    stop = threading.Event()

    def beat() -> None:
        while not stop.wait(0.5):
            conn.mav.heartbeat_send(6, 8, 0, 0, 0)

    th = threading.Thread(target=beat, daemon=True)
    try:
        hb = None
        for _ in range(40):
            conn.mav.heartbeat_send(6, 8, 0, 0, 0)
            hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if hb is not None:
                break
        assert hb is not None and hb.get_srcSystem() == sysid
        th.start()
        conn.target_system, conn.target_component = sysid, 1
        conn.arducopter_arm()
        assert conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=5).result == 0
        conn.mav.command_long_send(sysid, 1, 22, 0, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
        yield
    finally:
        stop.set()
        conn.close()


def test_live_view_lists_every_vehicle_with_its_mode_and_positions_move(tmp_path: Path) -> None:
    name = f"flycam_test_{uuid.uuid4().hex[:8]}"
    fleet = Fleet(name, 3, tmp_path / "sitl.log")
    try:
        with view_server(name, tmp_path / "view.log") as url, Browser(url) as b:
            rows = b.wait_for(f"{ROWS}.length === 3 && (t => t.every(r => r.mode !== '?') && t)({TABLE})", 30)
            assert sorted(r["id"] for r in rows) == [1, 2, 3]
            assert {r["mode"] for r in rows} == {"HOLD"} and {r["armed"] for r in rows} == {"no"}
            assert all(abs(r["alt"]) < 0.05 for r in rows)
            with take_off(fleet.api_local, 1):
                rows = b.wait_for(f"(t => t.find(r => r.id === 1 && r.alt > 1.5) && t)({TABLE})", 40)
                by_id = {r["id"]: r for r in rows}
                assert by_id[1]["armed"] == "yes" and by_id[1]["mode"] in ("TAKEOFF", "HOLD")
                assert by_id[2]["mode"] == "HOLD" and by_id[2]["armed"] == "no" and abs(by_id[2]["alt"]) < 0.05
                higher = b.wait_for(f"(t => t.find(r => r.id === 1 && r.alt > {by_id[1]['alt'] + 0.2}))({TABLE})",
                                    20)  # fmt: skip
                assert higher["alt"] > by_id[1]["alt"]  # the page keeps following the climb
                assert b.evaluate("document.getElementById('fleet-state').textContent") == "live"
                assert b.evaluate("+document.getElementById('nveh').textContent") == 3
                shot = b.screenshot(tmp_path / "live_view.png")
                if os.environ.get("FLYCAM_SHOTS"):  # keep a copy (docs/img is made this way)
                    b.screenshot(Path(os.environ["FLYCAM_SHOTS"]) / "live_view_test.png")
    finally:
        fleet.stop()
    assert _png_size(shot) == (1400, 900) and shot.stat().st_size > 20_000


def test_live_view_survives_the_fleet_stopping_and_restarting(tmp_path: Path) -> None:
    name = f"flycam_test_{uuid.uuid4().hex[:8]}"
    fleet = Fleet(name, 3, tmp_path / "sitl1.log")
    try:
        with view_server(name, tmp_path / "view.log") as url, Browser(url) as b:
            b.wait_for(f"{ROWS}.length === 3", 30)
            b.evaluate("window.__same_page = 1")
            fleet.stop()
            b.wait_for("document.getElementById('fleet-state').textContent !== 'live'", 20)
            fleet = Fleet(name, 4, tmp_path / "sitl2.log")
            rows = b.wait_for(f"{ROWS}.length === 4 && (t => t.every(r => r.mode !== '?') && t)({TABLE})", 30)
            assert sorted(r["id"] for r in rows) == [1, 2, 3, 4] and {r["mode"] for r in rows} == {"HOLD"}
            assert b.evaluate("window.__same_page") == 1  # the same page, not a reload
            assert b.evaluate("document.getElementById('session').textContent") == "2"
            events = b.evaluate("document.getElementById('events').textContent")
            assert "fleet session 1: 3 vehicles" in events and "fleet session 2: 4 vehicles" in events
    finally:
        fleet.stop()


class _Quiet(SimpleHTTPRequestHandler):
    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002
        pass


def test_replay_files_open_in_chromium(tmp_path: Path) -> None:
    from test_replay import short_flight

    from flycam_sitl.apps.replay.render import draw_flight

    paths = draw_flight(short_flight(), tmp_path)
    names = [p.name for p in paths]
    assert names[:2] == ["trajectories.png", "flight.gif"]
    (tmp_path / "index.html").write_text('<img id="png" src="trajectories.png"><img id="gif" src="flight.gif">')
    handler = type("H", (_Quiet,), {"__init__": lambda s, *a, **k: _Quiet.__init__(s, *a, directory=str(tmp_path),
                                                                                    **k)})  # fmt: skip
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    try:
        with Browser(f"http://127.0.0.1:{httpd.server_address[1]}/index.html") as b:
            sizes = b.wait_for("(() => { const p = document.getElementById('png'), g = document.getElementById('gif');"
                               " return p && g && p.complete && g.complete && p.naturalWidth > 0 &&"
                               " g.naturalWidth > 0 && [p.naturalWidth, p.naturalHeight, g.naturalWidth,"
                               " g.naturalHeight]; })()", 30)  # fmt: skip
            assert sizes == [800, 900, 560, 560]
            frames = b.evaluate_async("(async () => { if (!('ImageDecoder' in window)) return -1;"
                                " const d = new ImageDecoder({data: await (await fetch('flight.gif')).arrayBuffer(),"
                                " type: 'image/gif'}); await d.tracks.ready; await d.completed;"
                                " return d.tracks.selectedTrack.frameCount; })()")  # fmt: skip
    finally:
        httpd.shutdown()
        httpd.server_close()
    from PIL import Image

    with Image.open(tmp_path / "flight.gif") as im:
        n_frames = im.n_frames
    assert n_frames > 10
    assert frames == n_frames  # Chromium's own GIF decoder sees every frame


@pytest.mark.fullstack
def test_fly_view_shows_the_target_slots_and_formation_errors(tmp_path: Path) -> None:
    from flycam_sitl.adapters.zenoh_bus.session import free_tcp_port

    port = free_tcp_port()
    log = tmp_path / "fly.log"
    root = Path(__file__).resolve().parents[1]
    # the take-off at x2; the mission as long in wall time as before (8 s) for the page to be read
    proc = spawn_cli(["fly", str(root / "mission" / "fc6_straight.toml"), "--out", str(tmp_path / "out"),
                      "--duration", "16", "--speed", "2", "--view", str(port)], log)  # fmt: skip
    try:
        assert wait_for(lambda: "mission t=" in log.read_text(errors="replace"), 180), log.read_text()[-2000:]
        with Browser(f"http://127.0.0.1:{port}/") as b:
            b.wait_for("document.getElementById('target').textContent.startsWith('t+')", 30)
            assert b.wait_for("+document.getElementById('agents').textContent === 6", 10)
            errors = b.wait_for(f"(t => t.length === 6 && t.every(r => r.mode === 'OFFBOARD') && "
                                f"{ROWS}.map(r => r.children[8].textContent))({TABLE})", 20)  # fmt: skip
            assert all(e != "-" and 0.0 <= float(e) < 20.0 for e in errors)
            # the formation-error chart and the slots are drawn: the chart has a history, the frame has 6 slots
            assert b.wait_for("view.history.length > 5 && view.frame.slots.length", 20) == 6
    finally:
        rc = proc.wait(240)
    assert rc == 0, log.read_text()[-2000:]
    assert (tmp_path / "out" / "logs" / "view.log").read_text().startswith("view: http://127.0.0.1:")
