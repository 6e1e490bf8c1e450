"""Environments assembled from parts: a new task is one class, written here and nowhere
else, and it runs with no operator, with a simulated joystick user and with the
shared-autonomy assistant; the registered ids are combinations of the same parts."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import jaco_env  # noqa: F401
from jaco_env.envs.jaco import JacoEnv
from jaco_env.operators import JoystickOperator, NoOperator, Operator
from jaco_env.robot import STATE_LAYOUT
from jaco_env.tasks import PickUpTask, ReachTask, Task
from policies.assist.arbitration import HindsightAssist
from policies.blending import SharedAutonomyPolicy
from policies.nmpc_expert import NMPCExpert
from policies.teleop import TeleopPolicy

RISE_M = 0.12


class TouchAbove(Task):
    """The toy task: bring the hand to the point ``RISE_M`` above an object's grasp
    point, in the grasp's orientation, and keep clear of the object."""

    name = "touch_above"

    def place(self, n_objects, n_checked):
        objects, poses = super().place(n_objects, n_checked)
        poses = poses.copy()
        poses[:, 2] += RISE_M
        return objects, poses


def _run(env, policy, seed, max_steps):
    obs, info = env.reset(seed=seed)
    if hasattr(policy, "reset"):
        policy.reset()
    for t in range(max_steps):
        action, _ = policy.predict(obs, deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        assert not (info["violation_ground"] or info["violation_joint_limits"])
        if info["is_success"]:
            return t + 1, info
        if terminated or truncated:
            break
    return None, info


def _above(env, index):
    """The toy goal of object ``index``: its grasp pose moved up by RISE_M."""
    return env.scene.grasp_pose(env.objects[index], env.scene.approach_yaw_rad[env.objects[index]])


def test_toy_task_with_no_operator():
    env = JacoEnv(TouchAbove(), NoOperator(n_objects=2), success_position_m=0.02)
    env = gym.wrappers.TimeLimit(env, 300)
    obs, info = env.reset(seed=3)
    base = env.unwrapped
    assert set(obs) == {"observation", "achieved_goal", "desired_goal", "obstacles"}
    np.testing.assert_allclose(obs["desired_goal"][2] - _above(base, 0)[2], RISE_M)
    assert info["goal_object"] == base.objects[0] and "reward_success" in info
    steps, info = _run(env, NMPCExpert(), 3, 300)
    assert steps is not None, info
    assert info["position_error_m"] < 0.02


def test_toy_task_with_a_joystick_user_and_the_teleop_baseline():
    operator = JoystickOperator("goal_directed", n_goals=2, reveal_goal=False)
    env = gym.wrappers.TimeLimit(
        JacoEnv(TouchAbove(), operator, success_position_m=0.03, success_orientation_deg=15),
        400,
    )
    obs, info = env.reset(seed=5)
    assert {"candidate_goals", "user_command"} <= set(obs) and "desired_goal" not in obs
    base = env.unwrapped
    goals = obs["candidate_goals"].reshape(-1, 7)
    np.testing.assert_allclose(goals[:, 2] - [_above(base, i)[2] for i in range(2)], RISE_M)
    steps, info = _run(env, TeleopPolicy(), 5, 400)
    assert steps is not None, info
    assert not info["is_wrong_goal"] and info["reward_success"] == 1.0


def test_toy_task_with_the_shared_autonomy_assistant():
    operator = JoystickOperator("goal_directed", n_goals=3, reveal_goal=False)
    env = gym.wrappers.TimeLimit(
        JacoEnv(TouchAbove(), operator, success_position_m=0.03, success_orientation_deg=15),
        400,
    )
    policy = SharedAutonomyPolicy(NMPCExpert(), HindsightAssist(), dt_s=env.unwrapped.dt)
    steps, info = _run(env, policy, 11, 400)
    assert steps is not None, info
    assert not info["is_wrong_goal"]
    # The assistant helped: the user's effort is below the teleop baseline's.
    plain = gym.wrappers.TimeLimit(
        JacoEnv(
            TouchAbove(),
            JoystickOperator("goal_directed", n_goals=3, reveal_goal=False),
            success_position_m=0.03,
            success_orientation_deg=15,
        ),
        400,
    )
    _, teleop = _run(plain, TeleopPolicy(), 11, 400)
    assert info["user_effort_s"] < teleop["user_effort_s"]


def test_registered_ids_are_combinations_of_parts():
    kinds = {
        "JacoReach-v0": (ReachTask, NoOperator),
        "JacoReachPosition-v0": (ReachTask, NoOperator),
        "JacoPickUp-v0": (PickUpTask, NoOperator),
        "JacoTeleop-v0": (ReachTask, JoystickOperator),
        "JacoSharedAutonomy-v0": (ReachTask, JoystickOperator),
    }
    for env_id, (task, operator) in kinds.items():
        env = gym.make(env_id).unwrapped
        assert isinstance(env, JacoEnv)
        assert type(env.task) is task and type(env.operator) is operator, env_id
    env = gym.make("JacoSharedAutonomy-v0", task="pickup").unwrapped
    assert env.task.name == "pickup" and isinstance(env.operator, JoystickOperator)
    # The same env assembled by hand gives the same episode.
    made = gym.make("JacoSharedAutonomy-v0", user="noisy").unwrapped
    hand = JacoEnv(
        ReachTask(),
        JoystickOperator("noisy", n_goals=3, reveal_goal=False),
        success_position_m=0.02,
        success_orientation_deg=10.0,
    )
    a, _ = made.reset(seed=4)
    b, _ = hand.reset(seed=4)
    rng = np.random.default_rng(0)
    for _ in range(20):
        act = rng.uniform(made.action_space.low, made.action_space.high).astype(np.float32)
        a, *_ = made.step(act)
        b, *_ = hand.step(act)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])


def test_parts_are_checked():
    with pytest.raises(TypeError, match="task must be"):
        JacoEnv("reach", NoOperator())
    with pytest.raises(TypeError, match="operator must be"):
        JacoEnv(ReachTask(), "user")
    with pytest.raises(ValueError, match="n_goals"):
        JoystickOperator(n_goals=9)
    assert issubclass(JoystickOperator, Operator)
    # A part's methods stay on the part; its data can be read on the env.
    env = gym.make("JacoTeleop-v0").unwrapped
    assert not hasattr(env, "compute_reward") and env.user is env.operator.user
    assert env.observation_space["observation"].shape == (STATE_LAYOUT["ee_twist"].stop,)
