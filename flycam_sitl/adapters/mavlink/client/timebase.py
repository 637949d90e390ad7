"""The team's time base: UTC as the autopilot reports it, fitted against the vehicle's boot clock.

Every vehicle counts ``time_boot_ms`` from its own boot, so two vehicles' stamps of the same instant differ by the
difference of their boot instants (and drift apart at their crystals' rates). SYSTEM_TIME carries, in one message,
the boot time and the UTC the autopilot keeps from its GPS (``time_unix_usec``; 0 until it has one): the same
clock on every vehicle of a team. :class:`TimeBase` fits ``utc - boot = offset + drift (boot - ref)`` over the
SYSTEM_TIME samples of the last ``window_s`` of boot time (the drift by least squares, once they span
``min_span_s``), and maps boot stamps to UTC and back. A boot time that jumps back (a reboot) starts a new fit.
``time_boot_ms`` counts whole milliseconds, truncated (PX4: ``hrt_absolute_time() / 1000``): each sample's
``utc - boot_ms`` is the true offset plus the truncated fraction, 0..1 ms. The offset is the fit's lower envelope
(the smallest sample about the drift line), so it tends to the true offset as samples with other fractions come
(a real autopilot samples at arbitrary microseconds) and is exact when the stamps are whole milliseconds; a boot
clock whose SYSTEM_TIME always falls at the same fraction (a SITL frame grid with a fractional boot offset) stays
up to 1 ms late.
"""

from __future__ import annotations

import math
from collections import deque

MIN_UTC_S = 1e9  # before 2001: no UTC yet (ArduPilot sends 0 without GPS time; PX4 sends no SYSTEM_TIME then)


class TimeBase:
    def __init__(self, window_s: float = 60.0, min_span_s: float = 10.0, max_points: int = 200) -> None:
        self.window_s = window_s
        self.min_span_s = min_span_s
        self._pts: deque[tuple[float, float]] = deque(maxlen=max_points)  # (boot s, utc - boot s)
        self.offset_s = 0.0  # utc - boot at boot = ref_s
        self.drift = 0.0  # d(utc - boot) / d(boot): the boot clock runs (1 + drift)^-1 times the UTC rate
        self.ref_s = 0.0
        self.residual_s = 0.0  # RMS of the samples about the fit

    @property
    def valid(self) -> bool:
        return bool(self._pts)

    @property
    def drift_ppm(self) -> float:
        return self.drift * 1e6

    def reset(self) -> None:
        self._pts.clear()
        self.offset_s = self.drift = self.residual_s = 0.0

    def add(self, boot_s: float, utc_s: float) -> bool:
        """One SYSTEM_TIME sample (boot time, UTC, both s); False if it carries no UTC (ignored)."""
        if not (math.isfinite(boot_s) and math.isfinite(utc_s)) or utc_s < MIN_UTC_S:
            return False
        pts = self._pts
        if pts and boot_s < pts[-1][0] - 1.0:  # the boot clock restarted: a new fit
            self.reset()
        if pts and boot_s <= pts[-1][0]:
            return True  # the same sample again (several links, a duplicate)
        pts.append((boot_s, utc_s - boot_s))
        while len(pts) > 1 and pts[-1][0] - pts[0][0] > self.window_s:
            pts.popleft()
        self._fit()
        return True

    def _fit(self) -> None:
        pts = self._pts
        n = len(pts)
        ref = pts[-1][0]
        xs = [b - ref for b, _ in pts]
        ys = [y for _, y in pts]
        mx, my = sum(xs) / n, sum(ys) / n
        sxx = sum((x - mx) ** 2 for x in xs)
        slope = 0.0
        if pts[-1][0] - pts[0][0] >= self.min_span_s and sxx > 0.0:
            slope = sum((x - mx) * (y - my) for x, y in zip(xs, ys, strict=True)) / sxx
        self.ref_s, self.drift = ref, slope
        line = my - slope * mx  # the least-squares fit at boot = ref (the newest sample)
        self.residual_s = math.sqrt(sum((y - line - slope * x) ** 2 for x, y in zip(xs, ys, strict=True)) / n)
        self.offset_s = min(y - slope * x for x, y in zip(xs, ys, strict=True))  # the lower envelope

    def to_utc(self, boot_s: float) -> float:
        return boot_s + self.offset_s + self.drift * (boot_s - self.ref_s)

    def to_boot(self, utc_s: float) -> float:
        return (utc_s - self.offset_s + self.drift * self.ref_s) / (1.0 + self.drift)
