"""``JacoReach-v0``: goal-conditioned reaching of an object's grasp pose;
``JacoReachPosition-v0``: the same scenes with a position-only goal (``goal="position"``,
the FetchReach / PandaReach convention), the RL benchmark task. Both are a
:class:`jaco_env.tasks.ReachTask` with no operator."""

from __future__ import annotations

from typing import Any

import numpy as np

from jaco_env.envs.jaco import JacoEnv
from jaco_env.operators import NoOperator
from jaco_env.tasks.reach import GOALS, POSITION_SUCCESS_M, PREGRASP_STANDOFF_M, ReachTask


class JacoReachEnv(JacoEnv):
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
        **kwargs: forwarded to :class:`jaco_env.envs.base.JacoBaseEnv` (control_dt,
            render_mode, ...).

    The env is :class:`jaco_env.tasks.ReachTask` with no operator
    (:class:`jaco_env.operators.NoOperator`), assembled by :class:`JacoEnv`.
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
        task = ReachTask(reward_type, orientation_weight, goal, standoff_m)
        if goal == "position":
            kwargs.setdefault("success_position_m", POSITION_SUCCESS_M)
        super().__init__(task, NoOperator(n_objects, terminate_on_success), **kwargs)

    def target_point(self, pose: np.ndarray) -> np.ndarray:
        """Position goal of a grasp pose (7,) (:meth:`ReachTask.target_point`)."""
        return self.task.target_point(pose)

    def is_reached(self, achieved: np.ndarray, desired: np.ndarray):
        """Success test of a pose (or, with the position goal, a position) against a
        goal; vectorised."""
        return self.task.is_reached(achieved, desired)

    def reward_terms(self, achieved_goal, desired_goal) -> dict[str, Any]:
        """Named reward terms; vectorised over leading dimensions."""
        return self.task.reward_terms(achieved_goal, desired_goal)

    def compute_reward(self, achieved_goal, desired_goal, info) -> Any:
        """Reward of (batches of) achieved and desired goals, equal to ``step``'s."""
        return self.task.compute_reward(achieved_goal, desired_goal, info)


class JacoReachPositionEnv(JacoReachEnv):
    """``JacoReachPosition-v0``: :class:`JacoReachEnv` with ``goal="position"`` and
    the pre-grasp point (``standoff_m`` = :data:`PREGRASP_STANDOFF_M`) by default
    (3-dim goals in free space, 3 cm success radius), 100 steps (5 s) per episode; the
    RL benchmark task (``benchmarks/train_sac_her.py``, ``benchmarks/train_ppo_reach.py``)."""

    def __init__(
        self, goal: str = "position", standoff_m: float = PREGRASP_STANDOFF_M, **kwargs: Any
    ):
        super().__init__(goal=goal, standoff_m=standoff_m, **kwargs)


__all__ = [
    "GOALS",
    "POSITION_SUCCESS_M",
    "PREGRASP_STANDOFF_M",
    "JacoReachEnv",
    "JacoReachPositionEnv",
]
