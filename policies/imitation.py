"""Imitation of an expert controller: datasets, a torch MLP policy, BC and DAgger.

Any object with the stable-baselines3 ``predict`` protocol can be the expert; the
project's is :class:`policies.nmpc_expert.NMPCExpert`. The learner is
:class:`MLPPolicy`, trained with torch and evaluated in numpy (so one step costs
tens of microseconds, not the expert's fraction of a millisecond).

- Behaviour cloning (BC): :func:`collect` rolls out the expert and stores the
  observations the learner will see with the expert's actions; :func:`train_policy`
  regresses the actions.
- DAgger (Ross et al. 2011): :func:`dagger` rolls out a mixture (the expert acts with
  probability ``beta``, decaying per iteration, else the learner), the expert
  relabels every visited state, the data are aggregated and the learner retrained.
- Privileged expert: where the learner must not see the goal
  (``JacoSharedAutonomy-v0``), ``expert_obs_fn`` builds the expert's observation
  from the learner's one and ``info`` (:func:`reveal_true_goal`).

Dataset format (``.npz``, :class:`ExpertDataset`): ``obs.<key>`` (N, ...) float32
per observation key (the learner's view), ``actions`` (N, 7) float32 expert labels
(6 joint velocities rad/s + finger velocity rad/s), ``episode_index`` (N,) int64,
``step_index`` (N,) int64 (step within the episode), ``expert_acted`` (N,) bool
(whether the executed action was the expert's), ``meta`` a JSON string (env id and
kwargs, expert, seed, collection rate).

Checkpoint format (``.pt``, :meth:`MLPPolicy.save`): a dict of tensors and plain
Python values, loadable with ``torch.load(path, weights_only=True)``: ``format``,
``state_dict``, ``obs_shapes``, ``goal_features``, ``state_entries``,
``fine_goal_scales`` (None in checkpoints older than the option), ``feature_mean``/
``feature_std``, ``action_low``/``action_high``, ``hidden_sizes``, ``activation``,
``meta``.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from tqdm.auto import tqdm

from jaco_env.robot import STATE_LAYOUT
from policies.obs_features import (
    flatten_dict_obs,
    goal_feature_scales,
    goal_features,
    is_batch,
    state_columns,
)

CHECKPOINT_FORMAT = "jaco-mlp-policy-v1"
#: Floor of the feature standard deviation: entries that barely vary in the data
#: (finger angles while the hand stays open) must not blow up when they do.
MIN_FEATURE_STD = 1e-2
#: Standardised features are clipped to +-this (as SB3's ``VecNormalize``).
FEATURE_CLIP = 10.0
#: Robot-state entries the learner sees by default: poses, not velocities. With the
#: joint velocities in view a learner imitating a smooth expert copies the previous
#: command (``qvel``) and ignores the goal (the "copycat" failure of BC); closed
#: loop, that drifts.
DEFAULT_STATE_ENTRIES = ("qpos", "ee_pos", "ee_quat")
_ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU}
_NP_ACTIVATIONS = {
    "relu": lambda x: np.maximum(x, 0.0),
    "tanh": np.tanh,
    "elu": lambda x: np.where(x > 0.0, x, np.expm1(np.minimum(x, 0.0))),
}

ExpertObsFn = Callable[[dict[str, np.ndarray], dict[str, Any]], dict[str, np.ndarray]]


# -- datasets ----------------------------------------------------------------------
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


# -- the learner -------------------------------------------------------------------
def build_mlp(n_in: int, n_out: int, hidden_sizes: tuple[int, ...], activation: str) -> nn.Module:
    """``Linear -> act -> ... -> Linear -> tanh`` (outputs in [-1, 1])."""
    layers: list[nn.Module] = []
    for n in hidden_sizes:
        layers += [nn.Linear(n_in, n), _ACTIVATIONS[activation]()]
        n_in = n
    layers += [nn.Linear(n_in, n_out), nn.Tanh()]
    return nn.Sequential(*layers)


class MLPPolicy:
    """MLP from (normalised) observation features to actions, with SB3 ``predict``.

    Features are the flattened observation entries (``obs_shapes`` order; of the
    robot state only ``state_entries``, ``jaco_env.robot.STATE_LAYOUT`` names) followed,
    if ``use_goal_features``, by :func:`policies.obs_features.goal_features` (and,
    with ``fine_goal_scales``, their squashed versions); they are
    standardised with ``feature_mean``/``feature_std`` (fitted on the first dataset).
    The network's tanh output in [-1, 1] maps affinely onto ``[action_low,
    action_high]``.

    Args:
        obs_shapes: ordered observation key -> per-sample shape.
        action_low: lower action bounds (7,), the env's action space.
        action_high: upper action bounds (7,).
        hidden_sizes: widths of the hidden layers.
        activation: ``"relu"``, ``"tanh"`` or ``"elu"``.
        use_goal_features: append goal-relative features.
        state_entries: robot-state entries fed to the network.
        fine_goal_scales: ``(position m, quaternion error)``: also append the squashed
            goal errors ``tanh(error / scale)`` (near-goal resolution); None: not.
        meta: provenance stored in the checkpoint (env id and kwargs, training).
    """

    def __init__(
        self,
        obs_shapes: Mapping[str, tuple[int, ...]],
        action_low: np.ndarray,
        action_high: np.ndarray,
        hidden_sizes: tuple[int, ...] = (256, 256),
        activation: str = "relu",
        use_goal_features: bool = True,
        state_entries: tuple[str, ...] = DEFAULT_STATE_ENTRIES,
        meta: dict[str, Any] | None = None,
        fine_goal_scales: tuple[float, float] | None = None,
    ):
        if activation not in _ACTIVATIONS:
            raise ValueError(
                f"activation must be one of {sorted(_ACTIVATIONS)}, got {activation!r}"
            )
        self.obs_shapes = {k: tuple(int(d) for d in s) for k, s in obs_shapes.items()}
        self.action_low = np.asarray(action_low, dtype=np.float64)
        self.action_high = np.asarray(action_high, dtype=np.float64)
        self.hidden_sizes = tuple(int(h) for h in hidden_sizes)
        self.activation = activation
        self.use_goal_features = bool(use_goal_features)
        self.state_entries = tuple(state_entries)
        self.fine_goal_scales = (
            None if fine_goal_scales is None else tuple(float(x) for x in fine_goal_scales)
        )
        if self.fine_goal_scales is not None and len(self.fine_goal_scales) != 2:
            raise ValueError("fine_goal_scales needs (position scale, quaternion scale)")
        self._columns = {"observation": state_columns(self.state_entries)}
        self._keys = tuple(self.obs_shapes)
        self._fine_divisors = (
            None
            if self.fine_goal_scales is None
            else goal_feature_scales(self.obs_shapes, self.fine_goal_scales, self._keys)
        )
        self.meta = dict(meta or {})
        zero = {k: np.zeros((1, *s)) for k, s in self.obs_shapes.items()}  # batch of one
        n_features = self.raw_features(zero).shape[-1]
        self.feature_mean = np.zeros(n_features)
        self.feature_std = np.ones(n_features)
        self.net = build_mlp(n_features, self.action_low.size, self.hidden_sizes, activation)
        self._np_layers: list[tuple[np.ndarray, np.ndarray]] = []
        self.sync()

    # -- features and actions ------------------------------------------------------
    def raw_features(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """Unnormalised features, (F,) or (B, F)."""
        batch = is_batch(obs, self.obs_shapes)
        if not batch:
            return self._one_features(obs)
        flat = flatten_dict_obs(obs, self.obs_shapes, self._columns)
        if not self.use_goal_features:
            return flat
        raw = goal_features(obs, batch, self._keys)
        parts = [flat, raw]
        if self._fine_divisors is not None:
            parts.append(np.tanh(raw / self._fine_divisors))
        return np.concatenate(parts, axis=-1)

    def fit_normaliser(self, obs: Mapping[str, np.ndarray]) -> None:
        """Set the feature mean and standard deviation from a batch of observations."""
        f = self.raw_features(obs)
        self.feature_mean = f.mean(axis=0)
        self.feature_std = np.maximum(f.std(axis=0), MIN_FEATURE_STD)

    def normalised_features(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """Standardised features, as the network sees them."""
        z = self.raw_features(obs)  # a new array: normalised in place
        z -= self.feature_mean
        z /= self.feature_std
        return np.clip(z, -FEATURE_CLIP, FEATURE_CLIP, out=z)

    def _one_features(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """:meth:`raw_features` of one observation, written into one new array (the
        batch path's concatenations cost a learner's step several microseconds)."""
        n = self.feature_mean.size
        out = np.empty(n)
        i = 0
        for k in self.obs_shapes:
            x = np.asarray(obs[k], dtype=np.float64).ravel()
            cols = self._columns.get(k)
            if cols is not None:
                x = x[cols]
            out[i : i + x.size] = x
            i += x.size
        if self.use_goal_features:
            raw = goal_features(obs, False, self._keys)
            out[i : i + raw.size] = raw
            i += raw.size
            if self._fine_divisors is not None:
                np.tanh(raw / self._fine_divisors, out=out[i : i + raw.size])
                i += raw.size
        if i != n:
            raise ValueError(f"observation gives {i} features, the policy expects {n}")
        return out

    def to_unit(self, actions: np.ndarray) -> np.ndarray:
        """Env actions -> [-1, 1] (the network's output range), clipped."""
        mid = 0.5 * (self.action_high + self.action_low)
        half = 0.5 * (self.action_high - self.action_low)
        return np.clip((np.asarray(actions, dtype=np.float64) - mid) / half, -1.0, 1.0)

    def from_unit(self, unit: np.ndarray) -> np.ndarray:
        """[-1, 1] -> env actions."""
        return self._action_mid + self._action_half * unit

    # -- inference -----------------------------------------------------------------
    def sync(self) -> None:
        """Copy the torch weights to the numpy inference path (call after training).

        The numpy path keeps the network's float32 (as torch computes it) and, for one
        observation, preallocated layer outputs: a single ``predict`` is then mostly
        three small matrix-vector products (~27 us here).
        """
        self._np_layers = [
            (
                np.ascontiguousarray(m.weight.detach().cpu().numpy().T, dtype=np.float32),
                m.bias.detach().cpu().numpy().astype(np.float32),
            )
            for m in self.net
            if isinstance(m, nn.Linear)
        ]
        self._np_buffers = [np.empty(w.shape[1], dtype=np.float32) for w, _ in self._np_layers]
        self._action_mid = 0.5 * (self.action_high + self.action_low)
        self._action_half = 0.5 * (self.action_high - self.action_low)

    def forward_numpy(self, features: np.ndarray) -> np.ndarray:
        """The network in numpy on normalised features, output in [-1, 1] (float64)."""
        x = np.asarray(features, dtype=np.float32)
        last = len(self._np_layers) - 1
        if x.ndim == 1 and self.activation in ("relu", "tanh"):  # one observation
            for i, ((w, b), y) in enumerate(zip(self._np_layers, self._np_buffers, strict=True)):
                np.dot(x, w, out=y)
                y += b
                if i < last and self.activation == "relu":
                    np.maximum(y, 0.0, out=y)
                else:
                    np.tanh(y, out=y)
                x = y
            return x.astype(np.float64)
        act = _NP_ACTIVATIONS[self.activation]
        for i, (w, b) in enumerate(self._np_layers):
            x = x @ w + b
            x = act(x) if i < last else np.tanh(x)
        return x.astype(np.float64)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """SB3 protocol on one Dict observation or a batch.

        Returns:
            ``(action, state)``: (7,) or (B, 7) float32 actions in the env's units;
            ``state`` is passed through (the policy is stateless).
        """
        unit = self.forward_numpy(self.normalised_features(observation))
        return self.from_unit(unit).astype(np.float32), state

    # -- persistence ---------------------------------------------------------------
    def save(self, path: str | Path, sidecar: bool = True) -> Path:
        """Write the checkpoint (``.pt``, format in the module doc) and, if
        ``sidecar``, ``meta`` as JSON beside it (same stem)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        torch.save(
            {
                "format": CHECKPOINT_FORMAT,
                "state_dict": self.net.state_dict(),
                "obs_shapes": {k: list(s) for k, s in self.obs_shapes.items()},
                "goal_features": self.use_goal_features,
                "state_entries": list(self.state_entries),
                "fine_goal_scales": (
                    None if self.fine_goal_scales is None else list(self.fine_goal_scales)
                ),
                "feature_mean": torch.as_tensor(self.feature_mean),
                "feature_std": torch.as_tensor(self.feature_std),
                "action_low": self.action_low.tolist(),
                "action_high": self.action_high.tolist(),
                "hidden_sizes": list(self.hidden_sizes),
                "activation": self.activation,
                "meta": self.meta,
            },
            path,
        )
        if sidecar:
            meta = {"format": CHECKPOINT_FORMAT, **self.meta}
            path.with_suffix(".json").write_text(json.dumps(meta, indent=2) + "\n")
        return path

    @classmethod
    def load(cls, path: str | Path) -> MLPPolicy:
        """Read a checkpoint written by :meth:`save` (``weights_only`` loading)."""
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
        if ckpt.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"{path} is not a {CHECKPOINT_FORMAT} checkpoint")
        policy = cls(
            obs_shapes={k: tuple(s) for k, s in ckpt["obs_shapes"].items()},
            action_low=np.array(ckpt["action_low"]),
            action_high=np.array(ckpt["action_high"]),
            hidden_sizes=tuple(ckpt["hidden_sizes"]),
            activation=ckpt["activation"],
            use_goal_features=ckpt["goal_features"],
            state_entries=tuple(ckpt["state_entries"]),
            meta=ckpt["meta"],
            fine_goal_scales=ckpt.get("fine_goal_scales"),
        )
        policy.net.load_state_dict(ckpt["state_dict"])
        policy.feature_mean = ckpt["feature_mean"].numpy()
        policy.feature_std = ckpt["feature_std"].numpy()
        policy.sync()
        return policy

    @classmethod
    def for_env(cls, env, **kwargs) -> MLPPolicy:
        """A policy sized for ``env``'s Dict observation and Box action spaces."""
        obs_space = env.observation_space
        return cls(
            obs_shapes={k: s.shape for k, s in obs_space.spaces.items()},
            action_low=env.action_space.low,
            action_high=env.action_space.high,
            **kwargs,
        )


# -- training ----------------------------------------------------------------------
@dataclass(frozen=True)
class TrainConfig:
    """Supervised regression settings (BC and each DAgger retraining)."""

    epochs: int = 30
    """Passes over the dataset."""
    batch_size: int = 256
    """Minibatch size (samples)."""
    learning_rate: float = 1e-3
    """Adam learning rate."""
    weight_decay: float = 0.0
    """Adam weight decay (L2)."""
    lr_final_fraction: float = 1.0
    """Learning rate at the last epoch over the initial one (cosine decay; 1: constant)."""
    seed: int = 0
    """Seed of the minibatch shuffling (and of the initial weights via ``dagger``)."""


def train_policy(
    policy: MLPPolicy, data: ExpertDataset, config: TrainConfig, progress: bool = False
) -> list[float]:
    """Regress the expert's actions (MSE in the [-1, 1] action scale), warm-starting
    from the current weights.

    Returns:
        The mean training loss of each epoch.
    """
    gen = torch.Generator().manual_seed(config.seed)
    x = torch.as_tensor(policy.normalised_features(data.obs), dtype=torch.float32)
    y = torch.as_tensor(policy.to_unit(data.actions), dtype=torch.float32)
    opt = torch.optim.Adam(
        policy.net.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay
    )
    n = x.shape[0]
    losses = []
    policy.net.train()
    for epoch in tqdm(range(config.epochs), desc="train", disable=not progress, mininterval=0.5):
        frac = epoch / max(config.epochs - 1, 1)
        scale = config.lr_final_fraction + (1.0 - config.lr_final_fraction) * 0.5 * (
            1.0 + math.cos(math.pi * frac)
        )
        for group in opt.param_groups:
            group["lr"] = config.learning_rate * scale
        perm = torch.randperm(n, generator=gen)
        total = 0.0
        for start in range(0, n, config.batch_size):
            idx = perm[start : start + config.batch_size]
            loss = nn.functional.mse_loss(policy.net(x[idx]), y[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * idx.numel()
        losses.append(total / n)
    policy.net.eval()
    policy.sync()
    return losses


# -- evaluation --------------------------------------------------------------------
def evaluate(env, policy, episodes: int, seed: int = 0, max_steps: int | None = None) -> dict:
    """Closed-loop evaluation; an episode succeeds if ``info["is_success"]`` holds at
    its last step (the goal reached and kept, or the episode ended on success).

    Args:
        env: Gymnasium env (with its time limit, or give ``max_steps``).
        policy: object with SB3 ``predict``.
        episodes: number of episodes; episode ``i`` is reset with ``seed + i``.
        seed: first reset seed.
        max_steps: optional cap on steps per episode.

    Returns:
        ``success_rate``, ``wrong_goal_rate``, ``final_position_error_m`` (mean),
        ``steps`` (total) and ``predict_ms`` (mean time of one ``predict`` call).
    """
    successes, wrong, errors = [], [], []
    predict_s, n_steps = 0.0, 0
    for ep in range(episodes):
        obs, info = env.reset(seed=seed + ep)
        start = np.ones(1, dtype=bool)
        done, k = False, 0
        while not done:
            t0 = time.perf_counter()
            action, _ = policy.predict(obs, episode_start=start, deterministic=True)
            predict_s += time.perf_counter() - t0
            start = np.zeros(1, dtype=bool)
            obs, _, terminated, truncated, info = env.step(action)
            k += 1
            done = terminated or truncated or (max_steps is not None and k >= max_steps)
        n_steps += k
        successes.append(bool(info.get("is_success", False)))
        wrong.append(bool(info.get("is_wrong_goal", False)))
        errors.append(float(info.get("position_error_m", math.nan)))
    return {
        "success_rate": float(np.mean(successes)),
        "wrong_goal_rate": float(np.mean(wrong)),
        "final_position_error_m": float(np.nanmean(errors)),
        "steps": n_steps,
        "predict_ms": 1e3 * predict_s / max(n_steps, 1),
    }


# -- DAgger ------------------------------------------------------------------------
@dataclass(frozen=True)
class DAggerConfig:
    """DAgger schedule (Ross et al. 2011); iteration 0 is behaviour cloning."""

    initial_steps: int = 20_000
    """Expert-driven steps of iteration 0 (the BC dataset)."""
    iterations: int = 4
    """DAgger iterations after the BC one."""
    steps_per_iteration: int = 10_000
    """Steps rolled out (and relabelled) per DAgger iteration."""
    beta0: float = 0.5
    """Probability that the expert acts at the first DAgger iteration."""
    beta_decay: float = 0.5
    """``beta`` of iteration i >= 1 is ``beta0 * beta_decay ** (i - 1)``."""
    initial_epochs: int = 30
    """Training epochs on the BC dataset."""
    epochs_per_iteration: int = 10
    """Training epochs on the aggregated dataset after each DAgger iteration."""
    eval_episodes: int = 0
    """Evaluation episodes after each iteration (0: none)."""
    action_noise: float = 0.0
    """DART noise on the executed actions of every rollout (fraction of the half range)."""
    final_epochs: int = 0
    """Extra epochs on the final aggregated dataset after the last iteration (0: none)."""


def dagger(
    env,
    expert,
    config: DAggerConfig,
    train: TrainConfig,
    policy: MLPPolicy | None = None,
    expert_obs_fn: ExpertObsFn | None = None,
    seed: int = 0,
    progress: bool = True,
    on_iteration: Callable[[int, MLPPolicy, dict], None] | None = None,
) -> tuple[MLPPolicy, ExpertDataset, list[dict]]:
    """Behaviour cloning followed by ``config.iterations`` DAgger iterations.

    Args:
        env: training env (Dict observations).
        expert: SB3-``predict`` expert.
        config: the DAgger schedule.
        train: regression settings (``train.epochs`` is overridden by the schedule).
        policy: learner to start from (default: :meth:`MLPPolicy.for_env`).
        expert_obs_fn: expert view of the learner's observation (privileged expert).
        seed: seeds the rollouts (iteration i uses ``seed + 1000 i``) and the weights.
        progress: tqdm bars.
        on_iteration: called after each iteration with ``(i, policy, record)``
            (logging, checkpoints).

    Returns:
        The learner, the aggregated dataset and one record per iteration
        (``iteration``, ``beta``, ``samples``, ``loss``, ``collect_steps_per_s``,
        ``train_s`` and the evaluation figures if requested).
    """
    torch.manual_seed(seed)
    policy = policy if policy is not None else MLPPolicy.for_env(env)
    history: list[dict] = []
    data: ExpertDataset | None = None
    for it in range(config.iterations + 1):
        beta = 1.0 if it == 0 else config.beta0 * config.beta_decay ** (it - 1)
        new = collect(
            env,
            expert,
            config.initial_steps if it == 0 else config.steps_per_iteration,
            learner=None if it == 0 else policy,
            beta=beta,
            expert_obs_fn=expert_obs_fn,
            seed=seed + 1000 * it,
            progress=progress,
            desc=f"dagger {it} rollout",
            action_noise=config.action_noise,
        )
        if data is None:
            data = new
            policy.fit_normaliser(data.obs)
        else:
            data = data.concat(new)
        epochs = config.initial_epochs if it == 0 else config.epochs_per_iteration
        if it == config.iterations:
            epochs += config.final_epochs
        t0 = time.perf_counter()
        losses = train_policy(policy, data, TrainConfig(**{**asdict(train), "epochs": epochs}))
        record = {
            "iteration": it,
            "beta": beta,
            "samples": len(data),
            "loss": losses[-1] if losses else math.nan,
            "collect_steps_per_s": new.meta["steps_per_s"],
            "collect_steps_per_cpu_s": new.meta["steps_per_cpu_s"],
            "train_s": time.perf_counter() - t0,
        }
        if config.eval_episodes:
            record.update(evaluate(env, policy, config.eval_episodes, seed=10_000 + seed))
        history.append(record)
        if on_iteration is not None:
            on_iteration(it, policy, record)
    assert data is not None
    return policy, data, history


# -- experts -----------------------------------------------------------------------
class StatelessExpert:
    """An expert reset before every call, so its action is a function of the
    observation alone.

    A warm-started real-time-iteration NMPC labels a state from its own previous
    solution; under DAgger the learner's commands differ from that solution, the warm
    start goes stale and the labels stop matching the state (measured on
    ``JacoReach-v0``: 0.5 rad/s labels 2 cm from the goal, where the expert itself
    commands a few hundredths). Reset before each call, with one RTI iteration from
    the reset guess (``NMPCConfig(cold_start_iterations=1)``), the NMPC gives labels an
    MLP can represent, and reaches the goal as reliably as the warm-started one.

    Speed: ``NMPCExpert.reset()`` also resets its QP solver (a fresh qpOASES instance,
    or an empty active set for the Riccati back end), whose next QP then starts from
    scratch (measured with qpOASES: 3.2 ms a label against 0.9 ms with the soft
    reset, before the NMPC's C condensing; 0.26 ms after it). For an NMPC the
    default ``soft_reset`` forgets only what makes the label depend on the past (the
    RTI guess, via its cold-start flag, the last command and the teleoperation hold
    pose) and keeps the QP solver, which then warm-starts from the previous active
    set; the QP is strictly convex, so the label is the same (checked in the tests
    without the acceleration limit). The last command, which the NMPC's
    joint-acceleration limit (``joint_accel_limit_radps2``, on by default) refers to,
    is set to the measured joint velocities, the state-consistent value; after a
    full ``reset()`` it is zero, which caps every label at ``a_max * dt`` (0.2 rad/s)
    from standstill. Any other expert (or an NMPC without those attributes) gets
    ``reset()``.

    Args:
        expert: SB3-``predict`` policy with a ``reset()`` method.
        soft_reset: keep the NMPC's QP solver between calls (see above).
    """

    _SOFT_ATTRS = ("_cold", "_last_command", "_hold")

    def __init__(self, expert, soft_reset: bool = True):
        self.expert = expert
        self.soft_reset = bool(soft_reset) and all(hasattr(expert, a) for a in self._SOFT_ATTRS)

    def _reset(self, robot: np.ndarray | None) -> None:
        if not self.soft_reset:
            self.expert.reset()
            return
        self.expert._cold = True
        qvel = None if robot is None else robot[STATE_LAYOUT["qvel"]]
        self.expert._last_command[:] = 0.0 if qvel is None else qvel
        self.expert._hold.reset()

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """The expert's action after a reset (one observation or a batch)."""
        robot = observation.get("observation") if isinstance(observation, dict) else None
        if robot is not None and np.ndim(robot) > 1:
            out = [
                self.predict({k: v[i] for k, v in observation.items()})[0]
                for i in range(np.shape(robot)[0])
            ]
            return np.stack(out).astype(np.float32), state
        self._reset(None if robot is None else np.asarray(robot, dtype=np.float64))
        return self.expert.predict(observation, state, None, deterministic)


class JointPController:
    """Joint-space P-controller toward an IK solution of ``desired_goal``.

    A cheap, deterministic expert for tests and smoke runs (the NMPC is the real one):
    ``qdot = clip(gain * (q_ik - q))``, finger velocity 0. IK solutions are cached per
    goal.

    Args:
        solve_ik: ``pose (7,) -> joint angles (6,) or None``, e.g.
            ``env.unwrapped.solve_ik``.
        action_low: action lower bounds (7,).
        action_high: action upper bounds (7,).
        gain_per_s: proportional gain (1/s).
    """

    def __init__(self, solve_ik, action_low, action_high, gain_per_s: float = 2.0):
        self.solve_ik = solve_ik
        self.low = np.asarray(action_low, dtype=np.float64)
        self.high = np.asarray(action_high, dtype=np.float64)
        self.gain_per_s = float(gain_per_s)
        self._cache: dict[bytes, np.ndarray | None] = {}

    def _action(self, state: np.ndarray, goal: np.ndarray) -> np.ndarray:
        key = np.asarray(goal, dtype=np.float64).tobytes()
        if key not in self._cache:
            self._cache[key] = self.solve_ik(np.asarray(goal, dtype=np.float64))
        q_goal = self._cache[key]
        q = state[:6]
        qdot = np.zeros(6) if q_goal is None else self.gain_per_s * (q_goal - q)
        return np.clip(np.append(qdot, 0.0), self.low, self.high)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """SB3 protocol on ``JacoReach``-style observations (one or a batch)."""
        robot = np.asarray(observation["observation"], dtype=np.float64)
        goal = np.asarray(observation["desired_goal"], dtype=np.float64)
        if robot.ndim == 1:
            return self._action(robot, goal).astype(np.float32), state
        out = np.stack([self._action(r, g) for r, g in zip(robot, goal, strict=True)])
        return out.astype(np.float32), state


__all__ = [
    "CHECKPOINT_FORMAT",
    "DAggerConfig",
    "ExpertDataset",
    "JointPController",
    "MLPPolicy",
    "StatelessExpert",
    "TrainConfig",
    "build_mlp",
    "collect",
    "dagger",
    "evaluate",
    "reveal_true_goal",
    "train_policy",
]
