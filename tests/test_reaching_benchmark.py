"""The reaching benchmark: arguments, policy registry, one episode, the report's
statistics and targets on a hand-made summary, the figures, and a tiny run."""

from __future__ import annotations

import csv
import json
import math
from dataclasses import replace

import gymnasium as gym
import imageio.v3 as iio
import mujoco
import numpy as np
import pytest

from benchmarks import plots, reaching
from benchmarks import reaching_report as R
from benchmarks.reaching_episode import Job, run_job
from jaco_env.users import USER_MODELS
from policies.registry import POLICIES, PolicySpec, learned_name, learned_spec
from policies.trace import episode_metrics

# -- arguments and registry -------------------------------------------------------------


def test_defaults_fill_users_policies_and_the_shipped_checkpoint():
    a = reaching.parse_args([])
    assert a.users == USER_MODELS and a.policies == tuple(POLICIES)
    assert a.policy == ("dagger_reach",)
    assert (a.quick, a.episodes, a.max_steps, a.workers, a.plots) == (False, None, 400, 0, True)
    assert a.out == "results/reaching"


def test_every_flag_of_the_command_line():
    argv = ["--quick", "--seed", "3", "--users", "noisy", "laggy", "--policies", "teleop"]
    argv += ["--max-steps", "40", "--workers", "1", "--out", "x", "--no-plots", "--no-learned"]
    a = reaching.parse_args(argv)
    assert a.quick and a.seed == 3 and a.users == ("noisy", "laggy")
    assert a.policies == ("teleop",) and a.policy == ()
    assert (a.max_steps, a.workers, a.out, a.plots) == (40, 1, "x", False)
    for argv in (["--policy", "a.pt", "--policy", "b.zip"], ["--policy", "a.pt", "b.zip"]):
        assert reaching.parse_args(argv).policy == ("a.pt", "b.zip")
    with pytest.raises(SystemExit, match="unknown policy 'nope'"):
        reaching.parse_args(["--policies", "nope"])


def test_registry():
    assert {n for n, s in POLICIES.items() if s.oracle} == {"autonomous", "thesis_teleop"}
    arbitrations = {n for n, s in POLICIES.items() if s.arbitration}
    assert arbitrations == {"fixed", "ramp", "predict_then_act", "hindsight", "cost_blend"}
    assert learned_name("runs/my_run/model.zip") == "learned:my_run"
    assert learned_name("ckpt/reach_v2.pt") == "learned:reach_v2"
    spec = learned_spec("dagger_reach")  # trained on JacoReach-v0: an oracle
    assert spec.oracle and not spec.arbitration and "oracle goal" in spec.description


class _Turn:
    """A policy without an NMPC that turns joint 1 at a constant speed."""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.array([0.3, 0, 0, 0, 0, 0, 0]), state


_KWARGS = {"user": "goal_directed", "reveal_goal": False, "max_episode_steps": 20}
_TURN = PolicySpec("turn joint 1", lambda control_dt_s: _Turn())


@pytest.fixture(scope="module")
def episode():
    """One 20-step episode of :class:`_Turn`, its trace kept."""
    return run_job(Job("turn", _TURN, 0, reaching.ENV_ID, _KWARGS, keep_trace=True))


def _with_belief(tr):
    """The trace as if an assisted policy had run it: belief, alpha, predictions and
    1 ms NMPC feedback per step."""
    T = tr.steps
    return replace(
        tr,
        belief=np.tile([0.2, 0.5, 0.3], (T, 1)),
        alpha=np.linspace(1.0, 0.3, T),
        predicted_goal=np.ones(T),
        feedback_time_s=np.full(T, 1e-3),
    )


def test_one_episode_takes_the_env_kwargs_and_its_control_period(episode):
    tr = episode.trace
    assert tr.steps == 20 and tr.ee_pos.shape == (21, 3) and tr.qpos.shape == (20, 6)
    assert tr.dt_s == pytest.approx(0.05) and tr.goals.shape == (3, 7)
    np.testing.assert_allclose(tr.action[:, 0], 0.3)
    assert episode.metrics["path_length_m"] > 0.01  # the arm moved
    assert tr.solve_time_s is None and tr.belief is None
    assert episode.metrics["timeout"] == 1.0
    assert episode.metrics["episode_time_s"] == pytest.approx(20 * tr.dt_s)
    assert run_job(Job("turn", _TURN, 0, reaching.ENV_ID, _KWARGS)).trace is None


# -- statistics, targets and report on a hand-made summary ------------------------------


def _stat(mean, median=None):
    return {"mean": mean, "lo": mean, "hi": mean, "median": mean if median is None else median}


def _cell(success, time_s, effort_s, wrong=0.0):
    return {
        "success": _stat(success),
        "time_to_goal_s": _stat(time_s),
        "user_effort_s": _stat(effort_s),
        "wrong_goal": _stat(wrong),
    }


def test_summarise_gives_a_ci_around_the_mean():
    rows = [
        {"policy": p, "user": "u", "seed": s, "success": float(s % 2), "x": s * 0.5}
        for p in ("teleop", "fixed")
        for s in range(6)
    ]
    summary = R.summarise(rows)
    assert list(summary) == ["teleop", "fixed"] and set(summary["fixed"]["u"]) == {"success", "x"}
    x = summary["fixed"]["u"]["x"]
    assert x["mean"] == pytest.approx(1.25) and x["n"] == 6
    assert x["lo"] < x["mean"] < x["hi"]


def test_targets_met_and_missed_with_the_margin():
    summary = {
        "teleop": {"u": _cell(0.5, 10.0, 8.0)},
        "fixed": {"u": _cell(1.0, 5.0, 3.0)},  # meets all six
        "ramp": {"u": _cell(0.9, 7.0, 5.0, wrong=0.1)},  # meets two
    }
    checks = {c["target"]: c for c in R.targets_for(summary, "u", "ramp", limit_s=20.0)}
    assert [c["met"] for c in checks.values()] == [True, True, False, False, False, False]
    assert checks["wrong goal <= 5 %"]["miss"] == "5.0 points over"
    assert checks["success >= 95 %"]["miss"] == "5.0 points short"
    assert checks["time to goal >= 40 % shorter"]["value"] == pytest.approx(0.3)
    assert checks["time to goal >= 40 % shorter"]["miss"] == "10.0 points short (30.0 %)"
    assert checks["user effort >= 55 % lower"]["miss"] == "17.5 points short (37.5 %)"
    assert checks["beats teleop on success"]["miss"] == ""
    assert R.best_arbitration(summary, "u", ["ramp", "fixed"]) == "fixed"
    assert R.best_arbitration(summary, "u", ["ramp"]) == "ramp"
    assert R.best_arbitration({"fixed": summary["fixed"]}, "u", ["fixed"]) is None  # no teleop


def test_time_gain_against_a_teleop_that_never_succeeds_is_censored():
    summary = {"teleop": {"u": _cell(0.0, math.nan, 8.0)}, "fixed": {"u": _cell(1.0, 5.0, 3.0)}}
    checks = R.targets_for(summary, "u", "fixed", limit_s=20.0)
    time_check = next(c for c in checks if c["target"] == "time to goal >= 40 % shorter")
    assert time_check["value"] == pytest.approx(0.75) and time_check["met"]


def test_check_targets_and_the_report():
    summary = {
        "autonomous": {"u": _cell(1.0, 3.0, 0.0), "v": _cell(1.0, 4.0, 0.0, wrong=0.0)},
        "teleop": {"u": _cell(0.5, 10.0, 8.0), "v": _cell(0.5, 10.0, 8.0)},
        "fixed": {"u": _cell(1.0, 5.0, 3.0), "v": _cell(0.9, 9.0, 7.0)},
    }
    summary["autonomous"]["v"]["time_to_goal_s"] = _stat(4.0, median=6.0)
    checks = R.check_targets(summary, ["u", "v"], ["fixed"], limit_s=20.0)
    auto = checks[0]
    assert (auto["user"], auto["target"]) == ("all", "median time to goal <= 4 s")
    assert auto["value"] == pytest.approx(4.5) and not auto["met"]
    assert auto["miss"] == "0.50 s too slow"
    assert len(checks) == 13 and {c["policy"] for c in checks[1:]} == {"fixed"}
    for pol in summary.values():
        for cell in pol.values():
            for k in R.TABLE_COLUMNS:
                cell.setdefault(k, _stat(math.nan))
    meta = {"command": "cmd", "machine": "m", "episodes": 1, "seeds": "0..0"}
    meta.update(workers=1, wall_s=1.0)
    text = R.report_markdown(summary, checks, meta, {"fixed": "half and half"}, "METHOD")
    n_met = sum(c["met"] for c in checks)
    assert f"{n_met} of 13 targets met." in text and "| fixed | half and half |" in text
    assert (
        "| all | autonomous | median time to goal <= 4 s | 4.500 | - | NO | 0.50 s too slow |"
        in text  # no interval without the episode rows (target_intervals)
    )
    assert "| u | fixed | 50 -> 100 | 10.0 -> 5.0 | 8.00 -> 3.00 | 0 -> 0 |" in text
    assert "| fixed | 100 [100, 100] | 0 [0, 0] | 5.00 [5.00, 5.00] |" in text


def test_the_safety_table_pools_every_user_of_a_policy():
    base = {"violation_steps": 0.0, "violation_ground_steps": 0.0}
    base.update(violation_joint_steps=0.0, violation_speed_steps=0.0)
    rows = [
        {"policy": "fixed", "user": "u", **base, "touched_other_object": 0.0},
        {"policy": "fixed", "user": "v", **base, "touched_other_object": 1.0},
        {"policy": "sac+filter", "user": "u", **base, "filter_intervention_share": 0.25},
        {
            "policy": "sac+filter",
            "user": "v",
            **base,
            "violation_steps": 2.0,
            "violation_speed_steps": 2.0,
            "filter_intervention_share": 0.75,
        },
    ]
    lines = R.safety_table(rows)
    assert lines[0] == "## Safety per policy (all users pooled)"
    fixed = next(x for x in lines if x.startswith("| fixed |"))
    cells = [c.strip() for c in fixed.split("|")[1:-1]]
    assert cells[1] == "2" and cells[2].startswith("0 ") and cells[6].startswith("50 ")
    assert cells[7] == "-"  # no filter
    filt = next(x for x in lines if x.startswith("| sac+filter |"))
    cells = [c.strip() for c in filt.split("|")[1:-1]]
    assert cells[2].startswith("50 ") and cells[5].startswith("1.00") and cells[7].startswith("50 ")


def test_format_stat():
    assert R.format_stat({"mean": 0.5, "lo": 0.25, "hi": 0.75}, 100.0) == "50 [25, 75]"
    assert R.format_stat({"mean": 12.34, "lo": 11.0, "hi": 13.0}, 1.0) == "12.3 [11.0, 13.0]"
    assert R.format_stat({"mean": math.nan, "lo": math.nan, "hi": math.nan}, 1.0) == "-"


# -- figures ---------------------------------------------------------------------------


def test_figures_plot_the_trace(tmp_path, episode):
    tr = _with_belief(episode.trace)
    fig = plots.fig_ee_error(tr, tmp_path / "err.png", "err")
    err = tr.ee_pos - tr.goals[tr.final_true_goal, :3]
    x_line = fig.axes[0].lines[0]
    np.testing.assert_allclose(x_line.get_xdata(), np.arange(21) * tr.dt_s)
    np.testing.assert_allclose(x_line.get_ydata(), err[:, 0] * 100)
    np.testing.assert_allclose(fig.axes[1].lines[0].get_ydata(), np.linalg.norm(err, axis=1) * 100)
    fig = plots.fig_belief_alpha(tr, tmp_path / "b.png", "b")
    np.testing.assert_allclose(fig.axes[0].lines[1].get_ydata(), tr.belief[:, 1])
    np.testing.assert_allclose(fig.axes[1].lines[0].get_ydata(), tr.alpha)
    true = tr.final_true_goal
    assert fig.axes[0].lines[true].get_label() == f"goal {true} (true)"
    assert plots.fig_belief_alpha(episode.trace, tmp_path / "none.png", "") is None
    assert not (tmp_path / "none.png").exists()
    fig = plots.fig_step_time({"a": tr, "no NMPC": episode.trace}, tmp_path / "t.png")
    assert len(fig.axes[0].lines) == 1
    np.testing.assert_allclose(fig.axes[0].lines[0].get_ydata(), 1.0)


def test_write_all_writes_non_blank_pngs(tmp_path, episode):
    assisted = _with_belief(episode.trace)
    traces = {("autonomous", "u"): assisted, ("teleop", "u"): episode.trace}
    rows = [{"policy": "autonomous", **episode_metrics(assisted)}]
    written = plots.write_all(tmp_path, traces, rows, "u")
    names = {p.name for p in written}
    assert "fig5_1_trajectory_autonomous.png" in names and "belief_alpha_teleop_u.png" not in names
    assert {p.name for p in tmp_path.iterdir()} == names and len(names) == 10
    img = iio.imread(tmp_path / "fig5_2_ee_error_autonomous.png")
    assert img.shape[:2] == (round(3.5 * plots.DPI), 10 * plots.DPI)
    assert img[..., :3].std() > 10  # not blank


# -- a tiny run through main ------------------------------------------------------------


def test_tiny_benchmark_run(tmp_path, episode):
    out = tmp_path / "res"
    argv = ["--episodes", "1", "--users", "goal_directed", "noisy"]
    argv += ["--policies", "autonomous", "teleop", "hindsight", "--policy", "dagger_reach"]
    argv += ["--max-steps", "40", "--workers", "1", "--out", str(out)]
    doc = reaching.main(argv)
    with open(out / "episodes.csv", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
    names = ["autonomous", "teleop", "hindsight", "learned:dagger_reach"]
    assert [(r["policy"], r["user"]) for r in rows] == [
        (p, u) for p in names for u in ("goal_directed", "noisy")
    ]
    assert reader.fieldnames == ["policy", "user", "seed", *episode.metrics]
    assert all(float(r["episode_time_s"]) <= 40 * 0.05 + 1e-9 for r in rows)
    saved = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert set(saved) == {"method", "machine", "args", "meta", "policies", "targets", "results"}
    assert saved["meta"]["candidates"] == ["hindsight"]
    assert saved["args"]["policy"] == ["dagger_reach"]
    report = (out / "report.md").read_text(encoding="utf-8")
    assert f"{sum(c['met'] for c in doc['targets'])} of {len(doc['targets'])} targets" in report
    assert "control at 20 Hz" in doc["method"] and "## User `noisy`" in report
    assert "## Safety per policy (all users pooled)" in report
    assert all(r["touched_other_object"] in ("0.0", "1.0") for r in rows)
    assert all(r["filter_intervention_share"] == "nan" for r in rows)
    img = iio.imread(out / "belief_alpha_hindsight_goal_directed.png")
    assert img[..., :3].std() > 10


def test_an_object_the_arm_touches_is_in_info_and_counts_unless_it_is_the_goal():
    env = gym.make(reaching.ENV_ID, **_KWARGS)
    _, info = env.reset(seed=2)
    base = env.unwrapped
    assert info["objects_touched"] == ()
    goal = info["true_goal_index"]
    other = next(i for i in range(base.n_goals) if i != goal)
    name = base.objects[other]
    body = base.model.body(name)
    base.data.mocap_pos[body.mocapid[0]] = base.robot.ee_pos  # the object in the hand
    mujoco.mj_forward(base.model, base.data)
    _, _, _, _, info = env.step(np.zeros(7, dtype=np.float32))
    assert info["objects_touched"] == (name,)
    T = 3
    trace = replace(
        run_job(
            Job(
                "turn",
                _TURN,
                0,
                reaching.ENV_ID,
                {**_KWARGS, "max_episode_steps": T},
                keep_trace=True,
            )
        ).trace,
        other_object_touched=np.array([False, True, False]),
        filter_intervened=np.array([True, False, False]),
    )
    m = episode_metrics(trace)
    assert m["touched_other_object"] == 1.0 and m["filter_intervention_share"] == pytest.approx(
        1 / 3
    )


def test_goal_source_flag_reaches_the_env_and_the_report():
    args = reaching.parse_args(["--goal-source", "camera", "--calibration-seed", "3"])
    kwargs = reaching.env_kwargs("goal_directed", False, args)
    assert kwargs["goal_source"] == "camera" and kwargs["calibration_seed"] == 3
    assert "goal_source" not in reaching.env_kwargs("goal_directed", False, reaching.parse_args([]))
    text, _ = reaching.env_facts(replace(args, users=("goal_directed",)))
    assert "perceived through the simulated D435" in text


def test_thesis_teleop_is_a_registered_oracle_baseline():
    spec = POLICIES["thesis_teleop"]
    assert spec.oracle and not spec.arbitration
