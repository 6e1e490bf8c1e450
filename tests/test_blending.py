"""The shared-autonomy policy: the alpha = 1 / alpha = 0 limits reproduce teleoperation
and autonomous reaching exactly over whole episodes; homing, idle users and the blends
behave."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import jaco_env  # noqa: F401  (registers the environments)
from jaco_env.users.joystick import COMMAND_LAYOUT, JoystickConfig, JoystickInput
from jaco_env.users.models import UserModel
from policies import blending
from policies.blending import (
    AutonomousPolicy,
    ConfidenceRamp,
    CostBlending,
    FixedAlpha,
    HindsightAssist,
    NMPCTeleopPolicy,
    PredictThenAct,
    SharedAutonomyPolicy,
    parse_observation,
)
from policies.core.homing import Homing
from policies.core.references import HoldReference
from policies.nmpc_expert import NMPCExpert

STEPS = 80


@pytest.fixture(scope="module")
def config():
    return NMPCExpert().config


def _env(user="goal_directed", **kw):
    return gym.make("JacoSharedAutonomy-v0", user=user, **kw)


def test_public_names_stay_importable():
    for name in blending.__all__:
        assert getattr(blending, name) is not None, name
    assert blending.HoldPose is HoldReference
    np.testing.assert_array_equal(blending.TWIST_SCALE, JoystickConfig().twist_scale())


def _lockstep(policy_a, policy_b_fn, seed, steps=STEPS):
    """Run two identical envs side by side; ``policy_b_fn(obs, policy_a, k)`` gives env
    B's action. Returns both action sequences."""
    env_a, env_b = _env(), _env()
    obs_a, _ = env_a.reset(seed=seed)
    obs_b, _ = env_b.reset(seed=seed)
    acts_a, acts_b = [], []
    for k in range(steps):
        a, _ = policy_a.predict(obs_a, episode_start=np.array([k == 0]))
        b = policy_b_fn(obs_b, policy_a, k)
        acts_a.append(a)
        acts_b.append(b)
        obs_a, _, term_a, _, _ = env_a.step(a)
        obs_b, _, term_b, _, _ = env_b.step(b)
        assert term_a == term_b
        if term_a:
            break
    return np.array(acts_a), np.array(acts_b)


def _teleoperation(config):
    teleop = NMPCTeleopPolicy(NMPCExpert(config))

    def act(obs, _sa, k):
        return teleop.predict(obs, episode_start=np.array([k == 0]))[0]

    return act


def _autonomous_toward_predicted_goal(config):
    auto = AutonomousPolicy(NMPCExpert(config))

    def act(obs, sa, k):
        if k == 0:
            auto.reset()
        parsed = parse_observation(obs)
        goal = parsed.goals[sa.history[-1].predicted_goal]
        u = auto.joint_velocities(parsed, goal)
        return np.append(u, parsed.finger_vel).astype(np.float32)

    return act


@pytest.mark.parametrize(
    "make_rule",
    [FixedAlpha, lambda alpha: CostBlending(FixedAlpha(alpha))],
    ids=["policy_blend", "cost_blend"],
)
@pytest.mark.parametrize(
    ("alpha", "baseline", "seed"),
    [(1.0, _teleoperation, 3), (0.0, _autonomous_toward_predicted_goal, 5)],
    ids=["teleoperation", "autonomous"],
)
def test_alpha_limits_are_the_baselines(config, make_rule, alpha, baseline, seed):
    sa = SharedAutonomyPolicy(NMPCExpert(config), make_rule(alpha))
    a, b = _lockstep(sa, baseline(config), seed=seed)
    assert np.array_equal(a, b)
    assert [h.alpha for h in sa.history] == [alpha] * len(a)


class IdleUser(UserModel):
    """Never touches the joystick."""

    def act(self, view):
        return JoystickInput()


def test_belief_stays_spread_without_input():
    env = gym.make("JacoSharedAutonomy-v0", user=IdleUser())
    policy = SharedAutonomyPolicy(NMPCExpert(), ConfidenceRamp())
    obs, _ = env.reset(seed=0)
    for k in range(40):
        a, _ = policy.predict(obs, episode_start=np.array([k == 0]))
        obs, *_ = env.step(a)
    assert len(policy.history) == 40
    np.testing.assert_allclose(policy.history[-1].belief, np.full(3, 1 / 3))
    assert policy.history[-1].alpha == 1.0  # no confidence, no assistance


@pytest.mark.parametrize("make_rule", [FixedAlpha, HindsightAssist], ids=["blend", "hindsight"])
def test_home_request_goes_home_in_joint_space(config, make_rule):
    obs, _ = _env().reset(seed=0)
    obs = dict(obs)
    cmd = obs["user_command"].copy()
    cmd[COMMAND_LAYOUT["home_request"]] = 1.0
    obs["user_command"] = cmd
    policy = SharedAutonomyPolicy(NMPCExpert(config), make_rule())
    action, _ = policy.predict(obs, episode_start=np.array([True]))
    qpos = parse_observation(obs).qpos
    expected = Homing().command(qpos).astype(np.float32)
    np.testing.assert_array_equal(action[:6], expected)
    (record,) = policy.history
    assert (record.solver_status, record.alpha, record.solve_time_s) == ("homing", 1.0, 0.0)


def test_hindsight_assists_toward_the_goal():
    env = _env()
    policy = SharedAutonomyPolicy(NMPCExpert(), HindsightAssist())
    obs, info = env.reset(seed=0)
    goal_pos = parse_observation(obs).goals[info["true_goal_index"]][:3]
    d0 = np.linalg.norm(parse_observation(obs).ee_pos - goal_pos)
    for k in range(60):
        a, _ = policy.predict(obs, episode_start=np.array([k == 0]))
        obs, *_ = env.step(a)
    d1 = np.linalg.norm(parse_observation(obs).ee_pos - goal_pos)
    assert d1 < d0
    assert all(0.0 <= h.alpha <= 1.0 for h in policy.history)


@pytest.mark.parametrize(
    "make_rule",
    [lambda: FixedAlpha(0.5), ConfidenceRamp, PredictThenAct, CostBlending],
    ids=["fixed", "ramp", "predict_then_act", "cost_blend"],
)
def test_blending_reaches_the_goal_without_stalling(config, make_rule):
    """Regression: the teleoperation half of a policy blend used to servo to a pose
    latched at the last mode switch, which cancelled the robot's half and stalled
    the arm short of the goal until the step limit. With the goal-directed user every
    blend must reach the true goal well within the 20 s limit."""
    env = gym.make("JacoSharedAutonomy-v0", user="goal_directed", max_episode_steps=300)
    policy = SharedAutonomyPolicy(NMPCExpert(config), make_rule())
    for seed in (0, 1, 2):
        obs, info = env.reset(seed=seed)
        for k in range(300):
            a, _ = policy.predict(obs, episode_start=np.array([k == 0]))
            obs, _, term, trunc, info = env.step(a)
            if term or trunc:
                break
        assert info["is_success"], f"seed {seed}: no success after {k + 1} steps"
        assert k + 1 < 240, f"seed {seed}: {k + 1} steps (12 s) is teleoperation speed"
