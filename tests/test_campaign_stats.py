"""The campaign's statistics: intervals, tests and run counts against known cases, and the same report twice."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy import stats
from test_campaign import _write as _mission_file

from flycam_sitl.apps.campaign import inference as inf
from flycam_sitl.apps.campaign import power
from flycam_sitl.apps.campaign.claims import ConfigSamples, Need, NeedKind, Verdict, decide, slot_groups
from flycam_sitl.apps.cli import main


def test_t_interval_and_clopper_pearson_match_closed_forms() -> None:
    iv = inf.t_interval([1.0, 2.0, 3.0, 4.0, 5.0, math.nan])
    half = stats.t.ppf(0.975, 4) * math.sqrt(2.5) / math.sqrt(5)
    assert iv is not None and iv.lo == pytest.approx(3.0 - half) and iv.hi == pytest.approx(3.0 + half)
    assert inf.t_interval([7.0]) is None and inf.t_interval([2.0, 2.0, 2.0]) == inf.Interval(2.0, 2.0)
    zero = inf.clopper_pearson(0, 800)
    assert zero.lo == 0.0 and zero.hi == pytest.approx(1.0 - 0.025 ** (1.0 / 800), rel=1e-9)
    assert zero.hi == pytest.approx(0.004600, abs=1e-6)
    assert inf.clopper_pearson(800, 800).lo == pytest.approx(0.025 ** (1.0 / 800), rel=1e-9)
    half_k = inf.clopper_pearson(5, 10)
    assert half_k.lo == pytest.approx(1.0 - half_k.hi) and half_k.lo == pytest.approx(0.187086, abs=1e-5)
    with pytest.raises(ValueError):
        inf.clopper_pearson(3, 2)


def test_holm_adjustment() -> None:
    assert inf.holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert inf.holm([0.5, 0.9]) == pytest.approx([1.0, 1.0])
    assert inf.holm([0.001]) == pytest.approx([0.001])


def test_cluster_bootstrap_is_seeded_and_wider_than_pretending_cameras_independent() -> None:
    rng = np.random.default_rng(1)
    run_effect = rng.normal(0.0, 1.0, (100, 1))  # the cameras of one run share their run's draw
    x = 10.0 + run_effect + rng.normal(0.0, 0.2, (100, 8))
    x[0, 3] = math.nan  # a camera that never arrived is left out
    a = inf.cluster_bootstrap_interval(x, seed=7)
    assert a is not None and a == inf.cluster_bootstrap_interval(x, seed=7)
    assert a != inf.cluster_bootstrap_interval(x, seed=8)
    assert a.lo < float(np.nanmean(x)) < a.hi and a.lo < 10.0 < a.hi
    naive = inf.t_interval(x)
    assert naive is not None and (a.hi - a.lo) > 2.0 * (naive.hi - naive.lo)
    # one value per run: the bootstrap agrees with the t interval
    b, t = inf.cluster_bootstrap_interval(x[:, :1], seed=7), inf.t_interval(x[:, 0])
    assert b is not None and t is not None and b.lo == pytest.approx(t.lo, abs=0.08) and b.hi == pytest.approx(
        t.hi, abs=0.08)
    assert inf.cluster_bootstrap_interval(np.full((5, 3), 4.0), seed=0) == inf.Interval(4.0, 4.0)


def _groups(means: dict[int, float], sds: dict[int, float], n: int = 100, seed: int = 3) -> dict[int, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {k: rng.normal(means[k], sds[k], n) for k in means}


def test_trend_finds_a_planted_growth_and_not_a_missing_one() -> None:
    grow = inf.trend_test(_groups({6: 9.0, 8: 9.7, 10: 10.4, 12: 11.1}, dict.fromkeys((6, 8, 10, 12), 1.0)))
    assert grow.rho > 0.4 and grow.p_value < 1e-10
    assert [(p.a, p.b) for p in grow.pairs] == [("6", "8"), ("8", "10"), ("10", "12")]
    assert all(p.p_holm < 0.05 and p.p_holm >= p.p_value and 0.3 < p.effect < 1.2 for p in grow.pairs)
    flat = inf.trend_test(_groups(dict.fromkeys((6, 8, 10, 12), 9.0), dict.fromkeys((6, 8, 10, 12), 1.0)))
    assert abs(flat.rho) < 0.1 and flat.p_value > 0.05 and all(p.p_holm > 0.05 for p in flat.pairs)


def test_spread_tests_find_a_planted_wide_group() -> None:
    wide = _groups(dict.fromkeys((6, 8, 10, 12), 9.0), {6: 1.0, 8: 1.0, 10: 1.0, 12: 2.0})
    t = inf.spread_test({str(k): v for k, v in wide.items()})
    assert t.p_value < 1e-6 and t.widest == "12" and 1.6 < t.sd_ratio < 2.6
    same = inf.spread_test({str(k): v for k, v in _groups(dict.fromkeys((6, 8), 9.0), {6: 1.0, 8: 1.0}).items()})
    assert same.p_value > 0.05
    rng = np.random.default_rng(5)
    runs = {str(n): rng.normal(0.0, 2.0 if n == 12 else 1.0, (100, 1)) + rng.normal(0.0, 0.1, (100, n))
            for n in (6, 12)}
    c = inf.clustered_spread_test(runs)
    assert c.p_value < 1e-6 and c.widest == "12"
    runs["12"] = rng.normal(0.0, 1.0, (100, 1)) + rng.normal(0.0, 0.1, (100, 12))
    assert inf.clustered_spread_test(runs).p_value > 0.05


def test_group_and_paired_tests() -> None:
    rng = np.random.default_rng(11)
    g = inf.group_test({"front": rng.normal(12.0, 1.0, 100), "side": rng.normal(11.0, 1.0, 100),
                        "rear": rng.normal(11.0, 1.0, 100)})
    post = {(p.a, p.b): p for p in g.pairs}
    assert g.p_value < 1e-6 and 0.05 < g.epsilon_sq < 0.4
    assert post[("front", "side")].p_holm < 1e-3 and post[("front", "side")].effect < -0.3
    assert post[("side", "rear")].p_holm > 0.05
    same = inf.group_test({k: rng.normal(11.0, 1.0, 100) for k in ("front", "side", "rear")})
    assert same.p_value > 0.05
    assert inf.group_test({"a": np.ones(5), "b": np.ones(5)}).p_value == 1.0
    base = rng.normal(0.0, 2.0, 100)  # a shared per-run part: pairing removes it
    d = inf.paired_test(base + 0.5 + rng.normal(0.0, 0.5, 100), base)
    assert d.p_value < 1e-8 and 0.4 < d.mean_diff < 0.6 and d.dz > 0.6
    assert d.diff_ci is not None and d.diff_ci.lo < 0.5 < d.diff_ci.hi
    none = inf.paired_test(base + rng.normal(0.0, 0.5, 100), base)
    assert none.p_value > 0.05 and inf.paired_test(base, base).p_value == 1.0


def test_runs_needed_match_textbook_values_and_simulation() -> None:
    assert power.runs_two_sample(0.5, 1.0) == 64  # d = 0.5, alpha 0.05, power 0.8: 64 per group
    assert power.runs_paired(0.5, 1.0) == 34
    assert power.runs_two_sample(0.0, 1.0) is None and power.runs_variance_ratio(0.9) is None
    assert power.runs_two_sample(1.0, 1.0, alpha=0.05 / 3) > power.runs_two_sample(1.0, 1.0)  # type: ignore[operator]
    # an effect against the claim is resolved like the same effect for it, and flagged
    for_it, against = Need(NeedKind.TWO_SAMPLE, "x", 0.5, 1.0), Need(NeedKind.TWO_SAMPLE, "x", -0.5, 1.0)
    assert power.runs_needed(for_it) == power.runs_needed(against) == 64
    assert power.supports_claim(for_it) is True and power.supports_claim(against) is False
    wide, narrow = Need(NeedKind.VARIANCE, "x", 1.5), Need(NeedKind.VARIANCE, "x", 1.0 / 1.5)
    assert power.runs_needed(wide) == power.runs_needed(narrow) == power.runs_variance_ratio(1.5)
    assert power.supports_claim(narrow) is False and power.supports_claim(Need(NeedKind.ZERO_EVENTS, "x", 0.01)) is None
    n = power.runs_zero_events(0.001)
    assert inf.clopper_pearson(0, n).hi < 0.001 <= inf.clopper_pearson(0, n - 1).hi
    # the promised power, by simulation (seeded)
    rng = np.random.default_rng(0)
    n2 = power.runs_two_sample(0.6, 1.0)
    assert n2 is not None
    hits = [stats.ttest_ind(rng.normal(0.6, 1.0, n2), rng.normal(0.0, 1.0, n2)).pvalue < 0.05 for _ in range(1500)]
    assert 0.76 < float(np.mean(hits)) < 0.86
    nv = power.runs_variance_ratio(1.5)
    assert nv is not None
    fh = [stats.levene(rng.normal(0, 1.5, nv), rng.normal(0, 1.0, nv), center="mean").pvalue < 0.05
          for _ in range(600)]
    assert 0.7 < float(np.mean(fh)) < 0.9


def test_slot_groups() -> None:
    assert slot_groups(6) == {"front": [0], "side": [1, 2, 4, 5], "rear": [3]}
    assert slot_groups(8) == {"front": [0], "side": [2, 6], "rear": [4]}
    assert slot_groups(10)["side"] == [2, 3, 7, 8] and slot_groups(12) == {"front": [0], "side": [3, 9],
                                                                           "rear": [6]}


def _config(n: int, kind: str, rng: np.random.Generator, shift: float, collisions: int = 0) -> ConfigSamples:
    run = rng.normal(0.0, 1.0, (100, 1))
    cam = 9.0 + shift + run + rng.normal(0.0, 0.5, (100, n))
    cam[:, 0] += 1.0  # front camera slower
    views = np.full((100, n), 1.5) + rng.normal(0.0, 0.3, (100, n))
    views[:, slot_groups(n)["side"]] += 0.6  # side cameras see more
    return ConfigSamples(f"fc{n}_{kind}", kind, n, cam, cam.max(axis=1), cam - 2.0, views, collisions, 100)


def _by_key(claims: list[Any]) -> dict[tuple[str, str], Any]:
    return {(c.key, c.config): c for c in claims}


def test_decide_on_planted_claims() -> None:
    rng = np.random.default_rng(4)
    configs = [_config(n, k, rng, 0.4 * (n - 6)) for n in (6, 8, 10, 12) for k in ("straight", "sinusoid")]
    got = _by_key(decide(configs))
    assert got[("time_grows_with_n", "straight")].verdict is Verdict.HOLDS
    assert got[("sinusoid_time_grows_with_n", "sinusoid")].verdict is Verdict.HOLDS
    assert got[("spread_widest_at_max_n", "straight")].verdict is Verdict.NOT_SHOWN
    assert got[("front_cameras_slower", "fc12_straight")].verdict is Verdict.HOLDS
    assert got[("side_views_best", "fc8_sinusoid")].verdict is Verdict.HOLDS
    coll = got[("no_collisions", "all")]
    assert coll.verdict is Verdict.HOLDS and coll.effect == pytest.approx(1.0 - 0.025 ** (1.0 / 800))
    assert got[("formation_reached", "straight")].verdict is Verdict.HOLDS
    flat = _by_key(decide([_config(n, "straight", rng, 0.0, collisions=1) for n in (6, 12)]))
    assert flat[("time_grows_with_n", "straight")].verdict is Verdict.NOT_SHOWN
    assert flat[("no_collisions", "all")].verdict is Verdict.REVERSED
    assert "2 runs with a collision in 200" in flat[("no_collisions", "all")].detail


WALL_CLOCK = ("wall_s", "vehicle_steps_per_s", "workers", "chunk_runs")  # how it ran, not what


def _without_wall_clock(summary: dict[str, Any]) -> dict[str, Any]:
    out = {k: v for k, v in summary.items() if k not in WALL_CLOCK}
    out["configs"] = [{k: v for k, v in c.items() if k not in WALL_CLOCK} for c in summary["configs"]]
    return out


@pytest.mark.slow
def test_the_same_campaign_gives_the_same_report(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    files = [str(_mission_file(tmp_path, n, 13.0)) for n in ("fc6_straight", "fc8_straight")]
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["campaign", *files, "--runs", "4", "--out", str(a), "--quiet"]) == 0
    assert main(["campaign", *files, "--runs", "4", "--chunk-runs", "3", "--workers", "2", "--out", str(b),
                 "--quiet"]) == 0
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    assert _without_wall_clock(sa) == _without_wall_clock(sb)
    keys = {c["key"] for c in sa["claims"]}
    assert {"time_grows_with_n", "spread_widest_at_max_n", "front_cameras_slower", "no_collisions"} <= keys
    c6 = sa["configs"][0]
    st = c6["stabilization_time_s"]
    assert st["ci95"][0] < st["mean"] < st["ci95"][1] and st["ci_method"].startswith("bootstrap")
    ft = c6["formation_time_s"]
    assert ft["ci_method"] == "t" and ft["ci95"][0] <= ft["mean"] <= ft["ci95"][1]
    assert len(c6["ci95"]["vertices_in_view_per_camera"]) == 6
    assert c6["collision_run_rate_ci95"] == pytest.approx([0.0, 1.0 - 0.025 ** 0.25])
    verdicts = (a / "report.md").read_text().split("## Claims")[1]
    assert verdicts == (b / "report.md").read_text().split("## Claims")[1] and "Brown-Forsythe" in verdicts
    capsys.readouterr()
    assert main(["report", str(a), "--power"]) == 0
    out = capsys.readouterr().out
    assert "runs needed" in out and "no collisions" in out
    sp = json.loads((a / "summary.json").read_text())
    assert _without_wall_clock({**sp, "power": None}) == _without_wall_clock({**sa, "power": None})
    rows = {r["key"]: r for r in sp["power"]}
    assert rows["no_collisions"]["runs_needed"] == power.runs_zero_events(0.001)
    assert rows["no_collisions"]["pooled_over_configs"] and rows["no_collisions"]["suffices"] is False
    assert "Runs needed per claim" in (a / "report.md").read_text()
