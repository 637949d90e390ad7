"""PX4's parameters as the SITL exposes them (PX4 names, types, defaults and units)."""

from __future__ import annotations

from flycam_sitl.adapters.mavlink.params import INT32, REAL32, ParamSpec

PX4_PARAMS = [
    ParamSpec("MIS_TAKEOFF_ALT", REAL32, 2.5, 0.1, 1000.0, "takeoff altitude above home (m) when NAV_TAKEOFF has NaN"),
    ParamSpec("RTL_RETURN_ALT", REAL32, 30.0, 0.0, 1000.0, "RTL return altitude above home (m; PX4's multicopter "
              "default of rc.mc_defaults), lower near home with RTL_CONE_ANG"),
    ParamSpec("RTL_DESCEND_ALT", REAL32, 10.0, 0.0, 1000.0, "RTL descends to this altitude over home before "
              "RTL_LAND_DELAY (m; multicopter default)"),
    ParamSpec("RTL_LAND_DELAY", REAL32, 0.0, -1.0, 300.0, "RTL wait over home before landing (s; 0: land at once, "
              "< 0: hover there)"),
    ParamSpec("RTL_CONE_ANG", INT32, 45, 0, 90, "RTL return cone half-angle (deg) within RTL_MIN_DIST of home "
              "(0: always RTL_RETURN_ALT)"),
    ParamSpec("RTL_MIN_DIST", REAL32, 10.0, 0.5, 100.0, "within this distance of home (m) the cone lowers the return "
              "altitude"),
    ParamSpec("MPC_LAND_ALT1", REAL32, 10.0, 0.0, 122.0, "below this altitude (m) an AUTO landing slows from "
              "MPC_Z_V_AUTO_DN towards MPC_LAND_SPEED"),
    ParamSpec("MPC_LAND_ALT2", REAL32, 5.0, 0.0, 122.0, "below this altitude (m) an AUTO landing descends at "
              "MPC_LAND_SPEED"),
    ParamSpec("COM_OF_LOSS_T", REAL32, 1.0, 0.0, 60.0, "offboard setpoint timeout (s) before the failsafe"),
    ParamSpec("COM_OBL_RC_ACT", INT32, 0, 0, 7, "offboard loss action: 0 Position, 1 Altitude, 2 Manual (all need "
              "RC: without it Return), 3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm"),
    ParamSpec("NAV_ACC_RAD", REAL32, 2.0, 0.05, 200.0, "mission waypoint acceptance radius (m) when param2 is 0"),
    ParamSpec("NAV_MC_ALT_RAD", REAL32, 0.8, 0.05, 200.0, "mission waypoint altitude acceptance (m)"),
    ParamSpec("COM_DISARM_LAND", REAL32, 2.0, -1.0, 20.0, "auto-disarm delay after landing (s), <= 0 disables"),
    ParamSpec("COM_DISARM_PRFLT", REAL32, 10.0, -1.0, 60.0, "auto-disarm if no takeoff after arming (s), <= 0 off"),
    ParamSpec("MPC_TKO_SPEED", REAL32, 1.5, 0.2, 5.0, "takeoff climb speed (m/s)"),
    ParamSpec("MPC_TKO_RAMP_T", REAL32, 3.0, 0.0, 5.0, "takeoff ramp (s): the climb-speed limit rises from "
              "-g/MPC_Z_VEL_P_ACC to MPC_TKO_SPEED (0: no ramp)"),
    ParamSpec("COM_SPOOLUP_TIME", REAL32, 1.0, 0.0, 30.0, "motor spool-up after arming (s) before a takeoff may "
              "start"),
    ParamSpec("MPC_LAND_SPEED", REAL32, 0.7, 0.2, 3.0, "landing descent speed (m/s)"),
    ParamSpec("MPC_XY_CRUISE", REAL32, 5.0, 0.5, 20.0, "horizontal speed of RTL (m/s)"),
    ParamSpec("MPC_Z_VEL_MAX_UP", REAL32, 3.0, 0.5, 8.0, "vertical speed of RTL climbs (m/s)"),
    ParamSpec("MAV_SYS_ID", INT32, 1, 1, 254, "MAVLink system id (takes effect after a restart, as on PX4)"),
    ParamSpec("MAV_TYPE", INT32, 2, 2, 2, "MAV_TYPE_QUADROTOR (read-only)"),
    ParamSpec("SYS_AUTOSTART", INT32, 4001, 4001, 4001, "PX4 airframe id of a generic quadrotor (read-only)"),
    ParamSpec("BAT_LOW_THR", REAL32, 0.15, 0.12, 0.4, "battery low threshold (remaining fraction)"),
    ParamSpec("BAT_CRIT_THR", REAL32, 0.07, 0.05, 0.1, "battery critical threshold (remaining fraction)"),
    ParamSpec("BAT_EMERGEN_THR", REAL32, 0.05, 0.03, 0.07, "battery emergency threshold (remaining fraction)"),
    ParamSpec("COM_LOW_BAT_ACT", INT32, 0, 0, 3, "battery failsafe: 0 warning, 1 Return (deprecated), 2 Land, "
              "3 Return at critical / Land at emergency"),
    ParamSpec("MC_ORBIT_RAD_MAX", REAL32, 1000.0, 1.0, 10000.0, "maximum orbit radius (m)"),
    ParamSpec("MC_ORBIT_YAW_MOD", INT32, 0, 0, 4, "orbit yaw: 0 front to centre, 1 hold initial heading, "
              "2 uncontrolled, 3 front tangent to circle, 4 RC (as 2: no RC here)"),
    ParamSpec("FLW_TGT_HT", REAL32, 8.0, 8.0, 1000.0, "follow-me height above home or the target (m)"),
    ParamSpec("FLW_TGT_DST", REAL32, 8.0, 1.0, 1000.0, "follow-me horizontal distance to the target (m)"),
    ParamSpec("FLW_TGT_FA", REAL32, 180.0, -180.0, 180.0, "follow-me angle (deg): 0 in front of the target's "
              "course, clockwise, 180 behind"),
    ParamSpec("FLW_TGT_ALT_M", INT32, 0, 0, 2, "follow-me altitude: 0 constant above home, 1 above terrain, "
              "2 track the target's altitude"),
    ParamSpec("FLW_TGT_MAX_VEL", REAL32, 5.0, 0.0, 20.0, "follow-me max tangential speed around the target (m/s)"),
    ParamSpec("FLW_TGT_RS", REAL32, 0.1, 0.0, 1.0, "follow-me target estimator responsiveness (lower: faster)"),
    ParamSpec("FC_SP_PROPAGATE", INT32, 1, 0, 1, "1: position+velocity offboard setpoints are extrapolated"),
]
