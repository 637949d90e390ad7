"""vehicles/*.toml -> :class:`~flycam_sitl.core.airframe.Airframe` (format: docs/airframe-format.md)."""

from __future__ import annotations

from pathlib import Path

from flycam_sitl.adapters.config.toml_fields import ConfigError, Table, load_toml
from flycam_sitl.core.airframe import GRAVITY, Airframe, LeeGains
from flycam_sitl.core.battery import BatterySpec

#: directory of the airframes shipped with the project
VEHICLES_DIR = Path(__file__).resolve().parents[3] / "vehicles"


def resolve_airframe_path(name_or_path: str | Path) -> Path:
    """A path as given, or the name of a shipped airframe (``lee2010`` -> vehicles/lee2010.toml)."""
    p = Path(name_or_path)
    if p.suffix != ".toml" and not p.exists():
        p = VEHICLES_DIR / f"{p.name}.toml"
    return p


def load_airframe(name_or_path: str | Path) -> Airframe:
    """Load and validate an airframe file; any problem raises ConfigError naming file and field."""
    path = resolve_airframe_path(name_or_path)
    root = Table(load_toml(path), path)
    a = root.table("airframe")
    g = root.table("gains")
    bat = root.table("battery", required=False)
    inertia = _inertia(a)
    airframe = Airframe(
        name=a.string("name"),
        description=a.string("description", ""),
        source=a.string("source", ""),
        mass=a.number("mass", gt=0),
        gravity=a.number("gravity", GRAVITY, gt=0),
        inertia=inertia,
        arm_length=a.number("arm_length", gt=0),
        c_tau=a.number("c_tau", gt=0),
        rotor_max_thrust=a.number("rotor_max_thrust", gt=0),
        rotor_min_thrust=a.number("rotor_min_thrust", 0.0, le=0),
        rotor_angles_deg=_four(a.vector("rotor_angles_deg", 4, (0.0, 90.0, 180.0, 270.0))),
        rotor_yaw_sign=_four(a.vector("rotor_yaw_sign", 4, (-1.0, 1.0, -1.0, 1.0))),
        motor_time_constant=a.number("motor_time_constant", 0.0, ge=0),
        linear_drag=a.number("linear_drag", 0.0, ge=0),
        gains=LeeGains(
            k_x=g.number("k_x", gt=0), k_v=g.number("k_v", gt=0), k_R=g.number("k_R", gt=0),
            k_Omega=g.number("k_Omega", gt=0),
        ),
        battery=_battery(bat),
    )
    for sign_i, sign in enumerate(airframe.rotor_yaw_sign):
        if sign not in (-1.0, 1.0):
            raise ConfigError(path, f"airframe.rotor_yaw_sign[{sign_i}]", f"must be -1 or 1, got {sign!r}")
    a.finish()
    g.finish()
    bat.finish()
    root.finish()
    for problem in airframe.validate():
        field, _, reason = problem.partition(": ")
        raise ConfigError(path, field if field.startswith(("gains.", "battery.")) else f"airframe.{field}", reason)
    return airframe


def _battery(t: Table) -> BatterySpec:
    """The optional ``[battery]`` table (defaults: a 4S 5000 mAh X500-class pack, core/battery.py)."""
    d = BatterySpec()
    return BatterySpec(
        capacity_mah=t.number("capacity_mah", d.capacity_mah, gt=0, le=100_000),
        cells=t.integer("cells", d.cells, ge=1, le=16),
        v_charged=t.number("v_charged", d.v_charged, gt=2.0, le=5.0),
        v_empty=t.number("v_empty", d.v_empty, ge=2.0, lt=5.0),
        r_internal=t.number("r_internal", d.r_internal, ge=0, le=0.2),
        hover_current=t.number("hover_current", d.hover_current, gt=0, le=1000),
        idle_current=t.number("idle_current", d.idle_current, ge=0, le=1000),
    )


def _four(v: tuple[float, ...]) -> tuple[float, float, float, float]:
    return (v[0], v[1], v[2], v[3])


def _inertia(a: Table) -> tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]:
    if a.has("inertia_diag") and a.has("inertia"):
        raise a.error("inertia", "give either inertia or inertia_diag, not both")
    if a.has("inertia_diag"):
        d = a.vector("inertia_diag", 3, gt=0)
        return ((d[0], 0.0, 0.0), (0.0, d[1], 0.0), (0.0, 0.0, d[2]))
    raw = a._get("inertia", None)  # noqa: SLF001 - marks the key used
    if not isinstance(raw, list) or len(raw) != 3:
        raise a.error("inertia", "missing: give inertia (3x3 array, kg m^2) or inertia_diag (3 numbers)")
    rows = []
    for i, row in enumerate(raw):
        sub = Table({"row": row}, a.path, a.name(f"inertia[{i}]"))
        r = sub.vector("row", 3)
        rows.append((r[0], r[1], r[2]))
    return (rows[0], rows[1], rows[2])
