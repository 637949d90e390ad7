"""A SITL fleet for a test: ``flycam-sitl sitl`` in a child process on free loopback ports, with ground truth.

    with SitlFleet(vehicles=2, speed=2.0) as fleet:
        url = f"udpin:127.0.0.1:{fleet.api_port(0)}"      # what the companion code under test connects to
        positions = fleet.truth()                          # (2, 3) NED metres in the fleet frame
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

from flycam_sitl.adapters.mavlink.team_time import utc_of
from flycam_sitl.testing.ports import FleetPorts, fleet_ports, sysid
from flycam_sitl.testing.process import StartStop, close_log
from flycam_sitl.testing.waiting import wait_until

F64 = NDArray[np.float64]

#: FleetConfig fields the kit chooses itself (ports and the truth block are per fleet)
_KIT_OWNED = ("vehicles", "speed", "truth_shm", "first_vehicle", "fleet_size",
              *(f.name for f in dataclasses.fields(FleetPorts)))  # fmt: skip


@dataclass(frozen=True)
class TruthSnapshot:
    """Ground truth of the whole fleet at one instant (fleet frame: NED, origin at home, metres)."""

    t: float  # simulated time, s
    position: F64  # (N, 3)
    velocity: F64  # (N, 3) m/s
    landed: NDArray[np.bool_]  # (N,) resting on the ground
    spawn: F64  # (N, 3) each vehicle's spawn point = the origin of its MAVLink LOCAL_NED frame
    utc: float = 0.0  # the team clock (UTC of SYSTEM_TIME: what agents and target stamp on) at ``t``


def autopilot_option(autopilot: str | Sequence[str]) -> list[str]:
    """``--autopilot`` option for the sitl command, or nothing for an all-PX4 fleet (the default of every version)."""
    names = [autopilot] if isinstance(autopilot, str) else list(autopilot)
    names = [n.strip().lower() for name in names for n in name.split(",") if n.strip()]
    if not names:
        raise ValueError("autopilot: give at least one autopilot name (e.g. 'px4')")
    return [] if all(n == "px4" for n in names) else ["--autopilot", ",".join(names)]


PORT_ATTEMPTS = 3  # starts on new free ports when one was taken between the search and the bind


class SitlFleet(StartStop):
    """N simulated vehicles (``flycam-sitl sitl``) on free ports; a context manager, or ``start()``/``stop()``.

    ``sitl_options`` are FleetConfig fields (airframe, seed, spacing, spawn, home, physics_rate, frame_steps,
    tlog_dir, signing_key, ...); the ports, the speed and the truth block are chosen here."""

    def __init__(self, vehicles: int = 1, speed: float = 1.0, autopilot: str | Sequence[str] = "px4", *,
                 log_dir: str | Path | None = None, ready_timeout: float = 180.0,
                 **sitl_options: Any) -> None:  # fmt: skip
        from flycam_sitl.apps.sitl.config import FleetConfig

        known = {f.name for f in dataclasses.fields(FleetConfig)}
        bad = sorted(k for k in sitl_options if k not in known or k in _KIT_OWNED)
        if bad:
            allowed = ", ".join(sorted(known - set(_KIT_OWNED)))
            raise TypeError(f"SitlFleet: unknown or kit-chosen option(s) {', '.join(bad)}; options: {allowed}")
        if not (speed > 0 and not math.isnan(speed)):
            raise ValueError(f"speed must be > 0 (math.inf = as fast as possible), got {speed}")
        self.vehicles = int(vehicles)
        self.speed = float(speed)
        self.ports = fleet_ports(self.vehicles)
        p = self.ports
        sitl_options.setdefault("utc_start", float(int(time.time())))  # known: truth <-> the team clock
        self.config = FleetConfig(vehicles=self.vehicles, speed=self.speed, base_port=p.base_port,
                                  api_local_base=p.api_local_base, gcs_local_base=p.gcs_local_base,
                                  gcs_port=p.gcs_port, **sitl_options)  # fmt: skip
        problems = self.config.validate()
        if problems:
            raise ValueError("SitlFleet: " + "; ".join(problems))
        self.extra_args = autopilot_option(autopilot)
        self.log = Path(log_dir or tempfile.mkdtemp(prefix="flycam_kit_")) / "sitl.log"
        self.ready_timeout = ready_timeout
        self._proc: Any = None  # FleetProcess, imported when started
        self._started = False  # started once: its ports are in use by the code under test
        self._log_file: IO[bytes] | None = None

    # ------------------------------------------------------------------ addresses
    @property
    def gcs_port(self) -> int:
        """The UDP port the vehicles' GCS links send to (a ground station listens there); for fleets split into
        several MAVLink networks, that of the first (``gcs_port_of(i)`` for vehicle i's)."""
        return self.ports.gcs_port

    def gcs_port_of(self, i: int) -> int:
        return self.ports.gcs_port_of(self._index(i))

    def api_port(self, i: int) -> int:
        """The UDP port vehicle ``i``'s API link sends to: a client listens with ``udpin:127.0.0.1:PORT``."""
        return self.ports.api_port(self._index(i))

    def api_local_port(self, i: int) -> int:
        """The port vehicle ``i``'s API link listens on (a client may also start with ``udpout:127.0.0.1:PORT``)."""
        return self.ports.api_local_port(self._index(i))

    def gcs_local_port(self, i: int) -> int:
        """The port vehicle ``i``'s GCS link listens on (a second ground station may talk to it there)."""
        return self.ports.gcs_local_port(self._index(i))

    def sysid(self, i: int) -> int:
        """MAVLink system id of vehicle ``i`` (0-based)."""
        return sysid(self._index(i), getattr(self.config, "sysid_base", 1))

    def _index(self, i: int) -> int:
        if not 0 <= i < self.vehicles:
            raise IndexError(f"vehicle index {i} outside 0..{self.vehicles - 1}")
        return i

    # ------------------------------------------------------------------ life cycle
    def start(self) -> SitlFleet:
        from flycam_sitl.apps.sitl.process import FleetProcess

        if self._proc is not None:
            raise RuntimeError("fleet already started")
        self.log.parent.mkdir(parents=True, exist_ok=True)
        for attempt in range(1, PORT_ATTEMPTS + 1):
            self._log_file = open(self.log, "wb")  # noqa: SIM115 - closed in stop()
            self._proc = FleetProcess(self.config, ready_timeout=self.ready_timeout, stderr=self._log_file.fileno(),
                                      extra_args=self.extra_args)  # fmt: skip
            try:
                self._proc.start()
            except RuntimeError as exc:
                self.stop()
                tail = self._stderr_tail()
                # the search and the bind are not atomic: a port taken meanwhile is searched again (first start
                # only: a restart keeps the ports the code under test already uses)
                if "Address already in use" in tail and not self._started and attempt < PORT_ATTEMPTS:
                    self._new_ports()
                    continue
                raise RuntimeError(f"{exc} (waited up to {self.ready_timeout:g} s: a first run also compiles the "
                                   f"physics kernels); stderr: {tail}") from None
            break
        self._started = True
        return self

    def _new_ports(self) -> None:
        self.ports = p = fleet_ports(self.vehicles)
        self.config = dataclasses.replace(self.config, base_port=p.base_port, api_local_base=p.api_local_base,
                                          gcs_local_base=p.gcs_local_base, gcs_port=p.gcs_port)  # fmt: skip

    def _stderr_tail(self) -> str:
        text = self.log.read_text(errors="replace") if self.log.exists() else ""
        return " | ".join(text.splitlines()[-6:]) or "(empty)"

    @property
    def lines(self) -> list[str]:
        """The fleet's stdout lines so far (``vehicle i: sysid ...``, ``fleet ready``, ...)."""
        return [] if self._proc is None else list(self._proc.lines)

    def running(self) -> bool:
        return self._proc is not None and self._proc.proc is not None and self._proc.proc.poll() is None

    def stop(self) -> int | None:
        """Stop the fleet (SIGTERM); returns its exit code (0 = clean), None if it never started."""
        rc = self._proc.stop() if self._proc is not None else None
        self._proc = None
        close_log(self._log_file)
        self._log_file = None
        return rc

    # ------------------------------------------------------------------ ground truth
    def snapshot(self) -> TruthSnapshot:
        """Time, positions, velocities, landed flags and spawn points of every vehicle (a consistent copy)."""
        from flycam_sitl.core.state import VehicleState

        if self._proc is None:
            raise RuntimeError("fleet not started")
        proc = self._proc
        # the block exists from "fleet ready" on; its first frame follows within a frame or two
        t, data, spawn = wait_until(lambda: (r := proc.truth())[0] > 0.0 and r, self.ready_timeout,
                                    "the fleet's first ground-truth frame", lambda: self._stderr_tail())  # fmt: skip
        s = VehicleState(np.array(data, dtype=np.float64))
        return TruthSnapshot(t=float(t), position=s.x.copy(), velocity=s.v.copy(), landed=s.landed.copy(),
                             spawn=np.array(spawn, dtype=np.float64),
                             utc=utc_of(float(t), self.config.utc_start or 0.0))  # fmt: skip

    def truth(self) -> F64:
        """(N, 3) NED positions (m) of every vehicle in the fleet frame (origin at home, on the ground)."""
        return self.snapshot().position

    def sim_time(self) -> float:
        return self.snapshot().t
