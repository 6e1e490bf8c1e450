"""The seed sweep (benchmarks.seed_sweep): rliable's aggregates of a runs x users
matrix, and a tiny sweep end to end (two seeds trained, evaluated on paired seeds,
reported)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from benchmarks import seed_sweep


def test_aggregate_is_the_iqm_and_mean_with_cis_that_hold_them():
    scores = np.array([[1.0, 0.9, 0.8], [1.0, 1.0, 0.6], [0.9, 0.9, 0.7]])
    agg = seed_sweep.aggregate(scores, reps=500)
    flat = np.sort(scores.ravel())
    assert agg["mean"][0] == pytest.approx(scores.mean())
    assert agg["iqm"][0] == pytest.approx(flat[2:7].mean(), abs=0.03)  # the middle half
    for point, lo, hi in agg.values():
        assert lo <= point <= hi
    same = seed_sweep.aggregate(np.full((3, 2), 0.9), reps=200)
    assert same["iqm"] == pytest.approx([0.9, 0.9, 0.9])


def test_a_tiny_sweep_trains_each_seed_and_reports(tmp_path):
    train = {"initial_steps": 150, "iterations": 0, "initial_epochs": 1, "final_epochs": 0}
    argv = [
        "--seeds", "0", "1",
        "--users", "goal_directed",
        "--episodes", "1",
        "--workers", "1",
        "--reps", "100",
        "--train-args", json.dumps(train),
        "--out", str(tmp_path),
    ]  # fmt: skip
    assert seed_sweep.main(argv) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert [r["seed"] for r in summary["runs"]] == [0, 1]
    assert summary["eval_seeds"] == [166_000, 166_000]
    runs = sorted((tmp_path / "runs").iterdir())
    assert len(runs) == 2 and all((r / "policy.pt").exists() for r in runs)
    agg = summary["aggregate"]["success_rate"]
    assert set(agg) == {"iqm", "mean", "per_user"} and "goal_directed" in agg["per_user"]
    assert "| goal_directed |" in (tmp_path / "report.md").read_text()
    again = [*argv[3:-1], str(tmp_path / "again"), "--seeds", "0", "--runs", str(runs[0])]
    assert seed_sweep.main(again) == 0  # seed 0 from the run given: nothing is trained
    assert not (tmp_path / "again" / "runs").exists()
    redone = json.loads((tmp_path / "again" / "summary.json").read_text())["runs"]
    assert redone[0]["users"] == summary["runs"][0]["users"]  # the same evaluation


def test_bad_input_is_refused(tmp_path):
    with pytest.raises(SystemExit, match="unknown user"):
        seed_sweep.main(["--users", "nobody", "--out", str(tmp_path)])
    with pytest.raises(SystemExit, match="--seeds"):
        seed_sweep.main(["--train-args", '{"seed": 3}', "--out", str(tmp_path)])


def test_a_script_recipe_trains_each_seed_with_its_script_and_evaluates_paired(
    tmp_path, monkeypatch
):
    monkeypatch.chdir(tmp_path)  # the scripts write their runs under ./runs
    train = {
        "initial_steps": 150,
        "iterations": 0,
        "initial_epochs": 1,
        "final_epochs": 0,
        "curve_episodes": 1,
        "teleop_baseline": False,
    }
    argv = [
        "--recipe", "dagger_assist",
        "--seeds", "0", "1",
        "--episodes", "1",
        "--eval-seed", "900",
        "--reps", "100",
        "--train-args", json.dumps(train),
        "--out", str(tmp_path / "sweep"),
    ]  # fmt: skip
    assert seed_sweep.main(argv) == 0
    summary = json.loads((tmp_path / "sweep" / "summary.json").read_text())
    runs = summary["runs"]
    assert [r["seed"] for r in runs] == [0, 1]
    assert all((tmp_path / r["run_dir"] / "policy.pt").exists() for r in runs)
    assert runs[0]["run_dir"] != runs[1]["run_dir"]
    for r in runs:  # the recipe's own users, the seed's own run
        assert set(r["users"]) == {"goal_directed", "laggy+noisy"}
        args = json.loads((tmp_path / r["run_dir"] / "args.json").read_text())
        assert args["seed"] == r["seed"] and args["initial_steps"] == 150
    assert summary["eval_seeds"] == [900, 900]
    assert "| laggy+noisy |" in (tmp_path / "sweep" / "report.md").read_text()


def test_a_run_swept_as_is_reports_the_wall_time_it_recorded(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    assert seed_sweep._wall(str(run)) is None  # no results.json: not known, not 0
    (run / "results.json").write_text(json.dumps({"train_wall_s": 1084.6027}))
    assert seed_sweep._wall(str(run)) == 1084.6
