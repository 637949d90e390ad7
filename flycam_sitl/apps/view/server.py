"""The live view's HTTP server (stdlib): the page, and ONE Server-Sent-Events stream of frames for every client.

A sampler thread builds one frame per period (``rate`` Hz) and hands the same bytes to every connected page:
server-side decimation, whatever the fleet's frame rate or the number of pages; a slow page skips to the newest
frame. Endpoints: ``/`` (index.html), ``/view.js``, ``/view.css``, ``/events`` (text/event-stream),
``/frame.json`` (the newest frame, for scripts). Binds 127.0.0.1 only.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources

log = logging.getLogger("flycam_sitl.view")

STATIC = {"/": ("index.html", "text/html"), "/index.html": ("index.html", "text/html"),
          "/view.js": ("view.js", "text/javascript"), "/view.css": ("view.css", "text/css")}  # fmt: skip
KEEPALIVE_S = 5.0


class Hub:
    """The newest frame and a condition the stream handlers wait on."""

    def __init__(self) -> None:
        self.cond = threading.Condition()
        self.seq = 0
        self.data = b"{}"
        self.closed = False
        self.clients = 0

    def publish(self, data: bytes) -> None:
        with self.cond:
            self.seq += 1
            self.data = data
            self.cond.notify_all()

    def next(self, after: int, timeout: float) -> tuple[int, bytes] | None:
        with self.cond:
            self.cond.wait_for(lambda: self.seq != after or self.closed, timeout)
            if self.closed or self.seq == after:
                return None
            return self.seq, self.data

    def close(self) -> None:
        with self.cond:
            self.closed = True
            self.cond.notify_all()


def _static(name: str) -> bytes:
    return resources.files("flycam_sitl.apps.view").joinpath("static", name).read_bytes()


class _Handler(BaseHTTPRequestHandler):
    hub: Hub
    protocol_version = "HTTP/1.1"

    def log_message(self, format: str, *args: object) -> None:  # noqa: A002 - stdlib signature
        log.debug("%s " + format, self.address_string(), *args)

    def _send(self, code: int, ctype: str, body: bytes) -> None:
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(body)

    def do_GET(self) -> None:  # noqa: N802 - stdlib name
        path = self.path.split("?", 1)[0]
        if path in STATIC:
            name, ctype = STATIC[path]
            self._send(200, f"{ctype}; charset=utf-8", _static(name))
        elif path == "/frame.json":
            self._send(200, "application/json", self.hub.data)
        elif path == "/events":
            self._stream()
        else:
            self._send(404, "text/plain; charset=utf-8", f"not found: {path}\n".encode())

    def _stream(self) -> None:
        hub = self.hub
        self.send_response(200)
        self.send_header("Content-Type", "text/event-stream")
        self.send_header("Cache-Control", "no-store")
        self.send_header("Connection", "close")
        self.end_headers()
        self.close_connection = True
        seq = 0
        with hub.cond:
            hub.clients += 1
        try:
            self.wfile.write(b"retry: 1000\n\n")
            while not hub.closed:
                got = hub.next(seq, KEEPALIVE_S)
                if got is None:
                    self.wfile.write(b": keep-alive\n\n")
                else:
                    seq, data = got
                    self.wfile.write(b"data: " + data + b"\n\n")
                self.wfile.flush()
        except (BrokenPipeError, ConnectionResetError, TimeoutError):
            pass
        finally:
            with hub.cond:
                hub.clients -= 1


class ViewServer:
    """``ViewServer(make_frame, port).start()``: serve the page; ``make_frame()`` -> JSON bytes at ``rate`` Hz."""

    def __init__(self, make_frame: Callable[[], bytes], port: int = 0, rate: float = 10.0) -> None:
        self.hub = Hub()
        handler = type("Handler", (_Handler,), {"hub": self.hub})
        self.httpd = ThreadingHTTPServer(("127.0.0.1", port), handler)
        self.httpd.daemon_threads = True
        self.make_frame = make_frame
        self.period = 1.0 / rate
        self.frames = 0
        self.frame_cpu_s = 0.0  # summed time spent building frames (for the benchmark)
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.httpd.server_address[1]}/"

    def _sample(self) -> None:
        next_t = time.monotonic()
        while not self._stop.is_set():
            t0 = time.monotonic()
            try:
                data = self.make_frame()
            except Exception:  # a bad sample must not end the view
                log.exception("building a frame failed")
            else:
                self.hub.publish(data)
                self.frames += 1
            self.frame_cpu_s += time.monotonic() - t0
            next_t = max(next_t + self.period, time.monotonic())
            self._stop.wait(next_t - time.monotonic())

    def start(self) -> ViewServer:
        for fn in (self.httpd.serve_forever, self._sample):
            th = threading.Thread(target=fn, daemon=True, name=f"view-{fn.__name__}")
            th.start()
            self._threads.append(th)
        return self

    def stop(self) -> None:
        self._stop.set()
        self.hub.close()
        self.httpd.shutdown()
        self.httpd.server_close()
        for th in self._threads:
            th.join(timeout=5)
