"""A joystick user in the loop: a simulated user model (or a person through
``jaco_env.users.adapters.PersonUser``) behind the thesis 3-axis joystick interface,
pursuing one of several candidate objects (``JacoTeleop-v0``, ``JacoSharedAutonomy-v0``;
:class:`jaco_env.envs.teleop.JacoTeleopEnv` documents the observation, reward and
``info``)."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from jaco_env.checks import integer
from jaco_env.envs.scene import OBJECT_NAMES
from jaco_env.operators.base import Operator
from jaco_env.robot import STATE_EE_POSE, STATE_LAYOUT, home_error
from jaco_env.users import make_user
from jaco_env.users.core import UserModel, UserView
from jaco_env.users.joystick import (
    JoystickCommand,
    JoystickConfig,
    JoystickInterface,
    neutral_command,
    vector_norm,
)

_QPOS = STATE_LAYOUT["qpos"]
_FINGERS = STATE_LAYOUT["finger_qpos"]
_EE_POS = STATE_LAYOUT["ee_pos"]
_EE_QUAT = STATE_LAYOUT["ee_quat"]
_EE_TWIST = STATE_LAYOUT["ee_twist"]


class JoystickOperator(Operator):
    """A user drives the EE through the joystick toward its goal among ``n_goals``
    candidates; the policy sees the candidates and the user's command (and the goal
    itself only with ``reveal_goal``). Success: the task is done on the user's goal; a
    wrong goal: it is done on another candidate.

    Args:
        user: name for :func:`jaco_env.users.make_user` or a ``UserModel`` instance.
        user_kwargs: keyword arguments for ``make_user`` (only with a name).
        n_goals: candidate objects on the table (1-5).
        reveal_goal: put the user's goal in the observation (oracle variant).
        dead_zone: joystick dead zone (fraction of full deflection).
        success_reward: reward of reaching the user's goal.
        wrong_goal_penalty: penalty of reaching another candidate.
        time_cost_per_s: time penalty per second.
        agreement_weight: weight of the agreement term per step.
        home_tolerance_rad: joint error under which the arm counts as home (rad).
    """

    #: Names of the reward terms, in ``info`` as ``reward_<name>``.
    REWARD_TERMS = ("success", "wrong_goal", "time", "agreement")

    def __init__(
        self,
        user: str | UserModel = "goal_directed",
        user_kwargs: dict[str, Any] | None = None,
        n_goals: int = 1,
        reveal_goal: bool = True,
        dead_zone: float = 0.05,
        success_reward: float = 1.0,
        wrong_goal_penalty: float = 1.0,
        time_cost_per_s: float = 0.1,
        agreement_weight: float = 0.01,
        home_tolerance_rad: float = 0.05,
    ):
        n_goals = integer("n_goals", n_goals, 1, len(OBJECT_NAMES))
        if isinstance(user, UserModel):
            if user_kwargs:
                raise ValueError("user_kwargs can only be given with a user name")
            self.user = user
        else:
            self.user = make_user(user, **(user_kwargs or {}))
        self.n_goals = int(n_goals)
        self.reveal_goal = bool(reveal_goal)
        self.interface = JoystickInterface(JoystickConfig(dead_zone=dead_zone))
        self.success_reward = float(success_reward)
        self.wrong_goal_penalty = float(wrong_goal_penalty)
        self.time_cost_per_s = float(time_cost_per_s)
        self.agreement_weight = float(agreement_weight)
        self.home_tolerance_rad = float(home_tolerance_rad)
        self._twist_scale = self.interface.config.twist_scale()
        self.candidate_goals = np.zeros((self.n_goals, 7))
        """True goal poses (n_goals, 7): what success and wrong goals are judged on."""
        self._goals_seen = self.candidate_goals
        self.command: JoystickCommand = neutral_command()
        self._stats: dict[str, float] = {}
        self._errors: tuple[np.ndarray, np.ndarray] = (np.zeros(0), np.zeros(0))

    def spaces(self) -> dict[str, spaces.Space]:
        env = self.env
        pose_n = env.pose_space(self.n_goals)
        obs_spaces = {
            "candidate_goals": spaces.Box(
                pose_n.low.ravel(), pose_n.high.ravel(), dtype=np.float64
            ),
            "user_command": spaces.Box(*self.interface.config.command_bounds(), dtype=np.float64),
        }
        if self.reveal_goal:
            obs_spaces["desired_goal"] = env.pose_space()
        obs_spaces.update(env.task.candidate_spaces(self.n_goals))
        return obs_spaces

    # -- the episode -----------------------------------------------------------------
    def reset(self) -> None:
        env = self.env
        env.objects, self.candidate_goals = env.task.place(self.n_goals, None)
        self._goals_seen = self.candidate_goals.view()
        self._goals_seen.flags.writeable = False
        env.observed = env.observe_goals(env.objects, self.candidate_goals)
        choices = env.task.goal_choices()  # None: any candidate can be the user's goal
        if choices is None:
            goal_index = int(env.np_random.integers(self.n_goals))
        else:
            goal_index = int(choices[int(env.np_random.integers(len(choices)))])
        self.interface.reset()
        self.user.reset(env.np_random, goal_index=goal_index, n_goals=self.n_goals, dt_s=env.dt)
        self._stats = dict.fromkeys(
            ("user_effort_s", "user_idle_time_s", "user_switch_time_s"), 0.0
        )
        self.command = neutral_command()
        self._user_turn(env.robot.state_vector())

    @property
    def observed_goals(self) -> np.ndarray:
        """``candidate_goals`` (n_goals, 7): the true poses, or the camera's view."""
        observed = self.env.observed
        return observed.poses if observed.perceived else self.candidate_goals

    def obs(self, state: np.ndarray) -> dict[str, np.ndarray]:
        goals = self.observed_goals
        obs = {
            "candidate_goals": goals.flatten(),
            "user_command": self.command.to_vector(),
        }
        if self.reveal_goal:
            obs["desired_goal"] = goals[self.user.goal_index].copy()
        obs.update(self.env.task.candidate_obs())
        return obs

    def evaluate(self, state: np.ndarray) -> dict[str, Any]:
        self._measure(state)
        done = self.env.task.candidates_done(state, self._errors)
        goal = self.user.goal_index
        wrong = any(done[:goal]) or any(done[goal + 1 :])
        return {"is_success": done[goal], "is_wrong_goal": wrong}

    def reward_terms(self, state: np.ndarray, outcome: dict[str, Any]) -> dict[str, float]:
        # self.command is still the one the step's action answered: the user's turn
        # comes after the scoring.
        return {
            "success": self.success_reward if outcome["is_success"] else 0.0,
            "wrong_goal": -self.wrong_goal_penalty if outcome["is_wrong_goal"] else 0.0,
            "time": -self.time_cost_per_s * self.env.dt,
            "agreement": self.agreement_weight * self._agreement(self.command, state),
        }

    def is_terminated(self, outcome: dict[str, Any]) -> bool:
        return outcome["is_success"] or outcome["is_wrong_goal"]

    def after_physics(self, state: np.ndarray, terminated: bool) -> None:
        if not terminated:
            self._user_turn(state)

    def info(self, state: np.ndarray) -> dict[str, Any]:
        env = self.env
        goal = self.user.goal_index
        pos, ori = self._errors
        command = self.command
        return {
            "true_goal_index": goal,
            "target_object": env.objects[goal],
            "goal_object": env.objects[goal],
            "true_goal_pose": self.candidate_goals[goal].copy(),
            "candidate_found": env.observed.found.copy(),
            "objects_not_found": env.observed.not_found,
            "position_error_m": float(pos[goal]),
            "orientation_error_rad": float(ori[goal]),
            "user_mode": int(command.mode),
            "home_request": bool(command.home_request),
            "mode_switches": int(self.interface.n_mode_switches),
            **self._stats,
            **env.task.candidate_info(goal),
        }

    def reset_outcome(self, state: np.ndarray) -> tuple[dict[str, Any], dict[str, float]]:
        self._measure(state)
        outcome = {"is_success": False, "is_wrong_goal": False}
        return outcome, dict.fromkeys(self.REWARD_TERMS, 0.0)

    # -- the user's turn -------------------------------------------------------------
    def user_view(self) -> UserView:
        """What the user perceives now."""
        robot = self.env.robot
        return self._user_view(robot.state_vector(), _read_only(robot.ee_rot))

    def _user_view(self, state: np.ndarray, ee_rot: np.ndarray) -> UserView:
        env = self.env
        return UserView(
            ee_pos=state[_EE_POS].copy(),
            ee_rot=ee_rot,
            ee_quat=state[_EE_QUAT].copy(),
            finger_qpos=state[_FINGERS].copy(),
            mode=self.interface.mode,
            candidate_goals=self._goals_seen,
            goal_index=self.user.goal_index,
            time_s=env._time_s,
            homing=self.interface.homing,
            grasp=env.task.needs_grasp,
            **env.task.user_view_extras(),
        )

    def _user_turn(self, state: np.ndarray) -> None:
        """Finish homing if the arm is home, let the user act, interpret the input."""
        interface = self.interface
        if interface.homing and self._is_home(state):
            interface.home_reached()
        # One read-only rotation for the user and the interface (the same EE2 frame).
        ee_rot = _read_only(self.env.robot.ee_rot)
        joystick_input = self.user.act(self._user_view(state, ee_rot))
        self.command = interface.step(joystick_input, ee_rot)
        dt = self.env.dt
        deflection = vector_norm(joystick_input.axes)
        stats = self._stats
        stats["user_effort_s"] += deflection * dt
        stats["user_idle_time_s"] += dt if deflection == 0.0 else 0.0
        stats["user_switch_time_s"] += dt if self.user.is_switching else 0.0

    def _is_home(self, state: np.ndarray) -> bool:
        err = home_error(state[_QPOS], self.env.robot.joint_limited)
        return bool(np.all(np.abs(err) < self.home_tolerance_rad))

    # -- measurements ----------------------------------------------------------------
    def _measure(self, state: np.ndarray) -> None:
        """Errors (m, rad) of the EE pose to every candidate, for this step's scoring
        and ``info`` (the user's goal may change in between; the EE does not)."""
        self._errors = self.env.goal_errors(state[STATE_EE_POSE], self.candidate_goals)

    def _agreement(self, command: JoystickCommand, state: np.ndarray) -> float:
        """Cosine between the achieved EE twist and the commanded one (normalised)."""
        if not any(command.twist.tolist()):  # no motion commanded (any() on floats is cheap)
            return 0.0
        wanted = command.twist / self._twist_scale
        achieved = state[_EE_TWIST] / self._twist_scale
        denom = vector_norm(wanted) * vector_norm(achieved)
        return float(wanted @ achieved / denom) if denom > 1e-12 else 0.0


def _read_only(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


__all__ = ["JoystickOperator"]
