"""The NMPC expert for the drink task (``JacoDrink-v0``): the pick-up expert's approach,
grasp and lift, then the carry to the person, the slow approach of the mouth and the
hold, with every NMPC constraint (ground, speed, joints, line of sight, obstacles: the
other objects and the person's head and torso) on throughout.

:class:`DrinkExpert` drives one episode at a time; its phases, each a reference for the
one NMPC (:class:`policies.nmpc.NMPCExpert`):

- ``approach``, ``close``: :class:`policies.assist.grasping.PickUpExpert`'s;
- ``lift``: straight up from where the grasp closed, until the cup is up at the carry
  height (its base ``carry_clearance_m`` over the tallest other object,
  :func:`policies.assist.placing.carry_height`);
- ``carry``: the drink pose (:func:`jaco_env.tasks.drink.drink_pose`, the cup's rim
  ``rim_gap_m`` in front of the mouth) drawn back ``stand_off_m`` along the face's
  direction (first ``via_out_m``, in front of the face, where the straight way would
  pass near the head), until
  the EE is within ``carry_position_m`` and ``carry_orientation_deg`` of it; the lift's
  and the carry's reference moves toward its goal at ``lift_speed_mps`` and
  ``turn_speed_radps``;
- ``offer``: the drink pose itself, the EE speed capped at ``near_face_speed_mps``;
- ``hold``: the same pose, once the rim is within ``at_mouth_m`` of the mouth, held.

Every target is shifted by where the cup sits in the hand, measured every step from
``object_pose`` (the EE goes where it puts the cup's centre at the drink pose's), and
the cup in the hand is left out of the obstacle rows (the grasp holds it; the arm
keeps clear of the other objects and the person). Whenever the EE is within
``slow_zone_m`` of the head's surface (the task's 15 cm and a margin for the servos'
lag), the NMPC's applied command is capped at ``near_face_speed_mps``
(:meth:`policies.nmpc.NMPCExpert.cap_ee_speed`), whatever the phase. The line of sight
follows the cup from the carry on. A grasp lost in the lift (the cup out of the hand
and below ``drop_height_m``) starts the pick over, as the pick-up expert does; lost
later, it ends in ``lost``: the hand opens and the arm holds still.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from jaco_env.kinematics import quat_angle
from jaco_env.robot import STATE_LAYOUT
from jaco_env.tasks.drink import HEAD_RADIUS_M, PERSON_ROWS, drink_pose
from jaco_env.tasks.drink_scene import rim_point
from jaco_env.tasks.pickup_scene import is_grasp
from policies.assist.grasping import PickUpConfig, PickUpExpert
from policies.assist.placing import PlaceConfig, _without_held, carry_height
from policies.core.observation import finite_entry, obstacle_rows, require_keys
from policies.core.person import (
    NEAR_FACE_SPEED_MPS,
    NEAR_FACE_ZONE_M,
    cap_near_face,
    head_centre,
    with_person_margin,
)
from policies.core.policy import Policy
from policies.nmpc import ModeWeights, NMPCConfig, NMPCExpert

__all__ = ["DRINK_PHASES", "UPRIGHT_WEIGHTS", "DrinkConfig", "DrinkExpert"]

#: The weights of the lift, the carry and the offer: ``autonomous_fast``'s with the
#: orientation's a hundred times heavier, so that the NMPC keeps the cup upright rather than
#: trade its tilt for position (with the preset's weights the hand tilted up to 9 deg
#: where the obstacle rows bent the carry's path, tuning seed 300009).
UPRIGHT_WEIGHTS = ModeWeights.from_blocks(1.0, 100.0, 2e-2, 5e-3, 1e-4, 1.0, 100.0)
#: The phases, in task order (``lost``: the grasp was lost on the way).
DRINK_PHASES = ("approach", "close", "lift", "carry", "offer", "hold", "lost")
_PICK = ("approach", "close")


@dataclass(frozen=True)
class DrinkConfig:
    """When each phase ends, and what it commands."""

    object_name: str = "cup"
    """The object drunk from (its rim, :data:`jaco_env.tasks.drink.RIMS`)."""
    carry_clearance_m: float = 0.04
    """The cup's base passes this high over every other object (m) ..."""
    carry_min_m: float = 0.10
    """... and at least this high over its rest height (m) before the carry."""
    via_clear_m: float = 0.12
    """Where the straight way from the lift to the carry's pose passes within this
    distance (m) of the head's surface (a cup beside the person: the way swept the hand
    and the cup past the head), the carry goes first to ..."""
    via_out_m: float = 0.25
    """... the drink pose this far out along the face's direction (m) ..."""
    via_near_m: float = 0.05
    """... until the EE is this near it (m) ..."""
    stand_off_m: float = 0.16
    """... then to the drink pose this far out (m)."""
    lift_speed_mps: float = 0.12
    """The lift's and the carry's reference moves at most this fast (m/s) ..."""
    turn_speed_radps: float = 0.6
    """... and turns at most this fast (rad/s): the NMPC tracks a near pose and keeps
    the hand upright (a jump to the far pose traded up to 31 deg of tilt for position)."""
    offer_speed_mps: float = 0.05
    """The offer's reference moves this fast toward the mouth (m/s)."""
    carry_position_m: float = 0.02
    """The carry ends this near its pose (m) ..."""
    carry_orientation_deg: float = 5.0
    """... and this near its orientation (deg)."""
    rim_gap_m: float = 0.012
    """The rim's distance in front of the mouth at the drink pose (m)."""
    at_mouth_m: float = 0.016
    """The offer becomes the hold once the rim is this near the mouth (m)."""
    slow_zone_m: float = NEAR_FACE_ZONE_M
    """Within this distance (m) of the head's surface the EE speed is capped ..."""
    near_face_speed_mps: float = NEAR_FACE_SPEED_MPS
    """... at this (m/s; the task's bound is 0.1)."""
    drop_height_m: float = 0.02
    """A grasp lost with the cup below this lift (m): the pick starts over in the lift,
    and it ends in ``lost`` later."""
    finger_velocity_radps: float = 1.0
    """Finger command while holding (+) and opening (-), rad/s."""

    def __post_init__(self):
        for name, value in vars(self).items():
            if name != "object_name" and not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value}")


class DrinkExpert(Policy):
    """Autonomous drink with the NMPC (SB3 ``predict``), one episode at a time.

    Args:
        control_dt: the env's control period (s).
        config: the drink phases' settings.
        pick_config: the pick-up phases' settings (:class:`PickUpConfig`).
        nmpc_config: the NMPC's configuration (default ``NMPCConfig()`` at
            ``control_dt`` keeping the whole arm out of the person,
            ``whole_arm_slots``).
        expert: an existing NMPC to drive instead of building one.
    """

    def __init__(
        self,
        control_dt: float = 0.05,
        config: DrinkConfig | None = None,
        pick_config: PickUpConfig | None = None,
        nmpc_config: NMPCConfig | None = None,
        expert: NMPCExpert | None = None,
    ):
        self.config = config if config is not None else DrinkConfig()
        cfg = self.config
        self._carry = PlaceConfig(
            carry_clearance_m=cfg.carry_clearance_m, carry_min_m=cfg.carry_min_m
        )
        if pick_config is None:  # lift over the other objects before the carry
            top = self._carry.carry_max_m
            pick_config = PickUpConfig(lift_height_m=top, lifted_m=top)
        if expert is None and nmpc_config is None:  # the person is as high as the arm
            nmpc_config = NMPCConfig(control_dt_s=control_dt, whole_arm_slots=PERSON_ROWS)
        self.pick = PickUpExpert(control_dt, pick_config, nmpc_config, expert)
        self.expert = self.pick.expert
        self.dt = float(control_dt)
        self.reset()

    def reset(self) -> None:
        """Start an episode: cold NMPC, first approach."""
        self.pick.reset()
        self.phase = "approach"
        self._phase_steps = 0
        self._ref: np.ndarray | None = None
        self._lift_goal: np.ndarray | None = None
        self._via_done: bool | None = None
        self.phase_log: list[str] = []

    def _enter(self, phase: str) -> None:
        self.phase, self._phase_steps = phase, 0
        if phase == "lift":
            self._ref, self._lift_goal = None, None

    def _predict(self, observation, deterministic):
        """The action (7,) for one ``JacoDrink-v0`` observation.

        Raises:
            TypeError, KeyError: not a dict, or an entry of ``JacoDrink-v0`` missing.
            ValueError: a batch of more than one, or malformed entries.
        """
        keys = ("observation", "desired_goal", "finger_contacts", "object_lift_m")
        keys = (*keys, "object_pose", "mouth", "face_direction")
        require_keys(observation, keys, "DrinkExpert.predict")
        for key in keys:
            finite_entry(observation, key)
        self._cap_near_face(observation)
        if self.phase in _PICK:
            u = self.pick._predict(observation, deterministic)
            if self.pick.phase in ("lift", "hold"):  # grasped: the lift is this expert's
                self._enter("lift")
            else:
                self.phase = self.pick.phase
            self.phase_log.append(self.phase)
            return u
        if self.phase == "lift" and self._grasp_lost(observation):  # start the pick over
            self.pick._start_over()
            self._enter("approach")
            u = self.pick._predict(observation, deterministic)
            self.phase_log.append(self.phase)
            return u
        u = self._drink(observation)
        self._phase_steps += 1
        self.phase_log.append(self.phase)
        return u

    def _cap_near_face(self, observation) -> None:
        """Cap the NMPC's EE speed while the EE is within ``slow_zone_m`` of the head
        (:func:`policies.core.person.cap_near_face`)."""
        ee = np.asarray(observation["observation"], dtype=float)[STATE_LAYOUT["ee_pos"]]
        cfg = self.config
        cap_near_face(
            self.expert, ee, obstacle_rows(observation), cfg.slow_zone_m, cfg.near_face_speed_mps
        )

    def target(self, observation) -> np.ndarray:
        """The drink pose (7,) for the cup as it sits in the hand now (module
        docstring), before the carry's stand-off."""
        cfg = self.config
        robot = np.asarray(observation["observation"], dtype=float)
        mouth = np.asarray(observation["mouth"], dtype=float).reshape(3)
        face = np.asarray(observation["face_direction"], dtype=float).reshape(3)
        obj = np.asarray(observation["object_pose"], dtype=float).reshape(7)[:3]
        pose = drink_pose(mouth, face, cfg.object_name, 0.0, cfg.rim_gap_m)  # at the centre
        pose[:3] += robot[STATE_LAYOUT["ee_pos"]] - obj  # where the cup sits in the hand
        return pose

    def _drink(self, observation) -> np.ndarray:
        """The command of the lift, carry, offer, hold and lost phases."""
        cfg = self.config
        robot = np.asarray(observation["observation"], dtype=float)
        obj = np.asarray(observation["object_pose"], dtype=float).reshape(7)[:3]
        lift = float(np.asarray(observation["object_lift_m"], dtype=float).reshape(-1)[0])
        face = np.asarray(observation["face_direction"], dtype=float).reshape(3)
        qpos = robot[STATE_LAYOUT["qpos"]]
        ee_pos, ee_quat = robot[STATE_LAYOUT["ee_pos"]], robot[STATE_LAYOUT["ee_quat"]]
        if self.phase != "lost" and self._grasp_lost(observation):
            self._enter("lost")
        if self._ref is None:
            self._ref = np.r_[ee_pos, ee_quat]
        if self.phase == "lift":
            rows = obstacle_rows(observation)
            if rows is not None:
                rows = rows[: rows.shape[0] - PERSON_ROWS]
            height = carry_height(rows, obj, self._carry)
            if self._lift_goal is None:
                rise = np.array([0.0, 0.0, height - lift + 0.01])
                self._lift_goal = np.r_[ee_pos + rise, ee_quat]
            if lift >= height:
                self._enter("carry")
        mode, weights, finger = None, UPRIGHT_WEIGHTS, cfg.finger_velocity_radps
        goal = self.target(observation)
        if self.phase == "lift":
            target = self._step_ref(self._lift_goal, cfg.lift_speed_mps)
        elif self.phase == "carry":
            if self._via_done is None:  # the carry's first step: is the way clear?
                self._via_done = self._clear_way(
                    observation, ee_pos, goal[:3] + cfg.stand_off_m * face
                )
            if not self._via_done:
                via = goal[:3] + cfg.via_out_m * face
                self._via_done = float(np.linalg.norm(ee_pos - via)) < cfg.via_near_m
            goal[:3] += (cfg.stand_off_m if self._via_done else cfg.via_out_m) * face
            target = self._step_ref(goal, cfg.lift_speed_mps)
            near = float(np.linalg.norm(ee_pos - goal[:3])) < cfg.carry_position_m
            if near and quat_angle(ee_quat, goal[3:7]) < math.radians(cfg.carry_orientation_deg):
                self._enter("offer")
        if self.phase == "offer":
            target = self._step_ref(goal, cfg.offer_speed_mps)
            if self._rim_gap(observation) < cfg.at_mouth_m:
                self._enter("hold")
        if self.phase == "hold":
            target = goal
        if self.phase == "lost":  # open the hand, hold still
            target, mode, finger = np.r_[ee_pos, ee_quat], self.pick.config.close_mode, -finger
            weights = None
        rows = with_person_margin(obstacle_rows(observation))
        if rows is not None and self.phase != "lost":
            rows = _without_held(rows, obj)
        u = self.expert.solve(
            qpos,
            target,
            mode=mode,
            weights=weights,
            occlusion_target_m=self.expert.occlusion_target(obj),
            obstacles=rows,
            fingers=robot[STATE_LAYOUT["finger_qpos"]],
            qvel=robot[STATE_LAYOUT["qvel"]],
        )
        return np.append(u, finger)

    def _grasp_lost(self, observation) -> bool:
        """The cup is out of the hand (the thumb or both other fingers off it) and below
        ``drop_height_m``."""
        contacts = np.asarray(observation["finger_contacts"], dtype=float).reshape(3) > 0.5
        lift = float(np.asarray(observation["object_lift_m"], dtype=float).reshape(-1)[0])
        return not is_grasp(contacts) and lift < self.config.drop_height_m

    def _clear_way(self, observation, start: np.ndarray, end: np.ndarray) -> bool:
        """Whether the segment from ``start`` to ``end`` (3,) keeps ``via_clear_m``
        from the head's surface (no head: clear)."""
        head = head_centre(obstacle_rows(observation))
        if head is None:
            return True
        seg = end - start
        t = float(np.clip((head - start) @ seg / max(float(seg @ seg), 1e-12), 0.0, 1.0))
        gap = float(np.linalg.norm(start + t * seg - head)) - HEAD_RADIUS_M
        return gap >= self.config.via_clear_m

    def _step_ref(self, goal: np.ndarray, speed_mps: float) -> np.ndarray:
        """Move the reference pose toward ``goal`` (7,) by at most ``speed_mps`` and
        ``turn_speed_radps`` over one control period (MuJoCo's quaternion functions),
        and return it (a copy)."""
        ref = self._ref
        step = goal[:3] - ref[:3]
        dist = float(np.linalg.norm(step))
        limit = speed_mps * self.dt
        ref[:3] += step if dist <= limit else step * (limit / dist)
        rot = np.zeros(3)
        mujoco.mju_subQuat(rot, goal[3:7], ref[3:7])  # ref * quat(rot) = goal
        angle = float(np.linalg.norm(rot))
        if angle > 0.0:
            q = ref[3:7].copy()
            turn = min(1.0, self.config.turn_speed_radps * self.dt / angle)
            mujoco.mju_quatIntegrate(q, rot, turn)
            mujoco.mju_normalize4(q)
            ref[3:7] = q
        return ref.copy()

    def _rim_gap(self, observation) -> float:
        """The rim point's distance (m) from the mouth, the cup taken upright at
        ``object_pose`` (:func:`jaco_env.tasks.drink_scene.rim_point`)."""
        mouth = np.asarray(observation["mouth"], dtype=float).reshape(3)
        centre = np.asarray(observation["object_pose"], dtype=float).reshape(7)[:3]
        rim = rim_point(centre, (0.0, 0.0, 1.0), mouth, self.config.object_name)
        return float(np.linalg.norm(np.asarray(rim) - mouth))
