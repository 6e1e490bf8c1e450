"""Shared fixtures: one compiled model and seeded random configurations."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; before mujoco is imported

import mujoco
import numpy as np
import pytest

from jaco_env.robot import JacoRobot, load_model


@pytest.fixture(scope="session")
def model() -> mujoco.MjModel:
    return load_model()


@pytest.fixture
def robot(model) -> JacoRobot:
    return JacoRobot(model, mujoco.MjData(model))


def random_configurations(robot: JacoRobot, n: int, seed: int = 0) -> np.ndarray:
    """``n`` joint configurations uniform inside the model's limits (0..2 pi where the
    joint is continuous)."""
    rng = np.random.default_rng(seed)
    low = np.where(np.isfinite(robot.joint_low), robot.joint_low, 0.0)
    high = np.where(np.isfinite(robot.joint_high), robot.joint_high, 2 * np.pi)
    return rng.uniform(low, high, size=(n, 6))


def compute_reward_matches_steps(env, expert, seed: int, steps: int, atol: float = 1e-12):
    """Drive ``env`` (a goal-conditioned task env) with ``expert`` for ``steps`` steps
    from reset seed ``seed``, checking that ``compute_reward`` of each step's goals and
    ``info``, one at a time and as a batch, equals the step's reward; returns the infos
    and the rewards."""
    u = env.unwrapped
    obs, _ = env.reset(seed=seed)
    achieved, desired, rows, rewards = [], [], [], []
    for _ in range(steps):
        action, _ = expert.predict(obs, deterministic=True)
        obs, reward, _, _, info = env.step(action)
        achieved.append(obs["achieved_goal"])
        desired.append(obs["desired_goal"])
        rows.append(info)
        rewards.append(reward)
        one = u.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
        assert one == pytest.approx(reward, abs=atol)
    batch = u.compute_reward(np.array(achieved), np.array(desired), rows)
    np.testing.assert_allclose(batch, rewards, atol=atol)
    return rows, rewards
