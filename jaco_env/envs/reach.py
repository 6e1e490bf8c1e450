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
    (3,) is the EE position and ``desired_goal`` (3,) the grasp position of the
    target; success is a position error under ``success_position_m``, by default
    :data:`POSITION_SUCCESS_M` (3 cm) instead of 1 cm; the dense reward is ``position``
    = -distance (m) alone, the sparse one ``success`` = -1 / 0 as above. The
    orientation error is still reported in ``info`` but judges nothing.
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
        goal: ``"pose"`` (grasp pose, 7) or ``"position"`` (grasp position, 3).
        **kwargs: forwarded to :class:`JacoBaseEnv` (control_dt, render_mode, ...).
    """

    def __init__(
        self,
        reward_type: str = "dense",
        orientation_weight: float = 0.1,
        n_objects: int = 3,
        terminate_on_success: bool = False,
        goal: str = "pose",
        **kwargs: Any,
    ):
        if goal not in GOALS:
            raise ValueError(f"goal must be one of {GOALS}, got {goal!r}")
        if goal == "position":
            kwargs.setdefault("success_position_m", POSITION_SUCCESS_M)
        super().__init__(**kwargs)
        self.goal_kind = goal
        self._position_only = goal == "position"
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
            }
        )
        self.goal = np.zeros(7)
        """True grasp pose (7,) of the target: what success is judged against."""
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
        self.observed = self.observe_goals(self.objects, poses)

    def _task_obs(self, state: np.ndarray) -> dict[str, np.ndarray]:
        if self._position_only:
            return {
                "achieved_goal": state[_EE_POS].copy(),
                "desired_goal": self.observed_goal[:3].copy(),
            }
        return {
            "achieved_goal": state[STATE_EE_POSE].copy(),
            "desired_goal": self.observed_goal.copy(),
        }

    def _evaluate(self, state: np.ndarray) -> dict[str, Any]:
        pos, ori = self.pose_errors(state[STATE_EE_POSE], self.goal)
        if self._position_only:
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
    """``JacoReachPosition-v0``: :class:`JacoReachEnv` with ``goal="position"`` by
    default (3-dim goals, 3 cm success radius), 100 steps (5 s) per episode; the
    SAC + HER benchmark task (``benchmarks/train_sac_her.py``)."""

    def __init__(self, goal: str = "position", **kwargs: Any):
        super().__init__(goal=goal, **kwargs)
