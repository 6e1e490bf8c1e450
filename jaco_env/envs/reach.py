"""``JacoReach-v0``: goal-conditioned reaching of an object's grasp pose."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from jaco_env.envs.base import JacoBaseEnv
from jaco_env.envs.goals import ObservedGoals
from jaco_env.robot import STATE_EE_POSE


class JacoReachEnv(JacoBaseEnv):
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
        **kwargs: forwarded to :class:`JacoBaseEnv` (control_dt, render_mode, ...).
    """

    def __init__(
        self,
        reward_type: str = "dense",
        orientation_weight: float = 0.1,
        n_objects: int = 3,
        terminate_on_success: bool = False,
        **kwargs: Any,
    ):
        super().__init__(**kwargs)
        if reward_type not in ("dense", "sparse"):
            raise ValueError(f"reward_type must be 'dense' or 'sparse', got {reward_type!r}")
        self.reward_type = reward_type
        self.orientation_weight = float(orientation_weight)
        self.n_objects = int(n_objects)
        self.terminate_on_success = bool(terminate_on_success)
        pose_space = self.pose_space()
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

    @property
    def observed_goal(self) -> np.ndarray:
        """``desired_goal`` (7,): the true goal, or the camera's view of it."""
        return self.observed.poses[0] if self.observed.perceived else self.goal

    def _task_obs(self, state: np.ndarray) -> dict[str, np.ndarray]:
        return {
            "achieved_goal": state[STATE_EE_POSE].copy(),
            "desired_goal": self.observed_goal.copy(),
        }

    def _evaluate(self, state: np.ndarray) -> dict[str, Any]:
        pos, ori = self.pose_errors(state[STATE_EE_POSE], self.goal)
        return {
            "is_success": pos < self.success_position_m and ori < self.success_orientation_rad,
            "position_error_m": pos,
            "orientation_error_rad": ori,
        }

    def _reward_terms(self, state: np.ndarray, outcome: dict[str, Any]) -> dict[str, float]:
        return self._terms(outcome["position_error_m"], outcome["orientation_error_rad"])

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

    def _terms(self, pos_err, ori_err) -> dict[str, Any]:
        if self.reward_type == "sparse":
            reached = (pos_err < self.success_position_m) & (ori_err < self.success_orientation_rad)
            return {
                "success": np.where(reached, 0.0, -1.0)
                if np.ndim(reached)
                else (0.0 if reached else -1.0)
            }
        return {"position": -pos_err, "orientation": -self.orientation_weight * ori_err}

    def reward_terms(self, achieved_goal, desired_goal) -> dict[str, Any]:
        """Named reward terms; vectorised over leading dimensions."""
        achieved_goal = np.asarray(achieved_goal, dtype=float)
        desired_goal = np.asarray(desired_goal, dtype=float)
        if achieved_goal.ndim == 1 and desired_goal.ndim == 1:
            return self._terms(*self.pose_errors(achieved_goal, desired_goal))
        return self._terms(*self.goal_errors(achieved_goal, desired_goal))

    def compute_reward(self, achieved_goal, desired_goal, info) -> Any:
        """Reward of (batches of) achieved and desired goals, equal to ``step``'s."""
        return sum(self.reward_terms(achieved_goal, desired_goal).values())
