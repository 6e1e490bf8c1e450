"""DAgger with intent: the belief input (policies.learning.intent_obs), the stateful deployed
learner, the training script and the shipped ``dagger_assist`` checkpoint."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import jaco_env  # noqa: F401
from jaco_env.robot import STATE_LAYOUT
from policies.learning.evaluation import evaluate
from policies.learning.intent_obs import (
    INTENT_KEYS,
    BeliefFeatures,
    IntentObservation,
    IntentPolicy,
)
from policies.learning.learned import CHECKPOINT_DIR, load_policy

ENV_ID = "JacoSharedAutonomy-v0"
EE_POS = STATE_LAYOUT["ee_pos"]
N_GOALS = 3


@pytest.fixture(scope="module")
def env():
    return IntentObservation(gym.make(ENV_ID))


class Still:
    """Holds the arm still (the user keeps pushing toward its goal)."""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.zeros(7, dtype=np.float32), state


class Random:
    def __init__(self, space):
        self.space = space

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return self.space.sample(), state


class Recorder:
    """A stand-in learner that records the observations it is given."""

    def __init__(self):
        self.seen = []
        self.meta = {}

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        self.seen.append(observation)
        return np.zeros(7, dtype=np.float32), state


def test_belief_entries_shapes_and_reset(env):
    for key in INTENT_KEYS:
        assert key in env.observation_space.spaces
    assert env.observation_space["goal_belief"].shape == (N_GOALS,)
    obs, _ = env.reset(seed=10_000)
    assert env.observation_space.contains(
        {k: v.astype(env.observation_space[k].dtype) for k, v in obs.items()}
    )
    np.testing.assert_allclose(obs["goal_belief"], np.full(N_GOALS, 1 / 3))  # stick idle
    for key in ("intent_goal_error", "intent_goal_error_fine", "belief_goal_error"):
        assert obs[key].shape == (6,)
    # The belief-weighted error under a uniform belief is the mean of the candidates'.
    goals = obs["candidate_goals"].reshape(-1, 7)
    ee = obs["observation"][EE_POS]
    np.testing.assert_allclose(obs["belief_goal_error"][:3], goals[:, :3].mean(0) - ee, atol=1e-9)


def test_belief_moves_toward_the_goal_the_user_drives_to(env):
    for seed in (10_000, 10_001, 10_002):
        obs, info = env.reset(seed=seed)
        beliefs = [obs["goal_belief"]]
        for _ in range(60):
            obs, _, _, _, info = env.step(np.zeros(7, dtype=np.float32))
            beliefs.append(obs["goal_belief"])
        goal = info["true_goal_index"]
        b = np.array(beliefs)
        np.testing.assert_allclose(b.sum(axis=1), 1.0, atol=1e-9)
        assert b[-1, goal] > b[0, goal] + 0.1 and int(np.argmax(b[-1])) == goal
        assert np.all(np.diff(b[:, goal]) > -1e-9)  # evidence for it only grows
        # The errors to the most likely goal are then those to the user's goal.
        target = obs["candidate_goals"].reshape(-1, 7)[goal, :3] - obs["observation"][EE_POS]
        np.testing.assert_allclose(obs["intent_goal_error"][:3], target, atol=1e-9)
        # A new episode starts from the uniform belief again.
    obs, _ = env.reset(seed=10_003)
    np.testing.assert_allclose(obs["goal_belief"], np.full(N_GOALS, 1 / 3))


def test_policy_runs_the_predictor_on_raw_observations_and_resets():
    raw = gym.make(ENV_ID)
    wrapped = IntentObservation(gym.make(ENV_ID))
    learner = Recorder()
    policy = IntentPolicy(learner, BeliefFeatures(dt_s=raw.unwrapped.control_dt))
    for episode in range(2):  # the second episode checks the reset on episode_start
        obs, _ = raw.reset(seed=10_010 + episode)
        wobs, _ = wrapped.reset(seed=10_010 + episode)
        for k in range(25):
            policy.predict(obs, episode_start=np.array([k == 0]))
            for key in INTENT_KEYS:
                np.testing.assert_allclose(learner.seen[-1][key], wobs[key], atol=1e-12)
            obs, *_ = raw.step(np.zeros(7, dtype=np.float32))
            wobs, *_ = wrapped.step(np.zeros(7, dtype=np.float32))
    assert policy.belief.max() > 0.4
    # Other candidates (a new scene without episode_start): the belief restarts.
    obs, _ = raw.reset(seed=10_020)
    policy.predict(obs)
    np.testing.assert_allclose(learner.seen[-1]["goal_belief"], np.full(N_GOALS, 1 / 3))
    # A batch of one is accepted, a larger batch refused.
    batch = {k: np.asarray(v)[None] for k, v in obs.items()}
    action, _ = policy.predict(batch)
    assert action.shape == (1, 7)
    with pytest.raises(ValueError, match="one observation at a time"):
        policy.predict({k: np.repeat(v, 2, axis=0) for k, v in batch.items()})


def test_training_script_smoke(tmp_path, monkeypatch):
    from benchmarks import train_dagger_intent

    monkeypatch.chdir(tmp_path)
    argv = [
        "--initial-steps", "300", "--iterations", "1", "--steps-per-iteration", "150",
        "--initial-epochs", "2", "--epochs-per-iteration", "1", "--final-epochs", "0",
        "--curve-episodes", "1", "--final-episodes", "1", "--eval-users", "goal_directed",
        "--no-teleop-baseline", "--no-progress", "--export", str(tmp_path / "out.pt"),
    ]  # fmt: skip
    results = train_dagger_intent.main(argv)
    run = tmp_path / results["run_dir"]
    rows = (run / "progress.csv").read_text().splitlines()
    assert len(rows) == 3 and "success_rate" in rows[0] and "wrong_goal_rate" in rows[0]
    assert (run / "learning_curve.png").stat().st_size > 0
    assert results["samples"] == 450 and results["labels_per_s"] > 0
    policy = load_policy(tmp_path / "out.pt")
    assert isinstance(policy, IntentPolicy)
    sidecar = json.loads((tmp_path / "out.json").read_text())
    assert sidecar["intent"]["keys"] == list(INTENT_KEYS)
    assert "goal_directed" in sidecar["evaluation"]["users"]
    obs, _ = gym.make(ENV_ID).reset(seed=10_000)
    action, _ = policy.predict(obs, episode_start=np.array([True]))
    assert action.shape == (7,) and np.all(np.isfinite(action))


def test_the_hindsight_arbitration_labels_what_the_learner_sees(tmp_path, monkeypatch):
    """``--expert hindsight``: the labels are the hindsight arbitration's commands on the
    learner's own hidden-goal observations (no goal revealed), and the sidecar says the
    expert was not privileged."""
    from benchmarks import train_dagger_intent
    from policies.learning.dataset import label_episode

    monkeypatch.chdir(tmp_path)
    argv = [
        "--expert", "hindsight", "--initial-steps", "120", "--iterations", "0",
        "--initial-epochs", "1", "--final-epochs", "0", "--curve-episodes", "0",
        "--final-episodes", "1", "--eval-users", "goal_directed", "--no-teleop-baseline",
        "--no-progress", "--export", str(tmp_path / "h.pt"),
    ]  # fmt: skip
    results = train_dagger_intent.main(argv)
    assert results["samples"] == 120
    sidecar = json.loads((tmp_path / "h.json").read_text())
    assert sidecar["privileged_expert"] is False and "hindsight" in sidecar["expert"]
    env = gym.make(ENV_ID)
    expert = train_dagger_intent.hindsight_expert(env.unwrapped.control_dt)
    episode = label_episode(env, expert, 3, np.random.default_rng(0), max_steps=5)
    obs, _ = gym.make(ENV_ID).reset(seed=3)
    assert "desired_goal" not in obs
    again = train_dagger_intent.hindsight_expert(env.unwrapped.control_dt)
    first, _ = again.predict(obs, episode_start=np.array([True]))
    np.testing.assert_allclose(episode.actions[0], first, atol=1e-6)


SHIPPED = CHECKPOINT_DIR / "dagger_assist.pt"


@pytest.mark.skipif(not SHIPPED.exists(), reason="dagger_assist checkpoint not shipped")
def test_shipped_checkpoint_loads_by_name_and_beats_random():
    assert SHIPPED.stat().st_size < 1_000_000
    policy = load_policy("dagger_assist")
    assert isinstance(policy, IntentPolicy)
    meta = policy.meta
    assert meta["env_id"] == ENV_ID and meta["samples"] <= meta["budget_labels"]
    held_out = meta["evaluation"]["users"]["goal_directed"]["learner"]
    assert held_out["success_rate"] >= 0.9 and held_out["wrong_goal_rate"] <= 0.05
    env = gym.make(ENV_ID, **meta["env_kwargs"])
    learned = evaluate(env, policy, 4, seed=10_100)  # held out: not in training
    env.action_space.seed(0)
    random = evaluate(env, Random(env.action_space), 2, seed=10_100)
    assert learned["success_rate"] >= 0.75 > random["success_rate"]
    assert learned["wrong_goal_rate"] == 0.0
    # And faster than the user alone: teleoperation took longer on these seeds.
    teleop = meta["evaluation"]["users"]["goal_directed"].get("teleop")
    if teleop is not None:
        assert held_out["steps"] < teleop["steps"]


def test_reaching_benchmark_runs_the_learner_by_path(tmp_path):
    """The benchmark's adapter passes raw observations and episode starts."""
    from policies.registry import learned_spec

    spec = learned_spec(str(SHIPPED)) if SHIPPED.exists() else None
    if spec is None:
        pytest.skip("dagger_assist checkpoint not shipped")
    assert spec.arbitration and not spec.oracle
    from benchmarks.reaching_episode import run_episode

    policy = spec.build(0.05)
    env = gym.make(ENV_ID)
    traces = [run_episode(policy, env, seed) for seed in (10_200, 10_201)]
    assert all(t.success and not t.wrong_goal for t in traces)


def test_user_mix_draws_the_user_from_the_reset_seed():
    from benchmarks.train_dagger_intent import UserMix

    mix = UserMix(ENV_ID, {}, ("goal_directed", "laggy+noisy"))
    wrapped = IntentObservation(mix)
    obs, _ = wrapped.reset(seed=7)
    assert mix._active is mix.envs[1] and obs["goal_belief"].shape == (N_GOALS,)
    wrapped.step(np.zeros(7, dtype=np.float32))
    wrapped.reset(seed=4)
    assert mix._active is mix.envs[0]
    assert wrapped.unwrapped is mix.envs[0].unwrapped
