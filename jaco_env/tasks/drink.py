"""Drink: pick the cup up and bring its rim to a seated person's mouth,
upright, and hold it there (``JacoDrink-v0``; ``task="drink"`` of the joystick envs).

The scene is the pick-up's (free objects, the worm-gear hand,
:mod:`jaco_env.tasks.pickup_scene`) with a person beside the arm, facing the table
(``scene_drink.xml``: a head sphere, a torso capsule and the ``mouth`` site on one
mocap body). At reset the objects are placed and settled as in the pick-up (the same
draws from the seed; the goal object is the cup, the one object of :data:`RIMS`), then
the person is drawn from the same generator: the mouth in
``MOUTH_RANGE_M``, the face turned by up to ``FACE_YAW_RAD`` about the vertical, the
goal at least ``MIN_GOAL_DISTANCE_M`` from the mouth in the table plane, with the drink
pose (below) and the pose ``approach_m`` in front of it reachable (IK-checked);
a scene without such a person in 200 draws is drawn again.

The rim (:data:`RIMS`): the top circle of the cup's body (radius 4 cm, 6 cm above its
centre); the *rim point* is the point of that circle nearest
the mouth. The *drink pose* is the EE pose that holds the object (grasped at its grasp
height, :meth:`jaco_env.envs.scene.TableScene.grasp_pose`) upright with its rim point
``rim_gap_m`` in front of the mouth, the hand's approach axis horizontal and turned
:data:`jaco_env.tasks.drink_scene.DRINK_TURN_RAD` from square to the face (the hand
beside the cup, the palm away from the face).

Judged every step (:meth:`DrinkTask.drinking`):

- *at the mouth*: the object is grasped and its rim point is within
  ``mouth_tolerance_m`` of the mouth; ``drink_held_s`` counts how long that has held
  without a break;
- *carry tilt*: the object's largest tilt from upright while grasped and lifted
  (``carry_tilt_max_rad``, latched); *tilted* once it reached ``tilt_limit_deg``;
- *near-face speed*: ``violation_face_speed`` when the EE is within ``face_zone_m`` of
  the head (the distance from the EE to the head sphere's surface, ``face_distance_m``)
  and moves faster than ``face_speed_mps``;
- *contact*: ``violation_head_contact`` when an arm or hand geom touches the person, or
  the held object touches it anywhere but within ``mouth_tolerance_m`` of the mouth
  (the rim at the lips is the one allowed contact); ``head_contacted`` latches it.

Success: held at the mouth for ``hold_time_s`` (2 s), never tilted, the person never
touched, not dropped; it holds while the rim stays at the mouth.
"""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np
from gymnasium import spaces

from jaco_env.checks import positive_numbers
from jaco_env.envs.scene import OBJECT_NAMES
from jaco_env.obstacles import MAX_OBSTACLES
from jaco_env.robot import STATE_EE_POSE
from jaco_env.tasks.drink_scene import (
    DRINK_SCENE_XML,
    FACE_YAW_RAD,
    HEAD_RADIUS_M,
    MIN_GOAL_DISTANCE_M,
    MOUTH_RANGE_M,
    PERSON_ROWS,
    RIMS,
    TORSO_BACK_M,
    TORSO_BOTTOM_M,
    TORSO_RADIUS_M,
    TORSO_TOP_M,
    drink_pose,
    face_direction,
    rim_point,
)
from jaco_env.tasks.pickup import PickUpTask

_SITE = mujoco.mjtObj.mjOBJ_SITE

#: A grasped object counts as carried once this high over its rest height (m).
_CARRIED_M = 0.01
#: Draws of the person per scene, and scenes per reset.
_PERSON_TRIES, _SCENE_TRIES = 200, 20


class DrinkTask(PickUpTask):
    """Pick the cup, bring its rim to the person's mouth upright and hold it there (the
    module docstring gives the rules).

    Args:
        reward_type: ``"dense"`` or ``"sparse"``.
        orientation_weight: metres of position error worth one radian (dense reward).
        mouth_tolerance_m: the rim point's largest distance from the mouth (m).
        hold_time_s: how long the rim must stay at the mouth (s).
        tilt_limit_deg: the carried object's tilt that fails the task (deg).
        face_zone_m: the EE's distance from the head within which ``face_speed_mps``
            holds (m).
        face_speed_mps: the EE's largest speed near the face (m/s).
        rim_gap_m: the rim point's distance in front of the mouth at the drink pose (m).
        approach_m: the pose this far in front of the drink pose is checked reachable
            at reset (m).
        drop_height_m, settle_steps: as :class:`PickUpTask`.
    """

    name = "drink"
    scene_xml = DRINK_SCENE_XML

    def __init__(
        self,
        reward_type: str = "dense",
        orientation_weight: float = 0.1,
        mouth_tolerance_m: float = 0.02,
        hold_time_s: float = 2.0,
        tilt_limit_deg: float = 15.0,
        face_zone_m: float = 0.15,
        face_speed_mps: float = 0.10,
        rim_gap_m: float = 0.012,
        approach_m: float = 0.20,
        drop_height_m: float = 0.02,
        settle_steps: int = 20,
    ):
        super().__init__(
            reward_type, orientation_weight, drop_height_m=drop_height_m, settle_steps=settle_steps
        )
        positive_numbers(
            mouth_tolerance_m=mouth_tolerance_m,
            hold_time_s=hold_time_s,
            tilt_limit_deg=tilt_limit_deg,
            face_zone_m=face_zone_m,
            face_speed_mps=face_speed_mps,
            rim_gap_m=rim_gap_m,
            approach_m=approach_m,
        )
        if rim_gap_m >= mouth_tolerance_m:
            raise ValueError(
                f"rim_gap_m ({rim_gap_m}) must be below mouth_tolerance_m ({mouth_tolerance_m})"
            )
        self.mouth_tolerance_m = float(mouth_tolerance_m)
        self.drink_hold_s = float(hold_time_s)
        self.tilt_limit_rad = math.radians(float(tilt_limit_deg))
        self.face_zone_m = float(face_zone_m)
        self.face_speed_mps = float(face_speed_mps)
        self.rim_gap_m = float(rim_gap_m)
        self.approach_m = float(approach_m)
        self.mouth = np.zeros(3)
        """The mouth (3,), m, base frame."""
        self.face = face_direction(0.0)
        """The horizontal unit vector (3,) the face looks along."""
        self.head = np.zeros(3)
        """The head sphere's centre (3,), m."""
        self.face_yaw_rad = 0.0
        self._state: dict[str, dict[str, Any]] = {}
        self._drinkable: list[str] = []
        self._mouth = (0.0, 0.0, 0.0)
        self._vel = np.zeros(6)
        self._step: dict[str, Any] = {}
        self._person_rows = self._person_rows_now()

    def bind(self, env) -> None:
        super().bind(env)
        m = env.model
        body = m.body("person")
        self._mocap = int(body.mocapid[0])
        self._mouth_site = int(m.site("mouth").id)
        self._person_geoms = np.flatnonzero(
            (m.geom_bodyid == body.id) & (m.geom_contype != 0)
        ).tolist()
        self._is_person = np.zeros(m.ngeom, dtype=bool)
        self._is_person[self._person_geoms] = True
        self._object_of_geom = np.full(m.ngeom, -1, dtype=np.int64)
        for k, name in enumerate(OBJECT_NAMES):
            self._object_of_geom[m.geom_bodyid == m.body(name).id] = k

    # -- reset ---------------------------------------------------------------------
    def check_options(self, options: dict | None) -> None:
        goal = None if options is None else options.get("goal_object")
        if goal is not None and goal not in RIMS:
            raise ValueError(f"goal_object must be one of {tuple(RIMS)}, got {goal!r}")

    def apply_options(self, options: dict | None) -> None:
        goal = None if options is None else options.get("goal_object")
        self.env.scene.goal_object = "cup" if goal is None else goal

    def check_n_objects(self, n_objects: int) -> None:
        """The person takes the last :data:`PERSON_ROWS` obstacle rows: at most three
        objects (ValueError)."""
        if n_objects > MAX_OBSTACLES - PERSON_ROWS:
            raise ValueError(
                f"the drink task takes at most {MAX_OBSTACLES - PERSON_ROWS} objects "
                f"(the person takes {PERSON_ROWS} obstacle rows), got {n_objects}"
            )

    def place(self, n_objects: int, n_checked: int | None) -> tuple[list[str], np.ndarray]:
        self.check_n_objects(n_objects)
        if self.env.scene.goal_object is None:  # a reset without options
            self.env.scene.goal_object = "cup"
        for _ in range(_SCENE_TRIES):
            objects, poses = super().place(n_objects, n_checked)
            if self._draw_person(objects[0]):
                break
        else:  # pragma: no cover - nearly every scene has a person within reach
            raise RuntimeError(f"no reachable person in {_SCENE_TRIES} scenes")
        self._state = {n: _fresh() for n in OBJECT_NAMES}
        judged = getattr(self.env.operator, "n_goals", 1)  # one known target: the first
        self._drinkable = [n for n in objects[:judged] if n in RIMS]
        self._step = {}
        return objects, poses

    def _draw_person(self, goal: str) -> bool:
        """Draw the person (module docstring) for goal object ``goal``; False if none
        of :data:`_PERSON_TRIES` draws is reachable."""
        env = self.env
        rng = env.np_random
        offset = self.grasp_offset(goal)
        cup = env.scene.object_position(goal)[:2]
        for _ in range(_PERSON_TRIES):
            mouth = np.array([rng.uniform(*r) for r in MOUTH_RANGE_M])
            yaw = float(rng.uniform(-FACE_YAW_RAD, FACE_YAW_RAD))
            face = face_direction(yaw)
            if float(np.linalg.norm(mouth[:2] - cup)) < MIN_GOAL_DISTANCE_M:
                continue
            pose = drink_pose(mouth, face, goal, offset, self.rim_gap_m)
            before = pose.copy()
            before[:3] += self.approach_m * face
            if env.solve_ik(pose) is None or env.solve_ik(before) is None:
                continue
            self._set_person(mouth, yaw)
            return True
        return False

    def _set_person(self, mouth: np.ndarray, yaw: float) -> None:
        """Move the person so that its mouth is at ``mouth`` and its face turned by
        ``yaw`` (the mocap body; the kinematics recomputed)."""
        m, d = self.env.model, self.env.data
        local = m.site_pos[self._mouth_site]
        c, s = math.cos(yaw), math.sin(yaw)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        head = mouth - rot @ local
        d.mocap_pos[self._mocap] = head
        d.mocap_quat[self._mocap] = (math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw))
        mujoco.mj_forward(m, d)
        self.mouth = d.site_xpos[self._mouth_site].copy()
        self._mouth = tuple(self.mouth.tolist())
        self.head = head.copy()
        self.face = face_direction(yaw)
        self.face_yaw_rad = yaw
        self._person_rows = self._person_rows_now()

    def grasp_offset(self, name: str) -> float:
        """The tool point's height over object ``name``'s centre when grasped (m): the
        grasp height rule of :meth:`jaco_env.envs.scene.TableScene.grasp_pose`."""
        centre = float(self.tracker.rest_pose[name][2])
        return max(centre, self.env.scene.workspace.min_grasp_height_m) - centre

    def drink_pose(self, name: str | None = None) -> np.ndarray:
        """The drink pose (7,) of object ``name`` (default: the goal) for this person."""
        name = self.env.objects[0] if name is None else name
        return drink_pose(self.mouth, self.face, name, self.grasp_offset(name), self.rim_gap_m)

    def fixed_obstacles(self) -> np.ndarray:
        return self._person_rows  # the env copies them into the observation's rows

    def person_obstacles(self) -> np.ndarray:
        """The person's obstacle rows (2, 5): the head (a sphere: a capsule of zero
        length) and the torso (``jaco_env.obstacles`` rows); a copy."""
        return self._person_rows.copy()

    def _person_rows_now(self) -> np.ndarray:
        """:meth:`person_obstacles` of the person where it is (once per reset)."""
        back = -TORSO_BACK_M * self.face  # behind the head's centre
        x, y = self.head[0] + back[0], self.head[1] + back[1]
        z = self.head[2]
        return np.array(
            [
                [self.head[0], self.head[1], z, z, HEAD_RADIUS_M],
                [x, y, z - TORSO_BOTTOM_M, z - TORSO_TOP_M, TORSO_RADIUS_M],
            ]
        )

    # -- the step ------------------------------------------------------------------
    def update(self, dt: float) -> None:
        super().update(dt)
        if not self._state:
            return
        env, robot = self.env, self.env.robot
        ex, ey, ez = (env.data.site_xpos[robot.ee_site] - self.head).tolist()
        face_distance = max(math.sqrt(ex * ex + ey * ey + ez * ez) - HEAD_RADIUS_M, 0.0)
        speed = 0.0
        if dt > 0:  # the EE's linear velocity (MuJoCo's, as the state vector's)
            vel = self._vel
            mujoco.mj_objectVelocity(env.model, env.data, _SITE, robot.ee_site, vel, 0)
            vx, vy, vz = vel[3:6].tolist()
            speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        arm_touch, object_touch = self._person_contacts()
        self._step = {
            "face_distance_m": face_distance,
            "violation_face_speed": face_distance < self.face_zone_m
            and speed > self.face_speed_mps,
        }
        tracker = self.tracker
        for name in self._drinkable:  # the objects with a rim
            st = self._state[name]
            rim = self.rim_distance(name)
            grasped = tracker.grasped(name)
            if grasped and tracker.lift_m(name) > _CARRIED_M:
                tilt = float(self.env.scene.tilt_rad(name))
                st["carry_tilt_max_rad"] = max(st["carry_tilt_max_rad"], tilt)
            at_mouth = grasped and rim < self.mouth_tolerance_m
            st["held_s"] = st["held_s"] + dt if at_mouth else 0.0
            st["rim_m"] = rim
            touch = arm_touch or name in object_touch
            st["touch"] = touch
            st["contacted"] = st["contacted"] or touch

    def rim_point(self, name: str) -> np.ndarray:
        """The rim point (3,) of object ``name`` (one of :data:`RIMS`): the point of its
        top circle nearest the mouth (module docstring)."""
        return np.array(self._rim(name))

    def rim_distance(self, name: str) -> float:
        """Distance (m) of object ``name``'s rim point from the mouth."""
        x, y, z = self._rim(name)
        mx, my, mz = self._mouth
        return math.sqrt((x - mx) ** 2 + (y - my) ** 2 + (z - mz) ** 2)

    def _rim(self, name: str) -> tuple[float, float, float]:
        """:meth:`rim_point` in plain floats (every step, for each candidate)."""
        d = self.env.data
        b = self.env.scene.body_id[name]
        _, _, ax, _, _, ay, _, _, az = d.xmat[b].tolist()  # the body's z axis
        return rim_point(d.xpos[b].tolist(), (ax, ay, az), self._mouth, name)

    def _person_contacts(self) -> tuple[bool, set[str]]:
        """Whether an arm geom touches the person, and the objects that touch it away
        from the mouth (farther than ``mouth_tolerance_m``)."""
        d = self.env.data
        n = d.ncon
        if n == 0:
            return False, set()
        g = d.contact.geom[:n]
        person = self._is_person[g]
        hit = person[:, 0] | person[:, 1]
        if not hit.any():
            return False, set()
        arm = self.env._arm_geom[g]
        arm_touch = bool(((person[:, 0] & arm[:, 1]) | (person[:, 1] & arm[:, 0])).any())
        objects: set[str] = set()
        for i in np.flatnonzero(hit).tolist():
            other = g[i, 1] if person[i, 0] else g[i, 0]
            k = int(self._object_of_geom[other])
            if k < 0:
                continue
            if float(np.linalg.norm(d.contact.pos[i] - self.mouth)) > self.mouth_tolerance_m:
                objects.add(OBJECT_NAMES[k])
        return arm_touch, objects

    def drinking(self, name: str) -> dict[str, Any]:
        """The drink entries of object ``name`` now (module docstring)."""
        st, step = self._state.get(name) or _fresh(), self._step
        tilted = st["carry_tilt_max_rad"] >= self.tilt_limit_rad
        dropped = bool(self.tracker.outcome(name)["object_dropped"])
        rim = st["rim_m"]
        success = (
            st["held_s"] >= self.drink_hold_s - 1e-9
            and not tilted
            and not st["contacted"]
            and not dropped
        )
        return {
            "rim_mouth_distance_m": rim,
            "is_at_mouth": bool(st["held_s"] > 0.0),
            "drink_held_s": st["held_s"],
            "object_tilt_rad": float(self.env.scene.tilt_rad(name)),
            "carry_tilt_max_rad": st["carry_tilt_max_rad"],
            "is_tilted": tilted,
            "face_distance_m": step.get("face_distance_m", math.inf),
            "violation_face_speed": bool(step.get("violation_face_speed", False)),
            "violation_head_contact": bool(st["touch"]),
            "head_contacted": bool(st["contacted"]),
            "mouth": self.mouth.copy(),
            "is_success": bool(success),
        }

    # -- one known target ----------------------------------------------------------
    def target_spaces(self) -> dict[str, spaces.Space]:
        box = spaces.Box(-3.0, 3.0, (3,), dtype=np.float64)
        return {**super().target_spaces(), "mouth": box, "face_direction": box}

    def target_obs(self, state: np.ndarray) -> dict[str, np.ndarray]:
        return {**super().target_obs(state), **self._person_obs()}

    def _person_obs(self) -> dict[str, np.ndarray]:
        return {"mouth": self.mouth.copy(), "face_direction": self.face.copy()}

    def target_outcome(self, state: np.ndarray) -> dict[str, Any]:
        env = self.env
        pos, ori = env.pose_errors(state[STATE_EE_POSE], env.goal)
        name = env.target_object
        outcome = self.tracker.outcome(name)
        del outcome["lift_held_s"]
        return {
            **outcome,
            **self.drinking(name),
            "position_error_m": pos,
            "orientation_error_rad": ori,
        }

    def target_reward_terms(self, state: np.ndarray, outcome: dict[str, Any]) -> dict[str, float]:
        return self.drink_terms(
            outcome["position_error_m"],
            outcome["orientation_error_rad"],
            outcome["is_grasped"],
            outcome["rim_mouth_distance_m"],
            outcome["is_success"],
        )

    def reward_terms(self, achieved_goal, desired_goal, info) -> dict[str, Any]:
        """Named reward terms of (batches of) achieved and desired goals (7,) and the
        ``info`` (one dict or a sequence of them) of the same steps: dense ``reach``
        until grasped, ``grasp`` +0.5 while grasped, ``carry`` = -the rim's distance
        from the mouth while grasped, ``success`` +1; sparse -1 until success."""
        fields = (("is_grasped", bool), ("rim_mouth_distance_m", float), ("is_success", bool))
        return self.info_reward_terms(achieved_goal, desired_goal, info, self.drink_terms, fields)

    def drink_terms(self, pos_err, ori_err, grasped, rim_err, success) -> dict[str, Any]:
        """Reward terms (floats or arrays): :meth:`PickUpTask.carry_terms` with the rim
        point's distance from the mouth as the carry's error."""
        return self.carry_terms(pos_err, ori_err, grasped, False, rim_err, success)

    # -- candidates ------------------------------------------------------------------
    def candidate_spaces(self, n: int) -> dict[str, spaces.Space]:
        box = spaces.Box(-3.0, 3.0, (3,), dtype=np.float64)
        return {**super().candidate_spaces(n), "mouth": box, "face_direction": box}

    def candidate_obs(self) -> dict[str, np.ndarray]:
        return {**super().candidate_obs(), **self._person_obs()}

    def candidates_done(self, state: np.ndarray, errors) -> list:
        return [self.drinking(n)["is_success"] for n in self.env.objects]

    def goal_choices(self) -> list[int]:
        """Only an object one can drink from (:data:`RIMS`) is a user's goal; the cup is
        always among the candidates (the first)."""
        return [i for i, n in enumerate(self.env.objects) if n in RIMS]

    def candidate_info(self, goal: int) -> dict[str, Any]:
        name = self.env.objects[goal]
        out = {**self.tracker.outcome(name), **self.drinking(name)}
        del out["is_success"], out["lift_held_s"]  # the episode's own, from the operator
        return out

    def user_view_extras(self) -> dict[str, Any]:
        out = super().user_view_extras()
        held = out["held_index"]
        name = None if held is None else self.env.objects[held]
        goal = self.env.objects[self.env.operator.user.goal_index]
        return {
            **out,
            "task": "drink",
            "mouth": self.mouth.copy(),
            "face_direction": self.face.copy(),
            "drink_pose": self.drink_pose(goal if goal in RIMS else "cup"),
            "held_rim": None if name not in RIMS else self.rim_point(name),
        }


def _fresh() -> dict[str, Any]:
    """An object's drink bookkeeping at reset."""
    return dict(carry_tilt_max_rad=0.0, held_s=0.0, rim_m=math.inf, touch=False, contacted=False)


__all__ = [
    "DRINK_SCENE_XML",
    "FACE_YAW_RAD",
    "HEAD_RADIUS_M",
    "MIN_GOAL_DISTANCE_M",
    "MOUTH_RANGE_M",
    "PERSON_ROWS",
    "RIMS",
    "DrinkTask",
    "drink_pose",
    "face_direction",
]
