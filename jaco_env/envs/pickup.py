"""``JacoPickUp-v0``: grasp one of the objects on the table and lift it.

The env is a :class:`jaco_env.tasks.PickUpTask` with no operator. The scene is
``jaco_env/assets/scene_pickup.xml`` with the five objects as free bodies and the
KG-3 hand's worm gears; :mod:`jaco_env.tasks.pickup_scene` documents the physics
choices (masses, contacts, friction, the hand) and holds the scene, the hand and the
grasp bookkeeping, re-exported here.

Observation (Dict, float64):

- ``observation`` (28,), ``achieved_goal`` (7,) = EE pose and ``desired_goal`` (7,) = the
  goal object's grasp pose as in ``JacoReach-v0`` (:class:`jaco_env.envs.reach.JacoReachEnv`;
  the pose of the object at rest after reset, the perceived one with
  ``goal_source="camera"``);
- ``object_pose`` (7,): the goal object's body position (m) and quaternion (w first,
  w >= 0), from the simulator (a tracker's estimate stands here on a real rig);
- ``object_lift_m`` (1,): its height above its rest height (m);
- ``finger_contacts`` (3,): 1.0 where finger 1 (the thumb, alone on its side of the
  hand), finger 2 or finger 3 touches the goal object, else 0.0.

Action: as ``JacoReach-v0``: six joint velocities and one finger velocity (rad/s,
positive closes). The finger servos are velocity servos (kv 10: a stalled finger's
closing command above 0.1 rad/s saturates its 1 N m limit, the thumb's 2 N m above 0.2);
an idle finger command (|f| < 1e-3 rad/s) keeps the grip after a closing command (the
servos go on closing at :data:`FINGER_GRIP_RADPS`) and the fingers still after an
opening one (:class:`WormGearHand`), so a user can close the hand in mode 3 and lift in
mode 1.

Grasp and success: the goal object is *grasped* (``is_grasped``) when the thumb and at
least one of the two other fingers touch it (MuJoCo's contact list). ``is_success`` once
it has been held grasped with ``object_lift_m >= lift_height_m`` (0.10 m) for
``hold_time_s`` (1 s) without a break; it stays True while that holds.

``info``: ``is_success``, ``is_grasped``, ``object_lift_m``, ``lift_held_s`` (the
current unbroken time grasped at the lift height, s), ``object_dropped`` (the goal
object left the grasp while >= ``drop_height_m`` (0.02 m) above its rest height after
being lifted in it, latched until reset), ``objects_knocked_over`` (placed objects,
placement order, that tipped by more than 30 degrees or moved by more than 3 cm from
their rest pose before ever being grasped, latched), ``position_error_m`` and
``orientation_error_rad`` (EE to the true grasp pose), ``goal_object`` and
``target_object`` (its name), ``true_goal_pose`` (7,), ``goal_found``,
``objects_not_found``, ``time_s``, the safety flags (``JacoBaseEnv.safety_info``) and
the reward terms.

Reward (sum of named terms, each in ``info`` as ``reward_<name>``): dense:
``position`` = -EE position error (m) and ``orientation`` = -``orientation_weight`` x
orientation error (rad) to the grasp pose while the object is not grasped (0 once it
is), ``grasp`` = +0.5 while grasped, ``lift`` = +5 x min(lift, ``lift_height_m``) (m)
while grasped (up to +0.5): a grasped state is worth more than any reaching one, and a
lifted one more still. Sparse: ``success`` = -1 until ``is_success``, then 0.
``compute_reward(achieved, desired, info)`` gives the same from the goals and ``info``'s
``is_grasped``, ``object_lift_m`` and ``is_success`` (one ``info`` or a sequence of
them; HER), so ``compute_reward(achieved_goal, info["true_goal_pose"], info)`` is the
step's reward.

Reset: Kinova home plus seeded noise; ``n_objects`` objects placed upright at
seeded-random spots of the table (``TableScene.sample``: the goal object's grasp is
IK-checked reachable), then ``settle_steps`` physics steps with the arm held so they
rest in their contacts; the arm state and the clock are then restored. Everything is
deterministic under the seed. ``reset(options={"goal_object": name})`` makes object
``name`` the goal: the draw's first object swaps spots with it, or gives its spot up
to it (:attr:`PickUpScene.goal_object`); without the option the draw decides.

``goal_source="camera"`` works as in the other environments: the camera captures the
settled objects once at reset.

Args:
    reward_type: ``"dense"`` or ``"sparse"``.
    orientation_weight: metres of position error worth one radian (dense reward).
    n_objects: objects on the table (1-5); the goal is one of them.
    terminate_on_success: end the episode on success.
    lift_height_m: lift above the rest height that counts (m).
    hold_time_s: how long the lifted object must be held (s).
    drop_height_m: height above rest from which leaving the grasp counts as a drop (m).
    settle_steps: physics steps at reset that let the placed objects settle.
    **kwargs: forwarded to :class:`JacoBaseEnv` (control_dt, render_mode, ...).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from jaco_env.envs.jaco import JacoEnv
from jaco_env.operators import NoOperator
from jaco_env.tasks.pickup import PickUpTask
from jaco_env.tasks.pickup_scene import (
    FINGER_FRICTION_SOLIMP,
    FINGER_FRICTION_SOLREF,
    FINGER_FRICTIONLOSS_NM,
    FINGER_GRIP_RADPS,
    FINGER_IDLE_BELOW_RADPS,
    FINGER_PAD_GEOMS,
    FINGER_TORQUE_NM,
    KNOCK_MOVE_M,
    KNOCK_TILT_RAD,
    PAD_CONDIM,
    PAD_FRICTION,
    PAD_PRIORITY,
    PAD_SOLIMP,
    PAD_SOLREF,
    PICKUP_SCENE_XML,
    THUMB,
    THUMB_TORQUE_NM,
    PickUpScene,
    PickUpTracker,
    WormGearHand,
    check_pickup_keywords,
    configure_hand,
    is_grasp,
    load_pickup_model,
    settle_objects,
)


class JacoPickUpEnv(JacoEnv):
    """Grasp the goal object and lift it ``lift_height_m`` for ``hold_time_s``; the
    observation, action, grasp and success rules, ``info``, reward, reset and keywords
    are in the module docstring (:mod:`jaco_env.envs.pickup`)."""

    def __init__(
        self,
        reward_type: str = "dense",
        orientation_weight: float = 0.1,
        n_objects: int = 3,
        terminate_on_success: bool = False,
        lift_height_m: float = 0.10,
        hold_time_s: float = 1.0,
        drop_height_m: float = 0.02,
        settle_steps: int = 20,
        **kwargs: Any,
    ):
        task = PickUpTask(
            reward_type, orientation_weight, lift_height_m, hold_time_s, drop_height_m, settle_steps
        )
        super().__init__(task, NoOperator(n_objects, terminate_on_success), **kwargs)

    @property
    def rest_pose(self) -> dict[str, np.ndarray]:
        """Pose (7,) of each placed object once settled at reset."""
        return self.task.tracker.rest_pose

    def reward_terms(self, achieved_goal, desired_goal, info) -> dict[str, Any]:
        """Named reward terms of (batches of) achieved and desired goals (7,) and the
        ``info`` (one dict or a sequence of them) of the same steps."""
        return self.task.reward_terms(achieved_goal, desired_goal, info)

    def compute_reward(self, achieved_goal, desired_goal, info) -> Any:
        """Reward of (batches of) achieved and desired goals with their steps' ``info``,
        equal to ``step``'s."""
        return self.task.compute_reward(achieved_goal, desired_goal, info)


__all__ = [
    "FINGER_FRICTIONLOSS_NM",
    "FINGER_FRICTION_SOLIMP",
    "FINGER_FRICTION_SOLREF",
    "FINGER_GRIP_RADPS",
    "FINGER_IDLE_BELOW_RADPS",
    "FINGER_PAD_GEOMS",
    "FINGER_TORQUE_NM",
    "KNOCK_MOVE_M",
    "KNOCK_TILT_RAD",
    "PAD_CONDIM",
    "PAD_FRICTION",
    "PAD_PRIORITY",
    "PAD_SOLIMP",
    "PAD_SOLREF",
    "PICKUP_SCENE_XML",
    "THUMB",
    "THUMB_TORQUE_NM",
    "JacoPickUpEnv",
    "PickUpScene",
    "PickUpTracker",
    "WormGearHand",
    "check_pickup_keywords",
    "configure_hand",
    "is_grasp",
    "load_pickup_model",
    "settle_objects",
]
