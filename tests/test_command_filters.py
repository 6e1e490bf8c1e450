"""The NMPC's last filters on the applied command (``jaco_env.kinematics``): the EE
speed limits over every velocity between the measured joint velocities and the
command, and the barrier on the EE height."""

from __future__ import annotations

import numpy as np
import pytest

from jaco_env import HOME_QPOS
from jaco_env.kinematics import (
    _BOX_CORNERS,
    ground_filter,
    jacobian,
    speed_filter,
    speed_filter_lagging,
)

V, W = 0.36, 0.72


def _corner_speeds(u, qvel, jac_t):
    """EE linear and angular speeds at the 64 corners of the box between ``qvel`` and
    ``u``, and whether each corner's measured part alone keeps the limits."""
    corners = qvel + _BOX_CORNERS * (u - qvel)
    tw = corners @ jac_t
    measured = ((1.0 - _BOX_CORNERS) * qvel) @ jac_t
    fine = (np.linalg.norm(measured[:, :3], axis=1) <= V) & (
        np.linalg.norm(measured[:, 3:], axis=1) <= W
    )
    return np.linalg.norm(tw[:, :3], axis=1), np.linalg.norm(tw[:, 3:], axis=1), fine


@pytest.mark.parametrize("seed", range(20))
def test_every_velocity_between_measured_and_command_keeps_the_limits(seed):
    rng = np.random.default_rng(seed)
    q = np.array(HOME_QPOS) + rng.normal(0, 0.5, 6)
    jac_t = np.asarray(jacobian(q)).T
    qvel = rng.uniform(-0.3, 0.3, 6)
    speed_filter(qvel, jac_t, V, W)  # the measured motion within the limits
    u = rng.uniform(-0.8, 0.8, 6)
    speed_filter(u, jac_t, V, W)  # a command that alone keeps them
    out = u.copy()
    speed_filter_lagging(out, qvel, jac_t, V, W)
    v, w, fine = _corner_speeds(out, qvel, jac_t)
    assert v[fine].max() <= V + 1e-9 and w[fine].max() <= W + 1e-9
    # the command is only scaled down, its direction kept: no joint is pushed further
    # toward a limit than the command pushes it
    s = float(out @ u / (u @ u))
    assert 0.0 <= s <= 1.0 + 1e-12
    np.testing.assert_allclose(out, s * u, atol=1e-12)


def test_a_command_whose_corners_keep_the_limits_passes_unchanged():
    jac_t = np.asarray(jacobian(np.array(HOME_QPOS))).T
    qvel = np.full(6, 0.01)
    u = np.full(6, 0.02)
    out = u.copy()
    speed_filter_lagging(out, qvel, jac_t, V, W)
    np.testing.assert_array_equal(out, u)


def test_a_reversing_wrist_is_what_the_box_catches():
    """A command within the limits whose mix with the measured velocities is not: the
    plain filter passes it, the lag-aware one scales it down."""
    rng = np.random.default_rng(3)
    jac_t = np.asarray(jacobian(np.array(HOME_QPOS))).T
    for _ in range(200):
        qvel, u = rng.uniform(-0.6, 0.6, 6), rng.uniform(-0.6, 0.6, 6)
        speed_filter(qvel, jac_t, V, W)
        speed_filter(u, jac_t, V, W)
        v, _, fine = _corner_speeds(u, qvel, jac_t)
        if fine.all() and v.max() > V * 1.05:
            break
    plain = u.copy()
    speed_filter(plain, jac_t, V, W)
    np.testing.assert_array_equal(plain, u)
    lagging = u.copy()
    speed_filter_lagging(lagging, qvel, jac_t, V, W)
    assert not np.array_equal(lagging, u)
    assert _corner_speeds(lagging, qvel, jac_t)[0].max() <= V + 1e-9
    assert np.all(np.abs(lagging) <= np.abs(u))  # slower on every joint


@pytest.mark.parametrize("height", [0.2, 0.07, 0.056, 0.05])
def test_the_ground_barrier_bounds_the_descent_by_the_least_change(height):
    jac_t = np.asarray(jacobian(np.array(HOME_QPOS))).T
    jz = jac_t[:, 2]
    u = -0.5 * jz / np.linalg.norm(jz)  # straight down
    out = u.copy()
    ground_filter(out, height, jac_t, 0.055, 0.2)
    need = (0.055 - height) / 0.2
    if u @ jz >= need:
        np.testing.assert_array_equal(out, u)
    else:
        assert out @ jz == pytest.approx(need)
        change = out - u  # along the height's gradient: the least-norm change
        np.testing.assert_allclose(change, (change @ jz) / (jz @ jz) * jz, atol=1e-12)


@pytest.mark.parametrize(
    "policy,user,seed",
    [
        ("predict_then_act", "laggy", 103000),  # the wrist lagging a reversal: 0.406 m/s
        ("predict_then_act", "coloured_noise", 103020),  # an escape dipping under the ground
    ],
)
def test_the_assisted_pickups_that_broke_a_limit_keep_them_now(policy, user, seed):
    """Regressions from the pick-up benchmark (seeds 103000-): with the command filtered
    on its prediction alone, these episodes had 2 speed and 3 ground violation steps."""
    from benchmarks.pickup import Job, _env, _policy, nmpc_experts

    job = Job(policy, user, seed, 600)
    env = _env(job)
    agent = _policy(job, env.unwrapped.dt)
    for expert in nmpc_experts(agent):
        expert.set_camera_position(env.unwrapped.camera_position_m)
    obs, info = env.reset(seed=seed)
    start, steps = True, 0
    while True:
        action, _ = agent.predict(obs, episode_start=np.array([start]))
        start = False
        obs, _, terminated, truncated, info = env.step(action)
        steps += 1
        for flag in ("violation_speed", "violation_ground", "violation_joint_limits"):
            assert not info[flag], (flag, steps)
        if terminated or truncated:
            break
    assert info["is_success"]


@pytest.fixture(scope="module")
def compiled_expert():
    from policies.nmpc_expert import NMPCConfig, NMPCExpert

    expert = NMPCExpert(NMPCConfig())
    if not expert._command_filter.compiled:
        pytest.skip("no compiler: the compiled command filter is not built")
    return expert


_CASES = ["lagging", "slow", "command_alone", "near_ground", "below_ground"]


@pytest.mark.parametrize("case", _CASES)
def test_the_compiled_command_filter_is_the_python_one(compiled_expert, case):
    """Bitwise-close on random joints and commands: the box corners (lagging), the cheap
    bound (slow), the command alone, the ground barrier near and below its height."""
    expert = compiled_expert
    rng = np.random.default_rng(_CASES.index(case))
    scale = 0.05 if case == "slow" else 1.0
    worst = 0.0
    for _ in range(200):
        q = np.array(HOME_QPOS) + rng.normal(0, 0.6, 6)
        jac_t = np.asarray(jacobian(q)).T
        z = {"near_ground": 0.06, "below_ground": 0.01}.get(case, rng.uniform(0.1, 0.6))
        u = rng.uniform(-1.2, 1.2, 6) * rng.uniform(0.0, 1.0) * scale
        qvel = None if case == "command_alone" else rng.uniform(-0.8, 0.8, 6) * scale
        expert._buf.jac_t[:] = jac_t
        expert._buf.ee_pos[:] = (0.3, 0.0, z)
        out = []
        for python in (False, True):
            v = u.copy()
            expert._command_filter.apply(v, qvel, python=python)
            out.append(v)
        worst = max(worst, float(np.max(np.abs(out[0] - out[1]))))
    assert worst < 1e-12, f"compiled and Python filters differ by {worst:.3g} rad/s"


def test_the_compiled_command_filter_checks_qvel(compiled_expert):
    expert = compiled_expert
    with pytest.raises(ValueError, match="qvel"):
        expert._command_filter.apply(np.zeros(6), np.full(6, np.nan))
