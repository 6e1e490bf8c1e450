"""JacoReach-v0 task logic: resets, goals, success, rewards, safety flags."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from jaco_env import HOME_QPOS
from jaco_env.kinematics import forward_kinematics


def make(**kwargs):
    return gym.make("JacoReach-v0", **kwargs).unwrapped


def test_reset_starts_near_home_with_seeded_noise():
    env = make()
    obs, _ = env.reset(seed=0)
    q = obs["observation"][:6]
    assert 0 < np.abs(q - HOME_QPOS).max() < 0.1
    obs2, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs["observation"], obs2["observation"])


def test_goals_are_reachable_grasps_above_the_table():
    env = make()
    for seed in range(25):
        obs, info = env.reset(seed=seed)
        goal = obs["desired_goal"]
        assert goal[2] >= env.ground_height_m + 0.01
        assert -0.8 < goal[1] < -0.35, "objects stand on the table in front of the arm"
        assert info["position_error_m"] > 0.1, "the episode starts away from the goal"
        q = env.solve_ik(goal)
        assert q is not None
        p, _ = forward_kinematics(q)
        np.testing.assert_allclose(p, goal[:3], atol=2e-3)
        obj = env.data.body(info["target_object"]).xpos
        np.testing.assert_allclose(goal[:2], obj[:2])


def test_success_thresholds_are_configurable():
    env = make(success_position_m=0.05, success_orientation_deg=10.0)
    env.reset(seed=1)
    near = env.goal.copy()
    near[0] += 0.03
    assert env.is_reached(near, env.goal)
    strict = make()
    strict.reset(seed=1)
    assert not strict.is_reached(near, strict.goal)


def test_success_when_the_arm_is_at_the_goal():
    env = make()
    env.reset(seed=2)
    env.robot.set_state(env.solve_ik(env.goal))
    _, reward, terminated, _, info = env.step(np.zeros(7))
    assert info["is_success"]
    assert info["position_error_m"] < 0.01
    assert not terminated
    assert reward == pytest.approx(-info["position_error_m"] - 0.1 * info["orientation_error_rad"])


def test_terminate_on_success():
    env = make(terminate_on_success=True)
    env.reset(seed=2)
    env.robot.set_state(env.solve_ik(env.goal))
    assert env.step(np.zeros(7))[2]


@pytest.mark.parametrize("reward_type", ["dense", "sparse"])
def test_compute_reward_is_vectorised_and_matches_step(reward_type):
    env = make(reward_type=reward_type)
    obs, _ = env.reset(seed=3)
    obs, reward, *_, info = env.step(np.zeros(7))
    assert env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info) == reward
    batch_a = np.stack([obs["achieved_goal"], obs["desired_goal"]])
    batch_d = np.stack([obs["desired_goal"], obs["desired_goal"]])
    rewards = env.compute_reward(batch_a, batch_d, [info, info])
    assert rewards.shape == (2,)
    assert rewards[0] == pytest.approx(reward)
    assert rewards[1] == 0.0


def test_bad_reward_type_raises():
    with pytest.raises(ValueError, match="reward_type"):
        make(reward_type="shaped")


def test_control_rate_is_configurable():
    env = make(control_dt=0.1)
    assert env.frame_skip == 20 and env.metadata["render_fps"] == 10
    with pytest.raises(ValueError, match="multiple"):
        make(control_dt=0.0123)


def test_bad_render_mode_raises():
    with pytest.raises(ValueError, match="render_mode"):
        make(render_mode="ascii")


def test_ground_and_speed_flags():
    env = make()
    env.reset(seed=0)
    # Drive the hand down onto the table: the ground flag must rise at 5 cm.
    q = env.solve_ik(np.concatenate([[0.1, -0.55, 0.03], env.goal[3:]]))
    assert q is not None
    env.robot.set_state(q)
    info = env.step(np.zeros(7))[-1]
    assert info["violation_ground"]
    env.reset(seed=0)
    flags = []
    for _ in range(20):
        info = env.step(np.append(env.robot.joint_vel_high, 0.0))[-1]
        flags.append(info["violation_speed"])
        assert info["violation_speed"] == (info["ee_speed_mps"] > 0.4)
    assert any(flags), "full joint speed moves the hand faster than 0.4 m/s"


def test_joint_limit_flag():
    env = make()
    env.reset(seed=0)
    q = HOME_QPOS.copy()
    q[2] = env.robot.joint_low[2] - 0.05  # below joint 3's limit
    env.robot.set_state(q)
    assert env.safety_info(env.robot.state_vector())["violation_joint_limits"]
    assert not env.safety_info(env.step(np.zeros(7))[0]["observation"])["violation_ground"]


def test_orientation_error_is_sign_invariant():
    env = make()
    env.reset(seed=0)
    g = env.goal.copy()
    flipped = g.copy()
    flipped[3:] *= -1
    pos, ori = env.pose_errors(flipped, g)
    assert pos == 0.0 and ori == pytest.approx(0.0, abs=1e-6)
    rot = g.copy()
    half = math.radians(10) / 2
    # Rotate the goal by 10 degrees about its own z (quaternion product by hand).
    w, x, y, z = g[3:]
    c, s = math.cos(half), math.sin(half)
    rot[3:] = [w * c - z * s, x * c + y * s, y * c - x * s, z * c + w * s]
    assert env.pose_errors(rot, g)[1] == pytest.approx(math.radians(10), abs=1e-9)
