"""JacoRobot: limits from the model, the state vector, commands."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from jaco_env import HOME_QPOS
from jaco_env.robot import STATE_DIM, STATE_LAYOUT


def test_limits_come_from_the_model(model, robot):
    for i, name in enumerate(("joint1", "joint2", "joint3", "joint4", "joint5", "joint6")):
        np.testing.assert_array_equal(
            [robot.joint_vel_low[i], robot.joint_vel_high[i]], model.actuator(name).ctrlrange
        )
    # Kinova's speed limits: 36 deg/s for joints 1-3, 48 deg/s for 4-6.
    np.testing.assert_allclose(robot.joint_vel_high[:3], np.radians(36), atol=1e-3)
    np.testing.assert_allclose(robot.joint_vel_high[3:], np.radians(48), atol=1e-3)
    np.testing.assert_array_equal(robot.joint_torque_limit, [30.5, 30.5, 30.5, 6.8, 6.8, 6.8])
    assert list(robot.joint_limited) == [False, True, True, False, False, False]
    np.testing.assert_allclose(robot.joint_low[1:3], [0.820305, 0.331613])


def test_state_vector_layout(robot):
    robot.set_state(HOME_QPOS, finger_qpos=0.4)
    s = robot.state_vector()
    assert s.shape == (STATE_DIM,)
    np.testing.assert_array_equal(s[STATE_LAYOUT["qpos"]], HOME_QPOS)
    np.testing.assert_array_equal(s[STATE_LAYOUT["finger_qpos"]], [0.4] * 3)
    np.testing.assert_array_equal(s[STATE_LAYOUT["ee_pos"]], robot.ee_pos)
    np.testing.assert_allclose(np.linalg.norm(s[STATE_LAYOUT["ee_quat"]]), 1.0)
    assert s[STATE_LAYOUT["ee_quat"]][0] >= 0


def test_twist_equals_jacobian_times_qvel(model, robot):
    qvel = np.array([0.1, -0.2, 0.3, -0.4, 0.5, -0.6])
    robot.set_state(HOME_QPOS, qvel=qvel)
    np.testing.assert_allclose(robot.ee_twist, robot.ee_jacobian() @ qvel, atol=1e-12)


def test_command_is_clipped_and_tracked(model, robot):
    robot.set_state(HOME_QPOS)
    robot.command(np.full(6, 10.0), finger_vel=-10.0)
    np.testing.assert_array_equal(robot.data.ctrl[robot.arm_actuators], robot.joint_vel_high)
    assert np.all(robot.data.ctrl[robot.finger_actuators] == robot.finger_vel_low)
    robot.command(np.full(6, 0.2))
    mujoco.mj_step(model, robot.data, nstep=100)
    # The velocity servos track a 0.2 rad/s command within 5 %.
    np.testing.assert_allclose(robot.qvel, 0.2, rtol=0.05)


def test_zero_command_holds_the_arm(model, robot):
    robot.set_state(HOME_QPOS)
    robot.command(np.zeros(6))
    mujoco.mj_step(model, robot.data, nstep=400)  # 2 s
    assert np.abs(robot.qpos - HOME_QPOS).max() < 2e-3


def test_camera_looks_at_the_table(robot):
    robot.set_state(HOME_QPOS)
    pos, rot = robot.camera_pose()
    forward = -rot[:, 2]
    to_table = np.array([0.05, -0.55, 0.0]) - pos
    cos = forward @ to_table / np.linalg.norm(to_table)
    assert cos > 0.95


def test_set_ctrl_writes_the_servo_targets_unclipped(robot):
    robot.set_state(HOME_QPOS)
    joint_vel = np.linspace(-2.0, 2.0, 6)  # beyond the actuators' ranges at both ends
    robot.set_ctrl(joint_vel, -3.0)
    np.testing.assert_array_equal(robot.data.ctrl[robot.arm_actuators], joint_vel)
    np.testing.assert_array_equal(robot.data.ctrl[robot.finger_actuators], -3.0)
    robot.command(joint_vel, -3.0)  # the checked setter clips the same values
    np.testing.assert_array_equal(
        robot.data.ctrl[robot.arm_actuators],
        np.clip(joint_vel, robot.joint_vel_low, robot.joint_vel_high),
    )
    assert np.all(robot.data.ctrl[robot.finger_actuators] == robot.finger_vel_low)


def test_named_readers_are_copies(robot):
    robot.set_state(HOME_QPOS, finger_qpos=0.3)
    for name in ("qpos", "qvel", "finger_qpos", "ee_pos"):
        value = getattr(robot, name)
        value += 1.0
        assert not np.array_equal(getattr(robot, name), value), name
    np.testing.assert_array_equal(robot.qpos, HOME_QPOS)
    np.testing.assert_array_equal(robot.finger_qpos, [0.3] * 3)


@pytest.mark.parametrize("qpos", [None, np.zeros(5), np.full(6, np.nan)])
def test_set_state_rejects_bad_joint_positions(robot, qpos):
    before = robot.data.qpos.copy()
    with pytest.raises(ValueError, match="qpos must be 6 finite joint values"):
        robot.set_state(qpos)
    np.testing.assert_array_equal(robot.data.qpos, before)
