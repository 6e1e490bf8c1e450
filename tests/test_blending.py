"""Goal prediction and arbitration: the alpha = 1 / alpha = 0 limits reproduce
teleoperation and autonomous reaching exactly; the belief behaves."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import jaco_env  # noqa: F401  (registers the environments)
from jaco_env.users.joystick import JoystickInput
from jaco_env.users.models import UserModel
from policies.blending import (
    AutonomousPolicy,
    ConfidenceRamp,
    CostBlending,
    FixedAlpha,
    GoalPredictor,
    HindsightAssist,
    NMPCTeleopPolicy,
    PredictorConfig,
    PredictThenAct,
    SharedAutonomyPolicy,
    interpolate_weights,
    parse_observation,
)
from policies.nmpc_expert import MODE_PRESETS, NMPCExpert

STEPS = 80


@pytest.fixture(scope="module")
def config():
    return NMPCExpert().config


def _env(user="goal_directed", **kw):
    return gym.make("JacoSharedAutonomy-v0", user=user, **kw)


def _lockstep(policy_a, policy_b_fn, seed, steps=STEPS):
    """Run two identical envs side by side; ``policy_b_fn(obs, policy_a)`` gives env B's
    action. Returns both action sequences."""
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


@pytest.mark.parametrize(
    "make_arb", [lambda: FixedAlpha(1.0), lambda: CostBlending(FixedAlpha(1.0))]
)
def test_alpha_one_is_teleoperation(config, make_arb):
    sa = SharedAutonomyPolicy(NMPCExpert(config), make_arb())
    teleop = NMPCTeleopPolicy(NMPCExpert(config))

    def teleop_action(obs, _sa, k):
        return teleop.predict(obs, episode_start=np.array([k == 0]))[0]

    a, b = _lockstep(sa, teleop_action, seed=3)
    assert np.array_equal(a, b)
    assert all(h.alpha == 1.0 for h in sa.history)


@pytest.mark.parametrize(
    "make_arb", [lambda: FixedAlpha(0.0), lambda: CostBlending(FixedAlpha(0.0))]
)
def test_alpha_zero_is_autonomous_toward_predicted_goal(config, make_arb):
    sa = SharedAutonomyPolicy(NMPCExpert(config), make_arb())
    auto = AutonomousPolicy(NMPCExpert(config))

    def auto_action(obs, sa_policy, k):
        if k == 0:
            auto.reset()
        parsed = parse_observation(obs)
        goal = parsed.goals[sa_policy.history[-1].predicted_goal]
        u = auto.joint_velocities(parsed, goal)
        return np.append(u, parsed.finger_vel).astype(np.float32)

    a, b = _lockstep(sa, auto_action, seed=5)
    assert np.array_equal(a, b)
    assert len({h.predicted_goal for h in sa.history}) >= 1


def _belief_after(user, seed, steps=120):
    env = _env(user)
    teleop = NMPCTeleopPolicy(NMPCExpert())
    pred = GoalPredictor(seed=0)
    obs, info = env.reset(seed=seed)
    pred.reset(env.unwrapped.n_goals)
    dt = env.unwrapped.control_dt
    for k in range(steps):
        p = parse_observation(obs)
        pred.update(p.ee_pos, p.ee_quat, p.twist, p.goals, dt)
        a, _ = teleop.predict(obs, episode_start=np.array([k == 0]))
        obs, _, term, _, info = env.step(a)
        if term:
            break
    return pred.belief, info["true_goal_index"]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_belief_converges_for_goal_directed_user(seed):
    belief, true_goal = _belief_after("goal_directed", seed)
    assert int(np.argmax(belief)) == true_goal
    assert belief[true_goal] > 0.9
    assert belief.max() <= 0.99 + 1e-12


class IdleUser(UserModel):
    """Never touches the joystick."""

    def reset(self, rng, *, goal_index=0, n_goals=1, dt_s):
        self._goal = goal_index

    def act(self, view):
        return JoystickInput()

    @property
    def goal_index(self):
        return self._goal

    @goal_index.setter
    def goal_index(self, value):
        self._goal = value


def test_belief_stays_spread_without_input():
    env = gym.make("JacoSharedAutonomy-v0", user=IdleUser())
    policy = SharedAutonomyPolicy(NMPCExpert(), ConfidenceRamp())
    obs, _ = env.reset(seed=0)
    for k in range(40):
        a, _ = policy.predict(obs, episode_start=np.array([k == 0]))
        obs, *_ = env.step(a)
    belief = policy.history[-1].belief
    np.testing.assert_allclose(belief, np.full(3, 1 / 3))
    assert policy.history[-1].alpha == 1.0  # no confidence, no assistance


def test_predictor_update_rules():
    pred = GoalPredictor(PredictorConfig(rationality_per_s=50.0), seed=1)
    goals = np.array([[0.5, 0, 0.1, 1, 0, 0, 0], [-0.5, 0, 0.1, 1, 0, 0, 0]], dtype=float)
    pred.reset(2)
    ee, q = np.array([0.0, 0.0, 0.1]), np.array([1.0, 0, 0, 0])
    np.testing.assert_allclose(
        pred.advantages(ee, q, [0.2, 0, 0, 0, 0, 0], goals, 0.05)[0], 0.0, atol=1e-12
    )
    for _ in range(200):
        b = pred.update(ee, q, np.array([0.2, 0, 0, 0, 0, 0]), goals, 0.05)
    assert b[0] == pytest.approx(0.99) and b.sum() == pytest.approx(1.0)
    assert pred.predicted_goal == 0
    # seeded and resettable: ties broken the same way for the same seed
    picks = []
    for _ in range(2):
        pred.reset(5, seed=7)
        picks.append(pred.predicted_goal)
    assert picks[0] == picks[1]
    np.testing.assert_allclose(pred.belief, np.full(5, 0.2))


def test_arbitration_rules():
    ramp = ConfidenceRamp()
    assert ramp.alpha(np.full(3, 1 / 3)) == 1.0
    assert ramp.alpha(np.array([0.9, 0.05, 0.05])) == pytest.approx(0.3)
    pta = PredictThenAct()
    assert pta.alpha(np.array([0.6, 0.3, 0.1])) == 1.0
    assert pta.alpha(np.array([0.8, 0.1, 0.1])) == 0.0
    with pytest.raises(ValueError):
        FixedAlpha(1.5)
    robot, user = MODE_PRESETS["autonomous_fast"], MODE_PRESETS["position"]
    assert interpolate_weights(robot, user, 0.0) == robot
    assert interpolate_weights(robot, user, 1.0) == user
    mid = interpolate_weights(robot, user, 0.5)
    assert mid.stage[6] == pytest.approx(np.sqrt(robot.stage[6] * user.stage[6]))


def test_hindsight_assists_toward_the_goal():
    env = _env()
    policy = SharedAutonomyPolicy(NMPCExpert(), HindsightAssist())
    obs, info = env.reset(seed=0)
    start = parse_observation(obs).goals[info["true_goal_index"]][:3]
    d0 = np.linalg.norm(parse_observation(obs).ee_pos - start)
    for k in range(60):
        a, _ = policy.predict(obs, episode_start=np.array([k == 0]))
        obs, *_ = env.step(a)
    d1 = np.linalg.norm(parse_observation(obs).ee_pos - start)
    assert d1 < d0
    assert all(0.0 <= h.alpha <= 1.0 for h in policy.history)


@pytest.mark.parametrize(
    "make_arb",
    [
        lambda: FixedAlpha(0.5),
        lambda: ConfidenceRamp(),
        lambda: PredictThenAct(),
        lambda: CostBlending(),
    ],
    ids=["fixed", "ramp", "predict_then_act", "cost_blend"],
)
def test_blending_reaches_the_goal_without_stalling(config, make_arb):
    """Regression: the teleoperation half of a policy blend used to servo to a pose
    latched at the last mode switch, which cancelled the robot's half and stalled
    the arm short of the goal until the step limit. With the goal-directed user every
    blend must reach the true goal well within the 20 s limit."""
    env = gym.make("JacoSharedAutonomy-v0", user="goal_directed", max_episode_steps=300)
    policy = SharedAutonomyPolicy(NMPCExpert(config), make_arb())
    for seed in (0, 1, 2):
        obs, info = env.reset(seed=seed)
        for k in range(300):
            a, _ = policy.predict(obs, episode_start=np.array([k == 0]))
            obs, _, term, trunc, info = env.step(a)
            if term or trunc:
                break
        assert info["is_success"], f"seed {seed}: no success after {k + 1} steps"
        assert k + 1 < 240, f"seed {seed}: {k + 1} steps (12 s) is teleoperation speed"


def test_vectorised_geometry_matches_the_scalar_one():
    from jaco_env.kinematics import rotation_error
    from policies.blending import ApproachConfig, approach_target, approach_targets, rotation_errors

    rng = np.random.default_rng(0)
    goals = rng.normal(size=(4, 7))
    goals[:, 3:] /= np.linalg.norm(goals[:, 3:], axis=1, keepdims=True)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    ref = np.array([rotation_error(g[3:], q) for g in goals])
    np.testing.assert_allclose(rotation_errors(goals[:, 3:], q), ref, atol=1e-10)
    np.testing.assert_allclose(rotation_errors(np.array([q]), q), np.zeros((1, 3)), atol=1e-15)
    cfg = ApproachConfig()
    p = np.array([0.1, -0.2, 0.3])
    many = approach_targets(p, q, goals, cfg)
    for g, t in zip(goals, many, strict=True):
        np.testing.assert_allclose(approach_target(p, q, g, cfg), t, atol=1e-12)
