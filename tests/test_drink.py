"""``JacoDrink-v0`` and ``task="drink"``: the person and the rim, the success rule (the
rim held at the mouth 2 s, upright, nothing touching the person) with scripted
failures of each kind (tilted, pushed into the face, dropped, too fast near the face),
the reward, the NMPC drink expert (its phases in order, every constraint and the task's
safety kept), the goal-directed user's drink by joystick, and the NMPC pieces the task
added (the EE speed cap near the face, the whole arm's points)."""

from __future__ import annotations

import math

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import jaco_env  # noqa: F401  (registers the environments)
from jaco_env.tasks.drink import (
    FACE_YAW_RAD,
    HEAD_RADIUS_M,
    MIN_GOAL_DISTANCE_M,
    MOUTH_RANGE_M,
    PERSON_ROWS,
    RIMS,
    drink_pose,
    face_direction,
)
from policies.assist.drinking import DRINK_PHASES, DrinkExpert
from tests.conftest import compute_reward_matches_steps

VIOLATIONS = ("violation_ground", "violation_joint_limits", "violation_speed")
SAFETY = (*VIOLATIONS, "violation_face_speed", "violation_head_contact")


def _expert_until(seed: int, phase: str, extra_steps: int = 0):
    """The env and last observation once the expert has been in ``phase`` for
    ``extra_steps`` steps."""
    env = gym.make("JacoDrink-v0")
    expert = DrinkExpert(env.unwrapped.control_dt)
    obs, _ = env.reset(seed=seed)
    left = None
    for _ in range(1200):
        action, _ = expert.predict(obs, deterministic=True)
        if expert.phase == phase and left is None:
            left = extra_steps
        if left is not None:
            if left == 0:
                return env, obs, expert
            left -= 1
        obs = env.step(action)[0]
    raise AssertionError(f"the expert never reached {phase}")


@pytest.fixture(scope="module")
def drink_episode():
    """One expert episode (seed 4, 500 steps): its infos, phases and final env."""
    env = gym.make("JacoDrink-v0", max_episode_steps=500)
    expert = DrinkExpert(env.unwrapped.control_dt)
    obs, info = env.reset(seed=4)
    infos, phases = [info], []
    done = False
    while not done:
        action, _ = expert.predict(obs, deterministic=True)
        phases.append(expert.phase)
        obs, _, terminated, truncated, info = env.step(action)
        infos.append(info)
        done = terminated or truncated
    return env, infos, phases


def test_the_person_is_drawn_in_range_and_shown_in_the_observation():
    env = gym.make("JacoDrink-v0")
    for seed in range(4):
        obs, info = env.reset(seed=seed)
        task = env.unwrapped.task
        for value, (low, high) in zip(obs["mouth"], MOUTH_RANGE_M, strict=True):
            assert low - 1e-9 <= value <= high + 1e-9
        assert np.linalg.norm(obs["face_direction"]) == pytest.approx(1.0)
        assert obs["face_direction"][2] == 0.0
        assert abs(task.face_yaw_rad) <= FACE_YAW_RAD
        np.testing.assert_allclose(obs["face_direction"], face_direction(task.face_yaw_rad))
        # the mouth lies on the head sphere, in front of its centre along the face
        to_mouth = obs["mouth"] - task.head
        assert np.linalg.norm(to_mouth) == pytest.approx(HEAD_RADIUS_M, abs=5e-4)
        assert to_mouth @ obs["face_direction"] > 0.08
        rows = obs["obstacles"].reshape(-1, 5)
        np.testing.assert_allclose(rows[-PERSON_ROWS:], task.person_obstacles())
        assert rows[-2, 4] == HEAD_RADIUS_M and rows[-2, 2] == rows[-2, 3]
        assert info["target_object"] == "cup" and not info["is_success"]
        cup = obs["object_pose"][:2]
        assert np.linalg.norm(obs["mouth"][:2] - cup) >= MIN_GOAL_DISTANCE_M
        # the drink pose and the pose in front of it are reachable
        assert env.unwrapped.solve_ik(task.drink_pose()) is not None


def test_the_drink_pose_puts_the_rim_its_gap_in_front_of_the_mouth():
    mouth, face = np.array([-0.4, -0.16, 0.41]), face_direction(0.2)
    for name, (radius, height) in RIMS.items():
        pose = drink_pose(mouth, face, name, 0.01, 0.012)
        centre = pose[:3] - (0.0, 0.0, 0.01)
        # the rim's point toward the mouth
        rim = centre + np.array([0.0, 0.0, height]) - radius * face
        np.testing.assert_allclose(rim, mouth + 0.012 * face, atol=1e-12)
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, pose[3:7])
        approach, up = rot.reshape(3, 3)[:, 2], rot.reshape(3, 3)[:, 1]
        np.testing.assert_allclose(up, (0.0, 0.0, 1.0), atol=1e-12)  # the cup upright
        # the approach leans into the face, so the palm behind it leans away
        assert approach @ face == pytest.approx(-math.sin(0.5), abs=1e-9)


def test_the_expert_brings_the_rim_to_the_mouth_in_phase_order(drink_episode):
    env, infos, phases = drink_episode
    order = [p for i, p in enumerate(phases) if i == 0 or phases[i - 1] != p]
    assert order == ["approach", "close", "lift", "carry", "offer", "hold"]
    assert set(order) <= set(DRINK_PHASES)
    final = infos[-1]
    assert final["is_success"] and final["is_grasped"] and final["drink_held_s"] >= 2.0
    assert final["rim_mouth_distance_m"] < 0.02
    assert final["carry_tilt_max_rad"] < math.radians(5.0)
    assert not final["head_contacted"] and not final["object_dropped"]
    for info in infos:
        assert not any(info[k] for k in SAFETY)
        if info["face_distance_m"] < 0.15:
            assert info["ee_speed_mps"] <= 0.1
    assert any(i["face_distance_m"] < 0.15 for i in infos)  # it did come near the face
    first = next(k for k, i in enumerate(infos) if i["is_success"])
    held = next(k for k, i in enumerate(infos) if i["is_at_mouth"])
    assert (first - held) * env.unwrapped.control_dt == pytest.approx(2.0, abs=0.051)


def test_a_cup_tilted_in_the_carry_fails_for_good():
    env, _, _ = _expert_until(4, "carry", 10)
    info = None
    for _ in range(25):  # turn the last wrist joint: the hand, and the cup, roll
        info = env.step(np.r_[np.zeros(4), 0.8, 0.0, 1.0])[-1]
    assert info["is_grasped"] and info["is_tilted"]
    assert info["carry_tilt_max_rad"] >= math.radians(15.0)
    assert not info["is_success"]


def test_an_arm_pushed_into_the_face_is_flagged_and_fails():
    env, _, _ = _expert_until(4, "hold", 5)
    u = env.unwrapped
    head = u.task.head
    info = None
    for _ in range(80):  # drive the hand at the head's centre, the NMPC bypassed
        jac = u.robot.ee_jacobian()[:3]
        to_head = head - u.robot.ee_pos
        qdot = np.linalg.pinv(jac) @ (0.15 * to_head / np.linalg.norm(to_head))
        info = env.step(np.r_[qdot, 1.0])[-1]
        if info["head_contacted"]:
            break
    assert info["head_contacted"] and not info["is_success"]
    assert info["violation_head_contact"]


def test_a_fast_hand_near_the_face_is_flagged():
    env, _, _ = _expert_until(4, "hold", 5)
    info = None
    for _ in range(3):  # swing the base joint, away from the face
        info = env.step(np.r_[-0.6, np.zeros(5), 1.0])[-1]
    assert info["face_distance_m"] < 0.15 and info["ee_speed_mps"] > 0.1
    assert info["violation_face_speed"]


def test_the_safety_filter_slows_a_fast_command_near_the_face():
    from policies.safety import SafetyFilter

    env, obs, _ = _expert_until(4, "hold", 5)
    fast = np.r_[-0.6, np.zeros(5), 1.0]  # 0.28 m/s at the EE unfiltered (the test above)
    safety = SafetyFilter(control_dt_s=env.unwrapped.control_dt)
    for _ in range(6):
        obs, _, _, _, info = env.step(safety.filter(obs, fast))
        assert info["face_distance_m"] < 0.22 and not info["violation_face_speed"]
        assert info["ee_speed_mps"] <= 0.1
    assert safety.last_record.intervened


def test_a_cup_let_go_on_the_way_is_dropped_and_fails():
    env, _, _ = _expert_until(4, "carry", 20)
    info = None
    for _ in range(60):
        info = env.step(np.r_[np.zeros(6), -1.0])[-1]
    assert info["object_dropped"] and not info["is_grasped"] and not info["is_success"]


@pytest.mark.parametrize("reward_type", ["dense", "sparse"])
def test_compute_reward_equals_the_step_reward(reward_type):
    env = gym.make("JacoDrink-v0", reward_type=reward_type)
    rows, _ = compute_reward_matches_steps(env, DrinkExpert(env.unwrapped.control_dt), 4, 200)
    if reward_type == "dense":
        carry = [i["reward_carry"] for i in rows if i["is_grasped"]]
        assert carry and carry[-1] > carry[0]  # the rim nears the mouth


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"mouth_tolerance_m": -0.01}, "mouth_tolerance_m"),
        ({"face_speed_mps": 0.0}, "face_speed_mps"),
        ({"tilt_limit_deg": float("nan")}, "tilt_limit_deg"),
        ({"rim_gap_m": 0.03}, "rim_gap_m"),
        ({"n_objects": 4}, "at most 3 objects"),
    ],
)
def test_bad_keywords_raise(kwargs, message):
    with pytest.raises(ValueError, match=message):
        gym.make("JacoDrink-v0", **kwargs)


def test_the_goal_is_the_cup():
    env = gym.make("JacoDrink-v0")
    _, info = env.reset(seed=3, options={"goal_object": "cup"})
    assert info["target_object"] == "cup"
    for other in ("bottle", "box"):
        with pytest.raises(ValueError, match="goal_object must be one of"):
            env.reset(seed=3, options={"goal_object": other})


def test_the_expert_rejects_observations_of_other_tasks():
    obs, _ = gym.make("JacoPickUp-v0").reset(seed=0)
    with pytest.raises(KeyError, match="mouth"):
        DrinkExpert().predict(obs)


def test_the_nmpc_caps_the_ee_speed_when_asked():
    from policies.nmpc import NMPCConfig, NMPCExpert

    env = gym.make("JacoReach-v0").unwrapped
    env.reset(seed=0)
    q = env.robot.qpos.copy()
    jac = env.robot.ee_jacobian()[:3]  # at q
    target = np.r_[env.robot.ee_pos + np.array([0.2, -0.1, -0.1]), env.robot.ee_quat]
    expert = NMPCExpert(NMPCConfig(control_dt_s=0.05))

    def command(cap=None):  # ten calls at the same state: past the acceleration limit
        expert.reset()
        if cap is not None:
            expert.cap_ee_speed(cap)
        return [expert.solve(q, target) for _ in range(10)][-1]

    free = command()
    capped = command(0.05)
    assert np.linalg.norm(jac @ free) > 0.1
    assert np.linalg.norm(jac @ capped) <= 0.05 + 1e-6
    np.testing.assert_array_equal(command(), free)  # the reset lifted the cap
    with pytest.raises(ValueError, match="EE speed cap"):
        expert.cap_ee_speed(-1.0)


def test_the_whole_arm_points_are_off_by_default():
    from policies.nmpc import WHOLE_ARM_TASKS, NMPCConfig, NMPCExpert, nmpc_expert
    from policies.nmpc.ocp import DEFAULT_ARM_POINTS, WHOLE_ARM_POINTS

    default = NMPCExpert(NMPCConfig(control_dt_s=0.05)).spec.arm_points
    assert default == DEFAULT_ARM_POINTS and not set(default) & set(WHOLE_ARM_POINTS)
    spec = nmpc_expert(0.05, task="drink").spec
    assert spec.arm_points == DEFAULT_ARM_POINTS + WHOLE_ARM_POINTS
    assert spec.whole_arm_slots == PERSON_ROWS == WHOLE_ARM_TASKS["drink"]
    assert nmpc_expert(0.05, task="pickup").spec.arm_points == DEFAULT_ARM_POINTS
    with pytest.raises(ValueError, match="whole_arm_slots"):
        NMPCConfig(whole_arm_slots=9)


def test_the_joystick_envs_take_the_drink_task():
    for env_id in ("JacoTeleop-v0", "JacoSharedAutonomy-v0"):
        env = gym.make(env_id, task="drink", user="goal_directed")
        obs, info = env.reset(seed=0)
        assert env.unwrapped.task.name == "drink"
        assert obs["mouth"].shape == (3,) and obs["face_direction"].shape == (3,)
        view = env.unwrapped.user_view()
        assert view.task == "drink" and view.held_rim is None
        assert view.drink_pose.shape == (7,)
        info = env.step(np.zeros(7))[-1]
        for key in ("rim_mouth_distance_m", "drink_held_s", "violation_face_speed"):
            assert key in info
        assert not info["is_success"]
    with pytest.raises(ValueError, match="at most 3 objects"):
        gym.make("JacoTeleop-v0", task="drink", n_goals=4)


def test_a_joystick_users_goal_is_always_something_to_drink_from():
    env = gym.make("JacoSharedAutonomy-v0", task="drink", n_goals=3, reveal_goal=False)
    goals = set()
    for seed in range(12):
        _, info = env.reset(seed=seed)
        assert info["goal_object"] in RIMS
        goals.add(info["goal_object"])
    assert goals == set(RIMS) == {"cup"}


def test_the_goal_directed_user_drinks_by_joystick():
    from policies.registry import POLICIES

    env = gym.make("JacoTeleop-v0", task="drink", user="goal_directed", max_episode_steps=1200)
    policy = POLICIES["teleop"].make(env.unwrapped.control_dt, task="drink")
    obs, info = env.reset(seed=3)
    start = np.ones(1, dtype=bool)
    stages, done = [], False
    while not done:
        action, _ = policy.predict(obs, episode_start=start, deterministic=True)
        start = np.zeros(1, dtype=bool)
        obs, _, terminated, truncated, info = env.step(action)
        stage = env.unwrapped.operator.user._drink_stage
        if not stages or stages[-1] != stage:
            stages.append(stage)
        assert not any(info[k] for k in SAFETY)
        done = terminated or truncated
    assert info["is_success"], info["rim_mouth_distance_m"]
    assert stages == ["lift", "approach", "turn", "carry", "offer", "hold"]
