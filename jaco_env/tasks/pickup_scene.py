"""The pick-up scene's physics: the free objects, the worm-gear hand, and the grasp,
lift, drop and knock-over bookkeeping (:class:`PickUpTracker`) that
:class:`jaco_env.tasks.PickUpTask` judges with.

The scene is ``jaco_env/assets/scene_pickup.xml``: the arm, bench, table, lights and
camera of ``scene.xml`` (shared through ``scene_common.xml``) with the same five objects
as free bodies that rest on the table under gravity and collide with the table, with each
other and with the arm. The physics choices are documented in that file's header:

- masses: bottle 0.25 kg, cup 0.10, box 0.15, can 0.20, jar 0.30 (uniform density);
- object contacts: ``condim=4`` (sliding and torsional friction), friction ``1.0`` sliding
  (rubber pads on plastic, glass or card), ``0.005`` m torsional, ``solref="0.01 1"`` (10
  ms, critically damped), ``solimp="0.99 0.999 0.001"``, and ``priority="1"``, so the
  arm-object pairs take the objects' parameters whole, except the finger pads
  (:data:`FINGER_PAD_GEOMS`, set by :func:`configure_hand`): the same values with
  priority 2, ``condim=6`` and a rolling friction of 0.005 m (a pad's ~5 mm contact
  patch): the rolling rows keep a box gripped by two opposite edges from pivoting out
  of the hand (with condim 4, 1 box of 20 fell in each of a 0.5, 60 and 180 s hold and
  carry);
- static friction: ``impratio="300"`` (elliptic cones). MuJoCo's friction is a soft
  constraint: under a steady tangential load a contact below its friction limit does not
  stick but creeps, at a speed proportional to the load and to ``1 / impratio``. The
  squeeze itself loads a held object out of the hand (the fingertips close behind a round
  object's equator, the contact normals lean ~17 deg outwards), so with MuJoCo's default
  ``impratio=1`` every lifted cup, jar, can and bottle crept out along the approach axis
  at 1-3 mm/s and fell within 60 s while the arm held still (the cup after ~12 s, box 8 of
  20; ``benchmarks/grip_hold.py``, tuning seeds 0-19). At 300 the creep is ~250 times
  slower (cup 2.9 -> 0.012 mm/s) and all five kinds stay in the hand 60 s and through a
  0.2 m/s carry; the friction coefficient and sliding at the limit are unchanged. The
  noslip solver would stop the creep outright but costs 25-30 % of the env's steps/s;
- the hand (:func:`configure_hand`, applied to the compiled model because MJCF cannot
  change what the included ``jaco_j2n6s300.xml`` declares; the file itself and the other
  scenes are unchanged): the KG-3's fingers are driven through worm gears, which do not
  backdrive: each finger joint gets a dry friction (``frictionloss``) of
  :data:`FINGER_FRICTIONLOSS_NM` = 0.6 N m, made nearly rigid
  (:data:`FINGER_FRICTION_SOLREF` = 10 ms, :data:`FINGER_FRICTION_SOLIMP` = impedance
  0.999: with MuJoCo's default 0.9 this friction crept like the contacts' and the thumb
  slowly pushed the two other fingers open, a held box moving up to 2 cm across the hand
  in 30 s), and its velocity servo (kv 10, unchanged) a
  torque limit of :data:`FINGER_TORQUE_NM` = +-1.0 N m instead of +-2. A closing finger
  then squeezes with 1.0 - 0.6 = 0.4 N m (about 6 N at the fingertip, 3 fingers x 6 N x
  friction 1 ~ 18 N: the real hand's 1-2 kg), and another finger must push it with
  more than 1.6 N m to open it, so the two fingers facing the thumb cannot push it
  open and the object stays centred; the thumb, which opposes both, gets twice the
  limit (:data:`THUMB_TORQUE_NM` = +-2.0 N m): with one limit the pair slowly pushed it
  open and dropped a held cup within 10 s. With the file's +-2 N m and no friction the two
  fingers pushed the thumb open and squeezed cups and jars (70 N contacts) out of the
  hand: 3 of 8 scripted grasps lifted; with these values 16 of 16 did. A finger that
  stops pushing stops squeezing: a zero servo command would let the grip creep
  open and the object fall within a few seconds. The hand therefore keeps what it did
  last while the finger command is idle (:class:`WormGearHand`): after closing, the
  grip stays closed, as the real hand's does when the joystick leaves mode 3, the
  servos commanded :data:`FINGER_GRIP_RADPS` = 1.0 rad/s, the closing command, so an idle
  grip squeezes as hard as a closing one (the former 0.1 gave a stalled thumb 1 N m of
  its 2: objects fell in 38 of 100 carries after a 60 s idle hold);
- the objects stand on a collision plane at the table top (``table_top``, touched by
  the objects only): stable multi-point contacts at the cost of an analytic collider;
- objects not in play wait on a side table behind the camera, out of its view;
- the physics timestep stays 5 ms (``implicitfast``, elliptic cones).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import mujoco
import numpy as np

from jaco_env.envs.scene import OBJECT_NAMES, TableScene, Workspace
from jaco_env.robot import ASSETS_DIR, FINGER_JOINTS, JacoRobot, load_model

#: The pick-up scene (free objects).
PICKUP_SCENE_XML = ASSETS_DIR / "scene_pickup.xml"
#: An object tipped further than this (rad) from upright counts as knocked over.
KNOCK_TILT_RAD = math.radians(30.0)
#: An object moved further than this (m) from its rest position counts as knocked over.
KNOCK_MOVE_M = 0.03
#: The thumb: finger 1 (alone on one side of the hand; fingers 2 and 3 face it).
THUMB = 0
#: Dry friction of each finger joint in the pick-up scene (N m): the worm gear's
#: self-locking (:func:`configure_hand`).
FINGER_FRICTIONLOSS_NM = 0.6
#: Torque limit of each finger's velocity servo in the pick-up scene (N m).
FINGER_TORQUE_NM = 1.0
#: Torque limit of the thumb's servo (N m): it opposes the two other fingers, so it
#: gets their two limits; with one limit the pair pushed it open within seconds.
THUMB_TORQUE_NM = 2.0
#: The finger pads: the collision geoms of the fingers (proximal and distal links).
FINGER_PAD_GEOMS = tuple(f"{j}{part}_collision" for j in FINGER_JOINTS for part in ("", "_tip"))
#: Contact priority of the finger pads: above the objects' 1, so a pad-object pair
#: takes the pad's parameters.
PAD_PRIORITY = 2
#: Contact dimension of the finger pads: sliding, torsional and rolling friction.
PAD_CONDIM = 6
#: Friction of the finger pads: sliding, torsional (m), rolling (m): a rubber pad's ~5 mm
#: contact patch resists pivoting as it resists spinning.
PAD_FRICTION = (1.0, 0.005, 0.005)
#: ``solref`` and ``solimp`` of the finger pads: the objects' (``scene_pickup.xml``).
PAD_SOLREF = (0.01, 1.0)
PAD_SOLIMP = (0.99, 0.999, 0.001, 0.5, 2.0)
#: ``solreffriction`` of the finger joints' dry friction in the pick-up scene: time
#: constant 10 ms (two physics steps, the stable minimum), critically damped.
FINGER_FRICTION_SOLREF = (0.01, 1.0)
#: ``solimpfriction`` of the finger joints' dry friction: impedance 0.999 (MuJoCo's
#: default 0.9 let a finger loaded below its friction creep as if backdriven).
FINGER_FRICTION_SOLIMP = (0.999, 0.9999, 0.001, 0.5, 2.0)


def configure_hand(model: mujoco.MjModel) -> None:
    """Give the fingers of a compiled pick-up model their non-backdrivable drive:
    ``FINGER_FRICTIONLOSS_NM`` of joint friction, made nearly rigid
    (``FINGER_FRICTION_SOLREF``, ``FINGER_FRICTION_SOLIMP``), a ``FINGER_TORQUE_NM``
    servo torque limit, ``THUMB_TORQUE_NM`` for the thumb, and their pads' contact
    parameters (``PAD_*``; module docstring). Idempotent."""
    for name in FINGER_PAD_GEOMS:
        g = model.geom(name).id
        model.geom_priority[g] = PAD_PRIORITY
        model.geom_condim[g] = PAD_CONDIM
        model.geom_friction[g] = PAD_FRICTION
        model.geom_solref[g] = PAD_SOLREF
        model.geom_solimp[g] = PAD_SOLIMP
    for i, joint in enumerate(FINGER_JOINTS):
        torque = THUMB_TORQUE_NM if i == THUMB else FINGER_TORQUE_NM
        dof = model.joint(joint).dofadr[0]
        model.dof_frictionloss[dof] = FINGER_FRICTIONLOSS_NM
        model.dof_solref[dof] = FINGER_FRICTION_SOLREF
        model.dof_solimp[dof] = FINGER_FRICTION_SOLIMP
        model.actuator_forcerange[model.actuator(joint).id] = (-torque, torque)


def load_pickup_model() -> mujoco.MjModel:
    """The pick-up scene as ``JacoPickUp-v0`` simulates it: ``scene_pickup.xml`` compiled,
    then :func:`configure_hand`."""
    model = load_model(PICKUP_SCENE_XML)
    configure_hand(model)
    return model


class PickUpScene(TableScene):
    """:class:`TableScene` for ``scene_pickup.xml``, whose objects are free bodies:
    placing writes their free joints; objects not in play wait on the side table."""

    #: Where the objects not in play stand (x, y), on the side table behind the camera.
    HIDDEN_XY = tuple((1.6 + 0.15 * i, 2.0) for i in range(len(OBJECT_NAMES)))

    def __init__(self, robot: JacoRobot, workspace: Workspace | None = None):
        super().__init__(robot, workspace)
        m = self.model
        self.body_id = {n: int(m.body(n).id) for n in OBJECT_NAMES}
        self._qadr = {n: int(m.jnt_qposadr[m.body(n).jntadr[0]]) for n in OBJECT_NAMES}
        self._vadr = {n: int(m.jnt_dofadr[m.body(n).jntadr[0]]) for n in OBJECT_NAMES}
        self.goal_object: str | None = None
        """Object that :meth:`place_objects` puts first (the goal), None: the draw's."""

    def place_objects(self, rng: np.random.Generator, n: int, max_tries: int = 200) -> list[str]:
        """:meth:`TableScene.place_objects`, then, with :attr:`goal_object` set, that
        object in the first spot: swapped with the first drawn one if it was drawn, else
        in its place (the spots and the draws from ``rng`` stay those of the plain draw;
        the spots' separation holds for any pair of objects)."""
        names = super().place_objects(rng, n, max_tries)
        goal = self.goal_object
        if goal is None or names[0] == goal:
            return names
        xy = [self.object_position(name)[:2] for name in names]
        if goal in names:
            i = names.index(goal)
            names[0], names[i] = names[i], names[0]
        else:
            names[0] = goal
        self._put_objects(names, xy)
        return names

    def _put_objects(self, names: list[str], xy: list[np.ndarray]) -> None:
        d = self.data
        spots = dict(zip(names, xy, strict=True))
        for i, name in enumerate(OBJECT_NAMES):
            x, y = spots.get(name, self.HIDDEN_XY[i])
            a, v = self._qadr[name], self._vadr[name]
            d.qpos[a : a + 7] = (x, y, self._half_height[name], 1.0, 0.0, 0.0, 0.0)
            d.qvel[v : v + 6] = 0.0
        mujoco.mj_forward(self.model, d)

    def object_position(self, name: str) -> np.ndarray:
        return self.data.xpos[self.body_id[name]].copy()

    def object_pose(self, name: str) -> np.ndarray:
        """Position (3,) and quaternion (4, w first, w >= 0) of an object's body."""
        b = self.body_id[name]
        q = self.data.xquat[b]
        return np.concatenate([self.data.xpos[b], q if q[0] >= 0 else -q])

    def tilt_rad(self, name: str) -> float:
        """Angle (rad) between the object's axis and the vertical."""
        zz = float(self.data.xmat[self.body_id[name], 8])
        return math.acos(min(1.0, max(-1.0, zz)))


#: Finger commands (rad/s) smaller than this in magnitude keep the hand as it is.
FINGER_IDLE_BELOW_RADPS = 1e-3
#: Closing command (rad/s) that keeps a grip while the finger command is idle: the full
#: closing command (the finger servos' ctrlrange, the expert's finger_velocity_radps), so
#: an idle grip squeezes as hard as a closing one and keeps its servos saturated while
#: a finger gives way. 0.1 gave a stalled thumb (kv 10) 1 N m of its 2: held objects
#: fell in 38 of 100 carries after a 60 s idle hold; 0.2 saturated a stalled thumb but
#: lost force as soon as a finger moved (2 boxes of 20 fell in a carry at impratio 100).
FINGER_GRIP_RADPS = 1.0


class WormGearHand:
    """The KG-3's self-locking hand: an idle finger command (about 0: the joystick out
    of mode 3) keeps what the hand did last. After closing, the grip stays closed (the
    non-backdrivable worm gears keep the squeeze: the servo goes on closing at
    ``FINGER_GRIP_RADPS``); after opening, or from the reset, the fingers stay where they
    are (their joint friction holds them). The velocity servos alone would let a grip
    creep open and drop the object within seconds."""

    def __init__(self):
        self.gripping = False
        """The last non-idle finger command was a closing one."""

    def reset(self) -> None:
        """Open hand state at reset: no grip."""
        self.gripping = False

    def command(self, finger_command: float) -> float:
        """The finger servo's command (rad/s) for the action's ``finger_command``."""
        f = float(finger_command)
        if abs(f) < FINGER_IDLE_BELOW_RADPS:
            return FINGER_GRIP_RADPS if self.gripping else 0.0
        self.gripping = f > 0.0
        return f


def check_pickup_keywords(lift_height_m, hold_time_s, drop_height_m, settle_steps) -> None:
    """ValueError naming the first bad pick-up keyword (before anything is built)."""
    for name, value in (
        ("lift_height_m", lift_height_m),
        ("hold_time_s", hold_time_s),
        ("drop_height_m", drop_height_m),
    ):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
            raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    if isinstance(settle_steps, bool) or not isinstance(settle_steps, (int, np.integer)):
        raise ValueError(f"settle_steps must be an integer >= 0, got {settle_steps!r}")
    if settle_steps < 0:
        raise ValueError(f"settle_steps must be an integer >= 0, got {settle_steps}")


def is_grasp(contacts):
    """The grasp rule: the thumb (finger 1, :data:`THUMB`) and at least one of the two
    other fingers touch the object. ``contacts`` (3,) or (..., 3) says which fingers do
    (bools or 0/1, thumb first, as in the ``finger_contacts`` / ``candidate_contacts``
    observations); a bool for one row, a bool array for several."""
    c = np.asarray(contacts)
    if c.ndim == 1:
        return bool(c[THUMB] and (c[1] or c[2]))
    c = c.astype(bool)
    return c[..., THUMB] & (c[..., 1] | c[..., 2])


class PickUpTracker:
    """Grasp, lift, hold, drop and knock-over bookkeeping of one pick-up episode, for
    every placed object (``JacoPickUp-v0`` and the ``task="pickup"`` joystick envs).

    An object is *grasped* when the thumb and at least one other finger touch it
    (MuJoCo's contact list); *held* for as long as it stays grasped at a lift of at least
    ``lift_height_m`` above its rest height; *dropped* when it leaves the grasp at least
    ``drop_height_m`` up after being lifted in it (latched); *knocked over* when it tips
    more than 30 deg or moves more than 3 cm from its rest pose before it was ever
    grasped (latched).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        scene: PickUpScene,
        lift_height_m: float,
        hold_time_s: float,
        drop_height_m: float,
    ):
        self.data, self.scene = data, scene
        self.lift_height_m = float(lift_height_m)
        self.hold_time_s = float(hold_time_s)
        self.drop_height_m = float(drop_height_m)
        # Which finger (0-2) and which object (index in OBJECT_NAMES) each geom belongs to.
        self._geom_finger = np.full(model.ngeom, -1, dtype=np.int64)
        for i, joint in enumerate(FINGER_JOINTS):
            for body in (joint, f"{joint}_tip"):
                self._geom_finger[model.geom_bodyid == model.body(body).id] = i
        self._geom_object = np.full(model.ngeom, -1, dtype=np.int64)
        for k, name in enumerate(OBJECT_NAMES):
            self._geom_object[model.geom_bodyid == model.body(name).id] = k
        self._geom_finger.flags.writeable = False
        self._geom_object.flags.writeable = False
        self.objects: list[str] = []
        self.rest_pose: dict[str, np.ndarray] = {}
        """Pose (7,) of each placed object at rest after reset."""
        self.reset([])

    def reset(self, objects: list[str]) -> None:
        """Start an episode over the placed ``objects``, resting where they are now."""
        self.objects = list(objects)
        self.rest_pose = {n: self.scene.object_pose(n) for n in self.objects}
        self.contacts = np.zeros((len(OBJECT_NAMES), 3), dtype=bool)
        """Which finger touches which object (5, 3), per ``OBJECT_NAMES``."""
        self._grasped_ever: set[str] = set()
        self._knocked: list[str] = []
        self._held_s = dict.fromkeys(self.objects, 0.0)
        self._lifted_in_grasp: set[str] = set()
        self._dropped: set[str] = set()

    def grasped(self, name: str) -> bool:
        """The thumb and another finger touch object ``name``."""
        return is_grasp(self.contacts[OBJECT_NAMES.index(name)])

    def lift_m(self, name: str) -> float:
        """Height of object ``name`` above its rest height (m)."""
        return float(self.scene.object_position(name)[2] - self.rest_pose[name][2])

    def held_s(self, name: str) -> float:
        """Unbroken time object ``name`` has been held at the lift height (s)."""
        return self._held_s[name]

    def lifted(self, name: str) -> bool:
        """Object ``name`` has been held at the lift height for ``hold_time_s``."""
        held = self._held_s[name]
        return held > 0.0 and held >= self.hold_time_s - 1e-9

    def in_hand(self) -> str | None:
        """The placed object the hand grasps now (the first in placement order), if any."""
        return next((n for n in self.objects if self.grasped(n)), None)

    def update(self, dt: float) -> None:
        """Read the contacts and advance the timers and latches by one step of ``dt``."""
        self._update_contacts()
        scene = self.scene
        for n in self.objects:
            grasped, lift = self.grasped(n), self.lift_m(n)
            if grasped:
                self._grasped_ever.add(n)
            elif n not in self._grasped_ever and n not in self._knocked:
                moved = float(np.linalg.norm(scene.object_position(n) - self.rest_pose[n][:3]))
                if moved > KNOCK_MOVE_M or scene.tilt_rad(n) > KNOCK_TILT_RAD:
                    self._knocked.append(n)
            self._held_s[n] = (
                self._held_s[n] + dt if grasped and lift >= self.lift_height_m else 0.0
            )
            if grasped and lift >= self.drop_height_m:
                self._lifted_in_grasp.add(n)
            elif not grasped and n in self._lifted_in_grasp and lift >= self.drop_height_m:
                self._dropped.add(n)

    def outcome(self, name: str) -> dict[str, Any]:
        """The ``info`` entries of the pick-up of object ``name``."""
        return {
            "is_success": self.lifted(name),
            "is_grasped": self.grasped(name),
            "object_lift_m": self.lift_m(name),
            "lift_held_s": self._held_s[name],
            "object_dropped": name in self._dropped,
            "objects_knocked_over": tuple(n for n in self.objects if n in self._knocked),
        }

    def _update_contacts(self) -> None:
        c = self.contacts
        c[:] = False
        n = self.data.ncon
        if n == 0:
            return
        g = self.data.contact.geom[:n]
        fingers, objects = self._geom_finger[g], self._geom_object[g]
        for a, b in ((0, 1), (1, 0)):
            hit = (fingers[:, a] >= 0) & (objects[:, b] >= 0)
            if hit.any():
                c[objects[hit, b], fingers[hit, a]] = True


def settle_objects(robot: JacoRobot, steps: int) -> None:
    """Let placed objects settle for ``steps`` physics steps with the arm held, then
    restore the arm's state and the clock."""
    if steps == 0:
        return
    d = robot.data
    q, f = robot.qpos, robot.finger_qpos
    d.ctrl[:] = 0.0
    mujoco.mj_step(robot.model, d, nstep=steps)
    robot.set_state(q, finger_qpos=f)
    d.time = 0.0


def as_infos(info) -> list[Mapping[str, Any]]:
    """One ``info`` dict or a sequence / array of them, as a flat list."""
    if isinstance(info, Mapping):
        return [info]
    return list(np.asarray(info, dtype=object).ravel())
