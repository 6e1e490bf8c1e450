"""Experts for imitation: :class:`StatelessExpert` makes an NMPC's label a function of
the observation alone, :class:`JointPController` is a cheap expert for tests."""

from __future__ import annotations

import numpy as np

from jaco_env.robot import STATE_LAYOUT
from policies.core.policy import Policy


class StatelessExpert(Policy):
    """An expert restarted before every call, so that its action depends on the
    observation alone.

    A warm-started NMPC labels a state from its own previous solution; under DAgger
    the learner's states leave that solution behind and the labels stop matching
    them. Restarted from the measured state at every call (with
    ``NMPCConfig(cold_start_iterations=1)``), the NMPC gives labels an MLP can fit.

    The soft restart (``NMPCExpert.forget_warm_start(..., keep_qp=False)``) forgets
    the RTI guess, the hold pose and the QP solver's active set, and takes the measured
    joint velocities as the last command (the one the joint-acceleration limit refers
    to; a full ``reset()`` zeroes it, which caps every label near standstill). The
    label is a function of the observation alone, so every process and every order of
    episodes gives the same labels. An expert without ``forget_warm_start`` gets
    ``reset()``.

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
        qvel = None if robot is None else robot[STATE_LAYOUT["qvel"]]
        self.expert.forget_warm_start(qvel, keep_qp=False)

    #: Restarted before every label: the label is a function of the observation.
    stateful = False

    def _predict(self, observation, deterministic):
        """The expert's action after a restart (SB3 ``predict`` of
        :class:`policies.core.policy.Policy`: one observation or a batch)."""
        self._restart(np.asarray(observation["observation"], dtype=np.float64))
        return self.expert.predict(observation, None, None, deterministic)[0]


class JointPController(Policy):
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
            if len(self._cache) >= 1024:  # one entry per goal: bounded over long runs
                self._cache.clear()
            self._cache[key] = self.solve_ik(np.asarray(goal, dtype=np.float64))
        q_goal = self._cache[key]
        q = state[:6]
        qdot = np.zeros(6) if q_goal is None else self.gain_per_s * (q_goal - q)
        return np.clip(np.append(qdot, 0.0), self.low, self.high)

    stateful = False

    def _predict(self, observation, deterministic):
        """The action on a ``JacoReach``-style observation."""
        robot = np.asarray(observation["observation"], dtype=np.float64)
        return self._action(robot, np.asarray(observation["desired_goal"], dtype=np.float64))


__all__ = ["JointPController", "StatelessExpert"]
