"""``JacoPlace-v0``: pick the goal object up and set it down upright on a marked spot
of the table, open the hand and withdraw.

The env is a :class:`jaco_env.tasks.PlaceTask` with no operator, in the pick-up's
scene (``scene_place.xml``: ``scene_pickup.xml`` and the spot's marker;
:mod:`jaco_env.tasks.pickup_scene` documents the physics and the hand).

Observation (Dict, float64): those of ``JacoPickUp-v0`` (:mod:`jaco_env.envs.pickup`:
``observation``, ``achieved_goal`` = the EE pose, ``desired_goal`` = the goal object's
grasp pose, ``object_pose``, ``object_lift_m``, ``finger_contacts``, ``obstacles``) and
``place_target`` (3,): the spot's centre on the table top (m, base frame).

Action: as ``JacoPickUp-v0`` (six joint velocities and one finger velocity, rad/s).

Success (:class:`jaco_env.tasks.PlaceTask`): the goal object stands on the spot (its
centre within ``place_tolerance_m`` = 3 cm of the spot in the table plane, tilted under
``tilt_tolerance_deg`` = 10 deg, its base on the table, slower than 2 cm/s over 0.25 s), no finger
touches it and every hand geom is at least ``clearance_m`` = 5 cm from it. It holds
while that holds (``terminate_on_success`` ends the episode there).

``info``: ``is_success``, ``is_placed``, ``is_released``, ``placement_error_m``,
``object_tilt_rad``, ``hand_clearance_m`` (0 until placed and released; capped at
twice ``clearance_m``), ``place_target`` (3,), the pick-up's ``is_grasped``,
``object_lift_m``, ``object_dropped`` (left the grasp 2 cm or more above its rest
height, latched) and ``objects_knocked_over`` (the other objects, tipped or moved before
ever being grasped, latched), ``position_error_m`` and ``orientation_error_rad`` (EE to
the grasp pose at the object's rest pose), the names and poses, ``time_s``, the safety
flags and the reward terms.

Reward (named terms, each in ``info`` as ``reward_<name>``): dense: ``reach`` = -(EE
position error + ``orientation_weight`` x orientation error) to the grasp pose until the
object is grasped or placed, ``grasp`` = +0.5 while grasped, ``carry`` = -the object's
distance from the spot (m) while grasped, ``success`` = +1 on success. Sparse:
``success`` = -1 until success, then 0. ``compute_reward(achieved, desired, info)``
gives the same from the goals and ``info``.

Reset: as ``JacoPickUp-v0`` (the same objects and grasps for the same seed), then the
spot is drawn (:mod:`jaco_env.tasks.place`); ``reset(options={"goal_object": name})``
as there.

Args:
    reward_type: ``"dense"`` or ``"sparse"``.
    orientation_weight: metres of position error worth one radian (dense reward).
    n_objects: objects on the table (1-5); the goal is one of them.
    terminate_on_success: end the episode on success.
    place_tolerance_m, tilt_tolerance_deg, clearance_m, rest_speed_mps,
        spot_clearance_m, spot_min_travel_m, drop_height_m, settle_steps: see
        :class:`jaco_env.tasks.PlaceTask`.
    **kwargs: forwarded to :class:`JacoBaseEnv` (control_dt, render_mode, ...).
"""

from __future__ import annotations

from typing import Any

from jaco_env.envs.jaco import GoalRewardMixin, JacoEnv
from jaco_env.operators import NoOperator
from jaco_env.tasks.place import PlaceTask


class JacoPlaceEnv(GoalRewardMixin, JacoEnv):
    """Pick the goal object, set it upright on the spot, let go and withdraw; the
    observation, action, success rule, ``info``, reward and reset are in the module
    docstring (:mod:`jaco_env.envs.place`)."""

    def __init__(
        self,
        reward_type: str = "dense",
        orientation_weight: float = 0.1,
        n_objects: int = 3,
        terminate_on_success: bool = False,
        place_tolerance_m: float = 0.03,
        tilt_tolerance_deg: float = 10.0,
        clearance_m: float = 0.05,
        rest_speed_mps: float = 0.02,
        spot_clearance_m: float = 0.16,
        spot_min_travel_m: float = 0.20,
        drop_height_m: float = 0.02,
        settle_steps: int = 20,
        **kwargs: Any,
    ):
        task = PlaceTask(
            reward_type,
            orientation_weight,
            place_tolerance_m,
            tilt_tolerance_deg,
            clearance_m,
            rest_speed_mps,
            spot_clearance_m,
            spot_min_travel_m,
            drop_height_m,
            settle_steps,
        )
        super().__init__(task, NoOperator(n_objects, terminate_on_success), **kwargs)


__all__ = ["JacoPlaceEnv"]
