"""Calibration of the reported standard errors: the fast case of scripts/calibrate_stability.py.

Over 40 independent runs of the Lozi map (random start and frame, fixed horizon) the spread of the
estimates divided by the median reported standard error lies within 0.7-1.4, and the runs' 95 % intervals
cover the exact sum ln b and (mostly) the published lambda_1.
"""

from __future__ import annotations

import importlib
import math
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def calib():
    return importlib.import_module("scripts.calibrate_stability")


def test_lozi_standard_errors_are_calibrated(calib):
    case = calib.Case("lozi", lambda s: calib.lozi_run(s, 20_000), "Lozi, 20000 iterations", (0.4703, -1.1634), "",
                      ("lambda_1", "lambda_2"))
    out = calib.calibrate_case(case, 40)
    assert out["verdicts"] == {"chaotic": 40}
    for row in out["rows"]:
        assert 0.7 <= row["ratio"] <= 1.4, row
    # about 95 % of the intervals should cover the published value (binomial: >= 33 of 40 unless miscalibrated)
    assert out["rows"][0]["coverage"] >= 33 / 40
    res = calib.lozi_run(7, 20_000)
    assert res.sum_exponents == pytest.approx(math.log(0.5), abs=1e-9)


def test_table_goes_between_the_markers_only(calib, tmp_path):
    doc = tmp_path / "doc.md"
    doc.write_text(f"before\n{calib.BEGIN}\nold\n{calib.END}\nafter\n")
    results = [{"case": "x", "description": "a case", "n_runs": 3, "wall_per_run_median": 0.1,
                "verdicts": {"chaotic": 3},
                "rows": [{"exponent": "lambda_1", "mean": 1.0, "spread": 0.1, "median_stderr": 0.1, "ratio": 1.0,
                          "robust_ratio": 1.0, "reference": None, "coverage": math.nan}]}]
    calib.write_docs(calib.markdown(results, "cmd"), doc)
    text = doc.read_text()
    assert text.startswith("before\n") and text.endswith("after\n") and "old" not in text
    assert "| a case (3 runs) | lambda_1 |" in text and "chaotic 3 |" in text
    assert "not in this run" in text  # the loop row is labelled when the loop case is missing
    doc.write_text("no markers")
    with pytest.raises(SystemExit, match="markers"):
        calib.write_docs("x", doc)


def test_script_writes_only_where_told(calib, tmp_path):
    out = tmp_path / "sub" / "cal.json"
    assert calib.main(["logistic", "--runs", "3", "--quick", "--out", str(out)]) == 0
    assert out.exists()
    import json

    data = json.loads(out.read_text())
    row = data["results"][0]["rows"][0]
    assert row["exponent"] == "lambda_1" and np.isfinite(row["ratio"])
