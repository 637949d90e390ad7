"""What an autopilot personality provides: the behaviour that differs between PX4 and ArduCopter.

A personality is one object per vehicle (it may keep per-vehicle flight state such as the RTL leg). The vehicle
owns the generic state (armed, mode, landed state, timers) and calls the personality for every decision an
autopilot makes its own way; capability handlers call it for the semantics of the commands they decode. A second
autopilot is a second subclass, selected per vehicle by the fleet; nothing else branches on the autopilot.
"""

from __future__ import annotations

import enum
from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import TYPE_CHECKING, ClassVar

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink import commands as cmds
from flycam_sitl.adapters.mavlink.commands import Command
from flycam_sitl.adapters.mavlink.copter_modes import DataStream
from flycam_sitl.adapters.mavlink.follow import TargetFix
from flycam_sitl.adapters.mavlink.manual import Sticks
from flycam_sitl.adapters.mavlink.offboard import OffboardTarget
from flycam_sitl.adapters.mavlink.params import ParamSpec
from flycam_sitl.apps.sitl.envelope import EnvelopeBinding
from flycam_sitl.core.airframe import Airframe

if TYPE_CHECKING:
    from flycam_sitl.adapters.config.world import WorldSpec
    from flycam_sitl.apps.sitl.vehicle import Vehicle


class Personality(ABC):
    #: short name (``--autopilot`` value)
    name: ClassVar[str]
    #: default stream rates in Hz per link (LINK_API, LINK_GCS) and stream name; 0 = off until asked
    default_rates: ClassVar[Mapping[int, Mapping[str, float]]]
    #: the parameter that carries the MAVLink system id (set per vehicle by the fleet)
    sysid_param: ClassVar[str] = "MAV_SYS_ID"
    #: integer parameters encoded bytewise (PX4) or C-cast (ArduPilot) in PARAM_VALUE / PARAM_SET
    bytewise_params: ClassVar[bool] = True
    #: REQUEST_DATA_STREAM groups (message ids per MAV_DATA_STREAM); None = the message is ignored (PX4)
    stream_groups: ClassVar[Mapping[DataStream, tuple[int, ...]] | None] = None
    #: autopilot parameter -> position-control envelope parameter (apps/sitl/envelope.py); empty = PX4's defaults
    envelope_map: ClassVar[Mapping[str, EnvelopeBinding]] = {}
    #: whether position-controlled modes go through the fleet's envelope stage at start (FC_ENVELOPE's default)
    envelope_at_start: ClassVar[bool] = True
    #: MISSION_CURRENT at 1 Hz whatever the streams (PX4); False: only in a requested stream group (ArduCopter)
    mission_current_unasked: ClassVar[bool] = True
    #: SET_MODE answered with a COMMAND_ACK (command 11) as recent ArduCopter does (PX4: no answer)
    set_mode_acked: ClassVar[bool] = False
    #: MAV_CMD_DO_SET_MODE acknowledged ACCEPTED by the MAVLink receiver as it forwards the command, before the
    #: mode logic's own ACK (PX4 main of 2026-03: two ACKs, the first always ACCEPTED; capabilities/modes.py)
    set_mode_receiver_ack: ClassVar[bool] = False
    #: a HEARTBEAT goes out at once when mode, arming or failsafe change (True), or only in the regular 1 Hz stream
    #: (PX4: a new mode shows in the next heartbeat, 0-1 s after its COMMAND_ACK)
    heartbeat_on_change: ClassVar[bool] = True
    #: COMPONENT_ARM_DISARM param2 that forces an arm / a disarm (PX4: 21196 both; ArduPilot: 2989 / 21196)
    force_arm_magic: ClassVar[float] = cmds.FORCE_MAGIC
    force_disarm_magic: ClassVar[float] = cmds.FORCE_MAGIC
    #: STATUSTEXT only to links whose client said MAV_TYPE_GCS in its HEARTBEAT (PX4); False: every link (ArduPilot)
    statustext_to_gcs_only: ClassVar[bool] = True
    #: SET_POSITION_TARGET_* with FORCE_SET accepted when no acceleration is used (ArduCopter); False: refused (PX4)
    force_set_ok: ClassVar[bool] = False
    #: a HEARTBEAT at once when the arming state changes (PX4); False: the next periodic one shows it (ArduCopter)
    announce_arming: ClassVar[bool] = True
    #: the links keep sending to their configured port when a client speaks from elsewhere (ArduCopter's UDP client
    #: serial); False: they answer the clients that spoke (PX4, adapters/mavlink/link.py)
    link_fixed_peer: ClassVar[bool] = False
    #: STATUSTEXT on arming (disarming: disarm_statustext)
    arm_text: ClassVar[str] = "Armed by external command"

    def __init__(self, vehicle: Vehicle) -> None:
        self.v = vehicle

    def disarm_statustext(self, why: str) -> str:
        """STATUSTEXT on disarming, ``why`` the reason ("landing", "auto disarm", "" for a command)."""
        return f"Disarmed by {why}" if why else "Disarmed"

    def configure(self, world: WorldSpec) -> None:
        """The fleet's world settings this autopilot's own behaviour follows (PX4: its navigator's parameter lag);
        nothing by default."""
        return None

    # ------------------------------------------------------------ identity
    @staticmethod
    @abstractmethod
    def param_specs(airframe: Airframe) -> list[ParamSpec]:
        """The parameter table of a vehicle with this airframe (autopilot parameters + FC_* airframe tunables)."""

    @property
    @abstractmethod
    def initial_mode(self) -> enum.Enum:
        """Mode at boot and after a reset."""

    @abstractmethod
    def heartbeat(self) -> mavlink.MAVLink_heartbeat_message:
        """HEARTBEAT for the vehicle's current mode, arming and failsafe state (type, autopilot, base/custom mode,
        system_status)."""

    # ------------------------------------------------------------- mission (defaults: stored, not flown)
    def mission_status(self) -> tuple[int, int]:
        """(current seq, MISSION_STATE) for MISSION_CURRENT."""
        return 0, int(mavlink.MISSION_STATE_UNKNOWN)

    def mission_changed(self, mission_type: int) -> None:
        """An upload or a clear of that mission type completed."""
        return None

    def mission_start(self, first: float, last: float) -> int:
        """MAV_CMD_MISSION_START (params 1, 2); a MAV_RESULT."""
        return int(mavlink.MAV_RESULT_UNSUPPORTED)

    def set_mission_current(self, seq: int) -> int:
        """MAV_CMD_DO_SET_MISSION_CURRENT / MISSION_SET_CURRENT; a MAV_RESULT."""
        return int(mavlink.MAV_RESULT_UNSUPPORTED)

    def on_reboot(self) -> None:
        """Forget per-flight state after a reboot (the vehicle is back on the ground, disarmed)."""
        return None

    def preflight_ok(self) -> bool:
        """The preflight checks passed (arming possible); default: at once."""
        return True

    def message_ready(self, msg_id: int) -> bool:
        """Whether a requested message (REQUEST_MESSAGE, GET_HOME_POSITION) has content yet; default: always
        (ArduCopter: no HOME_POSITION / GPS_GLOBAL_ORIGIN before its EKF has an origin)."""
        return True

    @abstractmethod
    def autopilot_version(self) -> mavlink.MAVLink_autopilot_version_message: ...

    # --------------------------------------------------------------- modes
    @abstractmethod
    def mode_from_set_mode(self, base_mode: int, custom_mode: int) -> enum.Enum | None:
        """Mode asked for by a SET_MODE message; None = not a mode this autopilot flies (ignored)."""

    @abstractmethod
    def mode_from_command(self, c: Command) -> enum.Enum | None:
        """Mode asked for by MAV_CMD_DO_SET_MODE; None = DENIED."""

    @abstractmethod
    def set_mode(self, mode: enum.Enum) -> int:
        """Apply the mode rules (allowed transitions) and switch; returns a MAV_RESULT."""

    @abstractmethod
    def apply_mode(self) -> None:
        """Write the setpoint row that the current mode and arming state ask for."""

    # -------------------------------------------------------------- arming
    @abstractmethod
    def arming_refused(self, force: bool) -> int | None:
        """Pre-arm checks: None = arm, else the MAV_RESULT (after a STATUSTEXT saying why)."""

    @abstractmethod
    def on_disarmed(self) -> None:
        """Mode changes that follow a disarm (before the disarmed row is written)."""

    # -------------------------------------------------------------- flight
    @abstractmethod
    def takeoff_command(self, c: Command) -> int:
        """MAV_CMD_NAV_TAKEOFF with this autopilot's parameter semantics."""

    @abstractmethod
    def land(self) -> int: ...

    @abstractmethod
    def return_to_launch(self) -> int: ...

    @abstractmethod
    def reposition(self, c: Command) -> int:
        """MAV_CMD_DO_REPOSITION (lat/lon already checked to be finite and in range)."""

    @abstractmethod
    def accepts_setpoints(self) -> bool:
        """True if an offboard/guided setpoint is applied at once (right mode, armed)."""

    @abstractmethod
    def setpoint_timeout(self) -> float:
        """Seconds after the last setpoint that the stream counts as lost."""

    # -------------------------------------------------------------- timers
    @abstractmethod
    def on_ramp_done(self) -> None:
        """The position reference reached the end of a takeoff/RTL/goto ramp."""

    @abstractmethod
    def on_touchdown(self) -> None:
        """Armed and the ground contact just began."""

    @abstractmethod
    def tick(self, t: float, landed: bool) -> None:
        """10 Hz while armed: setpoint-loss failsafe, auto-disarm."""

    @abstractmethod
    def landed_state(self, landed: bool) -> int:
        """MAV_LANDED_STATE for EXTENDED_SYS_STATE."""

    # ------------------------------------------- optional (defaults = PX4's behaviour)
    def answers_params(self, link_index: int) -> bool:
        """False: parameter requests on this link go unanswered (ArduPilot while its streams are off)."""
        return True

    def apply_setpoint(self, target: OffboardTarget) -> None:
        """An accepted offboard/guided setpoint: written as the vehicle's setpoint row (PX4: as it comes)."""
        v = self.v
        v.arrays.offboard(v.index, target, bool(v.params["FC_SP_PROPAGATE"]))

    @classmethod
    def setpoints_as_given(cls) -> bool:
        """The accepted setpoints are written as they come (this base ``apply_setpoint``): the fleet may then write
        many at once (apps/sitl/inbound.py). A personality with its own setpoint rules overrides ``apply_setpoint``
        and so gets every setpoint through it, one at a time."""
        return cls.apply_setpoint is Personality.apply_setpoint

    def housekeeping(self, t: float) -> None:
        """10 Hz, armed or not (boot-time events such as the EKF origin)."""
        return None

    def manual_control(self, sticks: Sticks) -> None:
        """A valid MANUAL_CONTROL addressed to the vehicle (PX4: POSCTL/ALTCTL sticks; default: ignored)."""
        return None

    def change_speed(self, c: Command) -> int:
        """MAV_CMD_DO_CHANGE_SPEED."""
        return cmds.UNSUPPORTED

    def condition_yaw(self, c: Command) -> int:
        """MAV_CMD_CONDITION_YAW."""
        return cmds.UNSUPPORTED

    def orbit_command(self, c: Command) -> int:
        """MAV_CMD_DO_ORBIT."""
        return cmds.UNSUPPORTED

    def follow_target(self, fix: TargetFix) -> None:
        """A valid FOLLOW_TARGET report (ignored unless the autopilot flies follow-me)."""
        return None
