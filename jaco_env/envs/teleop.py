"""``JacoTeleop-v0``: a simulated joystick user drives the arm to the object it wants.

The environment is the junction of the robot, the candidate objects and a user model
behind the thesis joystick interface; the policy under test is the assistant that
turns the user's command (in the observation) into joint velocities. ``JacoSharedAutonomy-v0``
(``shared_autonomy.py``) is the same junction with several candidates and a hidden goal.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from jaco_env.envs.base import OBJECT_NAMES, JacoBaseEnv
from jaco_env.robot import STATE_LAYOUT, home_error
from jaco_env.users import make_user
from jaco_env.users.joystick import (
    JoystickCommand,
    JoystickConfig,
    JoystickInterface,
    neutral_command,
)
from jaco_env.users.models import UserModel, UserView

#: Body names of the hand's finger links, for the grasp test.
FINGER_BODIES = (("finger1", "finger1_tip"), ("finger2", "finger2_tip"), ("finger3", "finger3_tip"))


class JacoTeleopEnv(JacoBaseEnv):
    """A simulated user drives the EE with the thesis 3-axis joystick.

    Each step: the action (the assistant's joint velocities) is applied; then the user
    sees the new state and moves the stick; the joystick interface turns that into the
    user's command, which the next observation carries. While the user's home request
    is active the interface ignores the stick until the arm is within
    ``home_tolerance_rad`` of the Kinova home pose (the assistant is expected to drive
    it there; :class:`policies.teleop.TeleopPolicy` does).

    Observation (Dict, float64):

    - ``observation`` (28,): robot state, ``jaco_env.robot.STATE_LAYOUT``.
    - ``candidate_goals`` (7 n_goals,): grasp poses (position m + quaternion w first)
      of the candidate objects, flattened row by row (goal i at ``7i:7i+7``).
    - ``user_command`` (16,): ``jaco_env.users.COMMAND_LAYOUT``: user twist (6, base
      frame, [m/s; rad/s]), finger velocity (rad/s), mode one-hot (3), home request,
      raw axes (3), raw buttons (2).
    - ``desired_goal`` (7,): pose of the user's current goal, only if ``reveal_goal``.

    Action: Box(7) joint velocities (rad/s) + finger velocity, as in ``JacoReach-v0``.

    Reward (sum of named terms, each in ``info`` as ``reward_<name>``):

    - ``success``: ``success_reward`` at the step the user's goal is reached.
    - ``wrong_goal``: ``-wrong_goal_penalty`` at the step another candidate is reached.
    - ``time``: ``-time_cost_per_s * control_dt`` every step.
    - ``agreement``: ``agreement_weight`` x cosine between the EE twist achieved in the
      step and the user's commanded twist (each axis normalised by the joystick's full
      scale); 0 while the user commands no motion.

    Episode ends (terminated) on success or a wrong goal. ``info`` also holds
    ``true_goal_index``, errors to the true goal, ``mode_switches``, ``user_effort_s``
    (integral of the stick deflection norm), ``user_idle_time_s``,
    ``user_switch_time_s`` (time the user spent on mode switches), the user's mode and
    home request, and the safety flags.

    Args:
        user: name for :func:`jaco_env.users.make_user` or a ``UserModel`` instance
            (e.g. a person through ``jaco_env.users.adapters.PersonUser``).
        user_kwargs: keyword arguments for ``make_user`` (only with a name).
        n_goals: candidate objects on the table (1-5); the user's goal is one of them.
        reveal_goal: put the user's goal in the observation (oracle variant).
        require_grasp: success also needs at least two fingers in contact with the
            goal object (the user closes the hand in mode 3).
        dead_zone: joystick dead zone (fraction of full deflection).
        success_reward: reward of reaching the user's goal.
        wrong_goal_penalty: penalty of reaching another candidate.
        time_cost_per_s: time penalty per second.
        agreement_weight: weight of the agreement term per step.
        home_tolerance_rad: joint error under which the arm counts as home (rad).
        success_position_m: position tolerance of a reach (m); 2 cm suits the hand.
        success_orientation_deg: orientation tolerance of a reach (degrees).
        **kwargs: forwarded to :class:`JacoBaseEnv`.
    """

    def __init__(
        self,
        user: str | UserModel = "goal_directed",
        user_kwargs: dict[str, Any] | None = None,
        n_goals: int = 1,
        reveal_goal: bool = True,
        require_grasp: bool = False,
        dead_zone: float = 0.05,
        success_reward: float = 1.0,
        wrong_goal_penalty: float = 1.0,
        time_cost_per_s: float = 0.1,
        agreement_weight: float = 0.01,
        home_tolerance_rad: float = 0.05,
        success_position_m: float = 0.02,
        success_orientation_deg: float = 10.0,
        **kwargs: Any,
    ):
        super().__init__(
            success_position_m=success_position_m,
            success_orientation_deg=success_orientation_deg,
            **kwargs,
        )
        if not 1 <= int(n_goals) <= len(OBJECT_NAMES):
            raise ValueError(f"n_goals must be in 1..{len(OBJECT_NAMES)}, got {n_goals}")
        if isinstance(user, UserModel):
            if user_kwargs:
                raise ValueError("user_kwargs can only be given with a user name")
            self.user = user
        else:
            self.user = make_user(user, **(user_kwargs or {}))
        self.n_goals = int(n_goals)
        self.reveal_goal = bool(reveal_goal)
        self.require_grasp = bool(require_grasp)
        self.interface = JoystickInterface(JoystickConfig(dead_zone=dead_zone))
        self.success_reward = float(success_reward)
        self.wrong_goal_penalty = float(wrong_goal_penalty)
        self.time_cost_per_s = float(time_cost_per_s)
        self.agreement_weight = float(agreement_weight)
        self.home_tolerance_rad = float(home_tolerance_rad)

        obs_spaces = {
            "observation": spaces.Box(*self.robot.state_bounds(), dtype=np.float64),
            "candidate_goals": spaces.Box(
                self.pose_space(self.n_goals).low.ravel(),
                self.pose_space(self.n_goals).high.ravel(),
                dtype=np.float64,
            ),
            "user_command": spaces.Box(*self.interface.config.command_bounds(), dtype=np.float64),
        }
        if self.reveal_goal:
            obs_spaces["desired_goal"] = self.pose_space()
        self.observation_space = spaces.Dict(obs_spaces)

        self._object_geoms = {
            n: np.flatnonzero(self.model.geom_bodyid == self.model.body(n).id) for n in OBJECT_NAMES
        }
        self._finger_bodies = [{self.model.body(b).id for b in bodies} for bodies in FINGER_BODIES]
        self.objects: list[str] = []
        self.candidate_goals = np.zeros((self.n_goals, 7))
        self.command: JoystickCommand = neutral_command()
        self._stats: dict[str, float] = {}

    # -- Gymnasium API -------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._reset_robot()
        self.objects, self.candidate_goals = self.sample_scene(self.n_goals)
        goal_index = int(self.np_random.integers(self.n_goals))
        self.interface.reset()
        self.user.reset(
            self.np_random, goal_index=goal_index, n_goals=self.n_goals, dt_s=self.control_dt
        )
        self._stats = dict.fromkeys(
            ("user_effort_s", "user_idle_time_s", "user_switch_time_s"), 0.0
        )
        self.command = neutral_command()
        self._user_turn()
        obs = self._get_obs()
        return obs, self._get_info(obs, dict.fromkeys(self._term_names(), 0.0))

    def step(self, action):
        a = self._check_action(action)
        commanded = self.command
        self._apply_action(a)
        reached = self._reached()
        goal = self.user.goal_index
        success = bool(reached[goal])
        wrong = bool(np.any(np.delete(reached, goal)))
        terms = {
            "success": self.success_reward if success else 0.0,
            "wrong_goal": -self.wrong_goal_penalty if wrong else 0.0,
            "time": -self.time_cost_per_s * self.control_dt,
            "agreement": self.agreement_weight * self._agreement(commanded),
        }
        if not (success or wrong):
            self._user_turn()
        obs = self._get_obs()
        info = self._get_info(obs, terms)
        info["is_success"], info["is_wrong_goal"] = success, wrong
        reward = float(sum(terms.values()))
        return obs, reward, success or wrong, False, info

    # -- the user's turn -----------------------------------------------------------
    def user_view(self) -> UserView:
        """What the user perceives now."""
        r = self.robot
        goal = self.user.goal_index
        return UserView(
            ee_pos=r.ee_pos,
            ee_rot=r.ee_rot,
            ee_quat=r.ee_quat,
            finger_qpos=r.finger_qpos,
            mode=self.interface.mode,
            goal=self.candidate_goals[goal].copy(),
            candidate_goals=self.candidate_goals.copy(),
            goal_index=goal,
            time_s=self._time_s,
            homing=self.interface.homing,
            grasp=self.require_grasp,
        )

    def _user_turn(self) -> None:
        """Finish homing if the arm is home, let the user act, interpret the input."""
        if self.interface.homing and self._is_home():
            self.interface.home_reached()
        joystick_input = self.user.act(self.user_view())
        self.command = self.interface.step(joystick_input, self.robot.ee_rot)
        dt = self.control_dt
        deflection = float(np.linalg.norm(joystick_input.axes))
        self._stats["user_effort_s"] += deflection * dt
        self._stats["user_idle_time_s"] += dt if deflection == 0.0 else 0.0
        self._stats["user_switch_time_s"] += dt if self.user.is_switching else 0.0

    def _is_home(self) -> bool:
        err = home_error(self.robot.qpos, self.robot.joint_limited)
        return bool(np.all(np.abs(err) < self.home_tolerance_rad))

    # -- task ----------------------------------------------------------------------
    def fingers_on(self, name: str) -> int:
        """Number of fingers (0-3) in contact with object ``name``."""
        geoms = self._object_geoms[name]
        touching: set[int] = set()
        body = self.model.geom_bodyid
        for c in self.data.contact[: self.data.ncon]:
            pair = (c.geom1, c.geom2)
            if pair[0] in geoms or pair[1] in geoms:
                other = int(body[pair[1] if pair[0] in geoms else pair[0]])
                touching.update(i for i, f in enumerate(self._finger_bodies) if other in f)
        return len(touching)

    def _reached(self) -> np.ndarray:
        """Per candidate: its grasp pose is reached (and grasped, with require_grasp)."""
        reached = np.asarray(self.is_reached(self.ee_pose(), self.candidate_goals), dtype=bool)
        if self.require_grasp:
            grasped = np.array([self.fingers_on(n) >= 2 for n in self.objects])
            reached &= grasped
        return reached

    def _agreement(self, command: JoystickCommand) -> float:
        """Cosine between the achieved EE twist and the commanded one (normalised)."""
        cfg = self.interface.config
        scale = np.repeat([cfg.max_linear_speed_mps, cfg.max_angular_speed_rps], 3)
        wanted = command.twist / scale
        if not np.any(wanted):
            return 0.0
        achieved = self.robot.ee_twist / scale
        denom = float(np.linalg.norm(wanted) * np.linalg.norm(achieved))
        return float(wanted @ achieved / denom) if denom > 1e-12 else 0.0

    @staticmethod
    def _term_names() -> tuple[str, ...]:
        return ("success", "wrong_goal", "time", "agreement")

    def _get_obs(self) -> dict[str, np.ndarray]:
        obs = {
            "observation": self.robot.state_vector(),
            "candidate_goals": self.candidate_goals.flatten(),
            "user_command": self.command.to_vector(),
        }
        if self.reveal_goal:
            obs["desired_goal"] = self.candidate_goals[self.user.goal_index].copy()
        return obs

    def _get_info(self, obs: dict[str, np.ndarray], terms: dict[str, float]) -> dict[str, Any]:
        goal = self.user.goal_index
        state = obs["observation"]
        achieved = state[STATE_LAYOUT["ee_pos"].start : STATE_LAYOUT["ee_quat"].stop]
        pos, ori = self.goal_errors(achieved, self.candidate_goals[goal])
        info: dict[str, Any] = {
            "is_success": False,
            "is_wrong_goal": False,
            "true_goal_index": goal,
            "target_object": self.objects[goal],
            "position_error_m": float(pos),
            "orientation_error_rad": float(ori),
            "user_mode": int(self.command.mode),
            "home_request": bool(self.command.home_request),
            "mode_switches": int(self.interface.n_mode_switches),
            **self._stats,
            "time_s": self._time_s,
        }
        info.update(self.safety_info(state))
        for name in self._term_names():
            info[f"reward_{name}"] = float(terms[name])
        return info
