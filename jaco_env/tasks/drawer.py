"""Drawer: grasp the handle of a drawer in a desk cabinet on the table, pull the drawer
open by ``open_m`` without the hand's force on it ever exceeding ``pull_force_bound_n``,
and let go (``JacoDrawer-v0``, :mod:`jaco_env.envs.drawer`).

The scene is ``jaco_env/assets/scene_drawer.xml``: the pick-up scene (the arm, the
table, the camera, the worm-gear hand of :mod:`jaco_env.tasks.pickup_scene`; its five
objects wait on the side table) and a static cabinet (a mocap body) with one drawer on
a slide joint (range 0-0.22 m, ``damping`` 15 N s/m, ``frictionloss`` 5 N: a loaded
drawer on plastic runners, documented in the MJCF's header) and a vertical bar handle
(radius 11 mm, on two standoffs 5.5 cm in front of the drawer front), which the hand
takes with the pick-up's side grasp (:func:`jaco_env.envs.scene.side_grasp_rotation`:
approach axis horizontal, into the cabinet; fingers closing horizontally around the
bar).

Reset: the objects are parked, then the cabinet's pose is drawn from ``env.np_random``:
its front face's centre at x in :data:`CABINET_X_RANGE_M`, y in
:data:`CABINET_Y_RANGE_M` on the table top, turned by a yaw in
:data:`CABINET_YAW_RANGE_RAD` (0: the front faces +y, the robot's side of the table),
drawn again until the handle's grasp pose is reachable by IK closed and
:data:`REACH_CHECK_M` open (at most :data:`CABINET_TRIES` draws); the drawer starts
closed and at rest. The one goal is the handle's grasp pose (the bar's centre, the
hand approaching along the drawer's closing direction).

Measurements after every step (:meth:`DrawerTask.update`):

- ``drawer_opening_m``: the slide joint's position (m, 0 closed);
- ``finger_contacts``: which of the three fingers touches the handle (bar or
  standoffs; MuJoCo's contact list), and ``is_grasped`` by the pick-up's rule
  (:func:`jaco_env.tasks.pickup_scene.is_grasp`: the thumb and one other finger);
- ``is_released``: no arm geom (links, hand, fingers) touches the drawer or its handle;
- ``pull_force_n``: the pull on the drawer: the net contact force that the arm's
  geoms exert on the drawer and its handle (MuJoCo's ``mj_contactForce`` of each
  arm-drawer contact, rotated to the world frame and summed, so the fingers' squeeze
  cancels) along the opening direction (N; negative pushes it shut; the sideways
  part goes into the runners, the slide joint), the one of largest magnitude over
  the physics steps of the control step where the env samples each of them
  (:class:`jaco_env.envs.drawer.JacoDrawerEnv`), else at its end;
  ``max_pull_force_n`` the largest magnitude since the reset,
  ``pull_force_exceeded`` latched once a magnitude passes ``pull_force_bound_n``.

The default bound, 40 N: a person opens a loaded kitchen drawer with 5-20 N, this one
takes 6-9 N at the expert's ~9 cm/s (5 N dry friction, 15 N s/m damping, 1.6 kg;
tuning seeds: median 6.6 N in the pull, at most 17 N, as the closing hand squeezes);
40 N is twice the most a stiff drawer needs and the order of the Jaco 2's rated
payload force (2.6 kg at mid reach, ~25 N) with the KG-3's ~20 N grip: beyond it the
hand is yanking the drawer against its stop or ramming it shut.

Success (``is_success``): ``drawer_opening_m >= open_m`` (0.15 m), released, and the
bound never exceeded; it holds while that holds.

The objects are not in play: parked on the side table, :func:`park_inert` turns their
contacts off and compensates their gravity in the compiled model, so they stay where
they wait and cost the physics nothing (5,900 physics control steps/s against 3,400
with their 16 resting contacts). The observation's ``obstacles`` rows are the
cabinet's carcass as four upright capsules (:data:`CABINET_CAPSULES`), placed from the
handle's grasp pose at reset as the goal source shows it (:meth:`cabinet_obstacles`),
so that the NMPC keeps the forearm and wrist out of the carcass; the drawer, which
moves with the hand, is not among them.

Only the one-known-target framing (no operator) is implemented: the candidate hooks
(:meth:`Task.candidates_done` and the rest) are the base class's pose reaching, so the
joystick envs would need their own drawer framing before taking ``task="drawer"``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from gymnasium import spaces

from jaco_env.checks import finite_number
from jaco_env.envs.scene import OBJECT_NAMES, side_grasp_rotation
from jaco_env.kinematics import mat_to_quat, quat_z_axis
from jaco_env.obstacles import MAX_OBSTACLES, OBSTACLE_DIM
from jaco_env.robot import ASSETS_DIR, FINGER_JOINTS, STATE_EE_POSE
from jaco_env.tasks.base import Task
from jaco_env.tasks.pickup_scene import (
    PickUpScene,
    WormGearHand,
    as_infos,
    configure_hand,
    is_grasp,
)

#: The drawer scene: ``scene_pickup.xml`` and the cabinet.
DRAWER_SCENE_XML: Path = ASSETS_DIR / "scene_drawer.xml"
#: The target's name (``info["target_object"]``; ``env.objects``).
HANDLE = "handle"
#: Range of the cabinet front's centre x (m, base frame) ...
CABINET_X_RANGE_M = (0.26, 0.33)
#: ... and y (m): the carcass (0.28 deep) stays on the table (far edge y = -0.85).
CABINET_Y_RANGE_M = (-0.575, -0.545)
#: Range of the cabinet's yaw about the vertical through its front's centre (rad).
CABINET_YAW_RANGE_RAD = (-0.10, 0.10)
#: The handle's grasp must be reachable by IK this far open too (m): past the
#: expert's pull (``policies.assist.drawer``).
REACH_CHECK_M = 0.20
#: Cabinet draws at most per reset until one is reachable.
CABINET_TRIES = 50
#: The slide joint's travel (m), as in the MJCF.
DRAWER_TRAVEL_M = 0.22
#: Bound of the ``pull_force_n`` observation (N, either sign); ``info`` is not clipped.
FORCE_OBS_MAX_N = 1000.0
#: The cabinet's obstacle capsules in its frame: axis x, y (m), z range (m), radius
#: (m); four upright capsules in the carcass (x +-0.15, y -0.28..0, z 0..0.30),
#: their fronts 2.5 cm behind the drawer front so that the hand at the handle keeps
#: clear of them (the NMPC adds its margin).
CABINET_CAPSULES = (
    (-0.075, -0.10, 0.0, 0.30, 0.075),
    (0.075, -0.10, 0.0, 0.30, 0.075),
    (-0.075, -0.20, 0.0, 0.30, 0.075),
    (0.075, -0.20, 0.0, 0.30, 0.075),
)


def park_inert(model: mujoco.MjModel) -> None:
    """Make the five objects inert in a compiled drawer model: no contacts, gravity
    compensated. They are not in play: parked on the side table they stay exactly
    where they wait, and the physics no longer solves their 16 resting contacts
    (physics alone 5,900 control steps/s instead of 3,400 on the 2-core AMD EPYC).
    Idempotent."""
    for name in OBJECT_NAMES:
        body = model.body(name).id
        model.body_gravcomp[body] = 1.0
        geoms = model.geom_bodyid == body
        model.geom_contype[geoms] = 0
        model.geom_conaffinity[geoms] = 0


def goal_axis(goal: np.ndarray) -> np.ndarray:
    """The drawer's opening direction (3,) of a handle grasp pose ``goal`` (7,): its
    approach axis reversed, in the table plane, unit (the perceived one with the
    camera, the truth's otherwise)."""
    approach = quat_z_axis(np.asarray(goal, dtype=float)[3:7])
    axis = np.array([-approach[0], -approach[1], 0.0])
    return axis / np.linalg.norm(axis)


class DrawerScene(PickUpScene):
    """:class:`PickUpScene` with the cabinet: parks every object on the side table,
    poses the cabinet, reads the drawer."""

    def __init__(self, robot, workspace=None):
        super().__init__(robot, workspace)
        m = self.model
        self.cabinet_body = int(m.body("cabinet").id)
        self._mocap = int(m.body("cabinet").mocapid[0])
        joint = m.joint("drawer")
        self._drawer_q = int(joint.qposadr[0])
        self._drawer_v = int(joint.dofadr[0])
        self.handle_body = int(m.body(HANDLE).id)

    def park_objects(self) -> None:
        """Every object to its place on the side table (``mj_forward`` follows)."""
        self._put_objects([], [])

    def set_cabinet(self, front_xy, yaw_rad: float) -> None:
        """Stand the cabinet with its front's centre at ``front_xy`` (m) on the table,
        turned by ``yaw_rad``, the drawer closed and still; ``mj_forward``."""
        d = self.data
        d.mocap_pos[self._mocap] = (float(front_xy[0]), float(front_xy[1]), 0.0)
        quat = np.zeros(4)
        mujoco.mju_axisAngle2Quat(quat, np.array([0.0, 0.0, 1.0]), float(yaw_rad))
        d.mocap_quat[self._mocap] = quat
        d.qpos[self._drawer_q] = 0.0
        d.qvel[self._drawer_v] = 0.0
        mujoco.mj_forward(self.model, d)

    def opening_m(self) -> float:
        """The drawer's opening (m): its slide joint's position."""
        return float(self.data.qpos[self._drawer_q])

    def pull_axis(self) -> np.ndarray:
        """The drawer's opening direction (3,), unit, base frame (the cabinet's +y)."""
        return self.data.xmat[self.cabinet_body].reshape(3, 3)[:, 1].copy()

    def handle_grasp_pose(self) -> np.ndarray:
        """The grasp pose (7,) of the handle now: the bar's centre, the side grasp with
        the approach axis along the drawer's closing direction."""
        axis = self.pull_axis()
        yaw = math.atan2(-axis[1], -axis[0])
        pos = self.data.xpos[self.handle_body]
        return np.concatenate([pos, mat_to_quat(side_grasp_rotation(yaw))])


class DrawerTask(Task):
    """Pull the drawer open by ``open_m`` by its handle, within the force bound, and
    let go (module docstring; ``jaco_env.envs.drawer`` documents the env).

    Args:
        reward_type: ``"dense"`` or ``"sparse"``.
        orientation_weight: metres of position error worth one radian (dense reward).
        open_m: opening that counts as open (m), under the 0.22 m travel.
        pull_force_bound_n: bound on the hand's pull on the drawer (N, either way).
    """

    name = "drawer"
    scene_xml = DRAWER_SCENE_XML
    scene_class = DrawerScene
    needs_grasp = True

    def __init__(
        self,
        reward_type: str = "dense",
        orientation_weight: float = 0.1,
        open_m: float = 0.15,
        pull_force_bound_n: float = 40.0,
    ):
        if reward_type not in ("dense", "sparse"):
            raise ValueError(f"reward_type must be 'dense' or 'sparse', got {reward_type!r}")
        finite_number("orientation_weight", orientation_weight, 0.0)
        finite_number("open_m", open_m, 0.0, DRAWER_TRAVEL_M, low_inclusive=False)
        if open_m >= DRAWER_TRAVEL_M:
            raise ValueError(f"open_m must be under the drawer's {DRAWER_TRAVEL_M} m travel")
        finite_number("pull_force_bound_n", pull_force_bound_n, 0.0, low_inclusive=False)
        self.reward_type = reward_type
        self.orientation_weight = float(orientation_weight)
        self.open_m = float(open_m)
        self.pull_force_bound_n = float(pull_force_bound_n)
        self.hand = WormGearHand()
        self.contacts = np.zeros(3, dtype=bool)
        """Which finger (thumb first) touches the handle after the latest step."""
        self.touching = False
        """An arm geom touches the drawer or the handle after the latest step."""
        self.pull_force_n = 0.0
        self.max_force_seen_n = 0.0
        self.force_exceeded = False
        self._step_peak: float | None = None

    def bind(self, env) -> None:
        super().bind(env)
        m = env.model
        configure_hand(m)
        park_inert(m)
        self._geom_finger = np.full(m.ngeom, -1, dtype=np.int64)
        for i, joint in enumerate(FINGER_JOINTS):
            for body in (joint, f"{joint}_tip"):
                self._geom_finger[m.geom_bodyid == m.body(body).id] = i
        drawer = {int(m.body("drawer").id), int(m.body(HANDLE).id)}
        self._drawer_geom = np.isin(m.geom_bodyid, list(drawer))
        self._handle_geom = m.geom_bodyid == m.body(HANDLE).id
        self._arm_geom = m.body_rootid[m.geom_bodyid] == m.body("base").id
        self._force6 = np.zeros(6)
        # The handle's centre in the cabinet's frame with the drawer closed (m).
        self._handle_offset = m.body("drawer").pos + m.body(HANDLE).pos

    # -- reset ---------------------------------------------------------------------
    def place(self, n_objects: int, n_checked: int | None) -> tuple[list[str], np.ndarray]:
        """Park the objects, draw the cabinet (module docstring); the handle is the one
        target (``n_objects`` and ``n_checked`` do not apply: no object is in play)."""
        env, scene = self.env, self.env.scene
        scene.park_objects()
        rng = env.np_random
        for _ in range(CABINET_TRIES):
            xy = (rng.uniform(*CABINET_X_RANGE_M), rng.uniform(*CABINET_Y_RANGE_M))
            scene.set_cabinet(xy, rng.uniform(*CABINET_YAW_RANGE_RAD))
            grasp = scene.handle_grasp_pose()
            pulled = grasp.copy()
            pulled[:3] += REACH_CHECK_M * scene.pull_axis()
            if env.solve_ik(grasp) is not None and env.solve_ik(pulled) is not None:
                break
        else:  # pragma: no cover - the ranges are inside the reachable region
            raise RuntimeError(f"no reachable cabinet pose in {CABINET_TRIES} draws")
        self.hand.reset()
        self.max_force_seen_n, self.force_exceeded, self._step_peak = 0.0, False, None
        return [HANDLE], grasp[None]

    # -- the step ------------------------------------------------------------------
    def command_fingers(self, finger_command: float) -> float:
        return self.hand.command(finger_command)

    def drawer_force_n(self) -> float:
        """The pull force (N) in the current contact list: the net contact force of the
        arm's geoms on the drawer and its handle (``mj_contactForce``, world frame)
        along the drawer's opening direction; negative pushes it shut."""
        m, d = self.env.model, self.env.data
        n = d.ncon
        if n == 0:
            return 0.0
        g = d.contact.geom[:n]
        on_drawer = self._drawer_geom[g]
        arm = self._arm_geom[g]
        hit = np.flatnonzero((on_drawer[:, 0] & arm[:, 1]) | (on_drawer[:, 1] & arm[:, 0]))
        if hit.size == 0:
            return 0.0
        total = np.zeros(3)
        f = self._force6
        for i in hit.tolist():
            mujoco.mj_contactForce(m, d, i, f)
            world = d.contact.frame[i].reshape(3, 3).T @ f[:3]  # on geom2, from geom1
            total += world if on_drawer[i, 1] else -world
        return float(total @ self.env.scene.pull_axis())

    def sample_force(self) -> None:
        """Take the force of one physics step into the control step's peak (the env
        calls it after each physics step)."""
        f = self.drawer_force_n()
        if self._step_peak is None or abs(f) > abs(self._step_peak):
            self._step_peak = f

    def update(self, dt: float) -> None:
        d = self.env.data
        self.contacts[:] = False
        self.touching = False
        n = d.ncon
        if n:
            g = d.contact.geom[:n]
            fingers, handle = self._geom_finger[g], self._handle_geom[g]
            for a, b in ((0, 1), (1, 0)):
                hit = (fingers[:, a] >= 0) & handle[:, b]
                self.contacts[fingers[hit, a]] = True
            on_drawer, arm = self._drawer_geom[g], self._arm_geom[g]
            self.touching = bool(
                np.any((on_drawer[:, 0] & arm[:, 1]) | (on_drawer[:, 1] & arm[:, 0]))
            )
        if dt <= 0:  # reset: the latches start again
            self.max_force_seen_n, self.force_exceeded, self._step_peak = 0.0, False, None
        force = self.drawer_force_n() if self._step_peak is None else self._step_peak
        self._step_peak = None
        self.pull_force_n = force
        self.max_force_seen_n = max(self.max_force_seen_n, abs(force))
        self.force_exceeded = self.force_exceeded or abs(force) > self.pull_force_bound_n

    def outcome(self) -> dict[str, Any]:
        """The drawer entries of ``info`` now (module docstring)."""
        opening = self.env.scene.opening_m()
        released = not self.touching
        return {
            "is_success": opening >= self.open_m and released and not self.force_exceeded,
            "is_grasped": is_grasp(self.contacts),
            "is_released": released,
            "drawer_opening_m": opening,
            "pull_force_n": self.pull_force_n,
            "max_pull_force_n": self.max_force_seen_n,
            "pull_force_exceeded": self.force_exceeded,
        }

    # -- one known target ----------------------------------------------------------
    def target_spaces(self) -> dict[str, spaces.Space]:
        return {
            **super().target_spaces(),
            "drawer_axis": spaces.Box(-1.0, 1.0, (3,), dtype=np.float64),
            "drawer_opening_m": spaces.Box(-1.0, 1.0, (1,), dtype=np.float64),
            "finger_contacts": spaces.Box(0.0, 1.0, (3,), dtype=np.float64),
            "pull_force_n": spaces.Box(-FORCE_OBS_MAX_N, FORCE_OBS_MAX_N, (1,), dtype=np.float64),
        }

    def target_obs(self, state: np.ndarray) -> dict[str, np.ndarray]:
        scene = self.env.scene
        return {
            "achieved_goal": state[STATE_EE_POSE].copy(),
            "desired_goal": self.moved(self.env.observed_goal),
            "drawer_axis": goal_axis(self.env.observed_goal),
            "drawer_opening_m": np.array([min(max(scene.opening_m(), -1.0), 1.0)]),
            "finger_contacts": self.contacts.astype(float),
            "pull_force_n": np.array(
                [min(max(self.pull_force_n, -FORCE_OBS_MAX_N), FORCE_OBS_MAX_N)]
            ),
        }

    def moved(self, goal: np.ndarray) -> np.ndarray:
        """The handle's grasp pose ``goal`` (7,) of the reset, carried by the drawer's
        opening now along the goal's own opening direction (:func:`goal_axis`; the
        cabinet is static, so the handle moves along that line only)."""
        out = np.array(goal, dtype=float)
        out[:3] += self.env.scene.opening_m() * goal_axis(goal)
        return out

    def target_outcome(self, state: np.ndarray) -> dict[str, Any]:
        pos, ori = self.env.pose_errors(state[STATE_EE_POSE], self.moved(self.env.goal))
        return {**self.outcome(), "position_error_m": pos, "orientation_error_rad": ori}

    def target_reward_terms(self, state: np.ndarray, outcome: dict[str, Any]) -> dict[str, float]:
        return self.drawer_terms(
            outcome["position_error_m"],
            outcome["orientation_error_rad"],
            outcome["is_grasped"],
            outcome["drawer_opening_m"],
            outcome["pull_force_exceeded"],
            outcome["is_success"],
        )

    def target_info(self, state: np.ndarray) -> dict[str, Any]:
        return {"drawer_axis": self.env.scene.pull_axis()}

    def drawer_terms(self, pos_err, ori_err, grasped, opening, exceeded, success) -> dict:
        """Reward terms (floats or arrays). Dense: ``reach`` = -(position error +
        ``orientation_weight`` x orientation error) to the handle's grasp pose until it
        is grasped or the drawer is open; ``grasp`` = +0.5 while grasped; ``open`` =
        +5 x the opening (m, within 0 and ``open_m``); ``force`` = -1 once the force
        bound was exceeded; ``success`` = +1 on success. Sparse: ``success`` = -1
        until success, then 0."""
        values = (pos_err, ori_err, grasped, opening, exceeded, success)
        batch = any(np.ndim(v) for v in values)
        if self.reward_type == "sparse":
            if batch:
                return {"success": np.where(np.asarray(success, dtype=bool), 0.0, -1.0)}
            return {"success": 0.0 if success else -1.0}
        if not batch:
            free = not grasped and opening < self.open_m
            return {
                "reach": -(float(pos_err) + self.orientation_weight * float(ori_err))
                if free
                else 0.0,
                "grasp": 0.5 if grasped else 0.0,
                "open": 5.0 * min(max(float(opening), 0.0), self.open_m),
                "force": -1.0 if exceeded else 0.0,
                "success": 1.0 if success else 0.0,
            }
        g = np.asarray(grasped, dtype=bool)
        opening = np.asarray(opening, dtype=float)
        free = ~g & (opening < self.open_m)
        return {
            "reach": np.where(free, -(pos_err + self.orientation_weight * ori_err), 0.0),
            "grasp": np.where(g, 0.5, 0.0),
            "open": 5.0 * np.clip(opening, 0.0, self.open_m),
            "force": np.where(np.asarray(exceeded, dtype=bool), -1.0, 0.0),
            "success": np.where(np.asarray(success, dtype=bool), 1.0, 0.0),
        }

    def reward_terms(self, achieved_goal, desired_goal, info) -> dict[str, Any]:
        """Named reward terms of (batches of) achieved goals and handle grasp poses
        (7,) and the ``info`` (one dict or a sequence of them) of the same steps."""
        env = self.env
        achieved_goal = np.asarray(achieved_goal, dtype=float)
        desired_goal = np.asarray(desired_goal, dtype=float)
        fields = (
            ("is_grasped", bool),
            ("drawer_opening_m", float),
            ("pull_force_exceeded", bool),
            ("is_success", bool),
        )
        if isinstance(info, Mapping):
            pos, ori = env.pose_errors(achieved_goal, desired_goal)
            return self.drawer_terms(pos, ori, *(kind(info[key]) for key, kind in fields))
        infos = as_infos(info)
        pos, ori = env.goal_errors(achieved_goal, desired_goal)
        shape = np.shape(pos)
        values = (
            np.array([i[key] for i in infos], dtype=kind).reshape(shape) for key, kind in fields
        )
        return self.drawer_terms(pos, ori, *values)

    def compute_reward(self, achieved_goal, desired_goal, info) -> Any:
        """The reward of (batches of) goals and ``info``s, equal to ``step``'s with the
        handle's grasp pose of the step as ``desired_goal``."""
        return sum(self.reward_terms(achieved_goal, desired_goal, info).values())

    def cabinet_obstacles(self, goal: np.ndarray) -> np.ndarray:
        """The ``obstacles`` rows (MAX_OBSTACLES, 5): the cabinet's capsules
        (:data:`CABINET_CAPSULES`) placed from the handle's grasp pose ``goal`` (7,) of
        a closed drawer (the cabinet's yaw from its approach axis), zero rows after
        them (no object is in play)."""
        goal = np.asarray(goal, dtype=float)
        pull = goal_axis(goal)[:2]
        side = np.array([pull[1], -pull[0]])  # the cabinet's +x: its y axis turned by -90 deg
        rot = np.stack([side, pull], axis=1)
        origin = goal[:2] - rot @ self._handle_offset[:2]
        base_z = goal[2] - self._handle_offset[2]
        out = np.zeros((MAX_OBSTACLES, OBSTACLE_DIM))
        caps = np.array(CABINET_CAPSULES, dtype=float)
        out[: len(caps), :2] = origin + caps[:, :2] @ rot.T
        out[: len(caps), 2:4] = caps[:, 2:4] + base_z
        out[: len(caps), 4] = caps[:, 4]
        return out


__all__ = ["DRAWER_SCENE_XML", "HANDLE", "DrawerScene", "DrawerTask", "goal_axis", "park_inert"]
