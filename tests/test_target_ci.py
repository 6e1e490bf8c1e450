"""The seed bootstrap of the benchmarks' target figures (``benchmarks.target_ci``) and
its use by the reaching and pick-up reports."""

from __future__ import annotations

import math

import numpy as np
import pytest

from benchmarks import pickup_report as P
from benchmarks import reaching_report as R
from benchmarks.target_ci import SeedResampler, attach, bootstrap_figures, format_ci


def _rows(policies, users, n_seeds, rng, first_seed=100):
    """Reaching-style rows: success rises from teleop to hindsight, times and efforts
    fall."""
    level = {"teleop": (0.7, 9.0, 6.0), "hindsight": (0.97, 5.0, 2.5), "autonomous": (1, 3.5, 2)}
    rows = []
    for p in policies:
        for u in users:
            for i in range(n_seeds):
                p_succ, t, e = level[p]
                ok = float(rng.random() < p_succ)
                rows.append(
                    {
                        "policy": p,
                        "user": u,
                        "seed": first_seed + i,
                        "success": ok,
                        "wrong_goal": 0.0,
                        "time_to_goal_s": t + rng.normal(0, 0.5) if ok else math.nan,
                        "user_effort_s": e + rng.normal(0, 0.4),
                    }
                )
    return rows


def test_resampled_counts_keep_the_number_of_seeds_and_each_strata_size():
    rows = [{"seed": s, "kind": "ab"[s % 2], "policy": "x", "v": float(s)} for s in range(10)]
    plain = SeedResampler(rows, ("policy",), ("v",)).draws(50, seed=1)
    assert plain.shape == (50, 10) and np.all(plain.sum(axis=1) == 10)
    strat = SeedResampler(rows, ("policy",), ("v",), strata="kind").draws(50, seed=1)
    assert np.all(strat[:, 0::2].sum(axis=1) == 5) and np.all(strat[:, 1::2].sum(axis=1) == 5)
    assert not np.array_equal(plain, SeedResampler(rows, ("policy",), ("v",)).draws(50, seed=2))
    counts = plain[0]
    drawn = SeedResampler(rows, ("policy",), ("v",)).drawn_rows(counts)
    assert sorted(r["seed"] for r in drawn) == sorted(np.repeat(np.arange(10), counts))
    with pytest.raises(ValueError, match="no episode rows"):
        SeedResampler([], ("policy",), ("v",))


def test_paired_cells_stay_paired_and_the_interval_brackets_the_mean():
    rng = np.random.default_rng(0)
    rows = []
    for s in range(40):
        x = float(rng.normal(5.0, 2.0))  # the seed's difficulty, shared by both cells
        rows += [{"policy": "a", "seed": s, "t": x}, {"policy": "b", "seed": s, "t": x + 1.0}]
    res = SeedResampler(rows, ("policy",), ("t",))

    def figures(counts):
        s = res.summary(counts)
        return {"diff": s["b"]["t"]["mean"] - s["a"]["t"]["mean"], "mean_a": s["a"]["t"]["mean"]}

    ci = bootstrap_figures(res, figures, resamples=300)
    assert ci["diff"] == pytest.approx((1.0, 1.0))  # paired: the seed's draw cancels
    mean_a = float(np.mean([r["t"] for r in rows if r["policy"] == "a"]))
    lo, hi = ci["mean_a"]
    assert lo < mean_a < hi and hi - lo > 0.5


def test_a_figure_never_defined_has_no_interval():
    rows = [{"policy": "a", "seed": s, "t": math.nan} for s in range(20)]  # never reached
    res = SeedResampler(rows, ("policy",), ("t",))
    ci = bootstrap_figures(res, lambda c: {"t": res.summary(c)["a"]["t"]["mean"]}, 200)
    assert all(math.isnan(v) for v in ci["t"])
    check = {"target": "t"}
    attach([check], ci, lambda c: c["target"])
    assert format_ci(check) == "-"
    assert format_ci({"ci_lo": 0.1234, "ci_hi": 0.5}) == "[0.123, 0.500]"


def test_every_reaching_target_gets_an_interval_around_its_figure():
    users = ("goal_directed", "noisy")
    rows = _rows(("autonomous", "teleop", "hindsight"), users, 30, np.random.default_rng(3))
    summary = R.summarise(rows)
    checks = R.check_targets(summary, users, ["hindsight"], limit_s=20.0)
    R.target_intervals(rows, checks, users, 20.0, resamples=300)
    assert len(checks) == 1 + 6 * len(users)
    for c in checks:
        assert c["ci_lo"] <= c["ci_hi"], c
        if c["target"] != "wrong goal <= 5 %":
            assert c["ci_lo"] <= c["value"] + 1e-12 and c["value"] <= c["ci_hi"] + 1e-12, c
    effort = next(c for c in checks if c["target"].startswith("user effort"))
    assert 0.0 < effort["ci_hi"] - effort["ci_lo"] < 0.3
    report = "\n".join(R._targets_section(checks))
    assert "| 95 % CI |" in report and format_ci(effort) in report


def test_every_pickup_target_gets_an_interval():
    rng = np.random.default_rng(4)
    rows = []
    for p, (succ, t, e) in {"teleop": (0.8, 14, 9), "hindsight": (0.97, 7, 3)}.items():
        for s in range(30):
            ok = float(rng.random() < succ)
            rows.append(
                {"policy": p, "user": "goal_directed", "seed": 500 + s, "success": ok,
                 "wrong_goal": 0.0, "time_to_success_s": t + rng.normal() if ok else math.nan,
                 "user_effort_s": e + rng.normal(), "any_knocked_over": float(rng.random() < 0.05)}
            )  # fmt: skip
    auto = [
        {"seed": 900 + i, "goal_object": kind, "success": 1.0, "any_knocked_over": 0.0,
         "time_to_success_s": 5.0 + 0.1 * (i % 7), "dropped": 0.0}
        for i, kind in enumerate(["cup", "can"] * 10)
    ]  # fmt: skip
    summary = R.summarise([{k: v for k, v in r.items()} for r in rows])
    _, auto_checks = P.auto_targets(auto)
    best, user_checks = P.user_targets(summary, ["goal_directed"], ["teleop", "hindsight"])
    knocked = np.mean([r["any_knocked_over"] for r in rows if r["policy"] == "hindsight"])
    pooled = {
        "autonomous (JacoPickUp-v0)": {"any_knocked_over": {"mean": 0.0}},
        "hindsight": {"any_knocked_over": {"mean": float(knocked)}},
    }
    checks = auto_checks + user_checks + P.knock_targets(pooled)
    P.target_intervals(auto, rows, checks, best, resamples=300)
    for c in checks:
        assert c["ci_lo"] <= c["value"] + 1e-12 <= c["ci_hi"] + 2e-12, c
    time_cut = next(c for c in checks if "time to success" in c["target"])
    assert time_cut["ci_hi"] - time_cut["ci_lo"] > 0.0
    cup = next(c for c in checks if c["target"] == "cup: median time to lift <= 8 s")
    assert 5.0 <= cup["ci_lo"] <= cup["ci_hi"] <= 5.6
