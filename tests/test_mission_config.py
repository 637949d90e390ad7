"""Mission files: the eight Table I x trajectory files load; every kind of bad field fails with file, field, reason."""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from flycam_sitl.adapters.config.formation import FormationShape
from flycam_sitl.adapters.config.mission import (
    LAW_KEYS,
    EndAction,
    LawKey,
    RebootAction,
    law_default,
    load_mission,
)
from flycam_sitl.adapters.config.toml_fields import ConfigError
from flycam_sitl.adapters.config.world import WorldSpec
from flycam_sitl.core.formation import FormationParams

ROOT = Path(__file__).resolve().parent.parent
BASE = ROOT / "mission" / "fc6_straight.toml"


@pytest.mark.parametrize("n", [6, 8, 10, 12])
@pytest.mark.parametrize("traj", ["straight", "sinusoid"])
def test_table_one_files(n: int, traj: str) -> None:
    m = load_mission(ROOT / "mission" / f"fc{n}_{traj}.toml")
    assert m.name == f"fc{n}_{traj}"
    assert (m.formation.cameras, m.formation.radius_m, m.formation.altitude_m) == (n, 6.0, 7.0)
    assert m.target.kind == traj
    assert m.target.speed == 2.0 and m.dk == 0.04 and m.law.tau == 3.0 and m.law.rho == 8.0
    assert (m.law.a, m.law.b, m.law.c) == (4.0, 1.0, 0.6)
    assert math.isclose(m.camera.fov, math.pi / 4) and m.camera.range == 20.0
    assert m.physics_rate_hz == 500.0 and m.substeps == 20 and m.steps == 500
    assert m.airframe_path.resolve() == (ROOT / "vehicles" / "lee2010.toml").resolve()
    off = m.formation.offsets()
    np.testing.assert_allclose(np.linalg.norm(off[:, :2], axis=1), 6.0)
    np.testing.assert_allclose(off[:, 2], -7.0)
    np.testing.assert_allclose(off[0], [6.0, 0.0, -7.0])


def _variant(tmp_path: Path, old: str, new: str, name: str = "bad.toml") -> Path:
    text = BASE.read_text()
    assert re.search(old, text, flags=re.M), old
    path = tmp_path / name
    path.write_text(re.sub(old, new, text, count=1, flags=re.M))
    # keep the airframe reachable from the temporary directory
    path.write_text(path.read_text().replace('"../vehicles/lee2010.toml"', f'"{ROOT / "vehicles" / "lee2010.toml"}"'))
    return path


BAD = [
    (r"^cameras = 6", "cameras = 0", "formation.cameras", ">= 1"),
    (r"^cameras = 6", "cameras = 6.5", "formation.cameras", "integer"),
    (r"^radius_m = 6.0", "radius_m = nan", "formation.radius_m", "finite"),
    (r"^radius_m = 6.0", 'radius_m = "six"', "formation.radius_m", "number"),
    (r"^altitude_m = 7.0", "altitude_m = -7.0", "formation.altitude_m", "> 0"),
    (r"^\[init\]", "[law]\nk_g = inf\n[init]", "law.k_g", "finite"),
    (r"^\[init\]", "[law]\nd_d = -1.0\n[init]", "law.d_d", ">= 0"),
    (r"^\[init\]", "[law]\ntau_s = 0.0\n[init]", "law.tau_s", "> 0"),
    (r'^trajectory = "straight"', 'trajectory = "zigzag"', "target.trajectory", "one of"),
    (r"^size_m = .*", "size_m = [4.0, 2.0]", "target.size_m", "array of 3"),
    (r"^size_m = .*", "size_m = [4.0, -2.0, 1.5]", "target.size_m[1]", "> 0"),
    (r"^fov_deg = 45.0.*", "fov_deg = 200.0", "camera.fov_deg", "< 180"),
    (r"^range_noise_m = 0.0", "range_noise_m = -0.1", "sensing.range_noise_m", ">= 0"),
    (r"^random_yaw = true", "random_yaw = 1", "init.random_yaw", "true or false"),
    (r"^altitude_max_m = 8.0", "altitude_max_m = 5.0", "init.altitude_max_m", ">= altitude_min_m"),
    (r"^physics_rate_hz = 500.0", "physics_rate_hz = 333.0", "mission.physics_rate_hz", "whole number"),
    (r"^duration_s = 20.0", "duration_s = 20.01", "mission.duration_s", "multiple"),
    (r"^seed = 2015", "seed = -3", "mission.seed", ">= 0"),
    (r"^airframe = .*", 'airframe = "nowhere.toml"', "mission.airframe", "not found"),
    (r"^\[init\]", "[law]\nk_p = 1.0\nk_q = 2.0\n[init]", "law.k_q", "unknown field"),
    (r"^\[camera\]", "[kamera]", "kamera", "unknown field"),
    (r"^name = .*\n", "", "mission.name", "missing"),
    (r"^min_separation_m = 2.0", "min_separation_m = 9.0", "init.min_separation_m", "do not fit"),
]


@pytest.mark.parametrize(("old", "new", "field", "reason"), BAD)
def test_bad_field_names_file_field_and_reason(tmp_path: Path, old: str, new: str, field: str, reason: str) -> None:
    path = _variant(tmp_path, old, new)
    with pytest.raises(ConfigError) as info:
        load_mission(path)
    msg = str(info.value)
    assert msg.startswith(str(path)), msg
    assert info.value.field == field, msg
    assert reason in msg, msg


def test_missing_and_malformed_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="file not found"):
        load_mission(tmp_path / "none.toml")
    broken = tmp_path / "broken.toml"
    broken.write_text("[mission\nname = 1\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_mission(broken)


def test_the_law_constants_come_from_the_file(tmp_path: Path) -> None:
    m = load_mission(_variant(tmp_path, r"^\[init\]", "[law]\nk_d = 1234.5\n[init]"))
    assert m.law.k_d == 1234.5
    assert m.law.validate() == []


def _plain(v: object) -> object:
    """A loaded value as JSON would hold it (dataclasses -> dicts, tuples -> lists, paths relative to the repo)."""
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return {f.name: _plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
    if isinstance(v, Path):
        return str(v.resolve().relative_to(ROOT.resolve()))
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    return v


def test_on_reboot_is_rejoin_or_hold(tmp_path: Path) -> None:
    text = (ROOT / "mission" / "fc6_straight.toml").read_text()
    text = text.replace("[mission]\n", '[mission]\non_reboot = "hold"\n', 1)
    airframe = (ROOT / "vehicles" / "lee2010.toml").resolve()
    (tmp_path / "m.toml").write_text(text.replace("../vehicles/", str(airframe.parent) + "/"))
    assert load_mission(tmp_path / "m.toml").on_reboot is RebootAction.HOLD
    (tmp_path / "bad.toml").write_text((tmp_path / "m.toml").read_text().replace('"hold"', '"land"'))
    with pytest.raises(ConfigError, match="mission.on_reboot"):
        load_mission(tmp_path / "bad.toml")


def test_on_end_is_hold_or_land(tmp_path: Path) -> None:
    text = (ROOT / "mission" / "fc6_straight.toml").read_text()
    airframe = (ROOT / "vehicles" / "lee2010.toml").resolve()
    text = text.replace("../vehicles/", str(airframe.parent) + "/")
    (tmp_path / "m.toml").write_text(text)
    assert load_mission(tmp_path / "m.toml").on_end is EndAction.HOLD
    (tmp_path / "land.toml").write_text(text.replace("[mission]\n", '[mission]\non_end = "land"\n', 1))
    assert load_mission(tmp_path / "land.toml").on_end is EndAction.LAND
    (tmp_path / "bad.toml").write_text(text.replace("[mission]\n", '[mission]\non_end = "loiter"\n', 1))
    with pytest.raises(ConfigError, match="mission.on_end"):
        load_mission(tmp_path / "bad.toml")


def test_every_mission_file_loads_exactly_as_before_the_law_table() -> None:
    """tests/data/missions_67c09b9.json: every Mission as the hand-written loader of commit 67c09b9 read it (dumped
    from that commit's mission.py), before the [law] table and the section loaders."""
    before = json.loads((ROOT / "tests" / "data" / "missions_67c09b9.json").read_text())
    files = sorted((ROOT / "mission").glob("fc*.toml"))  # Table I's eight (the N-camera missions came later)
    assert sorted(p.stem for p in files) == sorted(before) and len(files) == 8
    for p in files:
        got = _plain(load_mission(p))
        assert isinstance(got, dict)
        params = dict(got.pop("autopilot_params"))  # type: ignore[arg-type]  # added after that commit
        ardu = dict(got.pop("ardupilot_params"))  # type: ignore[arg-type]  # added later still
        assert ardu["PSC_VELXY_P"] == 5.0 and ardu["PSC_VELXY_I"] == 5.0, p.name
        if p.stem.endswith("sinusoid"):  # the weave's tilt (docs/reproduction.md, "On PX4 and ArduCopter")
            assert params["MPC_TILTMAX_AIR"] == 60.0 and ardu["ANGLE_MAX"] == 6000.0, p.name
        assert got.pop("world") == _plain(WorldSpec())  # no [world]: the perfect world
        assert got.pop("on_reboot") == RebootAction.REJOIN  # added after that commit: the default
        assert got.pop("on_end") == EndAction.HOLD  # added after that commit: the default
        init = got["init"]
        assert isinstance(init, dict)
        assert init.pop("ground_separation_m") == 0.0  # added after that commit: off, the Table I draw
        formation = got["formation"]
        assert isinstance(formation, dict)
        # the lattice fields came later: a Table I ring has their defaults
        assert {k: formation.pop(k) for k in ("shape", "spacing_m", "columns", "layers", "layer_spacing_m")} == {
            "shape": FormationShape.RING, "spacing_m": 0.0, "columns": 0, "layers": 1, "layer_spacing_m": 0.0}
        assert got == before[p.stem], p.name
        assert params["MPC_XY_P"] == 2.0 and params["MPC_XY_VEL_P_ACC"] == 5.0, p.name


def test_ardupilot_params_are_their_own_table(tmp_path: Path) -> None:
    m = load_mission(_variant(tmp_path, r"^\[ardupilot_params\]\n(.*\n)*", "[ardupilot_params]\nPSC_POSXY_P = 1.5\n"))
    assert m.ardupilot_params == (("PSC_POSXY_P", 1.5),)
    assert dict(m.autopilot_params)["MPC_XY_P"] == 2.0  # PX4's stay apart
    with pytest.raises(ConfigError, match=r"ardupilot_params\.psc: not a MAVLink parameter name"):
        load_mission(_variant(tmp_path, r"^\[ardupilot_params\]", "[ardupilot_params]\npsc = 1.0"))


def test_autopilot_params_are_read_as_names_and_numbers(tmp_path: Path) -> None:
    m = load_mission(_variant(tmp_path, r"^\[autopilot_params\]\n(.*\n)*", "[autopilot_params]\nMPC_XY_VEL_MAX = 4\n"))
    assert m.autopilot_params == (("MPC_XY_VEL_MAX", 4.0),)
    with pytest.raises(ConfigError, match=r"autopilot_params\.mpc_xy_p: not a MAVLink parameter name"):
        load_mission(_variant(tmp_path, r"^\[autopilot_params\]", "[autopilot_params]\nmpc_xy_p = 1.0"))
    with pytest.raises(ConfigError, match=r"autopilot_params\.MPC_Z_P"):
        load_mission(_variant(tmp_path, r"^MPC_Z_P = 1.5", 'MPC_Z_P = "fast"'))


def test_the_law_table_covers_every_formation_parameter_once() -> None:
    fields = {f.name for f in dataclasses.fields(FormationParams)}
    mapped = [k.field for k in LAW_KEYS]
    assert len(mapped) == len(set(mapped)) and set(mapped) == fields - {"rho"}
    assert len({k.key for k in LAW_KEYS}) == len(LAW_KEYS)
    # the defaults are FormationParams' own: a file without [law] gets exactly FormationParams()
    assert all(law_default(k.field) == getattr(FormationParams(), k.field) for k in LAW_KEYS)
    doc = (ROOT / "docs" / "mission-format.md").read_text()
    assert all(f"`{k.key}`" in doc for k in LAW_KEYS)


@pytest.mark.parametrize("key", [k for k in LAW_KEYS])
def test_every_law_key_is_read_and_range_checked(tmp_path: Path, key: LawKey) -> None:
    good = load_mission(_variant(tmp_path, r"^\[init\]", f"[law]\n{key.key} = 0.5\n\n[init]", "good.toml"))
    assert getattr(good.law, key.field) == 0.5
    bad = -0.5 if key.ge0 else 0.0
    with pytest.raises(ConfigError) as info:
        load_mission(_variant(tmp_path, r"^\[init\]", f"[law]\n{key.key} = {bad}\n\n[init]"))
    assert info.value.field == f"law.{key.key}" and (">= 0" if key.ge0 else "> 0") in str(info.value)
