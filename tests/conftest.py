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
