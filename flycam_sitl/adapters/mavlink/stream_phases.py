"""First due times of the telemetry streams (telemetry.StreamTable): the vehicles' golden-ratio phases, aligned for
the low-rate batch-encodable streams of big fleets.

A batch-encodable stream (``aligned``) due on fewer than ALIGN_ROWS vehicles a frame has its phases rounded down to
m = vehicles // ALIGN_ROWS evenly spaced slots of its period, so that its rows come due together, about ALIGN_ROWS
in one frame every P / m (and are encoded in one batch: apps/sitl/batch_streams.py), instead of a few in every
frame; only when m >= ALIGN_SLOTS (big fleets), so small fleets keep the even spread. Rates are unchanged; a
vehicle's phase moves by less than P / m.
"""

from __future__ import annotations

import math

import numpy as np

ALIGN_ROWS = 24  # rows of a stream per frame from which one batched encode pays (apps/sitl/batch_streams.MIN_BATCH)
ALIGN_SLOTS = 4  # at least this many distinct frames per period for the aligned rows of a stream

__all__ = ["ALIGN_ROWS", "ALIGN_SLOTS", "first_due", "next_on_grid"]


def first_due(t: float, periods: np.ndarray, phase: np.ndarray, aligned: np.ndarray, frame_dt: float,
              vehicles: int) -> np.ndarray:  # fmt: skip
    """First due times from ``t`` of streams with ``periods`` ((..., L, S), s; inf = off) for vehicles of ``phase``
    ((...), in [0, 1)); ``aligned`` (S,) marks the streams that may be aligned; ``vehicles`` is the fleet's size."""
    finite = np.where(np.isfinite(periods), periods, 0.0)
    p = np.asarray(phase)[..., None, None]
    m = vehicles // ALIGN_ROWS
    ok = aligned & (finite > 0) & (m >= ALIGN_SLOTS) & (finite / frame_dt > m)
    slotted = np.floor(p * m) / max(m, 1)
    due: np.ndarray = t + np.where(ok, slotted, p) * finite
    due[~np.isfinite(periods)] = np.inf
    return due


def next_on_grid(phase: float, period: float, t: float) -> float:
    """The first due time after ``t`` on a vehicle's grid of this period (its phase x period + k period): the streams
    of one vehicle set to the same rate (SET_MESSAGE_INTERVAL) come due in the same frames, so a client that asks for
    several at one rate gets them in one datagram per period (the agent: position, attitude and the microsecond stamp
    of the same instant), whatever the order and time of its requests; inf for a stream switched off."""
    if not math.isfinite(period):
        return math.inf
    base = phase * period
    return base + (math.floor((t - base) / period + 1e-9) + 1) * period
