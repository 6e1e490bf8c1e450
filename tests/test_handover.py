"""The stall handover (policies.assist.handover): the wrapped rule acts until the user's
pushing makes no progress toward a clearly intended goal, then the robot's reach, until
the intent changes; the registry's hindsight entry wears it for reaching only."""

from __future__ import annotations

import copy
import dataclasses
import pickle

import gymnasium as gym
import numpy as np
import pytest

import jaco_env  # noqa: F401  (registers the environments)
from policies.assist.arbitration import (
    Arbitration,
    ArbitrationContext,
    ArbitrationStep,
    HindsightAssist,
)
from policies.assist.handover import StallHandover
from policies.core.observation import parse_observation
from policies.core.references import HoldReference
from policies.registry import POLICIES

SURE = np.array([0.95, 0.03, 0.02])
RULE_U = np.full(6, 0.1)
ROBOT_U = np.full(6, -0.2)


class Rule(Arbitration):
    name = "stub"

    def __init__(self):
        self.resets = 0

    def reset(self):
        self.resets += 1

    def step(self, context):
        return ArbitrationStep(RULE_U, 1.0, context.obs.twist, 0.0, 0.0, "ok")


class Robot:
    last_solve_time_s = last_feedback_time_s = 0.001
    last_status = "ok"

    def joint_velocities(self, obs, goal):
        return ROBOT_U


@pytest.fixture(scope="module")
def obs():
    env = gym.make("JacoSharedAutonomy-v0", user="goal_directed")
    return parse_observation(env.reset(seed=4)[0])


def _context(obs, belief=SURE, twist=(0.2, 0, 0, 0, 0, 0), ee_shift=(0.0, 0.0, 0.0)):
    o = dataclasses.replace(obs, twist=np.array(twist, float), ee_pos=obs.ee_pos + ee_shift)
    return ArbitrationContext(o, belief, int(np.argmax(belief)), Robot(), None, HoldReference())


def test_a_stall_with_a_clear_intent_goes_to_the_robot_until_the_intent_changes(obs):
    rule = StallHandover(Rule(), window_steps=20)
    for _ in range(20):  # the window fills: no verdict before it is full
        assert rule.step(_context(obs)).joint_velocities is RULE_U
    step = rule.step(_context(obs))
    assert step.joint_velocities is ROBOT_U and step.alpha == 0.0 and rule.handed_over == 0
    assert rule.step(_context(obs, twist=np.zeros(6))).joint_velocities is ROBOT_U
    other = np.array([0.03, 0.95, 0.02])  # the user changed its mind
    assert rule.step(_context(obs, belief=other)).joint_velocities is RULE_U
    assert rule.handed_over is None


@pytest.mark.parametrize(
    "case",
    ["progress", "idle stick", "unsure belief", "top goal changes"],
)
def test_no_handover_without_a_stall(obs, case):
    rule = StallHandover(Rule(), window_steps=10)
    toward = obs.goals[0][:3] - obs.ee_pos
    toward /= np.linalg.norm(toward)
    for i in range(40):
        kw = {}
        if case == "progress":  # 1 cm closer to the goal every 5 steps
            kw["ee_shift"] = 0.002 * i * toward
        elif case == "idle stick":
            kw["twist"] = np.zeros(6)
        elif case == "unsure belief":
            kw["belief"] = np.array([0.5, 0.3, 0.2])
        else:
            kw["belief"] = SURE if i % 8 < 4 else SURE[[1, 0, 2]]
        assert rule.step(_context(obs, **kw)).joint_velocities is RULE_U, i
    assert rule.handed_over is None


def test_reset_forgets_the_window_and_the_handover(obs):
    inner = Rule()
    rule = StallHandover(inner, window_steps=3)
    for _ in range(4):
        rule.step(_context(obs))
    assert rule.handed_over == 0
    rule.reset()
    assert rule.handed_over is None and inner.resets == 1
    assert rule.step(_context(obs)).joint_velocities is RULE_U


def test_it_is_the_wrapped_rule_by_name_and_attributes_and_copies():
    rule = StallHandover(HindsightAssist(agreement="angular"))
    assert rule.name == "hindsight" and rule.agreement == "angular"
    for clone in (pickle.loads(pickle.dumps(rule)), copy.deepcopy(rule)):
        assert clone.agreement == "angular" and clone.window_steps == 20


@pytest.mark.parametrize(
    "kwargs", [{"window_steps": 0}, {"window_steps": 2.5}, {"margin": -1}, {"progress_rad": np.nan}]
)
def test_bad_settings_are_refused(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        StallHandover(Rule(), **kwargs)


def test_the_registry_wraps_hindsight_for_reaching_not_for_the_pickup():
    reach = POLICIES["hindsight"].make(0.05, task="reach").arbitration
    pickup = POLICIES["hindsight"].make(0.05, task="pickup").arbitration
    assert isinstance(reach, StallHandover) and isinstance(reach.rule, HindsightAssist)
    assert isinstance(pickup, HindsightAssist) and pickup.agreement == "off"
