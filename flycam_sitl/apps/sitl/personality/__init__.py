"""Autopilot personalities: everything that differs between autopilots, one class each (base.Personality)."""

from __future__ import annotations

from flycam_sitl.apps.sitl.personality.ardupilot.personality import ArduCopter
from flycam_sitl.apps.sitl.personality.base import Personality
from flycam_sitl.apps.sitl.personality.px4.personality import PX4

PERSONALITIES: dict[str, type[Personality]] = {PX4.name: PX4, ArduCopter.name: ArduCopter}

__all__ = ["PERSONALITIES", "PX4", "ArduCopter", "Personality"]
