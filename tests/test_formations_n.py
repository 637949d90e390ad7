"""Formations beyond Table I: rings and lattices of N cameras (mission loader) flown by the campaign kernel."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from flycam_sitl.adapters.config.formation import FormationShape
from flycam_sitl.adapters.config.mission import load_mission
from flycam_sitl.adapters.config.toml_fields import ConfigError
from flycam_sitl.apps.campaign.engine import simulate
from flycam_sitl.core.formation_shapes import lattice_offsets, min_slot_distance

ROOT = Path(__file__).resolve().parents[1]
LATTICE = ROOT / "mission" / "lattice48_straight.toml"


def test_lattice_slots() -> None:
    off = lattice_offsets(12, columns=3, spacing=4.0, altitude=7.0, layers=2, layer_spacing=3.0)
    assert off.shape == (12, 3)
    np.testing.assert_allclose(off[0], [2.0, -4.0, -7.0])  # front row (north), west column, lowest layer first
    np.testing.assert_allclose(off[2], [2.0, 4.0, -7.0])
    np.testing.assert_allclose(off[3], [-2.0, -4.0, -7.0])
    np.testing.assert_allclose(off[6], [2.0, -4.0, -10.0])
    np.testing.assert_allclose(off[:, :2].mean(axis=0), [0.0, 0.0])  # centred over the target
    assert min_slot_distance(off) == 3.0
    with pytest.raises(ValueError, match="whole rows"):
        lattice_offsets(10, columns=3, spacing=4.0, altitude=7.0)


@pytest.mark.parametrize("name, n, shape", [("ring24_straight", 24, FormationShape.RING),
                                            ("lattice48_straight", 48, FormationShape.LATTICE),
                                            ("lattice48_sinusoid", 48, FormationShape.LATTICE),
                                            ("lattice100_straight", 100, FormationShape.LATTICE)])  # fmt: skip
def test_n_camera_missions_load(name: str, n: int, shape: FormationShape) -> None:
    m = load_mission(ROOT / "mission" / f"{name}.toml")
    assert m.formation.cameras == n and m.formation.shape is shape
    off = m.formation.offsets()
    assert off.shape == (n, 3)
    assert min_slot_distance(off) > m.law.l_r  # no slot inside another's repulsion
    assert m.law == load_mission(ROOT / "mission" / "fc6_straight.toml").law  # the law unchanged


def _variant(tmp_path: Path, old: str, new: str) -> Path:
    text = LATTICE.read_text()
    assert re.search(old, text, flags=re.M), old
    path = tmp_path / "bad.toml"
    text = re.sub(old, new, text, count=1, flags=re.M)
    path.write_text(text.replace('"../vehicles/lee2010.toml"', f'"{ROOT / "vehicles" / "lee2010.toml"}"'))
    return path


@pytest.mark.parametrize("old, new, field, reason", [
    (r"^columns = 8", "columns = 5", "formation.columns", "48 cameras are not whole rows of 5 columns in 2 layer"),
    (r"^columns = 8", "columns = 8\nradius_m = 6.0", "formation.radius_m", 'only for shape = "ring"'),
    (r'^shape = "lattice"', 'shape = "ring"\nradius_m = 30.0', "formation.spacing_m", 'only for shape = "lattice"'),
    (r'^shape = "lattice"', 'shape = "cube"', "formation.shape", "one of"),
    (r"^spacing_m = 4.0", "spacing_m = 2.5", "formation.spacing_m", "slots 2.50 m apart are not farther apart "
                                                                    "than law.l_r_m"),
    (r"^layer_spacing_m = 4.0", "layer_spacing_m = 0.0", "formation.layer_spacing_m", "must be > 0 with 2 layers"),
    (r"^cameras = 48", "cameras = 1008", "formation.cameras", "<= 1000"),
    (r"^columns = 8", "", "formation.columns", "required"),
])  # fmt: skip
def test_formation_errors_name_file_and_field(tmp_path: Path, old: str, new: str, field: str, reason: str) -> None:
    with pytest.raises(ConfigError) as exc:
        load_mission(_variant(tmp_path, old, new))
    text = str(exc.value)
    assert "bad.toml" in text and field in text and reason in text, text
    assert "\n" not in text


def test_ring_slots_too_close_for_the_law(tmp_path: Path) -> None:
    path = _variant(tmp_path, r'^shape = "lattice"\n(.*\n)*?altitude_m = 7.0', 'cameras = 24\nradius_m = 6.0\n'
                    'altitude_m = 7.0')  # fmt: skip
    with pytest.raises(ConfigError, match=r"formation\.radius_m: slots 1\.57 m apart"):
        load_mission(path)


def test_48_cameras_converge_without_collision_in_the_campaign_kernel() -> None:
    m = load_mission(LATTICE)
    r = simulate(m, count=1)
    assert r.collisions.tolist() == [0]
    assert float(r.min_sep.min()) > m.collision_distance_m
    assert np.all(np.isfinite(r.settle_s))  # every camera within epsilon (1 mm) of its slot until the end
    assert float(r.final_err.max()) < m.epsilon_m
    assert float(np.nanmax(r.settle_s)) < m.duration_s - 5.0
