"""Load trained assistants as policies with the stable-baselines3 ``predict`` protocol.

:func:`load_policy` accepts

- a torch checkpoint ``*.pt`` of :class:`policies.learning.mlp.MLPPolicy` (BC, DAgger),
  or of :class:`policies.learning.assist_net.AssistNet` (a twist-space assistance: the
  loaded policy is shared autonomy whose NMPC tracks the user's twist plus the
  network's, :func:`policies.learning.assist_net.load_assist_policy`);
- a stable-baselines3 ``*.zip`` (SAC, PPO, TD3, A2C, DDPG), plain or residual, with
  the sidecar ``*.json`` written by the training scripts
  (:func:`policies.learning.residual.sb3_spec`): the loaded policy then replays the wrappers
  (action rescaling or the residual map on the user's command, observation
  flattening, or none with ``"observation": "dict"`` for a ``MultiInputPolicy``) so
  that it acts on raw env observations. Without a sidecar the model
  is used on its own spaces (an agent trained directly on the Dict env);
- the name of a checkpoint shipped with the package (:data:`SHIPPED_CHECKPOINTS`,
  :data:`OTHER_CHECKPOINTS`),
  e.g. ``"dagger_reach"`` or ``"sac_her_reach_position"`` (SAC + HER on
  ``JacoReachPosition-v0``).

Every loaded policy answers ``predict(observation, state=None, episode_start=None,
deterministic=True) -> (action, state)`` on one observation or a batch, and has a
``meta`` dict: the provenance its file records (``env_id``, ``env_kwargs``, ... from
the training scripts; empty for an SB3 model without a sidecar). A file that cannot
be loaded gives an error that names it and says what is wrong with it.
"""

from __future__ import annotations

import warnings
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces

from policies.core.observation import check_observation, require_keys
from policies.core.policy import Policy
from policies.learning.intent_features import INTENT_KEYS
from policies.learning.mlp import MLPPolicy
from policies.learning.obs_features import flatten_dict_obs, is_batch
from policies.learning.residual import (
    BASE_ACTION_KEY,
    ResidualAction,
    plain_action_map,
    read_sidecar,
    sidecar_path,
)
from policies.learning.sb3_safe import check_archive, load_sb3_safely, read_archive

#: Directory of the checkpoints shipped with the package.
CHECKPOINT_DIR = Path(__file__).resolve().parents[1] / "checkpoints"
#: Shipped checkpoint name -> file in :data:`CHECKPOINT_DIR` (the reaching benchmark
#: runs each of them by default).
SHIPPED_CHECKPOINTS = {"dagger_reach": "dagger_reach.pt"}
#: Shipped checkpoints of other tasks, loadable by name but not run by the reaching
#: benchmark: SAC + HER and PPO on ``JacoReachPosition-v0`` (``benchmarks/train_sac_her.py``,
#: ``benchmarks/train_ppo_reach.py``).
OTHER_CHECKPOINTS = {
    "sac_her_reach_position": "sac_her_reach_position.zip",
    "ppo_reach_position": "ppo_reach_position.zip",
}
#: DAgger with intent on ``JacoSharedAutonomy-v0`` (``benchmarks/train_dagger_intent.py``;
#: ``--policy dagger_assist`` in the reaching benchmark).
OTHER_CHECKPOINTS["dagger_assist"] = "dagger_assist.pt"
#: Residual PPO with intent features on ``JacoSharedAutonomy-v0`` with the
#: ``laggy+noisy`` user (``benchmarks/train_residual.py``; ``--policy residual_laggy_noisy``).
OTHER_CHECKPOINTS["residual_laggy_noisy"] = "residual_laggy_noisy.zip"
#: The learned twist-space assistance on ``JacoSharedAutonomy-v0``, trained over every
#: user of ``USER_MODELS`` (``benchmarks/train_assist_net.py``; ``--policy assist_net``).
OTHER_CHECKPOINTS["assist_net"] = "assist_net.pt"
_BY_NAME = {**SHIPPED_CHECKPOINTS, **OTHER_CHECKPOINTS}

_SB3_ALGOS = ("SAC", "PPO", "TD3", "A2C", "DDPG")
#: Algorithms of sb3-contrib a sidecar may name (``"algo": "TQC"``).
_CONTRIB_ALGOS = ("TQC", "TRPO", "ARS", "CrossQ")
#: Loaded for inference: an off-policy model gets the default replay buffer back
#: (``HerReplayBuffer`` cannot be built without the training env).
_NO_REPLAY = {"replay_buffer_class": None, "replay_buffer_kwargs": {}}


def shipped_checkpoint(name: str = "dagger_reach") -> Path:
    """Path of a shipped checkpoint by name (:data:`SHIPPED_CHECKPOINTS` or
    :data:`OTHER_CHECKPOINTS`)."""
    if name not in _BY_NAME:
        raise KeyError(f"unknown shipped checkpoint {name!r}; known: {sorted(_BY_NAME)}")
    return CHECKPOINT_DIR / _BY_NAME[name]


class SB3Policy(Policy):
    """A stable-baselines3 model acting on raw env observations.

    Args:
        model: the loaded SB3 model.
        spec: its sidecar (``policies.learning.residual.sb3_spec``), or None to use the model
            on its own observation and action spaces.
        path: the file it came from (named in errors).
    """

    def __init__(self, model, spec: dict[str, Any] | None, path: str | Path | None = None):
        self.model = model
        self.spec = spec
        self.path = None if path is None else Path(path)
        self.meta: dict[str, Any] = dict(spec or {})
        self._residual: ResidualAction | None = None
        self.stateful = False  # the intent features' belief makes it stateful (below)
        if spec is None:
            warnings.warn(
                f"{path or 'this SB3 model'}: no sidecar (.json): observations and actions "
                "pass unchanged, in the model's own spaces (an agent trained behind "
                "RescaleAction acts in [-1, 1], not in rad/s)",
                stacklevel=3,
            )
            return
        where = sidecar_path(path) if path is not None else "the sidecar"
        try:
            self._shapes = {k: tuple(int(n) for n in s) for k, s in spec["obs_shapes"].items()}
            low = np.array(spec["action_low"], dtype=float)
            high = np.array(spec["action_high"], dtype=float)
        except (AttributeError, TypeError, ValueError) as exc:
            raise ValueError(f"{where}: malformed obs_shapes or action bounds ({exc})") from exc
        if low.shape != (7,) or high.shape != (7,) or not np.all(np.isfinite(low)):
            raise ValueError(
                f"{where}: action_low and action_high must be 7 finite numbers each, got "
                f"{spec['action_low']!r} and {spec['action_high']!r}"
            )
        if not (np.all(np.isfinite(high)) and np.all(low < high)):
            raise ValueError(f"{where}: action_low must lie below action_high, got {low}, {high}")
        self._dict_obs = spec.get("observation", "flat") == "dict"
        # the env's entries the model reads (the residual adds its own to them)
        added = {BASE_ACTION_KEY, *INTENT_KEYS} if spec["wrapper"] == "residual" else set()
        self._raw_keys = tuple(k for k in self._shapes if k not in added)
        if spec["wrapper"] == "residual":
            self._residual = ResidualAction(
                low, high, spec["residual_scale"], intent=spec.get("intent")
            )
            self.stateful = self._residual.intent is not None
        elif spec["wrapper"] == "plain":
            self._to_env = plain_action_map(low, high)
        else:
            raise ValueError(
                f"{where}: unknown wrapper {spec['wrapper']!r} (expected 'plain' or 'residual')"
            )

    @classmethod
    def load(cls, path: str | Path, device: str = "cpu", trusted: bool = False) -> SB3Policy:
        """Load ``path`` (``.zip``) with the algorithm named in its sidecar (else try
        the common SB3 algorithms in turn).

        By default nothing in the archive is unpickled
        (:func:`policies.learning.sb3_safe.load_sb3_safely`: the model is rebuilt from
        its readable fields and ``policy.pth``); ``trusted=True`` hands the file to
        SB3's own ``load``, which runs the pickled objects in it (a crafted file runs
        its code): only for files whose origin you trust, e.g. a custom policy class.

        Raises:
            ValueError: the file is not an SB3 model archive, its sidecar is broken,
                or no algorithm loads it; the message names the file.
        """
        import stable_baselines3 as sb3

        spec = read_sidecar(path)
        no_sidecar = "" if spec is not None else f" (no sidecar {sidecar_path(path).name})"
        if not zipfile.is_zipfile(path):
            raise ValueError(
                f"{path}: not a stable-baselines3 model: not a zip archive (truncated, or "
                f"another format){no_sidecar}"
            )
        with zipfile.ZipFile(path) as archive:
            if "data" not in archive.namelist():
                raise ValueError(
                    f"{path}: not a stable-baselines3 model: the zip archive has no 'data' "
                    f"entry{no_sidecar}"
                )
        # the CRCs checked and the entries read once, for every algorithm tried
        contents = None if trusted else read_archive(path)
        if trusted:
            check_archive(path)
        names = [spec["algo"]] if spec is not None else list(_SB3_ALGOS)
        errors = []
        for name in names:
            algo = getattr(sb3, name, None)
            if algo is None and name in _CONTRIB_ALGOS:
                try:
                    import sb3_contrib
                except ImportError as exc:
                    raise ValueError(
                        f"{path}: a {name} model needs sb3-contrib (pip install sb3-contrib)"
                    ) from exc
                algo = getattr(sb3_contrib, name)
            if algo is None:
                raise ValueError(f"{sidecar_path(path)}: unknown SB3 algorithm {name!r}")
            try:
                if trusted:
                    model = algo.load(str(path), device=device, custom_objects=_NO_REPLAY)
                else:
                    model = load_sb3_safely(algo, path, device=device, archive=contents)
                break
            except Exception as exc:
                errors.append(f"{name}: {type(exc).__name__}: {exc}")
        else:
            raise ValueError(
                f"{path}: stable-baselines3 could not load it{no_sidecar}: {'; '.join(errors)}"
            )
        return cls(model, spec, path)

    # -- the Policy protocol: one observation (_predict) or a batch (_predict_batch) ----
    def reset(self) -> None:
        """A new episode: the intent features' belief starts again (nothing otherwise)."""
        intent = self._intent()
        if intent is not None:
            intent.reset(1)

    def _intent(self):
        return None if self._residual is None else self._residual.intent

    def _save_memory(self):
        """The belief driver of the episode (intent features; one per batch row)."""
        intent = self._intent()
        return None if intent is None else intent._drivers

    def _load_memory(self, memory) -> None:
        self._intent()._drivers = memory

    def _act(self, observation, deterministic: bool) -> np.ndarray:
        """The model's action(s) in env units on one observation (7,) or a batch (B, 7)."""
        obs, base = observation, None
        if self._residual is not None:
            obs, base = self._residual.augment(observation)
        check_observation(obs, self._shapes, f"SB3Policy({self.path or 'model'})")
        if self._dict_obs:  # a MultiInputPolicy (e.g. SAC + HER): the Dict as it is
            model_obs = {k: np.asarray(obs[k], dtype=np.float32) for k in self._shapes}
        else:
            model_obs = flatten_dict_obs(obs, self._shapes).astype(np.float32)
        agent, _ = self.model.predict(model_obs, deterministic=deterministic)
        if self._residual is not None:
            action = self._residual.env_action(agent, base)
        else:
            action = self._to_env(np.asarray(agent, dtype=np.float32))
        action = np.asarray(action, dtype=np.float32)
        return action if is_batch(obs, self._shapes) else action.reshape(-1)

    def _predict(self, observation, deterministic: bool) -> np.ndarray:
        return self._act(observation, deterministic)

    def _predict_batch(self, observation, deterministic: bool) -> np.ndarray:
        return self._act(observation, deterministic)  # SB3's model takes the batch at once

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """SB3 protocol on one raw env observation or a batch (:class:`Policy`: a true
        ``episode_start`` restarts the intent features' belief, one per row of a
        batch). Without a sidecar the model acts on its own spaces, as SB3's
        ``predict``.

        Returns:
            ``(action, state)``: (7,) or (B, 7) float32 actions in env units, ``state``
            unchanged (no recurrent model loads).
        """
        if self.spec is not None:
            require_keys(observation, self._raw_keys, f"SB3Policy({self.path or 'model'})")
            return super().predict(observation, state, episode_start, deterministic)
        if isinstance(observation, dict) and not isinstance(
            self.model.observation_space, spaces.Dict
        ):
            where = "this model" if self.path is None else str(self.path)
            raise ValueError(
                f"{where} acts on flat observations, not on the env's Dict ones: its "
                "sidecar (.json, which says how to flatten them) is missing"
            )
        return self.model.predict(observation, state, episode_start, deterministic)


def load_policy(
    path: str | Path, device: str = "cpu", trusted: bool = False
) -> MLPPolicy | SB3Policy:
    """Load a trained assistant (see the module docstring) as an SB3-``predict`` policy.

    Args:
        path: ``.pt`` imitation checkpoint, SB3 ``.zip``, or a shipped name.
        device: torch device for SB3 models.
        trusted: SB3 archives only: load with SB3's own unpickling ``load``
            (:meth:`SB3Policy.load`); ``.pt`` files never unpickle.

    Raises:
        FileNotFoundError: no such file, nor a shipped checkpoint of that name.
        ValueError: the file cannot be loaded (the message names it and the problem).
    """
    if str(path) in _BY_NAME:
        path = shipped_checkpoint(str(path))
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(
            f"no policy file at {path}, nor a shipped checkpoint of that name "
            f"(shipped: {', '.join(sorted(_BY_NAME))})"
        )
    if path.suffix == ".pt":
        from policies.learning.assist_net import is_assist_checkpoint, load_assist_policy

        if is_assist_checkpoint(path):  # a twist-space assistance, tracked by the NMPC
            return load_assist_policy(path)
        policy = MLPPolicy.load(path)
        if "intent" in policy.meta:  # reads the goal belief: runs the predictor itself
            from policies.learning.intent_obs import IntentPolicy

            return IntentPolicy(policy)
        return policy
    if path.suffix == ".zip":
        return SB3Policy.load(path, device=device, trusted=trusted)
    raise ValueError(f"{path}: unknown policy file type {path.suffix!r} (expected .pt or .zip)")


__all__ = [
    "CHECKPOINT_DIR",
    "OTHER_CHECKPOINTS",
    "SHIPPED_CHECKPOINTS",
    "SB3Policy",
    "load_policy",
    "shipped_checkpoint",
]
