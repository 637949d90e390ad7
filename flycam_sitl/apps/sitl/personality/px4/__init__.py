"""The PX4 personality: identity and rules (personality.py), one file per flight behaviour beside it."""

from __future__ import annotations

from flycam_sitl.apps.sitl.personality.px4.personality import PX4

__all__ = ["PX4"]
