"""``JacoTeleop-v0``: a simulated joystick user drives the arm to the object it wants.

The environment is the junction of the robot, the candidate objects and a user model
behind the thesis joystick interface; the policy under test is the assistant that
turns the user's command (in the observation) into joint velocities. ``JacoSharedAutonomy-v0``
(``shared_autonomy.py``) is the same junction with several candidates and a hidden goal.
"""

from __future__ import annotations

from typing import Any

from jaco_env.envs.jaco import FINGER_BODIES, JacoEnv
from jaco_env.operators import JoystickOperator
from jaco_env.tasks import DrinkTask, PickUpTask, PlaceTask, ReachTask
from jaco_env.users.core import UserModel

#: The tasks of the joystick envs.
TASKS = ("reach", "pickup", "place", "drink")


class JacoTeleopEnv(JacoEnv):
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

    With ``task="place"`` the scene is ``JacoPlace-v0``'s (the pick-up's and a target
    spot: :mod:`jaco_env.envs.place`): success is the goal object set on the spot,
    released and cleared (``JacoPlace-v0``'s rule), a wrong goal another candidate set
    there. The observation gains the pick-up's entries and ``place_target`` (3,);
    ``info`` the place entries of the goal object (``is_placed``, ``is_released``,
    ``placement_error_m``, ``object_tilt_rad``, ``hand_clearance_m``). The
    goal-directed user carries the object over the spot, sets it down, opens the hand
    and withdraws.

    With ``task="drink"`` the scene is ``JacoDrink-v0``'s (the pick-up's and a seated
    person: :mod:`jaco_env.envs.drink`): success is the goal's rim held at the mouth
    (``JacoDrink-v0``'s rule). The observation gains the pick-up's entries, ``mouth``
    and ``face_direction`` (3,); ``info`` the drink entries of the goal object
    (``rim_mouth_distance_m``, ``drink_held_s``, ``carry_tilt_max_rad``, the flags
    ``violation_face_speed`` and ``violation_head_contact``, ...). The goal-directed
    user lifts the cup, turns the hand to the drink pose, carries the rim out in front
    of the mouth and brings it in slowly.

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
        task: ``"reach"`` (reach the grasp pose), ``"pickup"`` (grasp and lift),
            ``"place"`` (set the goal object on the spot: ``JacoPlace-v0``'s rule) or
            ``"drink"`` (bring the cup's rim to the person's mouth: ``JacoDrink-v0``'s
            rule; at most three goals, the person takes two obstacle rows).
        lift_height_m: pick-up: the lift that counts (m).
        hold_time_s: pick-up: how long it must be held (s).
        drop_height_m: pick-up: a lift from which losing the object is a drop (m).
        settle_steps: pick-up: physics steps at reset that let the objects settle.
        **kwargs: forwarded to :class:`jaco_env.envs.base.JacoBaseEnv`.

    The env is a :class:`jaco_env.tasks.ReachTask` (``task="reach"``) or
    :class:`jaco_env.tasks.PickUpTask` (``task="pickup"``) or
    :class:`jaco_env.tasks.PlaceTask` (``task="place"``) or
    :class:`jaco_env.tasks.DrinkTask` (``task="drink"``) with a
    :class:`jaco_env.operators.JoystickOperator`, assembled by :class:`JacoEnv`;
    ``env.task`` is the task object (``env.task.name`` its name).
    """

    #: Names of the reward terms, in ``info`` as ``reward_<name>``.
    REWARD_TERMS = JoystickOperator.REWARD_TERMS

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
        if task == "place":
            parts_task = PlaceTask(drop_height_m=drop_height_m, settle_steps=settle_steps)
        elif task == "drink":
            parts_task = DrinkTask(drop_height_m=drop_height_m, settle_steps=settle_steps)
            parts_task.check_n_objects(n_goals)
        elif task == "pickup":
            parts_task = PickUpTask(
                lift_height_m=lift_height_m,
                hold_time_s=hold_time_s,
                drop_height_m=drop_height_m,
                settle_steps=settle_steps,
            )
        else:
            parts_task = ReachTask(require_grasp=require_grasp)
        operator = JoystickOperator(
            user,
            user_kwargs,
            n_goals,
            reveal_goal,
            dead_zone,
            success_reward,
            wrong_goal_penalty,
            time_cost_per_s,
            agreement_weight,
            home_tolerance_rad,
        )
        super().__init__(
            parts_task,
            operator,
            success_position_m=success_position_m,
            success_orientation_deg=success_orientation_deg,
            **kwargs,
        )


__all__ = ["FINGER_BODIES", "TASKS", "JacoTeleopEnv"]
