"""PX4's multicopter position-control parameters (MPC_*) in the PX4 parameter table, and their envelope mapping.

Names, defaults and units are PX4's (core/pos_params.py); ranges are PX4's @min/@max, narrowed where the envelope
needs a value > 0 (core ``PosControlParams.validate``). MPC_THR_HOVER defaults to the airframe's hover thrust
(PX4 estimates it in flight). The switch FC_ENVELOPE (apps/sitl/envelope.py) turns the whole stage off.
MPC_TKO_SPEED, MPC_LAND_SPEED, MPC_XY_CRUISE and MPC_Z_VEL_MAX_UP were already in px4/params.py and stay there.
"""

from __future__ import annotations

from flycam_sitl.adapters.mavlink.params import REAL32, ParamSpec
from flycam_sitl.apps.sitl.envelope import SWITCH_SPEC, EnvelopeBinding
from flycam_sitl.core.airframe import Airframe
from flycam_sitl.core.pos_params import PARAM_NAMES, PARAM_TABLE

#: PX4's range per envelope parameter (min, max)
_RANGES: dict[str, tuple[float, float]] = {
    "MPC_XY_P": (0.0, 2.0), "MPC_Z_P": (0.1, 1.5),
    "MPC_XY_VEL_P_ACC": (1.2, 5.0), "MPC_XY_VEL_I_ACC": (0.0, 60.0), "MPC_XY_VEL_D_ACC": (0.0, 2.0),
    "MPC_Z_VEL_P_ACC": (2.0, 15.0), "MPC_Z_VEL_I_ACC": (0.2, 3.0), "MPC_Z_VEL_D_ACC": (0.0, 2.0),
    "MPC_XY_VEL_MAX": (0.1, 20.0), "MPC_Z_VEL_MAX_UP": (0.5, 8.0), "MPC_Z_VEL_MAX_DN": (0.5, 4.0),
    "MPC_TILTMAX_AIR": (20.0, 89.0),
    "MPC_THR_HOVER": (0.1, 0.8), "MPC_THR_MIN": (0.05, 1.0), "MPC_THR_MAX": (0.1, 1.0), "MPC_THR_XY_MARG": (0.0, 0.5),
    "MPC_VELD_LP": (0.0, 10.0),
    "MPC_XY_CRUISE": (0.5, 20.0), "MPC_Z_V_AUTO_UP": (0.5, 8.0), "MPC_Z_V_AUTO_DN": (0.5, 4.0),
    "MPC_ACC_HOR": (2.0, 15.0), "MPC_ACC_HOR_MAX": (2.0, 15.0), "MPC_ACC_UP_MAX": (1.0, 15.0),
    "MPC_ACC_DOWN_MAX": (1.0, 15.0), "MPC_JERK_AUTO": (1.0, 80.0),
    "MPC_XY_ERR_MAX": (0.0, 10.0), "MPC_Z_ERR_MAX": (0.0, 10.0),
    "MPC_TKO_SPEED": (0.2, 5.0), "MPC_LAND_SPEED": (0.2, 3.0),
}
assert set(_RANGES) == set(PARAM_NAMES)

#: every MPC_* parameter feeds the envelope parameter of the same name, unscaled
PX4_ENVELOPE_MAP: dict[str, EnvelopeBinding] = {name: EnvelopeBinding(name) for name in PARAM_NAMES}


def envelope_specs(airframe: Airframe, present: set[str]) -> list[ParamSpec]:
    """The MPC_* specs not in ``present`` (those already in the PX4 table) and FC_ENVELOPE."""
    hover = 1.0 / airframe.thrust_to_weight
    specs = []
    for name, default, unit, meaning in PARAM_TABLE:
        if name in present:
            continue
        lo, hi = _RANGES[name]
        value = hover if name == "MPC_THR_HOVER" else default
        specs.append(ParamSpec(name, REAL32, value, min(lo, value), max(hi, value), f"{meaning} ({unit})"))
    return specs + [SWITCH_SPEC]
