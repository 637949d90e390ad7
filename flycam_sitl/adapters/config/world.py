"""The simulated world of a SITL fleet: wind, estimate noise, link faults (docs/world.md).

:class:`WorldSpec` is the fleet-wide setting (``sitl`` options, a mission file's ``[world]`` table); each vehicle
starts from it and its SIM_* parameters change it per vehicle (apps/sitl/world.py). All zero / NONE: the perfect
world every test and the campaign had before (bit-identical physics).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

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


@dataclass(frozen=True)
class WorldSpec:
    wind: tuple[float, float, float] = (0.0, 0.0, 0.0)  # mean wind NED (m/s): the velocity of the air
    gust_sigma: float = 0.0  # m/s, standard deviation of the horizontal gusts (vertical: half)
    gust_tau: float = 2.0  # s, correlation time of the gusts
    drag: float | None = None  # N per m/s; None: the airframe's, or DEFAULT_WIND_DRAG with wind and none there
    noise: NoisePreset = NoisePreset.NONE
    link: LinkFaultSpec = field(default_factory=LinkFaultSpec)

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
        return p + [f"link {q}" for q in self.link.validate()]

    @property
    def windy(self) -> bool:
        return any(w != 0.0 for w in self.wind) or self.gust_sigma > 0.0

    def drag_for(self, airframe_drag: float) -> float:
        """The linear drag the vehicles fly with in this world."""
        if self.drag is not None:
            return self.drag
        return DEFAULT_WIND_DRAG if self.windy and airframe_drag == 0.0 else airframe_drag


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
    spec = WorldSpec(
        wind=(wind[0], wind[1], wind[2]),
        gust_sigma=w.number("gust_sigma_mps", 0.0, ge=0.0, le=20.0),
        gust_tau=w.number("gust_tau_s", 2.0, ge=0.01, le=600.0),
        drag=drag, noise=noise, link=link,
    )
    problems = spec.validate()
    if problems:
        raise w.error("", problems[0])
    w.finish()
    return spec
