"""Expert data: :func:`collect` rolls out an expert (or a DAgger mixture) and labels
every visited state; :class:`ExpertDataset` holds and stores the result.

Dataset format (``.npz``, :meth:`ExpertDataset.save`): ``obs.<key>`` (N, ...) float32
per observation key (the learner's view), ``actions`` (N, 7) float32 expert labels
(6 joint velocities rad/s + finger velocity rad/s), ``episode_index`` (N,) int64,
``step_index`` (N,) int64 (step within the episode), ``expert_acted`` (N,) bool
(whether the executed action was the expert's), ``meta`` a JSON string (env id and
kwargs, expert, seed, collection rate).

Where the learner must not see the goal (``JacoSharedAutonomy-v0``), ``expert_obs_fn``
builds the expert's observation from the learner's one and ``info``
(:func:`reveal_true_goal`).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

ExpertObsFn = Callable[[dict[str, np.ndarray], dict[str, Any]], dict[str, np.ndarray]]


@dataclass
class ExpertDataset:
    """Expert-labelled transitions in the learner's view (format in the module doc)."""

    obs: dict[str, np.ndarray]
    """Observation entries, key -> (N, ...) float32."""
    actions: np.ndarray
    """Expert actions (N, 7) float32: joint velocities (rad/s) + finger velocity."""
    episode_index: np.ndarray
    """Episode number of each sample (N,)."""
    step_index: np.ndarray
    """Step of each sample within its episode (N,)."""
    expert_acted: np.ndarray
    """Whether the executed action was the expert's (N,) (False: the learner's)."""
    meta: dict[str, Any] = field(default_factory=dict)
    """Provenance: env id and kwargs, expert, seed, collection rate."""

    def __len__(self) -> int:
        return int(self.actions.shape[0])

    def save(self, path: str | Path) -> Path:
        """Write the dataset as ``.npz`` (compressed); returns the path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {f"obs.{k}": v for k, v in self.obs.items()}
        np.savez_compressed(
            path,
            **arrays,
            actions=self.actions,
            episode_index=self.episode_index,
            step_index=self.step_index,
            expert_acted=self.expert_acted,
            meta=np.array(json.dumps(self.meta)),
        )
        return path

    @classmethod
    def load(cls, path: str | Path) -> ExpertDataset:
        """Read a dataset written by :meth:`save`."""
        with np.load(path, allow_pickle=False) as f:
            obs = {k[4:]: f[k] for k in f.files if k.startswith("obs.")}
            return cls(
                obs=obs,
                actions=f["actions"],
                episode_index=f["episode_index"],
                step_index=f["step_index"],
                expert_acted=f["expert_acted"],
                meta=json.loads(str(f["meta"])),
            )

    def concat(self, other: ExpertDataset) -> ExpertDataset:
        """This dataset followed by ``other`` (episode numbers of ``other`` shifted)."""
        offset = int(self.episode_index.max()) + 1 if len(self) else 0
        return ExpertDataset(
            obs={k: np.concatenate([v, other.obs[k]]) for k, v in self.obs.items()},
            actions=np.concatenate([self.actions, other.actions]),
            episode_index=np.concatenate([self.episode_index, other.episode_index + offset]),
            step_index=np.concatenate([self.step_index, other.step_index]),
            expert_acted=np.concatenate([self.expert_acted, other.expert_acted]),
            meta=self.meta,
        )


def reveal_true_goal(obs: dict[str, np.ndarray], info: dict[str, Any]) -> dict[str, np.ndarray]:
    """Expert view of a ``JacoSharedAutonomy-v0`` observation: the robot state and the
    true goal (``info["true_goal_index"]`` among ``candidate_goals``) as
    ``desired_goal``, the form ``NMPCExpert.predict`` reads."""
    return {
        "observation": obs["observation"],
        # candidate_goals is flat (7 n,): goal i at 7i:7i+7.
        "desired_goal": np.reshape(obs["candidate_goals"], (-1, 7))[int(info["true_goal_index"])],
    }


def collect(
    env,
    expert,
    n_steps: int,
    learner=None,
    beta: float = 1.0,
    expert_obs_fn: ExpertObsFn | None = None,
    seed: int | None = None,
    progress: bool = True,
    desc: str = "expert data",
    action_noise: float = 0.0,
) -> ExpertDataset:
    """Roll out ``n_steps`` steps and label every visited state with the expert.

    At each step the expert acts with probability ``beta``, else ``learner`` (always
    the expert when ``learner`` is None). The expert is called at every step, so a
    stateful expert (warm-started NMPC) follows the visited trajectory; it is told
    of episode starts through ``episode_start``. With ``action_noise`` the executed
    action gets Gaussian noise (DART, Laskey et al. 2017) while the label stays the
    expert's clean action, so the data cover the states around the expert's path.

    Args:
        env: a Gymnasium env with Dict observations (``gym.make`` or unwrapped).
        expert: object with SB3 ``predict``.
        n_steps: environment steps to collect.
        learner: policy with SB3 ``predict`` for the non-expert steps.
        beta: probability that the expert's action is executed.
        expert_obs_fn: maps ``(obs, info)`` to the expert's observation (identity if
            None).
        seed: seed of the first reset and of the mixing draws.
        progress: show a tqdm bar.
        desc: label of the bar.
        action_noise: standard deviation of the executed-action noise, as a fraction
            of the action half range (0: none); the result is clipped to the box.

    Returns:
        The dataset; ``meta["steps_per_s"]`` is the collection rate (wall clock),
        ``meta["steps_per_cpu_s"]`` the rate per second of this process's CPU time.
    """
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    keys = list(obs)
    buf = {k: np.empty((n_steps, *np.shape(obs[k])), dtype=np.float32) for k in keys}
    actions = np.empty((n_steps, 7), dtype=np.float32)
    episode_index = np.empty(n_steps, dtype=np.int64)
    step_index = np.empty(n_steps, dtype=np.int64)
    expert_acted = np.empty(n_steps, dtype=bool)
    episode, step, start = 0, 0, np.ones(1, dtype=bool)
    low = np.asarray(env.action_space.low, dtype=np.float64)
    high = np.asarray(env.action_space.high, dtype=np.float64)
    noise_std = float(action_noise) * 0.5 * (high - low)
    t0, c0 = time.perf_counter(), time.process_time()
    with tqdm(total=n_steps, desc=desc, disable=not progress, mininterval=0.5) as bar:
        for i in range(n_steps):
            expert_obs = obs if expert_obs_fn is None else expert_obs_fn(obs, info)
            label, _ = expert.predict(expert_obs, episode_start=start, deterministic=True)
            use_expert = learner is None or rng.random() < beta
            action = label if use_expert else learner.predict(obs, deterministic=True)[0]
            if action_noise > 0.0:
                action = np.clip(action + noise_std * rng.standard_normal(7), low, high)
                action = action.astype(np.float32)
            for k in keys:
                buf[k][i] = obs[k]
            actions[i] = label
            episode_index[i], step_index[i], expert_acted[i] = episode, step, use_expert
            obs, _, terminated, truncated, info = env.step(action)
            step += 1
            start = np.zeros(1, dtype=bool)
            if terminated or truncated:
                obs, info = env.reset()
                episode, step, start = episode + 1, 0, np.ones(1, dtype=bool)
            bar.update(1)
    elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
    spec = getattr(env, "spec", None)
    meta = {
        "env_id": spec.id if spec is not None else type(env.unwrapped).__name__,
        "env_kwargs": dict(spec.kwargs) if spec is not None else {},
        "expert": type(expert).__name__,
        "seed": seed,
        "beta": beta,
        "action_noise": float(action_noise),
        "n_steps": n_steps,
        "steps_per_s": n_steps / elapsed,
        "steps_per_cpu_s": n_steps / max(cpu, 1e-9),
    }
    return ExpertDataset(buf, actions, episode_index, step_index, expert_acted, meta)


__all__ = ["ExpertDataset", "ExpertObsFn", "collect", "reveal_true_goal"]
