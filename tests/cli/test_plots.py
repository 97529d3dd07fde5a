"""Figures show what they claim: heat-map axes carry units, the benchmark's zoom panel is never empty."""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.figure  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402


@pytest.fixture
def saved(monkeypatch):
    """The figures passed to savefig (instead of being written)."""
    figs = []
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", lambda self, *a, **k: figs.append(self))
    return figs


def test_heat_map_axes_name_their_units(saved):
    from pneutele_gym.stability.studies.sweep import StabilityMap

    m = StabilityMap("K_rb", np.array([300.0, 3000.0]), "stiffness", np.array([1200.0, 5000.0]),
                     np.zeros((2, 2)), np.ones((2, 2)), "serial", 0.0)
    m.plot("unused.png")
    ax = saved[0].axes[0]
    assert ax.get_xlabel() == "K_rb [m/s^3]" and ax.get_ylabel() == "stiffness [N/m]"


def test_benchmark_zoom_panel_shows_a_short_episode(saved):
    from baselines.benchmark import plot

    t = np.arange(0, 0.5, 0.002)  # a tiny-suite episode ends before the default 2.0-2.1 s zoom window
    tr = {"t": t, "x_m": 0.1 + 0 * t, "x_s": 0.1 + 0 * t, "e": 0 * t, "F_ext": 0 * t, "u_applied": 5 + np.sin(t)}
    plot({"smc": tr}, "tiny", Path("unused.png"))
    zoom_ax = saved[0].axes[4]
    xs = np.concatenate([line.get_xdata() for line in zoom_ax.get_lines()])
    assert xs.size > 0 and xs.min() >= 0.45 and xs.max() <= 0.5
