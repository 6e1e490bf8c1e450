"""DH kinematics against MuJoCo, and the thesis quaternion and frame helpers."""

from __future__ import annotations

import math

import casadi as ca
import mujoco
import numpy as np
import pytest

from jaco_env import HOME_QPOS, kinematics
from tests.conftest import random_configurations


def _rotation_angle_deg(r1: np.ndarray, r2: np.ndarray) -> float:
    c = (np.trace(r1.T @ r2) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def _configs(robot):
    return np.vstack([HOME_QPOS, random_configurations(robot, 250, seed=1)])


def test_fk_matches_mujoco_site(robot):
    worst_pos, worst_rot = 0.0, 0.0
    for q in _configs(robot):
        robot.set_state(q)
        p, r = kinematics.forward_kinematics(q)
        worst_pos = max(worst_pos, float(np.linalg.norm(p - robot.ee_pos)))
        worst_rot = max(worst_rot, _rotation_angle_deg(r, robot.ee_rot))
    assert worst_pos < 1e-3, f"FK position off by {worst_pos * 1e3:.3f} mm"
    assert worst_rot < 0.01, f"FK orientation off by {worst_rot:.4f} deg"


def test_jacobian_matches_mj_jac_site(robot):
    worst = 0.0
    for q in _configs(robot):
        robot.set_state(q)
        worst = max(worst, float(np.abs(kinematics.jacobian(q) - robot.ee_jacobian()).max()))
    assert worst < 1e-3


def test_jacobian_is_derivative_of_fk():
    q = HOME_QPOS + 0.1
    jac = kinematics.jacobian(q)
    eps = 1e-6
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = eps
        p1, r1 = kinematics.forward_kinematics(q + dq)
        p0, r0 = kinematics.forward_kinematics(q - dq)
        np.testing.assert_allclose((p1 - p0) / (2 * eps), jac[:3, i], atol=1e-7)
        skew = (r1 - r0) / (2 * eps) @ kinematics.forward_kinematics(q)[1].T
        omega = np.array([skew[2, 1], skew[0, 2], skew[1, 0]])
        np.testing.assert_allclose(omega, jac[3:, i], atol=1e-6)


def test_symbolic_and_numeric_agree():
    x = ca.SX.sym("theta", 6)
    p, r = kinematics.forward_kinematics(x)
    f = ca.Function("f", [x], [p, r, kinematics.jacobian(x)])
    q = HOME_QPOS - 0.3
    p_s, r_s, j_s = (np.array(v) for v in f(q))
    p_n, r_n = kinematics.forward_kinematics(q)
    np.testing.assert_allclose(p_s.ravel(), p_n, atol=1e-12)
    np.testing.assert_allclose(r_s, r_n, atol=1e-12)
    np.testing.assert_allclose(j_s, kinematics.jacobian(q), atol=1e-12)


def test_quat_error_zero_iff_frames_coincide():
    rng = np.random.default_rng(0)
    for _ in range(100):
        q = rng.standard_normal(4)
        q /= np.linalg.norm(q)
        np.testing.assert_array_equal(kinematics.quat_error(q, q), np.zeros(3))
        other = q + 0.05 * rng.standard_normal(4)
        other /= np.linalg.norm(other)
        assert np.linalg.norm(kinematics.quat_error(q, other)) > 1e-4


def test_quat_error_is_half_angle_sine_about_axis():
    # A rotation by angle a about z from the identity: dq = sin(a/2) z.
    a = 0.4
    q = np.array([math.cos(a / 2), 0.0, 0.0, math.sin(a / 2)])
    dq = kinematics.quat_error(np.array([1.0, 0, 0, 0]), q)
    np.testing.assert_allclose(dq, [0.0, 0.0, math.sin(a / 2)], atol=1e-15)


def test_quat_rate_integrates_to_mujoco_rotation():
    q = np.array([0.9, 0.1, -0.3, 0.2])
    q /= np.linalg.norm(q)
    omega = np.array([0.3, -0.5, 0.8])
    dt = 1e-4
    q_num = q.copy()
    for _ in range(1000):  # 0.1 s, explicit Euler with renormalisation
        q_num = q_num + dt * kinematics.quat_rate(q_num, omega)
        q_num /= np.linalg.norm(q_num)
    q_ref = q.copy()
    mujoco.mju_quatIntegrate(q_ref, q_to_local(q, omega), 0.1)
    assert kinematics.quat_angle(q_num, q_ref) < 1e-4


def q_to_local(q: np.ndarray, omega_world: np.ndarray) -> np.ndarray:
    """World angular velocity to body frame (MuJoCo integrates body-frame rates)."""
    r = np.empty(9)
    mujoco.mju_quat2Mat(r, q)
    return r.reshape(3, 3).T @ omega_world


def test_quat_rate_matches_symbolic():
    q = ca.SX.sym("q", 4)
    w = ca.SX.sym("w", 3)
    f = ca.Function("f", [q, w], [kinematics.quat_rate(q, w)])
    qv = np.array([0.5, 0.5, -0.5, 0.5])
    wv = np.array([0.1, 0.2, 0.3])
    np.testing.assert_allclose(
        np.array(f(qv, wv)).ravel(), kinematics.quat_rate(qv, wv), atol=1e-15
    )


@pytest.mark.parametrize("tilt_deg", [0.0, 1e-9, 2.0, 4.99, 5.01, 30.0, 90.0, 150.0, 179.0, 180.0])
def test_intuitive_frame_is_a_rotation_at_every_pose(tilt_deg):
    a = math.radians(tilt_deg)
    rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    rot = rx @ np.array([[0.0, 1, 0], [-1, 0, 0], [0, 0, 1]])  # yawed hand, tilted
    ee2 = kinematics.intuitive_frame(rot)
    assert np.all(np.isfinite(ee2))
    np.testing.assert_allclose(ee2.T @ ee2, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(ee2), 1.0, atol=1e-12)
    np.testing.assert_allclose(ee2[:, 2], rot[:, 2], atol=1e-12)
    if tilt_deg > 5.0 and tilt_deg < 175.0:
        assert abs(ee2[2, 0]) < 1e-12, "x2 must be horizontal"
        expected = np.cross([0, 0, 1.0], rot[:, 2])
        np.testing.assert_allclose(ee2[:, 0], expected / np.linalg.norm(expected), atol=1e-12)
    else:
        assert ee2[0, 0] > 0.99, "degenerate pose falls back to x0"


def test_intuitive_frame_symbolic_matches_numeric():
    r = ca.SX.sym("r", 3, 3)
    f = ca.Function("f", [r], [kinematics.intuitive_frame(r)])
    for q in (HOME_QPOS, HOME_QPOS + 0.5):
        rot = kinematics.forward_kinematics(q)[1]
        np.testing.assert_allclose(np.array(f(rot)), kinematics.intuitive_frame(rot), atol=1e-12)


def test_bad_theta_shape_raises():
    with pytest.raises(ValueError, match="shape"):
        kinematics.forward_kinematics(np.zeros(5))
