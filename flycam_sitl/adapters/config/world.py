"""The simulated world of a SITL fleet: wind, estimate noise, link faults, the vehicles' clocks and origins, the
failsafe clock (docs/world.md).

:class:`WorldSpec` is the fleet-wide setting (``sitl`` options, a mission file's ``[world]`` table); each vehicle
starts from it and its SIM_* parameters change it per vehicle (apps/sitl/world.py). All zero / NONE: the perfect
world every test and the campaign had before (bit-identical physics).
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass, field
from typing import Any

from flycam_sitl.adapters.config.toml_fields import Table
from flycam_sitl.adapters.mavlink.link_faults import LinkFaultSpec

#: drag used with wind when the airframe has none (N per m/s): PX4 SIH's first-order drag SIH_KDV default
DEFAULT_WIND_DRAG = 1.0


class NoisePreset(enum.IntEnum):
    """Noise on the reported estimate (apps/sitl/estimate.py has the numbers); the value is SIM_NOISE."""

    NONE = 0  # the truth, as before
    SIH = 1  # a real PX4 SIH hover: altitude wander +-1 m, vertical speed noise of a few dm/s
    POOR = 2  # a poor GPS: twice SIH's errors, 2D fixes at times, fewer satellites

    @classmethod
    def parse(cls, text: str) -> NoisePreset:
        try:
            return cls[text.strip().upper()]
        except KeyError:
            names = ", ".join(m.name.lower() for m in cls)
            raise ValueError(f"unknown noise preset {text!r} (one of {names})") from None


class FailsafeClock(enum.Enum):
    """What the setpoint-loss and RC-loss timers (COM_OF_LOSS_T, GUID_TIMEOUT, COM_RC_LOSS_T) count."""

    SIM = "sim"  # expire once sim time AND wall time passed the timeout: a starved fleet slows with its agents
    WALL = "wall"  # wall time x --speed, as real firmware counts real time: a starved agent is caught

    @classmethod
    def parse(cls, text: str) -> FailsafeClock:
        try:
            return cls(text.strip().lower())
        except ValueError:
            raise ValueError(f"unknown failsafe clock {text!r} (one of sim, wall)") from None


class Realism(enum.Enum):
    """Presets of what real autopilots showed (issue 23; docs/world.md "Realism presets")."""

    NONE = "none"
    PX4 = "px4"  # three real PX4 SIH instances
    ARDUPILOT = "ardupilot"  # three real ArduCopter SITL instances

    @classmethod
    def parse(cls, text: str) -> Realism:
        try:
            return cls(text.strip().lower())
        except ValueError:
            raise ValueError(f"unknown realism preset {text!r} (one of none, px4, ardupilot)") from None


@dataclass(frozen=True)
class WorldSpec:
    wind: tuple[float, float, float] = (0.0, 0.0, 0.0)  # mean wind NED (m/s): the velocity of the air
    gust_sigma: float = 0.0  # m/s, standard deviation of the horizontal gusts (vertical: half)
    gust_tau: float = 2.0  # s, correlation time of the gusts
    drag: float | None = None  # N per m/s; None: the airframe's, or DEFAULT_WIND_DRAG with wind and none there
    noise: NoisePreset = NoisePreset.NONE
    link: LinkFaultSpec = field(default_factory=LinkFaultSpec)
    clock_offset_s: float = 0.0  # each vehicle's boot clock starts a seeded U(0, S) s before sim t = 0
    clock_drift_ppm: float = 0.0  # each vehicle's boot clock runs fast or slow by a seeded U(-P, P) ppm
    home_alt_bias_m: float = 0.0  # each vehicle's origin (home) altitude is off by a seeded U(-M, M) m
    failsafe_clock: FailsafeClock = FailsafeClock.SIM
    #: s between PX4 navigator's parameter refreshes (its parameter_update SubscriptionInterval, 1 s on PX4); 0: a
    #: PARAM_SET is seen at once. A NAV_TAKEOFF with NaN altitude inside it takes the old MIS_TAKEOFF_ALT
    px4_param_interval_s: float = 0.0

    def validate(self) -> list[str]:
        p: list[str] = []
        if len(self.wind) != 3 or not all(math.isfinite(w) and abs(w) <= 50.0 for w in self.wind):
            p.append(f"wind: need 3 finite numbers within +-50 m/s, got {self.wind!r}")
        if not (math.isfinite(self.gust_sigma) and 0.0 <= self.gust_sigma <= 20.0):
            p.append(f"gust_sigma: must be 0..20 m/s, got {self.gust_sigma!r}")
        if not (math.isfinite(self.gust_tau) and 0.01 <= self.gust_tau <= 600.0):
            p.append(f"gust_tau: must be 0.01..600 s, got {self.gust_tau!r}")
        if self.drag is not None and not (math.isfinite(self.drag) and 0.0 <= self.drag <= 100.0):
            p.append(f"drag: must be 0..100 N per m/s, got {self.drag!r}")
        if not (math.isfinite(self.clock_offset_s) and 0.0 <= self.clock_offset_s <= 3600.0):
            p.append(f"clock_offset_s: must be 0..3600 s, got {self.clock_offset_s!r}")
        if not (math.isfinite(self.clock_drift_ppm) and 0.0 <= self.clock_drift_ppm <= 1000.0):
            p.append(f"clock_drift_ppm: must be 0..1000 ppm, got {self.clock_drift_ppm!r}")
        if not (math.isfinite(self.home_alt_bias_m) and 0.0 <= self.home_alt_bias_m <= 100.0):
            p.append(f"home_alt_bias_m: must be 0..100 m, got {self.home_alt_bias_m!r}")
        if not (math.isfinite(self.px4_param_interval_s) and 0.0 <= self.px4_param_interval_s <= 10.0):
            p.append(f"px4_param_interval_s: must be 0..10 s, got {self.px4_param_interval_s!r}")
        return p + [f"link {q}" for q in self.link.validate()]

    def with_realism(self, preset: Realism, explicit: set[str] | frozenset[str] = frozenset()) -> WorldSpec:
        """This world with a realism preset's values for every field not in ``explicit`` (the fields the user
        gave: they win)."""
        values = {k: v for k, v in REALISM[preset].items() if k not in explicit}
        return dataclasses.replace(self, **values) if values else self

    @property
    def windy(self) -> bool:
        return any(w != 0.0 for w in self.wind) or self.gust_sigma > 0.0

    def drag_for(self, airframe_drag: float) -> float:
        """The linear drag the vehicles fly with in this world."""
        if self.drag is not None:
            return self.drag
        return DEFAULT_WIND_DRAG if self.windy and airframe_drag == 0.0 else airframe_drag


#: the fields each realism preset sets (docs/world.md "Realism presets" has where the numbers come from)
REALISM: dict[Realism, dict[str, Any]] = {
    Realism.NONE: {},
    Realism.PX4: {"clock_offset_s": 1.0, "clock_drift_ppm": 20.0, "home_alt_bias_m": 0.6, "noise": NoisePreset.SIH,
                  "failsafe_clock": FailsafeClock.WALL, "px4_param_interval_s": 1.0},
    Realism.ARDUPILOT: {"clock_offset_s": 2.0, "clock_drift_ppm": 20.0, "home_alt_bias_m": 0.6,
                        "noise": NoisePreset.SIH, "failsafe_clock": FailsafeClock.WALL},
}
#: [world] keys of the fields a preset sets (an explicit key wins over the preset)
_TOML_KEYS = {"clock_offset_s": "clock_offset_s", "clock_drift_ppm": "clock_drift_ppm",
              "home_alt_bias_m": "home_alt_bias_m", "noise": "noise", "failsafe_clock": "failsafe_clock",
              "px4_param_interval_s": "px4_param_interval_s"}  # fmt: skip


def world_section(root: Table) -> WorldSpec:
    """The optional ``[world]`` table of a mission file (docs/mission-format.md, docs/world.md)."""
    w = root.table("world", required=False)
    wind = w.vector("wind_mps", 3, (0.0, 0.0, 0.0))
    drag = w.number("drag_n_per_mps", gt=None, ge=0.0, le=100.0) if w.has("drag_n_per_mps") else None
    try:
        noise = NoisePreset.parse(w.string("noise", "none"))
    except ValueError as exc:
        raise w.error("noise", str(exc)) from None
    link = LinkFaultSpec(
        loss_pct=w.number("link_loss_pct", 0.0, ge=0.0, le=100.0),
        latency_ms=w.number("link_latency_ms", 0.0, ge=0.0, le=10_000.0),
        jitter_ms=w.number("link_jitter_ms", 0.0, ge=0.0, le=10_000.0),
        duplicate_pct=w.number("link_duplicate_pct", 0.0, ge=0.0, le=100.0),
        reorder_pct=w.number("link_reorder_pct", 0.0, ge=0.0, le=100.0),
    )
    try:
        clock = FailsafeClock.parse(w.string("failsafe_clock", "sim"))
    except ValueError as exc:
        raise w.error("failsafe_clock", str(exc)) from None
    try:
        realism = Realism.parse(w.string("realism", "none"))
    except ValueError as exc:
        raise w.error("realism", str(exc)) from None
    spec = WorldSpec(
        wind=(wind[0], wind[1], wind[2]),
        gust_sigma=w.number("gust_sigma_mps", 0.0, ge=0.0, le=20.0),
        gust_tau=w.number("gust_tau_s", 2.0, ge=0.01, le=600.0),
        drag=drag, noise=noise, link=link,
        clock_offset_s=w.number("clock_offset_s", 0.0, ge=0.0, le=3600.0),
        clock_drift_ppm=w.number("clock_drift_ppm", 0.0, ge=0.0, le=1000.0),
        home_alt_bias_m=w.number("home_alt_bias_m", 0.0, ge=0.0, le=100.0),
        failsafe_clock=clock,
        px4_param_interval_s=w.number("px4_param_interval_s", 0.0, ge=0.0, le=10.0),
    )
    spec = spec.with_realism(realism, {f for f, key in _TOML_KEYS.items() if w.has(key)})
    problems = spec.validate()
    if problems:
        raise w.error("", problems[0])
    w.finish()
    return spec
