"""Each per-episode metric on a hand-made trajectory with a known answer."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.metrics import mean_ci
from jaco_env.kinematics import jacobian, joint_positions
from jaco_env.users.joystick import JoystickConfig
from policies import trace as M


def _trace(T=10, dt=0.1, **kw):
    ee = np.zeros((T + 1, 3))
    ee[:, 0] = np.linspace(0.0, 1.0, T + 1)  # straight line, 1 m
    q = np.tile(np.array([4.8, 2.9, 1.0, 4.2, 1.4, 1.3]), (T, 1))
    base = dict(
        dt_s=dt,
        qpos=q,
        ee_pos=ee,
        ee_quat=np.tile([1.0, 0, 0, 0], (T + 1, 1)),
        ee_twist=np.zeros((T + 1, 6)),
        qvel=np.zeros((T + 1, 6)),
        action=np.zeros((T, 7)),
        user_twist=np.zeros((T, 6)),
        user_axes=np.zeros((T, 3)),
        user_mode=np.ones(T, dtype=int),
        user_switching=np.zeros(T, dtype=bool),
        goals=np.array([[1.0, 0, 0, 1, 0, 0, 0], [0, 1.0, 0, 1, 0, 0, 0]]),
        true_goal=np.zeros(T, dtype=int),
        violations=np.zeros((T, 3), dtype=bool),
        camera_pos=np.array([0.0, 0.0, 5.0]),
        success=True,
        wrong_goal=False,
        final_true_goal=0,
    )
    base.update(kw)
    return M.EpisodeTrace(**base)


def test_outcome_time_and_errors():
    m = M.episode_metrics(_trace())
    assert (m["success"], m["wrong_goal"], m["timeout"]) == (1.0, 0.0, 0.0)
    assert m["time_to_goal_s"] == pytest.approx(1.0)
    assert m["final_pos_error_m"] == pytest.approx(0.0)
    assert m["final_ori_error_rad"] == pytest.approx(0.0)
    t = M.episode_metrics(_trace(success=False))
    assert t["timeout"] == 1.0 and np.isnan(t["time_to_goal_s"])
    w = M.episode_metrics(_trace(success=False, wrong_goal=True))
    assert w["wrong_goal"] == 1.0 and w["timeout"] == 0.0


def test_path_length_and_efficiency():
    ee = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0]], dtype=float)
    assert M.path_length_m(ee) == pytest.approx(2.0)
    assert M.path_efficiency(ee, np.array([1.0, 1.0, 0])) == pytest.approx(np.sqrt(2) / 2)
    assert M.episode_metrics(_trace())["path_efficiency"] == pytest.approx(1.0)


def test_jerk_of_a_cubic():
    dt = 0.1
    t = np.arange(20) * dt
    ee = np.stack([t**3, np.zeros_like(t), np.zeros_like(t)], axis=1)
    assert M.rms_jerk_mps3(ee, dt) == pytest.approx(6.0)
    assert M.rms_jerk_mps3(ee[:, :] * 0 + 1.0, dt) == pytest.approx(0.0)


def test_violations_counted():
    v = np.zeros((10, 3), dtype=bool)
    v[2, 0] = v[3, 2] = v[3, 1] = True
    m = M.episode_metrics(_trace(violations=v))
    assert m["violation_steps"] == 2.0
    assert (m["violation_ground_steps"], m["violation_joint_steps"]) == (1.0, 1.0)


def test_line_of_sight():
    cam, target = np.zeros(3), np.array([0.0, 0.0, 1.0])
    assert M.line_of_sight_blocked(cam, target, np.array([[0.0, 0.01, 0.5]]), 0.03)
    assert not M.line_of_sight_blocked(cam, target, np.array([[0.0, 0.2, 0.5]]), 0.03)
    assert not M.line_of_sight_blocked(cam, target, np.array([[0.0, 0.0, 1.5]]), 0.03)  # behind
    q = np.array([4.8, 2.9, 1.0, 4.2, 1.4, 1.3])
    wrist = joint_positions(q)[4]
    # camera beyond the wrist, looking at the wrist's far side: blocked half the time
    cam2 = wrist + np.array([0.0, 0.0, 1.0])
    target2 = wrist - np.array([0.0, 0.0, 0.2])
    qs = np.array([q, q + np.array([0.5, 0, 0, 0, 0, 0])])
    assert M.occlusion_share(qs, cam2, target2, 0.03) == pytest.approx(0.5)


def test_user_effort_switches_and_idle():
    axes = np.zeros((10, 3))
    axes[:4, 0] = 1.0
    axes[4:6, 1] = 0.5
    mode = np.array([1, 1, 1, 2, 2, 2, 1, 1, 3, 3])
    sw = np.zeros(10, dtype=bool)
    sw[2:4] = True
    m = M.episode_metrics(_trace(user_axes=axes, user_mode=mode, user_switching=sw))
    assert m["user_effort_s"] == pytest.approx(0.1 * (4 * 1.0 + 2 * 0.5))
    assert m["user_idle_time_s"] == pytest.approx(0.4)
    assert m["mode_switches"] == 3.0
    assert m["switch_time_s"] == pytest.approx(0.2)


def test_agreement():
    q = np.array([4.8, 2.9, 1.0, 4.2, 1.4, 1.3])
    jac = jacobian(q)
    twist = np.array([0.1, 0, 0, 0, 0, 0])
    qdot = np.linalg.solve(jac, twist)
    action = np.append(qdot, 0.0)[None].repeat(2, axis=0)
    dist, cos = M.agreement(q[None].repeat(2, axis=0), action, np.stack([twist, twist]))
    assert dist == pytest.approx(0.0, abs=1e-9) and cos == pytest.approx(1.0)
    dist, cos = M.agreement(q[None].repeat(2, axis=0), action, np.stack([-twist, np.zeros(6)]))
    assert cos == pytest.approx(-1.0) and dist == pytest.approx(1.0)  # 2 x 0.1 / 0.2
    assert np.isnan(M.agreement(q[None], action[:1], np.zeros((1, 6)))[0])


def test_intent_accuracy_curve_and_solver_time():
    pred = np.array([1, 1, 1, 1, 1, 0, 0, 0, 0, 0])
    curve = M.intent_accuracy_curve(pred, np.zeros(10, dtype=int), bins=2)
    np.testing.assert_allclose(curve, [0.0, 1.0])
    tr = _trace(predicted_goal=pred, alpha=np.full(10, 0.25), solve_time_s=np.full(10, 2e-3))
    m = M.episode_metrics(tr)
    assert m["intent_accuracy"] == pytest.approx(0.5)
    assert m["intent_acc_0"] == 0.0 and m["intent_acc_9"] == 1.0
    assert m["alpha_mean"] == 0.25 and m["solver_time_mean_ms"] == pytest.approx(2.0)
    assert np.isnan(M.episode_metrics(_trace())["intent_accuracy"])


def test_timing_columns():
    fb = np.array([0.5e-3] * 9 + [1.4e-3])
    tr = _trace(solve_time_s=np.full(10, 2e-3), feedback_time_s=fb, policy_time_s=np.full(10, 3e-3))
    m = M.episode_metrics(tr)
    assert m["feedback_time_mean_ms"] == pytest.approx(0.59)
    assert m["feedback_time_max_ms"] == pytest.approx(1.4)
    assert m["policy_time_mean_ms"] == pytest.approx(3.0)
    assert np.isnan(M.episode_metrics(_trace())["feedback_time_mean_ms"])  # no NMPC


def test_mean_ci():
    s = mean_ci([1.0, 1.0, 0.0, 0.0, float("nan")])
    assert s["mean"] == 0.5 and s["n"] == 4 and 0.0 <= s["lo"] <= 0.5 <= s["hi"] <= 1.0
    assert mean_ci([2.0])["lo"] == 2.0
    assert np.isnan(mean_ci([])["mean"])


def test_bootstrap_ci_contains_the_mean_and_is_seeded():
    x = np.random.default_rng(1).normal(3.0, 1.0, 40)
    s = mean_ci(x, seed=7)
    assert s["lo"] < s["mean"] < s["hi"] and s["mean"] == pytest.approx(x.mean())
    assert s["median"] == pytest.approx(np.median(x)) and s["n"] == 40
    assert mean_ci(x, seed=7) == s  # deterministic under a seed
    assert mean_ci(x, seed=8)["lo"] != s["lo"]
    wide = mean_ci(x, confidence=0.99, seed=7)
    assert wide["lo"] < s["lo"] and wide["hi"] > s["hi"]
    # about 1.96 standard errors each side for a normal sample of 40
    half = (s["hi"] - s["lo"]) / 2
    assert half == pytest.approx(1.96 * x.std() / np.sqrt(40), rel=0.2)


def test_agreement_is_scaled_by_the_joystick_full_scale():
    np.testing.assert_allclose(M.TWIST_SCALE, JoystickConfig().twist_scale())
    q = np.array([4.8, 2.9, 1.0, 4.2, 1.4, 1.3])
    spin = np.array([0, 0, 0, 0, 0, 0.4])  # full-scale angular push, arm still
    dist, cos = M.agreement(q[None], np.zeros((1, 7)), spin[None])
    assert dist == pytest.approx(1.0) and cos == 0.0
