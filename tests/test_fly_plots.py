"""The fly run's Fig. 3: a legend entry per camera for Table I's teams, the largest error for bigger ones (a
48-entry legend covered the whole plot)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from flycam_sitl.apps.mission_run.metrics import Series  # noqa: E402
from flycam_sitl.apps.mission_run.plots import distance_axes  # noqa: E402


@pytest.mark.parametrize(("cameras", "labels"), [(6, 7), (12, 13), (48, 2)])
def test_distance_legend_names_cameras_only_for_small_teams(cameras: int, labels: int) -> None:
    t = np.linspace(0.0, 5.0, 20)
    err = np.exp(-t)[:, None] * np.arange(1, cameras + 1)
    fig, ax = plt.subplots()
    distance_axes(ax, Series(t, err, np.zeros((20, cameras)), np.ones(20)), "x", 1e-3)
    names = [txt.get_text() for txt in ax.get_legend().get_texts()]
    plt.close(fig)
    assert len(names) == labels and names[-1] == "epsilon = 0.001 m"
    assert len(ax.get_lines()) == cameras + 1 + (cameras > 12)  # + epsilon, + the largest for big teams
    if cameras > 12:
        assert names[0] == f"largest of the {cameras} cameras"
        np.testing.assert_allclose(ax.get_lines()[cameras].get_ydata(), err.max(axis=1))
