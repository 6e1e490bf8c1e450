"""What shared autonomy adds for the place task (``task="place"`` of the joystick envs):
the pick-up's assistance (:class:`policies.assist.grasping.PickUpAssist`) until the
goal is in the hand, then the carry to the spot, the set-down, the release and the
withdraw with the robot's share.

The user stays in charge of what and when: the robot's side works for the object in
the hand (the user chose it by grasping it), and it sets the object down only once the
user has pushed the stick down with the EE over the spot (``lower_confirm_s``); a
finger command of the user always wins. The stages of one grasp:

- ``pick``: :class:`PickUpAssist` (close the hand around the predicted object when the
  belief is confident, the user's release through);
- ``carry`` (the goal in the hand): the robot's target is the place pose
  (:func:`policies.assist.placing.place_pose`: the grasp carried over
  ``place_target``, the EE over the spot as the user aims it), at the EE's height or
  higher: first straight up in place until the object is ``carry_height`` over the
  place pose (the other objects' tops ``carry_clearance_m`` below its base,
  :func:`policies.assist.placing.carry_height`), then over the spot; the robot never
  pulls the arm down in the carry, so a user who lifts higher is not held back, and it
  goes up to the carry's greatest height while the user pushes up. A grasp lost low
  (``drop_height_m``) goes back to ``pick``. The fingers keep closing from the grasp
  to the set-down (the worm-geared fingers hold only while driven);
- ``lower``: the place pose shifted by where the object sits in the hand (its offset
  from the EE in the hand's frame when the grasp closed, the object then still at its
  rest grasp pose), at the height that puts the object's base ``place_offset_m`` over
  the table (the EE's height less the object's lift, every step: a grasp that slipped
  in the hand is followed), until the object is within ``set_down_m``
  of its rest height (or out of the hand below ``drop_height_m``: set down), the
  last ``set_down_alone_m`` by the robot's side alone (the user's stick left out, at
  most ``set_down_alone_s``); the user pushing up (``lower_confirm_s``) goes back to
  the carry. An opening command of the user in the carry and the lower passes once it
  has lasted ``carry_release_s`` with the object off the table;
- ``release``: the hand opens, the arm held still by the robot's side alone for at most
  ``release_hold_s`` (the user's twist, still driving the set-down, would drag the
  object out of place), until no finger has touched the object for
  ``release_confirm_s`` (and at least ``release_min_s``);
- ``withdraw``: the set-down pose drawn back ``withdraw_m`` along the hand's approach
  axis and ``withdraw_up_m`` up, the hand open.

From the carry on, every candidate's target is the stage's (the belief, which moves
with the EE, would pull toward the other objects' grasps on the way to the spot); in
the carry, the lower and the release the object in the hand is left out of the
obstacle rows the robot's side keeps clear of (:attr:`PickUpAssistStep.obstacles`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from jaco_env.kinematics import quat_z_axis
from jaco_env.tasks.pickup_scene import is_grasp
from policies.assist.grasping import PickUpAssist, PickUpAssistConfig, PickUpAssistStep
from policies.assist.placing import PlaceConfig, _without_held, carry_height, place_pose
from policies.core.observation import obstacle_rows

__all__ = ["PLACE_ASSIST_STAGES", "PlaceAssist", "PlaceAssistConfig"]

#: The stages of one grasp, in task order.
PLACE_ASSIST_STAGES = ("pick", "carry", "lower", "release", "withdraw")


@dataclass(frozen=True)
class PlaceAssistConfig:
    """When each stage of the place assistance ends, and what it commands."""

    over_m: float = 0.02
    """The set-down starts with the EE this near the spot in the table plane (m) ..."""
    lower_confirm_s: float = 0.3
    """... once the user has pushed the stick down (``stick_z_mps``) this long (s)
    there; pushing it up as long in the set-down goes back to the carry."""
    stick_z_mps: float = 0.05
    """A vertical user twist beyond this (m/s; a quarter of the stick's full scale) is
    a push up or down."""
    carry_sag_m: float = 0.015
    """The carry goes over the spot once the object is within this of the carry
    height (m); below it, the robot's side climbs in place."""
    place_offset_m: float = 0.005
    """The set-down pose's height above the place pose (m)."""
    set_down_m: float = 0.008
    """The lower ends once the object is this near its rest height (m): never higher
    (a release in the air drops it)."""
    set_down_alone_m: float = 0.04
    """Below this lift (m) the robot's side alone sets the object down, ..."""
    set_down_alone_s: float = 2.0
    """... for at most this long (s): a noisy stick pushed the object off the spot in
    the last centimetres (``benchmarks.tasks``, seeds 300000-300019)."""
    carry_release_s: float = 1.0
    """An opening command of the user with the object in the hand and off the table
    (the pick-up's ``release_height_m``) passes once it has lasted this long (s): a
    laggy and noisy user's random presses dropped the object in the carry at the
    pick-up's 0.3 s."""
    release_min_s: float = 0.5
    """The hand opens at least this long (s) ..."""
    release_confirm_s: float = 0.3
    """... and until no finger has touched the object for this long (s)."""
    release_hold_s: float = 2.0
    """The robot's side alone holds the arm still while the hand opens, at most this
    long (s)."""
    withdraw_m: float = 0.12
    """How far the hand draws back along its approach axis (m) ..."""
    withdraw_up_m: float = 0.04
    """... and up (m)."""
    drop_height_m: float = 0.02
    """A grasp lost in the carry with the object below this lift (m) starts over."""
    finger_velocity_radps: float = 1.0
    """Finger command of the carry and the lower (closing, +) and of the release and
    the withdraw (opening, -), with no finger command of the user (rad/s)."""

    def __post_init__(self):
        for name, value in vars(self).items():
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value}")


def _rotation(quat) -> np.ndarray:
    """The rotation matrix (3, 3) of a unit quaternion (w first), MuJoCo's."""
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat, dtype=float))
    return mat.reshape(3, 3)


class PlaceAssist(PickUpAssist):
    """The place task's assistance (the module docstring gives the stages).

    Args:
        config: the place stages' thresholds.
        pick_config: the pick-up assistance's (:class:`PickUpAssistConfig`).
        carry: the carry height's rule (:class:`policies.assist.placing.PlaceConfig`:
            ``carry_clearance_m``, ``carry_min_m``, ``carry_max_m``), the expert's.
        dt_s: the control period (s).
    """

    def __init__(
        self,
        config: PlaceAssistConfig | None = None,
        pick_config: PickUpAssistConfig | None = None,
        carry: PlaceConfig | None = None,
        dt_s: float = 0.05,
    ):
        super().__init__(pick_config, dt_s)
        self.place_config = config or PlaceAssistConfig()
        self.carry = carry or PlaceConfig()
        self._steps = lambda s: max(1, round(s / float(dt_s)))
        self.reset()

    def reset(self) -> None:
        super().reset()
        self.stage = "pick"
        self._index = 0
        self._stage_steps = 0
        self._count = 0
        self._set_down: np.ndarray | None = None
        self._in_hand = np.zeros(3)
        self._alone_steps = 0
        self._opening_steps = 0

    def _enter(self, stage: str) -> None:
        self.stage, self._stage_steps, self._count = stage, 0, 0
        self._alone_steps = 0

    def step(self, observation, obs, belief: np.ndarray, goal_index: int) -> PickUpAssistStep:
        """The assistance for one step of a place observation (the arguments of
        :meth:`PickUpAssist.step`; the observation also holds ``place_target``)."""
        base = super().step(observation, obs, belief, goal_index)
        cfg = self.place_config
        contacts = np.asarray(observation["candidate_contacts"], dtype=float)
        contacts = contacts.reshape(-1)[: 3 * len(obs.goals)].reshape(-1, 3) > 0.5
        lifts = np.asarray(observation["candidate_lift_m"], dtype=float).reshape(-1)
        if self.stage == "pick":
            if not base.lifting:
                return base
            self._index = base.goal_index  # the object in the hand: the user's choice
            # where it sits in the hand (hand frame): its grasp pose is where it rests
            grasp = obs.goals[self._index]
            self._in_hand = _rotation(obs.ee_quat).T @ (grasp[:3] - np.asarray(obs.ee_pos))
            self._enter("carry")
        k = self._index
        held, lift = bool(is_grasp(contacts[k])), float(lifts[k])
        spot = np.asarray(observation["place_target"], dtype=float).reshape(3)
        pose = place_pose(obs.goals[k], spot)  # the EE over the spot, the user's aim
        placed = pose.copy()  # the object over the spot: the set-down's aim
        placed[:2] -= (_rotation(pose[3:7]) @ self._in_hand)[:2]
        ee = np.asarray(obs.ee_pos, dtype=float)
        rows = obstacle_rows(observation)
        if self.stage in ("carry", "lower") and not held and lift < cfg.drop_height_m:
            if self.stage == "carry":
                self._enter("pick")  # lost on the way: the pick-up's assistance again
                return base
            self._set_down = placed  # out of the hand at the set-down: it is down
            self._enter("release")
        if self.stage == "carry":
            target = self._carry_target(pose, ee, lift, rows, float(obs.twist[2]) > 0.0)
            over = float(np.linalg.norm(ee[:2] - pose[:2])) < cfg.over_m
            down = over and float(obs.twist[2]) < -cfg.stick_z_mps
            self._count = self._count + 1 if down else 0
            if self._count >= self._steps(cfg.lower_confirm_s):
                self._enter("lower")
        alone = False
        if self.stage == "lower":
            target = placed.copy()
            target[2] = ee[2] - lift + cfg.place_offset_m  # the object's base, measured
            if lift < cfg.set_down_alone_m:
                self._alone_steps += 1
                alone = self._alone_steps <= self._steps(cfg.set_down_alone_s)
            up = float(obs.twist[2]) > cfg.stick_z_mps
            self._count = self._count + 1 if up else 0
            if lift < cfg.set_down_m:
                self._set_down = target
                self._enter("release")
            elif self._count >= self._steps(cfg.lower_confirm_s):
                self._enter("carry")  # the user lifts it again: not here, or not yet
                target = self._carry_target(pose, ee, lift, rows, True)
        finger = float(obs.finger_vel)
        grasping = False
        if self.stage == "release":
            target = self._set_down
            self._count = 0 if contacts[k].any() else self._count + 1
            grasping = self._stage_steps < self._steps(cfg.release_hold_s)
            done = self._stage_steps >= self._steps(cfg.release_min_s)
            if done and self._count >= self._steps(cfg.release_confirm_s):
                self._enter("withdraw")
        if self.stage == "withdraw":
            target = self._set_down.copy()
            up = np.array([0.0, 0.0, cfg.withdraw_up_m])
            target[:3] += -cfg.withdraw_m * quat_z_axis(target[3:7]) + up
            grasping = False
        if self.stage in ("release", "withdraw") and finger == 0.0:
            finger = -cfg.finger_velocity_radps
        elif self.stage in ("carry", "lower"):
            finger = self._carry_finger(finger, lift)
        if rows is not None and self.stage != "withdraw":
            rows = _without_held(rows, ee)
        self._stage_steps += 1
        goals = np.tile(target, (len(obs.goals), 1))  # whatever the belief says now
        alone = alone and self.stage == "lower"
        return PickUpAssistStep(goals, k, True, finger, grasping, rows, alone)

    def _carry_finger(self, finger: float, lift: float) -> float:
        """The finger command of the carry and the lower: the user's opening once it
        has lasted ``carry_release_s`` with the object off the table (at once below
        it), else closing (the worm-geared fingers hold only while driven)."""
        cfg = self.place_config
        if finger < 0.0:
            self._opening_steps += 1
            low = lift < self.config.release_height_m
            if low or self._opening_steps >= self._steps(cfg.carry_release_s):
                return finger
        else:
            self._opening_steps = 0
        return finger if finger > 0.0 else cfg.finger_velocity_radps

    def _carry_target(
        self, pose: np.ndarray, ee: np.ndarray, lift: float, rows, up: bool
    ) -> np.ndarray:
        """The carry's target: the place pose at the EE's height or the carry height,
        whichever is higher (the carry's greatest height while the user pushes up),
        straight up in place until the object is near the carry height."""
        height = carry_height(rows, ee, self.carry)
        target = pose.copy()
        top = self.carry.carry_max_m if up else height
        target[2] = max(ee[2], pose[2] + top)
        if lift < height - self.place_config.carry_sag_m:
            target[:2] = ee[:2]  # up first, clear of the other objects
        return target
