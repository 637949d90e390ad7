"""The ArduCopter personality: HEARTBEAT identity (autopilot 3, Copter mode numbers, base_mode 89/217,
system_status BOOT/STANDBY/ACTIVE), mode rules, pre-arm checks with a configurable EKF wait, GUIDED setpoint expiry,
LAND/RTL auto-disarm, ArduPilot's parameters (C-cast) and streams that stay off until asked.

Flight behaviours (takeoff, GUIDED targets, LAND, RTL, BRAKE) are in ardupilot/flight.py.
"""

from __future__ import annotations

import enum
import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink import commands as cmds
from flycam_sitl.adapters.mavlink.commands import Command
from flycam_sitl.adapters.mavlink.copter_modes import (
    FLOWN,
    STREAM_GROUPS,
    CopterMode,
    copter_base_mode,
    copter_mode,
    copter_system_status,
)
from flycam_sitl.adapters.mavlink.heartbeat import autopilot_version
from flycam_sitl.adapters.mavlink.params import ParamSpec
from flycam_sitl.adapters.mavlink.telemetry import BUILDERS, LINK_API, LINK_GCS, STREAM_INDEX
from flycam_sitl.apps.sitl.envelope import SWITCH_SPEC
from flycam_sitl.apps.sitl.parameters import airframe_specs
from flycam_sitl.apps.sitl.personality.ardupilot.auto import ArduAuto
from flycam_sitl.apps.sitl.personality.ardupilot.flight import Guided, RtlPhase
from flycam_sitl.apps.sitl.personality.ardupilot.params import COPTER_PARAMS, ENVELOPE_MAP, STREAM_RATE_PARAMS
from flycam_sitl.core.airframe import Airframe

BOOT_S = 1.0  # s of MAV_STATE_BOOT after start
ORIGIN_FRACTION = 0.5  # of SIM_ARM_DELAY, when the EKF origin and home are set (ArduCopter: ~20 s of ~41 s)
LAND_DISARM_S = 2.0  # s from touchdown to the disarm in LAND/RTL (the land detector, then the disarm: 2.07 s measured)
#: ArduCopter 4.6.0 official, encoded major << 24 | minor << 16 | patch << 8 | FIRMWARE_VERSION_TYPE_OFFICIAL
FLIGHT_SW_VERSION = (4 << 24) | (6 << 16) | (0 << 8) | 255
CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)  # fmt: skip
#: streams that run before anything is asked (the rest: REQUEST_DATA_STREAM, SRx_, SET_MESSAGE_INTERVAL)
_QUIET = {"HEARTBEAT": 1.0, "TIMESYNC": 0.1}
_ALWAYS_ON = [STREAM_INDEX[mavlink.MAVLINK_MSG_ID_HEARTBEAT], STREAM_INDEX[mavlink.MAVLINK_MSG_ID_TIMESYNC]]
_NEED_ORIGIN = frozenset({mavlink.MAVLINK_MSG_ID_HOME_POSITION, mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN})
_FLOWN = FLOWN | {CopterMode.AUTO}
_NOT_ARMABLE = (CopterMode.AUTO, CopterMode.RTL, CopterMode.LAND, CopterMode.BRAKE, CopterMode.CIRCLE,
                CopterMode.SMART_RTL, CopterMode.THROW, CopterMode.AVOID_ADSB)  # fmt: skip
#: the pre-arm failures ArduCopter SITL reports while its EKF starts, in order
_PREARM = ("PreArm: Accels/Gyros inconsistent", "PreArm: AHRS: waiting for home", "PreArm: Need Position Estimate")


class ArduCopter(ArduAuto):
    name = "ardupilot"
    default_rates = {LINK_API: _QUIET, LINK_GCS: _QUIET}
    sysid_param = "SYSID_THISMAV"
    bytewise_params = False
    stream_groups = STREAM_GROUPS
    origin_sent = False
    gps_said = False
    # moves, brakes and setpoints go through the fleet's envelope stage with ArduCopter's limits (FC_ENVELOPE 0: off)
    envelope_map = ENVELOPE_MAP
    envelope_at_start = True
    mission_current_unasked = False  # MISSION_CURRENT comes with the EXTENDED_STATUS group only
    statustext_to_gcs_only = False  # ArduPilot sends STATUSTEXT to every link
    set_mode_acked = True  # GCS_MAVLINK::handle_set_mode answers COMMAND_ACK(11) (ArduPilot 4.x)
    force_arm_magic = 2989.0  # AP_Arming: magic_force_arm_value (4.0+); 21196 forces a disarm only
    force_set_ok = True  # GCS_Mavlink.cpp: FORCE_SET refused only together with an acceleration
    announce_arming = False  # the arming state shows in the next 1 Hz HEARTBEAT (0.56 s after the ACK, measured)
    link_fixed_peer = True  # a --serial0 udpclient link always sends to its configured port
    arm_text = "Arming motors"  # AP_Arming (ArduPilot's texts, measured)

    def disarm_statustext(self, why: str) -> str:
        return "Disarming motors"

    @staticmethod
    def param_specs(airframe: Airframe) -> list[ParamSpec]:
        return list(COPTER_PARAMS) + list(STREAM_RATE_PARAMS) + airframe_specs(airframe) + [SWITCH_SPEC]

    @property
    def initial_mode(self) -> enum.Enum:
        return CopterMode.STABILIZE

    def _mode(self) -> CopterMode:
        mode = self.v.mode
        assert isinstance(mode, CopterMode)
        return mode

    def heartbeat(self) -> mavlink.MAVLink_heartbeat_message:
        v = self.v
        status = copter_system_status(v.clock() < BOOT_S, v.failsafe, v.landed() and self.guided is not Guided.TAKEOFF)
        status = int(mavlink.MAV_STATE_EMERGENCY) if v.isolated else status  # frozen by the fleet (isolation.py)
        return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                 copter_base_mode(v.armed, self.rtl_landed),
                                                 self._mode().value, status, 3)  # fmt: skip

    def autopilot_version(self) -> mavlink.MAVLink_autopilot_version_message:
        return autopilot_version(self.v.sysid, self.v.index + 1, CAPABILITIES, FLIGHT_SW_VERSION)

    # --------------------------------------------------------------- modes
    def mode_from_set_mode(self, base_mode: int, custom_mode: int) -> enum.Enum | None:
        if not base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None
        return copter_mode(custom_mode)

    def mode_from_command(self, c: Command) -> enum.Enum | None:
        """DO_SET_MODE: p1 base mode with CUSTOM_MODE_ENABLED, p2 the Copter mode number."""
        if not c.finite(1, 2) or not int(c.param(1)) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None
        return copter_mode(int(c.param(2)))

    def set_mode(self, mode: enum.Enum) -> int:
        assert isinstance(mode, CopterMode)
        why = "not simulated" if mode not in _FLOWN else self.auto_refused() if mode is CopterMode.AUTO else None
        if why is not None:
            self.v.say(mavlink.MAV_SEVERITY_WARNING, f"Mode change to {mode.name} failed: {why}")
            return cmds.FAILED
        if mode is self.v.mode:
            return cmds.ACCEPTED
        self._set_mode_now(mode)
        self.apply_mode()
        return cmds.ACCEPTED

    # -------------------------------------------------------------- arming
    def preflight_ok(self) -> bool:
        """ArduCopter's pre-arm checks pass once its EKF is ready (SIM_ARM_DELAY; ARMING_CHECK 0 skips them):
        SYS_STATUS's PREARM_CHECK health bit says so (AP_Arming's last pre-arm result), as MAVSDK's is_armable reads."""
        v = self.v
        return bool(v.params["ARMING_CHECK"] == 0 or v.clock() >= v.params["SIM_ARM_DELAY"])

    def arming_refused(self, force: bool) -> int | None:
        v = self.v
        if force:
            return None
        if not self.preflight_ok():
            delay = v.params["SIM_ARM_DELAY"]
            # "waiting for home" until the EKF origin (home) is set, "Need Position Estimate" after
            stage = 2 if self.origin_sent else (0 if v.clock() < 0.5 * ORIGIN_FRACTION * delay else 1)
            v.say(mavlink.MAV_SEVERITY_CRITICAL, _PREARM[stage])
            return cmds.FAILED
        if v.mode in _NOT_ARMABLE and not (v.mode is CopterMode.AUTO and int(v.params["AUTO_OPTIONS"]) & 1):
            v.say(mavlink.MAV_SEVERITY_CRITICAL, "Arm: Mode not armable")
            return cmds.FAILED
        if not v.landed():
            return cmds.FAILED
        return None

    def on_disarmed(self) -> None:
        self.guided = Guided.HOLD  # the mode stays (LAND after a landing, as ArduCopter)
        super().on_disarmed()

    # -------------------------------------------------------------- timers
    def on_touchdown(self) -> None:
        if self.guided is Guided.TAKEOFF:
            return
        self.guided = Guided.HOLD
        self._idle_on_ground()
        self.auto_touchdown()

    def tick(self, t: float, landed: bool) -> None:
        """GUID_TIMEOUT expiry (brake, stay GUIDED), RTL's loiter, disarm after LAND/RTL and DISARM_DELAY."""
        v = self.v
        self._brake_tick()
        self._takeoff_tick()
        self._land_tick()
        if v.mode is CopterMode.GUIDED and self.guided is Guided.VELOCITY and not v.setpoint_fresh():
            self.guided = Guided.HOLD
            self._brake()
        if self._rtl_on() and self.rtl_phase is RtlPhase.LOITER and t >= self.loiter_until:
            self._rtl_step()
        self.auto_tick(t)
        if not landed or self.guided is Guided.TAKEOFF or not v.armed:
            return
        since = t - v.landed_since
        if self._rtl_on() or self._land_on():
            if since >= LAND_DISARM_S:
                self.rtl_landed = self._rtl_on()  # base_mode 81 from now on (measured), until the next mode change
                v.disarm(False, "landing")
            return
        delay = v.params["DISARM_DELAY"]
        if delay > 0 and since >= delay:
            v.disarm(False, "auto disarm")

    def landed_state(self, landed: bool) -> int:
        if self.guided is Guided.TAKEOFF:
            return int(mavlink.MAV_LANDED_STATE_TAKEOFF)
        if landed:
            return int(mavlink.MAV_LANDED_STATE_ON_GROUND)
        if self._land_on():
            return int(mavlink.MAV_LANDED_STATE_LANDING)
        return int(mavlink.MAV_LANDED_STATE_IN_AIR)

    def housekeeping(self, t: float) -> None:
        """Once the simulated EKF has its origin (half of SIM_ARM_DELAY, as ArduCopter's ~20 s of ~41 s): one
        GPS_GLOBAL_ORIGIN and HOME_POSITION; at SIM_ARM_DELAY "EKF3 IMU0 is using GPS" (then it arms)."""
        v = self.v
        delay = v.params["SIM_ARM_DELAY"]
        if not self.gps_said and t >= delay:
            self.gps_said = True
            v.say(mavlink.MAV_SEVERITY_INFO, "EKF3 IMU0 is using GPS")
        if self.origin_sent or t < ORIGIN_FRACTION * delay or v.snapshot_fn is None:
            return
        self.origin_sent = True
        snap = v.snapshot_fn()
        for mid in (mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, mavlink.MAVLINK_MSG_ID_HOME_POSITION):
            msg = BUILDERS[STREAM_INDEX[mid]](snap, v.index, v)
            for link in v.links:
                link.queue(msg)

    def message_ready(self, msg_id: int) -> bool:
        """ArduPilot sends HOME_POSITION and GPS_GLOBAL_ORIGIN only once home is set (a request before that is
        ACCEPTED and answered by nothing)."""
        return self.origin_sent or msg_id not in _NEED_ORIGIN

    # ---------------------------------------------------------- parameters
    def answers_params(self, link_index: int) -> bool:
        """As ArduPilot: parameters only move on a link with streams running (or SIM_PARAM_ANSWER = 1)."""
        v = self.v
        sr_params = f"SR{link_index}_PARAMS"
        if v.params["SIM_PARAM_ANSWER"] or (sr_params in v.params and v.params[sr_params] > 0):
            return True
        row = v.streams.interval[v.index, link_index].copy()
        row[_ALWAYS_ON] = math.inf
        return bool(np.isfinite(row).any())
