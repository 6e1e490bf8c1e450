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

from jaco_env.envs.base import JacoBaseEnv
from jaco_env.envs.goals import ObservedGoals
from jaco_env.envs.pickup import (
    PICKUP_SCENE_XML,
    PickUpScene,
    PickUpTracker,
    WormGearHand,
    check_pickup_keywords,
    configure_hand,
    settle_objects,
)
from jaco_env.envs.scene import OBJECT_NAMES
from jaco_env.obstacles import obstacle_space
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

#: Body names of the hand's finger links, for the grasp test.
FINGER_BODIES = (("finger1", "finger1_tip"), ("finger2", "finger2_tip"), ("finger3", "finger3_tip"))

_QPOS = STATE_LAYOUT["qpos"]
_FINGERS = STATE_LAYOUT["finger_qpos"]
_EE_POS = STATE_LAYOUT["ee_pos"]
_EE_QUAT = STATE_LAYOUT["ee_quat"]
_EE_TWIST = STATE_LAYOUT["ee_twist"]

#: The tasks of the joystick envs.
TASKS = ("reach", "pickup")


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
      of the candidate objects, flattened row by row (goal i at ``7i:7i+7``): the true
      ones, or those perceived with ``goal_source="camera"``
      (:mod:`jaco_env.envs.goals`; a missed object's slot holds the EE pose at reset).
    - ``user_command`` (16,): ``jaco_env.users.COMMAND_LAYOUT``: user twist (6, base
      frame, [m/s; rad/s]), finger velocity (rad/s), mode one-hot (3), home request,
      raw axes (3), raw buttons (2).
    - ``desired_goal`` (7,): pose of the user's current goal, only if ``reveal_goal``.

    Action: Box(7) joint velocities (rad/s) + finger velocity, as in ``JacoReach-v0``.

    Reward (sum of named terms, each in ``info`` as ``reward_<name>``):

    - ``success``: ``success_reward`` at the step the user's goal is reached.
    - ``wrong_goal``: ``-wrong_goal_penalty`` at the step another candidate is reached.
    - ``time``: ``-time_cost_per_s * dt`` every step.
    - ``agreement``: ``agreement_weight`` x cosine between the EE twist achieved in the
      step and the user's commanded twist (each axis normalised by the joystick's full
      scale); 0 while the user commands no motion.

    With ``task="pickup"`` the scene is ``JacoPickUp-v0``'s (free objects, the worm-gear
    hand: :mod:`jaco_env.envs.pickup`) and the user's goal must be grasped and lifted:
    success is the goal object held ``lift_height_m`` up for ``hold_time_s``
    (``JacoPickUp-v0``'s rule), a wrong goal is another candidate picked up by the same
    rule. The simulated users reach, close the hand in mode 3, switch to mode 1 and
    lift (and open the hand on an object they no longer want). The observation gains
    ``candidate_contacts`` (3 n_goals: which finger, thumb first, touches each
    candidate) and ``candidate_lift_m``
    (n_goals: each candidate's height above its rest height, m), simulator truth;
    ``info`` gains ``is_grasped``, ``object_lift_m``, ``lift_held_s``,
    ``object_dropped`` (of the goal object) and ``objects_knocked_over``.

    Episode ends (terminated) on success or a wrong goal, both judged against the true
    grasp poses whatever the goal source; the simulated user, like a person, sees the
    real objects. ``info``: ``is_success``, ``is_wrong_goal``, ``true_goal_index`` and
    its ``target_object`` = ``goal_object``, its ``true_goal_pose`` (7,), errors to it
    (``position_error_m``, ``orientation_error_rad``), ``candidate_found`` (n_goals,
    bool: the slot holds a perceived object), ``objects_not_found``, ``user_mode``,
    ``home_request``, ``mode_switches``, ``user_effort_s`` (integral of the stick
    deflection norm), ``user_idle_time_s``, ``user_switch_time_s`` (time the user spent
    on mode switches), ``time_s``, the safety flags and the reward terms.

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
        task: ``"reach"`` (reach the grasp pose) or ``"pickup"`` (grasp and lift).
        lift_height_m: pick-up: the lift that counts (m).
        hold_time_s: pick-up: how long it must be held (s).
        drop_height_m: pick-up: a lift from which losing the object is a drop (m).
        settle_steps: pick-up: physics steps at reset that let the objects settle.
        **kwargs: forwarded to :class:`JacoBaseEnv`.
    """

    #: Names of the reward terms, in ``info`` as ``reward_<name>``.
    REWARD_TERMS = ("success", "wrong_goal", "time", "agreement")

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
        task: str = "reach",
        lift_height_m: float = 0.10,
        hold_time_s: float = 1.0,
        drop_height_m: float = 0.02,
        settle_steps: int = 20,
        **kwargs: Any,
    ):
        if task not in TASKS:
            raise ValueError(f"task must be one of {TASKS}, got {task!r}")
        self.task = task
        if task == "pickup":
            check_pickup_keywords(lift_height_m, hold_time_s, drop_height_m, settle_steps)
            self.scene_xml, self.scene_class = PICKUP_SCENE_XML, PickUpScene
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
        self.tracker: PickUpTracker | None = None
        self.hand: WormGearHand | None = None
        if task == "pickup":
            configure_hand(self.model)
            self.tracker = PickUpTracker(
                self.model, self.data, self.scene, lift_height_m, hold_time_s, drop_height_m
            )
            self.hand = WormGearHand()
            self.settle_steps = int(settle_steps)
            n = self.n_goals
            obs_spaces["candidate_contacts"] = spaces.Box(0.0, 1.0, (3 * n,), dtype=np.float64)
            obs_spaces["candidate_lift_m"] = spaces.Box(-3.0, 3.0, (n,), dtype=np.float64)
        obs_spaces["obstacles"] = obstacle_space()
        self.observation_space = spaces.Dict(obs_spaces)
        self.objects_move = task == "pickup"

        self._object_geoms = {
            n: np.flatnonzero(self.model.geom_bodyid == self.model.body(n).id) for n in OBJECT_NAMES
        }
        self._finger_bodies = [{self.model.body(b).id for b in bodies} for bodies in FINGER_BODIES]
        self._twist_scale = self.interface.config.twist_scale()
        self.objects: list[str] = []
        self.candidate_goals = np.zeros((self.n_goals, 7))
        """True grasp poses (n_goals, 7): what success and wrong goals are judged on."""
        self._goals_seen = self.candidate_goals
        self.observed: ObservedGoals | None = None
        """What the latest reset showed the assistant of the candidates."""
        self.command: JoystickCommand = neutral_command()
        self._stats: dict[str, float] = {}
        self._errors: tuple[np.ndarray, np.ndarray] = (np.zeros(0), np.zeros(0))

    # -- task ----------------------------------------------------------------------
    def _reset_task(self) -> None:
        self.objects, self.candidate_goals = self.sample_scene(self.n_goals)
        if self.tracker is not None:
            settle_objects(self.robot, self.settle_steps)
            yaw = self.scene.approach_yaw_rad
            self.candidate_goals = np.array([self.grasp_pose(n, yaw[n]) for n in self.objects])
            self.tracker.reset(self.objects)
            self.hand.reset()
        self._goals_seen = self.candidate_goals.view()
        self._goals_seen.flags.writeable = False
        self.observed = self.observe_goals(self.objects, self.candidate_goals)
        goal_index = int(self.np_random.integers(self.n_goals))
        self.interface.reset()
        self.user.reset(self.np_random, goal_index=goal_index, n_goals=self.n_goals, dt_s=self.dt)
        self._stats = dict.fromkeys(
            ("user_effort_s", "user_idle_time_s", "user_switch_time_s"), 0.0
        )
        self.command = neutral_command()
        self._user_turn(self.robot.state_vector())

    @property
    def observed_goals(self) -> np.ndarray:
        """``candidate_goals`` (n_goals, 7): the true poses, or the camera's view."""
        return self.observed.poses if self.observed.perceived else self.candidate_goals

    def _task_obs(self, state: np.ndarray) -> dict[str, np.ndarray]:
        goals = self.observed_goals
        obs = {
            "candidate_goals": goals.flatten(),
            "user_command": self.command.to_vector(),
        }
        if self.reveal_goal:
            obs["desired_goal"] = goals[self.user.goal_index].copy()
        if self.tracker is not None:
            rows = [OBJECT_NAMES.index(n) for n in self.objects]
            obs["candidate_contacts"] = self.tracker.contacts[rows].astype(float).ravel()
            obs["candidate_lift_m"] = np.array([self.tracker.lift_m(n) for n in self.objects])
        return obs

    def _evaluate(self, state: np.ndarray) -> dict[str, Any]:
        if self.tracker is not None:
            return self._evaluate_pickup(state, self._dt)
        reached = self._reached(state)
        goal = self.user.goal_index
        wrong = any(reached[:goal]) or any(reached[goal + 1 :])
        return {"is_success": reached[goal], "is_wrong_goal": wrong}

    def _evaluate_pickup(self, state: np.ndarray, dt: float) -> dict[str, Any]:
        """Pick-up: success on the goal object lifted and held, a wrong goal on another
        candidate lifted and held by the same rule."""
        tracker = self.tracker
        tracker.update(dt)
        self._measure(state)
        goal = self.user.goal_index
        wrong = any(tracker.lifted(n) for i, n in enumerate(self.objects) if i != goal)
        return {"is_success": tracker.lifted(self.objects[goal]), "is_wrong_goal": wrong}

    def _apply_action(self, action: np.ndarray) -> None:
        if self.hand is not None:
            action = action.copy()
            action[6] = self.hand.command(action[6])
        super()._apply_action(action)

    def _reward_terms(self, state: np.ndarray, outcome: dict[str, Any]) -> dict[str, float]:
        # self.command is still the one the step's action answered: the user's turn
        # comes after the scoring.
        return {
            "success": self.success_reward if outcome["is_success"] else 0.0,
            "wrong_goal": -self.wrong_goal_penalty if outcome["is_wrong_goal"] else 0.0,
            "time": -self.time_cost_per_s * self._dt,
            "agreement": self.agreement_weight * self._agreement(self.command, state),
        }

    def _is_terminated(self, outcome: dict[str, Any]) -> bool:
        return outcome["is_success"] or outcome["is_wrong_goal"]

    def _after_physics(self, state: np.ndarray, terminated: bool) -> None:
        if not terminated:
            self._user_turn(state)

    def _task_info(self, state: np.ndarray) -> dict[str, Any]:
        goal = self.user.goal_index
        pos, ori = self._errors
        command = self.command
        return {
            "true_goal_index": goal,
            "target_object": self.objects[goal],
            "goal_object": self.objects[goal],
            "true_goal_pose": self.candidate_goals[goal].copy(),
            "candidate_found": self.observed.found.copy(),
            "objects_not_found": self.observed.not_found,
            "position_error_m": float(pos[goal]),
            "orientation_error_rad": float(ori[goal]),
            "user_mode": int(command.mode),
            "home_request": bool(command.home_request),
            "mode_switches": int(self.interface.n_mode_switches),
            **self._stats,
            **(self._pickup_info(goal) if self.tracker is not None else {}),
        }

    def _pickup_info(self, goal: int) -> dict[str, Any]:
        out = self.tracker.outcome(self.objects[goal])
        del out["is_success"]  # the episode's own, from _evaluate
        return out

    def _reset_outcome(self, state: np.ndarray) -> tuple[dict[str, Any], dict[str, float]]:
        self._measure(state)
        if self.tracker is not None:
            self.tracker.update(0.0)
        outcome = {"is_success": False, "is_wrong_goal": False}
        return outcome, dict.fromkeys(self.REWARD_TERMS, 0.0)

    # -- the user's turn -----------------------------------------------------------
    def user_view(self) -> UserView:
        """What the user perceives now."""
        return self._user_view(self.robot.state_vector(), self._read_only(self.robot.ee_rot))

    def _user_view(self, state: np.ndarray, ee_rot: np.ndarray) -> UserView:
        return UserView(
            ee_pos=state[_EE_POS].copy(),
            ee_rot=ee_rot,
            ee_quat=state[_EE_QUAT].copy(),
            finger_qpos=state[_FINGERS].copy(),
            mode=self.interface.mode,
            candidate_goals=self._goals_seen,
            goal_index=self.user.goal_index,
            time_s=self._time_s,
            homing=self.interface.homing,
            grasp=self.require_grasp or self.tracker is not None,
            **(self._pickup_view() if self.tracker is not None else {}),
        )

    def _pickup_view(self) -> dict[str, Any]:
        held = self.tracker.in_hand()
        return {
            "task": "pickup",
            "held_lift_m": None if held is None else self.tracker.lift_m(held),
            "lift_height_m": self.tracker.lift_height_m,
            "held_index": None if held is None else self.objects.index(held),
        }

    @staticmethod
    def _read_only(array: np.ndarray) -> np.ndarray:
        array.flags.writeable = False
        return array

    def _user_turn(self, state: np.ndarray) -> None:
        """Finish homing if the arm is home, let the user act, interpret the input."""
        interface = self.interface
        if interface.homing and self._is_home(state):
            interface.home_reached()
        # One read-only rotation for the user and the interface (the same EE2 frame).
        ee_rot = self._read_only(self.robot.ee_rot)
        joystick_input = self.user.act(self._user_view(state, ee_rot))
        self.command = interface.step(joystick_input, ee_rot)
        dt = self._dt
        deflection = vector_norm(joystick_input.axes)
        stats = self._stats
        stats["user_effort_s"] += deflection * dt
        stats["user_idle_time_s"] += dt if deflection == 0.0 else 0.0
        stats["user_switch_time_s"] += dt if self.user.is_switching else 0.0

    def _is_home(self, state: np.ndarray) -> bool:
        err = home_error(state[_QPOS], self.robot.joint_limited)
        return bool(np.all(np.abs(err) < self.home_tolerance_rad))

    # -- measurements --------------------------------------------------------------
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

    def _measure(self, state: np.ndarray) -> None:
        """Errors (m, rad) of the EE pose to every candidate, for this step's scoring
        and ``info`` (the user's goal may change in between; the EE does not)."""
        self._errors = self.goal_errors(state[STATE_EE_POSE], self.candidate_goals)

    def _reached(self, state: np.ndarray) -> list[bool]:
        """Per candidate: its grasp pose is reached (and grasped, with require_grasp)."""
        self._measure(state)
        pos, ori = self._errors
        pos_tol, ori_tol = self.success_position_m, self.success_orientation_rad
        return [
            p < pos_tol and o < ori_tol and (not self.require_grasp or self.fingers_on(name) >= 2)
            for p, o, name in zip(pos.tolist(), ori.tolist(), self.objects, strict=True)
        ]

    def _agreement(self, command: JoystickCommand, state: np.ndarray) -> float:
        """Cosine between the achieved EE twist and the commanded one (normalised)."""
        if not any(command.twist.tolist()):  # no motion commanded (any() on floats is cheap)
            return 0.0
        wanted = command.twist / self._twist_scale
        achieved = state[_EE_TWIST] / self._twist_scale
        denom = vector_norm(wanted) * vector_norm(achieved)
        return float(wanted @ achieved / denom) if denom > 1e-12 else 0.0
