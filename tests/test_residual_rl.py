"""Residual RL on a hard user (``benchmarks/train_residual.py``): the intent features,
the zero-initialised agent equals teleoperation, a smoke training run, and the shipped
``residual_laggy_noisy`` checkpoint."""

from __future__ import annotations

import json
import time

import gymnasium as gym
import numpy as np
import pytest
import torch

import jaco_env  # noqa: F401
from policies.learning.evaluation import evaluate
from policies.learning.learned import SB3Policy, load_policy, shipped_checkpoint
from policies.learning.residual import (
    INTENT_DEFAULTS,
    INTENT_KEYS,
    IntentFeatures,
    ResidualAssistWrapper,
    make_sb3_env,
    sb3_spec,
)
from policies.teleop import TeleopPolicy

SHARED = "JacoSharedAutonomy-v0"
HARD = {"user": "laggy+noisy"}


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


def test_intent_features_track_the_belief_and_reset_on_episode_start():
    env = gym.make(SHARED, **HARD)
    features = IntentFeatures(env.action_space.high, 0.25)
    obs, _ = env.reset(seed=3)
    first = features(obs, episode_start=True)
    assert set(first) == set(INTENT_KEYS)
    np.testing.assert_allclose(first["belief"].sum(), 1.0, atol=1e-6)
    assert first["goal_errors"].shape == (18,) and first["assist"].shape == (7,)
    assert np.all(np.abs(first["assist"]) <= 1.0) and first["assist"][6] == 0.0
    teleop = TeleopPolicy()
    for _ in range(40):
        obs, *_ = env.step(teleop.predict(obs)[0])
        later = features(obs)
    assert not np.allclose(later["belief"], first["belief"])  # the user's twists told
    again = features(env.reset(seed=3)[0], episode_start=True)
    for key in INTENT_KEYS:
        np.testing.assert_array_equal(again[key], first[key])
    # A batch: one predictor per row, each row equal to the one-observation path.
    batch = {k: np.stack([v, v]) for k, v in env.reset(seed=3)[0].items()}
    rows = features(batch, episode_start=np.array([True, True]))
    for key in INTENT_KEYS:
        np.testing.assert_array_equal(rows[key][1], first[key])


def test_assist_correction_moves_toward_the_predicted_goal():
    # A correction equal to ``assist`` (the user idle) closes in on the likely goal.
    env = ResidualAssistWrapper(gym.make(SHARED, **HARD), 0.25, intent={})
    obs, _ = env.reset(seed=5)
    goals = obs["candidate_goals"].reshape(-1, 7)[:, :3]
    k = int(np.argmax(obs["belief"]))
    d0 = np.linalg.norm(goals[k] - obs["observation"][12:15])
    for _ in range(20):
        obs, *_ = env.step(obs["assist"])
    k2 = int(np.argmax(obs["belief"]))
    assert np.linalg.norm(goals[k2] - obs["observation"][12:15]) < d0


def test_zero_initialised_intent_residual_is_teleoperation():
    from stable_baselines3 import PPO

    from benchmarks._sb3 import zero_init_residual

    env = make_sb3_env(SHARED, HARD, residual=True, residual_scale=0.25, intent={})
    spec = sb3_spec(env, "PPO", SHARED, HARD, True, 0.25)
    assert spec["intent"] == INTENT_DEFAULTS
    model = PPO("MlpPolicy", env, seed=0, device="cpu", policy_kwargs={"net_arch": [32]})
    zero_init_residual(model)
    agent = SB3Policy(model, spec)
    teleop = TeleopPolicy()
    raw = gym.make(SHARED, **HARD)
    obs, _ = raw.reset(seed=11)
    start = True
    for _ in range(60):
        a, _ = agent.predict(obs, episode_start=np.array([start]))
        t, _ = teleop.predict(obs)
        np.testing.assert_allclose(a, np.clip(t, raw.action_space.low, raw.action_space.high))
        start = False
        obs, _, terminated, truncated, _ = raw.step(a)
        if terminated or truncated:
            break


def test_progress_reward_is_the_time_to_go_gained():
    env = ResidualAssistWrapper(gym.make(SHARED, **HARD), 0.25, intent={}, progress_weight=2.0)
    obs, info = env.reset(seed=1)
    for _ in range(5):
        to_go = info["position_error_m"] / 0.2 + info["orientation_error_rad"] / 0.4
        obs, reward, _, _, info = env.step(obs["assist"])
        new = info["position_error_m"] / 0.2 + info["orientation_error_rad"] / 0.4
        assert info["reward_progress"] == pytest.approx(2.0 * (to_go - new))
        terms = sum(info[f"reward_{t}"] for t in env.unwrapped.REWARD_TERMS)
        assert reward == pytest.approx(terms + info["reward_progress"])


def test_assist_gain_action_adds_the_assist_to_the_correction():
    gain = ResidualAssistWrapper(gym.make(SHARED, **HARD), 0.25, intent={"assist_action": True})
    plain = ResidualAssistWrapper(gym.make(SHARED, **HARD), 0.25, intent={})
    assert gain.action_space.shape == (8,)
    a, _ = gain.reset(seed=3)
    b, _ = plain.reset(seed=3)
    for _ in range(10):
        a, *_ = gain.step(np.r_[np.zeros(7), 1.0])
        b, *_ = plain.step(b["assist"])
    np.testing.assert_array_equal(a["observation"], b["observation"])


def test_the_assist_rule_is_the_residual_map_at_full_assist_gain():
    """``AssistRule`` (the fixed rule the residual agent is measured against) commands
    what the residual wrapper applies for a zero correction and an assist gain of 1,
    and starts its belief afresh on ``episode_start``."""
    from policies.learning.residual import AssistRule

    rule = AssistRule("JacoSharedAutonomy-v0", HARD, 0.25)
    wrapped = ResidualAssistWrapper(gym.make(SHARED, **HARD), 0.25, intent={"assist_action": True})
    env = gym.make(SHARED, **HARD)
    w_obs, _ = wrapped.reset(seed=5)
    obs, _ = env.reset(seed=5)
    for t in range(15):
        action, _ = rule.predict(obs, episode_start=np.array([t == 0]))
        assert action.shape == (7,) and action.dtype == np.float32
        obs, *_ = env.step(action)
        w_obs, *_ = wrapped.step(np.r_[np.zeros(7), 1.0])
        np.testing.assert_allclose(obs["observation"], w_obs["observation"], atol=1e-6)
    again = AssistRule("JacoSharedAutonomy-v0", HARD, 0.25)
    o0, _ = env.reset(seed=5)
    a1, _ = rule.predict(o0, episode_start=np.array([True]))
    a2, _ = again.predict(o0, episode_start=np.array([True]))
    np.testing.assert_array_equal(a1, a2)


def test_correction_reward_credits_the_correction_toward_the_true_goal():
    env = ResidualAssistWrapper(gym.make(SHARED, **HARD), 0.25, intent={}, correction_weight=1.0)
    obs, info = env.reset(seed=4)
    assert int(np.argmax(obs["belief"])) == info["true_goal_index"]
    obs, _, _, _, toward = env.step(obs["assist"])
    assert toward["reward_correction"] > 0.0
    obs, _, _, _, away = env.step(-obs["assist"])
    assert away["reward_correction"] < 0.0
    *_, none = env.step(np.zeros(7))
    assert none["reward_correction"] == 0.0


def test_train_residual_smoke(tmp_path, monkeypatch):
    from benchmarks import train_residual

    monkeypatch.chdir(tmp_path)
    kwargs = json.dumps({**HARD, "max_episode_steps": 40})
    t0 = time.perf_counter()
    results = train_residual.main(
        [
            "--env-kwargs",
            kwargs,
            "--total-timesteps",
            "256",
            "--num-envs",
            "2",
            "--n-steps",
            "64",
            "--batch-size",
            "64",
            "--net-arch",
            "32",
            "--eval-freq",
            "128",
            "--eval-episodes",
            "2",
            "--final-eval-episodes",
            "2",
            "--final-eval-seed",
            "11000",
            "--assist-gain-init",
            "1",
            "--keep-best",
            "--export",
            str(tmp_path / "out.zip"),
        ]
    )
    assert time.perf_counter() - t0 < 30
    (run_dir,) = (tmp_path / "runs").iterdir()
    for name in (
        "args.json",
        "progress.csv",
        "eval.csv",
        "train_episodes.csv",
        "learning_curve.png",
        "model.zip",
        "model.json",
        "results.json",
    ):
        assert (run_dir / name).exists(), name
    rows = (run_dir / "eval.csv").read_text().splitlines()
    assert len(rows) >= 3 and rows[0].startswith("env_steps,success_rate,wrong_goal_rate")
    spec = json.loads((tmp_path / "out.json").read_text())
    assert spec["intent"] == {**INTENT_DEFAULTS, "assist_action": True}
    assert spec["wrapper"] == "residual"
    assert spec["evaluation"]["episodes"] == 2
    assert spec["evaluation"]["reset_seeds"] == [11000, 11001]
    assert spec["validation"]["reset_seeds"] == [10000, 10001]
    best = spec["validation"]["best"]
    evals = [r.split(",") for r in rows[1:]]
    assert best["success_rate"] == max(float(r[1]) for r in evals)
    assert results["evaluation"]["agent"]["episodes"] == 2
    assert results["evaluation"]["assist_rule"]["episodes"] == 2
    # The exported copy replays the final evaluation.
    policy = load_policy(tmp_path / "out.zip")
    env = gym.make(SHARED, **HARD, max_episode_steps=40)
    again = train_residual.held_out(env, policy, 2, 11_000)
    assert again["outcomes"] == results["agent_outcomes"]


def test_shipped_checkpoint_loads_by_name_and_beats_random():
    path = shipped_checkpoint("residual_laggy_noisy")
    assert path.stat().st_size < 2e6
    policy = load_policy("residual_laggy_noisy")
    assert policy.meta["env_id"] == SHARED and policy.meta["env_kwargs"] == HARD
    assert policy.meta["evaluation"]["success_gain_pp"] >= 30.0

    class Random:
        def __init__(self, space):
            self.space = space

        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return self.space.sample(), state

    env = gym.make(SHARED, **HARD)
    env.action_space.seed(0)
    learned = evaluate(env, policy, episodes=4, seed=10_000)
    random = evaluate(env, Random(env.action_space), episodes=4, seed=10_000)
    assert learned["success_rate"] >= 0.5
    assert learned["success_rate"] > random["success_rate"]
