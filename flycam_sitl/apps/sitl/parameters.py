"""The airframe tunables (FC_*) every simulated vehicle exposes beside its personality's parameters."""

from __future__ import annotations

from flycam_sitl.adapters.mavlink.params import REAL32, ParamSpec
from flycam_sitl.core.airframe import P_DRAG, P_FMAX, P_KOMEGA, P_KR, P_KV, P_KX, P_MASS, P_TAU_MOTOR, Airframe

# airframe tunables: name -> (packed index, Airframe attribute or gains attribute, bounds)
AIRFRAME_PARAMS: dict[str, tuple[int, str, float, float, str]] = {
    "FC_MASS": (P_MASS, "mass", 0.05, 100.0, "vehicle mass (kg)"),
    "FC_ROTOR_FMAX": (P_FMAX, "rotor_max_thrust", 0.1, 1000.0, "maximum thrust per rotor (N)"),
    "FC_MOTOR_TAU": (P_TAU_MOTOR, "motor_time_constant", 0.0, 1.0, "motor time constant (s)"),
    "FC_DRAG": (P_DRAG, "linear_drag", 0.0, 100.0, "linear drag (N per m/s)"),
    "FC_LEE_KX": (P_KX, "gains.k_x", 1e-3, 1e4, "Lee position gain k_x (N/m)"),
    "FC_LEE_KV": (P_KV, "gains.k_v", 1e-3, 1e4, "Lee velocity gain k_v (N s/m)"),
    "FC_LEE_KR": (P_KR, "gains.k_R", 1e-4, 1e3, "Lee attitude gain k_R (N m)"),
    "FC_LEE_KOMEGA": (P_KOMEGA, "gains.k_Omega", 1e-4, 1e3, "Lee rate gain k_Omega (N m s)"),
}


def _attr(airframe: Airframe, dotted: str) -> float:
    obj: object = airframe
    for part in dotted.split("."):
        obj = getattr(obj, part)
    return float(obj)  # type: ignore[arg-type]


def airframe_specs(airframe: Airframe) -> list[ParamSpec]:
    """FC_* parameters with this airframe's values as defaults (bounds widened to include them)."""
    specs: list[ParamSpec] = []
    for name, (_, attr, lo, hi, doc) in AIRFRAME_PARAMS.items():
        value = _attr(airframe, attr)
        specs.append(ParamSpec(name, REAL32, value, min(lo, value), max(hi, value), doc))
    return specs
