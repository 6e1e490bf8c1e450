"""Reaching: bring the hand to an object's grasp pose (``goal="pose"``) or to a point
in front of it (``goal="position"``, the FetchReach / PandaReach convention)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium import spaces

from jaco_env.checks import finite_number
from jaco_env.kinematics import quat_z_axis
from jaco_env.robot import STATE_EE_POSE, STATE_LAYOUT
from jaco_env.tasks.base import Task

#: Goal kinds of :class:`ReachTask` (``goal=``).
GOALS = ("pose", "position")
#: Default success radius of the position goal (m), ``goal="position"``: 3 cm, between
#: the pose task's 1 cm and FetchReach's / PandaReach's 5 cm. The grasp point is the
#: object's centroid, inside it (radii 2.8-4.5 cm), and the objects collide with the
#: hand: within 3 cm the EE point (between the fingertips) is inside the object's
#: outline, so the open hand is around the object, where a grasp would start; at 5 cm
#: a fingertip touching the outside of a jar would count. Tighter than 3 cm asks a
#: policy that is not told the grasp orientation for precision the task does not need.
POSITION_SUCCESS_M = 0.03
#: Default stand-off of ``JacoReachPosition-v0``'s goal (m): the point this far in front
#: of the grasp along its approach axis (the pre-grasp point, where the autonomous
#: reach's funnel aims first). It lies in free space, like FetchReach's goals; the grasp
#: point itself is inside the object, which the hand collides with, and a policy pushing
#: toward it stalls against the object's surface 3-4 cm away (measured with SAC + HER).
PREGRASP_STANDOFF_M = 0.10

_EE_POS = STATE_LAYOUT["ee_pos"]


#: Largest ``standoff_m`` (m): the target point stays in the arm's reach and inside
#: the observation bounds.
MAX_STANDOFF_M = 0.5


class ReachTask(Task):
    """Reach the goal pose of an object (its grasp), or a point in front of it.

    With one known target the reward is dense (``position`` = -position error (m),
    ``orientation`` = -``orientation_weight`` x orientation error (rad)) or sparse
    (``success`` = -1 until reached, then 0); with candidates, a candidate is done when
    its grasp pose is within the env's tolerances (and, with ``require_grasp``, two
    fingers touch it).

    Args:
        reward_type: ``"dense"`` or ``"sparse"`` (one known target).
        orientation_weight: metres of position error worth one radian (dense reward).
        goal: ``"pose"`` (grasp pose, 7) or ``"position"`` (a position, 3).
        standoff_m: position goal only: distance of the target point in front of the
            grasp along its approach axis (m, >= 0).
        require_grasp: candidates: success also needs two fingers on the object.
    """

    name = "reach"

    def __init__(
        self,
        reward_type: str = "dense",
        orientation_weight: float = 0.1,
        goal: str = "pose",
        standoff_m: float = 0.0,
        require_grasp: bool = False,
    ):
        if goal not in GOALS:
            raise ValueError(f"goal must be one of {GOALS}, got {goal!r}")
        standoff_m = finite_number("standoff_m", standoff_m, 0.0, MAX_STANDOFF_M)
        orientation_weight = finite_number("orientation_weight", orientation_weight, 0.0)
        if standoff_m and goal != "position":
            raise ValueError("standoff_m applies to goal='position' only")
        if reward_type not in ("dense", "sparse"):
            raise ValueError(f"reward_type must be 'dense' or 'sparse', got {reward_type!r}")
        self.goal_kind = goal
        self.position_only = goal == "position"
        self.standoff_m = standoff_m
        self.reward_type = reward_type
        self.orientation_weight = float(orientation_weight)
        self.require_grasp = bool(require_grasp)
        self.goal_position = np.zeros(3)
        """Position goal: the true target point (3,), ``standoff_m`` in front of the
        grasp; the grasp position with no stand-off."""

    @property
    def needs_grasp(self) -> bool:  # the simulated user closes the hand on the goal
        return self.require_grasp

    def place(self, n_objects: int, n_checked: int | None) -> tuple[list[str], np.ndarray]:
        objects, poses = super().place(n_objects, n_checked)
        self.goal_position = self.target_point(poses[0])
        return objects, poses

    def target_point(self, pose: np.ndarray) -> np.ndarray:
        """Position goal of a grasp pose (7,): ``standoff_m`` back along its approach
        axis (the hand's z)."""
        pose = np.asarray(pose, dtype=float)
        if not self.standoff_m:
            return pose[:3].copy()
        return pose[:3] - self.standoff_m * quat_z_axis(pose[3:7])

    # -- one known target ----------------------------------------------------------
    def target_spaces(self) -> dict[str, spaces.Space]:
        if not self.position_only:
            return super().target_spaces()
        point = spaces.Box(-3.0, 3.0, (3,), dtype=np.float64)
        return {"achieved_goal": point, "desired_goal": point}

    def target_obs(self, state: np.ndarray) -> dict[str, np.ndarray]:
        if self.position_only:
            return {
                "achieved_goal": state[_EE_POS].copy(),
                "desired_goal": self.target_point(self.env.observed_goal),
            }
        return super().target_obs(state)

    def target_outcome(self, state: np.ndarray) -> dict[str, Any]:
        env = self.env
        if not self.position_only:
            return super().target_outcome(state)
        _, ori = env.pose_errors(state[STATE_EE_POSE], env.goal)
        pos = float(np.linalg.norm(state[_EE_POS] - self.goal_position))
        return {
            "is_success": pos < env.success_position_m,
            "position_error_m": pos,
            "orientation_error_rad": ori,
        }

    def target_reward_terms(self, state: np.ndarray, outcome: dict[str, Any]) -> dict[str, float]:
        return self.terms(outcome["position_error_m"], outcome["orientation_error_rad"])

    def target_info(self, state: np.ndarray) -> dict[str, Any]:
        if self.position_only:
            return {"true_goal_position": self.goal_position.copy()}
        return {}

    def terms(self, pos_err, ori_err) -> dict[str, Any]:
        """Reward terms of position and orientation errors (floats or arrays)."""
        env = self.env
        if self.position_only:
            return self._position_terms(pos_err)
        if self.reward_type == "sparse":
            reached = (pos_err < env.success_position_m) & (ori_err < env.success_orientation_rad)
            return {
                "success": np.where(reached, 0.0, -1.0)
                if np.ndim(reached)
                else (0.0 if reached else -1.0)
            }
        return {"position": -pos_err, "orientation": -self.orientation_weight * ori_err}

    def _position_terms(self, pos_err) -> dict[str, Any]:
        if self.reward_type == "sparse":
            reached = pos_err < self.env.success_position_m
            if np.ndim(reached):
                return {"success": np.where(reached, 0.0, -1.0)}
            return {"success": 0.0 if reached else -1.0}
        return {"position": -pos_err}

    def is_reached(self, achieved: np.ndarray, desired: np.ndarray):
        """Success test of a pose (or, with the position goal, a position) against a
        goal; vectorised."""
        env = self.env
        achieved, desired = np.asarray(achieved, dtype=float), np.asarray(desired, dtype=float)
        if not self.position_only:
            pos, ori = env.goal_errors(achieved, desired)
            return (pos < env.success_position_m) & (ori < env.success_orientation_rad)
        distance = np.linalg.norm(achieved[..., :3] - desired[..., :3], axis=-1)
        return distance < env.success_position_m

    def reward_terms(self, achieved_goal, desired_goal) -> dict[str, Any]:
        """Named reward terms; vectorised over leading dimensions."""
        env = self.env
        achieved_goal = np.asarray(achieved_goal, dtype=float)
        desired_goal = np.asarray(desired_goal, dtype=float)
        if self.position_only:
            if achieved_goal.ndim == 1 and desired_goal.ndim == 1:
                (ax, ay, az), (dx, dy, dz) = achieved_goal.tolist(), desired_goal.tolist()
                return self._position_terms(
                    math.sqrt((ax - dx) ** 2 + (ay - dy) ** 2 + (az - dz) ** 2)
                )
            return self._position_terms(np.linalg.norm(achieved_goal - desired_goal, axis=-1))
        if achieved_goal.ndim == 1 and desired_goal.ndim == 1:
            return self.terms(*env.pose_errors(achieved_goal, desired_goal))
        return self.terms(*env.goal_errors(achieved_goal, desired_goal))

    def compute_reward(self, achieved_goal, desired_goal, info) -> Any:
        """Reward of (batches of) achieved and desired goals, equal to ``step``'s."""
        return sum(self.reward_terms(achieved_goal, desired_goal).values())

    # -- candidates ------------------------------------------------------------------
    def candidates_done(self, state: np.ndarray, errors: tuple[np.ndarray, np.ndarray]) -> list:
        done = super().candidates_done(state, errors)
        if not self.require_grasp:
            return done
        env = self.env
        return [d and env.fingers_on(n) >= 2 for d, n in zip(done, env.objects, strict=True)]


__all__ = ["GOALS", "POSITION_SUCCESS_M", "PREGRASP_STANDOFF_M", "ReachTask"]
