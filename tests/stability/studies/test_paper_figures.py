"""The committed figures of the paper's experiments (docs/figures/fig5-7) show what the code computes today.

``python -m scripts.paper_figures --out docs/figures`` writes, beside the figures, ``paper_figures.json``: the numbers
the legends print (RMS error and total variation of the command of every curve). This test recomputes them (no
plotting) and compares; a change of the physics, the SMC or the shipped residual that moves a legend fails it until
the figures are regenerated.
"""

from __future__ import annotations

import importlib
import json
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[3]
FIGURES = REPO / "docs" / "figures"


def _script():
    return importlib.import_module("scripts.paper_figures")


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


def test_the_default_output_is_a_new_folder_under_runs_never_docs(tmp_path, monkeypatch, capsys):
    mod = _script()
    calls = []

    def fake_fig23(out):
        calls.append(out)
        return []

    def fake_experiment(out, number, scenario, title, policies):
        path = out / f"fig{number}_{scenario}.png"
        path.write_bytes(b"png")
        return path, {label: {"rms_error_mm": 0.1, "total_variation_V": 1.0} for label in policies}

    monkeypatch.setattr(mod, "fig23", fake_fig23)
    monkeypatch.setattr(mod, "fig_experiment", fake_experiment)
    monkeypatch.chdir(tmp_path)
    assert mod.main(["--residual", str(tmp_path / "none")]) == 0
    assert mod.main(["--residual", str(tmp_path / "none")]) == 0
    first, second = calls
    assert first != second and first.parent == Path("runs") == second.parent  # two runs, two new folders
    assert first.name.startswith("paper-figures-") and (tmp_path / first / "paper_figures.json").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["runs"]  # nothing else written, no docs/ made
