"""Smoke run of ``python -m benchmarks.reaching`` into a temporary directory."""

from __future__ import annotations

import csv
import json

from benchmarks import reaching


def test_tiny_benchmark_run(tmp_path):
    out = tmp_path / "res"
    argv = [
        "--episodes",
        "1",
        "--users",
        "goal_directed",
        "noisy",
        "--policies",
        "autonomous",
        "teleop",
        "hindsight",
        "--policy",
        "dagger_reach",
        "--max-steps",
        "40",
        "--workers",
        "1",
        "--out",
        str(out),
    ]
    reaching.main(argv)
    with open(out / "episodes.csv", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 8
    assert {r["policy"] for r in rows} >= {"learned:dagger_reach", "teleop"}
    assert {"success", "time_to_goal_s", "user_effort_s", "intent_accuracy"} <= set(rows[0])
    doc = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    stat = doc["results"]["hindsight"]["goal_directed"]["success"]
    assert set(stat) >= {"mean", "lo", "hi", "n"}
    assert doc["targets"] and "machine" in doc
    report = (out / "report.md").read_text(encoding="utf-8")
    assert "## Targets" in report and "goal_directed" in report
    for name in (
        "fig5_1_trajectory_autonomous.png",
        "fig5_6_ee_velocity_teleop.png",
        "fig5_8_step_time.png",
        "belief_alpha_hindsight_goal_directed.png",
    ):
        assert (out / name).stat().st_size > 1000
