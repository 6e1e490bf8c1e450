"""The two sides of an arbitration, each an NMPC-driven policy with the SB3 ``predict``
protocol: the user's side, :class:`NMPCTeleopPolicy` (the teleoperation baseline), and
the robot's side, :class:`AutonomousPolicy` (the oracle baseline when it is given the
true goal); and the thesis's teleoperation scheme, :class:`ThesisTeleopPolicy`.

The object of the occlusion constraint's line of sight (alpha, thesis eq. 4.4) is the
goal where one is known (``NMPCExpert.occlusion_target``): the reached goal for
:class:`AutonomousPolicy` (in an arbitration, the predicted goal), the revealed goal
for :class:`ThesisTeleopPolicy`; goal-free :class:`NMPCTeleopPolicy` keeps the line of
sight to its hold pose, the hand, since it knows no object."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np

from jaco_env.users.joystick import Mode
from policies.core.homing import Homing
from policies.core.observation import ParsedObservation, parse_observation
from policies.core.person import guard_person
from policies.core.policy import Policy
from policies.core.references import ApproachConfig, HoldReference, approach_target
from policies.nmpc.expert import homing_velocity_change
from policies.nmpc_expert import NMPCExpert

__all__ = ["AutonomousPolicy", "NMPCTeleopPolicy", "ThesisTeleopPolicy", "solve_times"]


def solve_times(expert: NMPCExpert) -> tuple[float, float]:
    """``(preparation + feedback, feedback)`` of the expert's last call (s); 0 before
    the first. The feedback (QP) part is the latency after the state is measured."""
    rec = expert.last_record
    if rec is None:
        return 0.0, 0.0
    return rec.preparation_s + rec.feedback_s, rec.feedback_s


class _NMPCSide(Policy):
    """An NMPC that this policy owns (its warm start follows this policy's calls), the
    times of its last solve, and homing on the user's request.

    Attributes:
        last_solve_time_s: preparation + feedback of the last call (s; 0 when homing).
        last_feedback_time_s: feedback (QP) part of the last call (s).
    """

    def __init__(self, expert: NMPCExpert):
        self.expert = expert
        self._homing = Homing(max_velocity_change_radps=homing_velocity_change(expert.config))
        self.last_solve_time_s = self.last_feedback_time_s = 0.0

    def reset(self) -> None:
        """Start an episode: cold NMPC."""
        self.expert.reset()
        self.last_solve_time_s = self.last_feedback_time_s = 0.0

    def home(self, qpos: np.ndarray, qvel: np.ndarray | None = None) -> np.ndarray:
        """Joint velocities (6,), rad/s, toward the home pose (joint space, no NMPC),
        rate-limited from the measured ``qvel``; the NMPC starts cold when homing ends."""
        self.expert.reset()
        self.last_solve_time_s = self.last_feedback_time_s = 0.0
        return self._homing.command(qpos, qvel)

    @property
    def last_status(self) -> str:
        """Status of the NMPC's last solve (``NMPCRecord.status``)."""
        return self.expert.last_record.status

    def _solve(self, obs: ParsedObservation, target: np.ndarray, mode: str, obj=None) -> np.ndarray:
        """One NMPC step toward ``target`` (7,) with the user's twist as the velocity
        reference, in weight mode ``mode``, keeping the line of sight to ``obj`` (3,), m
        (None: to ``target``), slower near a person's face and farther from the person
        (:mod:`policies.core.person`); records its times."""
        rows = obs.obstacles
        if obs.mouth is not None:
            rows = guard_person(self.expert, obs.ee_pos, rows)
        u = self.expert.solve(
            obs.qpos,
            target,
            obs.twist,
            mode=mode,
            occlusion_target_m=obj,
            obstacles=rows,
            fingers=obs.finger_qpos,
            qvel=obs.qvel,
        )
        self.last_solve_time_s, self.last_feedback_time_s = solve_times(self.expert)
        return u


class NMPCTeleopPolicy(_NMPCSide):
    """Pure teleoperation: the NMPC tracks the user's twist in the user's mode.

    Joystick modes 1, 2, 3 use the weight modes ``expert.config.joystick_modes``; the
    pose reference is the goal-free :class:`policies.core.references.HoldReference`. On a
    home request the arm goes home in joint space (:class:`policies.core.homing.Homing`).

    Args:
        expert: the NMPC this policy owns.
    """

    def __init__(self, expert: NMPCExpert):
        super().__init__(expert)
        #: Joystick mode -> NMPC weight mode, from ``expert.config.joystick_modes``.
        self.modes = dict(zip(Mode, expert.config.joystick_modes, strict=True))
        self._hold = HoldReference()

    def reset(self) -> None:
        """Start an episode: cold NMPC, no latched pose."""
        super().reset()
        self._hold.reset()

    def joint_velocities(self, obs: ParsedObservation, relatch: bool = False) -> np.ndarray:
        """Joint velocities (6,), rad/s, for one parsed observation.

        Args:
            obs: the parsed observation.
            relatch: latch the hold pose at the current pose first, so the NMPC follows
                the twist with no pull back toward the pose held since the last mode
                switch (the user's half of a policy blend).
        """
        if obs.home:
            return self.home(obs.qpos, obs.qvel)
        if relatch:
            self._hold.reset()
        target, obj = self._reference(obs)
        return self._solve(obs, target, self.modes[obs.mode], obj)

    def _reference(self, obs: ParsedObservation) -> tuple[np.ndarray, np.ndarray | None]:
        """Pose reference (7,) and line-of-sight object (3,) or None of one step: the
        hold pose, and no object (the line of sight to the hold pose)."""
        return self._hold(obs.ee_pos, obs.ee_quat, obs.mode), None

    def _predict(self, observation, deterministic):
        obs = parse_observation(observation)
        return np.append(self.joint_velocities(obs), obs.finger_vel)


class AutonomousPolicy(_NMPCSide):
    """Autonomous reaching with the NMPC toward a goal pose.

    Uses the pre-grasp funnel (:func:`policies.core.references.approach_target`) and the
    weight mode ``robot_mode``; the user's twist stays a weak reference, as in the
    thesis's autonomous mode. :meth:`predict` reaches ``desired_goal`` of the
    observation (the environment must reveal it: ``reveal_goal=True``).

    Args:
        expert: the NMPC this policy owns.
        approach: pre-grasp funnel settings.
        robot_mode: NMPC weight mode of the reach.
    """

    def __init__(
        self,
        expert: NMPCExpert,
        approach: ApproachConfig | None = None,
        robot_mode: str = "autonomous_fast",
    ):
        super().__init__(expert)
        self.approach = approach or ApproachConfig()
        self.robot_mode = robot_mode

    def with_approach(self, approach: ApproachConfig) -> AutonomousPolicy:
        """This side with another pre-grasp funnel (e.g. none: a straight reach), on the
        same NMPC and homing, so their warm start and memory are shared."""
        view = copy.copy(self)
        view.approach = approach
        return view

    def target(self, obs: ParsedObservation, goal: np.ndarray) -> np.ndarray:
        """Pose reference (7,) of the reach toward ``goal``."""
        return approach_target(obs.ee_pos, obs.ee_quat, goal, self.approach)

    def joint_velocities(self, obs: ParsedObservation, goal: np.ndarray) -> np.ndarray:
        """Joint velocities (6,), rad/s, of the reach toward ``goal`` (7,), keeping the
        camera's line of sight to the goal object (``NMPCExpert.occlusion_target``)."""
        obj = self.expert.occlusion_target(goal)
        return self._solve(obs, self.target(obs, goal), self.robot_mode, obj)

    def hold_still(self, obs: ParsedObservation, goal: np.ndarray) -> np.ndarray:
        """Joint velocities (6,), rad/s, that hold the arm still at ``goal`` (7,) while
        the hand works: the weight mode ``fingers`` (joint velocities toward zero), no
        twist reference, every constraint kept."""
        still = dataclasses.replace(obs, twist=np.zeros(6))
        return self._solve(still, goal, "fingers", self.expert.occlusion_target(goal))

    def _predict(self, observation, deterministic):
        """The reach of ``desired_goal``."""
        obs = parse_observation(observation)
        if obs.desired_goal is None:
            raise ValueError(
                "AutonomousPolicy needs 'desired_goal' (make the env with reveal_goal=True)"
            )
        if obs.home:
            u = self.home(obs.qpos, obs.qvel)
        else:
            u = self.joint_velocities(obs, obs.desired_goal)
        return np.append(u, 0.0)


class ThesisTeleopPolicy(NMPCTeleopPolicy):
    """Teleoperated reaching as in the thesis (section 5.2): in joystick mode 1 the
    NMPC tracks the user's linear twist with the mode-1 weights while its orientation
    reference is the goal's grasp orientation, so the controller turns the hand toward
    the grasp and the user need not switch modes. Modes 2 and 3 and homing are those
    of :class:`NMPCTeleopPolicy`; the line of sight kept is the goal object's.

    :meth:`predict` needs the goal as ``desired_goal`` (the env must reveal it:
    ``reveal_goal=True``; later a perceived grasp).

    Args:
        expert: the NMPC this policy owns; its ``config.joystick_modes`` give the
            weights (the thesis's with ``NMPCConfig.thesis()``).
    """

    def _reference(self, obs: ParsedObservation) -> tuple[np.ndarray, np.ndarray | None]:
        """The hold pose with, in mode 1, the goal's orientation; the goal object."""
        goal = obs.desired_goal
        if goal is None:
            raise ValueError(
                "ThesisTeleopPolicy needs 'desired_goal' (make the env with reveal_goal=True)"
            )
        target = self._hold(obs.ee_pos, obs.ee_quat, obs.mode)
        if obs.mode == Mode.POSITION:
            target[3:7] = goal[3:7]
        return target, self.expert.occlusion_target(goal)
