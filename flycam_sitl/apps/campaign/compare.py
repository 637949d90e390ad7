"""``flycam-sitl report DIR --compare OTHER ...``: campaigns of the same missions on different autopilots side by
side - figures 3-6 with their error bands (compare_figures.py) and the paper's claims with a column per campaign,
each claim's test rerun on that campaign's runs (holds / partly / no, with its p-value)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from flycam_sitl.apps.campaign import compare_figures
from flycam_sitl.apps.campaign.claims import Claim
from flycam_sitl.apps.campaign.report import Results, campaign_results


def _labels(results: list[Results]) -> list[str]:
    """Each campaign's autopilot; a repeated one gets its directory's name beside it."""
    names = [r.autopilot for r in results]
    return [
        n if names.count(n) == 1 else f"{n} ({r.meta.get('_dir', '?')})" for n, r in zip(names, results, strict=True)
    ]


def _cell(c: Claim | None) -> str:
    if c is None:
        return "-"
    p = "" if c.p_value is None else f", p {c.p_value:.2g}"
    return f"**{c.verdict.value}**{p}"


def claim_rows(results: list[Results]) -> list[tuple[str, str, list[Claim | None]]]:
    """(claim, config, the claim per campaign or None) in the first campaign's order, then any others."""
    order: list[tuple[str, str]] = []
    text: dict[tuple[str, str], str] = {}
    per: list[dict[tuple[str, str], Claim]] = []
    for r in results:
        d = {}
        for c in r.claims:
            key = (c.key, c.config)
            d[key] = c
            if key not in text:
                order.append(key)
                text[key] = c.claim
        per.append(d)
    return [(text[k], k[1], [d.get(k) for d in per]) for k in order]


def _time(ms: dict[str, Any]) -> str:
    return "never" if ms.get("mean") is None else f"{ms['mean']:.2f} s"


def config_rows(results: list[Results], labels: list[str]) -> list[str]:
    """Per mission, each campaign's reached fraction, time to eps (to 0.25 m on the sinusoid) and views."""
    lines = ["| mission | " + " | ".join(labels) + " |", "|---|" + "---|" * len(labels)]
    by_name = [{c["mission"]: c for c in r.configs} for r in results]
    for c0 in results[0].configs:
        cells = []
        for d in by_name:
            c = d.get(c0["mission"])
            if c is None:
                cells.append("-")
                continue
            t = c["stabilization_time_s"] if c.get("trajectory") == "straight" else c["convergence"]["camera_time_s"]
            views = c["ci95"]["vertices_in_view_second_half_team"]["mean"]
            cells.append(f"reached {c['reached_fraction']:.2f}, {_time(t)}, min sep {c['min_separation_m']:.2f} m, "
                         f"views {views:.2f}")  # fmt: skip
        lines.append(f"| {c0['mission']} | " + " | ".join(cells) + " |")
    return lines


def comparison_markdown(results: list[Results], made: dict[str, bool]) -> str:
    labels = _labels(results)
    lines = ["## Autopilots side by side", "",
             "Per mission: runs that reached epsilon, mean time to eps per camera (straight) or to 0.25 m (sinusoid), "
             "closest approach, team's mean vertices in view over 10-20 s.", "",
             *config_rows(results, labels), "",
             "The paper's claims, each test rerun on each campaign's runs (alpha = 0.05):", "",
             "| claim | config | " + " | ".join(labels) + " |", "|---|---|" + "---|" * len(labels)]  # fmt: skip
    for claim, config, cells in claim_rows(results):
        lines.append(f"| {claim} | {config} | " + " | ".join(_cell(c) for c in cells) + " |")
    lines.append("")
    for name, ok in made.items():
        if ok:
            lines += [f"![{name}]({name})", ""]
    return "\n".join(lines) + "\n"


def build_comparison(out: Path, others: list[Path]) -> dict[str, Any]:
    """Compare ``out`` with ``others``: figures into ``out``, the section appended to out/report.md; returns
    ``{"campaigns": [...], "claims": [...]}`` (also the summary's "comparison")."""
    results = []
    for d in [out, *others]:
        r = campaign_results(d)
        r.meta["_dir"] = d.name
        results.append(r)
    labels = _labels(results)
    made = compare_figures.draw([(lab, r.entries, r.configs) for lab, r in zip(labels, results, strict=True)], out)
    with open(out / "report.md", "a") as fh:
        fh.write("\n" + comparison_markdown(results, made))
    return {
        "campaigns": [
            {"label": lab, "directory": str(d), "autopilot": r.autopilot}
            for lab, d, r in zip(labels, [out, *others], results, strict=True)
        ],  # fmt: skip
        "claims": [
            {
                "claim": claim,
                "config": config,
                "verdicts": [None if c is None else {"verdict": c.verdict.value, "p_value": c.p_value} for c in cells],
            }
            for claim, config, cells in claim_rows(results)
        ],  # fmt: skip
    }
