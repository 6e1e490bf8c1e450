"""Handing a stuck reach to the robot: :class:`StallHandover` wraps an arbitration rule
and, once the intent is clear and the user's pushing has made no progress toward the
top goal for a while, lets the robot's autonomous NMPC reach that goal.

Why: a twist-following NMPC goes where the user and the assistance point, and only
there. A hand that came to the goal object from the wrong side (a goal-switching user
who changed its mind beside another object, reaching seeds 162009 and 162030) then
pushes straight at the grasp through the object, which the NMPC's obstacle rows forbid:
the arm stands still while the user pushes to the time limit. The autonomous reach
(pose cost, pre-grasp funnel) gets round the object from there, 1.9 s to the grasp on
seed 162030. Handing over when the intent is clear is the arbitration the issue names
(the final alignment and the grasp to the robot, Herlant et al. 2016; Javdani et al.
2018 hand over on a sure belief); here the trigger is the stall, so a user who makes
progress keeps the stick.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from jaco_env.kinematics import quat_angle
from policies.assist.arbitration import Arbitration, ArbitrationContext, ArbitrationStep
from policies.assist.intent import belief_margin

__all__ = ["StallHandover", "robot_step"]


class StallHandover(Arbitration):
    """``rule`` until a stall, then the robot's reach to the top goal.

    A stall: for the last ``window_steps`` calls the user pushed (a non-zero twist) and
    the top goal stayed the same with a belief margin ``p1 - p2 >= margin``, and the EE
    got neither ``progress_m`` closer to that goal's position nor ``progress_rad``
    closer to its orientation. From then on the step is the robot's autonomous reach
    (``context.robot``, its pre-grasp funnel and every NMPC constraint; alpha 0) until
    the top goal changes or the margin falls below ``margin`` (the user changed its
    mind), when ``rule`` has the arm again. Other attributes are the wrapped rule's.

    Args:
        rule: the arbitration rule wrapped.
        window_steps: calls of the stall window (20: 1 s at the env's 20 Hz).
        margin: belief margin of a clear intent.
        progress_m, progress_rad: the least progress of the window that is not a stall.
    """

    def __init__(
        self,
        rule: Arbitration,
        window_steps: int = 20,
        margin: float = 0.8,
        progress_m: float = 0.01,
        progress_rad: float = 0.05,
    ):
        if not (isinstance(window_steps, int) and window_steps >= 1):
            raise ValueError(f"window_steps must be an int >= 1, got {window_steps!r}")
        for name, v in (("margin", margin), ("progress_m", progress_m)):
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        if not (np.isfinite(progress_rad) and progress_rad >= 0):
            raise ValueError(f"progress_rad must be a finite number >= 0, got {progress_rad!r}")
        self.rule = rule
        self.name = rule.name
        self.needs_user_nmpc = rule.needs_user_nmpc
        self.window_steps = window_steps
        self.margin = float(margin)
        self.progress_m = float(progress_m)
        self.progress_rad = float(progress_rad)
        self.handed_over: int | None = None
        """The goal the robot is reaching on its own, or None."""
        self._window: deque = deque(maxlen=window_steps + 1)

    def __getattr__(self, name):
        if name == "rule":  # not set yet (unpickling): no recursion
            raise AttributeError(name)
        return getattr(self.rule, name)

    def reset(self) -> None:
        self.rule.reset()
        self.handed_over = None
        self._window.clear()

    def _clear(self, belief: np.ndarray) -> bool:
        return len(belief) < 2 or belief_margin(belief) >= self.margin

    def stalled(self, context: ArbitrationContext) -> bool:
        """Record this call and say whether the window is a stall (see the class)."""
        obs, goal = context.obs, context.goal
        pos = float(np.linalg.norm(goal[:3] - obs.ee_pos))
        ang = float(quat_angle(goal[3:7], obs.ee_quat))
        ok = bool(np.any(obs.twist)) and self._clear(context.belief)
        self._window.append((context.goal_index, ok, pos, ang))
        if len(self._window) <= self.window_steps:
            return False
        first = self._window[0]
        same = all(g == first[0] and k for g, k, _, _ in list(self._window)[1:])
        return same and first[2] - pos < self.progress_m and first[3] - ang < self.progress_rad

    def step(self, context: ArbitrationContext) -> ArbitrationStep:
        if self.handed_over is not None and (
            context.goal_index != self.handed_over or not self._clear(context.belief)
        ):
            self.handed_over = None
            self._window.clear()
        if self.handed_over is None and self.stalled(context):
            self.handed_over = context.goal_index
        if self.handed_over is None:
            return self.rule.step(context)
        robot = context.robot
        return robot_step(robot, robot.joint_velocities(context.obs, context.goal))


def robot_step(robot, u: np.ndarray) -> ArbitrationStep:
    """The record of a step the robot's side ``robot`` commanded alone, ``u`` (6,):
    alpha 0, no reference twist, its NMPC's times and status (the handover; the
    pick-up's hold while the hand closes, ``policies.blending``)."""
    return ArbitrationStep(
        u, 0.0, np.zeros(6), robot.last_solve_time_s, robot.last_feedback_time_s, robot.last_status
    )
