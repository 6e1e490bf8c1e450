"""Experts for imitation: :class:`StatelessExpert` makes an NMPC's label a function of
the observation alone, :class:`JointPController` is a cheap expert for tests."""

from __future__ import annotations

import numpy as np

from jaco_env.robot import STATE_LAYOUT


class StatelessExpert:
    """An expert restarted before every call, so that its action depends on the
    observation alone.

    A warm-started NMPC labels a state from its own previous solution; under DAgger
    the learner's states leave that solution behind and the labels stop matching
    them. Restarted from the measured state at every call (with
    ``NMPCConfig(cold_start_iterations=1)``), the NMPC gives labels an MLP can fit.

    The soft restart (``NMPCExpert.forget_warm_start``) forgets the RTI guess and the
    hold pose, takes the measured joint velocities as the last command (the one the
    joint-acceleration limit refers to; a full ``reset()`` zeroes it, which caps
    every label near standstill) and keeps the QP solver, so it is faster than
    ``reset()`` and gives the same labels without the acceleration limit. An expert
    without ``forget_warm_start`` gets ``reset()``.

    Args:
        expert: SB3-``predict`` policy with a ``reset()`` method.
        soft_reset: use the expert's ``forget_warm_start`` where it has one.
    """

    def __init__(self, expert, soft_reset: bool = True):
        self.expert = expert
        self.soft_reset = bool(soft_reset) and hasattr(expert, "forget_warm_start")

    def _restart(self, robot: np.ndarray | None) -> None:
        if not self.soft_reset:
            self.expert.reset()
            return
        self.expert.forget_warm_start(None if robot is None else robot[STATE_LAYOUT["qvel"]])

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """The expert's action after a restart (one observation or a batch)."""
        robot = observation.get("observation") if isinstance(observation, dict) else None
        if robot is not None and np.ndim(robot) > 1:
            out = [
                self.predict({k: v[i] for k, v in observation.items()})[0]
                for i in range(np.shape(robot)[0])
            ]
            return np.stack(out).astype(np.float32), state
        self._restart(None if robot is None else np.asarray(robot, dtype=np.float64))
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


__all__ = ["JointPController", "StatelessExpert"]
