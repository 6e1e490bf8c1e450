"""``JacoPickUp-v0``: the free-object physics is honest (scripted grasps lift, hold and
drop objects; a passing arm leaves them standing) and the task's rules, info, reward,
determinism and input checks."""

from __future__ import annotations

import math
import pickle

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import jaco_env
from jaco_env.envs.pickup import (
    FINGER_FRICTIONLOSS_NM,
    FINGER_TORQUE_NM,
    PICKUP_SCENE_XML,
    THUMB_TORQUE_NM,
    JacoPickUpEnv,
    load_pickup_model,
)
from jaco_env.envs.scene import OBJECT_NAMES
from jaco_env.kinematics import rotation_error
from jaco_env.perception.grasp import quat_to_mat
from jaco_env.robot import load_model

MASSES_KG = {"bottle": 0.25, "cup": 0.10, "box": 0.15, "can": 0.20, "jar": 0.30}
INFO_KEYS = {
    "is_success",
    "is_grasped",
    "object_lift_m",
    "lift_held_s",
    "object_dropped",
    "objects_knocked_over",
    "goal_object",
    "target_object",
    "true_goal_pose",
    "position_error_m",
    "orientation_error_rad",
    "ee_speed_mps",
    "violation_ground",
    "violation_joint_limits",
    "violation_speed",
}


# -- a scripted hand: damped least squares on MuJoCo's site Jacobian ---------------------
def toward(env: JacoPickUpEnv, pose, finger: float, vmax=0.15, wmax=0.5, kp=2.0):
    """Action (7,) driving the EE toward ``pose`` (Cartesian P, speed-capped)."""
    r = env.robot
    v = kp * (np.asarray(pose[:3]) - r.ee_pos)
    w = kp * rotation_error(np.asarray(pose[3:7]), r.ee_quat)
    v *= min(1.0, vmax / max(np.linalg.norm(v), 1e-12))
    w *= min(1.0, wmax / max(np.linalg.norm(w), 1e-12))
    jac = r.ee_jacobian()
    dq = jac.T @ np.linalg.solve(jac @ jac.T + 1e-3 * np.eye(6), np.concatenate([v, w]))
    return np.append(dq, finger)


def along_approach(pose, distance_m: float) -> np.ndarray:
    """``pose`` moved by ``distance_m`` along the hand's approach axis (EE z)."""
    out = np.array(pose, dtype=float)
    out[:3] += distance_m * quat_to_mat(out[3:7])[:, 2]
    return out


def drive(env, pose, finger, steps, **kw):
    infos = [env.step(toward(env, pose, finger, **kw))[-1] for _ in range(steps)]
    return infos


def grasp(env) -> list[dict]:
    """Pre-grasp 10 cm back, in to the grasp pose with the hand open, close for 2 s."""
    infos = drive(env, along_approach(env.goal, -0.10), -1.0, 100)
    infos += drive(env, env.goal, -1.0, 60, vmax=0.08)
    infos += drive(env, env.goal, 1.0, 40)
    return infos


def hand_frame(env, name) -> np.ndarray:
    """The object's centre in the EE frame (m)."""
    return env.robot.ee_rot.T @ (env.scene.object_position(name) - env.robot.ee_pos)


def make(seed=0, **kwargs) -> JacoPickUpEnv:
    env = gym.make("JacoPickUp-v0", n_objects=1, **kwargs).unwrapped
    env.reset(seed=seed)
    return env


@pytest.fixture(scope="module")
def lifted_episode():
    """Seed 0, the bottle alone: grasp, lift 15 cm, hold, open; every step's info."""
    env = make(seed=0)
    assert env.target_object == "bottle"
    infos = grasp(env)
    n_grasped = len(infos)
    z0_hand, z0_obj = env.robot.ee_pos[2], env.scene.object_position("bottle")[2]
    up = env.goal.copy()
    up[2] += 0.15
    infos += drive(env, up, 1.0, 70, vmax=0.1)
    rise = (env.robot.ee_pos[2] - z0_hand, env.scene.object_position("bottle")[2] - z0_obj)
    n_lifted = len(infos)
    infos += drive(env, up, -1.0, 30)
    return env, infos, n_grasped, n_lifted, rise


# -- the scene -----------------------------------------------------------------------
def test_scene_has_free_objects_with_their_masses_and_the_reach_scene_is_untouched():
    m = load_pickup_model()
    for name, mass in MASSES_KG.items():
        body = m.body(name)
        assert m.jnt_type[body.jntadr[0]] == mujoco.mjtJoint.mjJNT_FREE
        assert m.body_subtreemass[body.id] == pytest.approx(mass)
        assert m.geom_condim[m.geom(name).id] == 4
    for joint, torque in zip(
        ("finger1", "finger2", "finger3"),
        (THUMB_TORQUE_NM, FINGER_TORQUE_NM, FINGER_TORQUE_NM),
        strict=True,
    ):
        assert m.dof_frictionloss[m.joint(joint).dofadr[0]] == FINGER_FRICTIONLOSS_NM
        np.testing.assert_array_equal(
            m.actuator_forcerange[m.actuator(joint).id], [-torque, torque]
        )
    assert THUMB_TORQUE_NM == 2 * FINGER_TORQUE_NM  # the thumb opposes two fingers
    assert m.opt.timestep == 0.005
    old = load_model()
    assert all(old.body(n).mocapid[0] >= 0 for n in OBJECT_NAMES)
    assert old.nq == 6 + 3 and old.actuator_forcerange[-1, 1] == 2.0
    assert PICKUP_SCENE_XML.name == "scene_pickup.xml"
    assert "JacoPickUp-v0" in jaco_env.ENV_IDS


def test_objects_rest_upright_on_the_table_after_reset():
    env = gym.make("JacoPickUp-v0", n_objects=5).unwrapped
    env.reset(seed=3)
    for name in env.objects:
        pos = env.scene.object_position(name)
        assert pos[2] == pytest.approx(env.scene._half_height[name], abs=5e-4)
        assert env.scene.tilt_rad(name) < 1e-3
        np.testing.assert_allclose(pos, env.rest_pose[name][:3])
    assert env.data.time == 0.0
    for _ in range(20):  # 1 s with the arm still: nothing moves
        _, _, _, _, info = env.step(np.zeros(7))
    for name in env.objects:
        assert np.linalg.norm(env.scene.object_position(name) - env.rest_pose[name][:3]) < 1e-3
    assert info["objects_knocked_over"] == () and not info["is_grasped"]


# -- the physics -----------------------------------------------------------------------
def test_a_scripted_grasp_lifts_the_object_with_the_hand(lifted_episode):
    _, infos, n_grasped, n_lifted, (hand_rise, object_rise) = lifted_episode
    assert infos[n_grasped - 1]["is_grasped"]
    assert hand_rise > 0.14
    assert object_rise == pytest.approx(hand_rise, abs=0.01)
    assert all(i["is_grasped"] for i in infos[n_grasped:n_lifted])
    assert infos[n_lifted - 1]["object_lift_m"] > 0.13


def test_the_object_falls_when_the_hand_opens(lifted_episode):
    _, infos, _, n_lifted, _ = lifted_episode
    last = infos[-1]
    assert not last["is_grasped"] and last["object_lift_m"] < 0.01
    assert last["object_dropped"] and not infos[n_lifted - 1]["object_dropped"]
    assert last["objects_knocked_over"] == ()  # grasped objects are never "knocked over"


def test_success_needs_the_lift_held_for_one_second(lifted_episode):
    env, infos, *_ = lifted_episode
    first = next(k for k, i in enumerate(infos) if i["is_success"])
    assert infos[first]["lift_held_s"] == pytest.approx(env.hold_time_s)
    assert infos[first]["object_lift_m"] >= env.lift_height_m
    above = [k for k, i in enumerate(infos) if i["is_grasped"] and i["object_lift_m"] >= 0.10]
    assert first == above[0] + round(env.hold_time_s / env.dt) - 1
    assert all(not i["is_success"] for i in infos[:first])
    assert not infos[-1]["is_success"]


def test_a_bottle_grasp_holds_for_five_seconds_without_slipping():
    env = make(seed=0)
    grasp(env)
    start = hand_frame(env, "bottle")
    for _ in range(50):  # 2.5 s holding still
        info = env.step(toward(env, env.robot.state_vector()[15:22], 1.0))[-1]
    up = env.goal.copy()
    up[2] += 0.06
    info = drive(env, up, 1.0, 50, vmax=0.03)[-1]  # 2.5 s moving up at 3 cm/s
    assert info["is_grasped"] and info["object_lift_m"] > 0.04
    assert np.linalg.norm(hand_frame(env, "bottle") - start) < 0.01


@pytest.mark.parametrize("name_seed", [("bottle", 0), ("box", 2)])
def test_a_released_finger_command_keeps_the_grip_worm_gear(name_seed):
    """Finger command 0 (the joystick out of mode 3) keeps the grip (worm gears): the
    object is lifted and held 5 s with no finger command, slipping < 1 cm; a negative
    command opens the hand and drops it, and an idle one after that leaves it open."""
    name, seed = name_seed
    env = make(seed=seed)
    assert env.target_object == name
    grasp(env)
    start = hand_frame(env, name)
    up = env.goal.copy()
    up[2] += 0.15
    drive(env, up, 0.0, 60, vmax=0.1)  # lift with the finger command idle
    infos = drive(env, up, 0.0, 40)  # and hold still: 5 s in all
    assert all(i["is_grasped"] for i in infos) and infos[-1]["object_lift_m"] > 0.13
    assert np.linalg.norm(hand_frame(env, name) - start) < 0.01
    assert infos[-1]["is_success"] and env.hand.gripping
    infos = drive(env, up, -1.0, 30)
    assert infos[-1]["object_dropped"] and not infos[-1]["is_grasped"]
    assert not env.hand.gripping
    fingers = env.robot.finger_qpos
    drive(env, up, 0.0, 20)  # an idle command after opening: the fingers stay put
    np.testing.assert_allclose(env.robot.finger_qpos, fingers, atol=0.01)


def test_an_arm_passing_over_an_object_leaves_it_standing():
    env = make(seed=2)  # the box alone
    name = env.target_object
    pos = env.scene.object_position(name)
    tangent = np.array([-pos[1], pos[0]]) / math.hypot(pos[0], pos[1])
    height = 2 * env.scene._half_height[name] + 0.06
    over = [env.goal.copy() for _ in range(2)]  # the fingers sweep across the top
    for pose, side in zip(over, (-0.15, 0.15), strict=True):
        pose[:2] = pos[:2] + side * tangent
        pose[2] = height
    drive(env, over[0], -1.0, 90)
    info = drive(env, over[1], -1.0, 130, vmax=0.05)[-1]
    assert np.linalg.norm(env.robot.ee_pos - over[1][:3]) < 0.02
    assert np.linalg.norm(env.scene.object_position(name) - env.rest_pose[name][:3]) < 0.03
    assert env.scene.tilt_rad(name) < math.radians(5)
    assert info["objects_knocked_over"] == ()


def test_a_tipped_or_shoved_object_is_reported_knocked_over():
    env = gym.make("JacoPickUp-v0", n_objects=3).unwrapped
    env.reset(seed=5)
    tipped, shoved = env.objects[1], env.objects[2]
    sc = env.scene
    a = sc._qadr[tipped]
    env.data.qpos[a + 3 : a + 7] = (math.cos(0.3), math.sin(0.3), 0.0, 0.0)  # 34 deg
    env.data.qpos[a + 2] += 0.02
    env.data.qpos[sc._qadr[shoved] : sc._qadr[shoved] + 2] += (0.04, 0.0)
    mujoco.mj_forward(env.model, env.data)
    _, _, _, _, info = env.step(np.zeros(7))
    assert set(info["objects_knocked_over"]) == {tipped, shoved}
    assert info["objects_knocked_over"] == tuple(n for n in env.objects if n in (tipped, shoved))


# -- the task's contract -----------------------------------------------------------------
def test_observation_and_info_keys():
    env = gym.make("JacoPickUp-v0")
    obs, info = env.reset(seed=1)
    assert set(obs) == {
        "observation",
        "achieved_goal",
        "desired_goal",
        "object_pose",
        "object_lift_m",
        "obstacles",
        "finger_contacts",
    }
    assert env.observation_space.contains(obs)
    assert set(info) >= INFO_KEYS
    base = env.unwrapped
    np.testing.assert_array_equal(obs["desired_goal"], info["true_goal_pose"])
    np.testing.assert_array_equal(obs["object_pose"], base.rest_pose[base.target_object])
    _, _, _, _, info = env.step(env.action_space.sample())
    assert set(info) >= INFO_KEYS
    assert isinstance(info["objects_knocked_over"], tuple)


def test_the_goal_is_the_reach_tasks_grasp_pose_of_the_goal_object():
    env = make(seed=4)
    name = env.target_object
    pos = env.scene.object_position(name)
    np.testing.assert_allclose(env.goal[:2], pos[:2])
    assert env.goal[2] == pytest.approx(max(pos[2], env.workspace.min_grasp_height_m))
    assert env.solve_ik(env.goal) is not None


def test_same_seed_same_scene_and_rollout():
    def run():
        env = gym.make("JacoPickUp-v0", n_objects=4)
        obs, _ = env.reset(seed=9)
        rng = np.random.default_rng(0)
        out = [obs["object_pose"]]
        for _ in range(40):
            obs = env.step(rng.uniform(env.action_space.low, env.action_space.high))[0]
            out.append(np.concatenate([obs["object_pose"], obs["observation"]]))
        return np.concatenate(out), env.unwrapped.data.qpos.copy()

    (a, qa), (b, qb) = run(), run()
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(qa, qb)


def test_pickled_env_continues_identically_mid_grasp():
    env = make(seed=0)
    grasp(env)
    clone = pickle.loads(pickle.dumps(env))
    action = toward(env, env.goal + np.array([0, 0, 0.05, 0, 0, 0, 0]), 1.0)
    o1, r1, *_, i1 = env.step(action)
    o2, r2, *_, i2 = clone.step(action)
    for k in o1:
        np.testing.assert_array_equal(o1[k], o2[k])
    assert r1 == r2 and i1["is_grasped"] and i2["is_grasped"]


@pytest.mark.parametrize("reward_type", ["dense", "sparse"])
def test_compute_reward_equals_the_step_reward(reward_type, lifted_episode):
    env = gym.make("JacoPickUp-v0", reward_type=reward_type).unwrapped
    obs, _ = env.reset(seed=0)
    achieved, desired, infos, rewards = [], [], [], []
    for _ in range(5):
        obs, reward, _, _, info = env.step(env.action_space.sample())
        achieved.append(obs["achieved_goal"])
        desired.append(info["true_goal_pose"])
        infos.append(info)
        rewards.append(reward)
        assert env.compute_reward(obs["achieved_goal"], info["true_goal_pose"], info) == reward
    # grasped and lifted steps of the scripted episode, same rule
    base, lifted_infos = lifted_episode[0], lifted_episode[1]
    ok = [i for i in lifted_infos if i["is_grasped"]][-3:]
    for i in ok:
        terms = env.reward_terms(base.goal, i["true_goal_pose"], i)
        expected = -1.0 + i["is_success"] if reward_type == "sparse" else None
        if reward_type == "dense":
            assert terms["grasp"] == 0.5 and terms["position"] == 0.0
            assert terms["lift"] == pytest.approx(5 * min(i["object_lift_m"], 0.10))
        else:
            assert terms["success"] == expected
    batch = env.compute_reward(np.array(achieved), np.array(desired), np.array(infos))
    np.testing.assert_allclose(batch, rewards, rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n_objects": 0}, "n_objects"),
        ({"n_objects": 6}, "n_objects"),
        ({"n_objects": 2.5}, "n_objects"),
        ({"reward_type": "shaped"}, "reward_type"),
        ({"lift_height_m": -0.1}, "lift_height_m"),
        ({"hold_time_s": float("nan")}, "hold_time_s"),
        ({"settle_steps": -1}, "settle_steps"),
    ],
)
def test_bad_keywords_raise_before_anything_is_built(kwargs, message):
    with pytest.raises(ValueError, match=message):
        JacoPickUpEnv(**kwargs)


def test_terminate_on_success(lifted_episode):
    env = make(seed=0, terminate_on_success=True)
    grasp(env)
    up = env.goal.copy()
    up[2] += 0.15
    ends = []
    for _ in range(120):
        *_, terminated, _, info = env.step(toward(env, up, 1.0, vmax=0.1))
        ends.append(terminated)
        if terminated:
            break
    assert ends[-1] and info["is_success"] and len(ends) < 120
