"""PX4 navigator's view of MIS_TAKEOFF_ALT: refreshed at most once per ``interval_s`` (PX4's navigator reads
parameter_update through a ``uORB::SubscriptionInterval`` of 1 s, src/modules/navigator/navigator.h).

A PARAM_SET reaches the parameter store (and its PARAM_VALUE echo) at once, but the navigator copies the parameters
only when the last copy is ``interval_s`` old: a MIS_TAKEOFF_ALT set less than that after another parameter change
the navigator already took, followed by NAV_TAKEOFF with a NaN altitude, takes off to the *old* value ("Using
default takeoff altitude: 2.5 m"), as a real PX4 did in 5 of 12 take-offs (issue 23). ``interval_s`` 0 (the default
world): every change is seen at once. NAV_TAKEOFF with a finite param7 never reads the parameter.
"""

from __future__ import annotations

import math


class NavigatorParams:
    def __init__(self, takeoff_alt: float, interval_s: float = 0.0) -> None:
        self.interval_s = interval_s
        self.takeoff_alt = takeoff_alt  # the navigator's copy of MIS_TAKEOFF_ALT (m)
        self._copied_at = -math.inf  # sim time of the last copy
        self._pending: float | None = None  # the newest MIS_TAKEOFF_ALT not copied yet

    def changed(self, store_takeoff_alt: float, now: float) -> None:
        """A parameter changed at sim time ``now`` (any name: each one is a parameter_update); ``store_takeoff_alt``
        is MIS_TAKEOFF_ALT in the store after the change."""
        self._pending = store_takeoff_alt
        self.refresh(now)

    def refresh(self, now: float) -> float:
        """The navigator's loop at ``now``: copy a pending update if the last copy is interval_s old; the value."""
        if self._pending is not None and now - self._copied_at >= self.interval_s:
            self.takeoff_alt, self._pending, self._copied_at = self._pending, None, now
        return self.takeoff_alt
