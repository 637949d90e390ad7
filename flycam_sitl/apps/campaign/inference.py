"""Confidence intervals and hypothesis tests of campaign samples (scipy.stats): arrays in, numbers out, no I/O.

Every function drops non-finite values (a camera that never reached its goal has no time) and is deterministic:
the bootstrap draws from a generator seeded by its ``seed`` argument, so the same samples give the same interval.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats

F64 = NDArray[np.float64]
LEVEL = 0.95
ALPHA = 0.05
BOOTSTRAP_RESAMPLES = 2000


def finite(x: ArrayLike) -> F64:
    v = np.asarray(x, dtype=np.float64).ravel()
    return v[np.isfinite(v)]


@dataclass(frozen=True)
class Interval:
    lo: float
    hi: float

    def as_list(self) -> list[float]:
        return [self.lo, self.hi]


def t_interval(x: ArrayLike, level: float = LEVEL) -> Interval | None:
    """Student-t interval of the mean of independent samples; None with fewer than 2 finite values."""
    v = finite(x)
    if v.size < 2:
        return None
    m = float(v.mean())
    sem = float(v.std(ddof=1)) / math.sqrt(v.size)
    if sem == 0.0:
        return Interval(m, m)
    lo, hi = stats.t.interval(level, v.size - 1, loc=m, scale=sem)
    return Interval(float(lo), float(hi))


def cluster_bootstrap_interval(x: ArrayLike, seed: int, level: float = LEVEL) -> Interval | None:
    """Interval of the mean of all finite values of x (runs x cameras), resampling whole runs (rows).

    The cameras of one run are not independent of each other, the runs are: the run is the resampled unit
    (BCa, ``BOOTSTRAP_RESAMPLES`` resamples, generator seeded with ``seed``)."""
    a = np.asarray(x, dtype=np.float64)
    a = a.reshape(a.shape[0], -1)
    ok = np.isfinite(a)
    sums = np.where(ok, a, 0.0).sum(axis=1)
    counts = ok.sum(axis=1).astype(np.float64)
    keep = counts > 0
    sums, counts = sums[keep], counts[keep]
    if sums.size < 2:
        return None
    m = float(sums.sum() / counts.sum())
    if np.allclose(sums / counts, m, rtol=0.0, atol=1e-12):
        return Interval(m, m)

    def ratio(s: F64, c: F64, axis: int = -1) -> F64:
        return np.asarray(s.sum(axis=axis) / c.sum(axis=axis))

    res = stats.bootstrap((sums, counts), ratio, paired=True, vectorized=True, confidence_level=level,
                          n_resamples=BOOTSTRAP_RESAMPLES, method="BCa", rng=np.random.default_rng(seed))
    lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
    if not (math.isfinite(lo) and math.isfinite(hi)):  # BCa degenerates on near-constant data
        res = stats.bootstrap((sums, counts), ratio, paired=True, vectorized=True, confidence_level=level,
                              n_resamples=BOOTSTRAP_RESAMPLES, method="percentile", rng=np.random.default_rng(seed))
        lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
    return Interval(lo, hi)


def clopper_pearson(k: int, n: int, level: float = LEVEL) -> Interval:
    """Exact (Clopper-Pearson) two-sided interval of a binomial proportion k / n."""
    if n < 1 or not 0 <= k <= n:
        raise ValueError(f"clopper_pearson: need 0 <= k <= n and n >= 1, got k={k}, n={n}")
    ci = stats.binomtest(k, n).proportion_ci(confidence_level=level, method="exact")
    return Interval(float(ci.low), float(ci.high))


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm-Bonferroni adjusted p-values (step-down, monotone, capped at 1)."""
    p = np.asarray(p_values, dtype=np.float64)
    m = p.size
    order = np.argsort(p, kind="stable")
    adj = np.empty(m)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * float(p[i])))
        adj[i] = running
    return [float(v) for v in adj]


def hedges_g(a: ArrayLike, b: ArrayLike) -> float:
    """Standardised mean difference (b - a) / pooled SD with the small-sample correction."""
    x, y = finite(a), finite(b)
    na, nb = x.size, y.size
    if na < 2 or nb < 2:
        return math.nan
    sp = math.sqrt(((na - 1) * x.var(ddof=1) + (nb - 1) * y.var(ddof=1)) / (na + nb - 2))
    if sp == 0.0:
        return 0.0 if x.mean() == y.mean() else math.copysign(math.inf, y.mean() - x.mean())
    j = 1.0 - 3.0 / (4.0 * (na + nb) - 9.0)
    return float(j * (y.mean() - x.mean()) / sp)


@dataclass(frozen=True)
class PairTest:
    a: str
    b: str
    statistic: float
    p_value: float
    p_holm: float
    effect: float  # Hedges' g (Welch) or rank-biserial correlation (Mann-Whitney), positive when b > a
    diff: float  # mean(b) - mean(a)


def _pairs(groups: dict[str, F64], pairs: Sequence[tuple[str, str]], welch: bool) -> list[PairTest]:
    raw = []
    for a, b in pairs:
        x, y = groups[a], groups[b]
        if welch:
            r = stats.ttest_ind(y, x, equal_var=False)
            eff = hedges_g(x, y)
        else:
            r = stats.mannwhitneyu(y, x, alternative="two-sided")
            eff = 2.0 * float(r.statistic) / (x.size * y.size) - 1.0
        raw.append((a, b, float(r.statistic), float(r.pvalue), eff, float(y.mean() - x.mean())))
    adj = holm([r[3] for r in raw])
    return [PairTest(a, b, s, p, q, e, d) for (a, b, s, p, e, d), q in zip(raw, adj, strict=True)]


@dataclass(frozen=True)
class TrendTest:
    rho: float  # Spearman rank correlation of value with the group key (effect size)
    p_value: float
    pairs: list[PairTest]  # consecutive groups, Welch t, Holm-adjusted


def trend_test(groups: Mapping[int, ArrayLike]) -> TrendTest:
    """Does the value grow with the (ordered, numeric) key? Spearman over all samples + consecutive Welch tests."""
    keys = sorted(groups)
    data = {str(k): finite(groups[k]) for k in keys}
    xs = np.concatenate([np.full(data[str(k)].size, float(k)) for k in keys])
    ys = np.concatenate([data[str(k)] for k in keys])
    r = stats.spearmanr(xs, ys)
    pairs = _pairs(data, [(str(a), str(b)) for a, b in zip(keys[:-1], keys[1:], strict=True)], welch=True)
    return TrendTest(float(r.statistic), float(r.pvalue), pairs)


@dataclass(frozen=True)
class SpreadTest:
    statistic: float  # Brown-Forsythe W (Levene with the median)
    p_value: float
    sd: dict[str, float]  # per group standard deviation (ddof 1)
    widest: str
    sd_ratio: float  # widest SD / narrowest SD (effect size)


def _spread_result(w: float, p: float, sd: dict[str, float]) -> SpreadTest:
    widest = max(sd, key=lambda k: sd[k])
    narrow = min(sd.values())
    return SpreadTest(w, p, sd, widest, sd[widest] / narrow if narrow > 0 else math.inf)


def spread_test(groups: Mapping[str, ArrayLike]) -> SpreadTest:
    """Brown-Forsythe test of equal spread across groups of independent samples."""
    data = {k: finite(v) for k, v in groups.items()}
    r = stats.levene(*data.values(), center="median")
    return _spread_result(float(r.statistic), float(r.pvalue), {k: float(v.std(ddof=1)) for k, v in data.items()})


def clustered_spread_test(groups: Mapping[str, ArrayLike]) -> SpreadTest:
    """Brown-Forsythe for runs x cameras samples: a one-way ANOVA of each run's mean absolute deviation from its
    group's median, so that the independent unit is the run (the cameras of one run are correlated)."""
    dev, sd = {}, {}
    for k, v in groups.items():
        a = np.asarray(v, dtype=np.float64)
        a = a.reshape(a.shape[0], -1)
        med = float(np.median(finite(a)))
        ok = np.isfinite(a)
        absdev = np.where(ok, np.abs(a - med), 0.0).sum(axis=1)
        n = ok.sum(axis=1)
        dev[k] = absdev[n > 0] / n[n > 0]
        sd[k] = float(finite(a).std(ddof=1))
    r = stats.f_oneway(*dev.values())
    return _spread_result(float(r.statistic), float(r.pvalue), sd)


@dataclass(frozen=True)
class GroupTest:
    statistic: float  # Kruskal-Wallis H
    p_value: float
    epsilon_sq: float  # H / (n - 1): effect size of the rank test
    means: dict[str, float]
    pairs: list[PairTest]  # every pair, Mann-Whitney U, Holm-adjusted; effect = rank-biserial correlation


def group_test(groups: Mapping[str, ArrayLike]) -> GroupTest:
    """Kruskal-Wallis across groups, then pairwise Mann-Whitney with the Holm correction."""
    data = {k: finite(v) for k, v in groups.items()}
    if np.ptp(np.concatenate(list(data.values()))) == 0.0:
        h, p = 0.0, 1.0  # every value identical: no difference between the groups (scipy gives nan)
    else:
        r = stats.kruskal(*data.values())
        h, p = float(r.statistic), float(r.pvalue)
    n = sum(v.size for v in data.values())
    keys = list(data)
    pairs = [(keys[i], keys[j]) for i in range(len(keys)) for j in range(i + 1, len(keys))]
    return GroupTest(h, p, h / (n - 1),
                     {k: float(v.mean()) for k, v in data.items()}, _pairs(data, pairs, welch=False))


@dataclass(frozen=True)
class PairedTest:
    statistic: float  # Wilcoxon signed-rank W
    p_value: float
    mean_diff: float  # mean of a - b
    diff_ci: Interval | None  # t interval of the mean difference
    dz: float  # mean difference / SD of the differences (effect size)
    sd_diff: float


def paired_test(a: ArrayLike, b: ArrayLike) -> PairedTest:
    """Wilcoxon signed-rank test of a - b over paired samples (pairs with a non-finite member dropped)."""
    x, y = np.asarray(a, dtype=np.float64).ravel(), np.asarray(b, dtype=np.float64).ravel()
    ok = np.isfinite(x) & np.isfinite(y)
    d = x[ok] - y[ok]
    sd = float(d.std(ddof=1)) if d.size > 1 else math.nan
    if d.size == 0 or np.all(d == 0.0):
        return PairedTest(0.0, 1.0, 0.0, t_interval(d), 0.0, sd)
    r = stats.wilcoxon(d)
    dz = float(d.mean()) / sd if sd > 0 else math.copysign(math.inf, float(d.mean()))
    return PairedTest(float(r.statistic), float(r.pvalue), float(d.mean()), t_interval(d), dz, sd)


def t_band(mean: ArrayLike, std: ArrayLike, n: int, level: float = LEVEL) -> tuple[F64, F64]:
    """Pointwise t interval of a mean series from its mean, population std (ddof 0) and sample count."""
    m, s = np.asarray(mean, dtype=np.float64), np.asarray(std, dtype=np.float64)
    if n < 2:
        return m.copy(), m.copy()
    half = float(stats.t.ppf(0.5 + level / 2.0, n - 1)) * s / math.sqrt(n - 1)
    return m - half, m + half
