"""One way from observation to action: every policy's SB3 ``predict`` comes from
``policies.core.policy.Policy``, which handles batches, ``episode_start`` and bad input
once."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import jaco_env  # noqa: F401
from policies.assist.arbitration import HindsightAssist
from policies.assist.grasping import PickUpExpert
from policies.assist.sides import AutonomousPolicy, NMPCTeleopPolicy, ThesisTeleopPolicy
from policies.blending import SharedAutonomyPolicy
from policies.core.policy import Policy
from policies.learning.experts import JointPController, StatelessExpert
from policies.learning.intent_obs import IntentPolicy
from policies.learning.mlp import MLPPolicy
from policies.nmpc_expert import NMPCExpert
from policies.teleop import TeleopPolicy


def _stack(*obs):
    return {k: np.stack([o[k] for o in obs]) for k in obs[0]}


def test_the_package_policies_share_the_base():
    for cls in (
        TeleopPolicy,
        NMPCTeleopPolicy,
        AutonomousPolicy,
        ThesisTeleopPolicy,
        SharedAutonomyPolicy,
        PickUpExpert,
        StatelessExpert,
        JointPController,
        IntentPolicy,
        MLPPolicy,
        NMPCExpert,
    ):
        assert issubclass(cls, Policy), cls
        assert "predict" not in vars(cls), f"{cls.__name__} writes its own predict"


def test_a_stateless_policy_answers_a_batch_row_by_row():
    env = gym.make("JacoTeleop-v0")
    a, _ = env.reset(seed=1)
    b, _ = env.reset(seed=2)
    policy = TeleopPolicy()
    one, state = policy.predict(a, state="kept")
    assert one.shape == (7,) and one.dtype == np.float32 and state == "kept"
    both, _ = policy.predict(_stack(a, b))
    assert both.shape == (2, 7) and both.dtype == np.float32
    np.testing.assert_array_equal(both[0], one)
    np.testing.assert_array_equal(both[1], policy.predict(b)[0])


def test_a_stateful_policy_takes_one_episode_and_resets_on_episode_start():
    env = gym.make("JacoSharedAutonomy-v0")
    obs, _ = env.reset(seed=3)
    policy = SharedAutonomyPolicy(NMPCExpert(), HindsightAssist())
    first, _ = policy.predict(obs, episode_start=np.array([True]))
    assert len(policy.history) == 1
    policy.predict(obs)
    assert len(policy.history) == 2
    again, _ = policy.predict(obs, episode_start=True)  # a new episode: reset first
    assert len(policy.history) == 1
    np.testing.assert_array_equal(again, first)
    # A batch of one is one observation with a leading dimension; a larger batch is
    # refused with what to do instead.
    batched, _ = policy.predict(_stack(obs), episode_start=np.array([True]))
    assert batched.shape == (1, 7)
    np.testing.assert_array_equal(batched[0], first)
    with pytest.raises(ValueError, match="one policy per env"):
        policy.predict(_stack(obs, obs))


def test_a_policy_with_a_saved_memory_keeps_one_per_row():
    # The NMPC: row i of a batch continues row i's warm start, whatever the other rows
    # did; the same as one expert per env.
    env = gym.make("JacoReach-v0")
    a, _ = env.reset(seed=1)
    b, _ = env.reset(seed=2)
    batched, single_a, single_b = NMPCExpert(), NMPCExpert(), NMPCExpert()
    start = np.array([True, True])
    for _ in range(3):
        both, _ = batched.predict(_stack(a, b), episode_start=start)
        start = np.array([False, False])
        np.testing.assert_array_equal(both[0], single_a.predict(a)[0])
        np.testing.assert_array_equal(both[1], single_b.predict(b)[0])
        a = {**a, "observation": a["observation"] + 1e-3}
        b = {**b, "observation": b["observation"] + 1e-3}


def test_bad_input_is_named():
    policy = TeleopPolicy()
    with pytest.raises(TypeError, match="dict observation"):
        policy.predict(np.zeros(28))
    with pytest.raises(KeyError, match=r"missing \['observation'\]"):
        policy.predict({"user_command": np.zeros(16)})
    with pytest.raises(ValueError, match=r"\(n,\) or \(B, n\)"):
        policy.predict({"observation": np.zeros((1, 2, 28)), "user_command": np.zeros(16)})
    with pytest.raises(ValueError, match="episode"):
        SharedAutonomyPolicy(NMPCExpert(), HindsightAssist()).predict(
            {"observation": np.zeros((3, 28)), "candidate_goals": np.zeros((3, 21))}
        )
