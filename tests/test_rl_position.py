"""``JacoReachPosition-v0`` (the position goal of ``JacoReachEnv``) and its SAC + HER
baseline: success rule, rewards, ``compute_reward`` on batches, spaces, a short run of
``benchmarks.train_sac_her`` and the shipped checkpoint."""

from __future__ import annotations

import csv
import json

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

import jaco_env
from jaco_env.envs.reach import POSITION_SUCCESS_M, PREGRASP_STANDOFF_M, JacoReachEnv
from jaco_env.kinematics import quat_z_axis

ENV_ID = "JacoReachPosition-v0"


def make(**kwargs):
    return gym.make(ENV_ID, **kwargs).unwrapped


def _rollout(env, seed: int, n: int = 40):
    """(achieved goal, desired goal, reward, info) of each step under random actions."""
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    out = []
    for _ in range(n):
        obs, reward, _, _, info = env.step(env.action_space.sample())
        out.append((obs["achieved_goal"], obs["desired_goal"], reward, info))
    return out


def test_registered_with_the_position_goal_and_a_short_episode():
    assert ENV_ID in jaco_env.ENV_IDS
    env = gym.make(ENV_ID)
    assert env.spec.max_episode_steps == 100  # 5 s at 20 Hz; the NMPC needs 2.8-4.2 s
    base = env.unwrapped
    assert isinstance(base, JacoReachEnv) and base.goal_kind == "position"
    assert base.success_position_m == POSITION_SUCCESS_M == 0.03
    assert make(success_position_m=0.05).success_position_m == 0.05
    assert gym.make("JacoReach-v0").unwrapped.success_position_m == 0.01


def test_observation_shapes_and_goals():
    env = make()
    obs, info = env.reset(seed=3)
    assert {k: v.shape for k, v in obs.items()} == {
        "observation": (28,),
        "achieved_goal": (3,),
        "desired_goal": (3,),
        "obstacles": (25,),
    }
    assert env.observation_space.contains(obs)
    np.testing.assert_array_equal(obs["achieved_goal"], obs["observation"][15:18])
    np.testing.assert_array_equal(env.goal, info["true_goal_pose"])
    # The goal: the pre-grasp point, 10 cm in front of the grasp along its approach axis.
    assert env.standoff_m == PREGRASP_STANDOFF_M == 0.10
    grasp = info["true_goal_pose"]
    expected = grasp[:3] - PREGRASP_STANDOFF_M * quat_z_axis(grasp[3:])
    np.testing.assert_allclose(obs["desired_goal"], expected, atol=1e-12)
    np.testing.assert_array_equal(obs["desired_goal"], info["true_goal_position"])
    assert np.linalg.norm(obs["desired_goal"] - grasp[:3]) == pytest.approx(0.10)
    pose = gym.make("JacoReach-v0").reset(seed=3)
    assert pose[0]["desired_goal"].shape == (7,)
    np.testing.assert_array_equal(pose[0]["desired_goal"], grasp)
    np.testing.assert_array_equal(pose[0]["observation"], obs["observation"])  # same scene
    # No stand-off: the grasp position itself.
    at_grasp = make(standoff_m=0.0).reset(seed=3)[0]
    np.testing.assert_array_equal(at_grasp["desired_goal"], grasp[:3])


def _position_ik(env, target: np.ndarray) -> np.ndarray | None:
    """Position-only damped least squares from home inside the model's joint ranges."""
    m, r = env.model, env.robot
    d = mujoco.MjData(m)
    q, jp = jaco_env.HOME_QPOS.copy(), np.zeros((3, m.nv))
    for _ in range(300):
        d.qpos[r.qpos_adr] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        e = target - d.site_xpos[r.ee_site]
        if np.linalg.norm(e) < 1e-3:
            return q
        mujoco.mj_jacSite(m, d, jp, None, r.ee_site)
        jac = jp[:, r.dof_adr]
        step = jac.T @ np.linalg.solve(jac @ jac.T + 1e-4 * np.eye(3), e)
        q = np.clip(q + np.clip(step, -0.3, 0.3), r.joint_low, r.joint_high)
    return None


def test_the_pregrasp_goal_is_reachable_and_clear_of_every_object():
    """Over scenes of five objects, the goal is reachable by the EE point, and the
    whole success ball around it is outside every object (target and distractors)."""
    env = make(n_objects=5)
    m = env.model
    for seed in range(20):
        obs, _ = env.reset(seed=seed)
        goal = obs["desired_goal"]
        assert _position_ik(env, goal) is not None, seed
        for name in env.objects:
            for g in np.flatnonzero(m.geom_bodyid == m.body(name).id):
                centre, size = env.data.geom_xpos[g], m.geom_size[g]
                box = m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
                radius = np.hypot(size[0], size[1]) if box else size[0]
                half_height = size[2] if box else size[1]
                clear = np.linalg.norm(goal[:2] - centre[:2]) - radius
                above = goal[2] - (centre[2] + half_height)
                assert max(clear, above) > POSITION_SUCCESS_M, (seed, name, clear, above)


def test_bad_standoff_raises():
    with pytest.raises(ValueError, match="standoff_m must be a finite number"):
        make(standoff_m=-0.1)
    with pytest.raises(ValueError, match="standoff_m must be a finite number"):
        make(standoff_m=float("nan"))
    with pytest.raises(ValueError, match=r"standoff_m must be a finite number in \[0, 0.5\]"):
        make(standoff_m=100)  # the target would leave the observation's bounds
    with pytest.raises(ValueError, match="goal='position' only"):
        gym.make("JacoReach-v0", standoff_m=0.1)


def test_bad_goal_raises():
    with pytest.raises(ValueError, match="goal must be one of"):
        gym.make("JacoReach-v0", goal="joints")


def test_success_is_the_position_alone():
    env = make()
    env.reset(seed=2)
    goal = env.goal_position
    q = _position_ik(env, goal)
    env.robot.set_state(q)
    _, reward, terminated, _, info = env.step(np.zeros(7))
    assert info["is_success"] and info["position_error_m"] < 0.01 and not terminated
    assert reward == pytest.approx(-info["position_error_m"])
    # Turn the wrist: the orientation is off by far more than the pose task's 3 deg,
    # the position barely moves: still a success here, not in the pose task.
    q_turned = q.copy()
    q_turned[5] += 0.8  # the last joint turns the hand about its approach axis
    env.robot.set_state(q_turned)
    _, _, _, _, info = env.step(np.zeros(7))
    assert info["orientation_error_rad"] > np.radians(20)
    assert info["position_error_m"] < POSITION_SUCCESS_M and info["is_success"]
    for offset, reached in ((0.029, True), (0.031, False)):
        assert env.is_reached(goal + np.array([offset, 0.0, 0.0]), goal) == reached
    batch = goal + np.array([[0.0, 0.0, 0.01], [0.0, 0.04, 0.0]])
    np.testing.assert_array_equal(env.is_reached(batch, goal), [True, False])


@pytest.mark.parametrize("reward_type", ["dense", "sparse"])
def test_reward_and_compute_reward_on_batches_equal_the_steps(reward_type):
    env = make(reward_type=reward_type)
    steps = _rollout(env, seed=5)
    achieved = np.stack([s[0] for s in steps])
    desired = np.stack([s[1] for s in steps])
    rewards = np.array([s[2] for s in steps])
    infos = [s[3] for s in steps]
    terms = [{k for k in i if k.startswith("reward_")} for i in infos]
    errors = np.array([i["position_error_m"] for i in infos])
    if reward_type == "dense":
        np.testing.assert_array_equal(rewards, -errors)
        assert all(t == {"reward_position"} for t in terms)
    else:
        np.testing.assert_array_equal(rewards, np.where(errors < 0.03, 0.0, -1.0))
        assert all(t == {"reward_success"} for t in terms)
    batch = env.compute_reward(achieved, desired, infos)
    assert batch.shape == (len(steps),)
    np.testing.assert_array_equal(batch, rewards)
    for a, d, r, i in steps[:5]:  # one at a time, as step computes it
        assert env.compute_reward(a, d, i) == r
    # HER's relabelled goals: achieved positions as goals, a (B, 3) x (B, 3) batch,
    # through the VecEnv method SB3's HerReplayBuffer calls.
    goals = achieved[::-1]
    vec = DummyVecEnv([lambda: gym.make(ENV_ID, reward_type=reward_type)])
    (her,) = vec.env_method("compute_reward", achieved, goals, [{}] * len(goals), indices=[0])
    expected = [env.compute_reward(a, g, {}) for a, g in zip(achieved, goals, strict=True)]
    np.testing.assert_array_equal(her, expected)
    if reward_type == "sparse":
        assert her[len(goals) // 2] == 0.0  # its own achieved goal: reached
    vec.close()


def test_random_actions_rarely_succeed():
    env = gym.make(ENV_ID)
    env.action_space.seed(0)
    successes = 0
    for seed in range(10_000, 10_003):
        env.reset(seed=seed)
        done = False
        while not done:
            _, _, terminated, truncated, info = env.step(env.action_space.sample())
            done = terminated or truncated
        successes += info["is_success"]
    assert successes == 0


def test_training_script_runs_and_writes_its_outputs(tmp_path, monkeypatch):
    from benchmarks import train_sac_her
    from policies.learning.learned import load_policy

    monkeypatch.chdir(tmp_path)
    export = tmp_path / "small" / "agent.zip"
    args = ["--total-timesteps", "500", "--learning-starts", "100", "--eval-freq", "250"]
    args += ["--eval-episodes", "2", "--net-arch", "32", "32", "--export", str(export)]
    (result,) = train_sac_her.main(args)
    run = tmp_path / result["run_dir"]
    for name in ("args.json", "progress.csv", "eval.csv", "learning_curve.png"):
        assert (run / name).stat().st_size > 0, name
    assert (run / "model.zip").exists() and (run / "model.json").exists()
    with (run / "eval.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["env_steps"]) for r in rows] == [0, 250, 500]
    assert all(0.0 <= float(r["success_rate"]) <= 1.0 for r in rows)
    with (run / "progress.csv").open() as fh:
        header = next(csv.reader(fh))
    assert "train/critic_loss" in header and "eval/success_rate" in header
    side = json.loads((run / "model.json").read_text())
    assert side["env_id"] == ENV_ID and side["seed"] == 0 and side["total_timesteps"] == 500
    assert side["observation"] == "dict" and side["replay_buffer"] == "HerReplayBuffer"
    assert side["evaluation"]["held_out_seeds"] == [10_000, 10_001]
    assert side["hyperparameters"]["n_sampled_goal"] == 4
    # The run's model and the small export load and act on raw observations.
    obs, _ = gym.make(ENV_ID).reset(seed=1)
    for path in (run / "model.zip", export):
        action, _ = load_policy(path).predict(obs)
        assert action.shape == (7,) and np.isfinite(action).all()
    batch = {k: np.stack([v, v]) for k, v in obs.items()}
    assert load_policy(export).predict(batch)[0].shape == (2, 7)
    assert export.stat().st_size < (run / "model.zip").stat().st_size
    # Several seeds: one curve with the mean and spread.
    png = train_sac_her.plot_curves([run / "eval.csv"] * 2, tmp_path / "two.png")
    assert png.stat().st_size > 0


def test_sac_her_trains_behind_the_safety_filter_and_plots_beside_a_baseline(tmp_path, monkeypatch):
    from benchmarks import train_sac_her

    monkeypatch.chdir(tmp_path)
    args = ["--total-timesteps", "300", "--learning-starts", "100", "--eval-freq", "150"]
    args += ["--eval-episodes", "1", "--net-arch", "16", "16"]
    (plain,) = train_sac_her.main(args)
    (filtered,) = train_sac_her.main([*args, "--safety-filter", "--baseline", plain["run_dir"]])
    run = tmp_path / filtered["run_dir"]
    with (run / "eval.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["env_steps"]) for r in rows] == [0, 150, 300]
    # Random early actions behind the filter: the filter acts, and nothing is violated.
    assert all(int(r["violation_steps"]) == 0 for r in rows)
    assert int(rows[-1]["train_violation_steps"]) == 0
    assert all(0.0 <= float(r["filter_share"]) <= 1.0 for r in rows)
    assert (run / "learning_curve_vs_baseline.png").stat().st_size > 0
    side = json.loads((run / "model.json").read_text())
    assert side["hyperparameters"]["safety_filter"] is True
    assert filtered["evaluation"]["safety_filter"] is True
    with (tmp_path / plain["run_dir"] / "eval.csv").open() as fh:
        plain_rows = list(csv.DictReader(fh))
    assert all(r["filter_share"] == "nan" for r in plain_rows)
    assert int(plain_rows[-1]["train_violation_steps"]) > 0  # uniform random actions
    with pytest.raises(ValueError, match="needs --safety-filter"):
        train_sac_her.main([*args, "--intervention-penalty", "0.1"])


def test_tqc_on_the_full_pose_runs_and_loads(tmp_path, monkeypatch):
    pytest.importorskip("sb3_contrib")
    from benchmarks import train_sac_her
    from policies.learning.learned import load_policy

    monkeypatch.chdir(tmp_path)
    args = ["--algo", "TQC", "--env-id", "JacoReach-v0", "--total-timesteps", "400"]
    args += ["--learning-starts", "310", "--eval-freq", "0", "--eval-episodes", "1"]
    args += ["--net-arch", "32", "32", "--batch-size", "32"]
    (result,) = train_sac_her.main(args)
    run = tmp_path / result["run_dir"]
    side = json.loads((run / "model.json").read_text())
    assert side["algo"] == "TQC" and side["env_id"] == "JacoReach-v0"
    policy = load_policy(run / "model.zip")
    assert type(policy.model).__name__ == "TQC"
    obs, _ = gym.make("JacoReach-v0").reset(seed=1)
    action, _ = policy.predict(obs)
    assert action.shape == (7,) and np.isfinite(action).all()


def test_ppo_script_runs_vectorised_and_writes_its_outputs(tmp_path, monkeypatch):
    from benchmarks import train_ppo_reach
    from policies.learning.learned import load_policy

    monkeypatch.chdir(tmp_path)
    export = tmp_path / "ppo.zip"
    args = ["--total-timesteps", "800", "--num-envs", "2", "--n-steps", "200"]
    args += ["--batch-size", "100", "--n-epochs", "1", "--eval-freq", "400"]
    args += ["--eval-episodes", "1", "--net-arch", "32", "32", "--export", str(export)]
    (result,) = train_ppo_reach.main(args)
    run = tmp_path / result["run_dir"]
    for name in ("args.json", "progress.csv", "eval.csv", "learning_curve.png", "results.json"):
        assert (run / name).stat().st_size > 0, name
    with (run / "eval.csv").open() as fh:
        steps = [int(r["env_steps"]) for r in csv.DictReader(fh)]
    assert steps == [0, 400, 800]  # counted over both envs; the last after the last update
    assert result["vec_env"] == "2 x SubprocVecEnv" and result["train_steps_per_s"] > 0
    side = json.loads((run / "model.json").read_text())
    assert side["algo"] == "PPO" and side["vec_env"] == "SubprocVecEnv"
    obs, _ = gym.make(ENV_ID).reset(seed=1)
    for path in (run / "model.zip", export):
        action, _ = load_policy(path).predict(obs)
        assert action.shape == (7,) and np.isfinite(action).all()


def test_several_seeds_give_one_mean_and_spread_curve(tmp_path, monkeypatch):
    from benchmarks import train_ppo_reach

    monkeypatch.chdir(tmp_path)
    args = ["--seeds", "0", "1", "--total-timesteps", "200", "--num-envs", "1"]
    args += ["--no-subprocess", "--n-steps", "200", "--batch-size", "100", "--n-epochs", "1"]
    args += ["--eval-freq", "0", "--eval-episodes", "1", "--net-arch", "16"]
    runs = train_ppo_reach.main(args)
    assert [r["seed"] for r in runs] == [0, 1]
    (combined,) = (tmp_path / "runs").glob("*__seeds_0-1__*")
    summary = json.loads((combined / "summary.json").read_text())
    assert summary["runs"] == [r["run_name"] for r in runs]
    assert (combined / "learning_curve.png").stat().st_size > 0


@pytest.mark.parametrize(
    "name, algo, budget",
    [("sac_her_reach_position", "SAC", 100_000), ("ppo_reach_position", "PPO", 1_000_000)],
)
def test_shipped_checkpoint_loads_by_name_and_beats_random(name, algo, budget):
    from policies.learning.evaluation import evaluate
    from policies.learning.learned import (
        CHECKPOINT_DIR,
        OTHER_CHECKPOINTS,
        SHIPPED_CHECKPOINTS,
        load_policy,
    )

    path = CHECKPOINT_DIR / OTHER_CHECKPOINTS[name]
    assert path.stat().st_size < 2_000_000
    assert name not in SHIPPED_CHECKPOINTS  # not a reaching-benchmark policy
    policy = load_policy(name)
    meta = policy.meta
    assert meta["env_id"] == ENV_ID and meta["algo"] == algo
    assert meta["total_timesteps"] <= budget
    assert meta["env_kwargs"] == {"reward_type": "dense"}  # the pre-grasp goal by default
    assert meta["evaluation"]["success_rate"] >= 0.9
    assert meta["evaluation"]["held_out_seeds"] == [10_000, 10_049]
    assert meta["evaluation"]["success_rate"] > meta["evaluation"]["random_success_rate"]
    env = gym.make(ENV_ID, **meta["env_kwargs"])
    agent = evaluate(env, policy, 5, seed=10_040)  # held out: training reset from seed 0
    env.action_space.seed(0)

    class Random:
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return env.action_space.sample(), state

    random = evaluate(env, Random(), 5, seed=10_040)
    assert agent["success_rate"] > random["success_rate"]
    assert agent["final_position_error_m"] < POSITION_SUCCESS_M < random["final_position_error_m"]
