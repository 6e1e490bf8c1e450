"""Goal-inference features of the intent-aware residual agent
(:mod:`policies.learning.residual`): a goal predictor's belief, the candidates' goal
errors and ``assist``, joint velocities toward the most likely candidate, recomputed
from raw observations so that a loaded agent rebuilds them itself."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from jaco_env.kinematics import damped_least_squares, jacobian, rotation_error
from jaco_env.users.core import clip_norm
from policies.assist.intent import BeliefDriver, GoalPredictor, PredictorConfig
from policies.core.dls import scale_to_limits
from policies.core.observation import parse_observation
from policies.core.policy import batch_row
from policies.learning.obs_features import goal_features

#: Extra observation entries of the intent-aware residual (:class:`IntentFeatures`).
INTENT_KEYS = ("belief", "goal_errors", "assist")


def unit_box(n: int) -> spaces.Box:
    """The box [-1, 1]^n (float32)."""
    return spaces.Box(-1.0, 1.0, shape=(n,), dtype=np.float32)


class IntentFeatures:
    """Goal-inference features for a residual agent on a hidden-goal env, recomputed
    from raw observations (so a loaded agent rebuilds them itself).

    Per step, after the belief update of a maximum-entropy goal predictor
    (:class:`policies.assist.intent.GoalPredictor`) with the user's twist:

    - ``belief`` (n,): the predictor's belief over the candidates;
    - ``goal_errors`` (6 n,): per candidate, position and quaternion errors
      (:func:`policies.learning.obs_features.goal_features`) squashed, ``tanh(e / scale)``;
    - ``assist`` (7,): the joint velocities (damped least squares) of a P-controlled
      twist toward the most likely candidate, in correction units (a correction equal
      to ``assist`` adds exactly them, up to the clip at +-1); zero during a home
      request.

    The env obs alone does not say which candidate the user wants; with these a
    correction toward the believed goal is a function the network can learn early.
    The predictor is stateful: reset it with ``episode_start`` (one per batch row).

    Args:
        half: half range of the env's action box (7,).
        residual_scale: the residual's largest correction, fraction of ``half``.
        config: settings (see :data:`INTENT_DEFAULTS`), e.g. from the sidecar.
    """

    def __init__(self, half: np.ndarray, residual_scale: float, config: dict | None = None):
        self.config = {**INTENT_DEFAULTS, **(config or {})}
        unknown = set(self.config) - set(INTENT_DEFAULTS)
        if unknown:
            raise ValueError(f"unknown intent feature settings {sorted(unknown)}")
        self._unit = residual_scale * np.asarray(half, dtype=np.float64)[:6]
        self._predictor_config = PredictorConfig(
            rationality_per_s=float(self.config["rationality_per_s"])
        )
        self._drivers: list[BeliefDriver] = []

    def spaces(self, n_goals: int) -> dict[str, spaces.Box]:
        """Observation spaces of the entries."""
        return {
            "belief": spaces.Box(0.0, 1.0, shape=(n_goals,), dtype=np.float32),
            "goal_errors": unit_box(6 * n_goals),
            "assist": unit_box(7),
        }

    def reset(self, rows: int = 1) -> None:
        """Forget every episode; ``rows`` parallel episodes follow."""
        dt_s = float(self.config["dt_s"])
        self._drivers = [
            BeliefDriver(GoalPredictor(self._predictor_config, seed=0), dt_s, seed=0)
            for _ in range(rows)
        ]

    def __call__(self, obs: dict[str, np.ndarray], episode_start=None) -> dict[str, np.ndarray]:
        """The entries for one observation or a batch (``episode_start``: bool or
        (B,) flags that start a new episode in that row)."""
        state = np.asarray(obs["observation"], dtype=np.float64)
        batch = state.ndim == 2
        rows = state.shape[0] if batch else 1
        if len(self._drivers) != rows:
            self.reset(rows)
        starts = (
            np.zeros(rows, bool)
            if episode_start is None
            else np.broadcast_to(np.asarray(episode_start, bool).reshape(-1), (rows,))
        )
        if not batch:
            return self._one(obs, 0, bool(starts[0]))
        outs = [self._one(batch_row(obs, i), i, bool(starts[i])) for i in range(rows)]
        return {k: np.stack([o[k] for o in outs]) for k in INTENT_KEYS}

    def _one(self, obs: dict[str, np.ndarray], row: int, start: bool) -> dict[str, np.ndarray]:
        cfg = self.config
        parsed = parse_observation(obs)  # the package's one parser (checks every part)
        goals, ee_pos, ee_quat = parsed.goals, parsed.ee_pos, parsed.ee_quat
        state = np.asarray(obs["observation"], dtype=np.float64)
        driver = self._drivers[row]
        if start:
            driver.start()
        belief = driver.update(ee_pos, ee_quat, parsed.twist, goals)
        errors = goal_features(
            {"observation": state, "candidate_goals": goals.ravel()},
            batch=False,
            keys=("candidate_goals",),
            scales=(float(cfg["position_scale_m"]), float(cfg["quat_scale"])),
        )
        assist = np.zeros(7)
        if not parsed.home:
            goal = goals[driver.predicted_goal]
            v = clip_norm(cfg["gain_per_s"] * (goal[:3] - ee_pos), cfg["max_linear_mps"])
            w = clip_norm(
                cfg["gain_per_s"] * rotation_error(goal[3:7], ee_quat), cfg["max_angular_radps"]
            )
            jac = jacobian(parsed.qpos)
            qdot = damped_least_squares(jac, np.r_[v, w], 0.05)
            assist[:6] = np.clip(scale_to_limits(qdot, self._unit) / self._unit, -1.0, 1.0)
        return {
            "belief": belief.astype(np.float32),
            "goal_errors": errors.astype(np.float32),
            "assist": assist.astype(np.float32),
        }


#: Settings of :class:`IntentFeatures`.
INTENT_DEFAULTS: dict[str, float | bool] = {
    "assist_action": False,
    "dt_s": 0.05,
    "rationality_per_s": 30.0,
    "position_scale_m": 0.1,
    "quat_scale": 0.25,
    "gain_per_s": 2.0,
    "max_linear_mps": 0.2,
    "max_angular_radps": 0.4,
}


__all__ = ["INTENT_DEFAULTS", "INTENT_KEYS", "IntentFeatures", "unit_box"]
