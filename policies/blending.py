"""Shared autonomy: intent inference and arbitration between the user and the NMPC.

One call of :meth:`SharedAutonomyPolicy.predict` is one pass through the control step:
parse the observation (:mod:`policies.observation`), update the goal belief with the
user's twist (:mod:`policies.intent`), let the arbitration rule decide the command
(:mod:`policies.arbitration`), which drives the NMPC of the robot's and, for policy
blending, the user's side (:mod:`policies.sides`), and return the action.

This module is the public entry point: it re-exports the parts' public names.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from policies.arbitration import (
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
from policies.grasping import PickUpAssist, ready_hand
from policies.intent import GoalPredictor, PredictorConfig
from policies.nmpc_expert import NMPCExpert
from policies.observation import ParsedObservation, is_episode_start, parse_observation
from policies.references import ApproachConfig, HoldReference, approach_target, approach_targets
from policies.sides import AutonomousPolicy, NMPCTeleopPolicy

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


class SharedAutonomyPolicy:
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
        pickup: the assistance over a whole pick-up (``task="pickup"`` observations:
            closing the hand and lifting, :class:`policies.grasping.PickUpAssist`);
            True: the default one, False: none (the user closes and lifts alone).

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
        pickup: PickUpAssist | bool = True,
    ):
        self.expert = expert
        self.pickup = PickUpAssist(dt_s=dt_s) if pickup is True else (pickup or None)
        self.arbitration = arbitration
        self.predictor = predictor or GoalPredictor()
        self.robot = AutonomousPolicy(expert, approach, robot_mode)
        self.user = (
            NMPCTeleopPolicy(NMPCExpert(expert.config)) if arbitration.needs_user_nmpc else None
        )
        self._hold = HoldReference()
        self.dt_s = float(dt_s)
        self.seed = int(seed)
        self.history: list[StepRecord] = []
        self._started = False

    def reset(self) -> None:
        """Start an episode: cold NMPCs, the belief reset on the next observation."""
        self.robot.reset()
        if self.user is not None:
            self.user.reset()
        self._hold.reset()
        self.arbitration.reset()
        if self.pickup is not None:
            self.pickup.reset()
        self.history = []
        self._started = False

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """SB3 protocol: ``(action (7,) float32, state)``; appends to ``history``."""
        if is_episode_start(episode_start):
            self.reset()
        obs = parse_observation(observation)
        if not self._started:
            self.predictor.reset(len(obs.goals), seed=self.seed)
            self._started = True
        belief = self.predictor.update(obs.ee_pos, obs.ee_quat, obs.twist, obs.goals, self.dt_s)
        goal_index = self.predictor.predicted_goal
        finger = obs.finger_vel
        if obs.home:
            step = self._home(obs)
        elif self.pickup is not None and self.pickup.applies(observation):
            assist = self.pickup.step(observation, obs, belief, goal_index)
            step = self._pickup_step(obs, belief, assist.goal_index, assist)
            finger = assist.finger_velocity
        else:
            context = ArbitrationContext(obs, belief, goal_index, self.robot, self.user, self._hold)
            step = self.arbitration.step(context)
            if finger == 0.0 and self.pickup is not None:  # a closed empty hand near the goal
                finger = ready_hand(obs, obs.goals[goal_index])
        self.history.append(StepRecord.of(step, belief.copy(), goal_index))
        return np.append(step.joint_velocities, finger).astype(np.float32), state

    def _pickup_step(self, obs, belief, goal_index, assist) -> ArbitrationStep:
        """The rule's step over the pick-up's targets: the raised pose of a grasped goal,
        reached straight (no pre-grasp funnel)."""
        obs = dataclasses.replace(obs, goals=assist.goals)
        context = ArbitrationContext(obs, belief, goal_index, self.robot, self.user, self._hold)
        if not assist.lifting:
            return self.arbitration.step(context)
        approach, self.robot.approach = self.robot.approach, ApproachConfig(distance_m=0.0)
        try:
            return self.arbitration.step(context)
        finally:
            self.robot.approach = approach

    def _home(self, obs: ParsedObservation) -> ArbitrationStep:
        """The user's home request: both sides go home in joint space, their NMPCs start
        cold when homing ends; the user keeps the whole share."""
        u = self.robot.home(obs.qpos, obs.qvel)
        if self.user is not None:
            self.user.home(obs.qpos, obs.qvel)
        return ArbitrationStep(u, 1.0, obs.twist, 0.0, 0.0, "homing")
