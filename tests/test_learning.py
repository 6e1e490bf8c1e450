"""Learned assistants: datasets, the MLP, BC/DAgger, residual wrappers, SB3 training
smoke runs, the loader and the shipped checkpoint."""

from __future__ import annotations

import json
import time

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.wrappers import FlattenObservation, RescaleAction

import jaco_env  # noqa: F401
from jaco_env.robot import STATE_LAYOUT
from policies.imitation import (
    DAggerConfig,
    ExpertDataset,
    JointPController,
    MLPPolicy,
    StatelessExpert,
    TrainConfig,
    collect,
    dagger,
    evaluate,
    reveal_true_goal,
    train_policy,
)
from policies.learned import SHIPPED_CHECKPOINTS, load_policy, shipped_checkpoint
from policies.obs_features import flatten_dict_obs, quat_error_batch
from policies.residual import (
    BASE_ACTION_KEY,
    ResidualAssistWrapper,
    make_sb3_env,
    plain_action_map,
)
from policies.teleop import TeleopPolicy

REACH = "JacoReach-v0"
SHARED = "JacoSharedAutonomy-v0"


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


@pytest.fixture
def reach():
    env = gym.make(REACH)
    yield env
    env.close()


@pytest.fixture
def p_expert(reach):
    u = reach.unwrapped
    return JointPController(u.solve_ik, u.action_space.low, u.action_space.high)


def _batch(obs, n=3):
    return {k: np.stack([v] * n) for k, v in obs.items()}


# -- features ------------------------------------------------------------------------
def test_flatten_matches_gymnasium():
    env = FlattenObservation(RescaleAction(gym.make(SHARED), -1.0, 1.0))
    obs, _ = env.reset(seed=1)
    raw = env.unwrapped._get_obs()
    shapes = {k: s.shape for k, s in env.env.observation_space.spaces.items()}
    np.testing.assert_allclose(flatten_dict_obs(raw, shapes), obs)
    np.testing.assert_allclose(flatten_dict_obs(_batch(raw), shapes)[1], obs)


def test_quat_error_zero_at_identity_and_sign_invariant():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(5, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    np.testing.assert_allclose(quat_error_batch(q, q), 0.0, atol=1e-12)
    np.testing.assert_allclose(quat_error_batch(q, -q), 0.0, atol=1e-12)


# -- datasets, MLP, BC, DAgger ------------------------------------------------------
def test_dataset_roundtrip(tmp_path, reach, p_expert):
    data = collect(reach, p_expert, 400, seed=0, progress=False)
    assert len(data) == 400 and data.meta["env_id"] == REACH
    assert set(data.obs) == {"observation", "achieved_goal", "desired_goal"}
    assert data.episode_index.max() == 1  # 300-step episodes
    back = ExpertDataset.load(data.save(tmp_path / "d.npz"))
    for k, v in data.obs.items():
        np.testing.assert_array_equal(back.obs[k], v)
    np.testing.assert_array_equal(back.actions, data.actions)
    assert back.meta == json.loads(json.dumps(data.meta))
    both = data.concat(back)
    assert len(both) == 800 and both.episode_index.max() == 3


def test_bc_dagger_smoke_and_checkpoint_roundtrip(tmp_path, reach, p_expert):
    t0 = time.perf_counter()
    config = DAggerConfig(
        initial_steps=600,
        iterations=1,
        steps_per_iteration=300,
        initial_epochs=3,
        epochs_per_iteration=2,
        eval_episodes=1,
    )
    policy, data, history = dagger(reach, p_expert, config, TrainConfig(), progress=False)
    assert len(data) == 900 and [h["iteration"] for h in history] == [0, 1]
    assert history[1]["beta"] == config.beta0
    assert not data.expert_acted[600:].all()  # the learner acted in iteration 1
    assert time.perf_counter() - t0 < 30

    obs, _ = reach.reset(seed=5)
    single, _ = policy.predict(obs)
    batch, _ = policy.predict(_batch(obs))
    assert single.shape == (7,) and single.dtype == np.float32
    assert batch.shape == (3, 7)
    # float32 inference: one observation and a batch sum in a different order
    np.testing.assert_allclose(batch[1], single, rtol=1e-5, atol=1e-6)
    assert np.all(single >= reach.action_space.low) and np.all(single <= reach.action_space.high)
    # The numpy inference path equals the torch network.
    with torch.no_grad():
        ref = policy.net(torch.as_tensor(policy.normalised_features(obs), dtype=torch.float32))
    np.testing.assert_allclose(policy.to_unit(single), ref.numpy(), atol=1e-5)

    path = policy.save(tmp_path / "p.pt")
    assert path.with_suffix(".json").exists()
    loaded = load_policy(path)
    assert isinstance(loaded, MLPPolicy)
    np.testing.assert_array_equal(loaded.predict(obs)[0], single)


def test_fine_goal_features_and_roundtrip(tmp_path, reach, p_expert):
    plain = MLPPolicy.for_env(reach)
    fine = MLPPolicy.for_env(reach, fine_goal_scales=(0.02, 0.05))
    obs, _ = reach.reset(seed=3)
    extra = fine.raw_features(obs)[plain.raw_features(obs).size :]
    assert extra.shape == (6,) and np.all(np.abs(extra) <= 1.0)
    ee_pos = obs["observation"][STATE_LAYOUT["ee_pos"]]
    np.testing.assert_allclose(extra[:3], np.tanh((obs["desired_goal"][:3] - ee_pos) / 0.02))
    data = collect(reach, p_expert, 300, seed=0, progress=False, action_noise=0.1)
    assert data.meta["action_noise"] == 0.1 and data.meta["steps_per_cpu_s"] > 0
    fine.fit_normaliser(data.obs)
    train_policy(fine, data, TrainConfig(epochs=2, lr_final_fraction=0.1))
    loaded = MLPPolicy.load(fine.save(tmp_path / "f.pt"))
    assert loaded.fine_goal_scales == (0.02, 0.05)
    np.testing.assert_array_equal(loaded.predict(obs)[0], fine.predict(obs)[0])


def test_stateless_soft_reset_labels_equal_full_reset(reach):
    from policies.nmpc_expert import NMPCConfig, NMPCExpert

    def make(soft, accel=None):
        cfg = NMPCConfig(
            default_mode="autonomous_fast", cold_start_iterations=1, joint_accel_limit_radps2=accel
        )
        return StatelessExpert(NMPCExpert(cfg), soft_reset=soft)

    # Without a joint-acceleration limit the last command does not enter the QP:
    # keeping the QP solver (soft reset) gives the labels of a full reset.
    soft, full = make(True), make(False)
    assert soft.soft_reset and not full.soft_reset
    rng = np.random.default_rng(0)
    obs, _ = reach.reset(seed=4)
    for _ in range(40):
        a, _ = soft.predict(obs)
        np.testing.assert_allclose(a, full.predict(obs)[0], atol=1e-5)
        obs, *_ = reach.step(a + rng.normal(0.0, 0.2, 7).astype(np.float32))
    np.testing.assert_allclose(soft.predict(_batch(obs, 2))[0][1], soft.predict(obs)[0], atol=1e-6)


def test_reveal_true_goal():
    env = gym.make(SHARED)
    obs, info = env.reset(seed=0)
    view = reveal_true_goal(obs, info)
    np.testing.assert_array_equal(
        view["desired_goal"], obs["candidate_goals"].reshape(-1, 7)[info["true_goal_index"]]
    )
    assert view["desired_goal"].shape == (7,)
    policy = MLPPolicy.for_env(env)  # the learner never sees the true goal
    assert "desired_goal" not in policy.obs_shapes
    assert policy.predict(obs)[0].shape == (7,)


# -- residual wrapper ---------------------------------------------------------------
def test_residual_zero_correction_is_teleop():
    env = ResidualAssistWrapper(gym.make(SHARED), residual_scale=0.5)
    obs, _ = env.reset(seed=2)
    assert env.action_space.shape == (7,) and np.all(env.action_space.high == 1.0)
    assert obs[BASE_ACTION_KEY].shape == (7,)
    raw = {k: v for k, v in obs.items() if k != BASE_ACTION_KEY}
    teleop, _ = TeleopPolicy().predict(raw)
    base = env.residual.env_action(np.zeros(7), env._base)
    np.testing.assert_allclose(
        base, np.clip(teleop, env.residual.low, env.residual.high), atol=1e-6
    )
    _, _, _, _, info = env.step(np.ones(7))
    assert "reward_residual" in info


@pytest.mark.parametrize("algo", ["SAC", "PPO"])
def test_zero_init_residual_agent_is_teleop(algo):
    import stable_baselines3

    from benchmarks._sb3 import zero_init_residual

    env = make_sb3_env(SHARED, residual=True)
    model = getattr(stable_baselines3, algo)("MlpPolicy", env, seed=0, device="cpu")
    zero_init_residual(model, log_std=-3.0)
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(action, 0.0, atol=1e-7)


def test_plain_map_equals_rescale_action():
    env = RescaleAction(gym.make(SHARED), -1.0, 1.0)
    box = env.unwrapped.action_space
    a = np.linspace(-1, 1, 7).astype(np.float32)
    np.testing.assert_allclose(plain_action_map(box.low, box.high)(a), env.action(a), atol=1e-6)


def test_sb3_env_passes_checker():
    from stable_baselines3.common.env_checker import check_env

    for residual in (False, True):
        check_env(make_sb3_env(SHARED, residual=residual), warn=False)


# -- SB3 training smoke runs and the loader -----------------------------------------
@pytest.mark.parametrize(
    ("script", "extra"),
    [
        ("train_sac", ["--learning-starts", "100", "--num-envs", "2"]),
        ("train_ppo", ["--residual", "--n-steps", "128", "--batch-size", "64", "--no-subprocess"]),
    ],
)
def test_sb3_training_smoke(tmp_path, monkeypatch, script, extra):
    import importlib

    monkeypatch.chdir(tmp_path)
    module = importlib.import_module(f"benchmarks.{script}")
    t0 = time.perf_counter()
    results = module.main(
        ["--total-timesteps", "256", "--checkpoint-freq", "128", "--eval-episodes", "1", *extra]
    )
    assert time.perf_counter() - t0 < 30
    (run_dir,) = (tmp_path / "runs").iterdir()
    assert run_dir.name.startswith(f"{SHARED}__{script}")
    assert len(run_dir.name.split("__")) == 4
    for name in ("args.json", "progress.csv", "model.zip", "model.json", "results.json"):
        assert (run_dir / name).exists(), name
    checkpoints = sorted((run_dir / "checkpoints").glob("*.zip"))
    assert checkpoints and all(c.with_suffix(".json").exists() for c in checkpoints)
    assert 0.0 <= results["agent"]["success_rate"] <= 1.0

    policy = load_policy(run_dir / "model.zip")
    env = gym.make(SHARED)
    obs, _ = env.reset(seed=0)
    single, _ = policy.predict(obs)
    batch, _ = policy.predict(_batch(obs, 2))
    assert single.shape == (7,) and batch.shape == (2, 7)
    np.testing.assert_allclose(batch[0], single, atol=1e-5)
    assert np.all(single >= env.action_space.low - 1e-6)
    assert np.all(single <= env.action_space.high + 1e-6)
    spec = json.loads((run_dir / "model.json").read_text())
    assert spec["wrapper"] == ("residual" if "--residual" in extra else "plain")


def test_train_dagger_smoke(tmp_path, monkeypatch):
    from benchmarks import train_dagger

    monkeypatch.chdir(tmp_path)
    t0 = time.perf_counter()
    results = train_dagger.main(
        [
            "--initial-steps", "300", "--iterations", "1", "--steps-per-iteration", "200",
            "--initial-epochs", "2", "--epochs-per-iteration", "1", "--eval-episodes", "0",
            "--final-eval-episodes", "1", "--no-progress",
        ]
    )  # fmt: skip
    assert time.perf_counter() - t0 < 30
    (run_dir,) = (tmp_path / "runs").iterdir()
    for name in ("args.json", "progress.csv", "policy.pt", "dataset.npz", "results.json"):
        assert (run_dir / name).exists(), name
    assert results["samples"] == 500
    assert len(ExpertDataset.load(run_dir / "dataset.npz")) == 500


# -- the shipped checkpoint ---------------------------------------------------------
def test_shipped_checkpoint_loads_and_beats_random(reach):
    assert "dagger_reach" in SHIPPED_CHECKPOINTS
    path = shipped_checkpoint("dagger_reach")
    assert path.stat().st_size < 5e6
    policy = load_policy("dagger_reach")
    assert policy.meta["env_id"] == REACH

    class Random:
        def __init__(self, space):
            self.space = space

        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return self.space.sample(), state

    reach.action_space.seed(0)
    learned = evaluate(reach, policy, episodes=5, seed=123)
    random = evaluate(reach, Random(reach.action_space), episodes=5, seed=123)
    assert learned["success_rate"] > random["success_rate"]
    assert learned["final_position_error_m"] < 0.5 * random["final_position_error_m"]


def test_policy_speed_benchmark_smoke(tmp_path):
    from benchmarks import policy_speed

    out = tmp_path / "speed.json"
    result = policy_speed.main(["--episodes", "1", "--out", str(out)])
    rows = result["results"]
    assert set(rows) == {"learned dagger_reach", "NMPC riccati", "NMPC condensed"}
    assert all(r["predict_ms"] > 0 and r["steps"] > 0 for r in rows.values())
    assert json.loads(out.read_text())["args"]["episodes"] == 1
