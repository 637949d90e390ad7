"""Parameter protocol with PX4's bytewise encoding or ArduPilot's C-cast encoding.

PX4 puts an INT32 parameter's bit pattern into PARAM_VALUE.param_value (a float field) instead of casting it; clients
learn this from AUTOPILOT_VERSION's MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE. ArduPilot casts (PARAM_ENCODE_C_CAST:
an INT16 of 1500 travels as 1500.0): ``ParamTable(..., bytewise=False)``. Parameters are listed in name
order (as PX4 does). Unknown names are never created; out-of-range or non-finite values are refused (the reply
carries the unchanged value and a STATUSTEXT says why).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

INT8 = mavlink.MAV_PARAM_TYPE_INT8
INT16 = mavlink.MAV_PARAM_TYPE_INT16
INT32 = mavlink.MAV_PARAM_TYPE_INT32
REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
INTEGER_TYPES = (INT8, INT16, INT32)

_F = struct.Struct("<f")
_I = struct.Struct("<i")


def encode_value(value: float, ptype: int) -> float:
    """Value as carried in PARAM_VALUE/PARAM_SET.param_value (bytewise for INT32)."""
    if ptype == INT32:
        return float(_F.unpack(_I.pack(int(value)))[0])
    return float(value)


def decode_value(wire: float, ptype: int) -> float:
    """Inverse of encode_value (for INT32 the float bits are the integer)."""
    if ptype == INT32:
        return float(_I.unpack(_F.pack(wire))[0])
    return float(wire)


@dataclass(frozen=True)
class ParamSpec:
    name: str
    ptype: int
    default: float
    minimum: float = -math.inf
    maximum: float = math.inf
    doc: str = ""

    def __post_init__(self) -> None:
        if len(self.name) > 16:
            raise ValueError(f"parameter name longer than 16 characters: {self.name}")


def _param_id(raw: str | bytes) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\x00", 1)[0].strip()


class ParamTable:
    """One vehicle's parameter values over a shared, name-sorted schema."""

    def __init__(self, specs: Iterable[ParamSpec], overrides: dict[str, float] | None = None,
                 bytewise: bool = True) -> None:  # fmt: skip
        self.bytewise = bytewise
        self.specs = sorted(specs, key=lambda s: s.name)
        self.index = {s.name: i for i, s in enumerate(self.specs)}
        self.values = [s.default for s in self.specs]
        self.on_change: list[Callable[[str, float], None]] = []
        #: consulted before a value is stored: an error text refuses it (e.g. a combination the vehicle cannot use)
        self.checks: list[Callable[[str, float], str | None]] = []
        for name, v in (overrides or {}).items():
            self.values[self.index[name]] = float(v)

    def __getitem__(self, name: str) -> float:
        return self.values[self.index[name]]

    def __contains__(self, name: str) -> bool:
        return name in self.index

    def set(self, name: str, value: float) -> str | None:
        """Set a value; returns an error text (value unchanged) or None."""
        i = self.index.get(name)
        if i is None:
            return f"unknown parameter {name}"
        spec = self.specs[i]
        if not math.isfinite(value):
            return f"{name}: value not finite"
        if spec.ptype in INTEGER_TYPES:
            value = float(int(value)) if self.bytewise else float(round(value))
        if not (spec.minimum <= value <= spec.maximum):
            return f"{name}: {value:g} outside [{spec.minimum:g}, {spec.maximum:g}]"
        for check in self.checks:
            problem = check(name, value)
            if problem is not None:
                return problem
        self.values[i] = value
        for cb in self.on_change:
            cb(name, value)
        return None

    def value_message(self, i: int) -> mavlink.MAVLink_param_value_message:
        spec = self.specs[i]
        return mavlink.MAVLink_param_value_message(
            spec.name.encode("ascii"), self._encode(self.values[i], spec.ptype), spec.ptype, len(self.specs), i
        )

    def _encode(self, value: float, ptype: int) -> float:
        return encode_value(value, ptype) if self.bytewise else float(value)

    def _decode(self, wire: float, ptype: int) -> float:
        return decode_value(wire, ptype) if self.bytewise else float(wire)

    # ------------------------------------------------------------- protocol
    def handle(
        self,
        msg: mavlink.MAVLink_message,
        send: Callable[[mavlink.MAVLink_message], None],
        warn: Callable[[str], None],
    ) -> None:
        mid = msg.get_msgId()
        if mid == mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST:
            for i in range(len(self.specs)):
                send(self.value_message(i))
        elif mid == mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ:
            idx = int(msg.param_index)
            if idx >= 0:
                if idx < len(self.specs):
                    send(self.value_message(idx))
                return
            found = self.index.get(_param_id(msg.param_id))
            if found is not None:
                send(self.value_message(found))
        elif mid == mavlink.MAVLINK_MSG_ID_PARAM_SET:
            name = _param_id(msg.param_id)
            k = self.index.get(name)
            if k is None:
                warn(f"unknown parameter {name[:16]!r}")
                return
            spec = self.specs[k]
            try:
                value = self._decode(float(msg.param_value), spec.ptype)
            except (OverflowError, ValueError, struct.error):
                value = math.nan
            err = self.set(name, value)
            if err is not None:
                warn(err)
            send(self.value_message(k))
