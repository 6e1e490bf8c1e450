"""Intent inference: which candidate goal the user is driving to, from the user's twists.

Maximum-entropy Bayesian goal prediction (Dragan & Srinivasa 2013; Javdani et al.
2018), with costs in seconds at joystick speed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jaco_env.kinematics import quat_angle, rotation_error
from jaco_env.users.joystick import JoystickConfig

__all__ = ["BeliefDriver", "GoalPredictor", "PredictorConfig", "belief_margin"]

_JOY = JoystickConfig()


def belief_margin(belief) -> float:
    """How far the most likely goal leads the second, ``p1 - p2`` (1 with one goal)."""
    p = np.sort(np.asarray(belief, dtype=float))
    return 1.0 if p.size < 2 else float(p[-1] - p[-2])


@dataclass(frozen=True)
class PredictorConfig:
    """Settings of the maximum-entropy goal predictor."""

    linear_speed_mps: float = _JOY.max_linear_speed_mps
    """Speed that turns distance into time in the cost-to-go (m/s; joystick full scale)."""
    angular_speed_radps: float = _JOY.max_angular_speed_rps
    """Angular speed that turns angle into time in the cost-to-go (rad/s)."""
    rationality_per_s: float = 30.0
    """Inverse temperature beta of the Boltzmann user model (1/s): the log-belief of
    goal g falls by ``beta (Q_g - V_g)``, with costs in seconds."""
    max_belief: float = 0.99
    """Largest belief any goal may hold (Javdani et al. 2018), so the belief recovers
    when the user changes its mind."""
    max_step_evidence: float = 3.0
    """Largest change of log-odds between two goals from one step (robustness to
    accidental inputs)."""


class GoalPredictor:
    """Bayesian, maximum-entropy goal prediction.

    Each step with user twist ``u``: ``log b(g) <- log b(g) - beta (Q_g(x, u) -
    V_g(x))``, normalise, clip the largest belief at ``max_belief``. The cost of a
    step is its duration, so ``V_g(x)`` is the time to go to goal ``g`` at joystick
    speed (translation plus rotation, done one mode at a time by the user) and
    ``Q_g(x, u) = dt + V_g(x + u dt)``. An idle stick gives ``Q - V = dt`` for every
    goal: no evidence, the belief stays where it is.

    Args:
        config: predictor settings.
        seed: seed of the tie-breaking order among equally likely goals.
    """

    def __init__(self, config: PredictorConfig | None = None, seed: int | None = 0):
        self.config = config or PredictorConfig()
        self._rng = np.random.default_rng(seed)
        self._log_b = np.zeros(1)
        self._tie_rank = np.zeros(1)

    def reset(self, n_goals: int, seed: int | None = None, prior: np.ndarray | None = None) -> None:
        """Start an episode with ``n_goals`` candidates and a uniform (or given) prior.

        Args:
            n_goals: number of candidate goals.
            seed: reseed the tie-breaking generator (None: continue its stream).
            prior: prior belief (n_goals,), positive; uniform if None.
        """
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        if prior is None:
            prior = np.full(n_goals, 1.0 / n_goals)
        prior = np.asarray(prior, dtype=float)
        if prior.shape != (n_goals,) or np.any(prior <= 0):
            raise ValueError(f"prior must be {n_goals} positive numbers, got {prior}")
        self._log_b = np.log(prior / prior.sum())
        self._tie_rank = self._rng.permutation(n_goals).astype(float)

    @property
    def n_goals(self) -> int:
        """Number of candidate goals of the episode."""
        return self._log_b.size

    @property
    def belief(self) -> np.ndarray:
        """Current belief over the goals (n,), sums to 1."""
        return np.exp(self._log_b)

    @property
    def predicted_goal(self) -> int:
        """Index of the most likely goal; ties broken by a seeded order."""
        b = self.belief
        top = np.flatnonzero(b >= b.max() - 1e-12)
        return int(top[np.argmin(self._tie_rank[top])])

    def cost_to_go(self, ee_pos: np.ndarray, ee_quat: np.ndarray, goals: np.ndarray):
        """``V_g`` (n,), s: translation time plus rotation time to each goal."""
        cfg = self.config
        goals = np.asarray(goals, dtype=float).reshape(-1, 7)
        dist = np.linalg.norm(goals[:, :3] - ee_pos, axis=1)
        ang = quat_angle(goals[:, 3:7], np.broadcast_to(ee_quat, (len(goals), 4)))
        return dist / cfg.linear_speed_mps + ang / cfg.angular_speed_radps

    def advantages(self, ee_pos, ee_quat, twist, goals, dt_s: float) -> np.ndarray:
        """``Q_g(x, u) - V_g(x)`` (n,), s, of the user twist ``u`` for every goal."""
        cfg = self.config
        goals = np.asarray(goals, dtype=float).reshape(-1, 7)
        twist = np.asarray(twist, dtype=float)
        e_pos = goals[:, :3] - ee_pos
        d_now = np.linalg.norm(e_pos, axis=1)
        d_next = np.linalg.norm(e_pos - twist[:3] * dt_s, axis=1)
        e_rot = np.array([rotation_error(g[3:7], ee_quat) for g in goals])  # n is small
        a_now = np.linalg.norm(e_rot, axis=1)
        a_next = np.linalg.norm(e_rot - twist[3:6] * dt_s, axis=1)
        dv = (d_next - d_now) / cfg.linear_speed_mps + (a_next - a_now) / cfg.angular_speed_radps
        return dt_s + dv

    def update(self, ee_pos, ee_quat, twist, goals, dt_s: float) -> np.ndarray:
        """Bayesian update with one user twist; returns the new belief (n,)."""
        cfg = self.config
        goals = np.asarray(goals, dtype=float).reshape(-1, 7)
        if len(goals) != self.n_goals:
            raise ValueError(f"predictor was reset for {self.n_goals} goals, got {len(goals)}")
        if not np.any(twist):
            return self.belief
        evidence = -cfg.rationality_per_s * self.advantages(ee_pos, ee_quat, twist, goals, dt_s)
        evidence -= evidence.max()
        evidence = np.maximum(evidence, -cfg.max_step_evidence)
        log_b = self._log_b + evidence
        log_b -= np.logaddexp.reduce(log_b)
        self._log_b = self._clip(log_b)
        return self.belief

    def _clip(self, log_b: np.ndarray) -> np.ndarray:
        """Cap the largest belief at ``max_belief``, rescaling the others."""
        cap = self.config.max_belief
        b = np.exp(log_b)
        k = int(np.argmax(b))
        if b[k] <= cap or b.size == 1:
            return log_b
        rest = np.delete(b, k)
        rest = rest / rest.sum() if rest.sum() > 0 else np.full(rest.size, 1.0 / rest.size)
        out = np.insert(rest * (1.0 - cap), k, cap)
        return np.log(np.maximum(out, 1e-300))


class BeliefDriver:
    """The one driver of a :class:`GoalPredictor` over an episode's steps, shared by
    the arbitration (:class:`policies.blending.SharedAutonomyPolicy`), DAgger with
    intent (:class:`policies.learning.intent_obs.BeliefFeatures`) and the residual
    agent's features (:class:`policies.learning.intent_features.IntentFeatures`).

    :meth:`update` takes a step's EE pose, user twist and candidates; it restarts the
    predictor (uniform belief over the candidates, its tie-breaking generator reseeded
    with ``seed``, so an episode does not depend on the ones before it) on the first
    step after :meth:`start`; another number of candidates within an episode is an
    error (a belief over other goals would go on silently).

    Args:
        predictor: the predictor it drives (a default one if None).
        dt_s: control period of the belief update (s; the env's ``control_dt``).
        seed: the seed of every restart.
    """

    def __init__(self, predictor: GoalPredictor | None = None, dt_s: float = 0.05, seed: int = 0):
        self.predictor = predictor or GoalPredictor()
        self.dt_s = float(dt_s)
        self.seed = int(seed)
        self._started = False

    def start(self) -> None:
        """A new episode: the next :meth:`update` restarts the predictor."""
        self._started = False

    def restart(self, n_goals: int) -> None:
        """Restart the predictor now over ``n_goals`` candidates (uniform belief)."""
        self.predictor.reset(int(n_goals), seed=self.seed)
        self._started = True

    def update(self, ee_pos, ee_quat, twist, goals: np.ndarray) -> np.ndarray:
        """The belief (n,) after this step's user ``twist`` at the EE pose, over the
        candidate poses ``goals`` (n, 7)."""
        if not self._started:
            self.restart(len(goals))
        elif len(goals) != self.predictor.n_goals:
            raise ValueError(
                f"candidate_goals changed from {self.predictor.n_goals} to {len(goals)} "
                "candidates mid-episode: start a new episode (episode_start=True, or "
                "reset()) when the candidates change"
            )
        return self.predictor.update(ee_pos, ee_quat, twist, goals, self.dt_s)

    @property
    def belief(self) -> np.ndarray:
        """The current belief (n,)."""
        return self.predictor.belief

    @property
    def predicted_goal(self) -> int:
        """The most likely candidate (ties broken by the seeded order)."""
        return self.predictor.predicted_goal
