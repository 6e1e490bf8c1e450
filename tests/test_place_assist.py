"""The place task's assistance (:mod:`policies.assist.place_assist`): its stages on
scripted observations, and the assisted user placing its object."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import jaco_env  # noqa: F401  (registers the environments)
from jaco_env.kinematics import quat_z_axis
from policies.assist.place_assist import PLACE_ASSIST_STAGES, PlaceAssist, PlaceAssistConfig
from policies.assist.placing import place_pose
from policies.assist.tasks import PlaceTaskAssist, task_assist
from policies.core.observation import parse_observation

GOAL = 0


class Scripted:
    """A place observation of a real reset whose hand, lift and stick a test sets."""

    def __init__(self, seed: int = 5):
        env = gym.make("JacoSharedAutonomy-v0", task="place", user="goal_directed")
        self.raw, _ = env.reset(seed=seed)
        self.parsed = parse_observation(self.raw)
        self.n = len(self.parsed.goals)
        self.spot = np.asarray(self.raw["place_target"], dtype=float)
        self.belief = np.eye(self.n)[GOAL]

    def __call__(self, assist, *, lift=0.0, held=True, ee=None, up=0.0, finger=0.0):
        raw = dict(self.raw)
        contacts = np.zeros(3 * self.n)
        contacts[3 * GOAL : 3 * GOAL + 3] = 1.0 if held else 0.0
        lifts = np.zeros(self.n)
        lifts[GOAL] = lift
        raw["candidate_contacts"], raw["candidate_lift_m"] = contacts, lifts
        twist = np.zeros(6)
        twist[2] = up
        ee = self.parsed.ee_pos if ee is None else np.asarray(ee, dtype=float)
        obs = dataclasses.replace(self.parsed, ee_pos=ee, twist=twist, finger_vel=finger)
        return assist.step(raw, obs, self.belief, GOAL)

    def over_spot(self, height: float) -> np.ndarray:
        pose = place_pose(self.parsed.goals[GOAL], self.spot)
        return np.array([pose[0], pose[1], pose[2] + height])


@pytest.fixture
def scripted():
    return Scripted()


def _to_lower(scripted, assist, steps: int = 6):
    for _ in range(steps):
        scripted(assist, lift=0.3, ee=scripted.over_spot(0.3), up=-0.2)


def test_the_task_registry_gives_the_place_assistance():
    assert isinstance(task_assist("place"), PlaceTaskAssist)


def test_the_carry_works_for_the_object_in_the_hand_and_never_pulls_down(scripted):
    assist = PlaceAssist(dt_s=0.05)
    step = scripted(assist, lift=0.0, held=False)
    assert assist.stage == "pick" and not step.lifting
    high = scripted.over_spot(0.4) + np.array([0.2, 0.0, 0.0])
    step = scripted(assist, lift=0.35, ee=high)
    assert assist.stage == "carry" and step.lifting and step.goal_index == GOAL
    # every candidate's row is the carry's target, at the EE's height or higher
    assert np.allclose(step.goals, step.goals[0]) and step.goals[0][2] >= high[2] - 1e-12
    assert step.finger_velocity > 0  # the fingers keep closing in the carry
    low = scripted.over_spot(0.02) + np.array([0.2, 0.0, 0.0])
    step = scripted(assist, lift=0.02, ee=low)
    assert np.allclose(step.goals[0][:2], low[:2])  # climbs in place first, near the table


def test_the_set_down_waits_for_the_users_push_down_over_the_spot(scripted):
    assist = PlaceAssist(dt_s=0.05)
    far = scripted.over_spot(0.3) + np.array([0.05, 0.0, 0.0])
    for _ in range(20):
        scripted(assist, lift=0.3, ee=far, up=-0.2)  # pushing down away from the spot
    assert assist.stage == "carry"
    for _ in range(20):
        scripted(assist, lift=0.3, ee=scripted.over_spot(0.3))  # over it, the stick idle
    assert assist.stage == "carry"
    _to_lower(scripted, assist)
    assert assist.stage == "lower"


def test_the_set_down_never_opens_the_hand_in_the_air(scripted):
    assist = PlaceAssist(dt_s=0.05)
    _to_lower(scripted, assist)
    for _ in range(200):  # 10 s hung at 5 cm, the user idle: no timeout release
        step = scripted(assist, lift=0.05, ee=scripted.over_spot(0.05))
        assert assist.stage == "lower" and step.finger_velocity > 0 and not step.grasping
    for _ in range(6):  # the user lifts it again: back to the carry
        scripted(assist, lift=0.05, ee=scripted.over_spot(0.05), up=0.2)
    assert assist.stage == "carry"


def test_release_then_withdraw_along_the_approach_axis(scripted):
    cfg = PlaceAssistConfig()
    assist = PlaceAssist(cfg, dt_s=0.05)
    _to_lower(scripted, assist)
    step = scripted(assist, lift=0.004, ee=scripted.over_spot(0.0))
    assert assist.stage == "release"
    assert step.finger_velocity < 0 and step.grasping  # opens, the arm held still
    set_down = step.goals[GOAL].copy()
    step = scripted(assist, lift=0.0, held=False, finger=0.7)
    assert step.finger_velocity == 0.7  # the user's finger command wins
    for _ in range(20):
        step = scripted(assist, lift=0.0, held=False)
    assert assist.stage == "withdraw" and not step.grasping and step.finger_velocity < 0
    back = set_down[:3] - cfg.withdraw_m * quat_z_axis(set_down[3:7])
    assert np.allclose(step.goals[GOAL][:3], back + np.array([0.0, 0.0, cfg.withdraw_up_m]))


def test_a_grasp_lost_in_the_carry_goes_back_to_the_pick(scripted):
    assist = PlaceAssist(dt_s=0.05)
    scripted(assist, lift=0.2)
    assert assist.stage == "carry"
    scripted(assist, lift=0.0, held=False)
    assert assist.stage == "pick"


def test_bad_config_raises():
    with pytest.raises(ValueError, match="over_m must be a positive number"):
        PlaceAssistConfig(over_m=0.0)


def test_the_assisted_user_places_its_object_sooner_and_safely():
    from policies.registry import POLICIES

    efforts, stages = {}, []
    for name in ("teleop", "hindsight"):
        env = gym.make(
            "JacoSharedAutonomy-v0", task="place", user="goal_directed", max_episode_steps=800
        )
        policy = POLICIES[name].make(env.unwrapped.control_dt, task="place")
        obs, info = env.reset(seed=1)
        start, done = True, False
        while not done:
            action, _ = policy.predict(obs, episode_start=np.array([start]))
            start = False
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            keys = ("violation_ground", "violation_joint_limits", "violation_speed")
            assert not any(info[k] for k in keys)
            stage = getattr(getattr(policy, "task_assist", None), "stage", None)
            if name == "hindsight" and (not stages or stages[-1] != stage):
                stages.append(stage)
        assert info["is_success"] and not info["is_wrong_goal"], name
        assert not info["objects_knocked_over"] and not info["object_dropped"]
        efforts[name] = info["user_effort_s"]
    assert stages == list(PLACE_ASSIST_STAGES)
    assert efforts["hindsight"] < 0.6 * efforts["teleop"]
