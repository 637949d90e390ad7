"""Runs needed to resolve an effect (power analysis, scipy.stats): numbers in, numbers out, no I/O.

Each function returns the smallest sample size per group with which a two-sided test at level ``alpha`` detects
the given effect with probability ``power`` (``None`` when no finite number of runs does: a zero effect).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from scipy import stats

from flycam_sitl.apps.campaign.claims import Need, NeedKind

POWER = 0.8
MAX_RUNS = 10_000_000


def _smallest(ok: Callable[[int], bool], start: int = 2) -> int | None:
    """Smallest n >= start with ok(n), ok monotone in n (doubling, then bisection)."""
    hi = start
    while not ok(hi):
        hi *= 2
        if hi > MAX_RUNS:
            return None
    lo = max(start, hi // 2)
    if ok(lo):
        return lo
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if ok(mid):
            hi = mid
        else:
            lo = mid
    return hi


def runs_two_sample(delta: float, sd: float, alpha: float = 0.05, power: float = POWER) -> int | None:
    """Runs per group for a two-sample t test (equal n, common SD) to detect a mean difference delta."""
    if not (math.isfinite(delta) and math.isfinite(sd)) or delta == 0.0 or sd <= 0.0:
        return None if delta == 0.0 or not math.isfinite(delta) else 2
    d = abs(delta) / sd

    def ok(n: int) -> bool:
        df = 2 * n - 2
        crit = stats.t.ppf(1.0 - alpha / 2.0, df)
        return bool(stats.nct.sf(crit, df, d * math.sqrt(n / 2.0)) >= power)

    return _smallest(ok)


def runs_paired(delta: float, sd_diff: float, alpha: float = 0.05, power: float = POWER) -> int | None:
    """Pairs (runs) for a one-sample / paired t test to detect a mean difference delta."""
    if not (math.isfinite(delta) and math.isfinite(sd_diff)) or delta == 0.0 or sd_diff <= 0.0:
        return None if delta == 0.0 or not math.isfinite(delta) else 2
    d = abs(delta) / sd_diff

    def ok(n: int) -> bool:
        crit = stats.t.ppf(1.0 - alpha / 2.0, n - 1)
        return bool(stats.nct.sf(crit, n - 1, d * math.sqrt(n)) >= power)

    return _smallest(ok)


def runs_variance_ratio(ratio: float, alpha: float = 0.05, power: float = POWER) -> int | None:
    """Runs per group for a two-sided F test of two variances to detect an SD ratio (> 1) between groups.

    The Brown-Forsythe test is somewhat less powerful than the F test on normal data, so this is a lower bound."""
    if not math.isfinite(ratio) or ratio <= 1.0:
        return None
    r2 = ratio * ratio

    def ok(n: int) -> bool:
        crit = stats.f.ppf(1.0 - alpha / 2.0, n - 1, n - 1)
        return bool(stats.f.sf(crit / r2, n - 1, n - 1) >= power)

    return _smallest(ok)


def runs_zero_events(rate: float, level: float = 0.95) -> int:
    """Runs without an event needed for the two-sided Clopper-Pearson upper bound to fall below ``rate``."""
    if not 0.0 < rate < 1.0:
        raise ValueError(f"runs_zero_events: rate must be in (0, 1), got {rate}")
    return math.ceil(math.log((1.0 - level) / 2.0) / math.log1p(-rate))


def supports_claim(need: Need) -> bool | None:
    """Whether the observed effect points the way the claim says (None: no direction, e.g. an event rate)."""
    if need.kind in (NeedKind.TWO_SAMPLE, NeedKind.PAIRED):
        return need.effect > 0.0
    if need.kind is NeedKind.VARIANCE:
        return need.effect > 1.0
    return None


def runs_needed(need: Need, power: float = POWER) -> int | None:
    """Runs per configuration to resolve a claim's smallest reported effect, whichever way it points (None: no
    number of runs does: a zero effect)."""
    if need.kind is NeedKind.TWO_SAMPLE:
        return runs_two_sample(need.effect, need.sd, need.alpha, power)
    if need.kind is NeedKind.PAIRED:
        return runs_paired(need.effect, need.sd, need.alpha, power)
    if need.kind is NeedKind.VARIANCE:  # a ratio below 1 (against the claim) is resolved like its inverse
        ratio = need.effect if need.effect >= 1.0 or need.effect <= 0.0 else 1.0 / need.effect
        return runs_variance_ratio(ratio, need.alpha, power)
    if need.kind is NeedKind.ZERO_EVENTS:
        return runs_zero_events(need.effect)
    return None
