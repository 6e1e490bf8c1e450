"""``JacoDrawer-v0``: the cabinet at reset, the success rule on scripted states, the
pull force (against MuJoCo's own body forces), scripted failures of each kind (never
opened, not opened far enough, still holding, the force bound exceeded), the reward,
keyword validation, the camera's handle, and the NMPC drawer expert (every phase in
order, the drawer open, no constraint broken, deterministic, a stalled approach's
detour)."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import jaco_env  # noqa: F401  (registers the environments)
from jaco_env.envs.scene import OBJECT_NAMES
from jaco_env.kinematics import THESIS_JOINT_LOW_RAD, quat_z_axis
from jaco_env.robot import STATE_LAYOUT
from jaco_env.tasks.drawer import (
    CABINET_X_RANGE_M,
    CABINET_Y_RANGE_M,
    CABINET_YAW_RANGE_RAD,
    REACH_CHECK_M,
)
from policies.assist.drawer import DRAWER_PHASES, DrawerConfig, DrawerExpert
from tests.conftest import compute_reward_matches_steps

VIOLATIONS = ("violation_ground", "violation_joint_limits", "violation_speed")


def _open_to(env, opening_m: float) -> None:
    """Set the drawer's slide joint to ``opening_m``, at rest."""
    u = env.unwrapped
    joint = u.model.joint("drawer")
    u.data.qpos[joint.qposadr[0]] = opening_m
    u.data.qvel[joint.dofadr[0]] = 0.0
    mujoco.mj_forward(u.model, u.data)


def _steps(env, n: int, action=None):
    info = None
    for _ in range(n):
        info = env.step(np.zeros(7) if action is None else action)[-1]
    return info


def _expert_until(seed: int, phase: str, config: DrawerConfig | None = None):
    env = gym.make("JacoDrawer-v0")
    expert = DrawerExpert(env.unwrapped.control_dt, config)
    obs, _ = env.reset(seed=seed)
    for _ in range(600):
        action, _ = expert.predict(obs, deterministic=True)
        if expert.phase == phase:
            return env, expert, obs
        obs = env.step(action)[0]
    raise AssertionError(f"the expert never reached {phase}")


def _episode(seed: int, **env_kwargs):
    env = gym.make("JacoDrawer-v0", **env_kwargs)
    expert = DrawerExpert(env.unwrapped.control_dt)
    obs, info = env.reset(seed=seed)
    infos, phases, actions = [info], [], []
    done = False
    while not done:
        action, _ = expert.predict(obs, deterministic=True)
        phases.append(expert.phase)
        actions.append(action)
        obs, _, terminated, truncated, info = env.step(action)
        infos.append(info)
        done = terminated or truncated
    return env, infos, phases, np.array(actions)


@pytest.fixture(scope="module")
def opened_episode():
    """One expert episode (seed 0): its env, infos and phases."""
    env, infos, phases, _ = _episode(0)
    return env, infos, phases


def test_reset_stands_a_reachable_cabinet_with_the_drawer_closed():
    env = gym.make("JacoDrawer-v0")
    u = env.unwrapped
    poses = []
    for seed in range(6):
        obs, info = env.reset(seed=seed)
        cabinet = u.data.xpos[u.model.body("cabinet").id]
        assert CABINET_X_RANGE_M[0] <= cabinet[0] <= CABINET_X_RANGE_M[1]
        assert CABINET_Y_RANGE_M[0] <= cabinet[1] <= CABINET_Y_RANGE_M[1]
        axis = obs["drawer_axis"]
        yaw = np.arctan2(-axis[0], axis[1])
        assert CABINET_YAW_RANGE_RAD[0] <= yaw <= CABINET_YAW_RANGE_RAD[1]
        assert obs["drawer_opening_m"][0] == 0.0 and info["drawer_opening_m"] == 0.0
        assert info["target_object"] == "handle" and not info["is_success"]
        goal = obs["desired_goal"]
        np.testing.assert_allclose(goal[:3], u.data.xpos[u.model.body("handle").id])
        np.testing.assert_allclose(quat_z_axis(goal[3:7]), -axis, atol=1e-12)  # into it
        pulled = goal.copy()
        pulled[:3] += REACH_CHECK_M * axis
        assert u.solve_ik(goal) is not None and u.solve_ik(pulled) is not None
        rows = obs["obstacles"].reshape(5, 5)
        assert np.all(rows[:4, 4] > 0) and np.all(rows[4] == 0)
        for name in OBJECT_NAMES:  # parked on the side table, out of play
            assert u.scene.object_position(name)[1] == pytest.approx(2.0)
        poses.append(cabinet.copy())
    assert len({tuple(np.round(p, 6)) for p in poses}) == len(poses)


def test_an_open_drawer_with_the_hand_away_succeeds_and_a_short_one_fails():
    env = gym.make("JacoDrawer-v0")
    env.reset(seed=1)
    _open_to(env, 0.16)
    info = _steps(env, 5)
    assert info["drawer_opening_m"] == pytest.approx(0.16, abs=1e-3)  # the friction holds it
    assert info["is_released"] and not info["is_grasped"] and info["is_success"]
    assert info["reward_success"] == 1.0 and info["reward_open"] == pytest.approx(0.75)
    env.reset(seed=1)
    _open_to(env, 0.14)
    info = _steps(env, 5)
    assert info["is_released"] and not info["is_success"]


def test_a_drawer_never_opened_fails():
    env = gym.make("JacoDrawer-v0")
    env.reset(seed=2)
    info = _steps(env, 40)
    assert info["drawer_opening_m"] == pytest.approx(0.0, abs=1e-6)
    assert not info["is_success"] and info["pull_force_n"] == 0.0
    assert info["reward_success"] == 0.0 and info["reward_reach"] < 0.0


def test_the_pull_force_is_the_arms_contact_force_along_the_drawer(opened_episode):
    _, infos, phases = opened_episode
    pulls = [i["pull_force_n"] for i, p in zip(infos[1:], phases, strict=True) if p == "pull"]
    assert 3.0 < np.median(pulls) < 12.0  # 5 N dry friction + damping + inertia
    # Against MuJoCo's own sum of the external forces on the drawer's bodies.
    env2, expert, obs = _expert_until(0, "pull")
    for _ in range(20):
        obs = env2.step(expert.predict(obs, deterministic=True)[0])[0]
    u = env2.unwrapped
    mujoco.mj_rnePostConstraint(u.model, u.data)
    force = sum(u.data.cfrc_ext[u.model.body(b).id][3:] for b in ("drawer", "handle"))
    assert u.task.drawer_force_n() == pytest.approx(float(force @ obs["drawer_axis"]), abs=1e-6)
    assert u.task.drawer_force_n() > 1.0


def test_a_hand_still_on_the_handle_fails():
    env, _, _ = _expert_until(3, "release")
    info = _steps(env, 20, np.r_[np.zeros(6), 1.0])  # keep closing, the arm still
    assert info["drawer_opening_m"] >= 0.15 and info["is_grasped"]
    assert not info["is_released"] and not info["is_success"]
    assert info["objects_touched"] == ("handle",)
    info = _steps(env, 30, np.r_[np.zeros(6), -1.0])  # let go: now it counts
    assert info["is_released"] and info["is_success"]


def test_a_drawer_let_go_short_of_open_fails():
    short = DrawerConfig(pull_to_m=0.12, pull_done_m=0.11)
    env, _, _ = _expert_until(4, "withdraw", short)
    info = _steps(env, 20, np.r_[np.zeros(6), -1.0])
    assert info["is_released"] and 0.10 < info["drawer_opening_m"] < 0.15
    assert not info["is_success"]


def test_yanking_the_drawer_against_its_stop_exceeds_the_bound_for_good():
    yank = DrawerConfig(pull_to_m=0.40, pull_done_m=0.39, pull_lead_m=0.10, pull_force_hold_n=1e6)
    env, expert, obs = _expert_until(5, "pull", yank)
    info = None
    for _ in range(80):
        obs, _, _, _, info = env.step(expert.predict(obs, deterministic=True)[0])
    assert info["drawer_opening_m"] >= 0.215  # at its 0.22 m stop
    assert info["pull_force_exceeded"] and info["max_pull_force_n"] > 40.0
    assert info["reward_force"] == -1.0
    info = _steps(env, 30, np.r_[np.zeros(6), -1.0])  # let go at the stop: latched
    assert info["is_released"] and info["drawer_opening_m"] >= 0.15
    assert info["pull_force_exceeded"] and not info["is_success"]
    # The same pull under a bound it stays within succeeds once the hand lets go.
    loose = gym.make("JacoDrawer-v0", pull_force_bound_n=1e5)
    expert = DrawerExpert(loose.unwrapped.control_dt, yank)
    obs, _ = loose.reset(seed=5)
    while expert.phase != "pull" or obs["drawer_opening_m"][0] < 0.215:
        obs, _, _, _, info = loose.step(expert.predict(obs, deterministic=True)[0])
    info = _steps(loose, 30, np.r_[np.zeros(6), -1.0])
    assert not info["pull_force_exceeded"] and info["is_success"]


def test_the_expert_opens_the_drawer_in_phase_order(opened_episode):
    _, infos, phases = opened_episode
    last = infos[-1]
    assert last["is_success"] and last["is_released"] and last["drawer_opening_m"] >= 0.15
    assert not last["pull_force_exceeded"] and last["max_pull_force_n"] < 25.0
    order = [p for i, p in enumerate(phases) if i == 0 or phases[i - 1] != p]
    assert order == list(DRAWER_PHASES)
    assert not any(info[k] for info in infos for k in VIOLATIONS)
    first = next(i for i, info in enumerate(infos) if info["is_success"])
    assert phases[first - 1] in ("release", "withdraw")  # only once the hand let go
    assert any(info["is_grasped"] for info in infos)


def test_the_safety_flags_trip_in_the_drawer_scene():
    env = gym.make("JacoDrawer-v0")
    u = env.unwrapped
    _, info = env.reset(seed=11)
    assert not any(info[k] for k in VIOLATIONS)
    speeds = [env.step(np.r_[np.full(6, 100.0), 0.0])[-1]["violation_speed"] for _ in range(10)]
    assert any(speeds)  # every joint at full speed: the EE over 0.4 m/s
    env.reset(seed=11)
    low = np.array([-0.1, -0.4, 0.03, 0.0, 1.0, 0.0, 0.0])  # pointing down, under 0.05 m
    u.robot.set_state(u.solve_ik(low), finger_qpos=u.robot.finger_low + 0.05)
    mujoco.mj_forward(u.model, u.data)
    assert env.step(np.zeros(7))[-1]["violation_ground"]
    env.reset(seed=11)
    q = u.robot.qpos.copy()
    q[1] = u.model.joint("joint2").range[0] - 0.1  # a joint past its range
    u.robot.set_state(q)
    mujoco.mj_forward(u.model, u.data)
    assert env.step(np.zeros(7))[-1]["violation_joint_limits"]


def test_a_grasp_lost_in_the_pull_is_taken_again():
    env, expert, obs = _expert_until(10, "pull")
    info = None
    while obs["drawer_opening_m"][0] < 0.06:
        obs, _, _, _, info = env.step(expert.predict(obs, deterministic=True)[0])
    for _ in range(10):  # the hand opens in mid-pull (a fault, a slip)
        action = expert.predict(obs, deterministic=True)[0].copy()
        action[6] = -1.0
        obs, _, _, _, info = env.step(action)
    assert not info["is_grasped"] and expert.phase == "approach" and expert.attempt == 2
    for _ in range(500):
        obs, _, _, _, info = env.step(expert.predict(obs, deterministic=True)[0])
        assert not any(info[k] for k in VIOLATIONS)
    assert info["is_success"] and expert.attempt == 2


@pytest.mark.parametrize("seed", [1, 2])
def test_the_expert_succeeds_without_violations(seed):
    _, infos, phases, _ = _episode(seed)
    assert infos[-1]["is_success"], phases[-1]
    assert not any(info[k] for info in infos for k in VIOLATIONS)
    assert not infos[-1]["pull_force_exceeded"]


def test_a_stalled_approach_detours_and_the_drawer_opens():
    """Seed 9 (the cabinet at x >= 0.29 m turned toward +x): the funnel's approach
    stalls with the elbow at joint 3's lower box and never gets out; the detour (the
    default) gets it out and the drawer opens, no constraint broken."""
    env = gym.make("JacoDrawer-v0")
    stuck = DrawerExpert(env.unwrapped.control_dt, DrawerConfig(stall_s=1e6))
    obs, _ = env.reset(seed=9)
    for _ in range(300):
        obs = env.step(stuck.predict(obs, deterministic=True)[0])[0]
    qpos = obs["observation"][STATE_LAYOUT["qpos"]]
    assert stuck.phase == "approach" and stuck.detours == 0
    assert qpos[2] - THESIS_JOINT_LOW_RAD[2] < 0.1
    expert = DrawerExpert(env.unwrapped.control_dt)
    obs, info = env.reset(seed=9)
    infos, done = [info], False
    while not done:
        obs, _, terminated, truncated, info = env.step(expert.predict(obs, deterministic=True)[0])
        infos.append(info)
        done = terminated or truncated
    assert info["is_success"] and expert.detours == 1 and expert.attempt == 1
    assert not any(i[k] for i in infos for k in VIOLATIONS)
    assert not info["pull_force_exceeded"]


def test_an_expert_episode_is_deterministic():
    _, a_infos, _, a_actions = _episode(6)
    _, b_infos, _, b_actions = _episode(6)
    np.testing.assert_array_equal(a_actions, b_actions)
    for a, b in zip(a_infos, b_infos, strict=True):
        for key in ("drawer_opening_m", "pull_force_n", "max_pull_force_n", "position_error_m"):
            assert a[key] == b[key], key


@pytest.mark.parametrize("reward_type", ["dense", "sparse"])
def test_compute_reward_equals_the_step_reward(reward_type):
    env = gym.make("JacoDrawer-v0", reward_type=reward_type)
    expert = DrawerExpert(env.unwrapped.control_dt)
    _, rewards = compute_reward_matches_steps(env, expert, 7, 300, atol=1e-9)
    if reward_type == "dense":
        assert max(rewards) >= 1.0  # the success term came in
    else:
        assert set(rewards) == {-1.0, 0.0}


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"open_m": 0.0}, "open_m"),
        ({"open_m": 0.25}, "open_m"),
        ({"open_m": float("nan")}, "open_m"),
        ({"pull_force_bound_n": -5.0}, "pull_force_bound_n"),
        ({"pull_force_bound_n": float("inf")}, "pull_force_bound_n"),
        ({"reward_type": "shaped"}, "reward_type"),
        ({"orientation_weight": -1.0}, "orientation_weight"),
    ],
)
def test_bad_keywords_raise(kwargs, message):
    with pytest.raises(ValueError, match=message):
        gym.make("JacoDrawer-v0", **kwargs)


def test_bad_expert_settings_raise():
    with pytest.raises(ValueError, match="pull_lead_m"):
        DrawerConfig(pull_lead_m=0.0)
    with pytest.raises(ValueError, match="pull_done_m"):
        DrawerConfig(pull_to_m=0.15, pull_done_m=0.18)


def test_the_expert_rejects_observations_of_other_tasks():
    expert = DrawerExpert()
    obs, _ = gym.make("JacoPickUp-v0").reset(seed=0)
    with pytest.raises(KeyError, match="drawer_axis"):
        expert.predict(obs)
    obs, _ = gym.make("JacoDrawer-v0").reset(seed=0)
    obs["pull_force_n"] = np.array([np.nan])
    with pytest.raises(ValueError, match="pull_force_n"):
        expert.predict(obs)


def test_the_camera_finds_the_handle_and_the_expert_opens_the_drawer_with_it():
    env, infos, _, _ = _episode(8, goal_source="camera")
    u = env.unwrapped
    result = u.last_perception
    assert result.method == "drawer_handle" and len(result.objects) == 1
    assert infos[0]["goal_found"] and infos[0]["objects_not_found"] == ()
    seen, truth = result.objects[0].goal, infos[0]["true_goal_pose"]
    assert 0.0 < np.linalg.norm(seen[:3] - truth[:3]) < 0.01
    assert result.objects[0].width_m == pytest.approx(0.022, abs=0.006)  # the 22 mm bar
    assert infos[-1]["is_success"]
    assert not any(info[k] for info in infos for k in VIOLATIONS)
