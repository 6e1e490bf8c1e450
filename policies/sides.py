"""The two sides of an arbitration, each an NMPC-driven policy with the SB3 ``predict``
protocol: the user's side, :class:`NMPCTeleopPolicy` (the teleoperation baseline), and
the robot's side, :class:`AutonomousPolicy` (the oracle baseline when it is given the
true goal)."""

from __future__ import annotations

import numpy as np

from jaco_env.users.joystick import Mode
from policies.homing import Homing
from policies.nmpc_expert import NMPCExpert
from policies.observation import ParsedObservation, is_episode_start, parse_observation
from policies.references import ApproachConfig, HoldReference, approach_target

__all__ = ["AutonomousPolicy", "NMPCTeleopPolicy", "solve_times"]


def solve_times(expert: NMPCExpert) -> tuple[float, float]:
    """``(preparation + feedback, feedback)`` of the expert's last call (s); 0 before
    the first. The feedback (QP) part is the latency after the state is measured."""
    rec = expert.last_record
    if rec is None:
        return 0.0, 0.0
    return rec.preparation_s + rec.feedback_s, rec.feedback_s


class _NMPCSide:
    """An NMPC that this policy owns (its warm start follows this policy's calls), the
    times of its last solve, and homing on the user's request.

    Attributes:
        last_solve_time_s: preparation + feedback of the last call (s; 0 when homing).
        last_feedback_time_s: feedback (QP) part of the last call (s).
    """

    def __init__(self, expert: NMPCExpert):
        self.expert = expert
        self._homing = Homing()
        self.last_solve_time_s = self.last_feedback_time_s = 0.0

    def reset(self) -> None:
        """Start an episode: cold NMPC."""
        self.expert.reset()
        self.last_solve_time_s = self.last_feedback_time_s = 0.0

    def home(self, qpos: np.ndarray) -> np.ndarray:
        """Joint velocities (6,), rad/s, toward the home pose (joint space, no NMPC); the
        NMPC starts cold when homing ends."""
        self.expert.reset()
        self.last_solve_time_s = self.last_feedback_time_s = 0.0
        return self._homing.command(qpos)

    @property
    def last_status(self) -> str:
        """Status of the NMPC's last solve (``NMPCRecord.status``)."""
        return self.expert.last_record.status

    def _solve(self, obs: ParsedObservation, target: np.ndarray, mode: str) -> np.ndarray:
        """One NMPC step toward ``target`` (7,) with the user's twist as the velocity
        reference, in weight mode ``mode``; records its times."""
        u = self.expert.solve(obs.qpos, target, obs.twist, mode=mode)
        self.last_solve_time_s, self.last_feedback_time_s = solve_times(self.expert)
        return u


class NMPCTeleopPolicy(_NMPCSide):
    """Pure teleoperation: the NMPC tracks the user's twist in the user's mode.

    Joystick modes 1, 2, 3 use the weight modes ``expert.config.joystick_modes``; the
    pose reference is the goal-free :class:`policies.references.HoldReference`. On a
    home request the arm goes home in joint space (:class:`policies.homing.Homing`).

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
            return self.home(obs.qpos)
        if relatch:
            self._hold.reset()
        target = self._hold(obs.ee_pos, obs.ee_quat, obs.mode)
        return self._solve(obs, target, self.modes[obs.mode])

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """SB3 protocol: ``(action (7,) float32, state)``."""
        if is_episode_start(episode_start):
            self.reset()
        obs = parse_observation(observation)
        u = self.joint_velocities(obs)
        return np.append(u, obs.finger_vel).astype(np.float32), state


class AutonomousPolicy(_NMPCSide):
    """Autonomous reaching with the NMPC toward a goal pose.

    Uses the pre-grasp funnel (:func:`policies.references.approach_target`) and the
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

    def target(self, obs: ParsedObservation, goal: np.ndarray) -> np.ndarray:
        """Pose reference (7,) of the reach toward ``goal``."""
        return approach_target(obs.ee_pos, obs.ee_quat, goal, self.approach)

    def joint_velocities(self, obs: ParsedObservation, goal: np.ndarray) -> np.ndarray:
        """Joint velocities (6,), rad/s, of the reach toward ``goal`` (7,)."""
        return self._solve(obs, self.target(obs, goal), self.robot_mode)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """SB3 protocol: ``(action (7,) float32, state)``; needs ``desired_goal``."""
        if is_episode_start(episode_start):
            self.reset()
        obs = parse_observation(observation)
        if obs.desired_goal is None:
            raise ValueError(
                "AutonomousPolicy needs 'desired_goal' (make the env with reveal_goal=True)"
            )
        u = self.home(obs.qpos) if obs.home else self.joint_velocities(obs, obs.desired_goal)
        return np.append(u, 0.0).astype(np.float32), state
