"""The learned twist-space assistance (policies.learning.assist_net): its features, the
DAgger labelling rule against the hindsight rule it imitates, the checkpoint format, the
loader, and the constraints whatever the network outputs."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
import torch

import jaco_env  # noqa: F401
from policies.assist.arbitration import TWIST_SCALE, HindsightAssist
from policies.blending import GoalPredictor, PredictorConfig, SharedAutonomyPolicy
from policies.core.observation import parse_observation
from policies.core.references import ApproachConfig
from policies.learning.assist_net import (
    GLOBAL_FEATURES,
    PER_GOAL,
    SPEED_SCALE,
    AssistNet,
    LabellingAssist,
    LearnedAssist,
    assist_features,
    clip_reference,
    load_assist_policy,
)
from policies.learning.learned import load_policy
from policies.nmpc import nmpc_expert

ENV_ID = "JacoSharedAutonomy-v0"
VIOLATIONS = ("violation_ground", "violation_joint_limits", "violation_speed")


def _policy(env, rule):
    dt = env.unwrapped.control_dt
    predictor = GoalPredictor(PredictorConfig(rationality_per_s=8.0))
    return SharedAutonomyPolicy(nmpc_expert(dt), rule, predictor, dt_s=dt)


def _rollout(env, policy, seed, steps):
    obs, _ = env.reset(seed=seed)
    policy.reset()
    actions, infos, twists = [], [], []
    for _ in range(steps):
        twists.append(parse_observation(obs).twist.copy())
        a, _ = policy.predict(obs)
        actions.append(np.array(a))
        obs, _, term, trunc, info = env.step(a)
        infos.append(info)
        if term or trunc:
            break
    policy.twists = twists
    return np.array(actions), infos


@pytest.fixture(scope="module")
def env():
    return gym.make(ENV_ID, user="laggy+noisy")


def test_features_put_the_likeliest_goal_first_and_pad(env):
    obs = parse_observation(env.reset(seed=3)[0])
    approach = ApproachConfig()
    belief = np.array([0.2, 0.7, 0.1])
    f = assist_features(obs, belief, approach, 3)
    assert f.shape == (3 * PER_GOAL + GLOBAL_FEATURES,)
    assert f[0] == 0.7 and f[PER_GOAL] == 0.2 and f[2 * PER_GOAL] == 0.1
    one_goal = dataclasses.replace(obs, goals=obs.goals[1:2])
    g = assist_features(one_goal, np.array([1.0]), approach, 3)
    assert g[0] == 1.0
    np.testing.assert_array_equal(g[1:PER_GOAL], f[1:PER_GOAL])  # the same candidate
    assert not np.any(g[PER_GOAL : 3 * PER_GOAL])  # missing candidates are zeros
    assert g[3 * PER_GOAL + 7] == 1.0  # one candidate: a margin of 1


def test_labelling_with_the_expert_acts_as_the_hindsight_rule(env):
    """beta = 1 and no noise: bitwise the hindsight rule's actions, and every label is
    the assistance that tracks the expert's reference exactly."""
    expert_actions, _ = _rollout(env, _policy(env, HindsightAssist()), 5, 40)
    rule = LabellingAssist(HindsightAssist(), None, 1.0, np.random.default_rng(0), 3)
    policy = _policy(env, rule)
    actions, _ = _rollout(env, policy, 5, 40)
    np.testing.assert_array_equal(actions, expert_actions)
    assert len(rule.labels) == len(actions) == len(rule.features)
    for record, label, user in zip(policy.history, rule.labels, policy.twists, strict=True):
        np.testing.assert_allclose(
            clip_reference(user + label), record.reference_twist, rtol=0, atol=1e-12
        )


def test_checkpoint_round_trip_and_loader(tmp_path):
    torch.manual_seed(0)
    net = AssistNet(3, (32, 32), meta={"env_id": ENV_ID, "rationality_per_s": 8.0})
    x = np.random.default_rng(0).normal(size=(64, net.n_features))
    net.fit_normaliser(x)
    path = net.save(tmp_path / "a.pt")
    again = AssistNet.load(path)
    np.testing.assert_array_equal(again.assist(x), net.assist(x))
    assert np.all(np.abs(net.assist(x)) <= 3.0 * TWIST_SCALE + 1e-12)
    policy = load_policy(path)
    assert isinstance(policy, SharedAutonomyPolicy)
    assert isinstance(policy.arbitration, LearnedAssist)
    assert policy.meta["env_id"] == ENV_ID
    assert policy.predictor.config.rationality_per_s == 8.0


def test_bad_checkpoints_are_refused_with_the_file_named(tmp_path):
    truncated = tmp_path / "t.pt"
    AssistNet(3, (8,)).save(truncated)
    truncated.write_bytes(truncated.read_bytes()[:100])
    with pytest.raises(ValueError, match=r"t\.pt"):
        AssistNet.load(truncated)
    other = tmp_path / "o.pt"
    torch.save({"format": "something-else"}, other)
    with pytest.raises(ValueError, match="format"):
        load_assist_policy(other)
    bad = tmp_path / "b.pt"
    net = AssistNet(3, (8,))
    net.save(bad)
    ckpt = torch.load(bad, weights_only=True)
    ckpt["hidden_sizes"] = [9]
    torch.save(ckpt, bad)
    with pytest.raises(ValueError, match="do not fit"):
        AssistNet.load(bad)


def test_fit_learns_labels():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(2000, AssistNet(3).n_features))
    y = 0.3 * np.tanh(x[:, :6]) * TWIST_SCALE
    torch.manual_seed(1)
    net = AssistNet(3, (64, 64))
    net.fit_normaliser(x)
    losses = net.fit(x, y, epochs=80, learning_rate=3e-3, seed=1)
    assert losses[-1] < 0.25 * losses[0]
    assert np.mean(np.abs(net.assist(x) - y)) < 0.25 * np.mean(np.abs(y))


def test_any_network_keeps_the_constraints(env):
    """An untrained network with large weights drives the arm: the reference never
    exceeds the EE limits and the env flags no joint, speed or ground violation."""
    torch.manual_seed(2)
    net = AssistNet(3, (32,))
    with torch.no_grad():
        for p in net.net.parameters():
            p.mul_(20.0)
    net.sync()
    policy = _policy(env, LearnedAssist(net))
    _, infos = _rollout(env, policy, 7, 120)
    refs = np.array([r.reference_twist for r in policy.history])
    assert np.all(np.linalg.norm(refs[:, :3], axis=1) <= SPEED_SCALE * TWIST_SCALE[0] + 1e-9)
    assert np.all(np.linalg.norm(refs[:, 3:], axis=1) <= SPEED_SCALE * TWIST_SCALE[3] + 1e-9)
    assert np.abs(refs).max() > TWIST_SCALE[0]  # the network does push hard
    flagged = [k for info in infos for k in VIOLATIONS if info.get(k)]
    assert flagged == []


def test_shipped_checkpoint_records_its_ranges_and_reaches():
    """``assist_net`` loads by name; its sidecar names the training seeds, the budget,
    the validation and report ranges (never overlapping); two held-out episodes of the
    hardest user succeed."""
    import json

    from policies.learning.learned import CHECKPOINT_DIR, OTHER_CHECKPOINTS

    path = CHECKPOINT_DIR / OTHER_CHECKPOINTS["assist_net"]
    sidecar = json.loads(path.with_suffix(".json").read_text())
    assert sidecar["format"] == "jaco-assist-net-v1" and not sidecar["privileged_expert"]
    assert sidecar["budget_labels"] > 0 and sidecar["train_wall_s"] < 3600
    val = sidecar["validation"]["seeds"]["range"]
    report = sidecar["report"]["seeds"]
    assert val[1] < report[0]
    users = set(sidecar["train_users"])
    assert set(sidecar["report"]["figures"]["learned:assist_net"]) == users
    for figures in sidecar["report"]["figures"]["learned:assist_net"].values():
        assert figures["success_rate"] >= 0.9 and figures["wrong_goal_rate"] <= 0.05
    policy = load_policy("assist_net")
    env = gym.make(ENV_ID, user="laggy+noisy", max_episode_steps=400)
    for seed in (report[1] + 1, report[1] + 2):  # outside every range the sidecar names
        _, infos = _rollout(env, policy, seed, 400)
        assert infos[-1]["is_success"] and not infos[-1]["is_wrong_goal"]
