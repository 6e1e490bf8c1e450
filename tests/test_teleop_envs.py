"""JacoTeleop-v0 and JacoSharedAutonomy-v0 with simulated users and the reference
teleoperation policy: closed-loop success, the noisy/laggy ordering, hidden goals,
wrong goals, homing, grasping, info counters and construction errors."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import jaco_env
from jaco_env.kinematics import jacobian
from jaco_env.robot import STATE_LAYOUT
from jaco_env.users.joystick import COMMAND_LAYOUT, JoystickInput
from jaco_env.users.models import UserModel
from policies.core.homing import Homing
from policies.teleop import TeleopPolicy

POLICY = TeleopPolicy()


def _episode(env, seed):
    obs, info = env.reset(seed=seed)
    while True:
        obs, _, terminated, truncated, info = env.step(POLICY.predict(obs)[0])
        if terminated or truncated:
            return info


def _stats(user, seeds, **user_kwargs):
    env = gym.make("JacoTeleop-v0", user=user, user_kwargs=user_kwargs)
    infos = [_episode(env, s) for s in seeds]
    success = np.mean([i["is_success"] for i in infos])
    time_s = np.mean([i["time_s"] for i in infos])  # censored at the time limit
    return success, time_s


def test_ids_registered():
    assert {"JacoTeleop-v0", "JacoSharedAutonomy-v0"} <= set(jaco_env.ENV_IDS)


def test_goal_directed_user_with_teleop_policy_succeeds_90_percent():
    success, time_s = _stats("goal_directed", range(20))
    assert success >= 0.9, success
    assert time_s < 0.75 * 20.0


def test_noisy_and_laggy_users_succeed_less_often_and_more_slowly():
    """Noise at the middle of the range of Reddy et al. / Yoneda et al. (noisy 0.3,
    laggy 0.9); the defaults (0.15, 0.8) are in the slow test below."""
    seeds = range(12)
    base = _stats("goal_directed", seeds)
    noisy = _stats("noisy", seeds, noise_prob=0.3)
    laggy = _stats("laggy", seeds, lag_prob=0.9)
    for name, (success, time_s) in (("noisy", noisy), ("laggy", laggy)):
        assert success < base[0], (name, success, base)
        assert time_s > base[1], (name, time_s, base)


@pytest.mark.slow
def test_literature_default_users_are_slower_and_combined_noise_fails_more():
    seeds = range(40)
    base = _stats("goal_directed", seeds)
    noisy = _stats("noisy", seeds)
    laggy = _stats("laggy", seeds)
    both = _stats("laggy+noisy", seeds)
    assert base[0] >= noisy[0] and base[0] >= laggy[0] and both[0] < min(noisy[0], laggy[0])
    assert base[1] < noisy[1] < both[1] and base[1] < laggy[1] < both[1]


def test_shared_autonomy_hides_the_true_goal_unless_revealed():
    env = gym.make("JacoSharedAutonomy-v0")
    obs, info = env.reset(seed=0)
    assert set(obs) == {"observation", "candidate_goals", "user_command", "obstacles"}
    assert obs["candidate_goals"].shape == (3 * 7,)
    assert info["true_goal_index"] in range(3)
    oracle = gym.make("JacoSharedAutonomy-v0", reveal_goal=True, n_goals=4)
    obs, info = oracle.reset(seed=0)
    goals = obs["candidate_goals"].reshape(4, 7)
    np.testing.assert_array_equal(obs["desired_goal"], goals[info["true_goal_index"]])


def test_user_view_shows_the_state_and_protects_the_goals():
    env = gym.make("JacoSharedAutonomy-v0", require_grasp=True).unwrapped
    obs, info = env.reset(seed=4)
    view = env.user_view()
    robot = env.robot
    np.testing.assert_array_equal(view.ee_pos, robot.ee_pos)
    np.testing.assert_array_equal(view.ee_rot, robot.ee_rot)
    np.testing.assert_array_equal(view.ee_quat, obs["observation"][STATE_LAYOUT["ee_quat"]])
    np.testing.assert_array_equal(view.candidate_goals.ravel(), obs["candidate_goals"])
    assert view.goal_index == info["true_goal_index"] and view.grasp and not view.homing
    with pytest.raises(ValueError, match="read-only"):
        view.candidate_goals[0, 0] = 1.0


def test_true_goal_is_drawn_among_candidates():
    env = gym.make("JacoSharedAutonomy-v0", n_goals=3)
    goals = {env.reset(seed=s)[1]["true_goal_index"] for s in range(15)}
    assert goals == {0, 1, 2}


def test_shared_autonomy_closed_loop_reaches_the_true_goal():
    env = gym.make("JacoSharedAutonomy-v0")
    infos = [_episode(env, s) for s in range(5)]
    assert all(i["is_success"] and not i["is_wrong_goal"] for i in infos)


def test_reaching_another_candidate_is_a_wrong_goal():
    env = gym.make("JacoSharedAutonomy-v0").unwrapped
    _, info = env.reset(seed=1)
    other = (info["true_goal_index"] + 1) % env.n_goals
    q = env.solve_ik(env.candidate_goals[other])
    env.robot.set_state(q)
    _, reward, terminated, _, info = env.step(np.zeros(7))
    assert terminated and info["is_wrong_goal"] and not info["is_success"]
    assert info["reward_wrong_goal"] == -env.wrong_goal_penalty
    assert reward == pytest.approx(sum(v for k, v in info.items() if k.startswith("reward_")))


def test_success_reward_and_counters_in_info():
    env = gym.make("JacoTeleop-v0")
    info = _episode(env, 3)
    assert info["is_success"] and info["reward_success"] == 1.0
    assert info["mode_switches"] >= 2
    assert 0 < info["user_switch_time_s"] < info["time_s"]
    assert 0 < info["user_effort_s"] < info["time_s"]
    assert info["user_idle_time_s"] >= info["user_switch_time_s"] - 0.1


def test_agreement_term_rewards_following_the_user():
    env = gym.make("JacoTeleop-v0", agreement_weight=1.0)

    def agreement(sign):
        obs, _ = env.reset(seed=0)
        values = []
        for _ in range(40):
            obs, _, _, _, info = env.step(sign * POLICY.predict(obs)[0])
            values.append(info["reward_agreement"])
        values = np.array(values)
        assert np.all(np.abs(values) <= 1.0)
        return values[values != 0.0]  # 0 while the user commands no motion

    follow, oppose = agreement(1.0), agreement(-1.0)
    assert len(follow) > 10 and np.mean(follow) > 0.8
    assert np.mean(oppose) < -0.8


class _HomingUser(UserModel):
    """Pushes forward, then presses both buttons, then pushes forward again."""

    def reset(self, rng, *, goal_index=0, n_goals=1, dt_s):
        super().reset(rng, goal_index=goal_index, n_goals=n_goals, dt_s=dt_s)
        self.k = 0

    def act(self, view):
        self.k += 1
        if self.k == 30:
            return JoystickInput(buttons=(True, True))
        return JoystickInput(axes=[0, 1, 0])


def test_home_request_blocks_the_user_until_the_arm_is_home():
    env = gym.make("JacoTeleop-v0", user=_HomingUser())
    obs, _ = env.reset(seed=0)
    home_flag = COMMAND_LAYOUT["home_request"].start
    flags = []
    for _ in range(200):
        obs, _, _, _, info = env.step(POLICY.predict(obs)[0])
        flags.append(obs["user_command"][home_flag])
        if flags[-1]:
            assert not np.any(obs["user_command"][COMMAND_LAYOUT["twist"]])
    flags = np.array(flags)
    start = int(np.argmax(flags))
    assert start == 28 and flags[start:].sum() > 5, "homing takes a while"
    end = start + int(np.argmin(flags[start:]))
    assert end > start and not flags[end:].any(), "commands accepted once home"
    assert info["user_mode"] == 1


class _HomeAlwaysUser(UserModel):
    """Holds both buttons (the soak's ``BothButtonsUser``)."""

    def act(self, view):
        return JoystickInput(buttons=(True, True))


def test_homing_from_far_poses_keeps_the_measured_ee_speed_limit():
    """Joint-space homing from far poses at a coarse control period: the EE speed
    MuJoCo measures stays under the envs' 0.4 m/s (+2 %) limit, where the
    proportional law alone would command more (the soak found 0.53 m/s before the
    homing had an EE speed filter)."""
    env = gym.make("JacoTeleop-v0", user=_HomeAlwaysUser(), control_dt=0.05)
    robot, rng = env.unwrapped.robot, np.random.default_rng(3)
    unfiltered = Homing(ee_speed_max_mps=None, ee_angular_speed_max_radps=None)
    worst, tested = 0.0, 0
    while tested < 4:
        env.reset(seed=tested)
        q = robot.qpos + rng.uniform(-1.2, 1.2, 6)
        lim = robot.joint_limited
        q[lim] = np.clip(q[lim], robot.joint_low[lim] + 0.2, robot.joint_high[lim] - 0.2)
        robot.set_state(q)
        v = np.linalg.norm((jacobian(q) @ unfiltered.command(q))[:3])
        if robot.state_vector()[STATE_LAYOUT["ee_pos"]][2] < 0.15 or v < 0.5:
            continue  # a pose where the filter matters, clear of the table
        tested += 1
        obs, *_ = env.step(np.zeros(7, np.float32))  # a fresh observation of the pose
        for _ in range(60):
            obs, _, _, _, info = env.step(POLICY.predict(obs)[0])
            worst = max(worst, info["ee_speed_mps"])
    assert 0.3 < worst <= 0.4 * 1.02


def test_homing_moves_each_joint_command_from_its_velocity_by_at_most_the_step():
    """A home request during a fast motion: the command leaves the measured joint
    velocities by at most one acceleration step (the soak measured 0.44 m/s from a
    jump), then the EE speed filter applies."""
    homing = Homing(max_velocity_change_radps=0.4)
    rng = np.random.default_rng(5)
    limited = 0
    for _ in range(50):
        q = rng.uniform(0.5, 5.5, 6)
        v = rng.uniform(-0.6, 0.6, 6)
        u = homing.command(q, v)
        twist = jacobian(q) @ u
        filtered = np.linalg.norm(twist[:3]) >= homing.ee_speed_max_mps - 1e-6 or (
            np.linalg.norm(twist[3:]) >= homing.ee_angular_speed_max_radps - 1e-6
        )
        # Only the EE filter's scaling (toward zero) may take a joint further.
        assert filtered or np.all(np.abs(u - v) <= 0.4 + 1e-9)
        limited += not filtered
        free = Homing().command(q, v)  # no step limit: the former command
        np.testing.assert_array_equal(free, Homing().command(q))
    assert limited > 10
    with pytest.raises(ValueError, match="max_velocity_change_radps"):
        Homing(max_velocity_change_radps=0.0)


def test_grasp_variant_closes_the_hand_on_the_goal():
    env = gym.make("JacoTeleop-v0", require_grasp=True)
    info = _episode(env, 0)
    assert info["is_success"]
    assert env.unwrapped.fingers_on(info["target_object"]) >= 2


def test_policy_predicts_on_vector_env_batches():
    envs = gym.make_vec("JacoSharedAutonomy-v0", num_envs=2, vectorization_mode="sync")
    obs, _ = envs.reset(seed=[0, 1])
    action, state = POLICY.predict(obs)
    assert action.shape == (2, 7) and action.dtype == np.float32 and state is None
    assert envs.action_space.contains(action)
    envs.close()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"user": "sleepy"}, "valid models"),
        ({"user": "noisy", "user_kwargs": {"kappa": 1.0}}, "valid:"),
        ({"user": _HomingUser(), "user_kwargs": {"lag_prob": 0.1}}, "user_kwargs"),
        ({"n_goals": 0}, "n_goals"),
        ({"n_goals": 6}, "n_goals"),
        ({"dead_zone": 1.2}, "dead_zone"),
    ],
)
def test_bad_construction_arguments_raise(kwargs, message):
    with pytest.raises(ValueError, match=message):
        gym.make("JacoSharedAutonomy-v0", **kwargs)


class _FakeViewer:
    def __init__(self, frames):
        self.frames, self.synced = frames, 0

    def is_running(self):
        return self.synced < self.frames

    def sync(self):
        self.synced += 1


def test_person_session_loop_with_injected_key_events():
    from jaco_env.users.adapters import KEY_UP, KeyboardAdapter, PersonUser
    from policies.teleop.session import run_session

    keyboard = KeyboardAdapter(hold_s=1e9)
    env = gym.make("JacoTeleop-v0", user=PersonUser(keyboard))
    env.reset(seed=0)
    start = env.unwrapped.robot.ee_pos
    keyboard.key_callback(KEY_UP)  # forward push: -Y of the base at 0.2 m/s
    viewer = _FakeViewer(frames=40)
    run_session(env, POLICY, viewer, realtime=False)
    moved = env.unwrapped.robot.ee_pos - start
    assert viewer.synced == 40
    assert moved[1] < -0.1 and abs(moved[0]) < 0.03 and abs(moved[2]) < 0.03
