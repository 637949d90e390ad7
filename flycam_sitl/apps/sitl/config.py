"""Typed configuration of a SITL fleet (what the `sitl` CLI parses, what other apps pass to Fleet)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path

import numpy as np

from flycam_sitl.adapters.config.world import WorldSpec
from flycam_sitl.adapters.mavlink import addressing
from flycam_sitl.adapters.mavlink.addressing import VehicleAddress
from flycam_sitl.adapters.mavlink.geo import DEFAULT_HOME

DEFAULT_AIRFRAME = Path(__file__).resolve().parents[3] / "vehicles" / "x500.toml"
MIN_SPAWN_SEPARATION_M = 0.5  # two vehicles' spawn points (ground spots) must be at least this far apart


class TelemetryEncoder(Enum):
    """How the periodic telemetry is packed (apps/sitl/batch_streams.py): byte-identical either way."""

    BATCHED = "batched"  # the streams of telemetry_arrays.BATCHED in one batch_encode call per stream and frame
    PYMAVLINK = "pymavlink"  # every message built and packed by pymavlink


class InboundPath(Enum):
    """How the hot inbound messages are decoded and applied (apps/sitl/inbound.py): the same results either way."""

    BATCHED = "batched"  # setpoints, attitude targets, heartbeats of one poll decoded (and setpoints written) at once
    PYMAVLINK = "pymavlink"  # every message parsed by pymavlink and handled on its own


@dataclass
class FleetConfig:
    vehicles: int = 1
    airframe: str | Path | None = None  # vehicles/<name>.toml; None = DEFAULT_AIRFRAME
    # addresses (the rule: adapters/mavlink/addressing.py; p(i) = i for the first 10 vehicles)
    base_port: int = 14540  # vehicle i's API link sends to base_port + p(i)
    gcs_port: int = 14550  # block b's GCS links send to gcs_port + b; 0 disables the GCS links
    api_local_base: int = 14580  # vehicle i's API link binds api_local_base + p(i) (PX4)
    gcs_local_base: int = 18570  # vehicle i's GCS link binds gcs_local_base + p(i) (PX4)
    sysid_base: int = 1  # vehicle i's sysid is sysid_base + i % 250
    speed: float = 1.0  # sim seconds per wall second; math.inf = as fast as possible
    home: tuple[float, float, float] = DEFAULT_HOME
    bind: str = "127.0.0.1"
    remote_host: str = "127.0.0.1"
    tlog_dir: str | Path | None = None
    tlog_append: bool = False  # add to the tlogs already in tlog_dir (a restarted fleet: fly --restart-sitl)
    flight_log_min: float = 60.0  # minutes of flight log each vehicle keeps in memory (0: none; flight_log.py)
    signing_key: bytes | None = None
    seed: int = 0
    physics_rate: float = 500.0  # Hz, core step dt = 1 / physics_rate
    frame_steps: int = 5  # physics steps per fleet frame (frame = protocol tick: 100 Hz at the defaults)
    spacing: float = 3.0  # m between vehicles on the ground (a row along east, with seeded jitter)
    truth_shm: str | None = None  # shared-memory block name for ground truth (see truth.py)
    spawn: tuple[tuple[float, float], ...] | None = None  # (north, east) m of each vehicle; None = the row
    autopilot: tuple[str, ...] = ("px4",)  # personality of vehicle i: autopilot[i % len] (apps/sitl/personality)
    world: WorldSpec = field(default_factory=WorldSpec)  # wind, estimate noise, link faults (docs/world.md)
    battery_start: float = 100.0  # % charge of every pack at start (SIM_BAT_START; apps/sitl/battery.py)
    battery_drain: float = 0.0  # s for a hover to empty a full pack, 0 = physical (SIM_BAT_DRAIN)
    telemetry_encoder: TelemetryEncoder = TelemetryEncoder.BATCHED
    inbound: InboundPath = InboundPath.BATCHED
    # this fleet as vehicles first_vehicle .. first_vehicle + vehicles - 1 of a fleet of fleet_size (0: no larger
    # fleet): addresses, spawn row, random streams and names are those of the big fleet's vehicles (apps/sitl/multi.py)
    first_vehicle: int = 0
    fleet_size: int = 0
    processes: int = 0  # worker processes of `sitl --processes` (0: the default rule, multi.py); a Fleet is one
    utc_start: float | None = None  # unix time (UTC) of sim t = 0 in SYSTEM_TIME and GPS time; None: the start's
    # (UTC, unix wall time, rate): a running team's clock read UTC at that wall time and ran at rate sim s per wall s
    # (0: this fleet's speed); sim t = 0 then gets that UTC plus rate x the wall time since, when the loop starts (a
    # fleet restarted into a team: fly --restart-sitl)
    utc_resume: tuple[float, float, float] | None = None

    def unix_start_at(self, wall: float) -> float:
        """The UTC of sim t = 0 for a loop that starts at unix wall time ``wall``."""
        if self.utc_resume is not None:
            utc, at, rate = self.utc_resume
            rate = rate or (self.speed if math.isfinite(self.speed) else 1.0)
            return utc + rate * max(0.0, wall - at)
        return wall if self.utc_start is None else self.utc_start

    @property
    def total(self) -> int:
        """Vehicles of the whole fleet this one is a part of."""
        return self.fleet_size or self.first_vehicle + self.vehicles

    def validate(self) -> list[str]:
        if not (0 <= self.first_vehicle and self.first_vehicle + self.vehicles <= self.total):
            last = self.first_vehicle + self.vehicles - 1
            return [f"first_vehicle {self.first_vehicle}: vehicles {self.first_vehicle}..{last} outside a fleet of "
                    f"{self.total} (0..{self.total - 1})"]  # fmt: skip
        p = addressing.check(self.vehicles, self)
        if not p and self.total != self.vehicles:
            p = addressing.check(self.total, self)
        if not (self.speed > 0 and not math.isnan(self.speed)):
            p.append(f"speed: must be > 0 or max, got {self.speed}")
        lat, lon, alt = self.home
        if not (all(math.isfinite(v) for v in self.home) and -89 <= lat <= 89 and -180 <= lon <= 180
                and -500 <= alt <= 9000):  # fmt: skip
            p.append(f"home: need lat in [-89, 89], lon in [-180, 180], alt in [-500, 9000] m, got {self.home}")
        if not (50 <= self.physics_rate <= 5000):
            p.append(f"physics_rate: must be 50..5000 Hz, got {self.physics_rate}")
        if not (0.0 <= self.flight_log_min <= 1440.0):
            p.append(f"flight_log_min: must be 0..1440 minutes, got {self.flight_log_min}")
        if not (1 <= self.frame_steps <= 100):
            p.append(f"frame_steps: must be 1..100, got {self.frame_steps}")
        if self.utc_start is not None and not (math.isfinite(self.utc_start) and 1e9 <= self.utc_start <= 4e9):
            p.append(f"utc_start: must be a unix time in 1e9..4e9 s, got {self.utc_start}")
        if self.utc_resume is not None and not (
                len(self.utc_resume) == 3 and all(math.isfinite(v) and 1e9 <= v <= 4e9 for v in self.utc_resume[:2])
                and math.isfinite(self.utc_resume[2]) and 0.0 <= self.utc_resume[2] <= 1e6):  # fmt: skip
            p.append(f"utc_resume: must be two unix times (UTC, wall) in 1e9..4e9 s and a rate >= 0, got "
                     f"{self.utc_resume}")  # fmt: skip
        if self.utc_resume is not None and self.utc_start is not None:
            p.append("utc_resume: not with utc_start (one start of the clock)")
        if not (0.0 <= self.battery_start <= 100.0):
            p.append(f"battery_start: must be 0..100 %, got {self.battery_start}")
        if not (0.0 <= self.battery_drain <= 86400.0):
            p.append(f"battery_drain: must be 0..86400 s, got {self.battery_drain}")
        if not (math.isfinite(self.spacing) and self.spacing >= 0.5):
            p.append(f"spacing: must be >= 0.5 m, got {self.spacing}")
        from flycam_sitl.apps.sitl.personality import PERSONALITIES

        bad = [a for a in self.autopilot if a not in PERSONALITIES]
        if not self.autopilot or bad:
            p.append(f"autopilot: need one or more of {', '.join(PERSONALITIES)}, got {list(self.autopilot)}")
        if self.spawn is not None:
            pts = self.spawn
            if len(pts) != self.vehicles:
                p.append(f"spawn: need {self.vehicles} points, got {len(pts)}")
            elif not all(len(q) == 2 and all(math.isfinite(c) and abs(c) <= 1e5 for c in q) for q in pts):
                p.append("spawn: every point must be two finite numbers (north, east) within 100 km")
            else:
                close = [(i, j) for i in range(len(pts)) for j in range(i)
                         if math.dist(pts[i], pts[j]) < MIN_SPAWN_SEPARATION_M]  # fmt: skip
                if close:
                    i, j = close[0]
                    k = self.first_vehicle + 1
                    p.append(f"spawn: vehicles {j + k} and {i + k} closer than {MIN_SPAWN_SEPARATION_M:g} m")
        return p + [f"world {q}" for q in self.world.validate()]

    def address(self, i: int) -> VehicleAddress:
        """Block, sysid and ports of vehicle i of this fleet (the one rule, adapters/mavlink/addressing.py), i.e. of
        vehicle first_vehicle + i of the whole fleet."""
        return addressing.vehicle_address(self.first_vehicle + i, self)

    @property
    def dt(self) -> float:
        return 1.0 / self.physics_rate

    @property
    def frame_dt(self) -> float:
        return self.frame_steps / self.physics_rate

    def autopilot_of(self, i: int) -> str:
        """The autopilot vehicle i simulates (the list cycles over the fleet)."""
        return self.autopilot[i % len(self.autopilot)]

    def spawn_points(self) -> np.ndarray:
        """(N, 3) ground positions of the vehicles in the fleet frame: ``spawn`` if given, else a row to the east
        ``spacing`` apart with a seeded +-0.1 m scatter (distinct EKF origins, as PX4 instances); a part of a larger
        fleet gets its vehicles' points of the whole fleet's row (``spawn`` then lists this part's points only)."""
        rng = np.random.default_rng(self.seed)
        spawn = np.zeros((self.total, 3))
        spawn[:, 1] = np.arange(self.total) * self.spacing
        spawn[:, :2] += rng.uniform(-0.1, 0.1, (self.total, 2))
        spawn = spawn[self.first_vehicle : self.first_vehicle + self.vehicles].copy()
        if self.spawn is not None:
            spawn[:, :2] = np.asarray(self.spawn, dtype=np.float64)
        return spawn

    def airframe_path(self) -> Path:
        return Path(self.airframe) if self.airframe is not None else DEFAULT_AIRFRAME
