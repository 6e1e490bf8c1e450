"""The arbitration rules as strategies: each ``step`` returns a bounded command and a
record; the alpha limits are the two baselines; the rules' alpha from the belief."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import jaco_env  # noqa: F401  (registers the environments)
from jaco_env.kinematics import rotation_error, rotation_errors
from policies.assist import arbitration as arb
from policies.assist.arbitration import TWIST_SCALE, ArbitrationContext, FixedAlpha, HindsightAssist
from policies.assist.sides import AutonomousPolicy, NMPCTeleopPolicy
from policies.core.observation import parse_observation
from policies.core.references import (
    ApproachConfig,
    HoldReference,
    approach_target,
    approach_targets,
)
from policies.nmpc_expert import MODE_PRESETS, NMPCExpert

BELIEF = np.array([0.7, 0.2, 0.1])
RULES = {
    "fixed": FixedAlpha(0.5),
    "ramp": arb.ConfidenceRamp(),
    "predict_then_act": arb.PredictThenAct(),
    "cost_blend": arb.CostBlending(),
    "hindsight": HindsightAssist(),
}


@pytest.fixture(scope="module")
def config():
    return NMPCExpert().config


@pytest.fixture(scope="module")
def observations(config):
    """Parsed observations of a teleoperated episode's first 20 steps (idle, a mode
    switch, then rotating)."""
    env = gym.make("JacoSharedAutonomy-v0", user="goal_directed")
    teleop = NMPCTeleopPolicy(NMPCExpert(config))
    obs, _ = env.reset(seed=0)
    out = []
    for k in range(20):
        out.append(parse_observation(obs))
        action, _ = teleop.predict(obs, episode_start=np.array([k == 0]))
        obs, *_ = env.step(action)
    assert any(np.any(p.twist) for p in out)
    return out


def _sides(config, with_user: bool):
    robot = AutonomousPolicy(NMPCExpert(config))
    user = NMPCTeleopPolicy(NMPCExpert(config)) if with_user else None
    return robot, user, HoldReference()


def _steps(rule, config, observations):
    """``rule.step`` over the observations, with fresh sides; returns the steps and the
    contexts."""
    robot, user, hold = _sides(config, rule.needs_user_nmpc)
    contexts = [ArbitrationContext(p, BELIEF, 0, robot, user, hold) for p in observations]
    return [rule.step(c) for c in contexts], contexts


@pytest.mark.parametrize("rule", RULES.values(), ids=RULES.keys())
def test_each_rule_steps_within_the_bounds(rule, config, observations, robot):
    assert rule.needs_user_nmpc == isinstance(rule, arb.BlendRule)
    steps, _ = _steps(rule, config, observations)
    for s in steps:
        assert isinstance(s, arb.ArbitrationStep)
        assert s.joint_velocities.shape == (6,) and s.reference_twist.shape == (6,)
        assert np.all(s.joint_velocities >= robot.joint_vel_low - 1e-9)
        assert np.all(s.joint_velocities <= robot.joint_vel_high + 1e-9)
        assert 0.0 <= s.alpha <= 1.0
        assert s.solver_status in ("ok", "slack_active", "target_unreachable")
        assert 0.0 <= s.feedback_time_s <= s.solve_time_s


def test_policy_blending_needs_the_user_side(config, observations):
    robot, _, hold = _sides(config, with_user=False)
    with pytest.raises(ValueError, match="user"):
        FixedAlpha(0.5).step(ArbitrationContext(observations[0], BELIEF, 0, robot, None, hold))


def test_fixed_alpha_one_is_pure_teleoperation(config, observations):
    steps, _ = _steps(FixedAlpha(1.0), config, observations)
    teleop = NMPCTeleopPolicy(NMPCExpert(config))
    for s, p in zip(steps, observations, strict=True):
        assert np.array_equal(s.joint_velocities, teleop.joint_velocities(p))
        assert s.alpha == 1.0
        assert np.array_equal(s.reference_twist, p.twist)


def test_fixed_alpha_zero_is_the_autonomous_policy(config, observations):
    steps, contexts = _steps(FixedAlpha(0.0), config, observations)
    auto = AutonomousPolicy(NMPCExpert(config))
    for s, c in zip(steps, contexts, strict=True):
        assert np.array_equal(s.joint_velocities, auto.joint_velocities(c.obs, c.goal))
        assert s.alpha == 0.0


def test_hindsight_alpha_is_the_users_share_of_the_twists(config, observations):
    rule = HindsightAssist()
    steps, contexts = _steps(rule, config, observations)
    for s, c in zip(steps, contexts, strict=True):
        assist = rule.assistance(c.obs, c.belief, c.robot.approach)
        assert s.alpha == rule.user_share(c.obs.twist, assist)
        # the reference stops at the stick's full scale with no lead of the top goal and
        # at the arm's EE speed limits (twice that) with a sure belief, or where the
        # user's turn and the assistance's agree
        consensus = rule.consensus(rule.goal_twists(c.obs, c.robot.approach), c.belief)
        linear, angular = rule.block_scales(c.obs.twist, assist, c.belief, consensus)
        for cap in (linear, angular):
            assert rule.reference_scale(c.belief) <= cap <= rule.speed_scale
        assert np.linalg.norm(s.reference_twist[:3]) <= linear * TWIST_SCALE[0] + 1e-12
        assert np.linalg.norm(s.reference_twist[3:]) <= angular * TWIST_SCALE[3] + 1e-12
    assert rule.reference_scale(np.array([0.5, 0.5, 0.0])) == 1.0
    assert rule.reference_scale(np.array([1.0, 0.0, 0.0])) == rule.speed_scale == 2.0
    assert rule.reference_scale(np.array([0.6, 0.2, 0.2])) == pytest.approx(1.4)
    for bad in (-1.0, float("nan")):
        with pytest.raises(ValueError, match="speed_scale"):
            HindsightAssist(speed_scale=bad)
    share = HindsightAssist.user_share
    full_linear, full_angular = np.zeros(6), np.zeros(6)
    full_linear[0], full_angular[3] = TWIST_SCALE[0], TWIST_SCALE[3]
    assert share(np.zeros(6), np.zeros(6)) == 1.0
    assert share(full_linear, np.zeros(6)) == 1.0
    assert share(np.zeros(6), full_angular) == 0.0
    assert share(full_linear, full_angular) == pytest.approx(0.5)  # normalised per block


def test_hindsight_lifts_the_cap_where_the_user_and_the_assistance_agree():
    rule, unsure = HindsightAssist(agreement="angular"), np.full(3, 1 / 3)
    turn = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.4])
    # the user's turn and the assistance's agree: the angular block may go at the arm's
    # speed before the belief is sure; the linear block, outside "angular", stays at
    # the stick's scale
    assert rule.block_scales(turn, np.r_[0.1, 0, 0, 0, 0, 0.3], unsure) == (1.0, 2.0)
    assert rule.block_scales(turn, np.r_[0, 0, 0, 0, 0.3, 0.3], unsure)[1] == pytest.approx(
        1.0 + np.cos(np.pi / 4)
    )
    assert rule.block_scales(turn, -turn, unsure) == (1.0, 1.0)  # opposed: no lift
    assert rule.block_scales(turn, -turn, unsure, consensus=(1.0, 0.5)) == (1.0, 1.5)
    linear = np.r_[0.2, 0, 0, 0, 0, 0]
    assert rule.block_scales(linear, linear, unsure) == (1.0, 1.0)
    both = HindsightAssist()
    assert both.agreement == "both"
    assert both.block_scales(linear, linear, unsure) == (2.0, 1.0)
    off = HindsightAssist(agreement="off")  # the rule before: the belief alone
    assert off.block_scales(turn, turn, unsure, consensus=(1.0, 1.0)) == (1.0, 1.0)
    sure = np.array([1.0, 0.0, 0.0])
    assert off.block_scales(turn, -turn, sure) == (2.0, 2.0)
    with pytest.raises(ValueError, match="agreement must be one of"):
        HindsightAssist(agreement="angles")


def test_the_goals_consensus_is_one_when_their_twists_are_parallel():
    rule, belief = HindsightAssist(), np.array([0.5, 0.3, 0.2])
    parallel = np.array([[1.0, 0, 0, 0, 0, 2], [3.0, 0, 0, 0, 0, 1], [0.5, 0, 0, 0, 0, 4]])
    assert rule.consensus(parallel, belief) == pytest.approx((1.0, 1.0))
    split = parallel.copy()
    split[1, :3] = [-3.0, 0, 0]  # the second goal lies the other way
    lin, ang = rule.consensus(split, belief)
    assert lin == pytest.approx(abs(0.5 - 0.9 + 0.1) / (0.5 + 0.9 + 0.1)) and ang == 1.0
    assert HindsightAssist(agreement="angular").consensus(split, belief)[0] == 0.0
    assert HindsightAssist(agreement="off").consensus(parallel, belief) == (0.0, 0.0)


def test_hindsight_off_clips_each_goal_at_the_sticks_scale(observations):
    p = observations[0]
    for rule in (HindsightAssist(agreement="off"), HindsightAssist()):
        for g in range(len(p.goals)):
            assist = rule.assistance(p, np.eye(len(p.goals))[g], ApproachConfig())
            cap = 1.0 if rule.agreement == "off" else rule.speed_scale
            assert np.linalg.norm(assist[:3]) <= cap * TWIST_SCALE[0] + 1e-12
            assert np.linalg.norm(assist[3:]) <= cap * TWIST_SCALE[3] + 1e-12


def test_hindsight_leaves_the_last_centimetres_to_the_users_stick(observations):
    p = observations[0]
    belief = np.eye(len(p.goals))[0]
    near = dataclasses.replace(p, ee_pos=p.goals[0, :3] + np.array([0.03, 0.0, 0.0]))
    idle = dataclasses.replace(near, twist=np.zeros(6))
    rule = HindsightAssist()
    assert np.all(rule.assistance(idle, belief, ApproachConfig())[:3] == 0.0)
    pushing = dataclasses.replace(near, twist=np.r_[-0.1, 0, 0, 0, 0, 0])
    assert np.any(rule.assistance(pushing, belief, ApproachConfig())[:3] != 0.0)
    assert np.any(HindsightAssist(idle_hold_m=0.0).assistance(idle, belief, ApproachConfig())[:3])
    far = dataclasses.replace(idle, ee_pos=p.goals[0, :3] + np.array([0.2, 0.0, 0.0]))
    assert np.any(rule.assistance(far, belief, ApproachConfig())[:3] != 0.0)


def test_the_pickup_entry_of_hindsight_keeps_the_cap_on_the_belief():
    from policies.registry import POLICIES

    assert POLICIES["hindsight"].make(0.05, task="reach").arbitration.agreement == "both"
    pickup = POLICIES["hindsight"].make(0.05, task="pickup").arbitration
    assert pickup.agreement == "off" and pickup.idle_hold_m == 0.0


def test_hindsight_assists_toward_the_believed_goal(observations):
    p = observations[0]
    for g in range(len(p.goals)):
        belief = np.eye(len(p.goals))[g]
        assist = HindsightAssist().assistance(p, belief, ApproachConfig())
        target = approach_target(p.ee_pos, p.ee_quat, p.goals[g], ApproachConfig())
        assert assist[:3] @ (target[:3] - p.ee_pos) > 0.0


def test_alpha_from_the_belief():
    uniform = np.full(3, 1 / 3)
    ramp = arb.ConfidenceRamp()
    assert ramp.alpha(uniform) == 1.0
    assert ramp.alpha(np.array([0.9, 0.05, 0.05])) == pytest.approx(0.3)
    pta = arb.PredictThenAct()
    assert pta.alpha(np.array([0.6, 0.3, 0.1])) == 1.0
    assert pta.alpha(np.array([0.8, 0.1, 0.1])) == 0.0
    assert arb.CostBlending(FixedAlpha(0.25)).alpha(uniform) == 0.25
    assert FixedAlpha().alpha(uniform) == 0.5
    with pytest.raises(ValueError):
        FixedAlpha(1.5)
    with pytest.raises(ValueError):
        arb.ConfidenceRamp(c0_times_uniform=1.2, c1_times_uniform=1.1)


def test_interpolate_weights_is_geometric_with_exact_ends():
    robot, user = MODE_PRESETS["autonomous_fast"], MODE_PRESETS["position"]
    assert arb.interpolate_weights(robot, user, 0.0) == robot
    assert arb.interpolate_weights(robot, user, 1.0) == user
    mid = arb.interpolate_weights(robot, user, 0.5)
    assert mid.stage[6] == pytest.approx(np.sqrt(robot.stage[6] * user.stage[6]))


def test_vectorised_geometry_matches_the_scalar_one():
    """The one-pass forms that the assistance uses for every goal at once."""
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
