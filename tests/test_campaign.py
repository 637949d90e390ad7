"""The campaign engine: same core as one vehicle at a time, run prefixes, workers, Dask, files, bad input."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import numpy as np
import pytest

from flycam_sitl.adapters.config.airframe import load_airframe
from flycam_sitl.adapters.config.mission import Mission, load_mission
from flycam_sitl.apps.campaign.engine import initial_state, simulate
from flycam_sitl.apps.campaign.runner import run_campaign
from flycam_sitl.apps.campaign.store import iter_chunks
from flycam_sitl.apps.cli import main
from flycam_sitl.core.formation import Goals, Neighbours, formation_command, goal_kinematics
from flycam_sitl.core.sim import advance
from flycam_sitl.core.target import target_state

ROOT = Path(__file__).resolve().parent.parent


def _mission(name: str, duration: float) -> Mission:
    return dataclasses.replace(load_mission(ROOT / "mission" / f"{name}.toml"), duration_s=duration)


def _one_vehicle_at_a_time(m: Mission, run: int) -> np.ndarray:
    """Reference: each camera stepped alone through the core, seeing its neighbours like an agent does."""
    af = load_airframe(m.airframe_path)
    n = m.formation.cameras
    off = m.formation.offsets()
    states = [initial_state(m, af, m.seed, run, 1).take(i) for i in range(n)]
    tgt = target_state(m.target, np.arange(m.steps + 1) * m.dk)
    xs = np.empty((m.steps + 1, n, 3))
    for k in range(m.steps + 1):
        xs[k] = [s.x[0] for s in states]
        if k == m.steps:
            break
        tk = tgt.take(k)
        x_all = np.array([s.x[0] for s in states])
        v_all = np.array([s.v[0] for s in states])
        new = []
        for i, s in enumerate(states):
            others = [j for j in range(n) if j != i and np.linalg.norm(x_all[j] - x_all[i]) <= m.law.rho]
            nb = Neighbours((x_all[others] - x_all[i])[None, None], (v_all[others] - v_all[i])[None, None],
                            np.ones((1, 1, len(others)), bool))
            goals: Goals = goal_kinematics(tk, off[i:i + 1])
            cmd = formation_command(k * m.dk, s.x[None], s.v[None], s.R[None], goals, nb, tk.heading, m.law)
            new.append(advance(s, cmd.setpoint(), af, m.dt, m.substeps).state)
        states = new
    return xs


def test_campaign_batch_equals_cameras_stepped_one_at_a_time() -> None:
    m = _mission("fc6_sinusoid", 6.0)  # forming + weaving: neighbours interact
    batch = simulate(m, count=2, record_positions=True)
    assert batch.x is not None
    for run in range(2):
        ref = _one_vehicle_at_a_time(m, run)
        assert np.abs(ref[-1] - ref[0]).max() > 5.0  # they did fly
        np.testing.assert_allclose(batch.x[run], ref, rtol=0.0, atol=1e-9)


def test_two_runs_are_the_prefix_of_two_hundred() -> None:
    m = _mission("fc6_straight", 1.0)
    small = simulate(m, count=2, record_positions=True)
    big = simulate(m, count=200, record_positions=True)
    assert big.x is not None and small.x is not None
    np.testing.assert_array_equal(big.x[:2], small.x)
    np.testing.assert_array_equal(big.views[:2], small.views)
    # and a chunk starting at run 150 reproduces runs 150.. of the big batch
    tail = simulate(m, run_start=150, count=3, record_positions=True)
    assert tail.x is not None
    np.testing.assert_array_equal(big.x[150:153], tail.x)
    # different runs start differently; the same seed reproduces them bit for bit
    assert np.abs(big.x[0, 0] - big.x[1, 0]).max() > 0.1
    again = simulate(m, count=2, record_positions=True)
    assert again.x is not None
    np.testing.assert_array_equal(again.x, small.x)
    other_seed = simulate(m, seed=m.seed + 1, count=2, record_positions=True)
    assert other_seed.x is not None and np.abs(other_seed.x[:, 0] - small.x[:, 0]).max() > 0.1


def test_initial_positions_follow_the_documented_distribution() -> None:
    m = load_mission(ROOT / "mission" / "fc12_straight.toml")
    af = load_airframe(m.airframe_path)
    st = initial_state(m, af, m.seed, 0, 50)
    x = st.x.reshape(50, 12, 3)
    assert np.all(np.abs(x[..., :2]) <= m.init.half_width_m)
    assert np.all((-x[..., 2] >= m.init.altitude_min_m) & (-x[..., 2] <= m.init.altitude_max_m))
    d = np.linalg.norm(x[:, :, None] - x[:, None], axis=-1) + np.eye(12) * 1e9
    assert d.min() >= m.init.min_separation_m
    np.testing.assert_allclose(np.linalg.norm(st.v, axis=1), 0.0)
    np.testing.assert_allclose(st.rotor.sum(axis=1), af.mass * af.gravity)


def _write(tmp: Path, name: str, duration: float) -> Path:
    text = (ROOT / "mission" / f"{name}.toml").read_text()
    text = re.sub(r"^duration_s = .*$", f"duration_s = {duration}", text, flags=re.M)
    text = text.replace('"../vehicles/lee2010.toml"', f'"{ROOT / "vehicles" / "lee2010.toml"}"')
    p = tmp / f"{name}.toml"
    p.write_text(text)
    return p


def _arrays(out: Path, mission: str) -> dict[str, np.ndarray]:
    chunks = list(iter_chunks(out, mission))
    return {k: np.concatenate([c[k] for c in chunks]) for k in chunks[0]}


@pytest.mark.slow
def test_cli_campaign_writes_summary_figures_report_and_redraws(tmp_path: Path,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    files = [_write(tmp_path, "fc6_straight", 3.0), _write(tmp_path, "fc8_sinusoid", 3.0)]
    out = tmp_path / "out"
    rc = main(["campaign", *map(str, files), "--runs", "5", "--chunk-runs", "2", "--workers", "2", "--out", str(out)])
    assert rc == 0
    assert "M vehicle-steps/s" in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    assert summary["wall_s"] > 0 and summary["vehicle_steps_per_s"] > 0
    assert [c["mission"] for c in summary["configs"]] == ["fc6_straight", "fc8_sinusoid"]
    for c in summary["configs"]:
        assert c["runs"] == 5 and c["cameras"] in (6, 8)
        assert 0.0 <= c["reached_fraction"] <= 1.0 and 0.0 <= c["camera_reached_fraction"] <= 1.0
        for ms in (c["stabilization_time_s"], c["convergence"]["camera_time_s"]):
            assert ms["mean"] is None or (0.0 <= ms["mean"] <= 3.0 and ms["std"] >= 0.0)
        assert len(c["mean_vertices_in_view"]) == c["cameras"]
        assert all(0.0 <= v <= 8.0 for v in c["mean_vertices_in_view"])
        assert c["min_separation_m"] > 0 and c["collisions"] >= 0 and c["wall_s"] >= 0
    # 3 s is too short to settle within 1 mm
    assert summary["configs"][0]["reached_fraction"] == 0.0
    for fig in ("fig3_distance_to_goal.png", "fig4_stabilization.png", "fig5_views_straight.png",
                "fig6_views_sinusoid.png"):
        assert (out / fig).stat().st_size > 10_000
        assert f"]({fig})" in (out / "report.md").read_text()
    assert len(list((out / "runs" / "fc6_straight").glob("chunk_*.npz"))) == 3  # 5 runs in chunks of 2
    per_run = _arrays(out, "fc6_straight")
    assert per_run["dist"].shape == (5, 76, 6) and list(per_run["run_index"]) == [0, 1, 2, 3, 4]

    # the report is redrawn from the npz alone
    before = (out / "summary.json").read_text()
    for f in out.glob("fig*.png"):
        f.unlink()
    (out / "summary.json").unlink()
    assert main(["report", str(out)]) == 0
    assert (out / "summary.json").read_text() == before
    assert (out / "fig6_views_sinusoid.png").is_file()

    # results do not depend on the number of workers
    out1 = tmp_path / "out1"
    assert main(["campaign", str(files[0]), "--runs", "5", "--chunk-runs", "2", "--workers", "1", "--quiet",
                 "--out", str(out1)]) == 0
    a1, a2 = _arrays(out1, "fc6_straight"), per_run
    for key in a2:
        np.testing.assert_array_equal(a1[key], a2[key], err_msg=key)

    # a smaller re-run into the same directory replaces the earlier runs instead of mixing with them
    assert main(["campaign", str(files[0]), "--runs", "2", "--quiet", "--out", str(out1)]) == 0
    assert json.loads((out1 / "summary.json").read_text())["configs"][0]["runs"] == 2


def test_dask_local_cluster_gives_the_same_runs(tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    m = _mission("fc6_straight", 1.0)
    local = tmp_path / "local"
    run_campaign([m], 4, local, chunk_runs=2)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp", host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        remote = tmp_path / "dask"
        meta = run_campaign([m], 4, remote, chunk_runs=2, scheduler=cluster.scheduler_address)
    assert meta["scheduler"].startswith("tcp://127.0.0.1")
    a, b = _arrays(local, m.name), _arrays(remote, m.name)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_threads_in_one_process_give_the_same_runs(tmp_path: Path) -> None:
    """--threads 2 (the prange kernel over the batch, both cores in one process) computes what the serial kernel
    computes, to the bit: every vehicle's integration is independent of the others'."""
    m = _mission("fc8_sinusoid", 1.0)
    run_campaign([m], 6, tmp_path / "serial", chunk_runs=6)
    meta = run_campaign([m], 6, tmp_path / "threads", chunk_runs=6, threads=2)
    assert meta["threads"] == 2
    a, b = _arrays(tmp_path / "serial", m.name), _arrays(tmp_path / "threads", m.name)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_bad_mission_field_fails_before_any_work(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    good = _write(tmp_path, "fc6_straight", 2.0)
    bad = tmp_path / "bad.toml"
    bad.write_text(good.read_text() + '\n[law]\nk_g = "strong"\n')  # the shipped files keep the law's defaults
    out = tmp_path / "never"
    assert main(["campaign", str(good), str(bad), "--runs", "2", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "law.k_g" in err and "must be a number" in err
    assert not out.exists()
    with pytest.raises(SystemExit) as exc:
        main(["campaign", str(good), "--runs", "0", "--out", str(out)])
    assert exc.value.code == 2
    assert "--runs" in capsys.readouterr().err
    assert main(["report", str(tmp_path)]) == 2  # not a campaign directory


def test_sensing_noise_is_per_run_and_reproducible() -> None:
    m = _mission("fc6_straight", 2.0)
    noisy = dataclasses.replace(m, sensing=dataclasses.replace(m.sensing, range_noise_m=0.3))
    a = simulate(noisy, count=3, record_positions=True)
    b = simulate(noisy, run_start=1, count=1, record_positions=True)
    clean = simulate(m, count=3, record_positions=True)
    assert a.x is not None and b.x is not None and clean.x is not None
    np.testing.assert_array_equal(a.x[1], b.x[0])  # run 1's noise does not depend on the batch
    assert np.abs(a.x - clean.x).max() > 1e-6  # the noise reaches the repulsion
    assert np.all(np.isfinite(a.x))
