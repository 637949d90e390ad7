"""What the kit's ground station knows of one vehicle: the newest HEARTBEAT, position, texts, acks and parameters."""

from __future__ import annotations

import math
import struct
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.client.flavour import Flavour, ModeKind, NoModeTable, UnknownFlavour, flavour_for
from flycam_sitl.adapters.mavlink.statustext import StatustextAssembler

_F = struct.Struct("<f")
_I = struct.Struct("<i")
_INT_TYPES = {mavlink.MAV_PARAM_TYPE_UINT8, mavlink.MAV_PARAM_TYPE_INT8, mavlink.MAV_PARAM_TYPE_UINT16,
              mavlink.MAV_PARAM_TYPE_INT16, mavlink.MAV_PARAM_TYPE_UINT32, mavlink.MAV_PARAM_TYPE_INT32}  # fmt: skip


def result_name(result: int) -> str:
    """``MAV_RESULT_ACCEPTED`` ... for a MAV_RESULT value."""
    entry = mavlink.enums["MAV_RESULT"].get(result)
    return entry.name if entry is not None else f"MAV_RESULT {result}"


def command_name(command: int) -> str:
    entry = mavlink.enums["MAV_CMD"].get(command)
    return f"{entry.name} ({command})" if entry is not None else f"command {command}"


_ACM_MODES = {ModeKind.OFFBOARD: 4, ModeKind.HOLD: 5, ModeKind.RTL: 6, ModeKind.LAND: 9}  # ArduCopter mode.h
_ACM_KINDS = {number: kind for kind, number in _ACM_MODES.items()}


@dataclass(frozen=True)
class ArduCopterModes:
    """ArduCopter as the kit's ground station drives it while the MAVLink client has no ArduPilot flavour:
    custom_mode = Copter mode number (OFFBOARD kind = GUIDED), NAV_TAKEOFF with the altitude in param7 (never NaN:
    real ArduCopter SITL crashes on it) and no parameter."""

    name: str = "ArduCopter"

    def kind(self, custom_mode: int) -> ModeKind:
        return _ACM_KINDS.get(custom_mode, ModeKind.OTHER)

    def mode_name(self, custom_mode: int) -> str:
        return str(mavutil.mode_mapping_acm.get(custom_mode, f"MODE{custom_mode}"))

    def set_mode_params(self, kind: ModeKind) -> tuple[float, float]:
        if kind not in _ACM_MODES:
            raise NoModeTable(f"ArduCopter: no mode of kind {kind.name} here")
        return float(_ACM_MODES[kind]), 0.0

    def takeoff_params(self, altitude_m: float) -> list[tuple[str, float]]:
        return []

    def takeoff_command(self, altitude_m: float) -> tuple[float, ...]:
        if not math.isfinite(altitude_m):
            raise NoModeTable(f"ArduCopter needs a finite take-off altitude, got {altitude_m}")
        return (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, float(altitude_m))


_GPS = mavlink.MAV_SYS_STATUS_SENSOR_GPS
_PREARM = mavlink.MAV_SYS_STATUS_PREARM_CHECK


@dataclass(frozen=True)
class Health:
    """A vehicle's readiness as a ground station reads it, the way of MAVSDK's Telemetry.health: from SYS_STATUS (GPS
    present and healthy = global position; PREARM_CHECK healthy = armable), LOCAL_POSITION_NED and HOME_POSITION."""

    heartbeat: bool = False
    local_position_ok: bool = False  # global position ok, or a LOCAL_POSITION_NED received
    global_position_ok: bool = False  # SYS_STATUS: GPS present, enabled and healthy
    home_position_ok: bool = False  # a HOME_POSITION received
    armable: bool = False  # SYS_STATUS: PREARM_CHECK healthy (PX4 after its preflight checks, ArduCopter's pre-arm)

    def missing(self) -> list[str]:
        """Names of what is not ready yet ([] = ready to arm and fly)."""
        names = ("heartbeat", "local_position_ok", "global_position_ok", "home_position_ok", "armable")
        return [n for n in names if not getattr(self, n)]


@dataclass
class ParamValue:
    value: float
    ptype: int
    seq: int  # how many PARAM_VALUEs of this name arrived so far (to tell an answer from an old value)


@dataclass
class VehicleView:
    """One vehicle as the ground station sees it (updated by the receive thread under the station's lock)."""

    sysid: int
    addr: tuple[str, int]
    heartbeat: Any = None  # newest HEARTBEAT of the autopilot component (compid 1)
    altitude: float = math.nan  # m above the vehicle's home (-z of LOCAL_POSITION_NED, else relative_alt)
    position: tuple[float, float, float] = (math.nan, math.nan, math.nan)  # LOCAL_POSITION_NED, m
    landed_state: int = mavlink.MAV_LANDED_STATE_UNDEFINED
    texts: list[str] = field(default_factory=list)  # whole texts (chunks reassembled)
    chunks: StatustextAssembler = field(default_factory=StatustextAssembler)
    acks: dict[int, list[int]] = field(default_factory=lambda: defaultdict(list))  # command -> results, in order
    params: dict[str, ParamValue] = field(default_factory=dict)
    last: dict[str, Any] = field(default_factory=dict)  # newest message of each type
    counts: dict[str, int] = field(default_factory=lambda: defaultdict(int))
    streams_requested: bool = False
    sensors: tuple[int, int, int] | None = None  # newest SYS_STATUS (present, enabled, health) bits
    home: Any = None  # newest HOME_POSITION

    # ------------------------------------------------------------------ decoding
    @property
    def autopilot(self) -> int:
        return int(self.heartbeat.autopilot) if self.heartbeat is not None else int(mavlink.MAV_AUTOPILOT_INVALID)

    @property
    def flavour(self) -> Flavour:
        fl = flavour_for(self.autopilot)
        if isinstance(fl, UnknownFlavour) and self.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
            return ArduCopterModes()
        return fl

    @property
    def bytewise_params(self) -> bool:
        """PX4 carries integer parameters' bit patterns in the float field; ArduPilot casts them (C-cast)."""
        return bool(self.autopilot == mavlink.MAV_AUTOPILOT_PX4)

    @property
    def armed(self) -> bool:
        return bool(self.heartbeat is not None and self.heartbeat.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    def health(self) -> Health:
        """Readiness as MAVSDK reads it (:class:`Health`)."""
        present, enabled, healthy = self.sensors or (0, 0, 0)
        gps = bool(present & enabled & healthy & _GPS)
        return Health(heartbeat=self.heartbeat is not None, local_position_ok=gps or "LOCAL_POSITION_NED" in self.last,
                      global_position_ok=gps, home_position_ok=self.home is not None,
                      armable=bool(present & healthy & _PREARM))  # fmt: skip

    def mode_name(self) -> str:
        if self.heartbeat is None:
            return "(no heartbeat)"
        return self.flavour.mode_name(int(self.heartbeat.custom_mode))

    def in_mode(self, mode: str | ModeKind) -> bool:
        if self.heartbeat is None:
            return False
        if isinstance(mode, ModeKind):
            return self.flavour.kind(int(self.heartbeat.custom_mode)) is mode
        return self.mode_name().upper() == mode.upper()

    def decode_param(self, wire: float, ptype: int) -> float:
        if ptype in _INT_TYPES and self.bytewise_params:
            return float(_I.unpack(_F.pack(wire))[0])
        return float(wire)

    def encode_param(self, value: float, ptype: int) -> float:
        if ptype in _INT_TYPES and self.bytewise_params:
            return float(_F.unpack(_I.pack(int(value)))[0])
        return float(value)

    # ------------------------------------------------------------------ updates
    def update(self, m: Any) -> None:
        t = m.get_type()
        self.last[t] = m
        self.counts[t] += 1
        if t == "HEARTBEAT":
            if m.get_srcComponent() == mavlink.MAV_COMP_ID_AUTOPILOT1:
                self.heartbeat = m
        elif t == "LOCAL_POSITION_NED":
            self.position = (float(m.x), float(m.y), float(m.z))
            self.altitude = -float(m.z)
        elif t == "GLOBAL_POSITION_INT" and "LOCAL_POSITION_NED" not in self.last:
            self.altitude = m.relative_alt / 1000.0
        elif t == "SYS_STATUS":
            self.sensors = (int(m.onboard_control_sensors_present), int(m.onboard_control_sensors_enabled),
                            int(m.onboard_control_sensors_health))  # fmt: skip
        elif t == "HOME_POSITION":
            self.home = m
        elif t == "EXTENDED_SYS_STATE":
            self.landed_state = int(m.landed_state)
        elif t == "STATUSTEXT":
            text = self.chunks.add(m)
            if text is not None:
                self.texts.append(text)
        elif t == "COMMAND_ACK":
            self.acks[int(m.command)].append(int(m.result))
        elif t == "PARAM_VALUE":
            name = str(m.param_id).split("\x00", 1)[0]
            old = self.params.get(name)
            value = self.decode_param(float(m.param_value), int(m.param_type))
            self.params[name] = ParamValue(value, int(m.param_type), (old.seq if old else 0) + 1)

    # ------------------------------------------------------------------ reporting
    def describe(self) -> str:
        """One line of the vehicle's last seen state, for timeout messages."""
        if self.heartbeat is None:
            return f"vehicle {self.sysid}: no HEARTBEAT from its autopilot yet"
        landed = mavlink.enums["MAV_LANDED_STATE"].get(self.landed_state)
        where = f"altitude {self.altitude:.2f} m" if math.isfinite(self.altitude) else "no position yet"
        ground = landed.name.removeprefix("MAV_LANDED_STATE_") if landed is not None else "landed state unknown"
        parts = [f"vehicle {self.sysid}: mode {self.mode_name()}", "armed" if self.armed else "disarmed", where, ground]
        if self.texts:
            parts.append(f"last STATUSTEXT {self.texts[-1]!r}")
        return ", ".join(parts)
