"""``JacoDrink-v0``: pick the cup up and bring its rim to a seated person's mouth,
upright, slowly near the face, and hold it there 2 s.

The env is a :class:`jaco_env.tasks.DrinkTask` with no operator, in the pick-up's scene
with a person beside the arm (``scene_drink.xml``; :mod:`jaco_env.tasks.pickup_scene`
documents the physics and the hand, :mod:`jaco_env.tasks.drink` the person and the
rules).

Observation (Dict, float64): those of ``JacoPickUp-v0`` (:mod:`jaco_env.envs.pickup`:
``observation``, ``achieved_goal`` = the EE pose, ``desired_goal`` = the cup's grasp
pose, ``object_pose``, ``object_lift_m``, ``finger_contacts``, ``obstacles``, whose last
two rows are the person's head and torso), ``mouth`` (3,): the mouth (m, base frame)
and ``face_direction`` (3,): the horizontal unit vector the face looks along.

Action: as ``JacoPickUp-v0`` (six joint velocities and one finger velocity, rad/s).

Success (:class:`jaco_env.tasks.DrinkTask`): the cup is held with its rim within
``mouth_tolerance_m`` = 2 cm of the mouth for ``hold_time_s`` = 2 s, it never tilted
``tilt_limit_deg`` = 15 deg or more while carried, nothing of the arm ever touched the
person (the rim at the lips is the one allowed contact) and it was not dropped. It holds
while the rim stays at the mouth (``terminate_on_success`` ends the episode there).

``info``: ``is_success``, ``rim_mouth_distance_m``, ``is_at_mouth``, ``drink_held_s``,
``object_tilt_rad``, ``carry_tilt_max_rad``, ``is_tilted``, ``face_distance_m`` (the
EE from the head's surface), the safety flags ``violation_face_speed`` (EE faster than
``face_speed_mps`` = 0.1 m/s within ``face_zone_m`` = 15 cm of the face) and
``violation_head_contact`` (this step), ``head_contacted`` (latched), ``mouth``, the
pick-up's ``is_grasped``, ``object_lift_m``, ``object_dropped`` and
``objects_knocked_over``, ``position_error_m`` and ``orientation_error_rad`` (EE to the
grasp pose at the cup's rest pose), the names and poses, ``time_s``, the arm's safety
flags and the reward terms.

Reward (named terms, each in ``info`` as ``reward_<name>``): dense: ``reach`` = -(EE
position error + ``orientation_weight`` x orientation error) to the grasp pose until the
cup is grasped, ``grasp`` = +0.5 while grasped, ``carry`` = -the rim's distance from the
mouth (m) while grasped, ``success`` = +1 on success. Sparse: ``success`` = -1 until
success, then 0. ``compute_reward(achieved, desired, info)`` gives the same.

Reset: as ``JacoPickUp-v0`` with the cup as the goal object (the same draws for the
same seed), then the person is drawn (:mod:`jaco_env.tasks.drink`);
``reset(options={"goal_object": name})`` takes only ``"cup"`` (the one object drunk from
upright: :data:`jaco_env.tasks.drink.RIMS`).

Args:
    reward_type: ``"dense"`` or ``"sparse"``.
    orientation_weight: metres of position error worth one radian (dense reward).
    n_objects: objects on the table (1-3; the person takes two obstacle rows).
    terminate_on_success: end the episode on success.
    mouth_tolerance_m, hold_time_s, tilt_limit_deg, face_zone_m, face_speed_mps,
        rim_gap_m, approach_m, drop_height_m, settle_steps: see
        :class:`jaco_env.tasks.DrinkTask`.
    **kwargs: forwarded to :class:`JacoBaseEnv` (control_dt, render_mode, ...).
"""

from __future__ import annotations

from typing import Any

from jaco_env.envs.jaco import GoalRewardMixin, JacoEnv
from jaco_env.operators import NoOperator
from jaco_env.tasks.drink import DrinkTask


class JacoDrinkEnv(GoalRewardMixin, JacoEnv):
    """Bring the cup's rim to the person's mouth and hold it there; the observation,
    action, success rule, ``info``, reward and reset are in the module docstring
    (:mod:`jaco_env.envs.drink`)."""

    def __init__(
        self,
        reward_type: str = "dense",
        orientation_weight: float = 0.1,
        n_objects: int = 3,
        terminate_on_success: bool = False,
        mouth_tolerance_m: float = 0.02,
        hold_time_s: float = 2.0,
        tilt_limit_deg: float = 15.0,
        face_zone_m: float = 0.15,
        face_speed_mps: float = 0.10,
        rim_gap_m: float = 0.012,
        approach_m: float = 0.20,
        drop_height_m: float = 0.02,
        settle_steps: int = 20,
        **kwargs: Any,
    ):
        task = DrinkTask(
            reward_type,
            orientation_weight,
            mouth_tolerance_m,
            hold_time_s,
            tilt_limit_deg,
            face_zone_m,
            face_speed_mps,
            rim_gap_m,
            approach_m,
            drop_height_m,
            settle_steps,
        )
        task.check_n_objects(n_objects)
        super().__init__(task, NoOperator(n_objects, terminate_on_success), **kwargs)


__all__ = ["JacoDrinkEnv"]
