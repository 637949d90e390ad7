"""MANUAL_CONTROL (69) as PX4 reads it: the sticks normalised, validated, and PX4's stick shaping (deadzone, expo).

PX4's mavlink receiver takes x as pitch (forward +), y as roll (right +), r as yaw (clockwise +), each /1000, and,
for compatibility with the clients that send throttle 0..1000 (MAVSDK, QGroundControl), z / 500 - 1 as the
throttle (-1 .. 1, 500 = centre). INT16_MAX marks an invalid axis (here: centred); any other value outside
-1000..1000 makes the whole message invalid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

INT16_MAX = 0x7FFF  # MANUAL_CONTROL: axis invalid


@dataclass(frozen=True)
class Sticks:
    """Normalised sticks as PX4 reads MANUAL_CONTROL: pitch = x (forward +), roll = y (right +),
    throttle = z / 500 - 1 (-1 .. 1, centre 0), yaw = r (clockwise +); all in [-1, 1]."""

    pitch: float = 0.0
    roll: float = 0.0
    throttle: float = 0.0
    yaw: float = 0.0


def decode_sticks(msg: mavlink.MAVLink_message) -> Sticks:
    """A MANUAL_CONTROL message's sticks; INT16_MAX (axis invalid) = centred; ValueError if out of range."""
    raw = {}
    for name in ("x", "y", "z", "r"):
        value = int(getattr(msg, name))
        if value == INT16_MAX:
            value = 500 if name == "z" else 0
        if not -1000 <= value <= 1000:
            raise ValueError(f"MANUAL_CONTROL {name}={value} outside -1000..1000")
        raw[name] = value
    throttle = min(max(raw["z"] / 500.0 - 1.0, -1.0), 1.0)
    return Sticks(raw["x"] / 1000.0, raw["y"] / 1000.0, throttle, raw["r"] / 1000.0)


def expo_deadzone(value: float, expo: float, deadzone: float) -> float:
    """PX4's stick shaping: deadzone (rescaled to full range), then expo (1 - e) v + e v^3."""
    v = min(max(value, -1.0), 1.0)
    if abs(v) <= deadzone:
        return 0.0
    v = (v - math.copysign(deadzone, v)) / (1.0 - deadzone) if deadzone < 1.0 else 0.0
    return (1.0 - expo) * v + expo * v * v * v
