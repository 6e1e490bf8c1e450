"""``goal_source="camera"``: the environments' goals perceived by the simulated D435,
judged against the truth; the ground-truth path unchanged."""

from __future__ import annotations

import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import jaco_env
from jaco_env.envs.goals import match_goals
from jaco_env.kinematics import quat_angle
from jaco_env.perception import CameraCalibration
from jaco_env.robot import STATE_EE_POSE, load_model

ENV_IDS = jaco_env.ENV_IDS
MJCF_CAMERA_M = np.array([0.75, 0.15, 0.6])


@pytest.fixture(scope="module")
def calibration() -> CameraCalibration:
    """One seeded four-point calibration, shared so that each env skips the clicks."""
    return CameraCalibration.calibrate(load_model(), np.random.default_rng(0))


def shifted(calibration: CameraCalibration, offset_m) -> CameraCalibration:
    """``calibration`` with the camera moved by ``offset_m`` (3,) in the base frame."""
    t = calibration.transform
    t[:3, 3] += offset_m
    return CameraCalibration(t, "shifted")


@pytest.fixture(scope="module")
def camera_envs(calibration):
    envs = {i: gym.make(i, goal_source="camera", calibration=calibration) for i in ENV_IDS}
    yield envs
    for env in envs.values():
        env.close()


def observed_goals(obs) -> np.ndarray:
    """The goals the policy is shown, one per row: poses (7), or the target points (3)
    of the position goal (``JacoReachPosition-v0``)."""
    if "candidate_goals" in obs:
        return np.asarray(obs["candidate_goals"]).reshape(-1, 7)
    goal = np.asarray(obs["desired_goal"])
    return goal.reshape(-1, goal.shape[-1])


def true_goals(env) -> np.ndarray:
    base = env.unwrapped
    return base.candidate_goals if hasattr(base, "candidate_goals") else base.goal[None]


def true_targets(env) -> np.ndarray:
    """What ``observed_goals`` shows when perception is perfect: the true poses, or the
    true target points of the position goal."""
    base = env.unwrapped
    if getattr(base, "goal_kind", "pose") == "position":
        return base.goal_position[None]
    return true_goals(env)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_camera_goals_are_perceived_close_to_but_not_the_truth(env_id, camera_envs):
    env = camera_envs[env_id]
    obs, info = env.reset(seed=11)
    seen, truth = observed_goals(obs), true_targets(env)
    assert seen.shape == truth.shape
    pos = np.linalg.norm(seen[:, :3] - truth[:, :3], axis=1)
    assert np.all(pos < 0.012), pos
    if seen.shape[1] == 7:
        ori = np.degrees(quat_angle(seen[:, 3:], truth[:, 3:]))
        assert np.all(ori < 2.0), ori
    assert not np.array_equal(seen, truth)
    assert info["objects_not_found"] == ()
    found = info["candidate_found"] if "candidate_found" in info else [info["goal_found"]]
    assert np.all(found)
    assert env.unwrapped.last_perception.objects


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("source", ["ground_truth", "camera"])
def test_info_names_the_true_goal_in_both_sources(env_id, source, camera_envs):
    env = camera_envs[env_id] if source == "camera" else gym.make(env_id)
    obs, info = env.reset(seed=4)
    base = env.unwrapped
    index = info.get("true_goal_index", 0)
    np.testing.assert_array_equal(info["true_goal_pose"], true_goals(env)[index])
    assert info["goal_object"] == info["target_object"] == base.objects[index]
    _, _, _, _, info = env.step(np.zeros(7))
    np.testing.assert_array_equal(info["true_goal_pose"], true_goals(env)[index])
    if source == "ground_truth":
        assert info["objects_not_found"] == ()
        np.testing.assert_array_equal(observed_goals(obs)[index], true_targets(env)[index])


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_the_scene_and_the_env_generator_are_those_of_the_ground_truth(env_id, camera_envs):
    truth_env, camera_env = gym.make(env_id), camera_envs[env_id]
    _, a = truth_env.reset(seed=21)
    _, b = camera_env.reset(seed=21)
    np.testing.assert_array_equal(a["true_goal_pose"], b["true_goal_pose"])
    np.testing.assert_array_equal(true_goals(truth_env), true_goals(camera_env))
    assert (
        truth_env.unwrapped.np_random.bit_generator.state
        == camera_env.unwrapped.np_random.bit_generator.state
    ), "perception must not draw from np_random"


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_ground_truth_keyword_changes_nothing(env_id):
    default, explicit = gym.make(env_id), gym.make(env_id, goal_source="ground_truth")
    for env in (default, explicit):
        env.action_space.seed(5)
    runs = []
    for env in (default, explicit):
        obs, info = env.reset(seed=5)
        steps = [(obs, 0.0, info)]
        for _ in range(15):
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
            steps.append((obs, reward, info))
            if terminated or truncated:
                break
        runs.append(steps)
    for (oa, ra, ia), (ob, rb, ib) in zip(*runs, strict=True):
        for k in oa:
            np.testing.assert_array_equal(oa[k], ob[k], err_msg=k)
        assert ra == rb
        assert ia.keys() == ib.keys()
        for k in ia:
            np.testing.assert_array_equal(np.asarray(ia[k]), np.asarray(ib[k]), err_msg=k)
    np.testing.assert_array_equal(default.unwrapped.camera_position_m, MJCF_CAMERA_M)
    assert default.unwrapped.calibration is None


def test_same_seed_same_episode_other_seed_other_noise(calibration, camera_envs):
    env = camera_envs["JacoSharedAutonomy-v0"]
    other = gym.make("JacoSharedAutonomy-v0", goal_source="camera", calibration=calibration)
    first, _ = env.reset(seed=8)
    again, _ = other.reset(seed=8)
    np.testing.assert_array_equal(first["candidate_goals"], again["candidate_goals"])
    other.reset(seed=9)  # continue unseeded from here in both
    env.reset(seed=9)
    a, _ = env.reset()
    b, _ = other.reset()
    np.testing.assert_array_equal(a["candidate_goals"], b["candidate_goals"])
    other.close()


def test_seeded_calibration_is_reproducible_and_pickles(camera_envs):
    a = gym.make("JacoReach-v0", goal_source="camera", calibration_seed=3)
    b = gym.make("JacoReach-v0", goal_source="camera", calibration_seed=3)
    np.testing.assert_array_equal(
        a.unwrapped.calibration.transform, b.unwrapped.calibration.transform
    )
    cam = a.unwrapped.camera_position_m
    assert 0 < np.linalg.norm(cam - MJCF_CAMERA_M) < 0.02
    a.reset(seed=1)
    a.step(np.zeros(7))
    clone = pickle.loads(pickle.dumps(a))
    action = np.full(7, 0.1)
    np.testing.assert_array_equal(
        a.step(action)[0]["observation"], clone.step(action)[0]["observation"]
    )
    np.testing.assert_array_equal(
        a.reset(seed=2)[0]["desired_goal"], clone.reset(seed=2)[0]["desired_goal"]
    )
    for env in (a, b, clone):
        env.close()
    a.reset(seed=2)  # a closed env makes its camera again
    a.close()


def test_success_and_wrong_goal_are_judged_against_the_truth(calibration):
    off = shifted(calibration, [0.0, 0.03, 0.0])
    env = gym.make("JacoReach-v0", goal_source="camera", calibration=off).unwrapped
    obs, info = env.reset(seed=2)
    assert info["goal_found"]
    np.testing.assert_allclose(env.camera_position_m, off.base_from_optical[:3, 3])
    assert 0.02 < np.linalg.norm(obs["desired_goal"][:3] - env.goal[:3]) < 0.04
    env.robot.set_state(env.solve_ik(env.goal))
    _, _, _, _, info = env.step(np.zeros(7))
    assert info["is_success"] and info["position_error_m"] < 0.01
    env.robot.set_state(env.solve_ik(obs["desired_goal"]))
    _, _, _, _, info = env.step(np.zeros(7))
    assert not info["is_success"] and info["position_error_m"] > 0.02
    env.close()

    sa = gym.make("JacoSharedAutonomy-v0", goal_source="camera", calibration=off).unwrapped
    obs, info = sa.reset(seed=2)
    other = (info["true_goal_index"] + 1) % sa.n_goals
    sa.robot.set_state(sa.solve_ik(sa.candidate_goals[other]))
    _, _, terminated, _, info = sa.step(np.zeros(7))
    assert info["is_wrong_goal"] and terminated
    sa.close()


def test_calibration_from_a_json_file_is_used(calibration, tmp_path):
    path = tmp_path / "calibration.json"
    calibration.save(path)
    env = gym.make("JacoTeleop-v0", goal_source="camera", calibration=str(path)).unwrapped
    np.testing.assert_allclose(env.calibration.transform, calibration.transform)
    np.testing.assert_allclose(env.camera_position_m, calibration.base_from_optical[:3, 3])
    env.close()


def test_objects_not_found_keep_a_placeholder_and_the_episode_runs(calibration):
    far = shifted(calibration, [0.0, 0.08, 0.0])  # every grasp beyond the 5 cm pairing
    env = gym.make("JacoSharedAutonomy-v0", goal_source="camera", calibration=far)
    obs, info = env.reset(seed=3)
    assert not np.any(info["candidate_found"])
    assert sorted(info["objects_not_found"]) == sorted(env.unwrapped.objects)
    goals = obs["candidate_goals"].reshape(-1, 7)
    for g in goals:
        np.testing.assert_array_equal(g, obs["observation"][STATE_EE_POSE])
    assert env.observation_space.contains(obs)
    _, _, _, _, info = env.step(np.zeros(7))
    assert not np.any(info["candidate_found"])
    env.close()


def test_a_camera_that_sees_nothing_raises(calibration):
    away = shifted(calibration, [0.0, 0.0, 5.0])
    env = gym.make("JacoReach-v0", goal_source="camera", calibration=away)
    with pytest.raises(RuntimeError, match="goal_source='camera'"):
        env.reset(seed=0)
    env.close()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"goal_source": "lidar"}, "goal_source must be one of"),
        ({"goal_source": "ground_truth", "calibration": "cal.json"}, "only used with"),
        ({"goal_source": "camera", "perception_method": "magic"}, "perception_method"),
        ({"goal_source": "camera", "calibration_seed": -1}, "calibration_seed"),
    ],
)
def test_bad_goal_source_arguments_raise(kwargs, message):
    with pytest.raises(ValueError, match=message):
        gym.make("JacoReach-v0", **kwargs)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_camera_env_passes_the_gymnasium_checker(env_id, camera_envs):
    env = camera_envs[env_id].unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    messages = [str(w.message) for w in caught]
    assert not messages, messages


def test_match_goals_pairs_nearest_first_within_the_radius():
    truth = np.zeros((3, 7))
    truth[:, 0] = [0.0, 0.1, 0.5]
    seen = np.zeros((3, 7))
    seen[:, 0] = [0.102, 0.003, 0.9]
    np.testing.assert_array_equal(match_goals(seen, truth, 0.05), [1, 0, -1])
    np.testing.assert_array_equal(match_goals(seen[:0], truth, 0.05), [-1, -1, -1])
