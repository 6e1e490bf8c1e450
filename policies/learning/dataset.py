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

Each episode of a collection is seeded on its own (:func:`episode_seeds`), so the
episodes can run on other processes or machines (``backend=``, e.g.
``benchmarks._backends.RayBackend``) and give the serial loop's dataset; the expert
then travels as a :class:`Recipe`.
"""

from __future__ import annotations

import hashlib
import json
import pickle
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


@dataclass(frozen=True)
class Recipe:
    """A policy given by how to build it, for collections on other processes or
    machines: only ``factory`` and its arguments are pickled, and each process builds
    the policy once, on first use, and keeps it (an NMPC loads its compiled code once).

    ``Recipe(make_expert, "autonomous_fast")`` answers SB3 ``predict`` like
    ``make_expert("autonomous_fast")``; equal recipes share one policy per process.
    """

    factory: Callable[..., Any]
    """Module-level callable that builds the policy (picklable by reference)."""
    args: tuple = ()
    """Positional arguments of ``factory`` (picklable)."""

    @property
    def name(self) -> str:
        """The factory's name (``meta["expert"]`` of a dataset)."""
        return getattr(self.factory, "__qualname__", type(self.factory).__name__)

    def build(self):
        """This process's policy of the recipe (built on the first call)."""
        return _process_cached(("recipe", self.factory, self.args), self.factory, *self.args)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """SB3 ``predict`` of the built policy."""
        return self.build().predict(observation, state, episode_start, deterministic)


#: What this process built for :class:`Recipe` and the collection workers, by key.
_BUILT: dict[str, Any] = {}


def _process_cached(key: Any, factory: Callable[..., Any], *args: Any) -> Any:
    """``factory(*args)``, built once per process for the picklable ``key``."""
    digest = hashlib.sha1(pickle.dumps(key)).hexdigest()
    if digest not in _BUILT:
        _BUILT[digest] = factory(*args)
    return _BUILT[digest]


def episode_seeds(entropy: int, episode: int) -> tuple[int, np.random.Generator]:
    """Seeds of episode ``episode`` of a collection seeded with ``entropy``: the env's
    reset seed and the generator of the mixing and noise draws, both from
    ``SeedSequence(entropy, spawn_key=(episode,))``, so an episode does not depend on
    the ones before it and any worker can run it."""
    env_seq, draw_seq = np.random.SeedSequence(entropy, spawn_key=(episode,)).spawn(2)
    return int(env_seq.generate_state(1)[0]), np.random.default_rng(draw_seq)


@dataclass(frozen=True)
class EpisodeLabels:
    """One episode's samples (T of them) before they join a dataset."""

    obs: dict[str, np.ndarray]
    """Observation entries, key -> (T, ...) float32."""
    actions: np.ndarray
    """Expert labels (T, 7) float32."""
    expert_acted: np.ndarray
    """Whether the executed action was the expert's (T,)."""
    cpu_s: float
    """CPU time of the episode in the process that ran it (s)."""

    def __len__(self) -> int:
        return int(self.actions.shape[0])


def label_episode(
    env,
    expert,
    episode_seed: int,
    rng: np.random.Generator,
    max_steps: int,
    learner=None,
    beta: float = 1.0,
    expert_obs_fn: ExpertObsFn | None = None,
    action_noise: float = 0.0,
) -> EpisodeLabels:
    """Reset ``env`` with ``episode_seed`` and roll out one episode (at most
    ``max_steps`` steps), labelling every visited state with the expert; the mixing
    and noise draws come from ``rng`` (the rules of :func:`collect`)."""
    c0 = time.process_time()
    obs, info = env.reset(seed=episode_seed)
    keys = list(obs)
    rows: dict[str, list] = {k: [] for k in keys}
    labels, acted = [], []
    low = np.asarray(env.action_space.low, dtype=np.float64)
    high = np.asarray(env.action_space.high, dtype=np.float64)
    noise_std = float(action_noise) * 0.5 * (high - low)
    start = np.ones(1, dtype=bool)
    for _ in range(max_steps):
        expert_obs = obs if expert_obs_fn is None else expert_obs_fn(obs, info)
        label, _ = expert.predict(expert_obs, episode_start=start, deterministic=True)
        use_expert = learner is None or rng.random() < beta
        action = label if use_expert else learner.predict(obs, deterministic=True)[0]
        if action_noise > 0.0:
            action = np.clip(action + noise_std * rng.standard_normal(7), low, high)
            action = action.astype(np.float32)
        for k in keys:
            rows[k].append(np.asarray(obs[k], dtype=np.float32))
        labels.append(np.asarray(label, dtype=np.float32))
        acted.append(use_expert)
        obs, _, terminated, truncated, info = env.step(action)
        start = np.zeros(1, dtype=bool)
        if terminated or truncated:
            break
    return EpisodeLabels(
        obs={k: np.stack(v) for k, v in rows.items()},
        actions=np.stack(labels),
        expert_acted=np.array(acted, dtype=bool),
        cpu_s=time.process_time() - c0,
    )


@dataclass(frozen=True)
class _EpisodeTask:
    """Episode ``k`` -> ``(k, EpisodeLabels)`` on a worker: the env rebuilt from its
    spec and the expert from its recipe, once per process."""

    env_spec: Any
    expert: Any
    learner: Any
    beta: float
    expert_obs_fn: ExpertObsFn | None
    action_noise: float
    entropy: int
    max_steps: int

    def __call__(self, k: int) -> tuple[int, EpisodeLabels]:
        import gymnasium as gym

        env = _process_cached(("env", self.env_spec), gym.make, self.env_spec)
        seed, rng = episode_seeds(self.entropy, k)
        labels = label_episode(
            env,
            self.expert,
            seed,
            rng,
            self.max_steps,
            self.learner,
            self.beta,
            self.expert_obs_fn,
            self.action_noise,
        )
        return k, labels


def _parallel_episodes(backend, task: _EpisodeTask, n_steps: int, guess: int, bar):
    """Episodes 0, 1, ... of ``task`` on ``backend`` until they hold ``n_steps`` steps:
    episodes are submitted while the steps done plus the expected steps of those in
    flight (their mean length so far; ``guess`` before any) fall short, and a further
    round runs if the first was too optimistic. Returns them in order."""
    done: dict[int, EpisodeLabels] = {}
    issued = 0

    def prefix_steps() -> int:
        total, k = 0, 0
        while k in done and total < n_steps:
            total, k = total + len(done[k]), k + 1
        return total

    def plan():
        nonlocal issued
        while True:
            steps = sum(len(e) for e in done.values())
            mean = steps / len(done) if done else guess
            if steps + (issued - len(done)) * mean >= n_steps:
                return
            issued += 1
            yield issued - 1

    while prefix_steps() < n_steps:
        for _, (k, labels) in backend.map_unordered(task, plan()):
            done[k] = labels
            bar.update(min(len(labels), n_steps - bar.n))
            if prefix_steps() >= n_steps:
                break
    run, total = [], 0
    while total < n_steps:
        run.append(done[len(run)])
        total += len(run[-1])
    return run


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
    backend=None,
) -> ExpertDataset:
    """Roll out ``n_steps`` steps and label every visited state with the expert.

    At each step the expert acts with probability ``beta``, else ``learner`` (always
    the expert when ``learner`` is None). The expert is called at every step, so a
    stateful expert (warm-started NMPC) follows the visited trajectory; it is told
    of episode starts through ``episode_start``. With ``action_noise`` the executed
    action gets Gaussian noise (DART, Laskey et al. 2017) while the label stays the
    expert's clean action, so the data cover the states around the expert's path.

    Episode ``k`` is reset and draws its mixing and noise from
    :func:`episode_seeds` ``(seed, k)``; the episodes are concatenated in order and
    the last one cut at ``n_steps``. An episode is thus a function of its number, and
    a parallel ``backend`` gives the dataset of the serial loop, array for array.

    Args:
        env: a Gymnasium env with Dict observations (``gym.make`` or unwrapped); a
            parallel backend's workers rebuild it with ``gym.make(env.spec)``.
        expert: object with SB3 ``predict``; for a parallel backend it must be
            picklable, e.g. a :class:`Recipe`.
        n_steps: environment steps to collect.
        learner: policy with SB3 ``predict`` for the non-expert steps (picklable for
            a parallel backend).
        beta: probability that the expert's action is executed.
        expert_obs_fn: maps ``(obs, info)`` to the expert's observation (identity if
            None; a module-level function for a parallel backend).
        seed: entropy of the episode seeds (None: fresh entropy, in ``meta``).
        progress: show a tqdm bar (steps of the finished episodes).
        desc: label of the bar.
        action_noise: standard deviation of the executed-action noise, as a fraction
            of the action half range (0: none); the result is clipped to the box.
        backend: where the episodes run (``benchmarks._backends``: an object with
            ``map_unordered``); None, or one with ``in_process``, runs them here with
            ``env`` and ``expert`` themselves.

    Returns:
        The dataset; ``meta["steps_per_s"]`` is the collection rate (wall clock),
        ``meta["steps_per_cpu_s"]`` the rate per CPU second of the processes that ran
        the episodes kept (the last, cut one included).
    """
    entropy = np.random.SeedSequence(seed).entropy
    t0 = time.perf_counter()
    serial = backend is None or getattr(backend, "in_process", False)
    with tqdm(total=n_steps, desc=desc, disable=not progress, mininterval=0.5) as bar:
        if serial:
            episodes: list[EpisodeLabels] = []
            while (total := sum(len(e) for e in episodes)) < n_steps:
                ep_seed, rng = episode_seeds(entropy, len(episodes))
                args = (learner, beta, expert_obs_fn, action_noise)
                episodes.append(label_episode(env, expert, ep_seed, rng, n_steps - total, *args))
                bar.update(len(episodes[-1]))
            run = episodes
        else:
            task = _EpisodeTask(
                env.spec, expert, learner, beta, expert_obs_fn, action_noise, entropy, n_steps
            )
            _check_picklable(task)
            guess = min(getattr(env.spec, "max_episode_steps", None) or n_steps, n_steps)
            run = _parallel_episodes(backend, task, n_steps, guess, bar)
    elapsed = time.perf_counter() - t0
    data = _join(run, n_steps)
    spec = getattr(env, "spec", None)
    data.meta = {
        "env_id": spec.id if spec is not None else type(env.unwrapped).__name__,
        "env_kwargs": dict(spec.kwargs) if spec is not None else {},
        "expert": getattr(expert, "name", type(expert).__name__),
        "seed": seed,
        "seed_entropy": int(entropy),
        "seeding": "episode k: policies.learning.dataset.episode_seeds(seed_entropy, k)",
        "beta": beta,
        "action_noise": float(action_noise),
        "n_steps": n_steps,
        "episodes": int(data.episode_index[-1]) + 1 if len(data) else 0,
        "steps_per_s": n_steps / elapsed,
        "steps_per_cpu_s": sum(len(e) for e in run) / max(sum(e.cpu_s for e in run), 1e-9),
    }
    return data


def _check_picklable(task: _EpisodeTask) -> None:
    """Raise a TypeError naming the fix when a parallel collection cannot be sent."""
    if task.env_spec is None:
        raise TypeError("collect on a parallel backend needs an env made by gym.make (env.spec)")
    try:
        pickle.dumps(task)
    except Exception as exc:
        raise TypeError(
            "collect on a parallel backend sends the expert, the learner and expert_obs_fn "
            f"to its workers, and one of them cannot be pickled ({exc}); give the expert as "
            "policies.learning.dataset.Recipe(factory, args) and module-level functions"
        ) from exc


def _join(episodes: list[EpisodeLabels], n_steps: int) -> ExpertDataset:
    """The episodes in order as one dataset of their first ``n_steps`` samples."""
    cat = {k: np.concatenate([e.obs[k] for e in episodes])[:n_steps] for k in episodes[0].obs}
    lengths = [len(e) for e in episodes]
    return ExpertDataset(
        obs=cat,
        actions=np.concatenate([e.actions for e in episodes])[:n_steps],
        episode_index=np.repeat(np.arange(len(episodes), dtype=np.int64), lengths)[:n_steps],
        step_index=np.concatenate([np.arange(n, dtype=np.int64) for n in lengths])[:n_steps],
        expert_acted=np.concatenate([e.expert_acted for e in episodes])[:n_steps],
    )


__all__ = [
    "EpisodeLabels",
    "ExpertDataset",
    "ExpertObsFn",
    "Recipe",
    "collect",
    "episode_seeds",
    "label_episode",
    "reveal_true_goal",
]
