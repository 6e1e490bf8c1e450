"""The maximum-entropy goal predictor: evidence, clipping, tie-breaking, convergence."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import jaco_env  # noqa: F401  (registers the environments)
from policies.assist.intent import GoalPredictor, PredictorConfig
from policies.assist.sides import NMPCTeleopPolicy
from policies.core.observation import parse_observation
from policies.nmpc_expert import NMPCExpert

GOALS = np.array([[0.5, 0, 0.1, 1, 0, 0, 0], [-0.5, 0, 0.1, 1, 0, 0, 0]], dtype=float)
EE, QUAT = np.array([0.0, 0.0, 0.1]), np.array([1.0, 0, 0, 0])
TOWARD_0 = np.array([0.2, 0, 0, 0, 0, 0])


def test_heading_straight_at_a_goal_costs_nothing_extra():
    pred = GoalPredictor()
    adv = pred.advantages(EE, QUAT, TOWARD_0, GOALS, 0.05)
    assert adv[0] == pytest.approx(0.0, abs=1e-12)
    assert adv[1] > 0.0


def test_belief_converges_and_is_capped():
    pred = GoalPredictor(PredictorConfig(rationality_per_s=50.0), seed=1)
    pred.reset(2)
    for _ in range(200):
        b = pred.update(EE, QUAT, TOWARD_0, GOALS, 0.05)
    assert b[0] == pytest.approx(0.99)
    assert b.sum() == pytest.approx(1.0)
    assert pred.predicted_goal == 0


def test_idle_stick_gives_no_evidence():
    pred = GoalPredictor()
    pred.reset(2, prior=np.array([0.3, 0.7]))
    b = pred.update(EE, QUAT, np.zeros(6), GOALS, 0.05)
    np.testing.assert_allclose(b, [0.3, 0.7])


def test_one_step_changes_the_log_odds_by_at_most_max_step_evidence():
    cfg = PredictorConfig(rationality_per_s=1e6, max_step_evidence=3.0)
    pred = GoalPredictor(cfg)
    pred.reset(2)
    b = pred.update(EE, QUAT, TOWARD_0, GOALS, 0.05)
    assert np.log(b[0] / b[1]) == pytest.approx(cfg.max_step_evidence)


def test_ties_are_broken_by_a_seeded_order():
    pred = GoalPredictor()
    picks = []
    for seed in range(20):
        pred.reset(5, seed=seed)
        np.testing.assert_allclose(pred.belief, np.full(5, 0.2))
        first = pred.predicted_goal
        pred.reset(5, seed=seed)
        assert pred.predicted_goal == first
        picks.append(first)
    assert len(set(picks)) > 1  # the order depends on the seed, not always goal 0


def test_reset_and_update_check_their_inputs():
    pred = GoalPredictor()
    with pytest.raises(ValueError):
        pred.reset(2, prior=np.array([1.0, 0.0]))
    with pytest.raises(ValueError):
        pred.reset(3, prior=np.array([0.5, 0.5]))
    pred.reset(3)
    with pytest.raises(ValueError):
        pred.update(EE, QUAT, TOWARD_0, GOALS, 0.05)


def _belief_after(user, seed, steps=120):
    env = gym.make("JacoSharedAutonomy-v0", user=user)
    teleop = NMPCTeleopPolicy(NMPCExpert())
    pred = GoalPredictor(seed=0)
    obs, info = env.reset(seed=seed)
    pred.reset(env.unwrapped.n_goals)
    dt = env.unwrapped.control_dt
    for k in range(steps):
        p = parse_observation(obs)
        pred.update(p.ee_pos, p.ee_quat, p.twist, p.goals, dt)
        a, _ = teleop.predict(obs, episode_start=np.array([k == 0]))
        obs, _, term, _, info = env.step(a)
        if term:
            break
    return pred.belief, info["true_goal_index"]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_belief_converges_for_goal_directed_user(seed):
    belief, true_goal = _belief_after("goal_directed", seed)
    assert int(np.argmax(belief)) == true_goal
    assert belief[true_goal] > 0.9
    assert belief.max() <= 0.99 + 1e-12
