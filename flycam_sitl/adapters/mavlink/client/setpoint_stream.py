"""The setpoint stream of one vehicle link: the last SET_POSITION_TARGET_LOCAL_NED the law sent, the lock both the
law's thread and the repeater (apps/agent/repeater.py) send it under, and the gaps between sends.

``law_gap_max_s`` is the largest wall time between two setpoints of the law, ``gap_max_s`` between two setpoints
on the wire (the law's or the repeater's): what an autopilot's setpoint-loss timer sees (PX4 COM_OF_LOSS_T 1 s,
ArduCopter GUID_TIMEOUT 3 s). Gaps count only while the stream runs (from a setpoint to the hand-over to Hold).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field

import numpy as np

#: (time_boot_ms, type_mask, x, v, a, yaw, yaw_rate) of one SET_POSITION_TARGET_LOCAL_NED (x, v, a: 3 floats each)
Fields = tuple[int, int, np.ndarray, np.ndarray, np.ndarray, float, float]


@dataclass
class SetpointStream:
    lock: threading.Lock = field(default_factory=threading.Lock)
    fields: Fields | None = None  # the law's last setpoint; None: not streaming (before it, after a hand-over)
    at_x: np.ndarray = field(default_factory=lambda: np.zeros(3))  # vehicle position (local NED) when it was sent
    law_wall: float = -math.inf  # wall time of the law's last setpoint
    sent_wall: float = -math.inf  # wall time of the last setpoint on the wire (law or repeater)
    law_gap_max_s: float = 0.0
    gap_max_s: float = 0.0
    law_count: int = 0
    repeats: int = 0

    def sent(self, now: float, fields: Fields | None = None, at_x: np.ndarray | None = None) -> None:
        """A setpoint went out at wall time ``now`` (call under ``lock``): the law's (with its ``fields`` and the
        vehicle position ``at_x``) or, without fields, a repeat."""
        if self.fields is not None or fields is not None:
            if math.isfinite(self.sent_wall):
                self.gap_max_s = max(self.gap_max_s, now - self.sent_wall)
            if fields is not None and math.isfinite(self.law_wall):
                self.law_gap_max_s = max(self.law_gap_max_s, now - self.law_wall)
        self.sent_wall = now
        if fields is None:
            self.repeats += 1
            return
        self.fields, self.law_wall = fields, now
        self.law_count += 1
        if at_x is not None:
            self.at_x = at_x.copy()

    def stop(self) -> None:
        """The stream ends (the vehicle is handed to another mode): nothing to repeat, no gap counted across."""
        with self.lock:
            self.fields = None
            self.sent_wall = self.law_wall = -math.inf

    def summary(self) -> str:
        return (
            f"{self.law_count} law setpoints, {self.repeats} repeated; largest gap {1e3 * self.gap_max_s:.0f} ms "
            f"on the wire, {1e3 * self.law_gap_max_s:.0f} ms between the law's"
        )
