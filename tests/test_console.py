"""The console for people (apps/console.py, apps/mission_run/report.py): plain lines off a terminal (searchable as
printed, never wrapped or marked up), rate-limited status, rounded figures, the summary table."""

from __future__ import annotations

import io

import numpy as np

from flycam_sitl.apps.console import Reporter, short, spread
from flycam_sitl.apps.mission_run.report import holdup_lines, mission_text, startup_text, summary_rows
from flycam_sitl.apps.mission_run.startup import Holdup, StartStatus


def test_plain_lines_off_a_terminal_and_rate_limited_status() -> None:
    out = io.StringIO()
    r = Reporter(out, every_s=3600.0)
    assert not r.live
    long = "agent2 exited with code -9 (SIGKILL) [0, 1] " + "x" * 300  # brackets are text, a long line stays one
    r.event(long)
    r.status("mission", 1.0, 20.0, "  mission t=  1.0/20 s")
    r.status("mission", 2.0, 20.0, "  mission t=  2.0/20 s")  # within every_s: not printed
    r.status("mission", 3.0, 20.0, "  mission t=  3.0/20 s", force=True)
    r.status("start-up", 1, 6, "  start-up 1/6")  # another run: its first status at once
    lines = out.getvalue().splitlines()
    assert lines == [long, "  mission t=  1.0/20 s", "  mission t=  3.0/20 s", "  start-up 1/6"]
    assert "\x1b" not in out.getvalue()  # no colour codes in a file


def test_the_summary_table_is_rounded_and_names_what_failed() -> None:
    metrics = {
        "cameras": 6, "cameras_flying": [0, 1, 3, 4, 5], "formation_reached": False,
        "time_to_formation_s": [13.373415732033303, 8.1, None, 9.25, 10.0, 11.0], "epsilon_m": 0.001,
        "final_goal_error_m": [3.2e-7, 1e-4, 0.0685, 2e-6, 1e-5, 1e-6], "min_separation_m": 2.70694978439912,
        "safety_distance_m": 1.0, "collisions": [{"pair": [2, 5]}], "mean_vertices_in_view": [5.0, 4.5, 6.25],
        "real_time_factor": 0.987654, "exit": "DEGRADED", "losses": [{"process": "agent2"}],
    }  # fmt: skip
    out = io.StringIO()
    Reporter(out).table("fly fc6_straight", summary_rows(metrics, "out/fc6"))
    text = out.getvalue()
    rows = dict(summary_rows(metrics, "out/fc6"))
    assert rows["formation reached"] == "no (5 of 6 cameras flying)"
    assert rows["time to formation"] == "8.1-13.4 s (median 10.0); never: cameras [2]"
    assert rows["final goal error"] == "max 68.5 mm (epsilon 1 mm)"
    assert rows["min separation"] == "2.71 m (collision below 1 m)" and rows["collisions"] == "1: 2-5"
    assert rows["views per camera"] == "mean 5.25, lowest 4.50" and rows["real-time factor"] == "0.99"
    assert rows["exit"] == "DEGRADED (1 process(es) lost)"
    assert text.startswith("fly fc6_straight") and "13.373415732033303" not in text and "8.1-13.4 s" in text


def test_status_and_holdup_lines() -> None:
    assert spread([-0.0001, 0.0], "m") == "0.0 m"  # no "-0.0"
    assert spread([], "s") == "" and short("a" * 10, 5) == "aa..."
    line = startup_text(3.21, 4, 48, list(range(4, 48)), np.array([0.0, 6.94]))
    assert line == ("  t=   3.2 s  start-up: 4/48 agents ready (waiting for [4, 5, 6, 7, 8, 9, 10, 11, 12, 13] and 34 "
                    "more), altitudes 0.0-6.9 m (median 3.5)")  # fmt: skip
    m = mission_text(12.345, 20.0, np.array([0.0123, 0.0041]), 2.104, None, 0.996)
    assert m == "  mission t= 12.3/20 s  goal error max 0.012 m, mean 0.008 m  min sep 2.10 m  speed x1.00"
    held = [Holdup(i, StartStatus.AIRBORNE, 7.0, 0.1, "x" * 400) for i in range(10)]
    lines = holdup_lines(15.2, held)
    assert lines[0] == "  after 15 s the start is held up by 10 camera(s):" and len(lines) == 1 + 8 + 1
    assert all(len(x) <= 164 for x in lines) and lines[1].startswith("    camera 0: airborne, not in OFFBOARD")
    assert lines[-1] == "    and 2 more: cameras [8, 9]"
