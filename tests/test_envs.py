"""Generic tests run over every registered id (Gymnasium's tests/envs/test_envs.py and
dm_control's suite_test.py): checkers, determinism, pickling, vector envs, the reward
contract and the action contract."""

from __future__ import annotations

import pickle
import subprocess
import sys
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env

import jaco_env
from jaco_env.envs.base import JacoBaseEnv
from jaco_env.robot import STATE_LAYOUT

ENV_IDS = jaco_env.ENV_IDS


def _rollout(env: gym.Env, seed: int, n_steps: int = 30):
    obs, info = env.reset(seed=seed)
    env.action_space.seed(seed)
    out = [(obs, 0.0, info)]
    for _ in range(n_steps):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        out.append((obs, reward, info))
        if terminated or truncated:
            break
    return out


def _flatten(obs) -> np.ndarray:
    if isinstance(obs, dict):
        return np.concatenate([np.ravel(obs[k]) for k in sorted(obs)])
    return np.ravel(obs)


def test_registry_lists_every_id():
    assert "JacoReach-v0" in ENV_IDS
    for env_id in ENV_IDS:
        assert env_id in gym.registry


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_gymnasium_check_env_without_warnings(env_id):
    env = gym.make(env_id).unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    messages = [str(w.message) for w in caught]
    assert not messages, messages
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_sb3_check_env(env_id):
    sb3_env_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    # SB3 reads compute_reward off the env itself; Gymnasium 1.x wrappers do not forward it.
    env = gym.make(env_id).unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_env_checker.check_env(env, warn=True)
    # Actions are physical joint velocities (rad/s) by design; learners rescale with
    # gymnasium.wrappers.RescaleAction. Every other SB3 warning fails the test.
    messages = [
        str(w.message) for w in caught if "symmetric and normalized Box" not in str(w.message)
    ]
    assert not messages, messages


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_two_runs_under_one_seed_are_identical(env_id):
    a = _rollout(gym.make(env_id), seed=123)
    b = _rollout(gym.make(env_id), seed=123)
    assert len(a) == len(b)
    for (oa, ra, ia), (ob, rb, ib) in zip(a, b, strict=True):
        np.testing.assert_array_equal(_flatten(oa), _flatten(ob))
        assert ra == rb
        assert ia.keys() == ib.keys()
        for k in ia:
            np.testing.assert_array_equal(np.asarray(ia[k]), np.asarray(ib[k]), err_msg=k)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_different_seeds_give_different_episodes(env_id):
    env = gym.make(env_id)
    o1, _ = env.reset(seed=1)
    o2, _ = env.reset(seed=2)
    assert not np.array_equal(_flatten(o1), _flatten(o2))


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_pickled_env_continues_identically(env_id):
    env = gym.make(env_id)
    env.reset(seed=7)
    env.action_space.seed(7)
    for _ in range(5):
        env.step(env.action_space.sample())
    clone = pickle.loads(pickle.dumps(env))
    action = env.action_space.sample()
    o1, r1, *_ = env.step(action)
    o2, r2, *_ = clone.step(action)
    np.testing.assert_array_equal(_flatten(o1), _flatten(o2))
    assert r1 == r2


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_make_vec_with_two_envs(env_id):
    envs = gym.make_vec(env_id, num_envs=2, vectorization_mode="sync")
    obs, _ = envs.reset(seed=[0, 1])
    single = gym.make(env_id)
    first, _ = single.reset(seed=0)
    for key in first:
        np.testing.assert_array_equal(obs[key][0], first[key])
    per_env = [_flatten({k: v[i] for k, v in obs.items()}) for i in range(2)]
    assert not np.array_equal(per_env[0], per_env[1]), "two seeds, two scenes"
    obs, reward, terminated, truncated, _ = envs.step(envs.action_space.sample())
    assert reward.shape == terminated.shape == truncated.shape == (2,)
    assert envs.observation_space.contains(obs)
    envs.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_reward_is_sum_of_info_terms(env_id):
    for _, reward, info in _rollout(gym.make(env_id), seed=3)[1:]:
        terms = {k: v for k, v in info.items() if k.startswith("reward_")}
        assert terms, "reward terms must be reported in info"
        assert reward == pytest.approx(sum(terms.values()), abs=1e-12)


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize(
    ("action", "message"),
    [
        (np.full(7, np.nan), "NaN"),
        (np.array([0, 0, np.inf, 0, 0, 0, 0.0]), "infinite"),
        (np.zeros(6), "shape"),
        (np.zeros((2, 7)), "shape"),
    ],
)
def test_bad_action_raises_and_leaves_state_untouched(env_id, action, message):
    env = gym.make(env_id).unwrapped
    env.reset(seed=0)
    env.step(env.action_space.sample())
    qpos, qvel, ctrl, t = (
        env.data.qpos.copy(),
        env.data.qvel.copy(),
        env.data.ctrl.copy(),
        env.data.time,
    )
    with pytest.raises(ValueError, match=message):
        env.step(action)
    np.testing.assert_array_equal(env.data.qpos, qpos)
    np.testing.assert_array_equal(env.data.qvel, qvel)
    np.testing.assert_array_equal(env.data.ctrl, ctrl)
    assert env.data.time == t


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_out_of_range_action_is_clipped_to_actuator_ranges(env_id):
    env = gym.make(env_id).unwrapped
    env.reset(seed=0)
    env.step(np.full(7, 100.0))
    ctrl = env.data.ctrl
    np.testing.assert_allclose(ctrl[env.robot.arm_actuators], env.robot.joint_vel_high)
    np.testing.assert_allclose(ctrl[env.robot.finger_actuators], env.robot.finger_vel_high)
    env.step(np.full(7, -100.0))
    np.testing.assert_allclose(ctrl[env.robot.arm_actuators], env.robot.joint_vel_low)


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("mode", ["rgb_array", "depth_array"])
def test_headless_rendering(env_id, mode):
    env = gym.make(env_id, render_mode=mode, width=160, height=90)
    env.reset(seed=0)
    frame = env.render()
    env.close()
    if mode == "rgb_array":
        assert frame.shape == (90, 160, 3) and frame.dtype == np.uint8
        assert frame.std() > 5, "the frame should show the scene, not a flat colour"
    else:
        assert frame.shape == (90, 160)
        assert 0.1 < float(frame.min()) < 3.0, "depth is metric"


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_dt_is_the_control_period(env_id):
    env = gym.make(env_id, control_dt=0.1)
    base = env.unwrapped
    assert base.dt == pytest.approx(0.1) == base.frame_skip * base.model.opt.timestep
    assert base.control_dt == base.dt
    _, info = env.reset(seed=0)
    for k in range(1, 4):
        info = env.step(np.zeros(7))[-1]
        assert info["time_s"] == pytest.approx(k * base.dt)
        assert base.data.time == pytest.approx(k * base.dt)


def test_jaco_env_imports_nothing_from_policies():
    code = (
        "import sys, pkgutil, importlib, gymnasium as gym, jaco_env\n"
        "for m in pkgutil.walk_packages(jaco_env.__path__, 'jaco_env.'):\n"
        "    importlib.import_module(m.name)\n"
        "for env_id in jaco_env.ENV_IDS:\n"
        "    gym.make(env_id).reset(seed=0)\n"
        "assert 'jaco_env.envs.teleop' in sys.modules\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] == 'policies')\n"
        "assert not bad, bad\n"
    )
    root = Path(__file__).resolve().parents[1]
    result = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr[-2000:]


class _HoldStillEnv(JacoBaseEnv):
    """A minimal task on the hooks: keep the EE where it started; ends after 3 steps."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        low, high = self.robot.state_bounds()
        self.observation_space = spaces.Dict(
            {
                "observation": spaces.Box(low, high, dtype=np.float64),
                "start": spaces.Box(-3.0, 3.0, (3,), dtype=np.float64),
            }
        )
        self.after_physics_calls: list[bool] = []

    def _reset_task(self):
        self.start = self.robot.ee_pos
        self.steps = 0
        self.after_physics_calls = []

    def _task_obs(self, state):
        return {"start": self.start.copy()}

    def _evaluate(self, state) -> dict[str, Any]:
        self.steps += 1
        drift = float(np.linalg.norm(state[STATE_LAYOUT["ee_pos"]] - self.start))
        return {"drift_m": drift, "is_success": drift < 0.01}

    def _reward_terms(self, state, outcome):
        return {"drift": -outcome["drift_m"], "alive": 0.5}

    def _is_terminated(self, outcome):
        return self.steps >= 3

    def _after_physics(self, state, terminated):
        self.after_physics_calls.append(terminated)

    def _task_info(self, state):
        return {"steps": self.steps}

    def _reset_outcome(self, state):
        return {"drift_m": 0.0, "is_success": True}, {"drift": 0.0, "alive": 0.0}


def test_a_custom_task_fills_the_hooks():
    env = _HoldStillEnv()
    obs, info = env.reset(seed=0)
    assert list(obs) == ["observation", "start"]
    np.testing.assert_array_equal(obs["start"], obs["observation"][STATE_LAYOUT["ee_pos"]])
    assert list(info)[:4] == ["drift_m", "is_success", "steps", "time_s"]
    assert info["reward_alive"] == 0.0 and info["time_s"] == 0.0
    assert {"ee_speed_mps", "violation_ground", "violation_speed"} <= set(info)
    rewards, ends = [], []
    for _ in range(3):
        obs, reward, terminated, truncated, info = env.step(np.full(7, 0.3))
        rewards.append(reward)
        ends.append(terminated)
        assert not truncated
        assert reward == pytest.approx(0.5 - info["drift_m"])
        assert info["reward_drift"] == -info["drift_m"]
    assert ends == [False, False, True]
    assert env.after_physics_calls == [False, False, True]
    assert info["steps"] == 3 and info["drift_m"] > 0.0 and rewards[-1] < rewards[0]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    assert not [str(w.message) for w in caught]


def test_a_task_must_fill_the_reset_hook():
    class _NoTask(JacoBaseEnv):
        pass

    with pytest.raises(NotImplementedError):
        _NoTask().reset(seed=0)
