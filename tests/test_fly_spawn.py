"""Where ``fly`` stands its drones (apps/mission_run/spawn.py) and what it says when the SITL does not start."""

from __future__ import annotations

import dataclasses
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flycam_sitl.adapters.config.mission import Mission, load_mission
from flycam_sitl.adapters.config.toml_fields import ConfigError
from flycam_sitl.apps.campaign.initial import initial_poses, run_rng
from flycam_sitl.apps.mission_run.children import log_tail
from flycam_sitl.apps.mission_run.outputs import FlyExit
from flycam_sitl.apps.mission_run.runner import Runner
from flycam_sitl.apps.mission_run.spawn import check_ground_spots, closest_ground_spots, min_ground_separation
from flycam_sitl.apps.sitl.config import MIN_SPAWN_SEPARATION_M

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = sorted((ROOT / "mission").glob("*.toml"))


def _variant(tmp_path: Path, name: str, old: str, new: str) -> Path:
    text = (ROOT / "mission" / f"{name}.toml").read_text()
    assert re.search(old, text, flags=re.M), old
    text = re.sub(old, new, text, count=1, flags=re.M)
    path = tmp_path / f"{name}.toml"
    path.write_text(text.replace('"../vehicles/lee2010.toml"', f'"{ROOT / "vehicles" / "lee2010.toml"}"'))
    return path


def _old_sampler(m: Mission, run: int) -> np.ndarray:
    """The rejection sampler as it was before ground_separation_m (3-D distance only), for the reproduction."""
    rng, ini, (x0, y0) = run_rng(m.seed, m, run), m.init, m.target.start
    pts = np.zeros((m.formation.cameras, 3))
    for i in range(len(pts)):
        while True:
            p = np.array([x0 + rng.uniform(-ini.half_width_m, ini.half_width_m),
                          y0 + rng.uniform(-ini.half_width_m, ini.half_width_m),
                          -rng.uniform(ini.altitude_min_m, ini.altitude_max_m)])  # fmt: skip
            if i == 0 or np.min(np.linalg.norm(pts[:i] - p, axis=1)) >= ini.min_separation_m:
                pts[i] = p
                break
    return pts


@pytest.mark.parametrize("path", MISSIONS, ids=lambda p: p.stem)
def test_every_shipped_mission_stands_its_drones_apart_on_the_ground(path: Path) -> None:
    m = load_mission(path)
    start, _yaw = initial_poses(m, m.seed, 0)
    _i, _j, d = closest_ground_spots(start)
    assert d >= min_ground_separation(m) >= MIN_SPAWN_SEPARATION_M
    check_ground_spots(m)  # and fly accepts it


@pytest.mark.parametrize("name", ["fc6_straight", "fc12_sinusoid", "lattice48_straight"])
def test_without_ground_separation_the_draw_is_the_table_i_one(name: str) -> None:
    m = load_mission(ROOT / "mission" / f"{name}.toml")
    assert m.init.ground_separation_m == 0.0
    for run in (0, 7):
        np.testing.assert_array_equal(initial_poses(m, m.seed, run)[0], _old_sampler(m, run))


def test_ground_separation_holds_horizontally_in_every_run() -> None:
    m = load_mission(ROOT / "mission" / "lattice100_straight.toml")
    assert m.init.ground_separation_m == 2.0
    for run in range(3):
        start, _ = initial_poses(m, m.seed, run)
        assert closest_ground_spots(start)[2] >= 2.0
        d = np.linalg.norm(start[:, None] - start[None], axis=-1) + np.eye(len(start)) * 1e9
        assert d.min() >= m.init.min_separation_m
    off = dataclasses.replace(m, init=dataclasses.replace(m.init, ground_separation_m=0.0))
    assert closest_ground_spots(initial_poses(off, m.seed, 0)[0])[2] < MIN_SPAWN_SEPARATION_M  # what it fixes


def test_fly_refuses_a_mission_whose_drones_would_stand_too_close(tmp_path: Path) -> None:
    path = _variant(tmp_path, "lattice100_straight", r"^ground_separation_m = .*$", "")
    m = load_mission(path)
    said = r"init\.ground_separation_m: cameras \d+ and \d+ would stand 0\.\d\d m apart on the ground .*need >= 1 m"
    with pytest.raises(ConfigError, match=said + r".*: set it \(e\.g\. 2 m\)") as err:
        check_ground_spots(m)
    assert err.value.path == str(path)
    proc = subprocess.run([sys.executable, "-m", "flycam_sitl", "fly", str(path), "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert proc.returncode == int(FlyExit.USAGE), proc.stderr
    assert f"{path}: init.ground_separation_m: cameras" in proc.stderr and not (tmp_path / "out").exists()


def test_a_ground_separation_that_does_not_fit_is_a_mission_error(tmp_path: Path) -> None:
    path = _variant(tmp_path, "lattice100_straight", r"^ground_separation_m = 2.0", "ground_separation_m = 5.0")
    with pytest.raises(ConfigError, match=r"init\.ground_separation_m: 100 cameras 5 m apart do not fit in a 64 m"):
        load_mission(path)
    path = _variant(tmp_path, "lattice100_straight", r"^ground_separation_m = 2.0", "ground_separation_m = -1")
    with pytest.raises(ConfigError, match=r"init\.ground_separation_m"):
        load_mission(path)


def test_fly_names_the_sitl_error_when_the_fleet_does_not_start(tmp_path: Path) -> None:
    """Past fly's own check (Runner called directly), the SITL refuses the spawn points: fly's reason is the SITL's
    own error line from logs/sitl.log, not an empty string."""
    m = load_mission(_variant(tmp_path, "lattice100_straight", r"^ground_separation_m = .*$", ""))
    runner = Runner(m, tmp_path / "out", duration=1.0, progress=False, agent_hosts=2)
    metrics = runner.run()
    assert runner.exit is FlyExit.FAILED and metrics["completed"] is False
    reason = runner.reason or ""
    assert re.match(r"the SITL fleet did not start: .*spawn: vehicles \d+ and \d+ closer than 0\.5 m; see ", reason)
    assert reason.endswith(str(tmp_path / "out" / "logs" / "sitl.log"))
    assert json.loads((tmp_path / "out" / "metrics.json").read_text())["reason"] == reason


def test_log_tail_skips_blank_lines(tmp_path: Path) -> None:
    log = tmp_path / "x.log"
    log.write_text("a\n\nb\n  \nc\n")
    assert log_tail(log, 2) == "b | c" and log_tail(log, 9) == "a | b | c" and log_tail(tmp_path / "no", 2) == ""


def test_a_fleet_not_ready_in_time_says_so() -> None:
    from flycam_sitl.apps.sitl import FleetConfig, FleetProcess
    from flycam_sitl.apps.sitl.process import FleetStartError
    from flycam_sitl.testing.ports import fleet_ports

    with pytest.raises(FleetStartError, match=r"fleet did not start \(not ready within 0\.05 s\)") as err:
        cfg = FleetConfig(vehicles=1, speed=float("inf"), **fleet_ports(1).as_dict())  # never the default ports
        FleetProcess(cfg, ready_timeout=0.05).start()
    assert err.value.exit_code is None
    assert str(FleetStartError(2, 60.0, ["a", "b"])) == "fleet did not start (exited with code 2): a | b"


def test_fly_gives_the_fleet_its_startup_timeout() -> None:
    """fly's --startup-timeout bounds the SITL fleet's start too (a first start compiles numba kernels: minutes on a
    loaded machine, past a fixed 60 s), and a short one (a test's 3 s for the take-off) still leaves it 60 s."""
    from flycam_sitl.apps.mission_run.startup import FLEET_START_MIN_S, fleet_start_timeout

    assert fleet_start_timeout(600.0) == 600.0
    assert fleet_start_timeout(3.0) == FLEET_START_MIN_S == 60.0


def test_cpu_seconds_count_the_descendants() -> None:
    """fly's process_cpu_s of the SITL includes its worker processes (sitl --processes K)."""
    import time

    from flycam_sitl.apps.mission_run import children

    inner = "s = 0\nfor i in range(10**9): s += i"
    outer = f"import subprocess, sys; subprocess.run([sys.executable, '-c', {inner!r}])"
    p = subprocess.Popen([sys.executable, "-c", outer])
    try:
        kids: list[int] = []
        while not kids or (children._own_cpu_seconds(kids[0]) or 0.0) < 0.2:
            assert p.poll() is None
            time.sleep(0.05)
            kids = children._children(p.pid)
        own = children._own_cpu_seconds(p.pid) or 0.0
        assert (children.cpu_seconds(p.pid) or 0.0) >= own + 0.2
    finally:
        for k in children._children(p.pid):  # before the parent: an orphan would not be found
            os.kill(k, 9)
        p.kill()
        p.wait()
