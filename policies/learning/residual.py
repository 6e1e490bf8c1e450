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
- Intent-aware residual (``intent=``, :class:`IntentFeatures`, in
  :mod:`policies.learning.intent_features`): the agent also sees a
  goal predictor's belief, the candidates' goal errors and ``assist``, joint
  velocities toward the most likely candidate; optionally an 8th action entry, a
  gain on ``assist``. The features are stateful (the belief) and are recomputed from
  raw observations by the loader; ``episode_start`` resets them. Training-time reward
  options: whole-step progress (potential-based) and the correction's own progress
  toward the true goal (``benchmarks/train_residual.py``).

:class:`ResidualAction` and :func:`plain_action_map` are the action maps themselves,
shared by the wrappers and by the loader of trained agents
(:mod:`policies.learning.learned`), which replays them on raw env observations. The sidecar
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
from policies.learning.file_format import read_checked
from policies.learning.intent_features import INTENT_DEFAULTS, INTENT_KEYS, IntentFeatures, unit_box

SB3_SPEC_FORMAT = "jaco-sb3-assistant-v1"
#: Name of the extra observation entry of the residual wrapper.
BASE_ACTION_KEY = "base_action"
#: Sidecar entries the loader needs to replay the wrappers.
_SIDECAR_KEYS = ("algo", "wrapper", "residual_scale", "obs_shapes", "action_low", "action_high")


class _PlainActionMap:
    """Gymnasium's ``RescaleAction`` map [-1, 1] -> ``[low, high]``, picklable (the
    closure ``rescale_box`` returns is rebuilt after unpickling)."""

    def __init__(self, low: np.ndarray, high: np.ndarray):
        self.low, self.high = np.asarray(low, np.float32), np.asarray(high, np.float32)
        self._map = None

    def __call__(self, action: np.ndarray) -> np.ndarray:
        if self._map is None:
            box = spaces.Box(self.low, self.high, dtype=np.float32)
            self._map = rescale_box(box, np.float32(-1.0), np.float32(1.0))[2]
        return self._map(action)

    def __getstate__(self) -> dict:
        return {"low": self.low, "high": self.high, "_map": None}


def plain_action_map(low: np.ndarray, high: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """[-1, 1] -> ``[low, high]``, the map of Gymnasium's ``RescaleAction``."""
    return _PlainActionMap(low, high)


class ResidualAction:
    """Base action from the user's command plus a bounded agent correction.

    Args:
        low: env action lower bounds (7,).
        high: env action upper bounds (7,).
        residual_scale: largest correction, as a fraction of the half range.
        base_policy: SB3-``predict`` policy giving the base action from the raw
            observation; :class:`policies.teleop.TeleopPolicy` if None.
        intent: settings of :class:`IntentFeatures` to add its entries to the
            observation (None: none, the plain residual).
    """

    def __init__(
        self, low, high, residual_scale: float = 0.5, base_policy=None, intent: dict | None = None
    ):
        if base_policy is None:
            from policies.core.dls import TeleopPolicy

            base_policy = TeleopPolicy()
        self.low = np.asarray(low, dtype=np.float64)
        self.high = np.asarray(high, dtype=np.float64)
        self.mid = 0.5 * (self.high + self.low)
        self.half = 0.5 * (self.high - self.low)
        self.residual_scale = float(residual_scale)
        self.base_policy = base_policy
        self.intent = None if intent is None else IntentFeatures(self.half, residual_scale, intent)
        #: The agent's action has an 8th entry, a gain on ``assist`` added to the
        #: correction (:data:`INTENT_DEFAULTS` ``assist_action``).
        self.assist_action = bool(self.intent is not None and self.intent.config["assist_action"])
        self._assist = np.zeros(7)

    @classmethod
    def from_spec(cls, spec: dict[str, Any]) -> ResidualAction:
        """The map a sidecar (:func:`sb3_spec`) describes."""
        return cls(
            np.array(spec["action_low"]),
            np.array(spec["action_high"]),
            spec["residual_scale"],
            intent=spec.get("intent"),
        )

    def augment(
        self, obs: dict[str, np.ndarray], episode_start=None
    ) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """The observation with ``base_action`` (unit scale) added (and the intent
        entries, if any), and the base action in env units; works on one observation
        or a batch. ``episode_start`` resets the intent features' belief."""
        base, _ = self.base_policy.predict(obs, deterministic=True)
        base = np.asarray(base, dtype=np.float64)
        unit = np.clip((base - self.mid) / self.half, -1.0, 1.0).astype(np.float32)
        extra = {} if self.intent is None else self.intent(obs, episode_start)
        if self.assist_action:
            self._assist = np.asarray(extra["assist"], dtype=np.float64)
        return {**obs, BASE_ACTION_KEY: unit, **extra}, base

    @property
    def action_dim(self) -> int:
        """Size of the agent's action: 7, or 8 with the assist gain."""
        return 8 if self.assist_action else 7

    def env_action(self, correction: np.ndarray, base: np.ndarray) -> np.ndarray:
        """``clip(base + residual_scale * half_range * correction)`` in env units; with
        ``assist_action`` the correction is ``clip(r[:7] + r[7] * assist)`` (``assist``
        of the latest :meth:`augment`)."""
        r = np.clip(np.asarray(correction, dtype=np.float64), -1.0, 1.0)
        if self.assist_action:
            r = np.clip(r[..., :7] + r[..., 7:8] * self._assist, -1.0, 1.0)
        return np.clip(base + self.residual_scale * self.half * r, self.low, self.high)


class AssistRule:
    """The fixed rule a residual agent is measured against (and, with
    ``benchmarks.train_residual --assist-gain-init 1``, starts from): the user's
    command through the reference teleoperation plus the intent features' assist twist
    toward the most likely candidate at full gain, i.e. the residual map with a zero
    correction and an assist gain of 1. SB3 ``predict`` signature; ``episode_start``
    resets the goal predictor's belief.

    Args:
        env_id, env_kwargs: the env whose action box the map uses.
        residual_scale: the map's largest correction (fraction of the half range).
        intent: :class:`IntentFeatures` settings (default :data:`INTENT_DEFAULTS`).
    """

    def __init__(
        self,
        env_id: str = "JacoSharedAutonomy-v0",
        env_kwargs: dict[str, Any] | None = None,
        residual_scale: float = 0.25,
        intent: dict | None = None,
    ):
        env = gym.make(env_id, **(env_kwargs or {}))
        box = env.action_space
        env.close()
        settings = {**INTENT_DEFAULTS, **(intent or {}), "assist_action": True}
        self.map = ResidualAction(box.low, box.high, residual_scale, intent=settings)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        _, base = self.map.augment(observation, episode_start)
        rule = np.zeros((*base.shape[:-1], 8))
        rule[..., 7] = 1.0
        return self.map.env_action(rule, base).astype(np.float32), state

    def __repr__(self) -> str:
        return "AssistRule()"


class ResidualAssistWrapper(gym.Wrapper):
    """Residual shared-autonomy agent: the action is a correction of the user's command
    (see the module docstring).

    Args:
        env: an env with Dict observations holding ``observation`` and
            ``user_command`` (``JacoTeleop-v0``, ``JacoSharedAutonomy-v0``).
        residual_scale: largest correction, fraction of the action half range.
        residual_penalty: reward penalty per step on ``mean(correction^2)``.
        base_policy: base policy (default :class:`policies.teleop.TeleopPolicy`).
        intent: settings of :class:`IntentFeatures` (None: no intent entries); needs
            ``candidate_goals`` in the observation.
        progress_weight: training-time shaping ``progress_weight * (V(s) - V(s'))``,
            with ``V`` the true goal's time to go at joystick speed (s, from
            ``info``'s errors; potential-based, so it keeps the optimal policy),
            reported as ``info["reward_progress"]``; 0: none.
        correction_weight: training-time reward for the correction's own part of the
            progress: ``correction_weight * dt * grad(-V) . (J dq)``, with ``dq`` the
            joint velocities the correction added to the base action (after the clip)
            and ``V`` as above, toward the true goal (``info["true_goal_pose"]``);
            unlike the whole step's progress it does not carry the user's own motion,
            so it tells the correction's effect apart from the user's noise. Reported
            as ``info["reward_correction"]``; 0: none.
    """

    def __init__(
        self,
        env: gym.Env,
        residual_scale: float = 0.5,
        residual_penalty: float = 0.0,
        base_policy=None,
        intent: dict | None = None,
        progress_weight: float = 0.0,
        correction_weight: float = 0.0,
    ):
        super().__init__(env)
        box = env.action_space
        self.residual = ResidualAction(box.low, box.high, residual_scale, base_policy, intent)
        self.residual_penalty = float(residual_penalty)
        self.progress_weight = float(progress_weight)
        self.correction_weight = float(correction_weight)
        self.action_space = unit_box(self.residual.action_dim)
        extra = {}
        if self.residual.intent is not None:
            n_goals = env.observation_space["candidate_goals"].shape[0] // 7
            extra = self.residual.intent.spaces(n_goals)
        self.observation_space = spaces.Dict(
            {**env.observation_space.spaces, BASE_ACTION_KEY: unit_box(box.shape[0]), **extra}
        )
        self._base = np.zeros(box.shape[0])
        self._to_go = 0.0
        self._qpos = np.zeros(6)
        self._goal = None

    def _time_to_go(self, info: dict) -> float:
        from jaco_env.users.joystick import JoystickConfig

        cfg = JoystickConfig()
        pos = float(info.get("position_error_m", 0.0))
        ori = float(info.get("orientation_error_rad", 0.0))
        return pos / cfg.max_linear_speed_mps + ori / cfg.max_angular_speed_rps

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._remember(obs, info)
        obs, self._base = self.residual.augment(obs, episode_start=True)
        self._to_go = self._time_to_go(info)
        return obs, info

    def _remember(self, obs: dict, info: dict) -> None:
        """What the correction reward of the next step needs: the EE pose, the joint
        angles and the true goal."""
        if self.correction_weight:
            from jaco_env.robot import STATE_LAYOUT

            state = np.asarray(obs["observation"], dtype=np.float64)
            self._qpos = state[STATE_LAYOUT["qpos"]].copy()
            self._ee = state[STATE_LAYOUT["ee_pos"]].copy(), state[STATE_LAYOUT["ee_quat"]].copy()
            self._goal = np.asarray(info["true_goal_pose"], dtype=np.float64)

    def _correction_progress(self, added: np.ndarray) -> float:
        """Rate (s of time to go per s) at which the added joint velocities ``added``
        (6,) bring the EE toward the true goal, to first order."""
        from jaco_env.kinematics import jacobian, rotation_error
        from jaco_env.users.joystick import JoystickConfig

        cfg = JoystickConfig()
        twist = jacobian(self._qpos) @ added
        e_pos = self._goal[:3] - self._ee[0]
        e_rot = rotation_error(self._goal[3:7], self._ee[1])
        rate = 0.0
        for err, part, speed in (
            (e_pos, twist[:3], cfg.max_linear_speed_mps),
            (e_rot, twist[3:], cfg.max_angular_speed_rps),
        ):
            n = float(np.linalg.norm(err))
            if n > 1e-9:
                rate += float(err @ part) / (n * speed)
        return rate

    def step(self, action):
        r = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        env_action = self.residual.env_action(r, self._base)
        obs, reward, terminated, truncated, info = self.env.step(env_action)
        penalty = -self.residual_penalty * float(np.mean(r * r))
        info["reward_residual"] = penalty
        progress = 0.0
        if self.progress_weight:
            to_go = self._time_to_go(info)
            progress = self.progress_weight * (self._to_go - to_go)
            self._to_go = to_go
            info["reward_progress"] = progress
        correction = 0.0
        if self.correction_weight:
            added = (env_action - self._base)[:6]
            dt = float(self.env.unwrapped.dt)
            correction = self.correction_weight * dt * self._correction_progress(added)
            info["reward_correction"] = correction
            self._remember(obs, info)
        obs, self._base = self.residual.augment(obs)
        reward = float(reward) + penalty + progress + correction
        return obs, reward, terminated, truncated, info


def make_sb3_env(
    env_id: str,
    env_kwargs: dict[str, Any] | None = None,
    residual: bool = False,
    residual_scale: float = 0.5,
    residual_penalty: float = 0.0,
    intent: dict | None = None,
    progress_weight: float = 0.0,
    correction_weight: float = 0.0,
    safety_filter: bool = False,
) -> gym.Env:
    """``gym.make(env_id)`` with the plain or residual action map and a flattened
    observation, ready for ``MlpPolicy`` agents (picklable for ``SubprocVecEnv``
    through ``functools.partial``); ``intent``, ``progress_weight`` and
    ``correction_weight``: see :class:`ResidualAssistWrapper` (residual only);
    ``safety_filter``: every action the env applies passes
    :class:`policies.safety.SafetyFilterWrapper` first (right on the env, inside the
    action maps, so the agent learns what the filter lets through)."""
    env = gym.make(env_id, **(env_kwargs or {}))
    if safety_filter:
        from policies.safety import SafetyFilterWrapper

        env = SafetyFilterWrapper(env)
    if residual:
        env = ResidualAssistWrapper(
            env,
            residual_scale,
            residual_penalty,
            intent=intent,
            progress_weight=progress_weight,
            correction_weight=correction_weight,
        )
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
    what :func:`policies.learning.learned.load_policy` needs to replay the wrappers (with
    ``intent``, the :class:`IntentFeatures` settings, when the residual has them).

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
        **_intent_entry(env),
        **extra,
    }


def _intent_entry(env: gym.Env) -> dict[str, Any]:
    """``{"intent": settings}`` of the residual wrapper in ``env``, if it has them."""
    while isinstance(env, gym.Wrapper):
        if isinstance(env, ResidualAssistWrapper) and env.residual.intent is not None:
            return {"intent": dict(env.residual.intent.config)}
        env = env.env
    return {}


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
    "INTENT_DEFAULTS",
    "INTENT_KEYS",
    "SB3_SPEC_FORMAT",
    "AssistRule",
    "IntentFeatures",
    "ResidualAction",
    "ResidualAssistWrapper",
    "make_sb3_env",
    "plain_action_map",
    "read_sidecar",
    "sb3_spec",
    "sidecar_path",
    "write_sidecar",
]
