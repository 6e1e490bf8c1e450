"""Learned assistants: datasets, the MLP, BC/DAgger, the experts, residual wrappers,
SB3 training smoke runs, the loader (and its errors) and the shipped checkpoint."""

from __future__ import annotations

import json
import re
import time
import zipfile

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.wrappers import FlattenObservation, RescaleAction

import jaco_env  # noqa: F401
from jaco_env.kinematics import quat_mul
from jaco_env.robot import STATE_DIM, STATE_LAYOUT
from policies.learning.imitation import (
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
from policies.learning.learned import SHIPPED_CHECKPOINTS, load_policy, shipped_checkpoint
from policies.learning.obs_features import flatten_dict_obs, goal_features
from policies.learning.residual import (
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


def _error_naming(path, problem: str):
    """``pytest.raises(ValueError)`` whose message is ``path`` then ``problem`` (regex)."""
    return pytest.raises(ValueError, match=re.escape(str(path)) + problem)


def _batch(obs, n=3):
    return {k: np.stack([v] * n) for k, v in obs.items()}


# -- features ------------------------------------------------------------------------
def test_flatten_matches_gymnasium():
    env = FlattenObservation(RescaleAction(gym.make(SHARED), -1.0, 1.0))
    obs, _ = env.reset(seed=1)
    raw, _ = gym.make(SHARED).reset(seed=1)  # the same episode, unflattened
    shapes = {k: s.shape for k, s in env.env.observation_space.spaces.items()}
    np.testing.assert_allclose(flatten_dict_obs(raw, shapes), obs)
    np.testing.assert_allclose(flatten_dict_obs(_batch(raw), shapes)[1], obs)


def test_goal_features_one_observation_equals_batch_and_sign_invariant():
    env = gym.make(SHARED)
    obs, _ = env.reset(seed=0)
    ee = obs["observation"]
    pose = np.concatenate([ee[STATE_LAYOUT["ee_pos"]], ee[STATE_LAYOUT["ee_quat"]]])
    rng = np.random.default_rng(0)
    goals = rng.normal(size=(3, 7))
    goals[:, 3:] /= np.linalg.norm(goals[:, 3:], axis=1, keepdims=True)
    goals[1] = pose  # at the goal: no error
    goals[2, 3:] = -pose[3:]  # the same orientation from the other hemisphere
    obs = {**obs, "candidate_goals": goals.ravel().astype(np.float32)}
    one = goal_features(obs, batch=False, keys=("candidate_goals",))
    assert one.shape == (18,)
    # Layout: the 3 position errors, then the 3 orientation errors.
    np.testing.assert_allclose(one[3:6], 0.0, atol=1e-6)  # goal 1 (float32 goals)
    np.testing.assert_allclose(one[12:15], 0.0, atol=1e-6)
    np.testing.assert_allclose(one[15:18], 0.0, atol=1e-6)  # goal 2: flipped orientation
    assert np.linalg.norm(one[9:12]) > 1e-2  # goal 0: a random orientation
    batch = goal_features(_batch(obs, 2), batch=True, keys=("candidate_goals",))
    np.testing.assert_array_equal(batch[1], one)
    # A quarter turn about z: an error of norm sin(pi/4).
    turn = np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])
    turned = {**obs, "desired_goal": np.concatenate([pose[:3], quat_mul(pose[3:], turn)])}
    rot = goal_features(turned, batch=False, keys=("desired_goal",))[3:]
    np.testing.assert_allclose(np.linalg.norm(rot), np.sin(np.pi / 4), atol=1e-6)


# -- datasets, MLP, BC, DAgger ------------------------------------------------------
def test_dataset_roundtrip(tmp_path, reach, p_expert):
    data = collect(reach, p_expert, 400, seed=0, progress=False)
    assert len(data) == 400 and data.meta["env_id"] == REACH
    assert set(data.obs) == {"observation", "achieved_goal", "desired_goal", "obstacles"}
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


def test_stateless_soft_reset_starts_from_the_measured_velocity(reach):
    from policies.nmpc_expert import NMPCConfig, NMPCExpert

    def make(soft):
        cfg = NMPCConfig(default_mode="autonomous_fast", cold_start_iterations=1)
        return StatelessExpert(NMPCExpert(cfg), soft_reset=soft)

    # With the joint-acceleration limit (4 rad/s^2 at 0.05 s: 0.2 rad/s per call) a
    # full reset starts every label from standstill; the soft reset starts it from
    # the measured joint velocities, so the arm can speed up past 0.2 rad/s.
    soft, full = make(True), make(False)
    obs, _ = reach.reset(seed=4)
    soft_labels, full_labels = [], []
    for _ in range(30):
        a, _ = soft.predict(obs)
        soft_labels.append(a)
        full_labels.append(full.predict(obs)[0])
        obs, *_ = reach.step(a)
    assert np.abs(np.array(full_labels)[:, :6]).max() <= 0.2 + 1e-6
    assert np.abs(np.array(soft_labels)[:, :6]).max() > 0.3


def test_stateless_labels_forget_the_objects_of_earlier_observations(reach):
    from policies.nmpc_expert import NMPCConfig, NMPCExpert

    # An expert that labelled observations with objects, then labels a view without
    # the `obstacles` entry, gives the labels of a fresh expert: the objects it saw
    # are memory of earlier calls (a process-cached expert once labelled differently
    # in a worker and in the main process).
    def make():
        cfg = NMPCConfig(default_mode="autonomous_fast", cold_start_iterations=1)
        return StatelessExpert(NMPCExpert(cfg))

    used, fresh = make(), make()
    obs, _ = reach.reset(seed=3)
    assert np.any(np.reshape(obs["obstacles"], (-1, 5))[:, 4] > 0)
    for _ in range(5):
        obs, *_ = reach.step(used.predict(obs)[0])
    assert np.any(used.expert.obstacles[:, 4] > 0)  # some slot holds an object
    view = {k: obs[k] for k in ("observation", "desired_goal")}
    np.testing.assert_array_equal(used.predict(view)[0], fresh.predict(view)[0])
    np.testing.assert_array_equal(used.expert.obstacles, fresh.expert.obstacles)
    # An observation whose object rows are all empty leaves no obstacle either.
    nmpc = make().expert
    nmpc.predict(obs)
    nmpc.predict({**obs, "obstacles": np.zeros_like(obs["obstacles"])})
    np.testing.assert_array_equal(nmpc.obstacles, fresh.expert.obstacles)


def test_stateless_labels_do_not_depend_on_earlier_episodes():
    from policies.learning.dataset import episode_seeds, label_episode
    from policies.nmpc_expert import NMPCConfig, NMPCExpert

    # An episode's labels are the same whichever episodes the expert labelled before
    # (a worker that ran episode 0 and one that ran episode 1 label episode 2 alike):
    # the soft reset also drops the QP solver's active set, whose pass limit once
    # stopped the first QP of episode 2 0.4 rad/s away after episode 0.
    env = gym.make("JacoReach-v0", max_episode_steps=100)
    cfg = NMPCConfig(default_mode="autonomous_fast", cold_start_iterations=1)

    def labels(history):
        expert = StatelessExpert(NMPCExpert(cfg))
        for k in (*history, 2):
            seed, rng = episode_seeds(0, k)
            out = label_episode(env, expert, seed, rng, 100)
        return out.actions

    np.testing.assert_array_equal(labels([0]), labels([]))


def test_stateless_expert_resets_an_expert_without_soft_reset():
    class Counting:
        def __init__(self):
            self.resets = 0

        def reset(self):
            self.resets += 1

        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return np.full(7, float(self.resets), dtype=np.float32), state

    inner = Counting()
    expert = StatelessExpert(inner)
    assert not expert.soft_reset
    obs = {"observation": np.zeros(STATE_DIM)}
    np.testing.assert_array_equal(expert.predict(obs)[0], 1.0)
    batch, _ = expert.predict(_batch(obs, 3))
    np.testing.assert_array_equal(batch[:, 0], [2.0, 3.0, 4.0])  # one reset per row
    assert inner.resets == 4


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
    plain = gym.make(SHARED)
    obs, _ = env.reset(seed=2)
    raw, _ = plain.reset(seed=2)
    assert env.action_space.shape == (7,) and np.all(env.action_space.high == 1.0)
    teleop = TeleopPolicy()
    for _ in range(5):
        action, _ = teleop.predict(raw)
        low, high = plain.action_space.low, plain.action_space.high
        unit = np.clip((action - 0.5 * (high + low)) / (0.5 * (high - low)), -1.0, 1.0)
        np.testing.assert_allclose(obs[BASE_ACTION_KEY], unit, atol=1e-6)
        obs, _, _, _, info = env.step(np.zeros(7))
        raw, *_ = plain.step(np.clip(action, low, high))
        np.testing.assert_allclose(obs["observation"], raw["observation"], atol=1e-9)
        assert info["reward_residual"] == 0.0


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

    policy = load_policy(run_dir / "model.zip")
    env = gym.make(SHARED)
    # The saved model replays the evaluation recorded in results.json.
    again = evaluate(env, policy, episodes=1, seed=100_000)
    for key in ("success_rate", "final_position_error_m", "steps"):
        assert again[key] == results["agent"][key], key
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


# -- loader errors ------------------------------------------------------------------
@pytest.fixture(scope="module")
def saved_pt(tmp_path_factory):
    env = gym.make(REACH)
    return MLPPolicy.for_env(env, hidden_sizes=(8,)).save(tmp_path_factory.mktemp("pt") / "p.pt")


@pytest.mark.parametrize(
    ("make", "problem"),
    [
        (lambda good: good.read_bytes()[: len(good.read_bytes()) // 2], "truncated"),
        (lambda good: b"\x00garbage" * 100, "truncated, or not written by torch.save"),
        (lambda good: None, "holds a Tensor"),
    ],
    ids=["truncated", "garbage", "not-a-dict"],
)
def test_load_policy_names_a_corrupt_checkpoint(tmp_path, saved_pt, make, problem):
    path = tmp_path / "bad.pt"
    content = make(saved_pt)
    if content is None:
        torch.save(torch.zeros(3), path)
    else:
        path.write_bytes(content)
    with _error_naming(path, ": not a jaco-mlp-policy-v1 checkpoint.*" + problem):
        load_policy(path)


def test_load_policy_names_a_checkpoint_of_another_kind(tmp_path, saved_pt):
    ckpt = torch.load(saved_pt, weights_only=True)
    path = tmp_path / "other.pt"
    torch.save({**ckpt, "format": "something-else"}, path)
    with _error_naming(path, ".*'something-else'"):
        load_policy(path)
    del ckpt["feature_std"]
    torch.save(ckpt, path)
    with _error_naming(path, ": the checkpoint lacks feature_std"):
        load_policy(path)
    ckpt = torch.load(saved_pt, weights_only=True)
    ckpt["hidden_sizes"] = [16]
    torch.save(ckpt, path)
    with _error_naming(path, ": the weights do not fit"):
        load_policy(path)


def test_load_policy_names_a_zip_that_is_not_sb3(tmp_path):
    path = tmp_path / "model.zip"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("notes.txt", "not a model")
    with _error_naming(path, r": not a stable-baselines3 model: .*no 'data' entry.*model\.json"):
        load_policy(path)
    path.write_bytes(b"PK\x03\x04 truncated")
    with _error_naming(path, ": not a stable-baselines3 model: not a zip"):
        load_policy(path)


def test_load_policy_names_a_broken_or_missing_sidecar(tmp_path):
    from stable_baselines3 import PPO

    env = make_sb3_env(SHARED)
    path = tmp_path / "model.zip"
    PPO("MlpPolicy", env, n_steps=64, batch_size=64, seed=0, device="cpu").save(str(path))
    raw, _ = gym.make(SHARED).reset(seed=0)
    # Without a sidecar the model loads on its own (flat) spaces with a warning, and
    # says what is missing when given the env's Dict observation.
    with pytest.warns(UserWarning, match="no sidecar.*own spaces"):
        policy = load_policy(path)
    shapes = {k: s.shape for k, s in gym.make(SHARED).observation_space.spaces.items()}
    assert policy.predict(flatten_dict_obs(raw, shapes).astype(np.float32))[0].shape == (7,)
    with _error_naming(path, " acts on flat observations.*sidecar"):
        policy.predict(raw)
    sidecar = path.with_suffix(".json")
    sidecar.write_text("{not json")
    with _error_naming(sidecar, ": not a jaco-sb3-assistant-v1 sidecar: not valid JSON"):
        load_policy(path)
    sidecar.write_text(json.dumps({"format": "jaco-sb3-assistant-v1", "algo": "PPO"}))
    with _error_naming(sidecar, ": the sidecar lacks wrapper"):
        load_policy(path)


def test_load_policy_names_an_unknown_name_or_type(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"dagger_rech.*shipped: .*dagger_reach"):
        load_policy("dagger_rech")
    path = tmp_path / "model.onnx"
    path.write_bytes(b"")
    with _error_naming(path, ": unknown policy file type '.onnx'"):
        load_policy(path)
    with pytest.raises(KeyError, match="dagger_rech"):
        shipped_checkpoint("dagger_rech")


# -- the shipped checkpoint ---------------------------------------------------------
def test_shipped_checkpoint_outputs_are_pinned(reach):
    # The action of the shipped checkpoint on the first observation of seed 0: a
    # change of the weights, the features or the inference path changes it.
    obs, _ = reach.reset(seed=0)
    action, _ = load_policy("dagger_reach").predict(obs)
    expected = [0.24895613, 0.23906969, -0.28402802, 0.20427661, -0.23358919, 0.23178041]
    np.testing.assert_allclose(action[:6], expected, rtol=0.0, atol=1e-6)
    assert abs(action[6]) < 1e-4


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


def test_two_runs_started_in_the_same_second_get_their_own_directories(tmp_path):
    from dataclasses import dataclass

    from benchmarks._args import make_run_dir

    @dataclass(frozen=True)
    class Args:
        seed: int = 0

    first = make_run_dir("Env__exp__0__1700000000", Args(), root=tmp_path)
    second = make_run_dir("Env__exp__0__1700000000", Args(seed=1), root=tmp_path)
    assert first != second and second.name == "Env__exp__0__1700000000-2"
    assert json.loads((first / "args.json").read_text())["seed"] == 0
    assert json.loads((second / "args.json").read_text())["seed"] == 1
