"""summary.json, the figures and report.md of a campaign directory, derived from its npz files only."""

from __future__ import annotations

import dataclasses
import json
import math
from enum import Enum
from pathlib import Path
from typing import Any

from flycam_sitl.apps.campaign import figures
from flycam_sitl.apps.campaign.claims import Claim, decide
from flycam_sitl.apps.campaign.power import runs_needed, supports_claim
from flycam_sitl.apps.campaign.stats import MissionStats, config_samples, load_stats, mission_summary
from flycam_sitl.apps.campaign.store import read_meta


def _fmt(ms: dict[str, Any], unit: str = "s") -> str:
    if ms.get("mean") is None:
        return "never"
    ci = ms.get("ci95")
    band = f" [{ci[0]:.2f}, {ci[1]:.2f}]" if ci else ""
    return f"{ms['mean']:.2f} ± {ms['std']:.2f}{band}" + (f" {unit}" if unit else "")


def _jsonable(obj: Any) -> Any:
    """Dataclasses, enums and floats as JSON values (nan and inf become null)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, Enum):
        return obj.value
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    return obj


def power_table(claims: list[Claim], runs: int, total_runs: int) -> list[dict[str, Any]]:
    """Per claim, the runs per configuration that resolve its smallest reported effect (80 % power); for the
    pooled collision claim, runs in total."""
    rows = []
    for c in claims:
        if c.need.label == "":
            continue
        n = runs_needed(c.need)
        pooled = c.config == "all"
        have = total_runs if pooled else runs
        rows.append({"key": c.key, "config": c.config, "effect": c.need.label, "test": c.need.kind.value,
                     "alpha": c.need.alpha, "runs_needed": n, "supports_claim": supports_claim(c.need),
                     "pooled_over_configs": pooled,
                     "runs": have, "suffices": None if n is None else bool(n <= have)})
    return rows


@dataclasses.dataclass(frozen=True)
class Results:
    """A campaign directory's statistics: its meta, per mission (info, stats), the summaries and the claims."""

    meta: dict[str, Any]
    entries: list[tuple[dict[str, Any], MissionStats]]
    configs: list[dict[str, Any]]
    claims: list[Claim]

    @property
    def autopilot(self) -> str:
        return str(self.meta.get("autopilot", "lee"))


def campaign_results(out: Path) -> Results:
    """Read a campaign directory's runs and decide the paper's claims on them."""
    meta = read_meta(out)
    entries: list[tuple[dict[str, Any], MissionStats]] = []
    configs = []
    samples = []
    for info in meta["missions"]:
        st = load_stats(out, info["mission"])
        entries.append((info, st))
        configs.append(mission_summary(st, info))
        samples.append(config_samples(st, info))
    return Results(meta, entries, configs, decide(samples))


def build_report(out: Path, power: bool = False, compare: list[Path] | None = None) -> dict[str, Any]:
    """(Re)compute DIR/summary.json, DIR/fig*.png and DIR/report.md; returns the summary.

    With ``power`` the summary and report also say how many runs each claim needs (``power`` key); with
    ``compare`` (other campaign directories, e.g. the same missions on other autopilots) the report gains them side
    by side (apps/campaign/compare.py; ``comparison`` key)."""
    res = campaign_results(out)
    meta, entries, configs, claims = res.meta, res.entries, res.configs, res.claims
    summary: dict[str, Any] = {
        "configs": configs,
        "claims": _jsonable(claims),
        "wall_s": meta.get("wall_s"),
        "vehicle_steps": meta.get("vehicle_steps"),
        "vehicle_steps_per_s": meta.get("vehicle_steps_per_s"),
        "physics_rate_hz": meta.get("physics_rate_hz"),
        "seed": meta.get("seed"),
        "runs": meta.get("runs"),
        "workers": meta.get("workers"),
        "scheduler": meta.get("scheduler"),
        "chunk_runs": meta.get("chunk_runs"),
        "autopilot": meta.get("autopilot", "lee"),
        "setpoint": meta.get("setpoint"),
        "accel_lead_s": meta.get("accel_lead_s"),
    }
    if power:
        summary["power"] = _jsonable(power_table(claims, min(c["runs"] for c in configs),
                                                  sum(c["runs"] for c in configs)))
    made = {
        figures.FIG3: figures.fig3_distance(entries, out / figures.FIG3),
        figures.FIG4: figures.fig4_stabilization(configs, out / figures.FIG4),
        figures.FIG5: figures.fig_views(entries, "straight", out / figures.FIG5),
        figures.FIG6: figures.fig_views(entries, "sinusoid", out / figures.FIG6),
    }
    (out / "report.md").write_text(_markdown(summary, made) + verdict_markdown(summary))
    if compare:
        from flycam_sitl.apps.campaign.compare import build_comparison

        summary["comparison"] = _jsonable(build_comparison(out, compare))
    (out / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    return summary


def _markdown(summary: dict[str, Any], made: dict[str, bool]) -> str:
    sched = f", scheduler {summary['scheduler']}" if summary.get("scheduler") else ""
    rates = summary.get("physics_rate_hz") or []
    rate_txt = ", ".join(f"{r:g}" for r in rates) if isinstance(rates, list) else str(rates)
    seeds = sorted({c.get("seed") for c in summary["configs"]}, key=str)
    vsps = summary.get("vehicle_steps_per_s")
    lines = [
        "# Campaign report",
        "",
        f"Physics at {rate_txt} Hz, seed {', '.join(map(str, seeds))}, {summary.get('runs')} runs per mission; "
        f"wall {summary.get('wall_s')} s, {(vsps or 0) / 1e6:.2f} M vehicle-steps/s "
        f"({summary.get('workers')} workers{sched}); autopilot {summary.get('autopilot')}"
        + ("" if summary.get("autopilot") == "lee" else
           f" (setpoint {summary.get('setpoint')}, acceleration lead {summary.get('accel_lead_s')} s)") + ".",
        "Readings of the paper behind these numbers: docs/science.md; comparison with its claims: "
        "docs/reproduction.md.",
        "",
        "| mission | N | runs | reached (eps) | time to eps per camera | formation time (eps) | converge tol "
        "| time to tol | min sep (m) | collisions (runs) | mean vertices in view | 2nd half |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in summary["configs"]:
        ci = c["ci95"]
        lines.append(
            f"| {c['mission']} | {c['cameras']} | {c['runs']} | {c['reached_fraction']:.2f} "
            f"| {_fmt(c['stabilization_time_s'])} | {_fmt(c['formation_time_s'])} "
            f"| {c['convergence']['tolerance_m']} m | {_fmt(c['convergence']['camera_time_s'])} "
            f"| {c['min_separation_m']:.2f} | {c['collisions']} ({c['collision_runs']}) "
            f"| {_fmt(ci['vertices_in_view_team'], '')} | {_fmt(ci['vertices_in_view_second_half_team'], '')} |"
        )
    lines += ["", "Mean ± std [95 % interval of the mean] over runs. Mean vertices in view per camera (camera 1 is in "
              "front of the target, then clockwise from above; ± half-width of the 95 % t interval):", ""]
    for c in summary["configs"]:
        cis = c["ci95"]["vertices_in_view_per_camera"]
        lines.append(f"- {c['mission']}: " + ", ".join(
            f"{v:.2f}" + ("" if ci is None else f" ±{(ci[1] - ci[0]) / 2:.2f}")
            for v, ci in zip(c["mean_vertices_in_view"], cis, strict=True)))
    captions = {
        figures.FIG3: "Fig. 3 — distance to goal over time (mean over runs, log scale; bands: 95 % t interval of the "
                      "mean where it is positive; dashed: epsilon).",
        figures.FIG4: "Fig. 4 — time to reach stability: mean, standard deviation over runs (thin) and 95 % interval "
                      "of the mean (thick; bootstrap over runs).",
        figures.FIG5: "Fig. 5 — vertices in view, straight trajectory: mean (left) and std (right) over runs.",
        figures.FIG6: "Fig. 6 — vertices in view, sinusoidal trajectory: mean (left) and std (right) over runs.",
    }
    lines.append("")
    for name, ok in made.items():
        if ok:
            lines += [f"## {captions[name]}", "", f"![{name}]({name})", ""]
        else:
            lines += [f"## {captions[name]}", "", "(no mission of that kind in this campaign)", ""]
    return "\n".join(lines) + "\n"


def _num(x: float | None, spec: str = ".3g") -> str:
    return "-" if x is None else format(x, spec)


def verdict_markdown(summary: dict[str, Any]) -> str:
    """The verdict table (and, when computed, the runs each claim needs) as markdown."""
    lines = ["## Claims of the paper, tested (alpha = 0.05)", "",
             "| claim | config | test | statistic | p | effect size | holds? | detail |",
             "|---|---|---|---|---|---|---|---|"]
    for c in summary.get("claims", []):
        p = c["p_value"]
        p_txt = "-" if p is None else f"{p:.2g}"
        lines.append(f"| {c['claim']} | {c['config']} | {c['test']} | {_num(c['statistic'])} | {p_txt} "
                     f"| {c['effect_name']} {_num(c['effect'])} | **{c['verdict']}** | {c['detail']} |")
    if "power" in summary:
        lines += ["", "## Runs needed per claim (80 % power, from the observed variance)", "",
                  "| claim | config | smallest effect | claim's way? | test (alpha) | runs needed | have | enough? |",
                  "|---|---|---|---|---|---|---|---|"]
        for r in summary["power"]:
            need = "never (zero effect)" if r["runs_needed"] is None else r["runs_needed"]
            way = {True: "yes", False: "no, against", None: "-"}[r["supports_claim"]]
            pooled = " in total" if r["pooled_over_configs"] else ""
            ok = "-" if r["suffices"] is None else "yes" if r["suffices"] else "no"
            lines.append(f"| {r['key']} | {r['config']} | {r['effect']} | {way} | {r['test']} ({r['alpha']:.3g}) "
                         f"| {need}{pooled} | {r['runs']} | {ok} |")
    return "\n".join(lines) + "\n"
