"""Replay pictures: trajectories.png and flight.gif from a fly directory, and one campaign run re-flown."""

from __future__ import annotations

import dataclasses
import json
import struct
from pathlib import Path

import numpy as np
import pytest

from flycam_sitl.adapters.config.mission import Mission, load_mission
from flycam_sitl.apps.campaign.engine import simulate
from flycam_sitl.apps.cli import main
from flycam_sitl.apps.replay.anim import frame_indices
from flycam_sitl.apps.replay.draw import Flight

ROOT = Path(__file__).resolve().parents[1]


def short_mission(duration: float = 3.0, name: str = "fc6_straight") -> Mission:
    return dataclasses.replace(load_mission(ROOT / "mission" / f"{name}.toml"), duration_s=duration)


def short_flight(duration: float = 3.0) -> Flight:
    m = short_mission(duration)
    c = simulate(m, count=1, record_positions=True)
    assert c.x is not None and c.att is not None
    t = np.arange(c.x.shape[1]) * m.dk
    return Flight(m, t, c.x[0], c.att[0], c.views[0].astype(np.int64), label="short")


def _png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    w, h = struct.unpack(">II", head[16:24])
    return int(w), int(h)


def test_frame_indices_decimate_to_the_frame_rate_and_cap() -> None:
    t = np.arange(501) * 0.04  # 20 s at dk
    idx = frame_indices(t, fps=10.0, max_frames=1000)
    assert len(idx) == 201 and idx[0] == 0 and idx[-1] == 500
    assert np.allclose(np.diff(t[idx]), 0.1, atol=0.021)
    assert len(frame_indices(t, fps=10.0, max_frames=50)) == 50
    assert frame_indices(t[:1]).tolist() == [0]


def test_flight_rejects_arrays_of_the_wrong_shape() -> None:
    m = short_mission()
    with pytest.raises(ValueError, match="x: expected shape"):
        Flight(m, np.zeros(3), np.zeros((3, 5, 3)), np.zeros((3, 6, 3, 3)), np.zeros((3, 6)))
    with pytest.raises(ValueError, match="no samples"):
        Flight(m, np.zeros(0), np.zeros((0, 6, 3)), np.zeros((0, 6, 3, 3)), np.zeros((0, 6)))


def test_replay_of_a_fly_directory_from_truth_npz(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = short_flight(2.0)
    np.savez_compressed(tmp_path / "truth.npz", t=f.t, x=f.x, R=f.R, views=f.views,
                        mission=str(ROOT / "mission" / "fc6_straight.toml"))  # fmt: skip
    assert main(["replay", str(tmp_path), "--fps", "5"]) == 0
    assert "replay fc6_straight" in capsys.readouterr().out
    assert _png_size(tmp_path / "trajectories.png") == (800, 900)
    from PIL import Image

    with Image.open(tmp_path / "flight.gif") as im:
        assert im.size == (560, 560)
        assert im.n_frames == len(frame_indices(f.t, 5.0))  # 2 s at 5 fps: 11 frames
        im.seek(im.n_frames - 1)
        last = np.asarray(im.convert("RGB"))
    assert last.std() > 10  # a picture, not a blank frame


def test_replay_errors_are_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(tmp_path)]) == 2
    assert "neither a fly output" in capsys.readouterr().err
    np.savez_compressed(tmp_path / "truth.npz", t=np.zeros(2), x=np.zeros((2, 6, 3)), R=np.zeros((2, 6, 3, 3)),
                        views=np.zeros((2, 6)))  # fmt: skip
    assert main(["replay", str(tmp_path)]) == 2
    assert "pass --mission FILE" in capsys.readouterr().err
    assert main(["replay", str(tmp_path), "--mission", str(ROOT / "mission" / "fc12_straight.toml")]) == 2
    assert "expected shape" in capsys.readouterr().err
    (tmp_path / "truth.npz").write_bytes(b"not a zip")
    assert main(["replay", str(tmp_path), "--mission", "x.toml"]) == 2
    assert "cannot read" in capsys.readouterr().err
    assert main(["replay", str(tmp_path), "--run", "3"]) == 2
    assert "--run needs one" in capsys.readouterr().err


@pytest.fixture(scope="module")
def campaign_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 2-run campaign of a 2 s FC-6 mission (a mission file written to tmp with an absolute airframe path)."""
    from flycam_sitl.apps.campaign.runner import run_campaign

    tmp_path = tmp_path_factory.mktemp("campaign")
    src = (ROOT / "mission" / "fc6_sinusoid.toml").read_text()
    src = src.replace("duration_s = 20.0", "duration_s = 2.0").replace('"../vehicles/', f'"{ROOT}/vehicles/')
    mfile = tmp_path / "short.toml"
    mfile.write_text(src)
    out = tmp_path / "camp"
    run_campaign([load_mission(mfile)], runs=2, out=out)
    return out


def test_campaign_run_is_reflown_from_its_seed(campaign_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = campaign_dir
    meta = json.loads((out / "campaign.json").read_text())
    name = meta["missions"][0]["mission"]
    assert main(["replay", str(out), "--mission", name, "--run", "1"]) == 0
    assert f"{name} run 1" in capsys.readouterr().out
    d = out / "replay" / f"{name}_run1"
    assert _png_size(d / "trajectories.png") == (800, 900) and (d / "flight.gif").stat().st_size > 10_000
    # the re-flown run is the campaign's run 1: same final distances to the goals as stored in the chunk
    from flycam_sitl.apps.replay.load import flight_from_campaign

    f = flight_from_campaign(out, name, 1)
    with np.load(next((out / "runs" / name).glob("chunk_*.npz"))) as z:
        stored = z["final_err"][1]
        other = z["final_err"][0]
    g = f.slots[-1]
    assert np.allclose(np.linalg.norm(f.x[-1] - g, axis=1), stored, atol=1e-6)
    assert not np.allclose(stored, other, atol=1e-3)  # and not run 0


def test_campaign_replay_bad_arguments(campaign_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = campaign_dir
    name = json.loads((out / "campaign.json").read_text())["missions"][0]["mission"]
    assert main(["replay", str(out)]) == 2
    assert "pass --mission NAME and --run K" in capsys.readouterr().err
    assert main(["replay", str(out), "--mission", "nope", "--run", "0"]) == 2
    assert f"no mission 'nope' in the campaign (missions: {name})" in capsys.readouterr().err
    assert main(["replay", str(out), "--mission", name, "--run", "2"]) == 2
    assert "has runs 0 .. 1, not 2" in capsys.readouterr().err


def test_mp4_beside_the_gif_when_imageio_ffmpeg_is_present(tmp_path: Path) -> None:
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg", reason="imageio-ffmpeg (the 'video' extra) not installed")
    from flycam_sitl.apps.replay.anim import draw_animation

    f = short_flight(2.0)
    paths = draw_animation(f, tmp_path, fps=10.0, mp4=True)
    assert [p.name for p in paths] == ["flight.gif", "flight.mp4"]
    frames, secs = imageio_ffmpeg.count_frames_and_secs(str(tmp_path / "flight.mp4"))
    assert frames == len(frame_indices(f.t, 10.0)) == 21
    assert secs == pytest.approx(2.1, abs=0.15)
