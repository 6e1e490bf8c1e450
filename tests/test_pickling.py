"""Policies pickle and deep-copy (``SubprocVecEnv``, Ray actors, saved wrappers): the
copy, taken mid-episode, acts bitwise like the original from then on."""

from __future__ import annotations

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest

import jaco_env  # noqa: F401
from policies.learning.learned import load_policy
from policies.nmpc_expert import NMPCExpert
from policies.registry import POLICIES
from policies.safety import SafetyFilter

SA = ("JacoSharedAutonomy-v0", {"user": "noisy"})
REVEALED = ("JacoSharedAutonomy-v0", {"user": "noisy", "reveal_goal": True})


def _copies_act_alike(policy, env_id, kwargs, before=12, after=20):
    """Run ``before`` steps, copy (pickle and deepcopy), then compare ``after`` steps;
    returns the original's actions after the copy."""
    env = gym.make(env_id, **kwargs)
    obs, _ = env.reset(seed=21)
    for i in range(before):
        action, _ = policy.predict(obs, episode_start=np.array([i == 0]))
        obs, *_ = env.step(action)
    copies = [pickle.loads(pickle.dumps(policy)), copy.deepcopy(policy)]
    actions = []
    for _ in range(after):
        action, _ = policy.predict(obs)
        for c in copies:
            np.testing.assert_array_equal(c.predict(obs)[0], action)
        actions.append(action)
        obs, *_ = env.step(action)
    env.close()
    return np.array(actions)


def test_the_nmpc_copy_keeps_its_warm_start():
    expert = NMPCExpert()
    _copies_act_alike(expert, "JacoReach-v0", {})
    env = gym.make("JacoReach-v0")
    obs, _ = env.reset(seed=21)
    for i in range(12):
        action, _ = expert.predict(obs, episode_start=np.array([i == 0]))
        obs, *_ = env.step(action)
    clone = pickle.loads(pickle.dumps(expert))
    action = expert.predict(obs)[0]
    np.testing.assert_array_equal(clone.predict(obs)[0], action)
    # what the copy carried matters: a fresh expert, cold, answers otherwise
    assert not np.array_equal(NMPCExpert().predict(obs)[0], action)


@pytest.mark.parametrize("name", sorted(POLICIES))
def test_every_registry_policy_pickles_and_acts_alike(name):
    spec = POLICIES[name]
    env_id, kwargs = REVEALED if spec.oracle else SA
    _copies_act_alike(spec.build(0.05), env_id, kwargs)


@pytest.mark.parametrize(
    "name,env",
    [
        ("dagger_reach", ("JacoReach-v0", {})),
        ("dagger_assist", SA),
        ("sac_her_reach_position", ("JacoReachPosition-v0", {})),
        ("ppo_reach_position", ("JacoReachPosition-v0", {})),
        ("residual_laggy_noisy", ("JacoSharedAutonomy-v0", {"user": "laggy+noisy"})),
    ],
)
def test_learned_policies_pickle_bare_and_behind_the_filter(name, env):
    _copies_act_alike(load_policy(name), *env, after=10)
    _copies_act_alike(SafetyFilter(load_policy(name)), *env, after=10)
