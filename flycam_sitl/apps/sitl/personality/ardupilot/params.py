"""ArduCopter's parameters as the SITL exposes them: ArduPilot names, types (INT8/INT16/INT32/REAL32), defaults of
copter.parm and units (cm, cm/s, cdeg as ArduPilot uses them), the SRx_ stream rates, two SIM_ options, and the mapping
of ArduCopter's limits onto the fleet's position-control envelope (``ENVELOPE_MAP``)."""

from __future__ import annotations

from collections.abc import Mapping

from flycam_sitl.adapters.mavlink.copter_modes import DataStream, stream_param
from flycam_sitl.adapters.mavlink.params import INT8, INT16, INT32, REAL32, ParamSpec, ParamTable
from flycam_sitl.apps.sitl.envelope import EnvelopeBinding

COPTER_PARAMS = [
    ParamSpec("SYSID_THISMAV", INT16, 1, 1, 255, "MAVLink system id, 4.6's name (4.7: MAV_SYSID); after a restart"),
    ParamSpec("SYSID_MYGCS", INT16, 255, 1, 255, "system id of the GCS"),
    ParamSpec("FRAME_CLASS", INT8, 1, 1, 1, "1 = quad (read-only)"),
    ParamSpec("FRAME_TYPE", INT8, 1, 1, 1, "1 = X (read-only)"),
    ParamSpec("ARMING_CHECK", INT32, 1, 0, 0x7FFFFFFF, "pre-arm checks bitmask; 0 = no checks (arm at once)"),
    ParamSpec("DISARM_DELAY", INT8, 10, 0, 127, "auto-disarm after this many s landed and armed; 0 = off"),
    ParamSpec("RTL_ALT", INT32, 1500, 200, 300000, "RTL climbs to at least this altitude above home (cm)"),
    ParamSpec("RTL_SPEED", INT16, 0, 0, 2000, "RTL horizontal speed (cm/s); 0 = WPNAV_SPEED"),
    ParamSpec("RTL_LOIT_TIME", INT32, 5000, 0, 60000, "RTL hover over home before landing (ms)"),
    ParamSpec("GUID_TIMEOUT", REAL32, 3.0, 0.1, 5.0, "GUIDED velocity/acceleration target lifetime (s)"),
    ParamSpec("WPNAV_SPEED", REAL32, 1000.0, 20.0, 2000.0, "horizontal speed of GUIDED/RTL moves (cm/s)"),
    ParamSpec("WPNAV_SPEED_UP", REAL32, 250.0, 10.0, 1000.0, "climb speed (cm/s)"),
    ParamSpec("WPNAV_SPEED_DN", REAL32, 150.0, 10.0, 500.0, "descent speed (cm/s)"),
    ParamSpec("WPNAV_ACCEL", REAL32, 250.0, 50.0, 500.0, "horizontal acceleration (cm/s/s)"),
    ParamSpec("WPNAV_ACCEL_Z", REAL32, 100.0, 50.0, 500.0, "vertical acceleration (cm/s/s)"),
    ParamSpec("WPNAV_JERK", REAL32, 1.0, 1.0, 20.0, "horizontal jerk of waypoint (RTL, AUTO, LAND) legs (m/s^3)"),
    ParamSpec("AUTO_OPTIONS", INT32, 2, 0, 7, "AUTO: bit 0 allow arming, bit 1 take off without raising the throttle "
              "(default 2 here: the simulator has no throttle stick; ArduCopter's default is 0)"),
    ParamSpec("WPNAV_RADIUS", REAL32, 200.0, 5.0, 1000.0, "AUTO waypoint acceptance radius (cm)"),
    ParamSpec("ANGLE_MAX", INT16, 3000, 1000, 8000, "maximum lean angle (cdeg)"),
    ParamSpec("PSC_POSXY_P", REAL32, 1.0, 0.5, 2.0, "horizontal position gain (1/s)"),
    ParamSpec("PSC_VELXY_P", REAL32, 2.0, 1.2, 5.0, "horizontal velocity gain (1/s)"),
    ParamSpec("PSC_VELXY_I", REAL32, 1.0, 0.0, 6.0, "horizontal velocity integral gain (1/s^2)"),
    ParamSpec("PSC_VELXY_D", REAL32, 0.5, 0.0, 2.0, "horizontal velocity derivative gain"),
    ParamSpec("PSC_JERK_XY", REAL32, 5.0, 1.0, 20.0, "horizontal jerk of GUIDED position targets (m/s^3)"),
    ParamSpec("PSC_JERK_Z", REAL32, 5.0, 5.0, 50.0, "vertical jerk of GUIDED position targets and take-off (m/s^3)"),
    ParamSpec("PILOT_SPEED_UP", INT16, 250, 50, 500, "pilot's maximum climb rate (cm/s)"),
    ParamSpec("PILOT_SPEED_DN", INT16, 0, 0, 500, "pilot's maximum descent rate (cm/s); 0 = PILOT_SPEED_UP: LOITER and "
              "ALT_HOLD descend at it without RC (throttle at its minimum)"),
    ParamSpec("LAND_SPEED", INT16, 50, 30, 200, "final descent speed below LAND_ALT_LOW (cm/s)"),
    ParamSpec("LAND_SPEED_HIGH", INT16, 0, 0, 2500, "descent speed above LAND_ALT_LOW (cm/s); 0 = WPNAV_SPEED_DN"),
    ParamSpec("LAND_ALT_LOW", INT16, 1000, 100, 10000, "altitude of the switch to LAND_SPEED (cm)"),
    ParamSpec("SIM_ARM_DELAY", REAL32, 2.0, 0.0, 120.0, "s from boot until pre-arm checks pass (real SITL ~40)"),
    ParamSpec("SIM_PARAM_ANSWER", INT8, 0, 0, 1, "1: answer parameters even while all streams are off"),
    ParamSpec("FC_SP_PROPAGATE", INT32, 1, 0, 1, "1: position+velocity guided targets are extrapolated"),
]

#: SRx_ stream rates (Hz) of the two links, all 0 as on a fresh ArduCopter (nothing streams until asked)
STREAM_RATE_PARAMS = [
    ParamSpec(stream_param(link, g), INT16, 0, 0, 50, f"{g.name} stream rate on link {link} (Hz)")
    for link in (0, 1)
    for g in DataStream
] + [ParamSpec(f"SR{link}_PARAMS", INT16, 0, 0, 50, "parameter stream rate (Hz)") for link in (0, 1)]


CM = 0.01  # cm, cdeg -> m, deg
#: ArduCopter's limits feeding the fleet's position-control envelope (core/pos_params.py, PX4's MPC_* names, SI units)
ENVELOPE_MAP: dict[str, EnvelopeBinding] = {
    "WPNAV_SPEED": EnvelopeBinding("MPC_XY_CRUISE", CM, ("MPC_XY_VEL_MAX",)),
    "WPNAV_ACCEL": EnvelopeBinding("MPC_ACC_HOR", CM),
    "WPNAV_SPEED_UP": EnvelopeBinding("MPC_Z_V_AUTO_UP", CM, ("MPC_Z_VEL_MAX_UP",)),
    "WPNAV_SPEED_DN": EnvelopeBinding("MPC_Z_V_AUTO_DN", CM, ("MPC_Z_VEL_MAX_DN",)),
    "ANGLE_MAX": EnvelopeBinding("MPC_TILTMAX_AIR", CM),
    "LAND_SPEED": EnvelopeBinding("MPC_LAND_SPEED", CM),
    "PSC_POSXY_P": EnvelopeBinding("MPC_XY_P"),
    "PSC_VELXY_P": EnvelopeBinding("MPC_XY_VEL_P_ACC"),
    "PSC_VELXY_I": EnvelopeBinding("MPC_XY_VEL_I_ACC"),
    "PSC_VELXY_D": EnvelopeBinding("MPC_XY_VEL_D_ACC"),
    "WPNAV_JERK": EnvelopeBinding("MPC_JERK_AUTO"),
    "WPNAV_ACCEL_Z": EnvelopeBinding("MPC_ACC_UP_MAX", CM, ("MPC_ACC_DOWN_MAX",)),
}


def envelope_overrides(params: Mapping[str, float] | ParamTable) -> dict[str, float]:
    """ENVELOPE_MAP applied to a parameter table: the envelope parameters (``PosControlParams.for_airframe(...,
    **overrides)``) that ArduCopter's WPNAV_SPEED/_UP/_DN/ACCEL, ANGLE_MAX, LAND_SPEED and PSC_* give."""
    return {field: params[name] * b.scale for name, b in ENVELOPE_MAP.items() for field in b.fields}
