"""Shared autonomy: intent inference and arbitration between the user and the NMPC.

One call of :meth:`SharedAutonomyPolicy.predict` is one pass through the control step:
parse the observation (:mod:`policies.core.observation`), update the goal belief with the
user's twist (:mod:`policies.assist.intent`), let the arbitration rule decide the command
(:mod:`policies.assist.arbitration`), which drives the NMPC of the robot's and, for policy
blending, the user's side (:mod:`policies.assist.sides`), and return the action.

This module is the public entry point: it re-exports the parts' public names.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from policies.assist.arbitration import (
    TRACK_WEIGHTS,
    TWIST_SCALE,
    Arbitration,
    ArbitrationContext,
    ArbitrationStep,
    BlendRule,
    ConfidenceRamp,
    CostBlending,
    FixedAlpha,
    HindsightAssist,
    PredictThenAct,
    interpolate_weights,
)
from policies.assist.handover import robot_step
from policies.assist.intent import BeliefDriver, GoalPredictor, PredictorConfig
from policies.assist.sides import AutonomousPolicy, NMPCTeleopPolicy
from policies.assist.tasks import TaskAssist, TaskAssistStep
from policies.assist.tasks import task_assist as task_assist_of
from policies.core.observation import ParsedObservation, parse_observation
from policies.core.policy import Policy
from policies.core.references import (
    ApproachConfig,
    HoldReference,
    approach_target,
    approach_targets,
)
from policies.nmpc_expert import NMPCExpert

#: The goal-free hold pose, under its former name.
HoldPose = HoldReference

__all__ = [
    "TRACK_WEIGHTS",
    "TWIST_SCALE",
    "ApproachConfig",
    "Arbitration",
    "ArbitrationContext",
    "ArbitrationStep",
    "AutonomousPolicy",
    "BlendRule",
    "ConfidenceRamp",
    "CostBlending",
    "FixedAlpha",
    "GoalPredictor",
    "HindsightAssist",
    "HoldPose",
    "HoldReference",
    "NMPCTeleopPolicy",
    "ParsedObservation",
    "PredictThenAct",
    "PredictorConfig",
    "SharedAutonomyPolicy",
    "StepRecord",
    "approach_target",
    "approach_targets",
    "interpolate_weights",
    "parse_observation",
]


@dataclass(frozen=True)
class StepRecord:
    """What :class:`SharedAutonomyPolicy` decided at one step."""

    belief: np.ndarray
    """Belief over the candidate goals (n,) after this step's update."""
    alpha: float
    """User's share alpha in [0, 1] (thesis eq. 2.1)."""
    predicted_goal: int
    """Index of the most likely goal."""
    reference_twist: np.ndarray
    """Reference twist (6,) the command follows: the user's for teleoperation, the
    blended / assisted one otherwise ([m/s; rad/s])."""
    solve_time_s: float
    """NMPC time spent in this step, all solves, preparation + feedback (s)."""
    solver_status: str
    """Status of the main NMPC solve (``NMPCRecord.status``; ``homing`` when homing)."""
    feedback_time_s: float = 0.0
    """Feedback (QP) part of ``solve_time_s`` (s), all solves of the step."""

    @classmethod
    def of(cls, step: ArbitrationStep, belief: np.ndarray, predicted_goal: int) -> StepRecord:
        """The record of ``step`` decided with ``belief`` and ``predicted_goal``."""
        return cls(
            belief,
            step.alpha,
            predicted_goal,
            step.reference_twist,
            step.solve_time_s,
            step.solver_status,
            step.feedback_time_s,
        )


class SharedAutonomyPolicy(Policy):
    """Goal prediction + arbitration + NMPC, with the SB3 ``predict`` protocol.

    Args:
        expert: the NMPC of the robot's side (autonomous reach, cost blending, additive
            assistance). A rule with ``needs_user_nmpc`` gets a second NMPC with the
            same config for the user's side (its own warm start), the teleoperation
            baseline's.
        arbitration: the arbitration rule.
        predictor: goal predictor; a default one if None.
        approach: pre-grasp funnel of the robot's reach.
        robot_mode: NMPC weight mode of the robot's reach.
        dt_s: control period (s) for the belief update (the env's ``control_dt``).
        seed: the predictor is reseeded with it at every episode start, so an episode
            does not depend on the ones before it.
        task: the env's task (``env.unwrapped.task.name``): it chooses the
            task-specific assistance (:data:`policies.assist.tasks.TASK_ASSISTS`: for
            ``"pickup"`` closing the hand and lifting,
            :class:`policies.assist.grasping.PickUpAssist`; for ``"reach"`` the plain
            rule, a closed empty hand opened near the goal).
        task_assist: True: the task's assistance; False: none (the user closes and
            lifts alone); or a :class:`policies.assist.tasks.TaskAssist` instance.

    Attributes:
        history: one :class:`StepRecord` per call since the last reset.
    """

    def __init__(
        self,
        expert: NMPCExpert,
        arbitration: Arbitration,
        predictor: GoalPredictor | None = None,
        approach: ApproachConfig | None = None,
        robot_mode: str = "autonomous_fast",
        dt_s: float = 0.05,
        seed: int = 0,
        task: str = "reach",
        task_assist: TaskAssist | bool = True,
    ):
        self.expert = expert
        if task_assist is True:
            task_assist = task_assist_of(task, dt_s)
        self.task = task
        self.task_assist: TaskAssist = task_assist or TaskAssist()
        self.arbitration = arbitration
        self.predictor = predictor or GoalPredictor()
        self.robot = AutonomousPolicy(expert, approach, robot_mode)
        # The robot's side reaching straight (no funnel), on the same NMPC and homing.
        self._straight_robot = self.robot.with_approach(ApproachConfig(distance_m=0.0))
        self.user = (
            NMPCTeleopPolicy(NMPCExpert(expert.config)) if arbitration.needs_user_nmpc else None
        )
        self._hold = HoldReference()
        self.dt_s = float(dt_s)
        self.seed = int(seed)
        self.history: list[StepRecord] = []
        self.belief_driver = BeliefDriver(self.predictor, self.dt_s, self.seed)
        """The goal predictor over the episode (restarted at every episode start)."""

    def reset(self) -> None:
        """Start an episode: cold NMPCs, the belief reset on the next observation."""
        self.robot.reset()
        if self.user is not None:
            self.user.reset()
        self._hold.reset()
        self.arbitration.reset()
        self.task_assist.reset()
        self.history = []
        self.belief_driver.start()

    def _predict(self, observation, deterministic):
        """One step (SB3 ``predict`` of :class:`policies.core.policy.Policy`); appends
        to ``history``."""
        obs = parse_observation(observation)
        belief = self.belief_driver.update(obs.ee_pos, obs.ee_quat, obs.twist, obs.goals)
        goal_index = self.belief_driver.predicted_goal
        finger = obs.finger_vel
        assist = None if obs.home else self.task_assist.step(observation, obs, belief, goal_index)
        if obs.home:
            step = self._home(obs)
        elif assist is not None:
            step = self._assisted_step(obs, belief, assist)
            finger = assist.finger_velocity
        else:
            context = ArbitrationContext(obs, belief, goal_index, self.robot, self.user, self._hold)
            step = self.arbitration.step(context)
            finger = self.task_assist.finger(obs, goal_index)
        self.history.append(StepRecord.of(step, belief.copy(), goal_index))
        return np.append(step.joint_velocities, finger)

    def _assisted_step(self, obs, belief, assist: TaskAssistStep) -> ArbitrationStep:
        """The rule's step over the task assistance's targets (e.g. the raised pose of
        a grasped goal), reached straight (no pre-grasp funnel) while ``lifting``."""
        obs = dataclasses.replace(obs, goals=assist.goals)
        if assist.obstacles is not None:
            obs = dataclasses.replace(obs, obstacles=assist.obstacles)
        robot = self._straight_robot if assist.lifting else self.robot
        if assist.grasping or assist.robot_alone:
            goal = assist.goals[assist.goal_index]
            if assist.grasping:  # the robot's side alone holds the arm still while it grasps
                u = robot.hold_still(obs, goal)
            else:  # ... or reaches the goal alone (a set-down the user asked for)
                u = robot.joint_velocities(obs, goal)
            if self.user is not None:
                self.user.reset()  # a side with no share starts cold when it returns
            return robot_step(robot, u)
        context = ArbitrationContext(obs, belief, assist.goal_index, robot, self.user, self._hold)
        return self.arbitration.step(context)

    def _home(self, obs: ParsedObservation) -> ArbitrationStep:
        """The user's home request: both sides go home in joint space, their NMPCs start
        cold when homing ends; the user keeps the whole share."""
        u = self.robot.home(obs.qpos, obs.qvel)
        if self.user is not None:
            self.user.home(obs.qpos, obs.qvel)
        return ArbitrationStep(u, 1.0, obs.twist, 0.0, 0.0, "homing")
