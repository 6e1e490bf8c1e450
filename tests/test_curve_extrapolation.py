"""The learning-curve extrapolation (benchmarks.curve_extrapolation): exact on curves of
the fitted shapes, honest where there is no trend, clear errors on bad input."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from benchmarks import curve_extrapolation as ce


def _write(path, steps, success, dist, ori=None):
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["env_steps", "success_rate", "final_distance_m", "final_orientation_rad"])
        for i, s in enumerate(steps):
            w.writerow([s, success[i], dist[i], "" if ori is None else ori[i]])
    return path


def test_exponential_errors_and_linear_success_cross_where_they_should(tmp_path, capsys):
    steps = np.arange(0, 600_000, 100_000)
    dist = 0.2 * np.exp(-steps / 200_000)  # 1 cm at 200k * ln(20), past the last point
    ori = 1.0 * np.exp(-steps / 300_000)
    success = np.clip((steps - 200_000) / 1_000_000, 0, None)  # 0.8 at 1M
    path = _write(tmp_path / "eval.csv", steps, success, dist, ori)
    found = {c.name: c for c in ce.crossings(ce.read_curve(path), ce.Args(tail=4))}
    assert found["position_m"].crossing_steps == pytest.approx(200_000 * math.log(20), rel=1e-6)
    three_deg = math.radians(3.0)
    assert found["orientation_rad"].crossing_steps == pytest.approx(-300_000 * math.log(three_deg))
    assert found["success"].crossing_steps == pytest.approx(1_000_000, rel=1e-6)
    assert ce.main(["--eval-csv", str(path), "--tail", "4", "--png", str(tmp_path / "c.png")]) == 0
    assert "crosses at" in capsys.readouterr().out and (tmp_path / "c.png").stat().st_size > 0


def test_no_trend_is_said_not_invented(tmp_path):
    steps = np.arange(0, 500_000, 100_000)
    flat = _write(tmp_path / "flat.csv", steps, np.zeros(5), np.full(5, 0.05))
    found = {c.name: c for c in ce.crossings(ce.read_curve(flat), ce.Args(tail=3))}
    assert found["success"].crossing_steps is None and "no success" in found["success"].why
    assert found["position_m"].crossing_steps is None and "not fall" in found["position_m"].why
    assert "orientation_rad" not in found  # the curve has no orientation


def test_bad_input_is_refused(tmp_path):
    with pytest.raises(SystemExit, match="no such file"):
        ce.main(["--eval-csv", str(tmp_path / "missing.csv")])
    empty = tmp_path / "empty.csv"
    empty.write_text("a,b\n")
    with pytest.raises(SystemExit, match="no eval rows"):
        ce.main(["--eval-csv", str(empty)])
    path = _write(tmp_path / "e.csv", [0, 1], [0, 0], [0.1, 0.05])
    with pytest.raises(SystemExit, match="tail"):
        ce.main(["--eval-csv", str(path), "--tail", "1"])
