"""The acceleration lead an agent sends in place of the jerk feed-forward MAVLink lacks, batched.

``a_sent = a_d + lead * j``, where ``j`` is the finite-difference jerk of the law's acceleration over the last law
step, its norm capped at ``max_jerk`` (docs/agent.md). One home for the agent (apps/agent/setpoints.py, one row) and
the campaign's autopilot path (apps/campaign/autopilot.py, every camera of a batch).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]

MAX_LEAD_JERK = 50.0  # m/s^3, cap of the finite-difference jerk


def lead_acceleration(a_d: F64, a_prev: F64, dt: float, lead: float, max_jerk: float = MAX_LEAD_JERK) -> F64:
    """(..., 3) accelerations led by ``lead`` s of their finite-difference jerk ``(a_d - a_prev) / dt`` (norm
    capped at ``max_jerk`` per row); ``a_d`` unchanged when ``lead <= 0`` or ``dt <= 1e-6``."""
    if lead <= 0.0 or dt <= 1e-6:
        return a_d
    jerk = (a_d - a_prev) / dt
    n = np.linalg.norm(jerk, axis=-1, keepdims=True)
    scale = np.where(n > max_jerk, max_jerk / np.where(n > 0.0, n, 1.0), 1.0)
    return a_d + lead * (jerk * scale)  # type: ignore[no-any-return]
