"""The NMPC expert for the place task (``JacoPlace-v0``): the pick-up expert's
approach, grasp and lift, then carry, lower, release and withdraw, with every NMPC
constraint (ground, speed, joints, line of sight, obstacles) on throughout.

:class:`PlaceExpert` drives one episode at a time; its phases, each a reference for
the one NMPC (:class:`policies.nmpc.NMPCExpert`):

- ``approach``, ``close``, ``lift``: :class:`policies.assist.grasping.PickUpExpert`'s
  (it reopens and starts over after a failed grasp); the carry starts once the object
  is up at the carry height: its base ``carry_clearance_m`` over the top of the
  tallest other object (the obstacle rows' ``z_high``), within ``carry_min_m`` and
  ``carry_max_m``;
- ``carry``: the place pose (the goal object's grasp carried over the spot, the
  approach turned with the spot's azimuth, as :class:`jaco_env.tasks.PlaceTask` draws
  it; shifted in the table plane by where the object sits in the hand, measured every
  step from ``object_pose``) raised by the carry height, the fingers closing; an
  object that sags ``carry_sag_m`` below that height on the way climbs back in place
  first; until the EE is within ``carry_position_m`` and ``carry_orientation_deg`` of
  it;
- ``lower``: the place pose raised by ``pre_place_m`` until the EE is within
  ``pre_place_position_m`` of it, then raised by ``place_offset_m`` only, until the
  object is within ``set_down_m`` of its rest height, or ``lower_timeout_s`` has passed;
- ``release``: the same pose in the weight mode of joystick mode 3 (``fingers``: the arm
  keeps still), the hand opening, until no finger has touched the object for
  ``release_confirm_s`` (and at least ``release_min_s``);
- ``withdraw``: the place pose drawn back ``withdraw_m`` along the hand's approach axis
  and raised by ``withdraw_up_m``, the hand open; held once reached.

From the carry on, the line-of-sight target follows the object itself
(``object_pose``); in the carry, the lower and the release the object in the hand is
taken out of the obstacle rows (the grasp holds it; the arm keeps clear of the
others), and in the withdraw its row is back, the hand open around it. A grasp lost
in the carry (the object out of the hand and below ``drop_height_m``) ends in
``lost``: the hand opens and the arm holds still (the goal the observation gives is
the object's rest pose, no longer where it is).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from jaco_env.kinematics import quat_angle, quat_z_axis
from jaco_env.robot import STATE_LAYOUT
from jaco_env.tasks.pickup_scene import is_grasp
from policies.assist.grasping import PickUpConfig, PickUpExpert
from policies.core.observation import finite_entry, obstacle_rows, require_keys
from policies.core.policy import Policy
from policies.nmpc import NMPCConfig, NMPCExpert

__all__ = ["PLACE_PHASES", "PlaceConfig", "PlaceExpert", "carry_height", "place_pose"]

#: The phases, in task order (``lost``: the grasp was lost on the way).
PLACE_PHASES = ("approach", "close", "lift", "carry", "lower", "release", "withdraw", "lost")
_PICK = ("approach", "close", "lift", "hold")


@dataclass(frozen=True)
class PlaceConfig:
    """When each phase ends, and what it commands."""

    carry_clearance_m: float = 0.04
    """The carried object's base passes this high over the top of every other object
    (the obstacle rows' ``z_high``), m: the carry's height above the place pose."""
    carry_sag_m: float = 0.015
    """An object this far below the carry height in the carry (m) climbs back in place
    before the carry goes on."""
    carry_min_m: float = 0.10
    """The carry's least height above the place pose (m) ..."""
    carry_max_m: float = 0.32
    """... and its greatest (m; the pick-up lifts toward it, the carry starts once the
    object is high enough)."""
    carry_position_m: float = 0.015
    """The carry ends this near its pose (m) ..."""
    carry_orientation_deg: float = 5.0
    """... and this near its orientation (deg)."""
    pre_place_m: float = 0.03
    """The lower first stops this high above the place pose (m) ..."""
    pre_place_position_m: float = 0.008
    """... until the EE is this near that pose (m), then sets the object down."""
    place_offset_m: float = 0.005
    """The set-down pose's height above the place pose (m): a soft set-down."""
    set_down_m: float = 0.008
    """The lower ends once the object is this near its rest height (m)."""
    lower_timeout_s: float = 4.0
    """... or after this long (s)."""
    release_min_s: float = 0.5
    """The hand opens at least this long (s) ..."""
    release_confirm_s: float = 0.3
    """... and until no finger has touched the object for this long (s)."""
    withdraw_m: float = 0.12
    """How far the hand draws back along its approach axis (m) ..."""
    withdraw_up_m: float = 0.04
    """... and up (m)."""
    drop_height_m: float = 0.02
    """A grasp lost with the object below this lift (m) in the carry ends in ``lost``."""
    finger_velocity_radps: float = 1.0
    """Finger command while holding (+) and opening (-), rad/s."""

    def __post_init__(self):
        for name, value in vars(self).items():
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value}")


def place_pose(grasp: np.ndarray, spot: np.ndarray) -> np.ndarray:
    """The EE pose (7,) that sets the object of grasp pose ``grasp`` (7,) on the table
    point ``spot`` (3,): the grasp's height, its approach yaw turned by the change of
    azimuth from the object to the spot (:class:`jaco_env.tasks.PlaceTask`'s rule)."""
    from jaco_env.envs.scene import side_grasp_rotation
    from jaco_env.kinematics import mat_to_quat

    grasp = np.asarray(grasp, dtype=float)
    axis = quat_z_axis(grasp[3:7])
    offset = math.atan2(axis[1], axis[0]) - math.atan2(grasp[1], grasp[0])
    yaw = math.atan2(spot[1], spot[0]) + offset
    return np.concatenate([[spot[0], spot[1], grasp[2]], mat_to_quat(side_grasp_rotation(yaw))])


def _without_held(rows: np.ndarray, obj: np.ndarray, within_m: float = 0.03) -> np.ndarray:
    """The obstacle rows (k, 5) without the object in the hand: the row nearest the
    object's centre ``obj``, if its axis is within its radius + ``within_m`` of it (the
    grasp holds it; the arm keeps clear of the others, even right over one)."""
    rows = np.array(rows, dtype=float).reshape(-1, 5)
    live = np.flatnonzero(rows[:, 4] > 0)
    if live.size:
        d = np.hypot(rows[live, 0] - obj[0], rows[live, 1] - obj[1])
        i = int(np.argmin(d))
        if d[i] < rows[live[i], 4] + within_m:
            rows[live[i]] = 0.0
    return rows


def carry_height(rows: np.ndarray | None, held: np.ndarray, cfg: PlaceConfig) -> float:
    """The carry's height above the place pose (m): the carried object's base
    ``cfg.carry_clearance_m`` over the tallest other object of the obstacle ``rows``
    (the one at ``held`` (3,) left out), within ``cfg.carry_min_m`` and
    ``cfg.carry_max_m``."""
    top = 0.0
    if rows is not None:
        others = _without_held(rows, held)
        live = others[:, 4] > 0
        top = float(others[live, 3].max()) if live.any() else 0.0
    return min(max(top + cfg.carry_clearance_m, cfg.carry_min_m), cfg.carry_max_m)


class PlaceExpert(Policy):
    """Autonomous place with the NMPC (SB3 ``predict``), one episode at a time.

    Args:
        control_dt: the env's control period (s).
        config: the place phases' settings.
        pick_config: the pick-up phases' settings (:class:`PickUpConfig`).
        nmpc_config: the NMPC's configuration (default ``NMPCConfig()`` at
            ``control_dt``).
        expert: an existing NMPC to drive instead of building one.
    """

    def __init__(
        self,
        control_dt: float = 0.05,
        config: PlaceConfig | None = None,
        pick_config: PickUpConfig | None = None,
        nmpc_config: NMPCConfig | None = None,
        expert: NMPCExpert | None = None,
    ):
        self.config = config if config is not None else PlaceConfig()
        if pick_config is None:  # lift over the other objects before the carry
            top = self.config.carry_max_m
            pick_config = PickUpConfig(lift_height_m=top, lifted_m=top)
        self.pick = PickUpExpert(control_dt, pick_config, nmpc_config, expert)
        self.expert = self.pick.expert
        self.dt = float(control_dt)
        self.reset()

    def reset(self) -> None:
        """Start an episode: cold NMPC, first approach."""
        self.pick.reset()
        self.phase = "approach"
        self._phase_steps = 0
        self._free_steps = 0
        self._lowered: np.ndarray | None = None
        self.phase_log: list[str] = []

    def _enter(self, phase: str) -> None:
        self.phase, self._phase_steps, self._free_steps = phase, 0, 0

    def _predict(self, observation, deterministic):
        """The action (7,) for one ``JacoPlace-v0`` observation.

        Raises:
            TypeError, KeyError: not a dict, or an entry of ``JacoPlace-v0`` missing.
            ValueError: a batch of more than one, or malformed entries.
        """
        keys = ("observation", "desired_goal", "finger_contacts", "object_lift_m")
        keys = (*keys, "object_pose", "place_target")
        require_keys(observation, keys, "PlaceExpert.predict")
        for key in keys:
            finite_entry(observation, key)
        if self.phase in _PICK:
            u = self.pick._predict(observation, deterministic)
            self.phase = "lift" if self.pick.phase == "hold" else self.pick.phase
            lift = float(np.asarray(observation["object_lift_m"], dtype=float).reshape(-1)[0])
            if self.phase == "lift" and lift >= self._carry_height(observation):
                self._enter("carry")
            else:
                self.phase_log.append(self.phase)
                return u
        u = self._place(observation)
        self._phase_steps += 1
        self.phase_log.append(self.phase)
        return u

    def _carry_height(self, observation) -> float:
        """The carry's height above the place pose (m): :func:`carry_height`."""
        obj = np.asarray(observation["object_pose"], dtype=float).reshape(7)[:3]
        return carry_height(obstacle_rows(observation), obj, self.config)

    def _place(self, observation) -> np.ndarray:
        """The command of the carry, lower, release, withdraw and lost phases."""
        cfg = self.config
        robot = np.asarray(observation["observation"], dtype=float)
        goal = np.asarray(observation["desired_goal"], dtype=float).reshape(7)
        spot = np.asarray(observation["place_target"], dtype=float).reshape(3)
        obj = np.asarray(observation["object_pose"], dtype=float).reshape(7)[:3]
        lift = float(np.asarray(observation["object_lift_m"], dtype=float).reshape(-1)[0])
        contacts = np.asarray(observation["finger_contacts"], dtype=float).reshape(3) > 0.5
        qpos = robot[STATE_LAYOUT["qpos"]]
        ee_pos, ee_quat = robot[STATE_LAYOUT["ee_pos"]], robot[STATE_LAYOUT["ee_quat"]]
        pose = place_pose(goal, spot)
        if self.phase in ("carry", "lower"):  # where the object sits in the hand, now
            pose[:2] -= obj[:2] - ee_pos[:2]
        steps = lambda s: max(1, round(s / self.dt))  # noqa: E731
        if self.phase in ("carry", "lower") and not is_grasp(contacts) and lift < cfg.drop_height_m:
            self._enter("lost")
        if self.phase == "carry":
            target = pose.copy()
            height = self._carry_height(observation)
            target[2] += height
            if lift < height - cfg.carry_sag_m:  # sagged on the way: climb in place first
                target[:2] = ee_pos[:2]
            near = float(np.linalg.norm(ee_pos - target[:3])) < cfg.carry_position_m
            if near and quat_angle(ee_quat, target[3:7]) < math.radians(cfg.carry_orientation_deg):
                self._enter("lower")
        if self.phase == "lower":
            target = pose.copy()
            aligned = self._free_steps > 0  # set once the pre-place pose is reached
            target[2] += cfg.place_offset_m if aligned else cfg.pre_place_m
            if not aligned and np.linalg.norm(ee_pos - target[:3]) < cfg.pre_place_position_m:
                self._free_steps = 1
            if lift < cfg.set_down_m or self._phase_steps >= steps(cfg.lower_timeout_s):
                self._lowered = target
                self._enter("release")
        if self.phase == "release":
            self._free_steps = 0 if contacts.any() else self._free_steps + 1
            done = self._phase_steps >= steps(cfg.release_min_s)
            if done and self._free_steps >= steps(cfg.release_confirm_s):
                self._enter("withdraw")
        mode, finger = self.pick._approach_mode, cfg.finger_velocity_radps
        if self.phase == "release":
            target, mode, finger = self._lowered, self.pick.config.close_mode, -finger
        elif self.phase == "withdraw":
            target = self._lowered.copy()
            axis = quat_z_axis(target[3:7])
            target[:3] += -cfg.withdraw_m * axis + np.array([0.0, 0.0, cfg.withdraw_up_m])
            finger = -finger
        elif self.phase == "lost":  # open the hand, hold still
            target, mode, finger = np.r_[ee_pos, ee_quat], self.pick.config.close_mode, -finger
        rows = obstacle_rows(observation)
        if rows is not None and self.phase in ("carry", "lower", "release"):
            rows = _without_held(rows, obj)
        u = self.expert.solve(
            qpos,
            target,
            mode=mode,
            occlusion_target_m=self.expert.occlusion_target(obj),
            obstacles=rows,
            fingers=robot[STATE_LAYOUT["finger_qpos"]],
            qvel=robot[STATE_LAYOUT["qvel"]],
        )
        return np.append(u, finger)
