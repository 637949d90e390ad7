"""Mission files (mission/*.toml) -> typed, frozen, validated dataclasses. Format: docs/mission-format.md.

Every problem (missing, unknown, wrong type, NaN, out of range) raises :class:`ConfigError` naming the file, the
dotted field and the reason, before any work starts. One section loader per table; the ``[law]`` keys, their units and
ranges are one table (:data:`LAW_KEYS`) and their defaults are those of :class:`FormationParams` (their only home).
"""

from __future__ import annotations

import math
import zlib
from dataclasses import MISSING, dataclass, fields
from enum import StrEnum
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from flycam_sitl.adapters.config.formation import FormationSpec, check_slots, formation_section
from flycam_sitl.adapters.config.toml_fields import ConfigError, Table, load_versioned, resolve_relative
from flycam_sitl.adapters.config.world import WorldSpec, world_section
from flycam_sitl.core.camera import CameraModel
from flycam_sitl.core.formation import FormationParams
from flycam_sitl.core.target import TRAJECTORIES, TargetTrajectory

F64 = NDArray[np.float64]

FORMAT_VERSION = 1


class RebootAction(StrEnum):
    """``[mission] on_reboot``: what an agent does when its vehicle reboots (or its SITL restarts) under it."""

    REJOIN = "rejoin"  # take off again, OFFBOARD, rejoin the formation (default)
    HOLD = "hold"  # stay on the ground, disarmed, and say so


class EndAction(StrEnum):
    """``[mission] on_end``: what each agent hands its vehicle to when it stops (end of the mission, a signal)."""

    HOLD = "hold"  # the autopilot's hover that needs no RC (PX4 Hold; ArduCopter BRAKE, not LOITER: docs/agent.md)
    LAND = "land"  # land where it is (LAND mode)


@dataclass(frozen=True)
class SensingSpec:
    """The proximity sensor giving L_ij: range rho (in FormationParams) and optional Gaussian noise."""

    range_noise_m: float  # std of each component of the measured relative vector (m); 0 = exact


@dataclass(frozen=True)
class InitSpec:
    """Random initial positions (docs/science.md, "Initial positions")."""

    half_width_m: float  # horizontal positions uniform in the square [-w, w]^2 around the target's start
    altitude_min_m: float
    altitude_max_m: float
    min_separation_m: float  # rejection sampling: no two cameras start closer than this
    random_yaw: bool  # heading uniform in [-pi, pi) (else: along the target's course)
    #: rejection sampling also on the horizontal distance (the drones' ground spots for `fly`); 0 = off (Table I)
    ground_separation_m: float = 0.0


@dataclass(frozen=True)
class Mission:
    name: str
    path: Path
    description: str
    duration_s: float
    physics_rate_hz: float
    seed: int
    airframe_path: Path
    epsilon_m: float  # formation tolerance (paper: 0.001 m)
    converge_m: float  # looser tolerance reported beside epsilon (sinusoid: "converges in ~8 s")
    collision_distance_m: float  # centre-to-centre distance counted as a collision
    formation: FormationSpec
    target: TargetTrajectory
    camera: CameraModel
    sensing: SensingSpec
    init: InitSpec
    law: FormationParams
    #: autopilot parameters each agent sets by PARAM_SET before flying ([autopilot_params]; name, value)
    autopilot_params: tuple[tuple[str, float], ...] = ()
    #: the same for ArduCopter vehicles ([ardupilot_params]; [autopilot_params] are PX4's)
    ardupilot_params: tuple[tuple[str, float], ...] = ()
    world: WorldSpec = WorldSpec()  # the SITL's world for `fly` (docs/world.md); the campaign ignores it
    on_reboot: RebootAction = RebootAction.REJOIN  # what an agent does after a vehicle reboot (docs/agent.md)
    on_end: EndAction = EndAction.HOLD  # what an agent hands its vehicle to when it stops (docs/agent.md)

    @property
    def dk(self) -> float:
        return self.law.dk

    @property
    def steps(self) -> int:
        """Number of law updates K (the run covers t = 0 .. K dk)."""
        return int(round(self.duration_s / self.dk))

    @property
    def substeps(self) -> int:
        """Physics steps per law update."""
        return int(round(self.physics_rate_hz * self.dk))

    @property
    def dt(self) -> float:
        return 1.0 / self.physics_rate_hz

    @property
    def key(self) -> int:
        """Stable 32-bit key of the mission name, part of every run's RNG seed."""
        return zlib.crc32(self.name.encode("utf-8"))


@dataclass(frozen=True)
class LawKey:
    """One ``[law]`` key: its FormationParams field, unit (documentation) and range (> 0 unless ``ge0``)."""

    key: str
    field: str
    unit: str
    ge0: bool = False  # >= 0 allowed (a damping or margin that may be switched off)
    le: float | None = None


#: every ``[law]`` key (the neighbour range rho is ``sensing.range_m``); defaults: FormationParams
LAW_KEYS: tuple[LawKey, ...] = (
    LawKey("dk_s", "dk", "s", le=1.0),
    LawKey("tau_s", "tau", "s"),
    LawKey("a", "a", ""),
    LawKey("b", "b", "", ge0=True),
    LawKey("c", "c", ""),
    LawKey("mass_kg", "mass", "kg"),
    LawKey("k_p", "k_p", "1/s"),
    LawKey("v_max_mps", "v_max", "m/s"),
    LawKey("k_g", "k_g", "N"),
    LawKey("l_g_m", "l_g", "m"),
    LawKey("d_g", "d_g", "N s/m", ge0=True),
    LawKey("k_d", "k_d", "N/m"),
    LawKey("d_d", "d_d", "N s/m", ge0=True),
    LawKey("l_r_m", "l_r", "m"),
    LawKey("v_rep_max_mps", "v_rep_max", "m/s"),
    LawKey("yield_speed_mps", "yield_speed", "m/s"),
    LawKey("brake_distance_m", "brake_distance", "m", ge0=True),
    LawKey("brake_decel_mps2", "brake_decel", "m/s^2"),
    LawKey("brake_lag_s", "brake_lag", "s", ge0=True),
    LawKey("heading_blend_mps", "heading_blend", "m/s", ge0=True),
    LawKey("ff_radius_m", "ff_radius", "m"),
    LawKey("track_radius_m", "track_radius", "m"),
    LawKey("yaw_gain", "yaw_gain", "1/s"),
    LawKey("yaw_rate_max_rps", "yaw_rate_max", "rad/s"),
)


def law_default(field: str) -> float:
    """The default of a FormationParams field (core/formation.py is the one home of the law's defaults)."""
    for f in fields(FormationParams):
        if f.name == field and f.default is not MISSING:
            return float(f.default)
    raise KeyError(field)


@dataclass(frozen=True)
class _General:
    """The ``[mission]`` table."""

    name: str
    description: str
    duration_s: float
    physics_rate_hz: float
    seed: int
    airframe_path: Path
    epsilon_m: float
    converge_m: float
    collision_distance_m: float
    on_reboot: RebootAction
    on_end: EndAction


def _general(root: Table) -> _General:
    m = root.table("mission")
    name = m.string("name")
    if not name.strip():
        raise m.error("name", "must not be empty")
    general = _General(
        name=name,
        description=m.string("description", ""),
        duration_s=m.number("duration_s", gt=0.0, le=3600.0),
        physics_rate_hz=m.number("physics_rate_hz", 500.0, ge=50.0, le=10000.0),
        seed=m.integer("seed", 0, ge=0, le=2**63 - 1),
        airframe_path=resolve_relative(root.path, m.string("airframe", "../vehicles/lee2010.toml")),
        epsilon_m=m.number("epsilon_m", 0.001, gt=0.0),
        converge_m=m.number("converge_m", 0.25, gt=0.0),
        collision_distance_m=m.number("collision_distance_m", 1.0, gt=0.0),
        on_reboot=RebootAction(m.string("on_reboot", RebootAction.REJOIN.value, choices=list(RebootAction))),
        on_end=EndAction(m.string("on_end", EndAction.HOLD.value, choices=list(EndAction))),
    )
    if not general.airframe_path.is_file():
        raise m.error("airframe", f"file {str(general.airframe_path)!r} not found")
    m.finish()
    return general


def _target(root: Table) -> TargetTrajectory:
    t = root.table("target")
    kind = t.string("trajectory", choices=TRAJECTORIES)
    size = t.vector("size_m", 3, (4.0, 2.0, 1.5), gt=0.0)
    start = t.vector("start_m", 2, (0.0, 0.0))
    target = TargetTrajectory(
        kind=kind,
        speed=t.number("speed_mps", 2.0, ge=0.0),
        weave_speed=t.number("weave_speed_mps", 2.0, ge=0.0),
        weave_period=t.number("weave_period_s", 5.0, gt=0.0),
        size=(size[0], size[1], size[2]),
        start=(start[0], start[1]),
        course=math.radians(t.number("course_deg", 0.0, ge=-360.0, le=360.0)),
    )
    t.finish()
    return target


def _camera(root: Table) -> CameraModel:
    c = root.table("camera", required=False)
    camera = CameraModel(
        fov=math.radians(c.number("fov_deg", 45.0, gt=0.0, lt=180.0)),
        range=c.number("range_m", 20.0, gt=0.0),
    )
    c.finish()
    return camera


def _sensing(root: Table) -> tuple[SensingSpec, float]:
    """The sensor, and its range rho (a law constant: FormationParams.rho)."""
    s = root.table("sensing", required=False)
    sensing = SensingSpec(range_noise_m=s.number("range_noise_m", 0.0, ge=0.0))
    rho = s.number("range_m", law_default("rho"), gt=0.0)
    s.finish()
    return sensing, rho


def _init(root: Table) -> InitSpec:
    i = root.table("init", required=False)
    init = InitSpec(
        half_width_m=i.number("half_width_m", 10.0, gt=0.0),
        altitude_min_m=i.number("altitude_min_m", 6.0, gt=0.0),
        altitude_max_m=i.number("altitude_max_m", 8.0, gt=0.0),
        min_separation_m=i.number("min_separation_m", 2.0, ge=0.0),
        random_yaw=i.boolean("random_yaw", True),
        ground_separation_m=i.number("ground_separation_m", 0.0, ge=0.0, le=100.0),
    )
    if init.altitude_max_m < init.altitude_min_m:
        raise i.error("altitude_max_m", f"must be >= altitude_min_m ({init.altitude_min_m:g})")
    i.finish()
    return init


def _law(root: Table, rho: float) -> FormationParams:
    t = root.table("law", required=False)
    values = {
        k.field: t.number(k.key, law_default(k.field), gt=None if k.ge0 else 0.0, ge=0.0 if k.ge0 else None, le=k.le)
        for k in LAW_KEYS
    }
    t.finish()
    return FormationParams(rho=rho, **values)


def _autopilot_params(root: Table, table: str = "autopilot_params") -> tuple[tuple[str, float], ...]:
    """``[autopilot_params]`` (PX4) or ``[ardupilot_params]``: NAME = number, MAVLink parameter names (<= 16 of
    A-Z, 0-9, _)."""
    t = root.table(table, required=False)
    out = []
    for key in t.keys():
        if not (0 < len(key) <= 16 and all(ch.isupper() or ch.isdigit() or ch == "_" for ch in key)):
            raise t.error(key, "not a MAVLink parameter name (1-16 of A-Z, 0-9, _)")
        out.append((key, t.number(key)))
    t.finish()
    return tuple(out)


def _check_consistency(path: Path, general: _General, law: FormationParams, formation: FormationSpec,
                       init: InitSpec) -> None:  # fmt: skip
    """Cross-table rules: whole physics steps per law step, whole law steps per run, room for the initial draw."""
    ratio = general.physics_rate_hz * law.dk
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise ConfigError(path, "mission.physics_rate_hz",
                          f"physics_rate_hz x law.dk_s must be a whole number of steps, got {ratio:g}")
    steps = general.duration_s / law.dk
    if abs(steps - round(steps)) > 1e-6:
        raise ConfigError(path, "mission.duration_s", f"must be a multiple of law.dk_s ({law.dk:g} s)")
    for name, sep in (("min_separation_m", init.min_separation_m), ("ground_separation_m", init.ground_separation_m)):
        # the rejection sampler must be able to place N cameras in the box
        area = (2.0 * init.half_width_m) ** 2
        if formation.cameras > 1 and formation.cameras * sep**2 > 0.5 * area:
            raise ConfigError(path, f"init.{name}",
                              f"{formation.cameras} cameras {sep:g} m apart do not fit in a "
                              f"{2 * init.half_width_m:g} m square")


def load_mission(path: str | Path) -> Mission:
    """Load and validate a mission file."""
    path = Path(path)
    root = load_versioned(path, FORMAT_VERSION)
    general = _general(root)
    formation = formation_section(root)
    target = _target(root)
    camera = _camera(root)
    sensing, rho = _sensing(root)
    init = _init(root)
    law = _law(root, rho)
    autopilot_params = _autopilot_params(root)
    ardupilot_params = _autopilot_params(root, "ardupilot_params")
    world = world_section(root)
    root.finish()
    _check_consistency(path, general, law, formation, init)
    check_slots(path, formation, law.l_r)
    for obj, prefix in ((target, "target"), (camera, "camera")):
        problems = obj.validate()
        if problems:
            raise ConfigError(path, prefix, problems[0])
    return Mission(
        name=general.name, path=path, description=general.description, duration_s=general.duration_s,
        physics_rate_hz=general.physics_rate_hz, seed=general.seed, airframe_path=general.airframe_path,
        epsilon_m=general.epsilon_m, converge_m=general.converge_m,
        collision_distance_m=general.collision_distance_m, formation=formation, target=target, camera=camera,
        sensing=sensing, init=init, law=law, autopilot_params=autopilot_params,
        ardupilot_params=ardupilot_params, world=world,
        on_reboot=general.on_reboot, on_end=general.on_end,
    )
