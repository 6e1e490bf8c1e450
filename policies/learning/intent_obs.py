"""The goal predictor's belief as observation entries, for learners on the hidden-goal
shared-autonomy env (``JacoSharedAutonomy-v0``).

A stateless learner that sees the candidates and the user's current command must
guess the goal from one command; the arbitration's :class:`policies.assist.intent.GoalPredictor`
integrates every command of the episode. Three pieces share one feature map:

- :class:`BeliefFeatures` runs a ``GoalPredictor`` on a stream of raw observations
  (one Bayesian update with the user's twist per observation, as
  :class:`policies.blending.SharedAutonomyPolicy` does) and returns the observation
  with the entries of :data:`INTENT_KEYS` added:

  - ``goal_belief`` (n,): the belief over the candidates (``candidate_goals`` order);
  - ``intent_goal_error`` (6,): position error (m) and quaternion error (the MLP's
    ``goal_features`` convention) to the most likely goal;
  - ``intent_goal_error_fine`` (6,): the same squashed, ``tanh(e / scale)``;
  - ``belief_goal_error`` (6,): the belief-weighted mean of every candidate's errors.

- :class:`IntentObservation`, a Gymnasium ``ObservationWrapper`` that applies it to an
  env (reset with the episode's candidates): training collects and evaluates on it.
- :class:`IntentPolicy`, the deployed learner: an :class:`policies.learning.mlp.MLPPolicy`
  trained on the wrapped observations, acting on the raw env observation with SB3's
  ``predict``; it keeps the predictor and resets it on ``episode_start``, on its first
  call and when the candidates change (their number, or one moving more than
  :data:`CANDIDATE_JUMP_M`). :func:`policies.learning.learned.load_policy` returns one for a
  checkpoint whose ``meta`` has an ``"intent"`` entry (:meth:`BeliefFeatures.meta`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from jaco_env.robot import STATE_LAYOUT
from jaco_env.users.joystick import COMMAND_LAYOUT
from policies.assist.intent import BeliefDriver, GoalPredictor, PredictorConfig
from policies.core.observation import finite_entry
from policies.core.policy import Policy
from policies.learning.obs_features import goal_features

#: Observation entries :class:`BeliefFeatures` adds.
INTENT_KEYS = ("goal_belief", "intent_goal_error", "intent_goal_error_fine", "belief_goal_error")
#: Default squashing scales of ``intent_goal_error_fine``: position m, quaternion error
#: (those of the DAgger reach learner's fine features).
FINE_SCALES = (0.02, 0.05)
#: A candidate moving more than this between two calls (m) means a new scene: the
#: policy resets its belief (perceived goals jitter by millimetres, not decimetres).
CANDIDATE_JUMP_M = 0.1

_EE_POS = STATE_LAYOUT["ee_pos"]
_EE_QUAT = STATE_LAYOUT["ee_quat"]
_TWIST = COMMAND_LAYOUT["twist"]


class BeliefFeatures:
    """A goal predictor over a stream of raw observations, and the features of its
    belief (module docstring).

    Args:
        predictor: predictor settings (default: the arbitration's defaults).
        dt_s: control period of the belief update (s; the env's ``control_dt``).
        seed: the predictor's tie-breaking generator is reseeded with it at every
            reset, so an episode does not depend on the ones before it.
        fine_scales: ``(position m, quaternion error)`` of ``intent_goal_error_fine``.
    """

    def __init__(
        self,
        predictor: PredictorConfig | None = None,
        dt_s: float = 0.05,
        seed: int = 0,
        fine_scales: tuple[float, float] = FINE_SCALES,
    ):
        self.config = predictor or PredictorConfig()
        self.predictor = GoalPredictor(self.config, seed=seed)
        self.driver = BeliefDriver(self.predictor, dt_s, seed)
        """The goal predictor over the stream (the one driver of the package)."""
        self.dt_s = float(dt_s)
        self.seed = int(seed)
        self.fine_scales = (float(fine_scales[0]), float(fine_scales[1]))
        self._goals: np.ndarray | None = None

    def reset(self, n_goals: int) -> None:
        """Start an episode with ``n_goals`` candidates (uniform belief)."""
        self.driver.restart(n_goals)
        self._goals = None

    @property
    def belief(self) -> np.ndarray:
        """The current belief (n,)."""
        return self.predictor.belief

    def candidates_changed(self, observation: Mapping[str, np.ndarray]) -> bool:
        """Whether the candidates of ``observation`` are not those of the previous call
        (another number of them, or one moved by more than :data:`CANDIDATE_JUMP_M`)."""
        goals = np.asarray(observation["candidate_goals"], dtype=float).reshape(-1, 7)
        if self._goals is None:
            return False
        if goals.shape != self._goals.shape:
            return True
        return bool(
            np.max(np.linalg.norm(goals[:, :3] - self._goals[:, :3], axis=1)) > CANDIDATE_JUMP_M
        )

    def step(self, observation: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Update the belief with the observation's user twist; return the observation
        (a new dict, the same arrays) with the :data:`INTENT_KEYS` entries added."""
        state = np.asarray(observation["observation"], dtype=np.float64)
        goals = np.asarray(observation["candidate_goals"], dtype=np.float64).reshape(-1, 7)
        if len(goals) != self.predictor.n_goals:
            self._goals = None  # another set of candidates (the driver restarts)
        twist = np.asarray(observation["user_command"], dtype=np.float64)[_TWIST]
        belief = self.driver.update(state[_EE_POS], state[_EE_QUAT], twist, goals)
        self._goals = goals.copy()
        return {**observation, **self.features(observation, belief)}

    def features(
        self, observation: Mapping[str, np.ndarray], belief: np.ndarray
    ) -> dict[str, np.ndarray]:
        """The :data:`INTENT_KEYS` entries of one observation under ``belief`` (n,);
        the most likely goal is the predictor's (ties broken by its seeded order)."""
        view = {
            "observation": observation["observation"],
            "candidate_goals": observation["candidate_goals"],
        }
        raw = goal_features(view, False, ("candidate_goals",))
        n = raw.size // 6
        errors = np.concatenate([raw[: 3 * n].reshape(n, 3), raw[3 * n :].reshape(n, 3)], axis=1)
        top = errors[self.predictor.predicted_goal]
        fine = np.concatenate(
            [np.tanh(top[:3] / self.fine_scales[0]), np.tanh(top[3:] / self.fine_scales[1])]
        )
        return {
            "goal_belief": np.asarray(belief, dtype=np.float64).copy(),
            "intent_goal_error": top,
            "intent_goal_error_fine": fine,
            "belief_goal_error": belief @ errors,
        }

    def spaces(self, n_goals: int) -> dict[str, spaces.Box]:
        """Gymnasium spaces of the added entries for ``n_goals`` candidates."""
        big = np.full(6, 10.0)
        return {
            "goal_belief": spaces.Box(0.0, 1.0, (n_goals,), dtype=np.float64),
            "intent_goal_error": spaces.Box(-big, big, dtype=np.float64),
            "intent_goal_error_fine": spaces.Box(-1.0, 1.0, (6,), dtype=np.float64),
            "belief_goal_error": spaces.Box(-big, big, dtype=np.float64),
        }

    def meta(self) -> dict[str, Any]:
        """What rebuilds this feature map (:func:`BeliefFeatures.from_meta`)."""
        return {
            "predictor": asdict(self.config),
            "dt_s": self.dt_s,
            "seed": self.seed,
            "fine_scales": list(self.fine_scales),
            "keys": list(INTENT_KEYS),
        }

    @classmethod
    def from_meta(cls, meta: Mapping[str, Any]) -> BeliefFeatures:
        """The feature map :meth:`meta` describes."""
        return cls(
            PredictorConfig(**meta.get("predictor", {})),
            dt_s=meta.get("dt_s", 0.05),
            seed=meta.get("seed", 0),
            fine_scales=tuple(meta.get("fine_scales", FINE_SCALES)),
        )


class IntentObservation(gym.ObservationWrapper):
    """Adds the goal predictor's belief and its features (:class:`BeliefFeatures`) to a
    shared-autonomy env's Dict observation; the predictor is reset with the episode's
    candidates at every ``reset`` and updated once per observation.

    Args:
        env: a ``JacoSharedAutonomy-v0`` / ``JacoTeleop-v0`` env (Dict observations
            with ``observation``, ``candidate_goals`` and ``user_command``).
        features: the feature map (default: one with the env's control period).
    """

    def __init__(self, env: gym.Env, features: BeliefFeatures | None = None):
        super().__init__(env)
        base = env.observation_space
        for key in ("observation", "candidate_goals", "user_command"):
            if key not in base.spaces:
                raise KeyError(f"IntentObservation needs the observation entry {key!r}")
        dt = getattr(env.unwrapped, "control_dt", 0.05)
        self.features = features or BeliefFeatures(dt_s=dt)
        n_goals = int(np.prod(base["candidate_goals"].shape)) // 7
        self.observation_space = spaces.Dict({**base.spaces, **self.features.spaces(n_goals)})

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        self.features.reset(np.size(obs["candidate_goals"]) // 7)
        return self.observation(obs), info

    def observation(self, observation):
        return self.features.step(observation)


class IntentPolicy(Policy):
    """A learner trained on :class:`IntentObservation` observations, acting on the raw
    env observation: it runs the goal predictor itself (SB3 ``predict``, stateful).

    Args:
        policy: the trained learner (:class:`policies.learning.mlp.MLPPolicy`, or any SB3-style
            policy of the wrapped observations).
        features: its feature map (default: from ``policy.meta["intent"]``).

    Attributes:
        meta: the learner's provenance (``policy.meta``).
    """

    def __init__(self, policy, features: BeliefFeatures | None = None):
        self.policy = policy
        self.meta: dict[str, Any] = getattr(policy, "meta", {}) or {}
        self.features = features or BeliefFeatures.from_meta(self.meta.get("intent", {}))
        self._started = False

    def reset(self) -> None:
        """Forget the episode: the belief restarts on the next observation."""
        self._started = False

    @property
    def belief(self) -> np.ndarray:
        """The current belief over the candidates (n,)."""
        return self.features.belief

    def _predict(self, obs, deterministic):
        """The learner's action on one raw observation, the belief updated first (SB3
        ``predict`` of :class:`policies.core.policy.Policy`: one observation or a batch
        of one; the belief is one episode's)."""
        for key in ("observation", "user_command", "candidate_goals"):
            finite_entry(obs, key)  # before the belief: a NaN would spread through it
        goals = np.asarray(obs["candidate_goals"]).reshape(-1, 7)
        if not self._started or self.features.candidates_changed(obs):
            self.features.reset(len(goals))
            self._started = True
        action, _ = self.policy.predict(self.features.step(obs), None, None, deterministic)
        return np.asarray(action, dtype=np.float32).reshape(-1)


__all__ = [
    "CANDIDATE_JUMP_M",
    "FINE_SCALES",
    "INTENT_KEYS",
    "BeliefFeatures",
    "IntentObservation",
    "IntentPolicy",
]
