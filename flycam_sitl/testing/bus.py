"""A Zenoh router for a test (``flycam-sitl router`` on a free loopback port) with a client config for the
processes under test; multicast scouting stays off and nothing leaves 127.0.0.1.

    with ZenohRouter() as router:
        run(["my-agent", "--zenoh", str(router.client_config_file)])
        with router.session() as z: ...            # a client session of the test itself
"""

from __future__ import annotations

import contextlib
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

from flycam_sitl.testing.process import ManagedProcess, StartStop, cli_command
from flycam_sitl.testing.waiting import WaitTimeout

if TYPE_CHECKING:
    import zenoh

_ATTEMPTS = 3  # a free port can be taken between choosing and binding it


class ZenohRouter(StartStop):
    """``flycam-sitl router --listen tcp/127.0.0.1:PORT`` in a child process; ``endpoint``, ``client_config_file``."""

    def __init__(self, log_dir: str | Path | None = None, ready_timeout: float = 30.0) -> None:
        self.dir = Path(log_dir or tempfile.mkdtemp(prefix="flycam_kit_"))
        self.ready_timeout = ready_timeout
        self.port = 0
        self.client_config_file = self.dir / "zenoh-client.json5"
        self._proc: ManagedProcess | None = None

    @property
    def endpoint(self) -> str:
        """The router's endpoint, ``tcp/127.0.0.1:PORT``."""
        if not self.port:
            raise RuntimeError("router not started")
        return f"tcp/127.0.0.1:{self.port}"

    def start(self) -> ZenohRouter:
        from flycam_sitl.adapters.zenoh_bus import session

        last: WaitTimeout | None = None
        for _ in range(_ATTEMPTS):
            self.port = session.free_tcp_port()
            proc = ManagedProcess(cli_command(["router", "--listen", self.endpoint]), "zenoh router",
                                  self.dir / "router.log").start()  # fmt: skip
            try:
                proc.wait_output("router ready", self.ready_timeout)
            except WaitTimeout as exc:
                proc.stop()
                last = exc
                continue
            self._proc = proc
            session.write_client_config(self.client_config_file, self.endpoint)
            return self
        assert last is not None
        raise last

    def client_config(self) -> zenoh.Config:
        """A zenoh.Config of a client of this router (no listening socket, no scouting)."""
        from flycam_sitl.adapters.zenoh_bus import session

        return session.client_config(self.endpoint)

    @contextlib.contextmanager
    def session(self) -> Iterator[zenoh.Session]:
        """A client session of the test itself, closed on exit."""
        from flycam_sitl.adapters.zenoh_bus import session

        with session.open_session(self.client_config(), timeout_s=self.ready_timeout) as z:
            yield z

    def running(self) -> bool:
        return self._proc is not None and self._proc.running()

    def stop(self) -> int | None:
        rc = self._proc.stop() if self._proc is not None else None
        self._proc = None
        return rc
