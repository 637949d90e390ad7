"""Live-view benchmark: can `flycam-sitl view` keep up with 1000 vehicles at >= 10 Hz?

A writer process (spawn) fills a truth block and a status block of N vehicles at 100 Hz (the fleet's frame rate,
vehicles moving on circles; the status rows are written by the real StatusWriter from a real Fleet object's
vehicles, so its cost is the one the fleet loop pays). This process runs the view exactly as the CLI does
(FleetSource + build_frame + ViewServer) at the requested rate, with K SSE clients reading and parsing every frame.
Prints per size: frames/s received per client, frame build time (mean, p99 ms), frame size, the view process's CPU,
and the status writer's cost per write in the fleet; the summary JSON object on the last line.

    python benchmarks/view.py [--sizes 100,1000] [--rate 10] [--clients 2] [--duration 10] [--browser]

With --browser, headless Chromium (tests/browser.py) also shows the page during the measurement and the page's own
count of frames drawn per second is reported (``page_frames_per_s``).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import threading
import time
import urllib.request
import uuid
from pathlib import Path

import numpy as np
import psutil

from flycam_sitl.adapters.ports import free_udp_block


def writer(name: str, n: int, stop: mp.synchronize.Event, status_ms: mp.Queue) -> None:  # type: ignore[name-defined]
    from flycam_sitl.apps.sitl import FleetConfig
    from flycam_sitl.apps.sitl.fleet import Fleet
    from flycam_sitl.apps.sitl.status import StatusWriter
    from flycam_sitl.apps.sitl.truth import TruthWriter
    from flycam_sitl.core.state import VehicleState

    fleet = Fleet(FleetConfig(vehicles=n, base_port=free_udp_block(n), gcs_port=0, api_local_base=free_udp_block(n),
                              gcs_local_base=free_udp_block(n)))  # fmt: skip
    truth = TruthWriter(name, n, fleet.spawn)
    status = StatusWriter(name, n)
    data = VehicleState.on_ground(np.zeros((n, 3))).data.copy()
    phase = np.linspace(0, 2 * np.pi, n, endpoint=False)
    t, k, cost = 0.0, 0, []
    try:
        while not stop.is_set():
            t += 0.01
            k += 1
            data[:, 0] = 5 * np.cos(phase + 0.2 * t)
            data[:, 1] = 5 * np.sin(phase + 0.2 * t)
            data[:, 2] = -7.0
            truth.write(t, data)
            if k % 10 == 0:  # the fleet's observer period: 10 frames
                c0 = time.perf_counter()
                status.write(t, fleet)
                cost.append(time.perf_counter() - c0)
            time.sleep(0.01)
    finally:
        status_ms.put(1000 * float(np.mean(cost)) if cost else 0.0)
        status.close()
        truth.close()
        fleet.close()


def client(url: str, stop: threading.Event, got: list[float], sizes: list[int]) -> None:
    with urllib.request.urlopen(url + "events", timeout=10) as r:
        while not stop.is_set():
            line = r.readline()
            if line.startswith(b"data: "):
                frame = json.loads(line[6:])
                if frame.get("n"):
                    got.append(time.monotonic())
                    sizes.append(len(line))


def _page_rate(url: str, duration: float) -> float:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from browser import Browser

    with Browser(url) as b:
        b.wait_for("document.querySelectorAll('#vehicles tbody tr').length > 0", 60)
        n0, t0 = b.evaluate("view.drawn"), time.monotonic()
        time.sleep(duration)
        n1, t1 = b.evaluate("view.drawn"), time.monotonic()
    return float(n1 - n0) / (t1 - t0)


def one(n: int, rate: float, clients: int, duration: float, browser: bool = False) -> dict[str, object]:
    from flycam_sitl.apps.view.bus import Bus, build_frame
    from flycam_sitl.apps.view.server import ViewServer
    from flycam_sitl.apps.view.source import FleetSource

    name = f"flycam_bench_{uuid.uuid4().hex[:8]}"
    ctx = mp.get_context("spawn")
    stop_w = ctx.Event()
    q: mp.Queue[float] = ctx.Queue()
    proc = ctx.Process(target=writer, args=(name, n, stop_w, q))
    proc.start()
    source = FleetSource(name)
    builds: list[float] = []
    seq = [0]

    def make() -> bytes:
        c0 = time.perf_counter()
        seq[0] += 1
        data = build_frame(seq[0], source.state, source.session, source.poll(), Bus()).to_json()
        builds.append(time.perf_counter() - c0)
        return data

    server = ViewServer(make, 0, rate).start()
    deadline = time.monotonic() + 60
    while source.state != "live" and time.monotonic() < deadline:
        time.sleep(0.1)
    stop_c = threading.Event()
    got: list[list[float]] = [[] for _ in range(clients)]
    sizes: list[int] = []
    threads = [threading.Thread(target=client, args=(server.url, stop_c, got[i], sizes), daemon=True)
               for i in range(clients)]  # fmt: skip
    me = psutil.Process()
    for th in threads:
        th.start()
    time.sleep(1.0)
    builds.clear()
    cpu0, w0 = me.cpu_times(), time.monotonic()
    counts0 = [len(g) for g in got]
    page = _page_rate(server.url, duration) if browser else None
    if not browser:
        time.sleep(duration)
    cpu1, w1 = me.cpu_times(), time.monotonic()
    counts1 = [len(g) for g in got]
    stop_c.set()
    server.stop()
    source.close()
    stop_w.set()
    proc.join(30)
    status_ms = q.get(timeout=10)
    fps = [(c1 - c0) / (w1 - w0) for c0, c1 in zip(counts0, counts1, strict=True)]
    b = np.array(builds) * 1000
    return {"vehicles": n, "rate_hz": rate, "clients": clients, "frames_per_s_per_client": [round(f, 2) for f in fps],
            "build_ms_mean": round(float(b.mean()), 2), "build_ms_p99": round(float(np.percentile(b, 99)), 2),
            "frame_kB": round(float(np.mean(sizes)) / 1000, 1),
            "view_cpu_pct": round(100 * ((cpu1.user + cpu1.system) - (cpu0.user + cpu0.system)) / (w1 - w0), 1),
            "status_write_ms_in_fleet": round(status_ms, 2),
            "page_frames_per_s": None if page is None else round(page, 2)}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="100,1000")
    ap.add_argument("--rate", type=float, default=10.0)
    ap.add_argument("--clients", type=int, default=2)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--browser", action="store_true", help="also measure the page in headless Chromium")
    a = ap.parse_args()
    results = []
    for n in (int(s) for s in a.sizes.split(",")):
        r = one(n, a.rate, a.clients, a.duration, a.browser)
        print(json.dumps(r), flush=True)
        results.append(r)
    big = results[-1]
    print(json.dumps({"benchmark": "view", "vehicles": big["vehicles"], "rate_hz": a.rate,
                      "min_frames_per_s": min(min(r["frames_per_s_per_client"]) for r in results),  # type: ignore[type-var]
                      "results": results}))  # fmt: skip


if __name__ == "__main__":
    main()
