"""The imitation learner: an MLP from observation features to actions, trained with
torch and evaluated in numpy (one step costs tens of microseconds, not the expert's
fraction of a millisecond), with its checkpoint format.

Checkpoint format (``.pt``, :meth:`MLPPolicy.save`): a dict of tensors and plain
Python values, loadable with ``torch.load(path, weights_only=True)``: ``format``,
``state_dict``, ``obs_shapes``, ``goal_features``, ``state_entries``,
``fine_goal_scales`` (None in checkpoints older than the option), ``feature_mean``/
``feature_std``, ``action_low``/``action_high``, ``hidden_sizes``, ``activation``,
``meta``.
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from policies.core.observation import check_observation
from policies.core.policy import Policy
from policies.learning.file_format import check_archive, read_checked
from policies.learning.obs_features import (
    flatten_dict_obs,
    goal_feature_scales,
    goal_features,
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
#: Checkpoint entries :meth:`MLPPolicy.load` needs (``fine_goal_scales`` may be absent).
_CHECKPOINT_KEYS = (
    "state_dict",
    "obs_shapes",
    "goal_features",
    "state_entries",
    "feature_mean",
    "feature_std",
    "action_low",
    "action_high",
    "hidden_sizes",
    "activation",
    "meta",
)
_ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU}
_NP_ACTIVATIONS = {
    "relu": lambda x: np.maximum(x, 0.0),
    "tanh": np.tanh,
    "elu": lambda x: np.where(x > 0.0, x, np.expm1(np.minimum(x, 0.0))),
}


def build_mlp(n_in: int, n_out: int, hidden_sizes: tuple[int, ...], activation: str) -> nn.Module:
    """``Linear -> act -> ... -> Linear -> tanh`` (outputs in [-1, 1])."""
    layers: list[nn.Module] = []
    for n in hidden_sizes:
        layers += [nn.Linear(n_in, n), _ACTIVATIONS[activation]()]
        n_in = n
    layers += [nn.Linear(n_in, n_out), nn.Tanh()]
    return nn.Sequential(*layers)


class MLPPolicy(Policy):
    """MLP from (normalised) observation features to actions, with SB3 ``predict``.

    Features are the flattened observation entries (``obs_shapes`` order; of the
    robot state only ``state_entries``, ``jaco_env.robot.STATE_LAYOUT`` names) followed,
    if ``use_goal_features``, by :func:`policies.learning.obs_features.goal_features` (and,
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
        """Unnormalised features, (F,) or (B, F).

        Raises:
            TypeError, KeyError, ValueError: an observation that is not a dict of
                finite entries of the shapes the policy was trained on (the message
                names the entry).
        """
        batch = check_observation(obs, self.obs_shapes, "MLPPolicy")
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

    #: A function of the observation: one observation or a batch at once.
    stateful = False

    def _predict(self, observation, deterministic):
        """Actions in the env's units (SB3 ``predict`` of
        :class:`policies.core.policy.Policy`: (7,) or (B, 7) float32)."""
        return self.from_unit(self.forward_numpy(self.normalised_features(observation)))

    _predict_batch = _predict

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
        """Read a checkpoint written by :meth:`save` (``weights_only`` loading).

        Raises:
            ValueError: the file is not such a checkpoint (truncated, another format,
                entries missing, weights that do not fit); the message names the file.
        """
        ckpt = _read_checkpoint(path)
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
        try:
            policy.net.load_state_dict(ckpt["state_dict"])
        except RuntimeError as exc:
            raise ValueError(
                f"{path}: the weights do not fit the network the checkpoint describes "
                f"({_first_line(exc)})"
            ) from exc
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


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return f"{type(exc).__name__}: {text.splitlines()[0] if text else ''}"


def _read_checkpoint(path: str | Path) -> dict[str, Any]:
    """The checkpoint dict of ``path``, or a ``ValueError`` saying what is wrong."""

    def problem(exc: Exception) -> str:
        if not zipfile.is_zipfile(path):
            return "truncated, or not written by torch.save (no zip archive)"
        return f"torch cannot read it ({_first_line(exc)})"

    def read(p: Path) -> Any:
        return torch.load(p, map_location="cpu", weights_only=True)

    if zipfile.is_zipfile(path):  # torch.load does not check the CRCs: damaged bytes load
        check_archive(path)
    return read_checked(path, "checkpoint", CHECKPOINT_FORMAT, _CHECKPOINT_KEYS, read, problem)


__all__ = [
    "CHECKPOINT_FORMAT",
    "DEFAULT_STATE_ENTRIES",
    "FEATURE_CLIP",
    "MIN_FEATURE_STD",
    "MLPPolicy",
    "build_mlp",
]
