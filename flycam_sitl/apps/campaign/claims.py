"""The paper's Sec. IV claims, each decided by a test on the campaign's per-run samples (pure: no I/O).

The independent unit is the run (its random initial positions); samples over the cameras of one run are reduced to
one value per run before a test that assumes independence (docs/reproduction.md, "How the claims are tested").
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from flycam_sitl.apps.campaign import inference as inf
from flycam_sitl.apps.campaign.inference import ALPHA, F64


class Verdict(StrEnum):
    HOLDS = "yes"
    PARTLY = "partly"
    NOT_SHOWN = "no"  # no significant evidence for the claim
    REVERSED = "no, the opposite"  # significant evidence against it


class NeedKind(StrEnum):
    TWO_SAMPLE = "two-sample t"
    PAIRED = "paired t"
    VARIANCE = "F test of variances"
    ZERO_EVENTS = "Clopper-Pearson, zero events"
    NONE = "none"


@dataclass(frozen=True)
class Need:
    """The smallest effect a claim reports, for the power analysis (power.py)."""

    kind: NeedKind
    label: str  # what the effect is, in words
    effect: float  # mean difference (> 0: in the claim's direction), SD ratio (> 1: idem), or event rate to bound
    sd: float = math.nan  # SD of one group (two-sample) or of the differences (paired)
    alpha: float = ALPHA  # per-comparison level (Bonferroni over the claim's family)


@dataclass(frozen=True)
class ConfigSamples:
    """Per-run samples of one mission, as the claims need them."""

    mission: str
    trajectory: str
    cameras: int
    camera_time: F64  # (R, N) time to eps per camera (nan: never)
    formation_time: F64  # (R,) time to eps of the whole team
    converge_time: F64  # (R, N) time to the convergence tolerance per camera
    views_2nd: F64  # (R, N) mean vertices in view over the second half of the flight
    collision_runs: int
    runs: int


@dataclass(frozen=True)
class Claim:
    key: str
    claim: str
    config: str
    test: str
    statistic: float
    p_value: float | None
    effect_name: str
    effect: float
    verdict: Verdict
    detail: str
    need: Need


def run_mean(a: F64) -> F64:
    """Mean over the cameras of each run (runs without a finite value: nan)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.asarray(np.nanmean(a, axis=1), dtype=np.float64)


def slot_groups(n: int) -> dict[str, list[int]]:
    """0-based cameras at the front slot (0 deg), the rear slot (180 deg) and the slots nearest +-90 deg."""
    ang = np.arange(n) * 360.0 / n
    off = np.minimum(np.abs(ang - 90.0), np.abs(ang - 270.0))
    side = [int(i) for i in np.flatnonzero(off <= off.min() + 1e-9)]
    return {"front": [0], "side": side, "rear": [n // 2]}


def _by_n(configs: list[ConfigSamples], kind: str) -> list[ConfigSamples]:
    return sorted((c for c in configs if c.trajectory == kind), key=lambda c: c.cameras)


def growth_claim(key: str, what: str, samples: dict[int, F64], config: str) -> Claim:
    t = inf.trend_test(samples)
    sig = t.p_value < ALPHA
    verdict = Verdict.HOLDS if sig and t.rho > 0 else Verdict.REVERSED if sig else Verdict.NOT_SHOWN
    steps = ", ".join(f"{p.a}->{p.b}: {p.diff:+.2f} s, g {p.effect:.2f}, p_Holm {p.p_holm:.2g}" for p in t.pairs)
    small = min(t.pairs, key=lambda p: abs(p.diff))
    sd = math.sqrt(0.5 * (np.nanvar(samples[int(small.a)], ddof=1) + np.nanvar(samples[int(small.b)], ddof=1)))
    need = Need(NeedKind.TWO_SAMPLE, f"step N = {small.a} -> {small.b} ({small.diff:+.2f} s)", small.diff, sd,
                ALPHA / len(t.pairs))
    return Claim(key, f"{what} grows with N", config, "Spearman over N; consecutive Welch t, Holm", t.rho,
                 t.p_value, "Spearman rho", t.rho, verdict, f"Welch: {steps}", need)


def spread_claim(key: str, what: str, t: inf.SpreadTest, config: str, test: str) -> Claim:
    keys = sorted(t.sd, key=int)
    top = keys[-1]
    others = max(t.sd[k] for k in keys[:-1])
    verdict = Verdict.HOLDS if t.p_value < ALPHA and t.widest == top else Verdict.NOT_SHOWN
    sds = ", ".join(f"{k}: {t.sd[k]:.2f}" for k in keys)
    need = Need(NeedKind.VARIANCE, f"SD(N = {top}) / largest other SD = {t.sd[top] / others:.2f}",
                t.sd[top] / others, alpha=ALPHA / (len(keys) - 1))
    return Claim(key, f"N = {top} has the widest spread of {what}", config, test, t.statistic, t.p_value,
                 "widest / narrowest SD", t.sd_ratio, verdict, f"SD (s) per N: {sds}; widest N = {t.widest}", need)


def camera_claim(c: ConfigSamples) -> Claim:
    groups = {name: run_mean(c.camera_time[:, idx]) for name, idx in slot_groups(c.cameras).items()}
    t = inf.group_test(groups)
    post = {(p.a, p.b): p for p in t.pairs}
    longer = [post[("front", o)].p_holm < ALPHA and post[("front", o)].diff < 0 for o in ("side", "rear")]
    shorter = [post[("front", o)].p_holm < ALPHA and post[("front", o)].diff > 0 for o in ("side", "rear")]
    verdict = (Verdict.HOLDS if all(longer) else Verdict.PARTLY if any(longer)
               else Verdict.REVERSED if all(shorter) else Verdict.NOT_SHOWN)
    means = ", ".join(f"{k} {v:.2f} s" for k, v in t.means.items())
    pairs = ", ".join(f"{p.a}-{p.b}: r {p.effect:+.2f}, p_Holm {p.p_holm:.2g}" for p in t.pairs)
    fr = [post[("front", o)] for o in ("side", "rear")]
    small = min(fr, key=lambda p: abs(p.diff))
    sd = math.sqrt(0.5 * (np.nanvar(groups[small.a], ddof=1) + np.nanvar(groups[small.b], ddof=1)))
    need = Need(NeedKind.TWO_SAMPLE, f"{small.a} - {small.b} ({-small.diff:+.2f} s)", -small.diff, sd, ALPHA / 3)
    return Claim("front_cameras_slower", "front cameras take longer than side and rear ones", c.mission,
                 "Kruskal-Wallis; pairwise Mann-Whitney, Holm", t.statistic, t.p_value, "epsilon^2", t.epsilon_sq,
                 verdict, f"{means}; {pairs}", need)


def views_claim(c: ConfigSamples) -> Claim:
    g = slot_groups(c.cameras)
    side = run_mean(c.views_2nd[:, g["side"]])
    fr = run_mean(c.views_2nd[:, g["front"] + g["rear"]])
    t = inf.paired_test(side, fr)
    sig = t.p_value < ALPHA
    verdict = (Verdict.HOLDS if sig and t.mean_diff > 0 else Verdict.REVERSED if sig else Verdict.NOT_SHOWN)
    ci = "" if t.diff_ci is None else f" [{t.diff_ci.lo:+.2f}, {t.diff_ci.hi:+.2f}]"
    detail = (f"side {np.nanmean(side):.2f}, front+rear {np.nanmean(fr):.2f} vertices (10-20 s); "
              f"side - front/rear {t.mean_diff:+.2f}{ci}")
    need = Need(NeedKind.PAIRED, f"side - front/rear ({t.mean_diff:+.2f} vertices)", t.mean_diff, t.sd_diff)
    return Claim("side_views_best", "sinusoid: side cameras view the target best", c.mission,
                 "Wilcoxon signed-rank, paired by run", t.statistic, t.p_value, "Cohen's d_z", t.dz, verdict,
                 detail, need)


BOUND_RATE = 0.001  # the collision rate the power analysis asks to rule out


def collision_claim(configs: list[ConfigSamples]) -> Claim:
    k = sum(c.collision_runs for c in configs)
    n = sum(c.runs for c in configs)
    ci = inf.clopper_pearson(k, n)
    parts = []
    for kind in sorted({c.trajectory for c in configs}):
        sel = [c for c in configs if c.trajectory == kind]
        kk, nn = sum(c.collision_runs for c in sel), sum(c.runs for c in sel)
        parts.append(f"{kind} {kk} in {nn} (upper {inf.clopper_pearson(kk, nn).hi:.2%})")
    need = Need(NeedKind.ZERO_EVENTS, f"bound the collision rate below {BOUND_RATE:.1%} per run", BOUND_RATE)
    return Claim("no_collisions", "no collisions", "all", "Clopper-Pearson 95 % interval", float(k), None,
                 "upper bound of the rate per run", ci.hi, Verdict.HOLDS if k == 0 else Verdict.REVERSED,
                 f"{k} runs with a collision in {n} (rate in [{ci.lo:.2%}, {ci.hi:.2%}]); " + "; ".join(parts), need)


def reached_claim(straight: list[ConfigSamples]) -> Claim:
    k = sum(int(np.isfinite(c.formation_time).sum()) for c in straight)
    n = sum(c.runs for c in straight)
    ci = inf.clopper_pearson(k, n)
    return Claim("formation_reached", "straight line: every camera reaches eps", "straight",
                 "Clopper-Pearson 95 % interval", float(k), None, "lower bound of the fraction", ci.lo,
                 Verdict.HOLDS if k == n else Verdict.PARTLY if k > 0 else Verdict.NOT_SHOWN,
                 f"{k} of {n} runs reached the formation (fraction in [{ci.lo:.2%}, {ci.hi:.2%}])",
                 Need(NeedKind.NONE, "", math.nan))


MIN_SAMPLES = 3  # per group, for a test to be run at all


def _enough(*groups: F64) -> bool:
    return all(int(np.isfinite(g).sum()) >= MIN_SAMPLES for g in groups)


def decide(configs: list[ConfigSamples]) -> list[Claim]:
    """Every claim the campaign's configurations allow: a claim over N needs two team sizes, and every group of
    a test MIN_SAMPLES finite values (a camera that never reached eps has no time)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # constant samples: scipy warns and returns nan
        return _decide(configs)


def _decide(configs: list[ConfigSamples]) -> list[Claim]:
    out: list[Claim] = []
    straight, sinus = _by_n(configs, "straight"), _by_n(configs, "sinusoid")
    if straight:
        out.append(reached_claim(straight))
    straight = [c for c in straight if _enough(run_mean(c.camera_time), c.formation_time)]
    sinus_conv = [c for c in sinus if _enough(run_mean(c.converge_time))]
    if len(straight) >= 2:
        out.append(growth_claim("time_grows_with_n", "time to eps per camera (run mean)",
                                {c.cameras: run_mean(c.camera_time) for c in straight}, "straight"))
        out.append(growth_claim("team_time_grows_with_n", "formation time of the team",
                                {c.cameras: c.formation_time for c in straight}, "straight"))
        out.append(spread_claim("spread_widest_at_max_n", "time to eps per camera", inf.clustered_spread_test(
            {str(c.cameras): c.camera_time for c in straight}), "straight", "Brown-Forsythe, run as unit"))
        out.append(spread_claim("team_spread_widest_at_max_n", "the team's formation time", inf.spread_test(
            {str(c.cameras): c.formation_time for c in straight}), "straight", "Brown-Forsythe"))
    out += [camera_claim(c) for c in straight if _enough(*(run_mean(c.camera_time[:, i])
                                                            for i in slot_groups(c.cameras).values()))]
    if len(sinus_conv) >= 2:
        out.append(growth_claim("sinusoid_time_grows_with_n", "sinusoid: time to tolerance per camera (run mean)",
                                {c.cameras: run_mean(c.converge_time) for c in sinus_conv}, "sinusoid"))
    out += [views_claim(c) for c in sinus if c.runs >= MIN_SAMPLES]
    if configs:
        out.append(collision_claim(configs))
    return out
