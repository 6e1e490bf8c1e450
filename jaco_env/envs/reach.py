"""``JacoReach-v0``: goal-conditioned reaching of an object's grasp pose;
``JacoReachPosition-v0``: the same scenes with a position-only goal (``goal="position"``,
the FetchReach / PandaReach convention), the RL benchmark task."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium import spaces

from jaco_env.envs.base import JacoBaseEnv
from jaco_env.envs.goals import ObservedGoals
from jaco_env.kinematics import quat_z_axis
from jaco_env.obstacles import obstacle_space
from jaco_env.robot import STATE_EE_POSE, STATE_LAYOUT

#: Goal kinds of :class:`JacoReachEnv` (``goal=``).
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


class SingleTargetTask:
    """What every one-target task (``JacoReach-v0``, ``JacoPickUp-v0``) shares: the goal
    the policy sees, the ``info`` naming the target, and ending on success when asked.
    Needs ``goal``, ``target_object``, ``observed`` and ``terminate_on_success``."""

    @property
    def observed_goal(self) -> np.ndarray:
        """``desired_goal`` (7,): the true goal, or the camera's view of it."""
        return self.observed.poses[0] if self.observed.perceived else self.goal

    def _is_terminated(self, outcome: dict[str, Any]) -> bool:
        return bool(self.terminate_on_success and outcome["is_success"])

    def _task_info(self, state: np.ndarray) -> dict[str, Any]:
        return {
            "target_object": self.target_object,
            "goal_object": self.target_object,
            "true_goal_pose": self.goal.copy(),
            "goal_found": bool(self.observed.found[0]),
            "objects_not_found": self.observed.not_found,
        }


class JacoReachEnv(SingleTargetTask, JacoBaseEnv):
    """Reach the grasp pose of one of the objects on the table.

    Goal-conditioned in the Gymnasium-Robotics style. Observation (Dict, float64):

    - ``observation`` (28,): robot state, ``jaco_env.robot.STATE_LAYOUT`` order:
      joint positions (6, rad), joint velocities (6, rad/s), finger positions (3, rad),
      EE position (3, m), EE quaternion (4, w first), EE twist (6, [m/s; rad/s], base).
    - ``achieved_goal`` (7,): EE pose, position + unit quaternion (w first).
    - ``desired_goal`` (7,): grasp pose of the target object: the true one, or the
      perceived one with ``goal_source="camera"`` (:mod:`jaco_env.envs.goals`).

    Action: Box(7) = six joint velocities (rad/s, bounds from the actuators' control
    ranges) and one finger velocity (rad/s, positive closes). Out-of-range values are
    clipped to those ranges; NaN, infinite or wrongly shaped actions raise ValueError
    before the simulation is touched.

    Reward (sum of named terms, each also in ``info`` as ``reward_<name>``):
    dense: ``position`` = -position error (m) and ``orientation`` =
    -``orientation_weight`` x orientation error (rad); sparse: ``success`` = -1 until
    reached, 0 once reached. ``compute_reward`` evaluates the same on batches (HER).

    Position goal (``goal="position"``, ``JacoReachPosition-v0``): ``achieved_goal``
    (3,) is the EE position and ``desired_goal`` (3,) the target point: the grasp
    position moved ``standoff_m`` back along the grasp's approach axis (0 by default;
    ``JacoReachPosition-v0``: :data:`PREGRASP_STANDOFF_M`, the pre-grasp point in free
    space). Success is a distance to that point under ``success_position_m``, by default
    :data:`POSITION_SUCCESS_M` (3 cm) instead of 1 cm; the dense reward is ``position``
    = -distance (m) alone, the sparse one ``success`` = -1 / 0 as above;
    ``position_error_m`` is that distance and ``true_goal_position`` (3,) the true
    point. The orientation error (to the grasp) is still reported but judges nothing.
    The reward, success and errors are judged against the true goal: with perceived
    goals ``compute_reward(achieved, info["true_goal_pose"], info)`` is the step's
    reward, while ``desired_goal`` gives the reward toward what the policy saw.

    ``info``: ``is_success``, ``position_error_m``, ``orientation_error_rad`` (to the
    true goal), ``target_object`` and ``goal_object`` (its name), ``true_goal_pose``
    (7,), ``goal_found`` (False: the camera missed the target and ``desired_goal`` is
    the EE pose at reset), ``objects_not_found`` (names), ``time_s``, the safety flags
    (``JacoBaseEnv.safety_info``) and the reward terms.

    Reset: Kinova home plus seeded Gaussian noise; ``n_objects`` objects placed at
    seeded-random spots of the table; the goal is the IK-checked reachable grasp pose of
    one of them, chosen at random.

    Args:
        reward_type: ``"dense"`` or ``"sparse"``.
        orientation_weight: metres of position error worth one radian (dense reward).
        n_objects: objects on the table (1-5); the target is one of them.
        terminate_on_success: end the episode when the goal is reached.
        goal: ``"pose"`` (grasp pose, 7) or ``"position"`` (a position, 3).
        standoff_m: position goal only: distance of the target point in front of the
            grasp along its approach axis (m, >= 0).
        **kwargs: forwarded to :class:`JacoBaseEnv` (control_dt, render_mode, ...).
    """

    def __init__(
        self,
        reward_type: str = "dense",
        orientation_weight: float = 0.1,
        n_objects: int = 3,
        terminate_on_success: bool = False,
        goal: str = "pose",
        standoff_m: float = 0.0,
        **kwargs: Any,
    ):
        if goal not in GOALS:
            raise ValueError(f"goal must be one of {GOALS}, got {goal!r}")
        standoff_m = float(standoff_m)
        if not (math.isfinite(standoff_m) and standoff_m >= 0.0):
            raise ValueError(f"standoff_m must be a finite distance >= 0 (m), got {standoff_m}")
        if standoff_m and goal != "position":
            raise ValueError("standoff_m applies to goal='position' only")
        if goal == "position":
            kwargs.setdefault("success_position_m", POSITION_SUCCESS_M)
        super().__init__(**kwargs)
        self.goal_kind = goal
        self._position_only = goal == "position"
        self.standoff_m = standoff_m
        if reward_type not in ("dense", "sparse"):
            raise ValueError(f"reward_type must be 'dense' or 'sparse', got {reward_type!r}")
        self.reward_type = reward_type
        self.orientation_weight = float(orientation_weight)
        self.n_objects = int(n_objects)
        self.terminate_on_success = bool(terminate_on_success)
        pose_space = self.pose_space()
        if self._position_only:
            pose_space = spaces.Box(-3.0, 3.0, (3,), dtype=np.float64)
        low, high = self.robot.state_bounds()
        self.observation_space = spaces.Dict(
            {
                "observation": spaces.Box(low, high, dtype=np.float64),
                "achieved_goal": pose_space,
                "desired_goal": pose_space,
                "obstacles": obstacle_space(),
            }
        )
        self.goal = np.zeros(7)
        """True grasp pose (7,) of the target: what success is judged against."""
        self.goal_position = np.zeros(3)
        """Position goal: the true target point (3,), ``standoff_m`` in front of the
        grasp; the grasp position with no stand-off."""
        self.target_object = ""
        self.objects: list[str] = []
        self.observed: ObservedGoals | None = None
        """What the latest reset showed of the placed objects (target first)."""

    # -- task ----------------------------------------------------------------------
    def _reset_task(self) -> None:
        # Only the target's grasp must be reachable; the others are distractors.
        self.objects, poses = self.sample_scene(self.n_objects, n_checked=1)
        self.target_object = self.objects[0]
        self.goal = poses[0]
        self.goal_position = self.target_point(self.goal)
        self.observed = self.observe_goals(self.objects, poses)

    def target_point(self, pose: np.ndarray) -> np.ndarray:
        """Position goal of a grasp pose (7,): ``standoff_m`` back along its approach
        axis (the hand's z)."""
        pose = np.asarray(pose, dtype=float)
        if not self.standoff_m:
            return pose[:3].copy()
        return pose[:3] - self.standoff_m * quat_z_axis(pose[3:7])

    def _task_info(self, state: np.ndarray) -> dict[str, Any]:
        info = super()._task_info(state)
        if self._position_only:
            info["true_goal_position"] = self.goal_position.copy()
        return info

    def _task_obs(self, state: np.ndarray) -> dict[str, np.ndarray]:
        if self._position_only:
            return {
                "achieved_goal": state[_EE_POS].copy(),
                "desired_goal": self.target_point(self.observed_goal),
            }
        return {
            "achieved_goal": state[STATE_EE_POSE].copy(),
            "desired_goal": self.observed_goal.copy(),
        }

    def _evaluate(self, state: np.ndarray) -> dict[str, Any]:
        pos, ori = self.pose_errors(state[STATE_EE_POSE], self.goal)
        if self._position_only:
            pos = float(np.linalg.norm(state[_EE_POS] - self.goal_position))
            return {
                "is_success": pos < self.success_position_m,
                "position_error_m": pos,
                "orientation_error_rad": ori,
            }
        return {
            "is_success": pos < self.success_position_m and ori < self.success_orientation_rad,
            "position_error_m": pos,
            "orientation_error_rad": ori,
        }

    def _reward_terms(self, state: np.ndarray, outcome: dict[str, Any]) -> dict[str, float]:
        return self._terms(outcome["position_error_m"], outcome["orientation_error_rad"])

    def _terms(self, pos_err, ori_err) -> dict[str, Any]:
        if self._position_only:
            return self._position_terms(pos_err)
        if self.reward_type == "sparse":
            reached = (pos_err < self.success_position_m) & (ori_err < self.success_orientation_rad)
            return {
                "success": np.where(reached, 0.0, -1.0)
                if np.ndim(reached)
                else (0.0 if reached else -1.0)
            }
        return {"position": -pos_err, "orientation": -self.orientation_weight * ori_err}

    def _position_terms(self, pos_err) -> dict[str, Any]:
        if self.reward_type == "sparse":
            reached = pos_err < self.success_position_m
            if np.ndim(reached):
                return {"success": np.where(reached, 0.0, -1.0)}
            return {"success": 0.0 if reached else -1.0}
        return {"position": -pos_err}

    def is_reached(self, achieved: np.ndarray, desired: np.ndarray):
        """Success test of a pose (or, with the position goal, a position) against a
        goal; vectorised."""
        if not self._position_only:
            return super().is_reached(achieved, desired)
        achieved, desired = np.asarray(achieved, dtype=float), np.asarray(desired, dtype=float)
        return (
            np.linalg.norm(achieved[..., :3] - desired[..., :3], axis=-1) < self.success_position_m
        )

    def reward_terms(self, achieved_goal, desired_goal) -> dict[str, Any]:
        """Named reward terms; vectorised over leading dimensions."""
        achieved_goal = np.asarray(achieved_goal, dtype=float)
        desired_goal = np.asarray(desired_goal, dtype=float)
        if self._position_only:
            if achieved_goal.ndim == 1 and desired_goal.ndim == 1:
                (ax, ay, az), (dx, dy, dz) = achieved_goal.tolist(), desired_goal.tolist()
                return self._position_terms(
                    math.sqrt((ax - dx) ** 2 + (ay - dy) ** 2 + (az - dz) ** 2)
                )
            return self._position_terms(np.linalg.norm(achieved_goal - desired_goal, axis=-1))
        if achieved_goal.ndim == 1 and desired_goal.ndim == 1:
            return self._terms(*self.pose_errors(achieved_goal, desired_goal))
        return self._terms(*self.goal_errors(achieved_goal, desired_goal))

    def compute_reward(self, achieved_goal, desired_goal, info) -> Any:
        """Reward of (batches of) achieved and desired goals, equal to ``step``'s."""
        return sum(self.reward_terms(achieved_goal, desired_goal).values())


class JacoReachPositionEnv(JacoReachEnv):
    """``JacoReachPosition-v0``: :class:`JacoReachEnv` with ``goal="position"`` and
    the pre-grasp point (``standoff_m`` = :data:`PREGRASP_STANDOFF_M`) by default
    (3-dim goals in free space, 3 cm success radius), 100 steps (5 s) per episode; the
    RL benchmark task (``benchmarks/train_sac_her.py``, ``benchmarks/train_ppo_reach.py``)."""

    def __init__(
        self, goal: str = "position", standoff_m: float = PREGRASP_STANDOFF_M, **kwargs: Any
    ):
        super().__init__(goal=goal, standoff_m=standoff_m, **kwargs)
