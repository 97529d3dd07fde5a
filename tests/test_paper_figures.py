"""The committed figures of the paper's experiments (docs/figures/fig5-7) show what the code computes today.

``scripts/paper_figures.py --out docs/figures`` writes, beside the figures, ``paper_figures.json``: the numbers the
legends print (RMS error and total variation of the command of every curve). This test recomputes them (no
plotting) and compares; a change of the physics, the SMC or the shipped residual that moves a legend fails it until
the figures are regenerated.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
FIGURES = REPO / "docs" / "figures"


def _script():
    spec = importlib.util.spec_from_file_location("paper_figures", REPO / "scripts" / "paper_figures.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_numbers_file_covers_the_committed_figures():
    data = json.loads((FIGURES / "paper_figures.json").read_text())
    names = {f"fig{n}_{scen}" for n, scen, _ in _script().EXPERIMENTS}
    assert set(data["figures"]) == names and all((FIGURES / f"{n}.png").is_file() for n in names)
    for curves in data["figures"].values():
        assert {"SMC", "SMC + PPO residual"} <= set(curves)


def test_compare_numbers_finds_a_changed_legend():
    mod = _script()
    a = {"fig7_human-force": {"SMC": {"rms_error_mm": 0.117, "total_variation_V": 10.0}}}
    b = {"fig7_human-force": {"SMC": {"rms_error_mm": 0.160, "total_variation_V": 10.0}}}
    assert mod.compare_numbers(a, a) == []
    assert len(mod.compare_numbers(a, b)) == 1


@pytest.mark.slow
def test_the_committed_figure_numbers_are_what_the_code_computes(monkeypatch):
    monkeypatch.chdir(REPO)  # the shipped residual's path is relative to the repository root
    mod = _script()
    data = json.loads((FIGURES / "paper_figures.json").read_text())
    fresh = mod.figure_numbers(Path(data["residual"]) if data["residual"] else None)
    assert mod.compare_numbers(data["figures"], fresh) == []
