"""The Jaco environments in the form stable-baselines3 agents train on: plain or residual.

- Plain: the agent's action in [-1, 1]^7 is rescaled onto the env's action box
  (Gymnasium ``RescaleAction``), the Dict observation flattened
  (``FlattenObservation``).
- Residual (Schaff & Walter 2020, "Residual policy learning for shared autonomy"):
  the user's command, turned into joint velocities by the reference teleoperation
  policy (:class:`policies.teleop.TeleopPolicy`, damped least squares), is the base
  action ``a_h``; the agent adds a bounded correction,
  ``a = clip(a_h + residual_scale * half_range * r, low, high)`` with ``r`` in
  [-1, 1]^7, and sees ``a_h`` (in [-1, 1] units) as the extra observation entry
  ``base_action``. An optional penalty ``residual_penalty * mean(r^2)`` per step
  keeps the correction small unless it pays (reported as ``info["reward_residual"]``).

:class:`ResidualAction` and :func:`plain_action_map` are the action maps themselves,
shared by the wrappers and by the loader of trained agents
(:mod:`policies.learned`), which replays them on raw env observations. The sidecar
JSON (:func:`sb3_spec`, :func:`write_sidecar`) beside a saved ``model.zip`` records
which env and which map an agent needs.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.wrappers import FlattenObservation, RescaleAction
from gymnasium.wrappers.utils import rescale_box

import jaco_env  # noqa: F401  (registers the ids for gym.make, also in subprocess workers)
from policies.file_format import read_checked

SB3_SPEC_FORMAT = "jaco-sb3-assistant-v1"
#: Name of the extra observation entry of the residual wrapper.
BASE_ACTION_KEY = "base_action"
#: Sidecar entries the loader needs to replay the wrappers.
_SIDECAR_KEYS = ("algo", "wrapper", "residual_scale", "obs_shapes", "action_low", "action_high")


def _unit_box(n: int) -> spaces.Box:
    return spaces.Box(-1.0, 1.0, shape=(n,), dtype=np.float32)


def plain_action_map(low: np.ndarray, high: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """[-1, 1] -> ``[low, high]``, the map of Gymnasium's ``RescaleAction``."""
    box = spaces.Box(np.asarray(low, np.float32), np.asarray(high, np.float32), dtype=np.float32)
    _, _, to_env = rescale_box(box, np.float32(-1.0), np.float32(1.0))
    return to_env


class ResidualAction:
    """Base action from the user's command plus a bounded agent correction.

    Args:
        low: env action lower bounds (7,).
        high: env action upper bounds (7,).
        residual_scale: largest correction, as a fraction of the half range.
        base_policy: SB3-``predict`` policy giving the base action from the raw
            observation; :class:`policies.teleop.TeleopPolicy` if None.
    """

    def __init__(self, low, high, residual_scale: float = 0.5, base_policy=None):
        if base_policy is None:
            from policies.teleop import TeleopPolicy

            base_policy = TeleopPolicy()
        self.low = np.asarray(low, dtype=np.float64)
        self.high = np.asarray(high, dtype=np.float64)
        self.mid = 0.5 * (self.high + self.low)
        self.half = 0.5 * (self.high - self.low)
        self.residual_scale = float(residual_scale)
        self.base_policy = base_policy

    def augment(self, obs: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """The observation with ``base_action`` (unit scale) added, and the base action
        in env units; works on one observation or a batch."""
        base, _ = self.base_policy.predict(obs, deterministic=True)
        base = np.asarray(base, dtype=np.float64)
        unit = np.clip((base - self.mid) / self.half, -1.0, 1.0).astype(np.float32)
        return {**obs, BASE_ACTION_KEY: unit}, base

    def env_action(self, correction: np.ndarray, base: np.ndarray) -> np.ndarray:
        """``clip(base + residual_scale * half_range * correction)`` in env units."""
        r = np.clip(np.asarray(correction, dtype=np.float64), -1.0, 1.0)
        return np.clip(base + self.residual_scale * self.half * r, self.low, self.high)


class ResidualAssistWrapper(gym.Wrapper):
    """Residual shared-autonomy agent: the action is a correction of the user's command
    (see the module docstring).

    Args:
        env: an env with Dict observations holding ``observation`` and
            ``user_command`` (``JacoTeleop-v0``, ``JacoSharedAutonomy-v0``).
        residual_scale: largest correction, fraction of the action half range.
        residual_penalty: reward penalty per step on ``mean(correction^2)``.
        base_policy: base policy (default :class:`policies.teleop.TeleopPolicy`).
    """

    def __init__(
        self,
        env: gym.Env,
        residual_scale: float = 0.5,
        residual_penalty: float = 0.0,
        base_policy=None,
    ):
        super().__init__(env)
        box = env.action_space
        self.residual = ResidualAction(box.low, box.high, residual_scale, base_policy)
        self.residual_penalty = float(residual_penalty)
        self.action_space = _unit_box(box.shape[0])
        self.observation_space = spaces.Dict(
            {**env.observation_space.spaces, BASE_ACTION_KEY: _unit_box(box.shape[0])}
        )
        self._base = np.zeros(box.shape[0])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        obs, self._base = self.residual.augment(obs)
        return obs, info

    def step(self, action):
        r = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        obs, reward, terminated, truncated, info = self.env.step(
            self.residual.env_action(r, self._base)
        )
        penalty = -self.residual_penalty * float(np.mean(r * r))
        info["reward_residual"] = penalty
        obs, self._base = self.residual.augment(obs)
        return obs, float(reward) + penalty, terminated, truncated, info


def make_sb3_env(
    env_id: str,
    env_kwargs: dict[str, Any] | None = None,
    residual: bool = False,
    residual_scale: float = 0.5,
    residual_penalty: float = 0.0,
) -> gym.Env:
    """``gym.make(env_id)`` with the plain or residual action map and a flattened
    observation, ready for ``MlpPolicy`` agents (picklable for ``SubprocVecEnv``
    through ``functools.partial``)."""
    env = gym.make(env_id, **(env_kwargs or {}))
    if residual:
        env = ResidualAssistWrapper(env, residual_scale, residual_penalty)
    else:
        env = RescaleAction(env, -1.0, 1.0)
    return FlattenObservation(env)


def sb3_spec(
    env: gym.Env,
    algo: str,
    env_id: str,
    env_kwargs: dict[str, Any] | None = None,
    residual: bool = False,
    residual_scale: float = 0.5,
    residual_penalty: float = 0.0,
    **extra: Any,
) -> dict[str, Any]:
    """Sidecar content for an agent trained on ``env`` (a :func:`make_sb3_env` env):
    what :func:`policies.learned.load_policy` needs to replay the wrappers.

    ``obs_shapes`` is the Dict observation's key order before flattening (that of
    ``FlattenObservation``); ``action_low``/``action_high`` the raw env's box.
    """
    flat = env
    while not isinstance(flat, FlattenObservation):
        flat = flat.env
    dict_space = flat.env.observation_space
    raw_box = env.unwrapped.action_space
    return {
        "format": SB3_SPEC_FORMAT,
        "algo": algo,
        "env_id": env_id,
        "env_kwargs": dict(env_kwargs or {}),
        "wrapper": "residual" if residual else "plain",
        "residual_scale": float(residual_scale),
        "residual_penalty": float(residual_penalty),
        "base_policy": "policies.teleop.TeleopPolicy" if residual else None,
        "obs_shapes": {k: list(s.shape) for k, s in dict_space.spaces.items()},
        "action_low": raw_box.low.tolist(),
        "action_high": raw_box.high.tolist(),
        **extra,
    }


def sidecar_path(model_path: str | Path) -> Path:
    """``model.zip`` -> ``model.json``."""
    return Path(model_path).with_suffix(".json")


def write_sidecar(model_path: str | Path, spec: dict[str, Any]) -> Path:
    """Write ``spec`` as JSON beside ``model_path``; returns the sidecar's path."""
    path = sidecar_path(model_path)
    path.write_text(json.dumps(spec, indent=2) + "\n")
    return path


def read_sidecar(model_path: str | Path) -> dict[str, Any] | None:
    """The sidecar of ``model_path``, or None if there is none.

    Raises:
        ValueError: the sidecar is not JSON, has another format or lacks an entry
            the loader needs; the message names the file.
    """
    path = sidecar_path(model_path)
    if not path.exists():
        return None
    return read_checked(
        path,
        "sidecar",
        SB3_SPEC_FORMAT,
        _SIDECAR_KEYS,
        read=lambda p: json.loads(p.read_text()),
        problem=lambda exc: f"not valid JSON ({exc})",
    )


__all__ = [
    "BASE_ACTION_KEY",
    "SB3_SPEC_FORMAT",
    "ResidualAction",
    "ResidualAssistWrapper",
    "make_sb3_env",
    "plain_action_map",
    "read_sidecar",
    "sb3_spec",
    "sidecar_path",
    "write_sidecar",
]
