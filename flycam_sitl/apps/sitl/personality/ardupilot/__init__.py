"""The ArduCopter personality: identity and rules (personality.py), one file per flight behaviour beside it."""

from __future__ import annotations

from flycam_sitl.apps.sitl.personality.ardupilot.personality import ArduCopter

__all__ = ["ArduCopter"]
